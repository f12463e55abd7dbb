"""fmtej-sweep (issue #16, item 3): the grid or a Latin hypercube over scenario fields."""

import csv
import json
import math

import pytest

from fmtej_sim import sweep
from fmtej_sim.experiment import main as experiment_main

SKIP = {'wall_time_s', 'real_time_factor'}      # the only figures two runs may differ in


def test_vary_takes_a_list_or_lo_hi_n_and_names_the_field_when_it_cannot():
    assert sweep.parse_vary('plant.coulomb=[0.02, 0.05, 0.1]') == (
        'plant.coulomb', [0.02, 0.05, 0.1], None)
    field, grid, rng = sweep.parse_vary('plant.elbow_latency_s=0:0.05:6')
    assert field == 'plant.elbow_latency_s' and rng == (0.0, 0.05)
    assert grid == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert sweep.parse_vary('plant=[rig, table5]') == ('plant', ['rig', 'table5'], None)
    for bad, word in (('plant.coulomb', 'FIELD=VALUES'), ('plant.coulomb=1:2', 'lo:hi:n'),
                      ('seed=0:1:x', 'lo:hi:n'), ('seed=[]', 'non-empty')):
        with pytest.raises(sweep.SweepError, match=word):
            sweep.parse_vary(bad)


def test_the_grid_is_every_combination_and_the_hypercube_hits_every_stratum():
    varies = [sweep.parse_vary('a=[1, 2]'), sweep.parse_vary('b=0:1:3')]
    grid = sweep.sweep_points(varies)
    assert len(grid) == 6 and {(p['a'], p['b']) for p in grid} == {
        (a, b) for a in (1, 2) for b in (0.0, 0.5, 1.0)}
    points = sweep.sweep_points(varies, samples=10, seed=4)
    assert points == sweep.sweep_points(varies, samples=10, seed=4)     # reproducible
    b = sorted(p['b'] for p in points)
    assert [math.floor(v * 10) for v in b] == list(range(10))            # one per stratum
    assert {p['a'] for p in points} <= {1, 2}
    with pytest.raises(sweep.SweepError, match='varied twice'):
        sweep.sweep_points([varies[0], varies[0]])


def test_a_field_the_scenario_does_not_take_is_refused_by_name(tmp_path, capsys):
    status = sweep.main(['--vary', 'plant.friction_of_the_moon=[1, 2]', '--duration', '4',
                         '--out', str(tmp_path / 'out'), '--no-plots'])
    assert status == 2
    assert 'plant.friction_of_the_moon' in capsys.readouterr().err
    assert not (tmp_path / 'out' / 'runs.csv').exists()


def test_a_sweep_over_four_points_reproduces_the_four_experiments(tmp_path):
    """Issue #16's check: the sweep's rows (the compiled loop, fmtej_sim.batch) are the
    individual fmtej-experiment runs' metrics (the Python loop) to the last digit, runs.parquet
    holds the same table as runs.csv, and the summary scores them."""
    out = tmp_path / 'sweep'
    assert sweep.main(['--scenario', 'case2', '--controllers', 'fmtej_rig',
                       '--vary', 'plant.elbow_latency_s=[0.0, 0.03]', '--vary', 'seed=[0, 3]',
                       '--duration', '4', '--jobs', '2', '--out', str(out)]) == 0
    with open(out / 'runs.csv') as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4
    import pyarrow.parquet as pq
    table = pq.read_table(out / 'runs.parquet').to_pylist()
    assert [str(r['run']) for r in table] == [r['run'] for r in rows]
    for mine, theirs in zip(table, rows):
        assert set(mine) == set(theirs)
        for key, value in mine.items():
            if isinstance(value, float):
                assert value == float(theirs[key]) or (math.isnan(value) and theirs[key] == 'nan')
            else:
                assert str('' if value is None else value) == theirs[key], key
    assert '(4 of them on the compiled loop' in (out / 'summary.md').read_text()
    assert {r['engine'] for r in rows} == {'compiled'}
    for row in rows:
        folder = tmp_path / f'exp{row["run"]}'
        assert experiment_main(['--scenario', 'case2', '--controller', 'fmtej_rig',
                                '--set', f'plant.elbow_latency_s={row["plant.elbow_latency_s"]}',
                                '--seed', row['seed'], '--duration', '4', '--out',
                                str(folder), '--no-plots']) == 0
        metrics = json.loads((folder / 'fmtej_rig' / 'metrics.json').read_text())['metrics']
        compared = 0
        for key, value in metrics.items():
            if key in SKIP or isinstance(value, str) or key not in row:
                continue
            got = float(row[key]) if row[key] not in ('', 'None') else None
            want = None if value is None else float(value)
            assert got == want or (got is not None and want is not None and math.isnan(got)
                                   and math.isnan(want)), (row['run'], key, got, want)
            compared += 1
        assert compared >= 20
    # The latency and the seed change the result, the spec scores it, the plot exists.
    errors = {(r['plant.elbow_latency_s'], r['seed']): float(r['steady_state_error_m'])
              for r in rows}
    assert len(set(errors.values())) == 4
    summary = (out / 'summary.md').read_text()
    assert '| fmtej_rig |' in summary and 'robustness score' in summary
    assert (out / 'fmtej_rig_steady_state_error.png').is_file()


