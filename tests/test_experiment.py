"""Scenarios and the fmtej-experiment runner: what it accepts, refuses and writes."""

import csv
import json
import math

import numpy as np
import pytest

from fmtej_controller.arm import forward_kinematics
from fmtej_sim.experiment import main
from fmtej_sim.scenario import (apply_override, load_scenario, parse, plant_fields,
                                ScenarioError, two_link_inverse_kinematics)


def read_csv(path):
    with open(path, newline='') as handle:
        rows = list(csv.reader(handle))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def test_builtin_scenarios_validate_and_start_where_the_paper_starts():
    for name in ('case1', 'case2', 'section5'):
        parse(load_scenario(name))
    scenario = parse(load_scenario('section5'))
    np.testing.assert_allclose(forward_kinematics(scenario.plant.arm, np.array(scenario.q0)),
                               [0.55, 0.1], atol=1e-12)
    assert scenario.qd0 == (0.0, 0.0)


@pytest.mark.parametrize('branch', [1, -1])
def test_inverse_kinematics_branches_reach_the_same_point(branch):
    from fmtej_controller.arm import uniform_arm
    q = two_link_inverse_kinematics((0.5, 0.5), 0.55, 0.1, branch)
    assert math.copysign(1, q[1]) == branch
    arm = uniform_arm((0.5, 0.5), (0.5, 0.5))
    np.testing.assert_allclose(forward_kinematics(arm, np.array(q)), [0.55, 0.1], atol=1e-12)
    with pytest.raises(ScenarioError, match='out of reach'):
        two_link_inverse_kinematics((0.5, 0.5), 1.2, 0.0)


@pytest.mark.parametrize('text, word', [
    ('base: case2\ndurattion: 3\n', 'durattion'),
    ('base: case2\ncontroller: {kpp: 3}\n', 'kpp'),
    ('base: case2\nplant: {preset: rig, visc: [0, 0]}\n', 'visc'),
    ('base: case2\nplant: moon\n', 'moon'),
    ('base: case2\ntrajectory: {type: sine, amplitude: 0.1}\n', 'omega'),
    ('base: case2\nduration: -1\n', 'duration'),
    ('base: case2\ninitial_state: {q: [0.1, 0.2], qdd: [0, 0]}\n', 'qdd'),
    ('base: case9\n', 'case9'),
    ('base: case2\nmetrics: {final_window: 1}\n', 'final_window'),
])
def test_bad_scenario_files_are_refused_naming_the_key(tmp_path, text, word):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ScenarioError, match=word):
        load_scenario(str(path))


def test_overrides_reach_nested_fields_and_refuse_unknown_ones():
    scenario = load_scenario('case2')
    apply_override(scenario, 'plant.viscous=[0.0, 0.02]')
    apply_override(scenario, 'controller.e_max=3.0')
    apply_override(scenario, 'controller.fuzzy.output_spread=0.25')
    apply_override(scenario, 'metrics.torque_window_s=5.0')
    assert parse(scenario).metrics['torque_window_s'] == 5.0
    assert plant_fields(scenario)['viscous'] == [0.0, 0.02]
    assert scenario['plant']['preset'] == 'rig'
    with pytest.raises(ScenarioError, match='unknown key'):
        apply_override(scenario, 'controler.kp=3')
    with pytest.raises(ScenarioError, match='dotted.key=value'):
        apply_override(scenario, 'duration')


def test_cli_rejects_a_bad_override_with_exit_code_2(tmp_path, capsys):
    assert main(['--set', 'controller.kp=-4', '--out', str(tmp_path), '--no-plots']) == 2
    assert 'kp' in capsys.readouterr().err


