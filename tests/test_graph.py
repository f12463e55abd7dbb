"""Multi-process: the simulated graph over DDS in lockstep, recorded and analysed from its bag,
against the offline run of the same scenario (issues #4 and #13).

``fmtej_sim.graph.run_graph`` starts the installed plant, controller and recorder executables
(what ``ros2 run`` starts, with the params file it writes). The plant runs in sim time and in
lockstep: after each step that delivered a sample it announces a tick and waits for the
controller's answer, so the loop's delay is the modelled one (docs/plant.md) and not the
machine's. ``fmtej-analyze`` rebuilds the series on the plant's steps from
``sim/ground_truth`` with the true error, as ``fmtej-experiment`` logs it; issue #13 asks for
the steady-state error and RMS within 2 %, the torque std after the transient within 5 %, and
every control step in the bag. Inside scripts/test.sh's loopback-only network namespace.
"""

import json

import pytest

pytest.importorskip('rclpy')

from fmtej_sim.analyze import analyze_bag, plant_arm  # noqa: E402
from fmtej_sim.experiment import simulate  # noqa: E402
from fmtej_sim.graph import run_graph  # noqa: E402
from fmtej_sim.scenario import apply_override, load_scenario, parse  # noqa: E402

# (scenario, plant, controller, duration s): the paper's simulation on the ideal loop, its
# neural-network baseline (section 5, built by the node through the registry like any law),
# and the rig's controller through the rig's loop (sampled, delayed sensors, observer).
CASES = [('case2', 'table5', 'fmtej', 12.0), ('case1', 'table5', 'fmtej', 12.0),
         ('section5', 'table5', 'ann', 5.0), ('case2', 'rig', 'fmtej_rig', 14.0)]
IDS = [f'{c[0]}-{c[1]}-{c[2]}' for c in CASES]
COMPARED = ('steady_state_error_m', 'rms_error_m', 'torque_std_nm', 'overshoot_percent',
            'control_energy_n2m2s', 'torque_chatter_nm_per_s', 'law_steps')


def scenario_for(name, plant, duration):
    scenario = load_scenario(name)
    apply_override(scenario, f'plant={plant}')
    scenario['duration'] = duration
    return parse(scenario)


def graph_run(tmp_path_factory, case, tag):
    name, plant, controller, duration = case
    out = tmp_path_factory.mktemp(f'{tag}-{name}-{plant}')
    bag = run_graph(scenario_for(name, plant, duration), controller, out, log=lambda _: None)
    cols, record = analyze_bag(bag, out / 'analysis', 'bag', trajectory_name=name,
                               plots=False, arm=plant_arm(out / 'params.yaml'))
    return cols, record, out


@pytest.fixture(scope='module', params=CASES, ids=IDS)
def graph_and_offline(request, tmp_path_factory):
    name, plant, controller, duration = request.param
    cols, record, out = graph_run(tmp_path_factory, request.param, 'graph')
    offline = simulate(scenario_for(name, plant, duration), controller)
    return request.param, cols, record, offline, out


def test_graph_in_lockstep_equals_the_offline_experiment(graph_and_offline):
    (name, plant, controller, duration), cols, record, (ocols, offline, _, _), out = \
        graph_and_offline
    m = record['metrics']
    print(f'{name} {plant} {controller}: ' + ', '.join(
        f'{k} graph {m[k]} offline {offline[k]}' for k in COMPARED))
    # Every plant step and every control step is in the bag (the run is the offline one's
    # grid: 1 ms steps from 0 to the duration) ...
    assert record['series']['truth_samples'] == len(ocols['t'])
    assert m['law_steps'] == offline['law_steps']
    # ... and the loop is the offline one: the bounds, 2 % and 5 % ...
    for key, tolerance in (('steady_state_error_m', 0.02), ('rms_error_m', 0.02),
                           ('torque_std_nm', 0.05)):
        assert m[key] == pytest.approx(offline[key], rel=tolerance), key
    # ... met with room: the lockstep graph reproduces the offline run to the last bit.
    for key in COMPARED:
        if offline[key] is None:                     # no overshoot in tracking
            assert m[key] is None, key
        else:
            assert m[key] == pytest.approx(offline[key], rel=1e-9, abs=1e-15), key
    # The run's exact parameters sit beside the bag; the bag knows which law ran.
    params = (out / 'params.yaml').read_text()
    assert f'preset: {plant}' in params and f'trajectory: {name}' in params
    assert 'lockstep: true' in params
    assert record['controller'] == controller
    assert json.loads((out / 'analysis' / 'bag' / 'metrics.json').read_text())['metrics'][
        'steady_state_error_m'] == m['steady_state_error_m']
    # The plant answered every tick (none timed out).
    assert ', 0 lockstep timeouts: stopping' in (out / 'plant.log').read_text()


