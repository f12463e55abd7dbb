"""
Synthetic camera over the planar arm: what the rig's overhead camera would see (issue #5).

Pure module (numpy + OpenCV, no rclpy). A :class:`Camera` is built once from a frozen
:class:`CameraParams` and a :class:`fmtej_controller.arm.PlanarArm` (the link lengths), then
:meth:`Camera.render` draws one BGR frame per call for the joint angles ``q`` (and rates ``qd``).

Geometry. The work plane is the arm's base frame (x, y in metres, z up, as
:func:`fmtej_controller.arm.forward_kinematics`); the markers lie in it (z = 0). The camera is a
pinhole at ``(x_m, y_m, height_m)`` looking straight down (+x to the right of the image and +y
up when ``yaw_rad`` = 0), then turned by ``yaw_rad`` about the vertical and tilted by
``pitch_rad`` / ``roll_rad`` about its own x / y axes. Intrinsics fx, fy, cx, cy (pixels) and the
OpenCV (Brown-Conrady) distortion k1, k2, p1, p2, k3.

Picture. A grey background, both links as light-grey bars (no colour: chroma 0), and three
coloured discs of ``marker_radius_m``: base (blue), elbow (green), tip (red), drawn with exact
area coverage per pixel so the coverage-weighted centroid of a disc is its centre. Then, in the
order a camera forms an image: motion blur (the markers are averaged over the exposure, the
joints moving at ``qd``; ``q`` is the state at mid-exposure), lens distortion (the ideal
picture, drawn on a canvas large enough for what the lens sees, is remapped), occlusion
rectangles (in image pixels), lighting gain (global, per-frame jitter and a left-right
gradient), defocus blur and sensor noise (Gaussian, seeded). :meth:`Camera.marker_pixels` gives
the exact pixel of each marker centre in the rendered (distorted) image for tests.

Timing: ``fps`` and ``latency_s`` (mid-exposure to the image's arrival) are carried for the
node that publishes the frames; :meth:`render` draws the state it is given.
"""

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
import math
from typing import Any, Self

import cv2
import numpy as np
import numpy.typing as npt

MARKER_NAMES = ('base', 'elbow', 'tip')
# BGR colours of the markers (saturated, so chroma = max - min channel is high; the links and
# the background are grey, chroma 0). OpenCV hues (0..179): blue 120, green 60, red 0.
MARKER_COLOURS = {'base': (230, 40, 0), 'elbow': (0, 200, 30), 'tip': (20, 10, 230)}
BACKGROUND_GREY = 80
LINK_GREY = 165


class CameraConfigError(ValueError):
    """Camera parameters that describe no usable camera; the message says what to change."""


