"""The shoulder's soft limits and the e-stop latch without ROS (fmtej_controller.safety), and
the limits read from the URDF, their one source (issue #15, item 3)."""

from pathlib import Path

import pytest

from fmtej_controller.rig import rig_shoulder_limits, shoulder_limits_from_urdf, UrdfError
from fmtej_controller.safety import EStop, JointLimits, LimitsError, limited_torque

URDF = (Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'fmtej_controller' / 'urdf'
        / 'fmtej_arm.urdf')
LIMITS = JointLimits(-0.5, 0.5, 10.0)


@pytest.mark.parametrize('tau, q, qd, passes', [
    (0.2, 0.0, 0.0, True),            # inside: everything passes
    (0.2, 0.5, 0.0, False),           # at the upper limit, pushing out
    (-0.2, 0.6, 0.0, True),           # beyond it, pulling back in
    (-0.2, -0.6, 0.0, False),         # beyond the lower one, pushing out
    (0.2, -0.6, 0.0, True),
    (0.2, 0.0, 10.0, False),          # at the speed limit, speeding up
    (-0.2, 0.0, 10.0, True),          # braking
    (-0.2, 0.0, -12.0, False)])
def test_a_torque_beyond_a_soft_limit_is_zeroed_only_when_it_pushes_further(tau, q, qd, passes):
    out, why = limited_torque(tau, q, qd, LIMITS)
    assert (out == tau and why is None) if passes else (out == 0.0 and 'limit' in why)


@pytest.mark.parametrize('args, word', [((0.5, 0.5, 1.0), 'below'), ((0.0, 1.0, 0.0), '> 0'),
                                        ((0.0, float('inf'), 1.0), 'finite')])
def test_limits_that_cannot_work_are_refused(args, word):
    with pytest.raises(LimitsError, match=word):
        JointLimits(*args)


def test_the_estop_latches_until_reset():
    stop = EStop()
    assert not stop.engaged and not stop.reset()
    assert stop.engage('the estop topic') and stop.engaged
    assert not stop.engage('the service')          # already engaged: the first reason stays
    assert stop.reason == 'the estop topic'
    assert stop.reset() and not stop.engaged and stop.reason == ''


def test_the_rig_limits_are_the_urdfs_shoulder_limit():
    text = URDF.read_text()
    assert rig_shoulder_limits() == shoulder_limits_from_urdf(text)
    tighter = text.replace('lower="-3.14159" upper="3.14159"', 'lower="-1.0" upper="2.0"', 1)
    assert tighter != text
    limits = shoulder_limits_from_urdf(tighter)
    assert (limits.lower, limits.upper) == (-1.0, 2.0)
    with pytest.raises(UrdfError, match='shoulder limit'):
        shoulder_limits_from_urdf(text.replace('velocity="44.1"', 'velocity="0"', 1))
