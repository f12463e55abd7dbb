"""Controller node: the paper's control laws on the rig's loop (issues #4, #12, #13).

A thin adapter over :mod:`fmtej_controller.supervisor` (the reference, the hold, refusal and
watchdog rules), :mod:`fmtej_controller.sampling` (when the law steps and on what) and the
controller of :mod:`fmtej_controller.registry` (any law, or the neural-network baseline):
parameters in, stamped joint samples in, one law step per fresh shoulder sample, the effort
command and the step's state out. It steps on its timer
(``trigger: timer``), in the shoulder sample's callback (``trigger: sample``), or on the
simulated plant's ticks (``lockstep``). It commands zero torque, and says why on
``/diagnostics``, whenever it is disabled, a measurement is missing, stale or not finite, or a
sample is refused (its stamp not newer than the last, jumped beyond the stale timeout, or
frozen): at once, then every :data:`fmtej_controller.supervisor.HOLD_REPEAT_S` (20 ms) while
that lasts. Measurements beyond ``max_input_rate_hz`` per topic (a flood) are dropped on
arrival, counted and reported on ``/diagnostics``
(:class:`fmtej_controller.sampling.InputGuard`), so the control step and the watchdog keep
running.

Topics (relative names): subscribes ``joint_states`` (the shoulder, from the drive or the
plant), ``vision/joint_states`` (the elbow) and in lockstep ``sim/lockstep``; publishes
``effort_controller/commands`` (std_msgs/Float64MultiArray, [shoulder torque N m]),
``fmtej/state`` (sensor_msgs/JointState, one per step: :data:`STATE_NAMES`, stamped with the
shoulder sample the step answers), with ``legacy_topics`` also ``fmtej/reference``,
``fmtej/end_effector`` and ``fmtej/debug``, and ``/diagnostics``.
Services: ``~/enable`` (std_srvs/SetBool), ``~/reset_integrator`` (std_srvs/Trigger).
"""

from dataclasses import dataclass, replace
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool, Trigger

from fmtej_controller.arm import PlanarArm
from fmtej_controller.laws import ControlConfigError, INTERNAL_NAMES, LawConfig
from fmtej_controller.node_runner import (declare_parameters, diagnostics_message, EXECUTORS,
                                          refuse_use_sim_time_changes, run_node)
from fmtej_controller.parameters import ARM_PARAMETERS, described, parameter_specs
from fmtej_controller.registry import build_controller, CONTROLLER_NAMES, controller_config
from fmtej_controller.rig import rig_arm_fields
from fmtej_controller.sampling import (InputGuard, ns_to_time,  # noqa: F401
                                       SampledController, stamp_to_ns, step_dt)
from fmtej_controller.supervisor import ReferenceSource, Supervisor, TimingStats
from fmtej_controller.trajectories import PAPER_TRAJECTORIES

JOINT_NAMES = ('shoulder', 'elbow')
"""The rig's joints, in the order of the arm model (joint 0 active, joint 1 passive): the
default of the ``joint_names`` parameter."""

STATE_NAMES = ('tau_cmd', 'y_des', 'y', 'step_time', 'commanded', 'tick') + INTERNAL_NAMES
"""The entries of fmtej/state (sensor_msgs/JointState, ``name`` and ``position``): the
command (N m), the reference and the end-effector the law used (m; NaN when the tick had no law
step), the node time of the step (s), whether this tick sent a command (1: a law step or a
hold's zero; 0: nothing was due), the lockstep tick it answers (-1 without lockstep), then the
law's internals (:data:`fmtej_controller.laws.INTERNAL_NAMES`)."""


