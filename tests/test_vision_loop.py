"""Multi-process: the closed loop through the camera and the vision node (issue #5).

plant_node renders camera frames (fmtej_sim.camera, rig camera preset: 640x480, 60 fps,
10 ms latency, noise and blur) instead of publishing the elbow; vision_node measures the elbow
from them; controller_node (fmtej_rig) closes the loop on case 2 (rig arm). The same run fed
the plant's true elbow angle is the reference. Both through fmtej_sim.graph.run_graph, metrics
from the recorded bags, steady-state error and torque quality. Inside scripts/test.sh's
loopback-only network namespace.
"""

import pytest

pytest.importorskip('rclpy')

from fmtej_sim.analyze import analyze_bag  # noqa: E402
from fmtej_sim.graph import run_graph  # noqa: E402
from fmtej_sim.scenario import apply_override, load_scenario, parse  # noqa: E402

DURATION = 20.0      # case 2 on the rig arm settles in about 7 s
# The elbow exactly as the plant has it (no measurement noise) for the reference run.
TRUE_ELBOW = 'plant.position_noise=[0.0, 0.0]'
# Both runs on the ideal loop (every plant step sampled, no latency), so that the elbow's
# source is the only difference: the camera has its own rate and latency (the camera preset),
# the reference the plant's every step. The rig's loop is the subject of tests/test_loop.py.
IDEAL_LOOP = 'plant.loop=ideal'
# The rig's controller: the paper's literal law chatters through the camera's rate and
# latency (measured here: torque std 0.37 N m after 10 s and 18.6 % of the time at the
# limit, against 0.07 N m on the true elbow; docs/control-laws.md has the causes).
CONTROLLER = 'fmtej_rig'


def run(tmp_path_factory, name, camera):
    scenario = load_scenario('case2')
    for assignment in (f'duration={DURATION}', TRUE_ELBOW, 'plant.velocity_noise=[0.0005, 0.0]',
                       IDEAL_LOOP):
        apply_override(scenario, assignment)
    out = tmp_path_factory.mktemp(name)
    bag = run_graph(parse(scenario), CONTROLLER, out, camera=camera, log=lambda _: None)
    return analyze_bag(bag, out / 'analysis', 'bag', trajectory_name='case2', plots=False)[1]


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    return (run(tmp_path_factory, 'truth', None), run(tmp_path_factory, 'vision', {}))


def test_loop_through_the_camera_matches_the_loop_on_the_true_elbow(runs):
    truth, vision = runs
    counts = vision['topics']
    # The elbow really came from the vision node: about one sample per frame (60 fps).
    assert counts['/vision/joint_states'] > 0.8 * 60.0 * DURATION, counts
    assert truth['topics']['/vision/joint_states'] > 0.8 * 1000.0 * DURATION
    ss_truth = truth['metrics']['steady_state_error_m']
    ss_vision = vision['metrics']['steady_state_error_m']
    print(f'case 2 steady-state error: through the camera {ss_vision * 1e3:.3f} mm, true '
          f'elbow {ss_truth * 1e3:.3f} mm; RMS {vision["metrics"]["rms_error_m"] * 1e3:.2f} '
          f'vs {truth["metrics"]["rms_error_m"] * 1e3:.2f} mm')
    # Issue #5: within 2x of the true-elbow run or within 0.3 mm of it, whichever is looser.
    assert ss_vision <= max(2.0 * ss_truth, ss_truth + 0.3e-3), (ss_vision, ss_truth)
    # And the move happened: the 0.2 m step, not a loop that sat still.
    assert vision['metrics']['rms_error_m'] < 0.05
    # The torque is judged too: through the camera as quiet as on the true elbow (within 2x,
    # or 0.02 N m), and not pinned at the limit.
    std_truth, std_vision = (r['metrics']['torque_std_nm'] for r in (truth, vision))
    at_limit = vision['metrics']['torque_at_limit_fraction']
    print(f'torque std after 10 s: through the camera {std_vision:.4f} N m, true elbow '
          f'{std_truth:.4f} N m; at the limit {at_limit * 100:.1f} % of the time')
    assert std_vision <= max(2.0 * std_truth, std_truth + 0.02), (std_vision, std_truth)
    assert at_limit <= 0.05, at_limit
