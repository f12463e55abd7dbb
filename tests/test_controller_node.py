"""The controller node in one process (tier 2): parameters, safety, a lockstep loop over DDS.

The test plays the plant: it publishes the measured joint states of a simulated Table-5 arm,
spins until the node's command arrives, and steps the plant with it. The loop runs over real
ROS 2 topics (loopback only, scripts/test.sh runs in a private network namespace) in a private
rclpy Context.
"""

import math
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from fmtej_controller.controller_node import ControllerNode  # noqa: E402
from fmtej_controller.sampling import step_dt  # noqa: E402
from fmtej_sim.plant import Plant  # noqa: E402
from fmtej_sim.presets import build_plant, preset_dict  # noqa: E402

TABLE5_ARM = [Parameter('link_lengths_m', value=[0.5, 0.5]),
              Parameter('link_com_m', value=[0.25, 0.25]),
              Parameter('link_masses_kg', value=[0.5, 0.5]),
              Parameter('link_inertias_kgm2', value=[0.01, 0.01])]


@pytest.fixture
def graph(request):
    context = Context()
    rclpy.init(context=context)
    node = ControllerNode(context=context, parameter_overrides=TABLE5_ARM + [
        Parameter('control_rate_hz', value=200.0), Parameter('filter_cutoff_hz', value=50.0),
        Parameter('stale_timeout_s', value=0.5), *getattr(request, 'param', [])])
    peer = rclpy.create_node('fmtej_test_plant', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(peer)
    commands, diagnostics = [], []
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    peer.create_subscription(Float64MultiArray, 'effort_controller/commands',
                             lambda m: commands.append(list(m.data)), reliable)
    peer.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: diagnostics.append(m.status[0].message), reliable)
    shoulder = peer.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    elbow = peer.create_publisher(JointState, 'vision/joint_states', qos_profile_sensor_data)
    deadline = time.monotonic() + 10.0
    while (node.count_publishers('joint_states') < 1 or
           node.count_publishers('vision/joint_states') < 1 or
           node.count_subscribers('effort_controller/commands') < 1 or
           node.count_subscribers('/diagnostics') < 1) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    yield dict(node=node, peer=peer, executor=executor, commands=commands,
               diagnostics=diagnostics, shoulder=shoulder, elbow=elbow)
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()
    rclpy.try_shutdown(context=context)


def publish_state(g, q, qd):
    stamp = g['peer'].get_clock().now().to_msg()
    for pub, name, i in ((g['shoulder'], 'shoulder', 0), (g['elbow'], 'elbow', 1)):
        msg = JointState(name=[name], position=[q[i]], velocity=[qd[i]])
        msg.header.stamp = stamp
        pub.publish(msg)


def next_command(g, timeout=2.0):
    count = len(g['commands'])
    deadline = time.monotonic() + timeout
    while len(g['commands']) == count and time.monotonic() < deadline:
        g['executor'].spin_once(timeout_sec=0.01)
    assert len(g['commands']) > count, 'no command within the timeout'
    return g['commands'][-1]


def test_without_measurements_the_node_commands_zero_and_says_why(graph):
    for _ in range(5):
        assert next_command(graph) == [0.0]
    deadline = time.monotonic() + 3.0
    while not graph['diagnostics'] and time.monotonic() < deadline:
        graph['executor'].spin_once(timeout_sec=0.05)
    assert any('no shoulder measurement' in text for text in graph['diagnostics'])


def test_out_of_range_gain_is_rejected_with_its_reason_and_a_valid_one_applies(graph):
    node = graph['node']
    result = node.set_parameters([Parameter('kp', value=-5.0)])[0]
    assert not result.successful and result.reason
    result = node.set_parameters([Parameter('kd', value=35.0)])[0]
    assert result.successful
    assert node._controller.config.kd == 35.0
    assert node.get_parameter('kp').value == 40.0


def lockstep(graph, steps, target):
    """Step the Table-5 plant in lockstep with the node for ``steps`` of 5 ms; the errors."""
    params = build_plant(preset_dict('table5'))
    plant = Plant(params, [-0.68, 1.57])
    dt = 1.0 / 200.0
    errors = []
    for _ in range(steps):
        q, qd = plant.measure()
        publish_state(graph, q, qd)
        tau = next_command(graph)
        assert len(tau) == 1 and math.isfinite(tau[0]) and abs(tau[0]) <= 0.5 + 1e-12
        plant.step(tau, dt)
        errors.append(target - (0.5 * math.sin(plant.q[0]) + 0.5 * math.sin(sum(plant.q))))
    return errors


