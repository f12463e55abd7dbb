"""Multi-process: the simulated graph over DDS, recorded and analysed from its bag (issue #4).

``fmtej_sim.graph.run_graph`` starts the installed plant, controller and recorder executables
(what ``ros2 run`` starts, with the params file it writes), the plant in sim time at half real
time so that two cores hold the 500 Hz control timer beside the 1 kHz plant. The metrics are
read from the recorded bag by ``fmtej-analyze``'s own code and compared with the offline
``fmtej-experiment`` run of the same scenario and controller. It all runs inside
scripts/test.sh's private loopback-only network namespace.
"""

import json

import pytest

pytest.importorskip('rclpy')

from fmtej_sim.analyze import analyze_bag  # noqa: E402
from fmtej_sim.experiment import simulate  # noqa: E402
from fmtej_sim.graph import run_graph  # noqa: E402
from fmtej_sim.scenario import apply_override, load_scenario  # noqa: E402

RATE = 500.0         # control rate (Hz), what fmtej-graph runs by default
TIME_SCALE = 0.5     # simulated seconds per wall second

# (scenario, metric the issue names for it)
CASES = [('case2', 'steady_state_error_m'), ('case1', 'rms_error_m')]


def table5_scenario(name):
    scenario = load_scenario(name)
    apply_override(scenario, 'plant=table5')
    scenario['controllers'] = ['fmtej']
    return scenario


@pytest.fixture(scope='module', params=CASES, ids=[c[0] for c in CASES])
def graph_and_offline(request, tmp_path_factory):
    name, metric = request.param
    out = tmp_path_factory.mktemp(name)
    bag = run_graph(table5_scenario(name), 'fmtej', out, RATE, TIME_SCALE, log=lambda _: None)
    cols, record = analyze_bag(bag, out / 'analysis', 'bag', trajectory_name=name, plots=False)
    offline = table5_scenario(name)
    apply_override(offline, f'control_period={1.0 / RATE}')
    return name, metric, cols, record, simulate(offline, 'fmtej')[1], out


def test_graph_over_dds_matches_the_offline_experiment(graph_and_offline):
    name, metric, cols, record, offline, out = graph_and_offline
    duration = load_scenario(name)['duration']
    # The loop ran the whole scenario (the plant waited for the controller and the recorder,
    # then stopped itself at the duration) ...
    assert record['metrics']['duration_s'] == pytest.approx(duration, abs=0.05)
    # ... with the controller stepping: dropped timer ticks are integrated over (elapsed dt),
    # so the physics below does not need every tick, only a working loop.
    assert record['series']['samples'] > 0.5 * duration * RATE, record['series']
    dds, ref = record['metrics'][metric], offline[metric]
    print(f'{name} {metric}: over DDS {dds * 1e3:.3f} mm, offline {ref * 1e3:.3f} mm, '
          f'{record["series"]["samples"]} control steps')
    # Issue #4: within 1.5x of the offline run or within 0.2 mm of it, whichever is looser.
    assert dds <= max(1.5 * ref, ref + 0.2e-3), (dds, ref)
    # The run's exact parameters sit beside the bag; the bag knows which law ran.
    params = (out / 'params.yaml').read_text()
    assert 'preset: table5' in params and f'trajectory: {name}' in params
    assert record['controller'] == 'fmtej'
    assert json.loads((out / 'analysis' / 'bag' / 'metrics.json').read_text())['metrics'][
        metric] == dds
