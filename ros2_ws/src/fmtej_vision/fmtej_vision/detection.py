"""
Colour-marker detection with sub-pixel centroids (pure: numpy + OpenCV, no rclpy).

Each marker is a saturated disc of its own hue (base, elbow, tip); the links and the
background are grey. Two passes per frame:

1. coarse: every ``coarse_step``-th pixel, HSV thresholds per marker hue (hue window with
   wrap-around at 180 for red, minimum saturation and value), connected components. A colour
   with no component of at least ``min_area_px`` is a *missing* marker, one with more than one
   such component an *extra* marker: the frame is refused, never guessed;
2. fine: in a full-resolution window around the component, the centroid weighted by chroma
   (max - min of B, G, R) above ``chroma_floor``, over the pixels whose hue is the marker's.
   Chroma is linear in the marker's coverage of a pixel over any grey surround (a grey adds
   the same to every channel), so the weighted centroid of an anti-aliased, blurred or
   motion-smeared disc is its centre (or the centre's mean over the exposure), whatever the
   grey level of the background or the link under it.
"""

from dataclasses import dataclass, replace

import cv2
from fmtej_vision.errors import FrameRejected, VisionError
import numpy as np


@dataclass(frozen=True)
class MarkerSpec:
    """
    One marker colour.

    ``name``, and ``hue`` in OpenCV units (0..179; blue 120, green 60, red 0).
    """

    name: str
    hue: float


DEFAULT_MARKERS = (MarkerSpec('base', 120.0), MarkerSpec('elbow', 60.0), MarkerSpec('tip', 0.0))


@dataclass(frozen=True)
class DetectorConfig:
    """
    Thresholds of :func:`detect_markers`.

    :param markers: the marker colours, in the order they are reported.
    :param hue_tolerance: half-width of each hue window (OpenCV hue units, 180 per turn).
    :param saturation_min, value_min: coarse-pass thresholds (0..255).
    :param min_area_px: smallest component that counts as a marker (full-resolution pixels).
    :param max_area_px: largest one (a bigger blob of a marker's colour is not a marker).
    :param coarse_step: pixel stride of the coarse pass (1: every pixel).
    :param chroma_floor: chroma (grey levels) subtracted in the fine pass; noise lives below.
    """

    markers: tuple = DEFAULT_MARKERS
    hue_tolerance: float = 12.0
    saturation_min: float = 90.0
    value_min: float = 50.0
    min_area_px: float = 12.0
    max_area_px: float = 800.0
    coarse_step: int = 3
    chroma_floor: float = 12.0

    def __post_init__(self):
        object.__setattr__(self, 'markers', tuple(self.markers))
        names = [m.name for m in self.markers]
        if not names or len(set(names)) != len(names):
            raise VisionError(f'marker names must be distinct and not empty, got {names}')
        if not 0.0 < self.hue_tolerance < 45.0:
            raise VisionError(f'hue_tolerance must be in (0, 45) hue units, got '
                              f'{self.hue_tolerance}')
        hues = sorted(m.hue % 180.0 for m in self.markers)
        gaps = [(b - a) for a, b in zip(hues, hues[1:] + [hues[0] + 180.0])]
        if len(hues) > 1 and min(gaps) <= 2.0 * self.hue_tolerance:
            raise VisionError(f'marker hues {hues} are closer than two hue_tolerance '
                              f'({2 * self.hue_tolerance}): their colours would be confused; '
                              'lower hue_tolerance or choose hues further apart')
        if not (0 <= self.saturation_min <= 255 and 0 <= self.value_min <= 255):
            raise VisionError('saturation_min and value_min must be in 0..255')
        if not 0 < self.min_area_px < self.max_area_px:
            raise VisionError('need 0 < min_area_px < max_area_px')
        if int(self.coarse_step) != self.coarse_step or not 1 <= self.coarse_step <= 4:
            raise VisionError(f'coarse_step must be an integer 1..4, got {self.coarse_step}')
        object.__setattr__(self, 'coarse_step', int(self.coarse_step))
        if not 0 <= self.chroma_floor < 128:
            raise VisionError('chroma_floor must be in 0..127 grey levels')


@dataclass(frozen=True)
class Blob:
    """
    A detected marker.

    Its centroid (u, v) in pixels, its chroma-weighted area (pixels of full coverage) and the
    number of coarse components its colour had.
    """

    name: str
    u: float
    v: float
    area_px: float