def test_lockstep_loop_over_topics_moves_the_arm_towards_the_target(graph):
    errors = lockstep(graph, 400, 0.2)    # 2 s of the case-2 move
    # The reference rises to 0.2 m in ~0.5 s; the arm starts at y = 0.074 m. Measured after
    # 2 s of node time: the error is below a third of the initial 126 mm.
    assert abs(errors[-1]) < 0.126 / 3


@pytest.mark.parametrize('graph', [[Parameter('trajectory', value='setpoint')]], indirect=True)
def test_setpoint_topic_moves_the_arm_to_each_target(graph):
    # Before any setpoint the reference holds where the arm is: y = 0.074 m, a tiny error.
    assert max(abs(e) for e in lockstep(graph, 40, 0.0740)) < 2e-3
    target = PointStamped()
    target.point.y = 0.15
    pub = graph['peer'].create_publisher(PointStamped, 'fmtej/setpoint', 10)
    deadline = time.monotonic() + 5.0
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        graph['executor'].spin_once(timeout_sec=0.05)
    pub.publish(target)
    graph['executor'].spin_once(timeout_sec=0.1)
    errors = lockstep(graph, 400, 0.15)   # note: a fresh plant, the same start
    # The node took the 0.15 m target: from 76 mm of error to a fraction of it in 2 s.
    assert abs(errors[0]) > 0.07 and abs(errors[-1]) < 0.076 / 3
    # A target beyond the reach is refused: the reference stays (the arm holds near 0.15 m).
    target.point.y = 5.0
    pub.publish(target)
    graph['executor'].spin_once(timeout_sec=0.1)
    node = graph['node']
    assert node._sup.reference.at(node._now() + 1e3)[0][0] == pytest.approx(0.15)


def test_stale_measurement_makes_the_node_command_zero(graph):
    publish_state(graph, [-0.68, 1.57], [0.0, 0.0])
    for _ in range(50):                   # a hold's zero may come before the sample is in
        if next_command(graph) != [0.0]:
            break
    assert graph['node']._sup.status == 'running'
    time.sleep(0.7)                       # beyond stale_timeout_s = 0.5
    # The law's command may still be in flight; the next one is the zero of the stale sample.
    commands = [next_command(graph) for _ in range(2)]
    assert commands[-1] == [0.0], commands
    assert 'stale' in graph['node']._sup.status


@pytest.mark.parametrize('graph', [[Parameter('control_rate_hz', value=1000.0)]], indirect=True)
def test_the_control_timer_ticks_only_while_samples_come(graph):
    """A 1 kHz timer over 100 Hz samples: the timer is armed by each sample and stopped by
    the first tick that finds nothing new, so the node ticks at most twice per sample
    (before: ten times, and a thousand times a second with no input at all, 47 % of a core),
    steps the law once per sample, and when the samples stop the quiet timer holds."""
    node = graph['node']
    for _ in range(20):
        graph['executor'].spin_once(timeout_sec=0.01)
    assert node._timer.is_canceled()                  # no input: no control ticks
    ticks, count = node._steps, len(graph['commands'])
    q, qd = [-0.68, 1.57], [0.0, 0.0]
    for _ in range(30):
        publish_state(graph, q, qd)
        next_command(graph)
        end = time.monotonic() + 0.01                 # the drive's 100 Hz cycle
        while time.monotonic() < end:
            graph['executor'].spin_once(timeout_sec=0.002)
    steps = [c for c in graph['commands'][count:] if c != [0.0]]
    assert len(steps) == 30, graph['commands'][count:]
    assert node._steps - ticks <= 2 * 30, node._steps - ticks
    # The samples stop: the stale rule's deadline holds (zero torque, and says why).
    assert next_command(graph, timeout=3.0) == [0.0]
    deadline = time.monotonic() + 3.0
    while not any('stale' in d for d in graph['diagnostics']) and time.monotonic() < deadline:
        graph['executor'].spin_once(timeout_sec=0.05)
    assert any('stale' in d for d in graph['diagnostics']), graph['diagnostics'][-3:]


def test_a_step_on_a_fresh_sample_integrates_over_the_time_between_the_samples():
    # Samples 10 ms apart picked up by 1 kHz ticks 11 ms apart: the law differences the two
    # samples, so its dt is theirs; without samples (every tick steps) the elapsed time; the
    # first step after a start or a hold, the nominal period.
    assert step_dt(1e-3, 5.011, 5.000, sample=4.9905, last_sample=4.9805) == pytest.approx(0.01)
    assert step_dt(1e-3, 5.011, 5.000) == pytest.approx(0.011)
    assert step_dt(1e-3, 5.011, None, sample=4.9905, last_sample=4.9805) == 1e-3


