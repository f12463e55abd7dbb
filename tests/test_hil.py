"""Hardware-in-the-loop over an emulated serial line (multi-process, issue #6).

controller_node -> drive_node -> pty (pyserial, 115200 baud byte timing) -> emulated MCDC ->
motor model -> plant (rig_emulator_node), closing the loop on paper case 2, against the direct
loop plant_node + controller_node on the same rig preset. Both run in real time (the serial
line is real time). The test drives the drive node's lifecycle over its ChangeState service,
listens on the controller's reference and end-effector topics, and asserts the issue's bound:
the HIL steady-state error within 2x of the direct loop's or within 0.3 mm of it, whichever is
looser; and that the torque the drive reports (from the measured motor current) follows the
controller's command. Runs inside scripts/test.sh's private loopback-only network namespace.
"""

import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('serial')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from fmtej_sim.graph import arm_arguments, start_node, stop_process  # noqa: E402
from fmtej_sim.presets import build_plant, preset_dict  # noqa: E402

DURATION = 20.0          # s of reference; case 2 settles in about 7 s on the rig
RATE = 500.0             # controller rate (Hz), as in tests/test_graph.py
DRIVE_RATE = 100.0       # drive cycle (Hz): the default, docs/drive.md
Q0 = (-0.68, 1.57)
RIG_ARM = arm_arguments(build_plant(preset_dict('rig')).arm)