def _hue_ranges(hue, tol):
    lo, hi = hue - tol, hue + tol
    if lo < 0:
        return [(0.0, hi), (lo + 180.0, 179.0)]
    if hi > 179:
        return [(lo, 179.0), (0.0, hi - 180.0)]
    return [(lo, hi)]


class MarkerDetector:
    """:func:`detect_markers` with its thresholds prepared once."""

    def __init__(self, config=None):
        self.config = c = config if config is not None else DetectorConfig()
        self._coarse = []
        self._hue_lut = []
        for m in c.markers:
            bounds = [(np.array([lo, c.saturation_min, c.value_min]),
                       np.array([hi, 255.0, 255.0]))
                      for lo, hi in _hue_ranges(m.hue, c.hue_tolerance)]
            self._coarse.append(bounds)
            # Fine pass: a wider hue window (the edge pixels of a blurred disc keep its hue).
            hue = np.arange(180)
            dist = np.abs((hue - m.hue + 90.0) % 180.0 - 90.0)
            self._hue_lut.append(dist <= 1.5 * c.hue_tolerance)
        self._sv_lo = np.array([0.0, c.saturation_min, c.value_min])
        self._sv_hi = np.array([180.0, 255.0, 255.0])
        # Coarse hue -> marker index (-1: no marker's colour).
        self._label_lut = np.full(256, -1, np.int64)
        for k, m in enumerate(c.markers):
            hue = np.arange(180)
            self._label_lut[:180][np.abs((hue - m.hue + 90.0) % 180.0 - 90.0)
                                  <= c.hue_tolerance] = k
        # Largest extent of one marker's blob (pixels): a disc of max_area_px, smeared.
        self._max_extent = 2.0 * np.sqrt(c.max_area_px / np.pi) + 2 * c.coarse_step

    def detect(self, image: np.ndarray) -> dict[str, Blob]:
        """
        Blobs {name: :class:`Blob`} of every configured marker in a BGR frame (H, W, 3).

        :raises FrameRejected: a marker missing, or a marker colour seen more than once.
        """
        c = self.config
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise FrameRejected(f'the colour detector needs a (H, W, 3) uint8 BGR frame, got '
                                f'{image.dtype} {image.shape} (mono8 carries no marker hue: '
                                'publish bgr8 or rgb8)', 'encoding')
        s = c.coarse_step
        H, W = image.shape[:2]
        if min(H, W) < 8 * s:
            raise FrameRejected(f'a {W}x{H} frame is too small to hold the markers', 'size')
        small = (cv2.resize(image, (W // s, H // s), interpolation=cv2.INTER_NEAREST)
                 if s > 1 else image)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        # One mask of every saturated, bright-enough pixel; its few points are then sorted
        # by hue (a connected-components pass per colour would cost 3x more).
        mask = cv2.inRange(hsv, self._sv_lo, self._sv_hi)
        found = cv2.findNonZero(mask)
        pts = np.zeros((0, 2), np.int32) if found is None else found.reshape(-1, 2)
        labels = self._label_lut[hsv[pts[:, 1], pts[:, 0], 0]]
        min_count = c.min_area_px / (s * s)
        blobs = {}
        for k, m in enumerate(c.markers):
            mine = pts[labels == k]
            if len(mine) >= min_count and len(mine) * s * s <= c.max_area_px:
                lo, hi = mine.min(axis=0), mine.max(axis=0)
                if np.all(hi - lo < self._max_extent / s):
                    # Components only where this colour is: a small window, fast.
                    u0, v0 = lo
                    blobs[m.name] = self._components(image, hsv[v0:hi[1] + 1, u0:hi[0] + 1], m,
                                                     k, lo)
                    continue
            blobs[m.name] = self._components(image, hsv, m, k, (0, 0))
        return blobs

    def _components(self, image, hsv, m, k, offset):
        """
        Find the marker of colour k in (a window at ``offset`` of) the coarse HSV image.

        The marker is exactly one connected component of an area in
        [min_area_px, max_area_px].
        """
        c = self.config
        s = c.coarse_step
        bounds = self._coarse[k]
        mask = cv2.inRange(hsv, bounds[0][0], bounds[0][1])
        for lo, hi in bounds[1:]:
            mask |= cv2.inRange(hsv, lo, hi)
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        keep = np.nonzero((areas >= c.min_area_px / (s * s)) &
                          (areas <= c.max_area_px / (s * s)))[0] + 1
        if len(keep) == 0:
            big = np.nonzero(areas > c.max_area_px / (s * s))[0]
            extra = (f' (a blob of {areas[big[0]] * s * s} px is larger than max_area_px)'
                     if len(big) else '')
            raise FrameRejected(f'{m.name} marker not found{extra}', 'missing')
        if len(keep) > 1:
            raise FrameRejected(f'{len(keep)} blobs of the {m.name} marker colour: an extra '
                                'marker or a coloured object in view; refusing to guess',
                                'extra')
        x, y, w, h = stats[keep[0], :4]
        x, y = x + offset[0], y + offset[1]
        if max(w, h) * s > self._max_extent:
            raise FrameRejected(f'the {m.name} blob is {max(w, h) * s} px across, more than a '
                                'marker (max_area_px): a coloured object in view?', 'extra')
        return self._refine(image, m.name, self._hue_lut[k], np.array([x, y]) * s - s - 4,
                            np.array([x + w, y + h]) * s + s + 4)

    def _refine(self, image, name, lut, lo, hi):
        H, W = image.shape[:2]
        u0, v0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        u1, v1 = min(int(hi[0]), W), min(int(hi[1]), H)
        hsv = cv2.cvtColor(image[v0:v1, u0:u1], cv2.COLOR_BGR2HSV)
        # Chroma = V - min(B, G, R) = S V / 255.
        chroma = hsv[..., 1].astype(np.float32) * hsv[..., 2] * (1.0 / 255.0)
        w = np.maximum(chroma - self.config.chroma_floor, 0.0) * lut[hsv[..., 0]]
        total = float(w.sum())
        if total <= 0.0:
            raise FrameRejected(f'{name} marker has no pixel above chroma_floor', 'missing')
        col = w.sum(axis=0)
        row = w.sum(axis=1)
        if ((u0 == 0 and col[0] > 0) or (u1 == W and col[-1] > 0) or
                (v0 == 0 and row[0] > 0) or (v1 == H and row[-1] > 0)):
            raise FrameRejected(f'the {name} marker is cut by the image border: its centroid '
                                'would be biased', 'border')
        u = float(col @ np.arange(u0, u1, dtype=np.float32)) / total
        v = float(row @ np.arange(v0, v1, dtype=np.float32)) / total
        return Blob(name, u, v, total / max(float(chroma.max()) - self.config.chroma_floor,
                                            1.0))


def find_blobs(image: np.ndarray, hue: float, config: DetectorConfig | None = None) -> list[Blob]:
    """
    Find every blob (list of :class:`Blob`, sub-pixel centroids) of one hue in a BGR frame.

    The blobs are the reference markers of a calibration target. Components outside
    [min_area_px, max_area_px] are skipped.
    """
    c = config if config is not None else DetectorConfig(markers=(MarkerSpec('ref', hue),))
    det = MarkerDetector(replace(c, markers=(MarkerSpec('ref', hue),)))
    s = c.coarse_step
    H, W = image.shape[:2]
    if image.ndim != 3 or image.shape[2] != 3 or min(H, W) < 8 * s:
        raise VisionError(f'find_blobs needs a BGR frame of at least {8 * s} px a side, got '
                          f'{image.shape}')
    small = (cv2.resize(image, (W // s, H // s), interpolation=cv2.INTER_NEAREST)
             if s > 1 else image)
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    bounds = det._coarse[0]
    mask = cv2.inRange(hsv, bounds[0][0], bounds[0][1])
    for lo, hi in bounds[1:]:
        mask |= cv2.inRange(hsv, lo, hi)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    blobs: list[Blob] = []
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if c.min_area_px <= area * s * s <= c.max_area_px:
            blobs.append(det._refine(image, f'ref{len(blobs)}', det._hue_lut[0],
                                     np.array([x, y]) * s - s - 4,
                                     np.array([x + w, y + h]) * s + s + 4))
    return blobs


def detect_markers(image: np.ndarray, config: DetectorConfig | None = None) -> dict[str, Blob]:
    """Blobs {name: :class:`Blob`} of the markers of ``config`` in a BGR frame (H, W, 3)."""
    return MarkerDetector(config).detect(image)