def publish_stamped(g, q, qd, seconds):
    """Both joints, stamped ``seconds`` (s) as given (a drive or camera with its own clock)."""
    from builtin_interfaces.msg import Time as TimeMsg
    sec = math.floor(seconds)
    stamp = TimeMsg(sec=int(sec), nanosec=int(round((seconds - sec) * 1e9)))
    for pub, name, i in ((g['shoulder'], 'shoulder', 0), (g['elbow'], 'elbow', 1)):
        msg = JointState(name=[name], position=[q[i]], velocity=[qd[i]])
        msg.header.stamp = stamp
        pub.publish(msg)


def spin_for(g, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        g['executor'].spin_once(timeout_sec=0.005)


def step_on(g, q, qd, seconds, timeout=2.0):
    """Publish a sample stamped ``seconds`` and spin until the node has taken it up (stepped
    on it or refused it, at the door or in the step), then 30 ms more for its command to
    arrive; the last command."""
    sampled, sup = g['node']._sampled, g['node']._sup
    refused = sup.refused_inputs
    publish_stamped(g, q, qd, seconds)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and sup.refused_inputs < refused + 2 and not any(
            v is not None and abs(v - seconds) < 1e-6
            for v in (sampled._last_stamp, sampled._refused)):
        g['executor'].spin_once(timeout_sec=0.005)
    spin_for(g, 0.03)
    return g['commands'][-1]


def _integral(node):
    return node._controller.accumulators()[0][0]


def _reenable(node):
    """Disable and enable the controller through its ~/enable service's callback."""
    from std_srvs.srv import SetBool
    for flag in (False, True):
        node._on_enable(SetBool.Request(data=flag), SetBool.Response())


@pytest.mark.parametrize('bad', [1000.0, 5.0])
def test_a_stamp_in_the_future_is_refused_and_locks_out_older_samples_until_reenabled(
        graph, bad):
    """Issue #13: a shoulder sample stamped in the future is refused (zero torque, a WARN
    status naming the reason) and nothing is integrated over it. Issue #25: stamps must
    increase, so the samples stamped before it are refused at the door (zero torque) until
    the controller is disabled and enabled; then the next good sample steps the law again as
    a first step (over the nominal period)."""
    node = graph['node']
    t0 = 100.0
    q, qd = [-0.68, 1.57], [0.0, 0.0]
    for k in range(5):                               # good samples every 5 ms
        assert step_on(graph, q, qd, t0 + 0.005 * k) != [0.0]
    integral = _integral(node)
    assert step_on(graph, q, qd, t0 + 0.02 + bad) == [0.0]    # the bad one
    assert 'more than' in node._sup.status and 'zero torque' in node._sup.status
    assert _integral(node) == integral                # nothing integrated over it
    spin_for(graph, 0.6)                              # the 0.5 s diagnostics period
    assert any('refused a sample' in m for m in graph['diagnostics'])
    assert step_on(graph, q, qd, t0 + 0.025) == [0.0]   # older than the newest accepted
    assert 'not newer than the newest accepted' in node._sup.status
    _reenable(node)
    command = step_on(graph, q, qd, t0 + 0.03)      # the next good sample
    assert command != [0.0] and node._sup.status == 'running'
    # A first step: it integrated over at most 5 ms: at most kI |e| dt with |e| <= 0.2 m.
    step = _integral(node) - integral
    assert abs(step) <= 0.005 * abs(node._controller.config.ki) * 0.2 + 1e-9


@pytest.mark.parametrize('jump', [1000.0, 5.0])
def test_a_sensor_clock_that_really_jumped_ahead_is_followed_after_one_refusal(graph, jump):
    """The stamps jump ahead once and go on from there (a drive restarted, a process stalled
    longer than the stale timeout): the first sample after the jump is refused, the next one
    steps the law as a first step, and the samples after it step it again."""
    node = graph['node']
    q, qd = [-0.68, 1.57], [0.0, 0.0]
    for k in range(5):
        assert step_on(graph, q, qd, 100.0 + 0.005 * k) != [0.0]
    assert step_on(graph, q, qd, 100.02 + jump) == [0.0] and 'refused' in node._sup.status
    integral = _integral(node)
    for k in range(1, 4):
        command = step_on(graph, q, qd, 100.02 + jump + 0.005 * k)
        assert command != [0.0] and node._sup.status == 'running', node._sup.status
    # Three steps of 5 ms each, nothing over the jump.
    step = _integral(node) - integral
    assert abs(step) <= 3 * 0.005 * abs(node._controller.config.ki) * 0.2 + 1e-9


def test_stamps_that_go_back_are_refused_at_the_door_whatever_came_before(graph):
    """Issue #25: a sample not newer than the newest accepted one is refused before it touches
    any state (zero torque, WARN), also when the stamps go on from there (every one of them,
    not every other); the next sample newer than the newest steps the law."""
    node = graph['node']
    q, qd = [-0.68, 1.57], [0.0, 0.0]
    for k in range(5):
        assert step_on(graph, q, qd, 100.0 + 0.005 * k) != [0.0]
    integral = _integral(node)
    for k in range(4):                                # 99.8, 99.805, ...: all behind
        assert step_on(graph, q, qd, 99.8 + 0.005 * k) == [0.0]
        assert 'not newer than the newest accepted' in node._sup.status
    assert _integral(node) == integral
    assert node._sup.refused_inputs == 2 * 4          # each shoulder and elbow message
    assert step_on(graph, q, qd, 100.025) != [0.0] and node._sup.status == 'running'


@pytest.mark.parametrize('position, rate', [(math.inf, 0.0), (math.nan, 0.0), (0.1, math.inf)])
def test_a_non_finite_elbow_is_refused_and_the_next_good_sample_commands(
        graph, position, rate):
    """Issue #25: an infinite or NaN value is refused at the door (zero torque, WARN); the
    law and its state never see it, and the next good sample commands at once."""
    from builtin_interfaces.msg import Time as TimeMsg
    node = graph['node']
    q, qd = [-0.68, 1.57], [0.0, 0.0]
    for k in range(5):
        assert step_on(graph, q, qd, 100.0 + 0.005 * k) != [0.0]
    integral = _integral(node)
    msg = JointState(name=['elbow'], position=[position], velocity=[rate])
    msg.header.stamp = TimeMsg(sec=100, nanosec=22_000_000)
    graph['elbow'].publish(msg)
    deadline = time.monotonic() + 2.0
    while node._sup.refused_inputs == 0 and time.monotonic() < deadline:
        graph['executor'].spin_once(timeout_sec=0.005)
    spin_for(graph, 0.03)
    assert graph['commands'][-1] == [0.0] and 'not finite' in node._sup.status
    assert _integral(node) == integral
    assert step_on(graph, q, qd, 100.025) != [0.0] and node._sup.status == 'running'


def test_samples_stamped_zero_are_refused(graph):
    """An unset stamp (0) on a node that runs on the wall clock: refused at the door."""
    node = graph['node']
    q, qd = [-0.68, 1.57], [0.0, 0.0]
    for _ in range(3):
        publish_stamped(graph, q, qd, 0.0)            # all-zero stamps
        spin_for(graph, 0.02)
    assert 'unset stamp' in node._sup.status and node._sup.refused_inputs == 6
    deadline = time.monotonic() + 1.0                 # the refusal's zero, on its way
    while graph['commands'][-1:] != [[0.0]] and time.monotonic() < deadline:
        graph['executor'].spin_once(timeout_sec=0.01)
    assert graph['commands'] and set(map(tuple, graph['commands'])) == {(0.0,)}


def test_use_sim_time_cannot_be_changed_on_a_running_controller(graph):
    result = graph['node'].set_parameters([Parameter('use_sim_time', value=True)])[0]
    assert not result.successful and 'use_sim_time' in result.reason
    assert graph['node'].get_parameter('use_sim_time').value is False


def test_the_latency_figures_count_from_the_sample_stamp_and_split_off_its_arrival(graph):
    """Samples stamped 20 ms before they are sent: the arrival figure is those 20 ms plus the
    transport, and the sample-to-command latency adds the law's step and the publication."""
    node, peer = graph['node'], graph['peer']
    for _ in range(40):
        stamp_ns = peer.get_clock().now().nanoseconds - 20_000_000
        for pub, name, q in ((graph['shoulder'], 'shoulder', -0.68),
                             (graph['elbow'], 'elbow', 1.57)):
            msg = JointState(name=[name], position=[q], velocity=[0.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            pub.publish(msg)
        next_command(graph)
        time.sleep(0.005)
    figures = node._timing.summary(200.0)
    arrival = figures['shoulder_arrival_latency_p50_ms']
    assert 20.0 <= arrival < 70.0, figures
    assert figures['shoulder_latency_p50_ms'] > arrival, figures
    assert figures['shoulder_arrival_latency_p99_ms'] >= arrival, figures


@pytest.mark.parametrize('law, ki', [('mtej_i100', 100.0), ('mtej_i250', 250.0),
                                     ('fmtej_rig', 350.0)])
def test_the_gains_default_to_the_chosen_laws_own_with_their_ranges(law, ki):
    """The node's gain parameters are declared from the law's configuration: a fixed
    integrator gets its own kI (the node used to give every law 350), and each parameter
    carries the unit and range of its LawConfig field."""
    from fmtej_controller.laws import law_config
    context = Context()
    rclpy.init(context=context)
    node = ControllerNode(context=context, parameter_overrides=[
        Parameter('controller', value=law)])
    try:
        assert node.get_parameter('ki').value == ki
        assert node._controller.config.ki == ki == law_config(law).ki
        assert node.get_parameter('kp').value == law_config(law).kp
        described = node.describe_parameters(['kp', 'e_max_m'])
        assert 'N/m' in described[0].description and '(m)' in described[1].description
        span = described[0].floating_point_range[0]
        assert (span.from_value, span.to_value) == (0.0, 1000.0)
        refused = node.set_parameters([Parameter('kp', value=-4.0)])[0]
        assert not refused.successful
        assert node._controller.config.kp == law_config(law).kp
        # The node's own settings are declared the same way, from NodeSettings.
        rate, stale = node.describe_parameters(['control_rate_hz', 'stale_timeout_s'])
        assert rate.read_only and '(Hz)' in rate.description
        assert (rate.floating_point_range[0].from_value,
                rate.floating_point_range[0].to_value) == (10.0, 5000.0)
        assert not node.set_parameters([Parameter('stale_timeout_s', value=20.0)])[0].successful
        assert node.set_parameters([Parameter('stale_timeout_s', value=0.2)])[0].successful
        assert node._sup.stale_timeout == 0.2
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_the_neural_network_baseline_runs_in_the_node_with_fixed_settings():
    """controller: ann builds the section-5 baseline through the registry; it has no gains
    to retune, so its shared settings are read-only and the laws' gains are not declared."""
    from fmtej_controller.ann import AdaptiveNeuralController
    context = Context()
    rclpy.init(context=context)
    node = ControllerNode(context=context, parameter_overrides=TABLE5_ARM + [
        Parameter('controller', value='ann'), Parameter('torque_limit_nm', value=0.4)])
    try:
        assert isinstance(node._controller, AdaptiveNeuralController)
        assert node._controller.config.torque_limit == 0.4
        assert not node.has_parameter('kp')
        refused = node.set_parameters([Parameter('torque_limit_nm', value=0.3)])[0]
        assert not refused.successful and node._controller.config.torque_limit == 0.4
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_run_node_reports_a_bad_setting_as_status_2_and_a_fault_while_spinning_as_itself(
        capsys):
    """A ValueError while the node is made is a bad parameter (status 2, one line); one
    raised by a callback while it runs is a fault of the node and keeps its traceback (it
    used to be reported as a bad parameter too)."""
    from rclpy.node import Node
    from fmtej_controller.node_runner import run_node

    class Misconfigured(Node):
        def __init__(self):
            super().__init__('fmtej_misconfigured')
            raise ValueError('kp must be >= 0')

    class Faulty(Node):
        def __init__(self):
            super().__init__('fmtej_faulty')
            self.create_timer(0.01, self._fail)

        def _fail(self):
            raise ValueError('a fault in a callback')

    with pytest.raises(SystemExit) as exit_:
        run_node(Misconfigured, args=[])
    assert exit_.value.code == 2
    assert 'Misconfigured: kp must be >= 0' in capsys.readouterr().err
    with pytest.raises(ValueError, match='a fault in a callback'):
        run_node(Faulty, args=[])


@pytest.mark.parametrize('graph', [[Parameter('joint_names', value=['j_active', 'j_free'])]],
                         indirect=True)
def test_joint_names_are_a_parameter(graph):
    """A rig whose drivers name the joints otherwise: the node reads the names it is given
    (and refuses, naming its joints, the messages that name only the default ones)."""
    publish_state(graph, [-0.68, 1.57], [0.0, 0.0])        # 'shoulder' and 'elbow'
    spin_for(graph, 0.1)
    assert ("names none of the joints ['j_active', 'j_free']"
            in graph['node']._sup.status)
    stamp = graph['peer'].get_clock().now().to_msg()
    for pub, name, q in ((graph['shoulder'], 'j_active', -0.68),
                         (graph['elbow'], 'j_free', 1.57)):
        msg = JointState(name=[name], position=[q], velocity=[0.0])
        msg.header.stamp = stamp
        pub.publish(msg)
    for _ in range(50):
        if next_command(graph) != [0.0]:
            break
    assert graph['node']._sup.status == 'running'