@dataclass(frozen=True)
class NodeSettings:
    """The controller node's own parameters (the law's come from its configuration, the arm
    model's from the rig's URDF): declared from these fields by
    :func:`fmtej_controller.node_runner.declare_parameters`."""

    controller: str = described(
        'fmtej_rig', f'controller: one of {", ".join(CONTROLLER_NAMES)} (fmtej_rig: the fuzzy '
        "MTEJ for the rig's loop, docs/control-laws.md; ann: the section-5 neural-network "
        'baseline)', read_only=True)
    control_rate_hz: float = described(1000.0, 'timer rate of the control step', unit='Hz',
                                       low=10.0, high=5000.0, read_only=True)
    trajectory: str = described(
        'case2', f'reference: {", ".join(PAPER_TRAJECTORIES)}, or setpoint (targets y in m on '
        'fmtej/setpoint, geometry_msgs/PointStamped)', read_only=True)
    setpoint_rate: float = described(
        10.0, 'with trajectory setpoint: the reference moves to a new target as eq. (29), '
        'y0 + (y - y0)(1 - exp(-rate t)); 10 as case 2', unit='1/s', low=0.01, high=1000.0)
    stale_timeout_s: float = described(0.05, 'a measurement older than this commands zero '
                                       'torque', unit='s', low=1e-3, high=10.0)
    watchdog_timeout_s: float = described(
        0.5, 'wall-clock seconds without any measurement after which zero torque is commanded '
        'even when the node clock stands still (sim time with a dead /clock)', unit='s',
        low=0.01, high=60.0)
    fresh_samples_only: bool = described(
        True, 'compute and publish only on a new shoulder sample (a new stamp); a tick without '
        'one does nothing: a timer faster than the drive must not feed the law repeated '
        'samples, nor flood the drive with commands', read_only=True)
    trigger: str = described(
        'timer', 'what steps the law: timer (a fresh sample is taken up at the next tick of '
        "control_rate_hz) or sample (in the shoulder sample's own callback: no wait for a "
        'tick; the timer then only supervises, at control_rate_hz / 10)', read_only=True)
    max_input_rate_hz: float = described(
        2000.0, 'input flood guard: measurements beyond this sustained rate per topic (bursts '
        'of 0.05 s of it pass) are dropped on arrival and counted, and /diagnostics warns; the '
        'fastest sensor here is the 1 kHz simulated plant, so twice that. 0 = no limit; never '
        'applied in lockstep (every sample counts there)', unit='msg/s', low=0.0, high=1e6,
        read_only=True)
    lockstep: bool = described(
        False, "step on the plant's sim/lockstep ticks (a simulated plant in sim time that "
        'waits for each answer) instead of on the timer: each tick is answered once, on '
        'fmtej/state, after every sample it announces has come; the reliable sample '
        'subscriptions it needs are made too', read_only=True)
    wait_for_state_subscribers: int = described(
        0, 'in lockstep, answer no tick before fmtej/state has this many matched '
        'subscriptions (the plant and a recorder: 2), so a recording holds every step from '
        'the first', read_only=True)
    reference_at_zero: bool = described(
        False, "the reference's t = 0 is node time 0 (a simulation that starts at 0) instead "
        'of the first control step', read_only=True)
    legacy_topics: bool = described(
        False, 'also publish fmtej/reference, fmtej/end_effector and fmtej/debug per step '
        '(what fmtej/state carries in one stamped message)', read_only=True)
    observer_horizon_s: float = described(
        -1.0, "for a controller with an observer (fmtej_rig): how far ahead it predicts the "
        "state, the loop's actuation delay; < 0: the controller's own (1.5 ms)", unit='s',
        low=-1.0, high=0.5, read_only=True)
    joint_names: tuple = described(
        JOINT_NAMES, "the names of the arm model's joints in the joint messages, in model "
        'order (the active shoulder, then the passive elbow)', read_only=True)


