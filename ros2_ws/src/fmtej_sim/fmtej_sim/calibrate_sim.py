"""
fmtej-calibrate-sim: fmtej-calibrate on a frame of the simulated rig camera.

    fmtej-calibrate-sim -o calibration.yaml [--camera-preset rig_distorted] [--seed 0]

Renders the reference target of :data:`fmtej_vision.calibrate.DEFAULT_TARGET` (or
``--points-file``) with a camera preset of :mod:`fmtej_sim.camera`, calibrates from it exactly
as ``fmtej-calibrate --image`` does (undistorting with the camera's own K and D), writes the
vision node's parameter file, and prints the reprojection errors (px) and the mapping's error
against the camera's true geometry over the reachable disc (mm). It lives in the simulator so
that the rig's vision package does not depend on it.
"""

import argparse
import math
import sys
from typing import Any

import cv2
from fmtej_sim.camera import Camera, camera_params, CameraConfigError
from fmtej_sim.presets import build_plant, preset_dict
from fmtej_vision.calibrate import calibrate_image, common_arguments, target_points
from fmtej_vision.calibration import Calibration, write_calibration
from fmtej_vision.errors import VisionError
import numpy as np


def rig_camera(preset: str, seed: int = 0, **changes: Any) -> Camera:
    """Return a simulated camera of ``preset`` over the rig's arm."""
    return Camera(camera_params(preset, seed=seed, **changes), build_plant(preset_dict('rig')).arm)


def mapping_error_mm(calib: Calibration, camera: Camera, radius: float = 0.8,
                     samples: int = 2000) -> np.ndarray:
    """
    Errors (mm) of the calibration's pixel-to-plane mapping against the camera's true projection.

    They are taken at random points of the disc of ``radius`` (m) the arm reaches.
    """
    rng = np.random.default_rng(1)
    r = radius * np.sqrt(rng.uniform(0, 1, samples))
    a = rng.uniform(-math.pi, math.pi, samples)
    truth = np.column_stack([r * np.cos(a), r * np.sin(a)])
    mapped = calib.pixel_to_plane(camera.project(truth))
    return np.linalg.norm(mapped - truth, axis=1) * 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='fmtej-calibrate-sim',
                                 description=__doc__.strip().split('\n')[0])
    common_arguments(ap)
    ap.add_argument('--camera-preset', default='rig', help='fmtej_sim camera preset')
    ap.add_argument('--seed', type=int, default=0, help='noise seed of the rendered frame')
    ap.add_argument('--save-image', help='also write the rendered frame')
    args = ap.parse_args(argv)
    try:
        points = target_points(args.points_file)
        camera = rig_camera(args.camera_preset, args.seed)
        image = camera.render_points(points)
        if args.save_image:
            cv2.imwrite(args.save_image, image)
        calib = calibrate_image(image, points, args.hue, camera.K, camera.D)
    except (VisionError, CameraConfigError, OSError) as exc:
        print(f'fmtej-calibrate-sim: {exc}', file=sys.stderr)
        return 2
    err = mapping_error_mm(calib, camera)
    print(f'mapping error over the reachable disc (0.8 m): RMS '
          f'{np.sqrt(np.mean(err ** 2)):.3f} mm, max {err.max():.3f} mm')
    write_calibration(args.output, calib, f'fmtej-calibrate-sim from a rendered frame '
                      f'({args.camera_preset}), {len(points)} reference markers')
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
