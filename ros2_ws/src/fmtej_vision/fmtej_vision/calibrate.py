"""fmtej-calibrate: the planar calibration YAML from one image of reference markers.

    fmtej-calibrate --image target.png --points-file target.yaml -o calibration.yaml
    fmtej-calibrate --render -o calibration.yaml        (a frame of the simulated rig camera)

The reference markers are discs of one colour (``--hue``, OpenCV 0..179; red by default) at
known work-plane positions in the arm's base frame (m): 5 to 7 of them in an asymmetric layout,
which pixel shows which reference is then found by the least reprojection error (see
:func:`fmtej_vision.calibration.match_references`). ``--points-file`` is YAML with
``points: [[x, y], ...]``. With ``--camera-matrix`` and ``--distortion`` (or ``--render`` of a
distorted preset) the pixels are undistorted before the homography is fitted.

The output is a parameter file of the vision node (``--params-file``). Prints the RMS and
maximum reprojection error in pixels, and with ``--render`` the mapping's error against the
camera's true geometry over the reachable disc (mm).
"""

import argparse
import math
import sys

import cv2
import numpy as np
import yaml

from fmtej_vision.calibration import match_references, reprojection_errors, write_calibration
from fmtej_vision.detection import DetectorConfig, find_blobs
from fmtej_vision.errors import VisionError

# An asymmetric target of 6 markers over the rig's work plane (m): no symmetry of the layout
# maps it onto itself, so the assignment is unique.
DEFAULT_TARGET = ((-0.7, -0.55), (0.75, -0.6), (0.65, 0.62), (-0.55, 0.5), (0.12, 0.06),
                  (0.35, -0.22))


def _numbers(text, count, name):
    values = [float(v) for v in text.replace(',', ' ').split()]
    if len(values) != count:
        raise VisionError(f'{name} needs {count} numbers, got {len(values)}')
    return values


def _render(preset, points, seed):
    from fmtej_sim.camera import Camera, camera_params
    from fmtej_sim.presets import build_plant, preset_dict

    camera = Camera(camera_params(preset, seed=seed), build_plant(preset_dict('rig')).arm)
    return camera, camera.render_points(points)


def _hue(text):
    """An OpenCV hue in [0, 180) (half degrees), for argparse."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not 0.0 <= value < 180.0:
        raise argparse.ArgumentTypeError(f'{text} is not an OpenCV hue: 0 <= hue < 180 '
                                         '(half degrees: red 0, green 60, blue 120)')
    return value


def main(argv=None):
    ap = argparse.ArgumentParser(prog='fmtej-calibrate', description=__doc__.split('\n')[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument('--image', help='image file (png, jpg) of the reference markers')
    src.add_argument('--render', action='store_true',
                     help='calibrate from a frame of the simulated camera (fmtej_sim)')
    ap.add_argument('--points-file', help='YAML with points: [[x, y], ...] in m (default: the '
                    'built-in 6-marker target)')
    ap.add_argument('--hue', type=_hue, default=0.0,
                    help='reference marker hue (OpenCV hue units, 0 <= hue < 180)')
    ap.add_argument('--camera-matrix', help='K, 9 numbers row-major (px), to undistort')
    ap.add_argument('--distortion', help='OpenCV k1 k2 p1 p2 k3, to undistort')
    ap.add_argument('--camera-preset', default='rig', help='fmtej_sim camera preset (--render)')
    ap.add_argument('--seed', type=int, default=0, help='noise seed of the rendered frame')
    ap.add_argument('-o', '--output', required=True, help='calibration YAML to write')
    ap.add_argument('--save-image', help='also write the image used (with --render)')
    args = ap.parse_args(argv)
    try:
        return _run(args)
    except (VisionError, OSError) as exc:
        print(f'fmtej-calibrate: {exc}', file=sys.stderr)
        return 2


def _run(args):
    points = np.array(DEFAULT_TARGET)
    if args.points_file:
        with open(args.points_file) as f:
            points = np.asarray(yaml.safe_load(f)['points'], dtype=float).reshape(-1, 2)
    K = (np.array(_numbers(args.camera_matrix, 9, '--camera-matrix')).reshape(3, 3)
         if args.camera_matrix else None)
    D = np.array(_numbers(args.distortion, 5, '--distortion')) if args.distortion else None
    camera = None
    if args.render:
        camera, image = _render(args.camera_preset, points, args.seed)
        if K is None and D is None:
            K, D = camera.K, camera.D
        if args.save_image:
            cv2.imwrite(args.save_image, image)
    else:
        image = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if image is None:
            raise VisionError(f'cannot read {args.image} as an image')
    blobs = find_blobs(image, args.hue, DetectorConfig())
    pixels = np.array([[b.u, b.v] for b in blobs]).reshape(-1, 2)
    calib, order = match_references(pixels, points, camera_matrix=K, distortion=D,
                                    width=image.shape[1], height=image.shape[0])
    errors = reprojection_errors(calib, pixels[order], points)
    print(f'fmtej-calibrate: {len(points)} reference markers, image '
          f'{image.shape[1]}x{image.shape[0]}')
    print(f'reprojection error: RMS {calib.reprojection_error_px:.4f} px, max '
          f'{errors.max():.4f} px')
    source = f'a rendered frame ({args.camera_preset})' if args.render else args.image
    comment = f'fmtej-calibrate from {source}, {len(points)} reference markers'
    if camera is not None:
        # The fitted mapping against the true one over the reachable disc.
        rng = np.random.default_rng(1)
        r = 0.8 * np.sqrt(rng.uniform(0, 1, 2000))
        a = rng.uniform(-math.pi, math.pi, 2000)
        truth = np.column_stack([r * np.cos(a), r * np.sin(a)])
        mapped = calib.pixel_to_plane(camera.project(truth))
        err = np.linalg.norm(mapped - truth, axis=1) * 1e3
        print(f'mapping error over the reachable disc (0.8 m): RMS '
              f'{np.sqrt(np.mean(err ** 2)):.3f} mm, max {err.max():.3f} mm')
    write_calibration(args.output, calib, comment)
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
