"""
Joint angles of the planar 2-link arm from its three markers (pure, no rclpy).

Conventions of :mod:`fmtej_controller.arm`: the absolute angle of link k is
``theta_k = q_1 + ... + q_k`` measured from the work plane's x axis, so
``shoulder = theta_1`` (link 1, base -> elbow) and ``elbow = theta_2 - theta_1`` (link 2,
elbow -> tip), both wrapped to (-pi, pi].

Geometry decides whether the identities the colours gave are believable: each measured link
length must lie within ``length_tolerance_m`` of the configured one, the base marker within
``base_tolerance_m`` of its calibrated position, and no two markers closer than
``min_separation_m`` (two touching discs bias each other's centroid). A frame that fails is
refused (:class:`fmtej_vision.errors.FrameRejected`), never repaired.
"""

from dataclasses import dataclass
import math
from typing import overload

from fmtej_vision.errors import FrameRejected, VisionError
import numpy as np
import numpy.typing as npt


@overload
def wrap_angle(a: float) -> float: ...


@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap a to (-pi, pi] (rad); a float or a numpy array."""
    if isinstance(a, np.ndarray):
        return math.pi - np.mod(math.pi - a, 2.0 * math.pi)
    return math.pi - (math.pi - float(a)) % (2.0 * math.pi)


@dataclass(frozen=True)
class ArmGeometry:
    """
    What the markers must satisfy.

    :param lengths: link lengths (2,) m.
    :param length_tolerance_m: allowed |measured - configured| link length (m).
    :param base_xy: the base marker's work-plane position (2,) m (the shoulder axis: 0, 0).
    :param base_tolerance_m: allowed distance of the base marker from base_xy (m).
    :param min_separation_m: smallest allowed distance between any two markers (m).
    """

    lengths: tuple = (0.4, 0.4)
    length_tolerance_m: float = 0.01
    base_xy: tuple = (0.0, 0.0)
    base_tolerance_m: float = 0.015
    min_separation_m: float = 0.05

    def __post_init__(self):
        object.__setattr__(self, 'lengths', tuple(float(v) for v in self.lengths))
        object.__setattr__(self, 'base_xy', tuple(float(v) for v in self.base_xy))
        if len(self.lengths) != 2 or min(self.lengths) <= 0:
            raise VisionError(f'lengths must be two positive link lengths (m), got '
                              f'{self.lengths}')
        if len(self.base_xy) != 2:
            raise VisionError('base_xy must be the base marker position (x, y) in m')
        for name in ('length_tolerance_m', 'base_tolerance_m', 'min_separation_m'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise VisionError(f'{name} must be > 0 m, got {value}')
        if self.length_tolerance_m >= 0.5 * min(self.lengths):
            raise VisionError('length_tolerance_m must be below half the shorter link, or it '
                              'accepts anything')


@dataclass(frozen=True)
class ArmAngles:
    """
    Angles of one frame.

    ``q`` = (shoulder, elbow) joint angles (rad, wrapped), ``theta`` = absolute link angles
    (rad), ``measured_lengths`` (m).
    """

    q: tuple
    theta: tuple
    measured_lengths: tuple


def arm_angles(points_xy: npt.ArrayLike, geometry: ArmGeometry) -> ArmAngles:
    """
    :class:`ArmAngles` from base, elbow, tip positions (3, 2) m in the work plane.

    :raises FrameRejected: the geometry check fails; the message gives the numbers.
    """
    p = np.asarray(points_xy, dtype=float).reshape(3, 2)
    if not np.all(np.isfinite(p)):
        raise FrameRejected('marker positions are not finite (a pixel outside the calibrated '
                            'plane?)', 'geometry')
    names = ('base', 'elbow', 'tip')
    for i in range(3):
        for j in range(i + 1, 3):
            d = float(math.hypot(*(p[i] - p[j])))
            if d < geometry.min_separation_m:
                raise FrameRejected(f'{names[i]} and {names[j]} markers are {d * 1000:.0f} mm '
                                    f'apart (< min_separation_m '
                                    f'{geometry.min_separation_m * 1000:.0f} mm): they touch',
                                    'overlap')
    base_off = float(math.hypot(p[0, 0] - geometry.base_xy[0], p[0, 1] - geometry.base_xy[1]))
    if base_off > geometry.base_tolerance_m:
        raise FrameRejected(f'base marker {base_off * 1000:.1f} mm from its calibrated '
                            f'position (tolerance {geometry.base_tolerance_m * 1000:.1f} mm): '
                            'camera moved or wrong marker', 'base')
    d1 = p[1] - p[0]
    d2 = p[2] - p[1]
    lengths = (float(math.hypot(*d1)), float(math.hypot(*d2)))
    for k, (measured, nominal) in enumerate(zip(lengths, geometry.lengths)):
        if abs(measured - nominal) > geometry.length_tolerance_m:
            raise FrameRejected(f'link {k + 1} measures {measured * 1000:.1f} mm, configured '
                                f'{nominal * 1000:.1f} mm (tolerance '
                                f'{geometry.length_tolerance_m * 1000:.1f} mm): inconsistent '
                                'markers', 'geometry')
    t1 = math.atan2(d1[1], d1[0])
    t2 = math.atan2(d2[1], d2[0])
    return ArmAngles(q=(wrap_angle(t1), wrap_angle(t2 - t1)), theta=(t1, t2),
                     measured_lengths=lengths)


class RateEstimator:
    """
    Angular velocity of a wrapped angle by a filtered derivative.

    The backward difference of successive samples (the step wrapped, so crossing +-pi is a
    small step) over their time stamps, through a first-order low-pass of cut-off
    ``cutoff_hz`` (``alpha = 1 - exp(-2 pi fc dt)``, exact for any sample spacing). A gap
    longer than ``max_gap_s`` or a stamp that does not advance restarts the estimate.
    """

    def __init__(self, cutoff_hz=20.0, max_gap_s=0.2):
        if not (cutoff_hz > 0 and max_gap_s > 0):
            raise VisionError('cutoff_hz and max_gap_s must be > 0')
        self.cutoff_hz = float(cutoff_hz)
        self.max_gap_s = float(max_gap_s)
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._angle: float | None = None
        self.rate: float | None = None

    def update(self, t: float, angle: float) -> float | None:
        """Add a sample (time s, angle rad); returns the rate (rad/s), None until two samples."""
        if self._t is not None:
            dt = t - self._t
            if not 0.0 < dt <= self.max_gap_s:
                self.reset()
        if self._t is None or self._angle is None:
            self._t, self._angle = t, angle
            return None
        dt = t - self._t
        raw = wrap_angle(angle - self._angle) / dt
        if self.rate is None:
            self.rate = raw
        else:
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
            self.rate += alpha * (raw - self.rate)
        self._t, self._angle = t, angle
        return self.rate