def test_two_graph_runs_with_one_seed_give_the_same_metrics(tmp_path_factory,
                                                            graph_and_offline):
    case, _, record, _, _ = graph_and_offline
    if case != CASES[-1]:
        pytest.skip('one case is enough: the rig loop has the most to go wrong (jitter, '
                    'observer, latencies)')
    again = graph_run(tmp_path_factory, case, 'again')[1]
    for key in COMPARED:
        assert again['metrics'][key] == record['metrics'][key], key


def test_the_graph_with_tf_records_the_whole_arms_tf_and_the_named_state(tmp_path):
    """fmtej-graph --tf: joint_state_merger and the wheel environment's robot_state_publisher
    beside the lockstep graph. Every link of the URDF is reachable from base_link through the
    bag's /tf and /tf_static, the tip placed by TF is the forward kinematics of the joint
    state it came from, and fmtej/controller_state carries fmtej/state's rows by name."""
    import math
    from pathlib import Path

    import numpy as np
    from rosbags.highlevel import AnyReader

    from fmtej_controller import urdf_tf
    from fmtej_controller.arm import forward_kinematics
    from fmtej_controller.controller_settings import STATE_NAMES
    from fmtej_controller.rig import urdf_path
    from fmtej_sim.presets import build_plant, preset_dict

    bag = run_graph(scenario_for('case2', 'rig', 4.0), 'fmtej_rig', tmp_path,
                    log=lambda _: None, tf=True)
    joints = urdf_tf.urdf_joints(urdf_path().read_text())
    edges, tips, states, named = set(), [], {}, {}
    positions = {}                      # stamp -> {joint: position} of robot/joint_states
    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic in ('/tf', '/tf_static'):
                for t in msg.transforms:
                    edges.add((t.header.frame_id, t.child_frame_id))
                    if t.child_frame_id == 'link2':
                        stamp = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                        tr = t.transform.translation
                        tips.append((stamp, (tr.x, tr.y)))
            elif conn.topic == '/robot/joint_states':
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                positions[stamp] = dict(zip(msg.name, msg.position))
            elif conn.topic == '/fmtej/state':
                states[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = list(msg.position)
            elif conn.topic == '/fmtej/controller_state':
                named[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = [
                    getattr(msg, n.lower()) for n in STATE_NAMES]
    # Complete: every link below base_link, each by a transform in the bag.
    links = {j.child for j in joints}
    reached, frontier = {'base_link'}, ['base_link']
    while frontier:
        parent = frontier.pop()
        for a, b in edges:
            if a == parent and b not in reached:
                reached.add(b)
                frontier.append(b)
    assert links <= reached, f'no transform to {sorted(links - reached)}'
    assert 'fmtej_base' in reached          # the vision node's frame
    # The elbow's place (link2's origin in link1) is the URDF's; the tip from the chain is
    # the core's forward kinematics of the merged joint state.
    assert len(tips) > 50 and len(positions) > 50
    arm = build_plant(preset_dict('rig')).arm
    for stamp, q in list(positions.items())[::10]:
        tip = urdf_tf.chain_position(joints, q, 'base_link', 'tip_link')
        np.testing.assert_allclose(tip[:2], forward_kinematics(arm, [q['shoulder'],
                                                                     q['elbow']]), atol=1e-9)
    # The named state: the same rows as fmtej/state, for the same stamps.
    common = sorted(set(states) & set(named))
    assert len(common) > 0.9 * len(states) > 100
    for key in common:
        a, b = np.array(states[key]), np.array(named[key])
        assert np.array_equal(np.isnan(a), np.isnan(b)) and np.allclose(
            a[~np.isnan(a)], b[~np.isnan(b)], rtol=0, atol=0), key
    assert not any(math.isnan(v) for v in named[common[-1]][:3])
