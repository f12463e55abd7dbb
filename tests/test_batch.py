"""
The compiled closed loop (fmtej_sim.batch) against the Python reference path.

The property: over random variations of everything a sweep varies (plant friction and
stiction, deadband, backlash, quantisation, noise, the loop's rates, latencies and jitters,
the arm's masses, gravity and task row, seeds, every law and its options), the compiled run's
metrics equal those of :func:`fmtej_sim.experiment.simulate` to 1e-9 relative.
"""

import math

from fmtej_sim import batch, runs
from fmtej_sim.scenario import load_scenario, parse
import numpy as np
import pytest

LAWS = ('open_loop', 'tej', 'mtej', 'mtej_i100', 'mtej_i250', 'fmtej', 'fmtej_rig')
TIMING = ('shoulder_rate_hz', 'shoulder_latency_s', 'shoulder_jitter_s', 'elbow_rate_hz',
          'elbow_latency_s', 'elbow_jitter_s', 'actuation_delay_s', 'actuation_jitter_s')


def random_variation(rng):
    """Return (scenario mapping, controller name): one random point of the sweep space."""
    src = load_scenario(str(rng.choice(['case2', 'case1', 'section5'])))
    src['duration'] = float(rng.choice([3.0, 4.0]))
    src['metrics'] = {'final_window_s': 1.0, 'transient_s': 1.0}
    plant = {'preset': str(rng.choice(['rig', 'table5']))}
    if rng.random() < 0.3:
        plant['loop'] = 'ideal'

    def maybe(key, value):
        if rng.random() < 0.5:
            plant[key] = value
    maybe('viscous', [float(rng.uniform(0, 0.02)), float(rng.uniform(0, 0.01))])
    if rng.random() < 0.5:
        c = [float(rng.uniform(0, 0.08)), float(rng.choice([0.0, rng.uniform(0, 0.01)]))]
        plant['coulomb'] = c
        plant['static'] = [c[0] * float(rng.uniform(1, 1.5)), c[1] * float(rng.uniform(1, 1.5))]
    maybe('deadband', float(rng.uniform(0, 0.03)))
    maybe('backlash', float(rng.uniform(0, 0.005)))
    maybe('encoder_counts', [float(rng.choice([0, 4096, 28672])), float(rng.choice([0, 2048]))])
    maybe('position_noise', [float(rng.uniform(0, 1e-3)), float(rng.uniform(0, 2e-3))])
    maybe('velocity_noise', [float(rng.uniform(0, 1e-3)), float(rng.uniform(0, 1e-2))])
    maybe('substeps', int(rng.integers(1, 3)))
    maybe('event_splits', int(rng.integers(0, 5)))
    if 'loop' not in plant:
        ranges = {'shoulder_rate_hz': [0.0, 100.0, 250.0, 333.0],
                  'elbow_rate_hz': [0.0, 30.0, 60.0]}
        for key, high in zip(TIMING, (None, 0.005, 0.002, None, 0.1, 0.01, 0.004, 0.001)):
            maybe(key, float(rng.choice(ranges[key])) if high is None
                  else float(rng.uniform(0, high)))
    if rng.random() < 0.4:
        arm = {}
        if rng.random() < 0.7:
            arm['masses'] = [float(rng.uniform(0.15, 0.4)), float(rng.uniform(0.08, 0.25))]
        if rng.random() < 0.4:
            arm['gravity'] = float(rng.choice([0.0, 0.5, 9.81]))
        if rng.random() < 0.3:
            arm['task'] = ['x']
        plant['arm'] = arm
    src['plant'] = plant
    src['seed'] = int(rng.integers(0, 1000))
    ctrl = {}
    for key, low, high in (('kp', 20, 80), ('kd', 30, 100)):
        if rng.random() < 0.5:
            ctrl[key] = float(rng.uniform(low, high))
    options = {'memory_source': 'applied', 'filter_cutoff_hz': float(rng.choice([0.0, 30.0])),
               'rate_discretisation': 'exact', 'integral_form': 'integral_of_gained_error',
               'memory_time_s': float(rng.uniform(0.002, 0.02)),
               'memory_gain_limit': float(rng.uniform(0.5, 1.0)),
               'ja_min': float(rng.uniform(0.0, 0.2))}
    for key, value in options.items():
        if rng.random() < 0.2:
            ctrl[key] = value
    if rng.random() < 0.2:
        ctrl.update(rest_error_m=float(rng.uniform(1e-4, 1e-3)),
                    rest_rate_mps=float(rng.uniform(1e-3, 5e-3)),
                    rest_leak_s=float(rng.choice([0.0, 0.5])))
    src['controller'] = ctrl
    return src, str(rng.choice(LAWS))


