"""
Planar calibration: image pixels -> work-plane metres (pure: numpy + OpenCV + PyYAML).

The markers move in one plane, so a homography H (3, 3) maps undistorted pixels to the plane:
``[x, y, 1] ~ H [u, v, 1]``. It is fitted (:func:`fit_calibration`, ``cv2.findHomography``)
from >= 4 pixels of reference markers at known work-plane positions (the arm's base frame:
origin at the shoulder axis, x along the shoulder's zero angle). With a lens model (camera
matrix K and OpenCV distortion D, e.g. from a CameraInfo) pixels are undistorted first.

When the reference markers all look alike, :func:`match_references` finds which pixel is
which reference by trying every assignment (5..7 points) and keeping the one with the smallest
reprojection error, if it is unambiguous.

The calibration file is a ROS 2 parameter file keyed by the vision node's name, so the file
``fmtej-calibrate`` writes is also a ``--params-file`` of the node.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
import itertools
import math
from pathlib import Path
from typing import Any

import cv2
from fmtej_vision.errors import CalibrationError
import numpy as np
import numpy.typing as npt
import yaml

NODE_NAME = 'fmtej_vision'


@dataclass(frozen=True)
class Calibration:
    """
    Pixel -> work-plane mapping.

    :param homography: H (3, 3), undistorted pixel (u, v, 1) -> plane (x, y, 1) in m.
    :param camera_matrix: K (3, 3) pixels, used with ``distortion`` to undistort pixels.
    :param distortion: OpenCV distortion (5,) k1, k2, p1, p2, k3; all zero: no undistortion.
    :param width, height: image size the calibration belongs to (pixels; 0: any).
    :param reprojection_error_px: RMS reprojection error of the fit (pixels), nan if unknown.
    """

    homography: np.ndarray
    camera_matrix: np.ndarray = None
    distortion: np.ndarray = None
    width: int = 0
    height: int = 0
    reprojection_error_px: float = math.nan
    _inverse: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        H = np.asarray(self.homography, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-300:
            raise CalibrationError('the homography must be 9 finite numbers of an invertible '
                                   '3x3 matrix (row-major): recalibrate with fmtej-calibrate')
        object.__setattr__(self, 'homography', H / H[2, 2] if H[2, 2] != 0 else H)
        object.__setattr__(self, '_inverse', np.linalg.inv(self.homography))
        K = None if self.camera_matrix is None else np.asarray(self.camera_matrix,
                                                               float).reshape(3, 3)
        D = None if self.distortion is None else np.asarray(self.distortion, float).ravel()
        if D is not None and D.size not in (4, 5, 8):
            raise CalibrationError(f'distortion needs 4, 5 or 8 OpenCV coefficients, got '
                                   f'{D.size}')
        if D is not None and np.any(D != 0.0) and K is None:
            raise CalibrationError('undistortion needs the camera matrix as well: give '
                                   'camera_matrix (9 numbers, row-major) with distortion')
        if K is not None and (not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0):
            raise CalibrationError('camera_matrix must be finite with fx, fy > 0')
        object.__setattr__(self, 'camera_matrix', K)
        object.__setattr__(self, 'distortion', D)
        if self.width < 0 or self.height < 0:
            raise CalibrationError('width and height must be >= 0 (0: any size)')

    @property
    def undistorts(self) -> bool:
        return self.distortion is not None and bool(np.any(self.distortion != 0.0))

    def undistort(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Undistorted pixels (N, 2) of observed pixels (N, 2)."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.undistorts:
            return px
        return cv2.undistortPoints(px.reshape(-1, 1, 2), self.camera_matrix, self.distortion,
                                   None, None, self.camera_matrix,
                                   (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40,
                                    1e-9)).reshape(-1, 2)

    def pixel_to_plane(self, pixels: npt.ArrayLike) -> np.ndarray:
        """Work-plane points (N, 2) m of observed pixels (N, 2)."""
        px = self.undistort(pixels)
        h = px @ self.homography[:, :2].T + self.homography[:, 2]
        return h[:, :2] / h[:, 2:3]

    def plane_to_pixel(self, points_xy: npt.ArrayLike) -> np.ndarray:
        """Observed pixels (N, 2) of work-plane points (N, 2) m (the lens model applied)."""
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        h = pts @ self._inverse[:, :2].T + self._inverse[:, 2]
        ideal = h[:, :2] / h[:, 2:3]
        if not self.undistorts:
            return ideal
        K = self.camera_matrix
        norm = np.column_stack([(ideal[:, 0] - K[0, 2]) / K[0, 0],
                                (ideal[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(ideal))])
        px, _ = cv2.projectPoints(norm, np.zeros(3), np.zeros(3), K, self.distortion)
        return px.reshape(-1, 2)

    def scale_m_per_px(self, pixels: npt.ArrayLike) -> np.ndarray:
        """
        Return the work-plane metres per pixel (N,) near each of the pixels (N, 2).

        Each value is the mean of the two image axes.
        """
        p = np.asarray(pixels, float).reshape(-1, 2)
        pts = self.pixel_to_plane(np.vstack([p, p + [1.0, 0.0], p + [0.0, 1.0]]))
        n = len(p)
        return 0.5 * (np.linalg.norm(pts[n:2 * n] - pts[:n], axis=1) +
                      np.linalg.norm(pts[2 * n:] - pts[:n], axis=1))


def camera_pose(calibration: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """
    Return where the camera is: (R, c) in the work plane's frame.

    R (3, 3) turns the camera's optical frame (x right, y down, z along the view) into the
    plane's frame and c (3,) is the camera centre (m), both from the homography and the
    camera matrix K: ``H^-1 ~ K [r1 r2 t]`` for a plane at z = 0 (Zhang's decomposition,
    the rotation made orthonormal by SVD), with the sign that puts the camera above the plane
    (z > 0: the plane's x, y and z = x cross y as the arm's base frame has them).

    :raises CalibrationError: without a camera matrix.
    """
    K = calibration.camera_matrix
    if K is None:
        raise CalibrationError('the camera pose needs the camera matrix K (camera_matrix, '
                               'or camera_info with use_camera_info)')
    M = np.linalg.inv(K) @ np.linalg.inv(calibration.homography)
    scale = 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    for sign in (1.0, -1.0):
        r1, r2, t = (sign * scale * M[:, k] for k in range(3))
        u, _, vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
        R_cw = u @ vt                           # plane -> camera, the nearest rotation
        if np.linalg.det(R_cw) < 0:
            continue
        centre = -R_cw.T @ t
        if centre[2] > 0:
            return R_cw.T, centre
    raise CalibrationError('the homography puts the camera below the work plane: check the '
                           "reference points' coordinates (x, y in the arm's base frame)")


def quaternion_from_matrix(R: npt.ArrayLike) -> tuple[float, float, float, float]:
    """Return the unit quaternion (x, y, z, w) of the rotation matrix R (3, 3)."""
    m = np.asarray(R, dtype=float)
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0,
                      m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0,
                      m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0,
                      m[1, 0] - m[0, 1])
    return (x, y, z, w)


def reprojection_errors(calibration: Calibration, pixels: npt.ArrayLike,
                        points_xy: npt.ArrayLike) -> np.ndarray:
    """Per-point reprojection error (N,) in pixels of references at points_xy (N, 2) m."""
    predicted = calibration.plane_to_pixel(points_xy)
    return np.linalg.norm(predicted - np.asarray(pixels, float).reshape(-1, 2), axis=1)


def fit_calibration(pixels: npt.ArrayLike, points_xy: npt.ArrayLike,
                    camera_matrix: npt.ArrayLike | None = None,
                    distortion: npt.ArrayLike | None = None, width: int = 0,
                    height: int = 0) -> Calibration:
    """
    Fit the homography from observed pixels (N, 2) of references at points_xy (N, 2) m.

    :raises CalibrationError: fewer than 4 pairs, or points that fix no homography (three on a
        line among four, all on a line).
    """
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    if len(px) != len(pts):
        raise CalibrationError(f'{len(px)} pixels for {len(pts)} reference points: give one '
                               'pixel per reference')
    if len(px) < 4:
        raise CalibrationError(f'a planar calibration needs >= 4 reference points, got '
                               f'{len(px)}')
    if not (np.all(np.isfinite(px)) and np.all(np.isfinite(pts))):
        raise CalibrationError('reference pixels and points must be finite')
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[-1] < 1e-6 * max(sv[0], 1e-12):
        raise CalibrationError('the reference points lie on a line: spread them over the '
                               'work plane (no three of four collinear)')
    staged = Calibration(np.eye(3), camera_matrix, distortion, width, height)
    ideal = staged.undistort(px)
    H, _ = cv2.findHomography(ideal, pts, 0)
    if H is None:
        raise CalibrationError('no homography fits these points: check that no three of the '
                               'reference points are collinear')
    calib = Calibration(H, camera_matrix, distortion, width, height)
    with np.errstate(divide='ignore', invalid='ignore'):
        rms = float(np.sqrt(np.mean(reprojection_errors(calib, px, pts) ** 2)))
    if not math.isfinite(rms):
        raise CalibrationError('the fitted homography sends a reference point to infinity: '
                               'the pixels and points do not belong together')
    return Calibration(H, camera_matrix, distortion, width, height, rms)


def match_references(pixels: npt.ArrayLike, points_xy: npt.ArrayLike, max_rms_px: float = 2.0,
                     margin: float = 5.0, **calib_args: Any) -> tuple[Calibration, list[int]]:
    """
    Which pixel shows which reference: the assignment with the least RMS reprojection error.

    :param pixels: detected pixels (N, 2), any order; points_xy the references (N, 2) m.
    :param max_rms_px: the best assignment must reproject within this RMS (pixels).
    :param margin: the second-best assignment's RMS must be at least ``margin`` times worse.
    :returns: (calibration, order) with ``pixels[order[i]]`` the image of ``points_xy[i]``.
    :raises CalibrationError: wrong count, or no unambiguous assignment (a too symmetric target).
    """
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    if len(px) != len(pts):
        raise CalibrationError(f'found {len(px)} reference markers in the image but {len(pts)} '
                               'are configured: check the target and the thresholds')
    if not 5 <= len(pts) <= 7:
        raise CalibrationError('matching unlabelled markers needs 5 to 7 reference points '
                               '(with 4, every assignment fits exactly)')
    results = []
    for order in itertools.permutations(range(len(px))):
        try:
            calib = fit_calibration(px[list(order)], pts, **calib_args)
        except CalibrationError:
            continue
        results.append((calib.reprojection_error_px, order, calib))
    results.sort(key=lambda r: r[0])
    if not results:
        raise CalibrationError('no assignment of the markers gives a homography')
    best = results[0]
    if best[0] > max_rms_px:
        raise CalibrationError(f'the best assignment reprojects with {best[0]:.2f} px RMS > '
                               f'{max_rms_px} px: the reference positions do not match the '
                               'image')
    if len(results) > 1 and results[1][0] < margin * max(best[0], 1e-3):
        raise CalibrationError(f'two assignments fit about equally ({best[0]:.3f} and '
                               f'{results[1][0]:.3f} px): make the target asymmetric')
    return best[2], list(best[1])


def calibration_parameters(calib: Calibration) -> dict[str, Any]:
    """Return the node parameters (dict) that carry a calibration."""
    params = {'homography': [float(v) for v in calib.homography.ravel()],
              'image_width': int(calib.width), 'image_height': int(calib.height)}
    if calib.camera_matrix is not None:
        params['camera_matrix'] = [float(v) for v in calib.camera_matrix.ravel()]
    if calib.distortion is not None:
        params['distortion'] = [float(v) for v in calib.distortion.ravel()]
    return params


def write_calibration(path: str | Path, calib: Calibration, comment: str = '',
                      node_name: str = NODE_NAME) -> None:
    """Write a calibration as a ROS 2 parameter file keyed by ``node_name``."""
    doc = {node_name: {'ros__parameters': calibration_parameters(calib)}}
    header = ''.join(f'# {line}\n' for line in comment.splitlines())
    if math.isfinite(calib.reprojection_error_px):
        header += f'# RMS reprojection error: {calib.reprojection_error_px:.4f} px\n'
    with open(path, 'w') as f:
        f.write(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def calibration_from_parameters(params: Mapping[str, Any]) -> Calibration:
    """
    Make a :class:`Calibration` from a dict of node parameters.

    The parameters used: homography, camera_matrix, distortion, image_width, image_height.
    """
    if 'homography' not in params:
        raise CalibrationError('no homography in the calibration parameters: run '
                               'fmtej-calibrate or set the homography parameter')
    if len(params['homography']) != 9:
        raise CalibrationError(f'homography needs 9 numbers (row-major 3x3), got '
                               f'{len(params["homography"])}')
    K = params.get('camera_matrix')
    D = params.get('distortion')
    if K is not None and len(K) != 9:
        raise CalibrationError(f'camera_matrix needs 9 numbers (row-major 3x3), got {len(K)}')
    return Calibration(params['homography'], K if K else None, D if D else None,
                       int(params.get('image_width', 0)), int(params.get('image_height', 0)))


def read_calibration(path: str | Path, node_name: str = NODE_NAME) -> Calibration:
    """
    Read a calibration file written by :func:`write_calibration`.

    Any parameter file of the node that has a homography is read as well.
    """
    with open(path) as f:
        doc = yaml.safe_load(f)
    try:
        params = doc[node_name]['ros__parameters']
    except (KeyError, TypeError):
        raise CalibrationError(f'{path} is not a parameter file of {node_name}: it needs '
                               f'{node_name}: ros__parameters: homography: [...]') from None
    return calibration_from_parameters(params)
