"""The paper's central claim on the simulated arm, pinned with the margins measured here.

Case 2 (point to point) on the Table-5 arm with its 0.1 N m shoulder friction, 30 s, defaults
of docs/control-laws.md. Measured (fmtej-experiment --scenario case2 --plant table5
--controller all --duration 30): plain MTEJ keeps 4.11 mm, the fuzzy MTEJ with integrator
0.080 mm; under the paper's literal "3 m / 30 m/s" thresholds plain MTEJ keeps only 0.037 mm.
"""

import pytest

from fmtej_sim.experiment import simulate
from fmtej_sim.scenario import apply_override, load_scenario, parse


def steady_state_error(name, *overrides):
    scenario = load_scenario('case2')
    for assignment in ('plant=table5', 'duration=30') + overrides:
        apply_override(scenario, assignment)
    return simulate(parse(scenario), name)[1]


@pytest.fixture(scope='module')
def case2_table5():
    return {name: steady_state_error(name) for name in ('mtej', 'fmtej')}


def test_plain_mtej_keeps_a_steady_state_error_against_friction(case2_table5):
    assert case2_table5['mtej']['steady_state_error_m'] > 2e-3          # measured 4.11 mm


def test_fuzzy_mtej_with_integrator_removes_what_plain_mtej_leaves(case2_table5):
    fuzzy, plain = case2_table5['fmtej'], case2_table5['mtej']
    assert fuzzy['steady_state_error_m'] < 0.3e-3                       # measured 0.080 mm
    assert fuzzy['steady_state_error_m'] < plain['steady_state_error_m'] / 20
    assert fuzzy['min_abs_ja_eff_m'] > 0.2                              # the task was not lost


def test_literal_metre_thresholds_let_plain_mtej_remove_the_error_itself():
    m = steady_state_error('mtej', 'controller.e_max=3.0', 'controller.de_max=30.0')
    assert m['steady_state_error_m'] < 0.5e-3                           # measured 0.037 mm