def assert_same_metrics(compiled, reference):
    """Every metric of the reference run, equal to 1e-9 relative (timing figures aside)."""
    checked = 0
    for key, value in reference.items():
        if key in ('wall_time_s', 'real_time_factor', 'engine'):
            continue
        other = compiled[key]
        if value is None or other is None or (isinstance(value, float) and math.isnan(value)):
            assert ((value is None and other is None)
                    or (math.isnan(value) and math.isnan(other))), key
            continue
        assert other == pytest.approx(value, rel=1e-9, abs=1e-300), key
        checked += 1
    assert checked >= 15


@pytest.mark.parametrize('seed', range(40))
def test_the_compiled_loop_gives_the_python_loops_metrics(seed):
    src, name = random_variation(np.random.default_rng(seed))
    scenario = parse(src)
    assert batch.unsupported(scenario, name) is None
    done, left = batch.run_tasks([('run', name, scenario)])
    assert left == [], f'the compiled run stopped: {src}'
    _, reference = runs.run_one(('run', name, scenario))
    assert done['run']['law_steps'] == reference['law_steps'] > 0
    assert_same_metrics(done['run'], reference)


def test_the_rig_case_through_the_compiled_loop_is_the_python_one_to_the_last_digit():
    # Case 2 on the rig's loop (stick-slip, noise, latencies, jitter, the observer): 10 s.
    src = load_scenario('case2')
    src['duration'] = 10.0
    scenario = parse(src)
    for name in ('fmtej', 'fmtej_rig'):
        done, left = batch.run_tasks([(name, name, scenario)])
        _, reference = runs.run_one((name, name, scenario))
        assert left == []
        for key, value in reference.items():
            if key not in ('wall_time_s', 'real_time_factor'):
                other = done[name][key]
                assert other == value or (value != value and other != other), key
        # Physical sanity of what was compared: the rig's variant holds the point quietly.
        if name == 'fmtej_rig':
            assert reference['steady_state_error_m'] < 1e-3
            assert reference['torque_std_nm'] < 0.05


def test_what_the_compiled_loop_does_not_cover_runs_on_the_python_path():
    src = load_scenario('case2')
    src['duration'] = 3.0
    src['metrics'] = {'final_window_s': 1.0, 'transient_s': 1.0}
    src['controller_overrides'] = {'tej': {'jacobian': 'mass_free'}}
    scenario = parse(src)
    assert 'jacobian' in batch.unsupported(scenario, 'tej')
    assert batch.unsupported(scenario, 'ann') is not None
    tasks = [(name, name, scenario) for name in ('tej', 'ann', 'fmtej')]
    done, left = batch.run_tasks(tasks)
    assert set(done) == {'fmtej'} and [t[0] for t in left] == ['tej', 'ann']
    compiled = runs.run_chunk(tasks, engine='compiled')
    python = runs.run_chunk(tasks, engine='python')
    for name in ('tej', 'ann', 'fmtej'):
        assert_same_metrics(compiled[name], python[name])
        assert python[name]['engine'] == 'python'
    assert [compiled[name]['engine'] for name in ('tej', 'ann', 'fmtej')] == [
        'python', 'python', 'compiled']
    with pytest.raises(ValueError, match='engine'):
        runs.run_chunk(tasks, engine='fast')


def test_a_compiled_run_that_stops_is_run_again_on_the_python_path(monkeypatch):
    # Random streams too short for the run (noise on every reading): the compiled loop stops
    # with 'the random streams ran out' instead of reading beyond them, and the task runs on
    # the Python path, whose metrics come back.
    src = load_scenario('case2')
    src['duration'] = 3.0
    src['metrics'] = {'final_window_s': 1.0, 'transient_s': 1.0}
    scenario = parse(src)
    real = batch._streams
    monkeypatch.setattr(batch, '_streams', lambda s: tuple(a[:100] for a in real(s)))
    done, left = batch.run_tasks([('run', 'fmtej', scenario)])
    assert done == {} and [t[0] for t in left] == ['run']
    assert 6 in batch.STOPS
    compiled = runs.run_chunk([('run', 'fmtej', scenario)], engine='compiled')['run']
    assert compiled['engine'] == 'python'
    assert_same_metrics(compiled, runs.run_one(('run', 'fmtej', scenario))[1])
