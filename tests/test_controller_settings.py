"""The controller node's settings without ROS (fmtej_controller.controller_settings): the
checks of its read-only choices, the law's configuration built from its parameters, the
refusal of a live change, and the layout of fmtej/state."""

import math
from pathlib import Path
import re

import pytest

from fmtej_controller.controller_settings import (check_settings, law_config, refusal,
                                                  STATE_NAMES, state_row)
from fmtej_controller.laws import INTERNAL_NAMES, LawConfig, RIG_OBSERVER


@pytest.mark.parametrize('args, field', [
    (('pid', 'case2', 'timer', False, False), 'controller'),
    (('fmtej', 'case9', 'timer', False, False), 'trajectory'),
    (('fmtej', 'case2', 'tick', False, False), 'trigger'),
    (('fmtej', 'case2', 'timer', True, False), 'lockstep needs use_sim_time')])
def test_a_bad_choice_is_refused_by_name(args, field):
    with pytest.raises(ValueError, match=field):
        check_settings(*args)


def test_good_choices_pass():
    check_settings('ann', 'setpoint', 'sample', True, True)


def test_the_law_gets_the_node_period_gains_filter_and_observer_horizon():
    config = law_config('fmtej_rig', 0.002, {'kp': 55.0}, 20.0, 0.003)
    assert isinstance(config, LawConfig)
    assert (config.dt, config.kp, config.filter_cutoff_hz) == (0.002, 55.0, 20.0)
    assert config.observer.horizon_s == 0.003
    # A negative horizon keeps the law's own; a law without an observer has none to change.
    assert law_config('fmtej_rig', 0.002, {}, 0.0, -1.0).observer == RIG_OBSERVER
    assert law_config('fmtej', 0.002, {}, 0.0, 0.003).observer is None


def test_a_live_change_is_refused_with_the_field_named():
    def build(**fields):
        return lambda: law_config('fmtej', 0.001, fields, 0.0, -1.0)
    assert refusal({'kp': 40.0}, build(kp=40.0)) is None
    assert refusal({'kp': math.inf}, build(kp=math.inf)) == 'kp must be finite, got inf'
    reason = refusal({'e_max_m': -1.0}, build(e_max=-1.0))
    assert reason is not None and 'e_max' in reason


def test_a_state_row_follows_the_state_names():
    internals = {k: [float(i)] for i, k in enumerate(INTERNAL_NAMES)}
    row = state_row(0.25, 0.1, 0.09, 3.5, True, 7, internals)
    assert len(row) == len(STATE_NAMES)
    named = dict(zip(STATE_NAMES, row))
    assert (named['tau_cmd'], named['commanded'], named['tick']) == (0.25, 1.0, 7.0)
    assert [named[k] for k in INTERNAL_NAMES] == [float(i) for i in range(len(INTERNAL_NAMES))]
    hold = state_row(0.0, math.nan, math.nan, 3.6, False, -1, None)
    assert hold[4] == 0.0 and all(math.isnan(v) for v in hold[len(STATE_NAMES)
                                                             - len(INTERNAL_NAMES):])


def test_controller_state_msg_has_the_fields_of_fmtej_state_in_order():
    """fmtej_interfaces/msg/ControllerState.msg: a header, then one float64 per STATE_NAMES
    entry in its order, lower-cased where the name is no valid ROS field name (D1 -> d1)."""
    msg = (Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'fmtej_interfaces' / 'msg'
           / 'ControllerState.msg').read_text()
    fields = [line.split('#', 1)[0].split() for line in msg.splitlines()]
    fields = [f for f in fields if f]
    assert fields[0] == ['std_msgs/Header', 'header']
    assert all(f[0] == 'float64' and len(f) == 2 for f in fields[1:]), fields
    names = [f[1] for f in fields[1:]]
    assert all(re.fullmatch(r'[a-z](?!.*__)[a-z0-9_]*(?<!_)', n) for n in names), names
    assert names == [n.lower() for n in STATE_NAMES]