def test_experiment_writes_series_metrics_plots_and_summary(tmp_path):
    out = tmp_path / 'case2'
    code = main(['--scenario', 'case2', '--plant', 'table5', '--controller', 'open_loop',
                 '--controller', 'fmtej', '--duration', '3', '--out', str(out)])
    assert code == 0
    for name in ('open_loop', 'fmtej'):
        folder = out / name
        cols = read_csv(folder / 'timeseries.csv')
        for column in ('t', 'q1', 'q2', 'qd1', 'qd2', 'y', 'y_des', 'e', 'de', 'dde',
                       'tau_cmd', 'tau_applied', 'D1', 'D2', 'kI_eff', 'kD_eff', 'kt',
                       'tau_hat', 'integral', 'integral_cmd', 'ja_eff'):
            assert column in cols, column
        assert len(cols['t']) == 3000
        record = json.loads((folder / 'metrics.json').read_text())
        m = record['metrics']
        # The metrics are those of the series written beside them.
        final = cols['t'] >= cols['t'][-1] - 2.0 + 1e-9
        assert m['steady_state_error_m'] == pytest.approx(np.mean(np.abs(cols['e'][final])),
                                                          rel=2e-3)
        assert m['peak_torque_nm'] == pytest.approx(np.max(np.abs(cols['tau_applied'])))
        # The error column is the reference minus the true end-effector height.
        np.testing.assert_allclose(cols['e'], cols['y_des'] - cols['y'], atol=1e-12)
        assert (folder / 'plot.png').stat().st_size > 10000
    # Zero torque leaves the arm where it started: the open-loop error is the reference's.
    ol = read_csv(out / 'open_loop' / 'timeseries.csv')
    np.testing.assert_allclose(ol['y'], ol['y'][0], atol=1e-12)
    fm = read_csv(out / 'fmtej' / 'timeseries.csv')
    assert np.all(np.abs(fm['D1']) <= 0.5) and np.all(np.abs(fm['D2']) <= 0.6)
    assert abs(fm['e'][-1]) < abs(ol['e'][-1]) / 3       # the controller moved y to the goal
    assert (out / 'fmtej' / 'fuzzy_internals.png').exists()
    assert (out / 'error_torque.png').exists()
    summary = (out / 'summary.md').read_text()
    assert '| fmtej' in summary and '| open_loop' in summary
    # The 3 s runs are shorter than the 10 s torque window: it is their last 2 s.
    m = json.loads((out / 'fmtej' / 'metrics.json').read_text())['metrics']
    assert m['torque_window_start_s'] == pytest.approx(0.999)
    assert 'torque std t>0.999 s (N m)' in summary


# --- bad input at the command line: one clear line each, before anything runs (issue #14) ---

def run_cli(capsys, *args):
    """fmtej-experiment's exit code and its stderr, which must be one line."""
    code = main(['--no-plots', '--controller', 'fmtej', *args])
    err = capsys.readouterr().err.strip()
    assert 'Traceback' not in err and len(err.splitlines()) == 1, err
    return code, err


def test_a_malformed_scenario_file_is_one_line_naming_the_file_and_the_line(tmp_path, capsys):
    path = tmp_path / 'bad.yaml'
    path.write_text('base: case2\nduration: [1\n')
    code, err = run_cli(capsys, '--scenario', str(path), '--out', str(tmp_path / 'o'))
    assert code == 2 and 'bad.yaml' in err and 'not valid YAML' in err and 'line' in err, err
    assert not (tmp_path / 'o').exists()


@pytest.mark.parametrize('args, words', [
    (['--seed', '-1'], ['seed', '>= 0']),
    (['--set', 'initial_state.q=[.nan, 0]'], ['initial_state.q', 'finite']),
    (['--set', 'plant.arm.masses=[-0.25, 0.15]'], ['masses', 'positive']),
    (['--duration', '2'], ['final_window_s', 'duration 2 s']),
    (['--duration', '1e9'], ['duration 1e+09 s', 'GB', 'available']),
])
def test_a_bad_field_is_one_line_naming_it_before_anything_runs(tmp_path, capsys, args, words):
    out = tmp_path / 'o'
    code, err = run_cli(capsys, *args, '--out', str(out))
    assert code == 2, err
    for word in words:
        assert word in err, (word, err)
    assert not out.exists()                  # refused before the run made its folder


