"""
fmtej-bench-vision: accuracy and speed of the vision pipeline on rendered frames.

    fmtej-bench-vision [--frames 2000] [--preset rig] [--seed 0]

Renders frames of the simulated rig camera (fmtej_sim.camera, 640x480) at random joint angles
over the workspace (shoulder over the full turn, elbow within +-``--elbow-limit``) and random
rates up to ``--max-rate`` (motion blur over the exposure), with sensor noise, defocus blur and
lighting changes (per-frame gain jitter, a left-right gradient); calibrates from a rendered
target frame with fmtej-calibrate-sim's procedure; then runs detection + angles on every frame
and prints the shoulder and elbow RMS / max error (deg), the detection rate with the refusals
by reason, and the processing time per frame (one process; OpenCV's own threads as set by
``--threads``).
"""

import argparse
from collections.abc import Mapping
import math
import sys
import time
from typing import Any

import cv2
from fmtej_sim.calibrate_sim import rig_camera
from fmtej_sim.camera import Camera
from fmtej_vision.angles import ArmGeometry, wrap_angle
from fmtej_vision.calibrate import calibrate_image, DEFAULT_TARGET
from fmtej_vision.errors import FrameRejected
from fmtej_vision.pipeline import VisionPipeline
import numpy as np

# The benchmark's image degradations on top of the camera preset.
CONDITIONS = {'noise_sigma': 2.0, 'blur_sigma_px': 0.7, 'motion_blur': True, 'gain_jitter': 0.08,
              'lighting_gradient': 0.2}


def simulated_setup(preset: str = 'rig', seed: int = 0,
                    **changes: Any) -> tuple[Camera, VisionPipeline]:
    """
    (camera, pipeline): a simulated camera and a pipeline calibrated from its target frame.

    The calibration takes the same steps as ``fmtej-calibrate-sim``.
    """
    camera = rig_camera(preset, seed, **changes)
    calib = calibrate_image(camera.render_points(DEFAULT_TARGET), np.array(DEFAULT_TARGET), 0.0,
                            camera.K, camera.D, log=lambda _line: None)
    return camera, VisionPipeline(calib, ArmGeometry(camera.lengths))


def run_benchmark(frames: int = 2000, preset: str = 'rig', seed: int = 0,
                  elbow_limit: float = 3.0, max_rate: float = 3.0,
                  conditions: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Figures of the benchmark as a dict (errors in rad, times in s); see the module doc."""
    camera, pipeline = simulated_setup(preset, seed, **(CONDITIONS if conditions is None
                                                        else conditions))
    rng = np.random.default_rng(seed + 1)
    errors, spent, rendering = [], 0.0, 0.0
    refused: dict[str, int] = {}
    fractions: list[float] = []
    cpu = 0.0
    for _ in range(frames):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-elbow_limit, elbow_limit)])
        qd = rng.uniform(-max_rate, max_rate, 2)
        t0 = time.perf_counter()
        image = camera.render(q, qd)
        t1 = time.perf_counter()
        c1 = time.process_time()
        try:
            m = pipeline.measure(image)
        except FrameRejected as exc:
            refused[exc.reason] = refused.get(exc.reason, 0) + 1
            m = None
        spent += time.perf_counter() - t1
        cpu += time.process_time() - c1
        rendering += t1 - t0
        if m is None:
            continue
        errors.append([wrap_angle(m.q[0] - q[0]), wrap_angle(m.q[1] - q[1])])
        fractions.extend(m.area_fractions)
    e = np.array(errors).reshape(-1, 2)
    return {'frames': frames, 'accepted': len(e), 'refused': refused,
            'rms': np.sqrt(np.mean(e ** 2, axis=0)) if len(e) else np.full(2, np.nan),
            'max': np.max(np.abs(e), axis=0) if len(e) else np.full(2, np.nan),
            'seconds_per_frame': spent / frames, 'cpu_seconds_per_frame': cpu / frames,
            'render_seconds_per_frame': rendering / frames,
            'width': camera.params.width, 'height': camera.params.height,
            'area_fractions': np.array(fractions),
            'min_area_fraction': pipeline.min_area_fraction}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='fmtej-bench-vision',
                                 description=__doc__.strip().split('\n')[0])
    ap.add_argument('--frames', type=int, default=2000)
    ap.add_argument('--preset', default='rig', help='fmtej_sim camera preset')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--elbow-limit', type=float, default=3.0,
                    help='elbow range +- (rad); beyond ~3.02 rad the tip touches the base')
    ap.add_argument('--max-rate', type=float, default=3.0, help='joint rates up to (rad/s)')
    ap.add_argument('--threads', type=int, default=1, help='OpenCV threads (1: one core)')
    args = ap.parse_args(argv)
    cv2.setNumThreads(args.threads)
    r = run_benchmark(args.frames, args.preset, args.seed, args.elbow_limit, args.max_rate)
    rms, mx = np.degrees(r['rms']), np.degrees(r['max'])
    print(f'fmtej-bench-vision: {r["frames"]} frames {r["width"]}x{r["height"]}, preset '
          f'{args.preset}, noise {CONDITIONS["noise_sigma"]} DN, defocus '
          f'{CONDITIONS["blur_sigma_px"]} px, motion blur up to {args.max_rate} rad/s, gain '
          f'jitter {CONDITIONS["gain_jitter"]}, gradient {CONDITIONS["lighting_gradient"]}, '
          f'elbow within +-{args.elbow_limit} rad, OpenCV threads {args.threads}')
    refused = ', '.join(f'{k} {v}' for k, v in sorted(r['refused'].items())) or 'none'
    print(f'detection rate: {r["accepted"] / r["frames"]:.4f} ({r["accepted"]}/{r["frames"]}; '
          f'refused: {refused})')
    print(f'shoulder error: RMS {rms[0]:.4f} deg, max {mx[0]:.4f} deg')
    print(f'elbow error:    RMS {rms[1]:.4f} deg, max {mx[1]:.4f} deg')
    f = r['area_fractions']
    if len(f):
        print(f'marker area / disc area: min {f.min():.3f}, median {np.median(f):.3f}, max '
              f'{f.max():.3f} (min_area_fraction {r["min_area_fraction"]:.2f})')
    print(f'detection + angles: {1e3 * r["seconds_per_frame"]:.3f} ms/frame wall = '
          f'{1.0 / r["seconds_per_frame"]:.0f} frames/s; CPU time '
          f'{1e3 * r["cpu_seconds_per_frame"]:.3f} ms/frame = '
          f'{1.0 / r["cpu_seconds_per_frame"]:.0f} frames/s (rendering '
          f'{1e3 * r["render_seconds_per_frame"]:.2f} ms/frame, not counted)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