class ControllerNode(Node):
    """The fuzzy MTEJ (or any controller of :data:`fmtej_controller.registry.CONTROLLER_NAMES`)
    as a ROS 2 node."""

    def __init__(self, **kwargs):
        super().__init__('fmtej_controller', **kwargs)
        ro = ParameterDescriptor(read_only=True)
        declare_parameters(self, parameter_specs(NodeSettings))
        controller = self.get_parameter('controller').value
        if controller not in CONTROLLER_NAMES:
            raise ValueError(f'controller must be one of {CONTROLLER_NAMES}, got '
                             f'{controller!r}')
        # Every law setting's default is its configuration's (fmtej_controller.laws): the
        # chosen law's preset, so that mtej_i100 gets its kI of 100.
        law_defaults = controller_config(controller)
        self.declare_parameter('filter_cutoff_hz', law_defaults.filter_cutoff_hz,
                               ParameterDescriptor(read_only=True, description='command '
                                                   'low-pass cut-off (Hz), 0 = off'))
        # The arm model: the rig's (its URDF, fmtej_controller.rig) unless told otherwise.
        rig = rig_arm_fields()
        for name, field in ARM_PARAMETERS:
            self.declare_parameter(name, list(rig[field]), ro)
        self._tunable = parameter_specs(law_defaults)
        # A law's gains change live (TaskSpaceController.retune keeps its state); the neural
        # network's settings are fixed while it runs.
        self._live = isinstance(law_defaults, LawConfig)
        declare_parameters(self, self._tunable, read_only=not self._live)

        gp = self.get_parameter
        self._arm = PlanarArm(**{field: tuple(gp(name).value) for name, field in ARM_PARAMETERS})
        name = gp('trajectory').value
        if name not in PAPER_TRAJECTORIES and name != 'setpoint':
            raise ValueError(f'trajectory must be one of {tuple(PAPER_TRAJECTORIES)} or '
                             f'setpoint, got {name!r}')
        # With setpoints the reference is made at the first measurement (hold where the arm
        # is) and remade at each target.
        self._trajectory = PAPER_TRAJECTORIES[name]() if name != 'setpoint' else None
        self._period = 1.0 / gp('control_rate_hz').value
        self._controller = build_controller(self._arm, self._config_from({}))
        # When the law steps and on what (fresh samples, dt from their stamps, the observer of
        # fmtej_rig): the rule the offline runner uses too.
        self._sampled = SampledController(self._controller, self._period,
                                          fresh_only=bool(gp('fresh_samples_only').value))

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._lockstep = bool(gp('lockstep').value)
        self._cmd_pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                              reliable)
        # Deep: a recorder that falls behind a fast lockstep run must not lose any step.
        self._state_pub = self.create_publisher(
            JointState, 'fmtej/state',
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self._legacy = bool(gp('legacy_topics').value)
        if self._legacy:
            self._ref_pub = self.create_publisher(PointStamped, 'fmtej/reference', reliable)
            self._ee_pub = self.create_publisher(PointStamped, 'fmtej/end_effector', reliable)
            self._debug_pub = self.create_publisher(Float64MultiArray, 'fmtej/debug', reliable)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', reliable)
        # In lockstep every sample counts (the plant announces which ones each tick needs):
        # reliable, deep enough for the samples between two ticks.
        sensors = (QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
                   if self._lockstep else qos_profile_sensor_data)
        limit = 0.0 if self._lockstep else float(gp('max_input_rate_hz').value)
        self._inputs = {topic: InputGuard(limit) for topic in ('joint_states',
                                                               'vision/joint_states')}
        # The callbacks take the message info too: its publication sequence numbers count
        # what was published but never taken (a flood overwrites DDS's newest-5 history).
        # rclpy's EventsExecutor cannot call such callbacks (SystemError in spin_once, Jazzy):
        # under it the guard counts what it drops only.
        self.declare_parameter('executor', 'auto', ParameterDescriptor(
            read_only=True, description='what spins the node: ' + ', '.join(EXECUTORS)))
        with_info = gp('executor').value != 'events'
        for topic, callback in (('joint_states', self._on_shoulder),
                                ('vision/joint_states', self._on_elbow)):
            if not with_info:
                callback = (lambda cb: lambda msg: cb(msg, {}))(callback)
            self.create_subscription(JointState, topic, callback, sensors)
        self._tick = None            # (number, time, shoulder, elbow stamps ns) not answered yet
        self._sent = None            # the command this tick sent (N m), if any
        self._cmd_msg = Float64MultiArray()
        self._state_msg = JointState(name=list(STATE_NAMES))
        self._state_check, self._state_read = 0, True
        self._state_readers = int(gp('wait_for_state_subscribers').value)
        if self._lockstep:
            if not gp('use_sim_time').value:
                raise ValueError('lockstep needs use_sim_time: the plant\'s clock is the '
                                 'tick the controller answers')
            self.create_subscription(Int64MultiArray, 'sim/lockstep', self._on_tick, reliable)
        if name == 'setpoint':
            self.create_subscription(PointStamped, 'fmtej/setpoint', self._on_setpoint, reliable)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(Trigger, '~/reset_integrator', self._on_reset)
        self._sim_clock = bool(gp('use_sim_time').value)
        # The reference and every rule around the law's step: pure, tested without ROS.
        reference = ReferenceSource(self._trajectory, self._arm,
                                    reference_at_zero=bool(gp('reference_at_zero').value))
        self._sup = Supervisor(self._sampled, reference, tuple(gp('joint_names').value),
                               clock=self._now, steady=time.monotonic,
                               stale_timeout=gp('stale_timeout_s').value,
                               setpoint_rate=gp('setpoint_rate').value,
                               lockstep=self._lockstep)
        # Live parameter changes from here on (every parameter is declared by now).
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        refuse_use_sim_time_changes(self)
        self._steps = 0
        self._timing = TimingStats()
        # The control step: on the timer, in the shoulder callback, or on the plant's ticks in
        # lockstep. A timer always supervises (holds, stale samples) except in lockstep.
        trigger = gp('trigger').value
        if trigger not in ('timer', 'sample'):
            raise ValueError(f"trigger must be 'timer' or 'sample', got {trigger!r}")
        self._on_sample = trigger == 'sample' and not self._lockstep
        self._timer = None if self._lockstep else self.create_timer(
            self._period * (10.0 if self._on_sample else 1.0), self._step)
        self._diag_timer = self.create_timer(0.5, self._publish_diagnostics)
        # On the steady clock: it runs when the node clock (sim time) has stopped.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(0.05, self._check_watchdog, clock=steady)

    # --- parameters ------------------------------------------------------------------------

    def _config_from(self, changes):
        fields = {field: self.get_parameter(name).value for name, field, *_ in self._tunable}
        fields.update(changes)
        fields['filter_cutoff_hz'] = self.get_parameter('filter_cutoff_hz').value
        config = controller_config(self.get_parameter('controller').value, dt=self._period,
                                   **fields)
        horizon = self.get_parameter('observer_horizon_s').value
        if getattr(config, 'observer', None) is not None and horizon >= 0.0:
            config = replace(config, observer=replace(config.observer, horizon_s=horizon))
        return config

    def _validate(self, params):
        changes = {field: p.value for p in params for name, field, *_ in self._tunable
                   if p.name == name}
        for p in params:
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} must be finite, got {p.value}')
        try:
            self._config_from(changes)
        except ControlConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, params):
        self._sup.stale_timeout = self.get_parameter('stale_timeout_s').value
        self._sup.setpoint_rate = self.get_parameter('setpoint_rate').value
        if self._live and any(p.name in {spec.name for spec in self._tunable} for p in params):
            # The new gains take effect now; the integral, the memory and the filter carry on.
            self._controller.retune(self._config_from({}))
            self.get_logger().info('gains changed: ' + ', '.join(
                f'{p.name}={p.value}' for p in params))

    # --- measurements and services ---------------------------------------------------------

    def _now(self):
        """Node time (s): the ROS clock (sim time) through integer ns, or the system clock
        read directly in real time (what the ROS system clock reads, at a tenth of its cost:
        this runs several times a step at 1 kHz)."""
        if self._sim_clock:
            return ns_to_time(self.get_clock().now().nanoseconds)
        return ns_to_time(time.time_ns())

    def _store(self, msg):
        self._sup.store(msg.name, msg.position, msg.velocity, stamp_to_ns(msg.header.stamp))
        if self._tick is not None:
            self._answer_tick()

    def _on_tick(self, msg):
        """The plant's lockstep tick: [its number, its time, the stamps of the newest shoulder
        and elbow samples it has delivered (ns)]; answered once those samples are here."""
        if len(msg.data) != 4:
            self.get_logger().warn(f'ignoring a sim/lockstep message of {len(msg.data)} '
                                   'values: need [tick, time, shoulder stamp, elbow stamp]',
                                   throttle_duration_sec=1.0)
            return
        self._tick = tuple(int(v) for v in msg.data)
        self._answer_tick()

    def _answer_tick(self):
        """Step on the pending tick if every sample it announces has come (and, at the start,
        every reader of fmtej/state is matched; the watchdog timer retries that)."""
        if self._tick is None:
            return
        if self._state_readers > 0:
            if self._state_pub.get_subscription_count() < self._state_readers:
                return
            self._state_readers = 0
        number, tick, shoulder, elbow = self._tick
        if self._sup.stamp_ns(0) < shoulder or self._sup.stamp_ns(1) < elbow:
            return                   # a sample still in flight: its callback answers
        self._tick = None
        self._control(ns_to_time(tick), answer=(number, shoulder))

    def _on_shoulder(self, msg, info):
        if not self._inputs['joint_states'].admit(info.get('publication_sequence_number')):
            return                   # a flood: dropped before any work (counted)
        self._store(msg)
        # On the sample: a flood of fresh stamps steps the law no faster than the guard
        # admits them (max_input_rate_hz).
        if self._on_sample:
            self._control(self._now())

    def _on_elbow(self, msg, info):
        if self._inputs['vision/joint_states'].admit(info.get('publication_sequence_number')):
            self._store(msg)

    def _on_setpoint(self, msg):
        """A new target y (m): the reference moves there from where it is now."""
        try:
            line = self._sup.reference.set_target(msg.point.y, self._now(),
                                                  self.get_parameter('setpoint_rate').value)
        except ValueError as exc:
            self.get_logger().warn(str(exc))
            return
        if line is not None:
            self.get_logger().info(line)

    def _on_enable(self, request, response):
        self._sup.enable(request.data)
        response.success = True
        response.message = ('enabled' if self._sup.enabled
                            else 'disabled: commanding zero torque')
        return response

    def _on_reset(self, request, response):
        del request
        self._controller.reset()
        response.success = True
        response.message = 'integral, memory and filters cleared'
        return response

    # --- the control step ------------------------------------------------------------------

    def _publish_command(self, tau):
        msg = self._cmd_msg
        msg.data = [float(t) for t in tau]
        self._cmd_pub.publish(msg)
        self._sent = float(tau[0])

    def _step(self):
        """The control timer (not in lockstep): the trigger, or with ``trigger: sample`` the
        supervisor that notices missing and stale samples."""
        self._control(self._now(), supervising=self._on_sample)

    def _control(self, now, answer=None, supervising=False):
        """One control tick at node time ``now`` (s): a law step on a fresh sample, a hold, or
        nothing (:meth:`fmtej_controller.supervisor.Supervisor.tick`). ``answer``: in
        lockstep, (tick number, the newest shoulder stamp in ns) of the tick the plant waits
        on; it is answered on fmtej/state whatever the tick did. ``supervising``: a
        supervisor's tick, not counted in the timing figures."""
        self._steps += 1
        if not supervising:
            self._timing.tick(now)
        self._sent = None
        result = self._sup.tick(now)
        self._send(result)
        out = result.out
        number = -1 if answer is None else answer[0]
        if out is not None:
            stamp_ns = self._sup.sample_of(0)[4]
            self._publish_state(stamp_ns, out.tau[0], out.x_des[0], out.x[0], now, True,
                                number, out.internals)
        elif answer is not None:
            last = self._sup.last_tau
            tau = self._sent if self._sent is not None else (0.0 if last is None else last[0])
            self._publish_state(answer[1], tau, math.nan, math.nan, now,
                                self._sent is not None, number, None)

    def _send(self, result):
        """The command of a tick's result: the law's, or a hold's or a refusal's zero."""
        if result.zero:
            self._publish_command([0.0])
            if result.refused:
                self.get_logger().warn(self._sup.status, throttle_duration_sec=1.0)
            return
        out = result.out
        if out is None:
            return
        self._publish_command(out.tau)
        # Measured to the command's publication, the law's step and the publication included
        # (until issue #13's last session it was taken at the tick's start, without them).
        sent = self._now()
        shoulder, elbow = self._sup.sample_of(0), self._sup.sample_of(1)
        self._timing.latency(sent - shoulder[3], sent - elbow[3], shoulder[2] - shoulder[3])
        if self._legacy:
            stamp = self.get_clock().now().to_msg()
            for pub, value in ((self._ref_pub, out.x_des[0]), (self._ee_pub, out.x[0])):
                msg = PointStamped()
                msg.header.stamp = stamp
                msg.point.y = float(value)
                pub.publish(msg)
            debug = Float64MultiArray(data=[float(out.internals[k][0])
                                            for k in INTERNAL_NAMES])
            debug.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1)
                                for k in INTERNAL_NAMES]
            self._debug_pub.publish(debug)

    def _publish_state(self, stamp_ns, tau, y_des, y, now, commanded, tick, internals):
        """fmtej/state: the step's command, reference, end-effector and internals, stamped with
        the shoulder sample the step answers (so that bags join on stamps). Not serialised
        while nobody reads it (looked up at every step while nobody does, so a recorder that
        joins misses nothing, and every 200 steps while somebody does; always published in
        lockstep)."""
        if not self._lockstep:
            self._state_check -= 1
            if self._state_check <= 0 or not self._state_read:
                self._state_check = 200
                self._state_read = self._state_pub.get_subscription_count() > 0
            if not self._state_read:
                return
        msg = self._state_msg            # one message, refilled: built once, cheap to publish
        values = [float(tau), float(y_des), float(y), float(now), float(bool(commanded)),
                  float(tick)]
        values += ([float(internals[k][0]) for k in INTERNAL_NAMES] if internals is not None
                   else [math.nan] * len(INTERNAL_NAMES))
        msg.position = values
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self._state_pub.publish(msg)

    def _check_watchdog(self):
        """Zero torque, and say why, when no measurement came for watchdog_timeout_s of wall
        time (:meth:`fmtej_controller.supervisor.Supervisor.watchdog`). In lockstep it also
        retries a tick held back by ``wait_for_state_subscribers``."""
        if self._tick is not None:
            self._answer_tick()
        result = self._sup.watchdog(self.get_parameter('watchdog_timeout_s').value)
        if result is not None:
            self._send(result)
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        message = self._sup.status
        ok = message == 'running'
        values = {'controller': self.get_parameter('controller').value, 'steps': self._steps,
                  **self._timing.summary(1.0 / self._period)}
        for topic, guard in self._inputs.items():
            window = guard.window()
            key = topic.replace('/', '_')
            values.update({f'{key}_published_hz': window.published_hz,
                           f'{key}_taken_hz': window.taken_hz,
                           f'{key}_dropped': guard.dropped, f'{key}_not_taken': guard.skipped})
            if window.flood:
                ok = False
                message += (f'; input flood on {topic}: {window.published_hz:.0f} msg/s '
                            f'published, over max_input_rate_hz {guard.limit:g}; '
                            f'{window.taken_hz:.0f}/s taken, {window.dropped} dropped on '
                            f'arrival, {window.skipped} never taken (DDS keeps the newest)')
        self._diag_pub.publish(diagnostics_message(
            self, 'fmtej_controller', message, values,
            DiagnosticStatus.OK if ok else DiagnosticStatus.WARN))


def main(args=None):
    run_node(ControllerNode, args)


if __name__ == '__main__':
    main()
