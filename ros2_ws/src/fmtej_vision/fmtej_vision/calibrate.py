"""
fmtej-calibrate: the planar calibration YAML from one image of reference markers.

    fmtej-calibrate --image target.png --points-file target.yaml -o calibration.yaml

The reference markers are discs of one colour (``--hue``, OpenCV 0..179; red by default) at
known work-plane positions in the arm's base frame (m): 5 to 7 of them in an asymmetric layout,
which pixel shows which reference is then found by the least reprojection error (see
:func:`fmtej_vision.calibration.match_references`). ``--points-file`` is YAML with
``points: [[x, y], ...]``. With ``--camera-matrix`` and ``--distortion`` the pixels are
undistorted before the homography is fitted.

The output is a parameter file of the vision node (``--params-file``). Prints the RMS and
maximum reprojection error in pixels. ``fmtej-calibrate-sim`` (fmtej_sim) runs the same steps
on a frame of the simulated rig camera and also prints the mapping's error against the
camera's true geometry; this package does not depend on the simulator.
"""

import argparse
from collections.abc import Callable
import sys

import cv2
from fmtej_vision.calibration import (Calibration, match_references, reprojection_errors,
                                      write_calibration)
from fmtej_vision.detection import DetectorConfig, find_blobs
from fmtej_vision.errors import VisionError
import numpy as np
import yaml

# An asymmetric target of 6 markers over the rig's work plane (m): no symmetry of the layout
# maps it onto itself, so the assignment is unique.
DEFAULT_TARGET = ((-0.7, -0.55), (0.75, -0.6), (0.65, 0.62), (-0.55, 0.5), (0.12, 0.06),
                  (0.35, -0.22))


def _numbers(text, count, name):
    values = [float(v) for v in text.replace(',', ' ').split()]
    if len(values) != count:
        raise VisionError(f'{name} needs {count} numbers, got {len(values)}')
    return values


def _hue(text):
    """Parse an OpenCV hue in [0, 180) (half degrees), for argparse."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not 0.0 <= value < 180.0:
        raise argparse.ArgumentTypeError(f'{text} is not an OpenCV hue: 0 <= hue < 180 '
                                         '(half degrees: red 0, green 60, blue 120)')
    return value


def common_arguments(ap: argparse.ArgumentParser) -> None:
    """Add the options of every calibration command: the target, the hue, the output."""
    ap.add_argument('--points-file', help='YAML with points: [[x, y], ...] in m (default: the '
                    'built-in 6-marker target)')
    ap.add_argument('--hue', type=_hue, default=0.0,
                    help='reference marker hue (OpenCV hue units, 0 <= hue < 180)')
    ap.add_argument('-o', '--output', required=True, help='calibration YAML to write')


def target_points(points_file: str | None) -> np.ndarray:
    """
    Return the reference markers' work-plane positions (m).

    They are the file's, or :data:`DEFAULT_TARGET`.
    """
    if not points_file:
        return np.array(DEFAULT_TARGET)
    with open(points_file) as f:
        return np.asarray(yaml.safe_load(f)['points'], dtype=float).reshape(-1, 2)


def calibrate_image(image: np.ndarray, points: np.ndarray, hue: float,
                    camera_matrix: np.ndarray | None = None, distortion: np.ndarray | None = None,
                    log: Callable[[str], object] = print) -> Calibration:
    """
    Calibrate from one BGR image of the markers at ``points`` (m).

    Prints the reprojection errors and returns the
    :class:`fmtej_vision.calibration.Calibration`.
    """
    blobs = find_blobs(image, hue, DetectorConfig())
    pixels = np.array([[b.u, b.v] for b in blobs]).reshape(-1, 2)
    calib, order = match_references(pixels, points, camera_matrix=camera_matrix,
                                    distortion=distortion, width=image.shape[1],
                                    height=image.shape[0])
    errors = reprojection_errors(calib, pixels[order], points)
    log(f'fmtej-calibrate: {len(points)} reference markers, image '
        f'{image.shape[1]}x{image.shape[0]}')
    log(f'reprojection error: RMS {calib.reprojection_error_px:.4f} px, max '
        f'{errors.max():.4f} px')
    return calib


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='fmtej-calibrate',
                                 description=__doc__.strip().split('\n')[0])
    ap.add_argument('--image', required=True,
                    help='image file (png, jpg) of the reference markers')
    common_arguments(ap)
    ap.add_argument('--camera-matrix', help='K, 9 numbers row-major (px), to undistort')
    ap.add_argument('--distortion', help='OpenCV k1 k2 p1 p2 k3, to undistort')
    args = ap.parse_args(argv)
    try:
        return _run(args)
    except (VisionError, OSError) as exc:
        print(f'fmtej-calibrate: {exc}', file=sys.stderr)
        return 2


def _run(args):
    points = target_points(args.points_file)
    K = (np.array(_numbers(args.camera_matrix, 9, '--camera-matrix')).reshape(3, 3)
         if args.camera_matrix else None)
    D = np.array(_numbers(args.distortion, 5, '--distortion')) if args.distortion else None
    image = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if image is None:
        raise VisionError(f'cannot read {args.image} as an image')
    calib = calibrate_image(image, points, args.hue, K, D)
    write_calibration(args.output, calib,
                      f'fmtej-calibrate from {args.image}, {len(points)} reference markers')
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
