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
# Controller rate (Hz), the same in both loops: the drive's cycle (100 Hz, docs/drive.md) gives
# a fresh shoulder sample each controller step; the law's derivative terms see repeated samples
# when it runs faster than its measurements (measured: a limit cycle at 500 Hz over 100 Hz).
RATE = 100.0
FILTER_HZ = 40.0         # the command low-pass must stay below RATE / 2
DRIVE_RATE = 100.0       # drive cycle (Hz): the default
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
        '-p', f'control_rate_hz:={RATE}', '-p', f'filter_cutoff_hz:={FILTER_HZ}',
        '-p', 'trajectory:=case2', *RIG_ARM])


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
            '-p', f'joint_offset_rad:={Q0[0]}', '-p', 'send_on_command:=true',
            # A loaded CI machine stalls processes for tens of ms: a longer reply timeout
            # than the 50 ms default keeps that from reading as a dead drive.
            '-p', 'reply_timeout_s:=0.2',
            # LCC = LPC: the direct loop's plant has no thermal current limit either (the
            # rig's would cut the law's chattering torque to 0.2 N m: docs/drive.md).
            '-p', 'continuous_current_a:=3.5'])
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
    # Physics that holds on any machine: the loop is closed through the serial line and
    # settles from the 0.2 m step (case 2) to within 10% of it.
    assert ss_hil < 0.02, (ss_hil, logs)
    achieved = float(np.median(rates)) if rates else 0.0
    bound = max(2.0 * ss_direct, ss_direct + 0.3e-3)
    if ss_hil > bound and achieved < 0.8 * DRIVE_RATE:
        # The serial cycle is real time; a machine that starves the three processes slows
        # it (measured on a shared 2-core machine: 50-70 Hz, and 3-15 mm). The issue's
        # bound is for a drive cycle near its rate; say so instead of passing or hiding it.
        pytest.xfail(f'drive cycle at {achieved:.0f} Hz of {DRIVE_RATE:g} Hz (machine too '
                     f'loaded): HIL {ss_hil * 1e3:.2f} mm > bound {bound * 1e3:.2f} mm')
    # Issue #6: within 2x of the direct loop or within 0.3 mm of it, whichever is looser.
    assert ss_hil <= bound, (ss_hil, ss_direct, logs)
    assert state == 'inactive'


def test_the_drive_reports_the_torque_the_controller_commands(hil_loop):
    series, status, _, logs = hil_loop
    cmd = np.array(series['cmd'])
    eff = np.array(series['effort'])
    assert len(eff) > 0.5 * DURATION * DRIVE_RATE, f'joint_states too sparse\n{logs}'
    # The effort of joint_states (from the measured motor current, through kM, N, eta) against
    # the controller's command, both averaged over 0.25 s windows: the law chatters between
    # cycles (in the direct loop too), so single samples cannot be paired, but the torque the
    # motor makes must follow the torque asked for, at speed too (back-EMF compensation).
    t0, t1 = eff[0, 0] + 1.0, eff[-1, 0]
    edges = np.arange(t0, t1, 0.25)
    pairs = []
    for a, b in zip(edges[:-1], edges[1:]):
        e = eff[(eff[:, 0] >= a) & (eff[:, 0] < b), 1]
        c = np.clip(cmd[(cmd[:, 0] >= a) & (cmd[:, 0] < b), 1], -0.5, 0.5)
        if len(e) and len(c):
            pairs.append((c.mean(), e.mean()))
    pairs = np.array(pairs)
    err = np.abs(pairs[:, 1] - pairs[:, 0])
    print(f'reported - commanded torque (0.25 s means): median {np.median(err) * 1e3:.2f} '
          f'mN m, max {err.max() * 1e3:.2f} mN m over {len(err)} windows; commanded means '
          f'{pairs[:, 0].min():.3f} .. {pairs[:, 0].max():.3f} N m')
    assert np.median(err) < 0.02, (np.median(err), logs)
    assert any(s.level == 0 for s in status), 'the drive never reported OK'