@dataclass(frozen=True)
class CameraParams:
    """
    The synthetic camera.

    :param width, height: image size (pixels).
    :param fx, fy, cx, cy: pinhole intrinsics (pixels).
    :param k1, k2, p1, p2, k3: OpenCV lens distortion coefficients (0: ideal lens).
    :param height_m: camera centre above the work plane (m).
    :param x_m, y_m: camera centre's position over the work plane, arm base frame (m).
    :param yaw_rad: rotation of the image about the vertical (rad).
    :param pitch_rad, roll_rad: tilt of the optical axis about the camera's x and y axes (rad).
    :param fps: frame rate (Hz); the node's publishing rate.
    :param exposure_s: exposure time (s), the motion-blur window; <= 1 / fps.
    :param latency_s: delay from mid-exposure to the frame's arrival (s).
    :param noise_sigma: sensor noise standard deviation (grey levels, 0..255 scale).
    :param motion_blur: average the markers over the exposure when qd is given.
    :param blur_sigma_px: defocus blur, Gaussian sigma (pixels, 0: sharp).
    :param lighting_gain: global brightness gain (1: nominal).
    :param gain_jitter: relative standard deviation of a per-frame random gain change.
    :param lighting_gradient: relative gain change from the left to the right image edge.
    :param occlusions: rectangles (u0, v0, u1, v1) in pixels painted dark over the scene.
    :param marker_radius_m: radius of the marker discs (m).
    :param link_width_m: width of the drawn link bars (m).
    :param seed: seed of the noise and the gain jitter.
    """

    width: int = 640
    height: int = 480
    fx: float = 430.0
    fy: float = 430.0
    cx: float = 319.5
    cy: float = 239.5
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    height_m: float = 1.5
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    fps: float = 60.0
    exposure_s: float = 0.004
    latency_s: float = 0.01
    noise_sigma: float = 2.0
    motion_blur: bool = True
    blur_sigma_px: float = 0.7
    lighting_gain: float = 1.0
    gain_jitter: float = 0.0
    lighting_gradient: float = 0.0
    occlusions: tuple = ()
    marker_radius_m: float = 0.02
    link_width_m: float = 0.025
    seed: int = 0

    def __post_init__(self):
        for name in ('width', 'height', 'seed'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise CameraConfigError(f'{name} must be an integer, got {value!r}')
        if not (16 <= self.width <= 8192 and 16 <= self.height <= 8192):
            raise CameraConfigError(f'image size {self.width}x{self.height} out of 16..8192')
        numbers = [f.name for f in fields(self)
                   if f.name not in ('width', 'height', 'seed', 'occlusions', 'motion_blur')]
        for name in numbers:
            if not math.isfinite(float(getattr(self, name))):
                raise CameraConfigError(f'{name} must be finite, got {getattr(self, name)}')
        if self.fx <= 0 or self.fy <= 0:
            raise CameraConfigError('focal lengths fx, fy must be > 0 pixels')
        if self.height_m <= 0:
            raise CameraConfigError('height_m (camera above the work plane) must be > 0 m')
        if not 1.0 <= self.fps <= 1000.0:
            raise CameraConfigError(f'fps must be in 1..1000 Hz, got {self.fps}')
        if not 0.0 <= self.exposure_s <= 1.0 / self.fps:
            raise CameraConfigError(f'exposure_s must be in 0..1/fps = {1.0 / self.fps:g} s')
        for name in ('latency_s', 'noise_sigma', 'blur_sigma_px', 'gain_jitter'):
            if getattr(self, name) < 0:
                raise CameraConfigError(f'{name} must be >= 0, got {getattr(self, name)}')
        if self.lighting_gain <= 0 or abs(self.lighting_gradient) >= 1.0:
            raise CameraConfigError('lighting_gain must be > 0 and |lighting_gradient| < 1')
        if self.marker_radius_m <= 0 or self.link_width_m < 0:
            raise CameraConfigError('marker_radius_m must be > 0 and link_width_m >= 0')
        occ = tuple(tuple(float(v) for v in r) for r in self.occlusions)
        if any(len(r) != 4 or r[2] <= r[0] or r[3] <= r[1] for r in occ):
            raise CameraConfigError('each occlusion is (u0, v0, u1, v1) pixels with u1 > u0, '
                                    'v1 > v0')
        object.__setattr__(self, 'occlusions', occ)

    @property
    def camera_matrix(self) -> np.ndarray:
        """K (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """Return the OpenCV distortion vector (5,) = k1, k2, p1, p2, k3."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    def with_changes(self, **changes: Any) -> Self:
        return replace(self, **changes)


# Presets: the rig's camera at 640x480 over the 0.4 m + 0.4 m arm. From 1.5 m with fx = 430 px
# the image spans +-1.12 m by +-0.84 m, the whole reachable disc (0.8 m) plus its markers:
# 287 px/m, a link is 115 px long, a marker 5.7 px in radius.
CAMERA_PRESETS = {
    'rig': {},
    'rig_fast': {'fps': 120.0, 'exposure_s': 0.002, 'latency_s': 0.005},
    'ideal': {'noise_sigma': 0.0, 'blur_sigma_px': 0.0, 'motion_blur': False},
    'rig_distorted': {'k1': -0.12, 'k2': 0.03, 'p1': 0.0005, 'p2': -0.0003,
                      'pitch_rad': 0.03, 'roll_rad': -0.02, 'yaw_rad': 0.05},
}


def camera_params(preset: str = 'rig', **changes: Any) -> CameraParams:
    """:class:`CameraParams` of a preset of :data:`CAMERA_PRESETS`, with field overrides."""
    if preset not in CAMERA_PRESETS:
        raise CameraConfigError(f'unknown camera preset {preset!r}; choose one of '
                                f'{tuple(CAMERA_PRESETS)}')
    return CameraParams(**dict(CAMERA_PRESETS[preset], **changes))


def _rotation(yaw, pitch, roll):
    """Camera axes in the world (3, 3): columns x_c, y_c, z_c."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    cp, sp = math.cos(pitch), math.sin(pitch)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    cr, sr = math.cos(roll), math.sin(roll)
    Ry = np.array([[cr, 0.0, sr], [0.0, 1.0, 0.0], [-sr, 0.0, cr]])
    return Rz @ down @ Rx @ Ry


def marker_positions(lengths: Sequence[float], q: npt.ArrayLike) -> np.ndarray:
    """Work-plane positions (..., 3, 2) of base, elbow and tip (m) for angles q (..., 2) rad."""
    q = np.asarray(q, dtype=float)
    t1 = q[..., 0]
    t2 = q[..., 0] + q[..., 1]
    elbow = np.stack([lengths[0] * np.cos(t1), lengths[0] * np.sin(t1)], axis=-1)
    tip = elbow + np.stack([lengths[1] * np.cos(t2), lengths[1] * np.sin(t2)], axis=-1)
    return np.stack([np.zeros_like(elbow), elbow, tip], axis=-2)


class Camera:
    """
    Renders the arm as the camera sees it. Build once, call :meth:`render` per frame.

    :param params: :class:`CameraParams`.
    :param arm: :class:`fmtej_controller.arm.PlanarArm` with two links (its ``lengths``).
    """

    def __init__(self, params, arm):
        if len(arm.lengths) != 2:
            raise CameraConfigError(f'the camera draws a 2-link arm, got {len(arm.lengths)} '
                                    'links')
        self.params = p = params
        self.lengths = tuple(float(v) for v in arm.lengths)
        self.K = p.camera_matrix
        self.D = p.distortion
        R_wc = _rotation(p.yaw_rad, p.pitch_rad, p.roll_rad)
        centre = np.array([p.x_m, p.y_m, p.height_m])
        self._R = R_wc.T                      # world -> camera
        self._t = -R_wc.T @ centre
        self.rvec = cv2.Rodrigues(self._R)[0].ravel()
        self.tvec = self._t.copy()
        # Plane (x, y, 1) -> ideal pixel: K [r1 r2 t].
        H = self.K @ np.column_stack([self._R[:, 0], self._R[:, 1], self._t])
        self._H_plane_to_ideal = H / H[2, 2]
        self._rng = np.random.default_rng(p.seed)
        self._distorted = bool(np.any(self.D != 0.0))
        self._occlusion_boxes = [tuple(int(round(v)) for v in r) for r in p.occlusions]
        # The ideal (undistorted) picture is drawn on a canvas at self._offset, large enough
        # for every pixel the lens maps into the image (barrel distortion sees beyond the
        # ideal frame), then remapped.
        self._offset = np.zeros(2)
        canvas = (p.height, p.width)
        if self._distorted:
            # For each pixel of the distorted image, the ideal pixel it shows.
            u, v = np.meshgrid(np.arange(p.width, dtype=np.float32),
                               np.arange(p.height, dtype=np.float32))
            pts = np.stack([u.ravel(), v.ravel()], axis=-1).reshape(-1, 1, 2)
            ideal = cv2.undistortPoints(
                pts, self.K, self.D, None, None, self.K,
                (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-6)).reshape(
                    p.height, p.width, 2)
            lo = np.floor(ideal.reshape(-1, 2).min(axis=0)) - 2
            hi = np.ceil(ideal.reshape(-1, 2).max(axis=0)) + 2
            self._offset = np.maximum(-lo, 0.0)
            canvas = (int(max(hi[1], p.height) + self._offset[1]),
                      int(max(hi[0], p.width) + self._offset[0]))
            ideal = ideal + self._offset.astype(np.float32)
            self._map = cv2.convertMaps(ideal[..., 0].astype(np.float32),
                                        ideal[..., 1].astype(np.float32), cv2.CV_16SC2)
        self._background = np.full(canvas + (3,), BACKGROUND_GREY, np.uint8)
        # The frame's plain background (no arm), and lit by the gain ramp.
        self._plain = np.full((p.height, p.width, 3), BACKGROUND_GREY, np.uint8)
        self._gain_map = None
        if p.lighting_gradient != 0.0:
            ramp = 1.0 + p.lighting_gradient * (np.arange(p.width) / (p.width - 1) - 0.5)
            self._gain_map = np.repeat(np.tile(ramp.astype(np.float32), (p.height, 1))[
                ..., None], 3, axis=2)
            self._plain_lit = cv2.multiply(self._plain, self._gain_map, dtype=cv2.CV_8U)
        # Process only the part of the frame the arm can change (False: the whole frame, the
        # reference the tests compare with).
        self.roi = True
        self._noise = None
        if p.noise_sigma > 0:
            # A bank of two frames' worth of noise, read at a random offset per frame: fresh
            # Gaussian noise for 0.9 M values per frame would cost more than the rest.
            n = 2 * p.width * p.height * 3
            bank = np.rint(self._rng.normal(0.0, p.noise_sigma, n))
            self._noise_pos = np.clip(bank, 0, 255).astype(np.uint8)
            self._noise_neg = np.clip(-bank, 0, 255).astype(np.uint8)
            self._noise = n // 2

    # --- geometry ----------------------------------------------------------------------------

    @property
    def period_s(self) -> float:
        """Time between frames (s), 1 / fps."""
        return 1.0 / self.params.fps

    def camera_info_fields(self) -> dict[str, Any]:
        """
        Return the fields of a sensor_msgs/CameraInfo for this camera (plumb_bob model).

        They are dict(width, height, distortion_model, d, k, r, p).
        """
        K = self.K
        P = np.column_stack([K, np.zeros(3)])
        return {'width': self.params.width, 'height': self.params.height,
                'distortion_model': 'plumb_bob', 'd': [float(v) for v in self.D],
                'k': [float(v) for v in K.ravel()], 'r': [float(v) for v in np.eye(3).ravel()],
                'p': [float(v) for v in P.ravel()]}

    def plane_to_ideal_homography(self) -> np.ndarray:
        """H (3, 3) mapping work-plane (x, y, 1) in m to ideal (undistorted) pixels."""
        return self._H_plane_to_ideal.copy()

    def project(self, points_xy: npt.ArrayLike, distort: bool = True) -> np.ndarray:
        """Pixels (N, 2) of work-plane points (N, 2) m; ``distort``: through the lens model."""
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        obj = np.column_stack([pts, np.zeros(len(pts))])
        D = self.D if distort else np.zeros(5)
        px, _ = cv2.projectPoints(obj, self.rvec, self.tvec, self.K, D)
        return px.reshape(-1, 2)

    def marker_pixels(self, q: npt.ArrayLike) -> np.ndarray:
        """Exact pixels (3, 2) [u, v] of base, elbow, tip centres in the rendered image."""
        return self.project(marker_positions(self.lengths, q))

    def _ideal(self, points_xy):
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        h = np.column_stack([pts, np.ones(len(pts))]) @ self._H_plane_to_ideal.T
        return h[:, :2] / h[:, 2:3] + self._offset

    def _scale_px_per_m(self, point_xy):
        depth = (self._R @ np.array([point_xy[0], point_xy[1], 0.0]) + self._t)[2]
        return 0.5 * (self.params.fx + self.params.fy) / depth

    # --- drawing -----------------------------------------------------------------------------

    def _stamp_disc(self, img, centres, radius, colour):
        """Blend a disc of ``radius`` px, averaged over the centres (K, 2) px, into img."""
        h, w = img.shape[:2]
        lo = np.floor(centres.min(axis=0) - radius - 2).astype(int)
        hi = np.ceil(centres.max(axis=0) + radius + 2).astype(int)
        u0, v0 = max(lo[0], 0), max(lo[1], 0)
        u1, v1 = min(hi[0], w - 1), min(hi[1], h - 1)
        if u1 < u0 or v1 < v0:
            return
        uu = np.arange(u0, u1 + 1, dtype=float)
        vv = np.arange(v0, v1 + 1, dtype=float)
        cover = np.zeros((len(vv), len(uu)))
        for cu, cv in centres:
            du2 = (uu - cu) ** 2
            dv2 = (vv - cv) ** 2
            d = np.sqrt(dv2[:, None] + du2[None, :])
            # Area coverage of a pixel by the disc, to first order in the edge distance.
            cover += np.clip(radius + 0.5 - d, 0.0, 1.0)
        cover /= len(centres)
        patch = img[v0:v1 + 1, u0:u1 + 1].astype(float)
        a = cover[..., None]
        patch = patch * (1.0 - a) + np.asarray(colour, float) * a
        img[v0:v1 + 1, u0:u1 + 1] = np.rint(patch).astype(np.uint8)

    def _draw_markers(self, img, samples_xy, colours):
        """samples_xy (K, M, 2) work-plane positions over the exposure; colours M BGR."""
        K, M = samples_xy.shape[:2]
        ideal = self._ideal(samples_xy.reshape(-1, 2)).reshape(K, M, 2)
        mid = samples_xy[K // 2]
        for m in range(M):
            radius = self.params.marker_radius_m * self._scale_px_per_m(mid[m])
            self._stamp_disc(img, ideal[:, m], radius, colours[m])

    def _dirty_box(self, xy, extra_px):
        """
        (u0, v0, u1, v1): the output pixels that can differ from the plain background.

        They are the pixels for markers over the work-plane points xy (N, 2), plus extra_px around
        them. Outside it the frame is background (uniform, or the gain's linear ramp, which the
        defocus blur leaves as it is), so distortion, gain and blur are computed inside it only.
        """
        p = self.params
        if not self.roi:
            return 0, 0, p.width, p.height
        px = self.project(xy)
        margin = extra_px + 4 + math.ceil(4.0 * p.blur_sigma_px)
        if self._distorted:
            margin += 12            # a straight link bows under the lens
        lo = np.floor(px.min(axis=0) - margin).astype(int)
        hi = np.ceil(px.max(axis=0) + margin).astype(int) + 1
        boxes = [(lo[0], lo[1], hi[0], hi[1])]
        k = 2 + math.ceil(4.0 * p.blur_sigma_px)
        boxes += [(u0 - k, v0 - k, u1 + k + 1, v1 + k + 1)
                  for u0, v0, u1, v1 in self._occlusion_boxes]
        u0, v0 = max(min(b[0] for b in boxes), 0), max(min(b[1] for b in boxes), 0)
        u1 = min(max(b[2] for b in boxes), p.width)
        v1 = min(max(b[3] for b in boxes), p.height)
        return u0, v0, max(u1, u0), max(v1, v0)

    def _finish(self, canvas, box):
        p = self.params
        u0, v0, u1, v1 = box
        if self._distorted:
            img = self._plain.copy()
            if u1 > u0 and v1 > v0:
                img[v0:v1, u0:u1] = cv2.remap(canvas, self._map[0][v0:v1, u0:u1],
                                              self._map[1][v0:v1, u0:u1], cv2.INTER_LINEAR,
                                              borderMode=cv2.BORDER_REPLICATE)
        else:
            img = canvas
        for r in self._occlusion_boxes:
            cv2.rectangle(img, r[:2], r[2:], (35, 35, 35), -1)
        if self._gain_map is not None:
            out = self._plain_lit.copy()
            out[v0:v1, u0:u1] = cv2.multiply(img[v0:v1, u0:u1], self._gain_map[v0:v1, u0:u1],
                                             dtype=cv2.CV_8U)
            img = out
        gain = p.lighting_gain
        if p.gain_jitter > 0:
            gain *= max(0.05, 1.0 + p.gain_jitter * self._rng.standard_normal())
        if gain != 1.0:
            img = cv2.convertScaleAbs(img, alpha=gain)
        if p.blur_sigma_px > 0 and u1 > u0 and v1 > v0:
            k = math.ceil(4.0 * p.blur_sigma_px)
            a0, b0 = max(u0 - k, 0), max(v0 - k, 0)
            a1, b1 = min(u1 + k, p.width), min(v1 + k, p.height)
            blurred = cv2.GaussianBlur(img[b0:b1, a0:a1], (0, 0), p.blur_sigma_px)
            img[v0:v1, u0:u1] = blurred[v0 - b0:v1 - b0, u0 - a0:u1 - a0]
        if self._noise is not None:
            size = img.size
            # The same offset for both halves: they are the two signs of one noise sample.
            k = int(self._rng.integers(0, self._noise))
            cv2.add(img, self._noise_pos[k:k + size].reshape(img.shape), dst=img)
            cv2.subtract(img, self._noise_neg[k:k + size].reshape(img.shape), dst=img)
        return img

    def _exposure_samples(self, q, qd):
        """Joint angles (K, 2) over the exposure, q at its middle."""
        p = self.params
        q = np.asarray(q, dtype=float).reshape(2)
        if qd is None or not p.motion_blur or p.exposure_s == 0.0:
            return q[None, :]
        qd = np.asarray(qd, dtype=float).reshape(2)
        # Sample so that the fastest marker moves under half a pixel between samples.
        reach = self.lengths[0] + self.lengths[1]
        travel = (abs(qd[0]) + abs(qd[1])) * reach * p.exposure_s
        travel_px = travel * self._scale_px_per_m((0.0, 0.0)) * 1.2
        count = int(min(64, max(1, math.ceil(travel_px / 0.5)))) | 1
        if count == 1:
            return q[None, :]
        t = np.linspace(-0.5, 0.5, count) * p.exposure_s
        return q[None, :] + t[:, None] * qd[None, :]

    def render(self, q: npt.ArrayLike, qd: npt.ArrayLike | None = None) -> np.ndarray:
        """
        One frame (height, width, 3) uint8 BGR of the arm at joint angles q (2,) rad.

        :param qd: joint rates (2,) rad/s for motion blur over ``exposure_s`` (q is the
            mid-exposure state); None: a still arm.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise CameraConfigError(f'render needs two finite joint angles, got {q!r}')
        img = self._background.copy()
        samples = self._exposure_samples(q, qd)
        xy = marker_positions(self.lengths, samples)          # (K, 3, 2)
        mid = self._ideal(xy[len(xy) // 2])
        width = int(round(self.params.link_width_m * self._scale_px_per_m((0.0, 0.0))))
        if width > 0:
            shift = 4
            pts = np.rint(mid * (1 << shift)).astype(int)
            for a, b in ((0, 1), (1, 2)):
                cv2.line(img, tuple(pts[a]), tuple(pts[b]), (LINK_GREY,) * 3, width,
                         cv2.LINE_AA, shift)
        self._draw_markers(img, xy, [MARKER_COLOURS[n] for n in MARKER_NAMES])
        extra = max(width, 2.0 * self.params.marker_radius_m * self._scale_px_per_m((0, 0)))
        return self._finish(img, self._dirty_box(xy.reshape(-1, 2), extra))

    def render_points(self, points_xy: npt.ArrayLike,
                      colour: tuple[int, int, int] = MARKER_COLOURS['tip']) -> np.ndarray:
        """
        Render a frame of reference markers (a calibration target) at work-plane points (N, 2) m.

        The markers are all of one BGR colour, with no arm: what ``fmtej-calibrate-sim`` calibrates
        from.
        """
        pts = np.asarray(points_xy, dtype=float).reshape(1, -1, 2)
        img = self._background.copy()
        self._draw_markers(img, pts, [colour] * pts.shape[1])
        extra = 2.0 * self.params.marker_radius_m * self._scale_px_per_m((0, 0))
        return self._finish(img, self._dirty_box(pts.reshape(-1, 2), extra))


def image_fields(frame: np.ndarray) -> dict[str, Any]:
    """
    Return the fields of a sensor_msgs/Image for a frame (H, W, 3) BGR or (H, W) grey uint8.

    They are dict(height, width, encoding, is_bigendian, step, data) with data as bytes.
    """
    frame = np.ascontiguousarray(frame)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3) or (
            frame.ndim == 3 and frame.shape[2] != 3):
        raise CameraConfigError('image_fields needs a uint8 (H, W, 3) BGR or (H, W) frame')
    channels = 1 if frame.ndim == 2 else 3
    return {'height': frame.shape[0], 'width': frame.shape[1],
            'encoding': 'mono8' if channels == 1 else 'bgr8', 'is_bigendian': 0,
            'step': frame.shape[1] * channels, 'data': frame.tobytes()}