class Probe:
    """A node in a private context that records the loop and calls services."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('fmtej_hil_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.series = {'ref': [], 'ee': [], 'cmd': [], 'effort': []}
        self.drive_status = []
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for topic, key in (('fmtej/reference', 'ref'), ('fmtej/end_effector', 'ee')):
            self.node.create_subscription(
                PointStamped, topic, lambda m, k=key: self.series[k].append(
                    (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.point.y)), qos)
        self.node.create_subscription(
            Float64MultiArray, 'effort_controller/commands',
            lambda m: self.series['cmd'].append((time.monotonic(), m.data[0])), qos)
        self.node.create_subscription(
            JointState, 'joint_states',
            lambda m: self.series['effort'].append((time.monotonic(), m.effort[0])),
            qos_profile_sensor_data)
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: self.drive_status.extend(
                s for s in m.status if s.name == 'fmtej_drive'), qos)

    def spin_until(self, condition, timeout, procs):
        end = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < end, 'timed out waiting'
            for name, proc in procs.items():
                assert proc.poll() is None, f'{name} died:\n{stop_process(proc)}'
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, procs):
        self.spin_until(lambda: client.service_is_ready(), 20.0, procs)
        future = client.call_async(request)
        self.spin_until(future.done, 20.0, procs)
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _run_until_duration(probe, procs):
    def done():
        ref = probe.series['ref']
        return bool(ref) and ref[-1][0] - ref[0][0] >= DURATION
    probe.spin_until(done, DURATION * 3 + 30.0, procs)


def _steady_state_error(series):
    ref = dict(series['ref'])
    pairs = [(t, ref[t] - y) for t, y in series['ee'] if t in ref]
    t = np.array([p[0] for p in pairs])
    e = np.array([p[1] for p in pairs])
    return float(np.mean(np.abs(e[t >= t[-1] - 2.0]))), len(t)


def _controller():
    return start_node('fmtej_controller', 'controller_node', [
        '-p', f'control_rate_hz:={RATE}', '-p', 'trajectory:=case2', *RIG_ARM])


@pytest.fixture(scope='module')
def direct_loop():
    procs = {'controller': _controller(),
             'plant': start_node('fmtej_sim', 'plant_node', [
                 '-p', 'preset:=rig', '-p', 'sim_time:=false',
                 '-p', f'initial_q:=[{Q0[0]},{Q0[1]}]'])}
    probe = Probe()
    try:
        _run_until_duration(probe, procs)
    finally:
        probe.close()
        logs = ''.join(stop_process(p) for p in procs.values())
    return probe.series, logs


@pytest.fixture(scope='module')
def hil_loop(tmp_path_factory):
    link = str(tmp_path_factory.mktemp('hil') / 'mcdc')
    procs = {'rig': start_node('fmtej_sim', 'rig_emulator_node', [
        '-p', 'preset:=rig', '-p', f'initial_q:=[{Q0[0]},{Q0[1]}]', '-p', f'link_path:={link}',
        '-p', 'baud:=115200'])}
    probe = Probe()
    try:
        probe.spin_until(lambda: __import__('os').path.exists(link), 20.0, procs)
        procs['drive'] = start_node('fmtej_controller', 'drive_node', [
            '-p', f'port:={link}', '-p', 'baud:=115200', '-p', f'rate_hz:={DRIVE_RATE}',
            '-p', f'joint_offset_rad:={Q0[0]}'])
        procs['controller'] = _controller()
        change = probe.node.create_client(ChangeState, '/fmtej_drive/change_state')
        get = probe.node.create_client(GetState, '/fmtej_drive/get_state')
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            response = probe.call(change, ChangeState.Request(
                transition=Transition(id=transition)), procs)
            assert response.success, f'transition {transition} failed'
        assert probe.call(get, GetState.Request(), procs).current_state.label == 'active'
        _run_until_duration(probe, procs)
        response = probe.call(change, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_DEACTIVATE)), procs)
        assert response.success
        state = probe.call(get, GetState.Request(), procs).current_state.label
    finally:
        probe.close()
        logs = ''.join(f'--- {n}\n{stop_process(p)}' for n, p in procs.items())
    return probe.series, probe.drive_status, state, logs


def test_hil_loop_matches_the_direct_loop(direct_loop, hil_loop):
    direct, _ = direct_loop
    series, status, state, logs = hil_loop
    ss_direct, n_direct = _steady_state_error(direct)
    ss_hil, n_hil = _steady_state_error(series)
    active = [s for s in status if {kv.key: kv.value for kv in s.values}.get('state')
              == 'active']
    rates = [float({kv.key: kv.value for kv in s.values}['rate_hz']) for s in active[1:]]
    rtts = [float({kv.key: kv.value for kv in s.values}.get('round_trip_mean_ms', 'nan'))
            for s in active[1:]]
    print(f'steady-state error: HIL {ss_hil * 1e3:.3f} mm ({n_hil} steps), direct '
          f'{ss_direct * 1e3:.3f} mm ({n_direct} steps); drive rate '
          f'{np.median(rates) if rates else float("nan"):.1f} Hz, mean round trip '
          f'{np.nanmedian(rtts) if rtts else float("nan"):.3f} ms')
    assert n_hil > 0.25 * DURATION * RATE, f'too few control steps\n{logs}'
    # Issue #6: within 2x of the direct loop or within 0.3 mm of it, whichever is looser.
    assert ss_hil <= max(2.0 * ss_direct, ss_direct + 0.3e-3), (ss_hil, ss_direct, logs)
    assert state == 'inactive'


def test_the_drive_reports_the_torque_the_controller_commands(hil_loop):
    series, status, _, logs = hil_loop
    cmd = np.array(series['cmd'])
    eff = np.array(series['effort'])
    assert len(eff) > 0.5 * DURATION * DRIVE_RATE, f'joint_states too sparse\n{logs}'
    # The effort of each joint_states (from the measured motor current, through kM, N, eta)
    # against the controller's command one drive cycle earlier: the motor model and the
    # back-EMF compensation make the current the torque asks for, at speed too.
    t0 = eff[0, 0] + 1.0
    keep = eff[:, 0] > t0
    idx = np.searchsorted(cmd[:, 0], eff[keep, 0] - 1.0 / DRIVE_RATE) - 1
    valid = idx >= 0
    wanted = np.clip(cmd[idx[valid], 1], -0.5, 0.5)
    got = eff[keep][valid, 1]
    err = np.abs(got - wanted)
    print(f'reported - commanded torque: median {np.median(err) * 1e3:.2f} mN m, 90th '
          f'percentile {np.percentile(err, 90) * 1e3:.2f} mN m over {len(err)} cycles; '
          f'commands span {wanted.min():.3f} .. {wanted.max():.3f} N m')
    assert np.median(err) < 0.01, (np.median(err), logs)
    assert any(s.level == 0 for s in status), 'the drive never reported OK'
