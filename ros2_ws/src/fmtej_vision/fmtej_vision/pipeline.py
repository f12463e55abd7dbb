"""
One frame in, joint angles out: detection -> calibration -> geometry (pure, no rclpy).

:class:`VisionPipeline` is what the vision node, the benchmark and the tests call.
"""

from dataclasses import dataclass

import cv2
from fmtej_vision.angles import arm_angles, ArmGeometry
from fmtej_vision.detection import DetectorConfig, MarkerDetector
from fmtej_vision.errors import FrameRejected, VisionError
import numpy as np

MARKER_ORDER = ('base', 'elbow', 'tip')


@dataclass(frozen=True)
class Measurement:
    """
    A frame's result.

    :param q: (shoulder, elbow) joint angles (rad), wrapped to (-pi, pi].
    :param theta: absolute link angles (theta_1, theta_2) (rad).
    :param pixels: marker centroids (3, 2) [u, v] px, rows base, elbow, tip.
    :param points: the same in the work plane (3, 2) [x, y] m.
    :param measured_lengths: link lengths seen (2,) m.
    :param area_fractions: each marker's coverage-weighted area over its whole disc's (3,).
    """

    q: tuple
    theta: tuple
    pixels: np.ndarray
    points: np.ndarray
    measured_lengths: tuple
    area_fractions: tuple = ()


class VisionPipeline:
    """
    Marker detection, pixel -> plane mapping and the angle solution of one frame.

    :param calibration: :class:`fmtej_vision.calibration.Calibration`.
    :param geometry: :class:`fmtej_vision.angles.ArmGeometry`.
    :param detector: :class:`fmtej_vision.detection.DetectorConfig` (its markers must
        include 'base', 'elbow' and 'tip').
    :param marker_radius_m: radius of the marker discs (m).
    :param min_area_fraction: a marker whose coverage-weighted area is below this fraction of
        a whole disc's is refused as partly hidden (its centroid would be pulled away from
        the hidden side); 0: no check. Whole discs measure 0.89-0.99 of pi r^2 on the
        benchmark's frames (the chroma floor trims the rim).
    """

    def __init__(self, calibration, geometry=None, detector=None, marker_radius_m=0.02,
                 min_area_fraction=0.8):
        if not (marker_radius_m > 0 and 0.0 <= min_area_fraction < 1.0):
            raise VisionError('need marker_radius_m > 0 and 0 <= min_area_fraction < 1')
        self.marker_radius_m = float(marker_radius_m)
        self.min_area_fraction = float(min_area_fraction)
        self.calibration = calibration
        self.geometry = geometry if geometry is not None else ArmGeometry()
        self.detector = MarkerDetector(detector if detector is not None else DetectorConfig())
        names = {m.name for m in self.detector.config.markers}
        if not set(MARKER_ORDER) <= names:
            raise VisionError(f'the detector needs markers named {MARKER_ORDER}, has '
                              f'{sorted(names)}')

    def check_size(self, image: np.ndarray) -> None:
        c = self.calibration
        h, w = image.shape[:2]
        if (c.width and w != c.width) or (c.height and h != c.height):
            raise FrameRejected(f'image is {w}x{h} but the calibration is for '
                                f'{c.width}x{c.height}: recalibrate or fix the camera mode',
                                'size')

    def measure(self, image: np.ndarray) -> Measurement:
        """
        :class:`Measurement` of a BGR frame (H, W, 3) uint8.

        :raises FrameRejected: wrong size, a marker missing or doubled, or inconsistent
            geometry; ``reason`` says which.
        """
        self.check_size(image)
        blobs = self.detector.detect(image)
        pixels = np.array([[blobs[n].u, blobs[n].v] for n in MARKER_ORDER])
        # The markers and a pixel step along u and v from each: positions and local scale.
        probe = self.calibration.pixel_to_plane(np.vstack([pixels, pixels + [1.0, 0.0],
                                                           pixels + [0.0, 1.0]]))
        points = probe[:3]
        m_per_px = 0.5 * (np.linalg.norm(probe[3:6] - points, axis=1) +
                          np.linalg.norm(probe[6:] - points, axis=1))
        fractions = tuple(float(blobs[name].area_px * scale * scale /
                                (np.pi * self.marker_radius_m ** 2))
                          for name, scale in zip(MARKER_ORDER, m_per_px))
        for name, fraction in zip(MARKER_ORDER, fractions):
            if fraction < self.min_area_fraction:
                raise FrameRejected(f'the {name} marker shows {fraction:.0%} of a disc '
                                    f'(< min_area_fraction {self.min_area_fraction:.0%}): '
                                    'partly hidden, its centroid would be biased', 'occluded')
        angles = arm_angles(points, self.geometry)
        return Measurement(angles.q, angles.theta, pixels, points, angles.measured_lengths,
                           fractions)


def annotate(image: np.ndarray, measurement: Measurement | None = None,
             message: str = '') -> np.ndarray:
    """
    Return a copy of the frame (BGR, or mono8 made BGR) with the detections drawn.

    Drawn are a cross per marker, the links, the angles in degrees, or the rejection message
    in red.
    """
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if measurement is not None:
        pts = np.rint(measurement.pixels * 16).astype(int)
        for a, b in ((0, 1), (1, 2)):
            cv2.line(out, tuple(pts[a]), tuple(pts[b]), (255, 255, 255), 1, cv2.LINE_AA, 4)
        for p in pts:
            cv2.drawMarker(out, (int(p[0] >> 4), int(p[1] >> 4)), (255, 255, 255),
                           cv2.MARKER_CROSS, 12, 1)
        text = (f'shoulder {np.degrees(measurement.q[0]):7.2f} deg  '
                f'elbow {np.degrees(measurement.q[1]):7.2f} deg')
        cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
    if message:
        cv2.putText(out, message[:90], (8, out.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 255), 1, cv2.LINE_AA)
    return out
