"""The qualitative results of docs/reproduction.md, pinned with margins measured there.

Each test re-runs the few closed loops it needs (30 s each, about 2 s of wall time) with the
defaults, so a change that breaks the paper's behaviour on the simulated arm fails here. The
measured values are in the comments; the margins leave room for small, honest changes.
"""

import numpy as np
import pytest

from fmtej_sim.experiment import simulate
from fmtej_sim.reproduce import classify, integral_share
from fmtej_sim.scenario import apply_override, load_scenario, parse


def run(case, plant, name, *assignments, duration=30):
    scenario = load_scenario(case)
    for assignment in (f'plant={plant}', f'duration={duration}') + assignments:
        apply_override(scenario, assignment)
    cols, metrics, _, controller = simulate(parse(scenario), name)
    return cols, metrics, controller


@pytest.fixture(scope='module')
def case2_rig():
    # The ideal loop, which these figures were measured on (the rig preset's own loop is the
    # subject of tests/test_rig_law.py).
    return {name: run('case2', 'rig', name, 'plant.loop=ideal')
            for name in ('mtej', 'mtej_i100', 'mtej_i250', 'fmtej')}


def test_rig_case2_fuzzy_overshoots_least_of_the_integrating_controllers(case2_rig):
    over = {name: run_[1]['overshoot_percent'] for name, run_ in case2_rig.items()}
    # Measured: fmtej 9.8 %, mtej_i100 15.1 %, mtej_i250 18.8 %.
    assert over['fmtej'] < over['mtej_i100'] - 3
    assert over['fmtej'] < over['mtej_i250'] - 3


def test_rig_case2_fixed_integrators_overshoot_and_fuzzy_tracks_best(case2_rig):
    m = {name: run_[1] for name, run_ in case2_rig.items()}
    # Measured: mtej 0.0 %, the fixed integrators 15 % and 19 %.
    assert m['mtej_i100']['overshoot_percent'] > m['mtej']['overshoot_percent'] + 10
    # Measured RMS: fmtej 4.95 mm, mtej 5.00, mtej_i100 7.68, mtej_i250 8.41.
    assert m['fmtej']['rms_error_m'] < 0.8 * min(m['mtej_i100']['rms_error_m'],
                                                  m['mtej_i250']['rms_error_m'])
    # Every controller keeps the task (min |Ja~| 0.25 m or more).
    assert min(mm['min_abs_ja_eff_m'] for mm in m.values()) > 0.2


def test_table5_case2_integrators_remove_the_error_that_plain_mtej_keeps():
    plain = run('case2', 'table5', 'mtej')[1]
    fixed = run('case2', 'table5', 'mtej_i100')[1]
    # Measured: mtej 4.11 mm / 2.1 %, mtej_i100 0.038 mm / 23.4 %.
    assert fixed['steady_state_error_m'] < plain['steady_state_error_m'] / 20
    assert fixed['overshoot_percent'] > plain['overshoot_percent'] + 10


def test_fuzzy_integrator_keeps_converging_at_gains_that_lose_the_fixed_one():
    # Measured at kI = 500: fixed 612 mm and lost; fuzzy 0.029 mm and converged.
    fixed_cols, fixed, c1 = run('case2', 'table5', 'mtej_i250',
                                'controller_overrides={mtej_i250: {ki: 500}}')
    fuzzy_cols, fuzzy, c2 = run('case2', 'table5', 'fmtej',
                                'controller_overrides={fmtej: {ki: 500}}')
    assert classify(fixed_cols, fixed, c1.config.torque_limit) == 'lost'
    assert classify(fuzzy_cols, fuzzy, c2.config.torque_limit) == 'converged'
    assert fuzzy['steady_state_error_m'] < 0.5e-3


def test_fuzzy_integral_is_quieter_in_the_transient_than_the_fixed_one_but_not_silent():
    shares = {}
    for name in ('mtej_i250', 'fmtej'):
        cols, _, controller = run('case2', 'table5', name)
        shares[name] = integral_share(cols, controller.config.kp)[4]
    # Measured mean |kI~ int e| / mean |kP e| over the transient: fmtej 2.01, mtej_i250 3.35.
    # The paper's "almost inactive" would be well below 1: not what this plant shows.
    assert shares['fmtej'] < 0.9 * shares['mtej_i250']
    assert shares['fmtej'] > 0.5


def test_integral_share_is_computed_from_the_series():
    cols, _, controller = run('case2', 'table5', 'fmtej', duration=10)
    t_end, at, final, fraction, beside_p = integral_share(cols, controller.config.kp)
    k = int(np.searchsorted(cols['t'], t_end))
    assert at == pytest.approx(cols['integral_cmd'][k])
    assert np.all(np.abs(cols['e'][cols['t'] > t_end]) <= 0.1 * np.max(np.abs(cols['e'])))
    assert beside_p > 0