def test_the_sweep_on_a_dask_cluster_equals_the_local_one(tmp_path):
    """Issue #16, item 4: the same chunks on a dask.distributed LocalCluster (standing in for a
    cluster) give the same rows as the local processes."""
    distributed = pytest.importorskip('distributed')
    base = sweep.load_scenario('case2')
    base['duration'] = 4.0
    points = sweep.sweep_points([sweep.parse_vary('plant.elbow_latency_s=0:0.04:3'),
                                 sweep.parse_vary('seed=[0, 1]')])
    local = sweep.run_sweep(base, ['fmtej_rig'], points, tmp_path / 'local', jobs=2,
                            plots=False, log=lambda _: None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None) as cluster:
        remote = sweep.run_sweep(base, ['fmtej_rig'], points, tmp_path / 'dask',
                                 plots=False, log=lambda _: None, scheduler=cluster, chunk=2)
    assert len(local) == len(remote) == 6

    def comparable(rows):
        return [(r['run'], r['point'], r['within_spec'], json.dumps(
            {k: v for k, v in r['metrics'].items() if k not in SKIP}, sort_keys=True))
            for r in rows]
    assert comparable(local) == comparable(remote)
    assert 'Dask at' in (tmp_path / 'dask' / 'summary.md').read_text()


def test_the_tuner_writes_a_parameter_file_and_judges_on_held_out_variations(
        tmp_path, capsys):
    """fmtej-tune (issue #16, item 5) on a tiny budget: the held-out table compares the tuned
    values with the starting ones on runs the search never saw, and tuned.yaml is a controller
    node parameter file with the node's own parameter names."""
    import yaml

    from fmtej_controller.parameters import parameter_specs
    from fmtej_controller.registry import controller_config
    from fmtej_sim import tune
    out = tmp_path / 'tune'
    assert tune.main(['--vary', 'plant.elbow_latency_s=0:0.03:4', '--train', '2',
                      '--held-out', '3', '--generations', '2', '--population', '4',
                      '--duration', '4', '--jobs', '2', '--out', str(out)]) == 0
    text = (out / 'tune.md').read_text()
    assert '| paper |' in text and '| tuned |' in text and '3 held-out' in text
    params = yaml.safe_load((out / 'tuned.yaml').read_text())['fmtej_controller'][
        'ros__parameters']
    names = {s.name for s in parameter_specs(controller_config('fmtej_rig'))}
    assert set(params) - {'controller'} <= names
    assert {'kp', 'e_max_m', 'fuzzy_L_m', 'fuzzy_L2_accel_mps2'} <= set(params)
    # Within the search box around the starting values.
    start = controller_config('fmtej_rig')
    assert math.exp(-tune.SPAN) - 1e-9 <= params['kp'] / start.kp <= math.exp(tune.SPAN) + 1e-9
    # The controller node takes the file: its law runs with the tuned values.
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from fmtej_controller.controller_node import ControllerNode
    context = Context()
    rclpy.init(context=context)
    node = ControllerNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    try:
        config = node._controller.config
        assert (config.kp, config.kd, config.ki, config.e_max, config.de_max) == (
            params['kp'], params['kd'], params['ki'], params['e_max_m'], params['de_max_mps'])
        fz = config.fuzzy
        assert (fz.L, fz.L1_rate, fz.L2_rate, fz.L1_accel, fz.L2_accel) == tuple(
            params[f'fuzzy_{n}'] for n in ('L_m', 'L1_rate_mps', 'L2_rate_mps',
                                           'L1_accel_mps2', 'L2_accel_mps2'))
        # A live change to an inner breakpoint beyond its outer one is refused by name.
        result = node.set_parameters([Parameter('fuzzy_L1_rate_mps', value=1.0)])[0]
        assert not result.successful and 'L1_rate' in result.reason
        assert node._controller.config.fuzzy == fz
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    # The training cost can only come down from generation to generation (the best so far).
    costs = [float(c) for c in text.rsplit(':', 1)[1].split(',')]
    assert costs == sorted(costs, reverse=True)
    assert tune.main(['--duration', '4']) == 2
    assert '--vary' in capsys.readouterr().err
    assert tune.main(['--vary', 'seed=[0,1]', '--fields', 'kp,memory_time_s']) == 2
    assert "'memory_time_s' is not a node parameter" in capsys.readouterr().err


def test_a_per_joint_field_is_plotted_by_the_component_that_varies():
    rows = [{'point': {'plant.coulomb': [c, 0.0], 'seed': s}} for c in (0.01, 0.03)
            for s in (0, 1)]
    assert sweep.plot_axis(rows, 'plant.coulomb') == ('plant.coulomb[0]',
                                                      [0.01, 0.01, 0.03, 0.03])
    assert sweep.plot_axis(rows, 'seed') == ('seed', [0.0, 1.0, 0.0, 1.0])
    assert sweep.plot_axis([{'point': {'plant': 'rig'}}], 'plant') is None


def test_the_spec_takes_error_torque_quality_and_the_task_at_a_singular_jacobian():
    good = {'steady_state_error_m': 2e-4, 'torque_std_nm': 0.01, 'degenerate_fraction': 0.0}
    assert sweep.within_spec(good, 1e-3, 0.05)
    assert not sweep.within_spec(dict(good, steady_state_error_m=2e-3), 1e-3, 0.05)
    assert not sweep.within_spec(dict(good, torque_std_nm=0.4), 1e-3, 0.05)
    assert not sweep.within_spec(dict(good, degenerate_fraction=0.01), 1e-3, 0.05)
    assert not sweep.within_spec(dict(good, steady_state_error_m=math.nan), 1e-3, 0.05)