def test_scientific_notation_is_a_number_in_overrides_and_files():
    scenario = load_scenario('case2')
    apply_override(scenario, 'controller.kp=1e3')
    apply_override(scenario, 'plant.arm.inertias=[2.0e-3, 1e-3]')
    parsed = parse(scenario)
    assert parsed.config('fmtej').kp == 1000.0
    assert parsed.plant.arm.inertias == (0.002, 0.001)


def test_an_empty_controller_list_is_refused_not_read_as_all(tmp_path):
    path = tmp_path / 'none.yaml'
    path.write_text('base: case2\ncontrollers: []\n')
    with pytest.raises(ScenarioError, match='non-empty list'):
        load_scenario(str(path))
    scenario = load_scenario('case2')
    scenario['controllers'] = ['all']
    assert parse(scenario).controllers == ('open_loop', 'tej', 'mtej', 'mtej_i100',
                                           'mtej_i250', 'fmtej', 'fmtej_rig')


def test_a_joint_space_start_replaces_the_base_end_effector_start(tmp_path):
    path = tmp_path / 's5.yaml'
    path.write_text('base: section5\ninitial_state: {q: [0.1, 0.2], qd: [0.0, 0.0]}\n')
    assert parse(load_scenario(str(path))).q0 == (0.1, 0.2)
    scenario = load_scenario('section5')
    apply_override(scenario, 'initial_state.q=[0.3, 0.4]')
    assert parse(scenario).q0 == (0.3, 0.4)
    case2 = load_scenario('case2')
    apply_override(case2, 'initial_state.end_effector=[0.55, 0.1]')
    q0 = parse(case2).q0
    np.testing.assert_allclose(forward_kinematics(parse(case2).plant.arm, np.array(q0)),
                               [0.55, 0.1], atol=1e-12)


def test_a_diverging_plant_is_one_line_naming_the_controller_and_the_time(tmp_path, capsys):
    code, err = run_cli(capsys, '--set', 'plant.arm.inertias=[1.0e-9, 1.0e-9]', '--set',
                        'plant.arm.masses=[1.0e-6, 1.0e-6]', '--duration', '3',
                        '--out', str(tmp_path / 'o'))
    assert code == 3 and 'fmtej' in err and 'diverged at t =' in err, err


def test_out_onto_a_file_is_refused(tmp_path, capsys):
    target = tmp_path / 'afile'
    target.write_text('mine')
    code, err = run_cli(capsys, '--duration', '3', '--out', str(target))
    assert code == 2 and 'is a file' in err, err
    assert target.read_text() == 'mine'


def test_out_onto_an_earlier_run_replaces_it_and_onto_other_files_is_refused(
        tmp_path, capsys):
    out = tmp_path / 'run'
    assert main(['--no-plots', '--controller', 'tej', '--controller', 'mtej', '--duration',
                 '3', '--out', str(out)]) == 0
    assert main(['--no-plots', '--controller', 'fmtej', '--duration', '3', '--out',
                 str(out)]) == 0
    # No controller of the earlier run is left beside the new summary.
    assert sorted(p.name for p in out.iterdir()) == ['fmtej', 'summary.md']
    assert '| tej' not in (out / 'summary.md').read_text()
    capsys.readouterr()
    (out / 'notes.txt').write_text('mine')
    code, err = run_cli(capsys, '--duration', '3', '--out', str(out))
    assert code == 2 and 'notes.txt' in err, err
    assert (out / 'notes.txt').read_text() == 'mine' and (out / 'fmtej').is_dir()


@pytest.mark.parametrize('args, word', [
    (['--time-scale', '0'], '--time-scale'),
    (['--set', 'seed=-1'], 'seed'),
    (['--camera', 'fps=[1'], '--camera fps'),
])
def test_fmtej_graph_refuses_bad_input_in_one_line_before_starting_a_node(
        tmp_path, capsys, args, word):
    from fmtej_sim.graph import main as graph_main
    out = tmp_path / 'g'
    assert graph_main([*args, '--out', str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert word in err and len(err.splitlines()) == 1 and 'Traceback' not in err, err
    assert not (out / 'bag').exists()
