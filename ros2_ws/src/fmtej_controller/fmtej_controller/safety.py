"""
What keeps the shoulder's motor safe whatever the controller asks (pure, no ROS; issue #15).

- :class:`JointLimits`, read from the rig's URDF (the ``<limit>`` of the shoulder joint, the one
  source of those numbers), and :func:`limited_torque`: beyond a position limit a torque that
  pushes the joint further out is zeroed (one that brings it back passes), and beyond the
  velocity limit a torque that speeds it up further is zeroed. A soft limit, enforced at every
  drive cycle on the drive's own reading: it stops the motor pushing, it does not brake.
- :class:`EStop`: an emergency stop that latches. Engaged from any source, it stays engaged
  until it is reset explicitly; the drive node disables the drive at its next cycle.
"""

from dataclasses import dataclass
import math
from typing import Sequence


class LimitsError(ValueError):
    """Limits that cannot work; the message names the field."""


@dataclass(frozen=True)
class JointLimits:
    """
    Soft limits of one joint.

    :param lower: lowest position (rad).
    :param upper: highest position (rad), > lower.
    :param velocity: largest speed either way (rad/s), > 0.
    """

    lower: float
    upper: float
    velocity: float

    def __post_init__(self) -> None:
        values = (self.lower, self.upper, self.velocity)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise LimitsError(f'joint limits must be finite numbers, got {values!r}')
        if not self.lower < self.upper:
            raise LimitsError(f'the lower position limit ({self.lower}) must be below the '
                              f'upper one ({self.upper})')
        if not self.velocity > 0.0:
            raise LimitsError(f'the velocity limit must be > 0, got {self.velocity}')


def shoulder_limits(positions: Sequence[float], velocity: float) -> JointLimits:
    """
    Return the :class:`JointLimits` of the node parameters.

    They are ``position_limits_rad`` ([lower, upper]) and ``velocity_limit_radps`` (the drive
    node's and the controller node's); a :class:`LimitsError` names them.
    """
    try:
        if len(positions) != 2:
            raise LimitsError(f'two values [lower, upper] are needed, got {list(positions)}')
        return JointLimits(float(positions[0]), float(positions[1]), float(velocity))
    except (LimitsError, TypeError, ValueError) as exc:
        raise LimitsError(f'position_limits_rad / velocity_limit_radps: {exc}') from exc


def at_limit(position: float, velocity: float, limits: JointLimits) -> bool:
    """Return whether the joint is at a position limit or at the velocity limit."""
    return (position >= limits.upper or position <= limits.lower
            or abs(velocity) >= limits.velocity)


def limited_torque(tau: float, position: float, velocity: float,
                   limits: JointLimits) -> tuple[float, str | None]:
    """
    Return the torque (N m) the motor may make and why it was zeroed.

    At the measured ``position`` (rad) and ``velocity`` (rad/s); the reason is None when it passes.
    The torque is ``tau`` unless it pushes beyond a position limit or speeds the joint up beyond
    the velocity limit.
    """
    if position >= limits.upper and tau > 0.0:
        return 0.0, f'position {position:.3f} rad at the upper limit {limits.upper:g} rad'
    if position <= limits.lower and tau < 0.0:
        return 0.0, f'position {position:.3f} rad at the lower limit {limits.lower:g} rad'
    if abs(velocity) >= limits.velocity and tau * velocity > 0.0:
        return 0.0, (f'speed {abs(velocity):.2f} rad/s at the velocity limit '
                     f'{limits.velocity:g} rad/s')
    return tau, None


class EStop:
    """A latching emergency stop: :meth:`engage` from any source, :meth:`reset` only on purpose."""

    def __init__(self) -> None:
        self.engaged = False
        self.reason = ''

    def engage(self, reason: str) -> bool:
        """Engage it (``reason``: who and why); True when it was not engaged already."""
        if self.engaged:
            return False
        self.engaged, self.reason = True, reason
        return True

    def reset(self) -> bool:
        """Release it; True when it was engaged."""
        was, self.engaged, self.reason = self.engaged, False, ''
        return was
