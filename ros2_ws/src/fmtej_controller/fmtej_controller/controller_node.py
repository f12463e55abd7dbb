"""
Controller node: the paper's control laws on the rig's loop (issues #4, #12, #13).

A thin adapter over :mod:`fmtej_controller.supervisor` (the reference, the hold, refusal and
watchdog rules), :mod:`fmtej_controller.sampling` (when the law steps and on what) and the
controller of :mod:`fmtej_controller.registry` (any law, or the neural-network baseline):
parameters in, stamped joint samples in, one law step per fresh shoulder sample, the effort
command and the step's state out. It steps on its timer
(``trigger: timer``), in the shoulder sample's callback (``trigger: sample``), or on the
simulated plant's ticks (``lockstep``). It commands zero torque, and says why on
``/diagnostics``, whenever it is disabled, the drive says its output is stopped, a measurement
is missing or stale, a joint message is refused at the door (not finite, wrong lengths, none of
its joints, an unset stamp or one not newer than the newest accepted:
:meth:`fmtej_controller.supervisor.Supervisor.judge`), or a sample's stamp jumped beyond the
stale timeout: at once, then every :data:`fmtej_controller.supervisor.HOLD_REPEAT_S` (20 ms)
while that lasts. After a stop of the drive's output it starts afresh. Measurements beyond
``max_input_rate_hz`` per topic (a flood) are dropped on arrival, counted and reported on
``/diagnostics``
(:class:`fmtej_controller.sampling.InputGuard`), so the control step and the watchdog keep
running.

Topics (relative names): subscribes ``joint_states`` (the shoulder, from the drive or the
plant), ``vision/joint_states`` (the elbow), ``drive/output`` (the drive's stops, latched)
and in lockstep ``sim/lockstep``; publishes
``effort_controller/commands`` (std_msgs/Float64MultiArray, [shoulder torque N m]),
``fmtej/state`` (sensor_msgs/JointState, one per step:
:data:`fmtej_controller.controller_settings.STATE_NAMES`, stamped with the shoulder sample the
step answers) and ``/diagnostics``.
Services: ``~/enable`` (std_srvs/SetBool), ``~/reset_integrator`` (std_srvs/Trigger).
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fmtej_controller.arm import PlanarArm
from fmtej_controller.controller_settings import (check_settings, controller_state_fields,
                                                  law_config, NodeSettings, refusal,
                                                  STATE_NAMES, state_row)
from fmtej_controller.laws import LawConfig
from fmtej_controller.node_runner import (declare_parameters, diagnostics_message, EXECUTORS,
                                          refuse_use_sim_time_changes, run_node)
from fmtej_controller.parameters import ARM_PARAMETERS, parameter_specs
from fmtej_controller.registry import build_controller, controller_config
from fmtej_controller.rig import rig_arm_fields
from fmtej_controller.safety import OUTPUT_TOPIC, shoulder_limits
from fmtej_controller.sampling import (input_report, InputGuard, ns_to_time,
                                       SampledController, stamp_to_ns)
from fmtej_controller.supervisor import (law_step_pace, LockstepTicks, ReferenceSource,
                                         Supervisor, TimingStats)
from fmtej_controller.trajectories import PAPER_TRAJECTORIES
from fmtej_interfaces.msg import ControllerState
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int64MultiArray
from std_srvs.srv import SetBool, Trigger


class ControllerNode(Node):
    """
    The fuzzy MTEJ as a ROS 2 node.

    The fuzzy MTEJ (or any controller of :data:`fmtej_controller.registry.CONTROLLER_NAMES`) as a
    ROS 2 node.
    """

    def __init__(self, **kwargs):
        super().__init__('fmtej_controller', **kwargs)
        ro = ParameterDescriptor(read_only=True)
        declare_parameters(self, parameter_specs(NodeSettings))
        gp = self.get_parameter
        controller, trajectory, trigger, lockstep = (
            gp(n).value for n in ('controller', 'trajectory', 'trigger', 'lockstep'))
        check_settings(controller, trajectory, trigger, lockstep, gp('use_sim_time').value)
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

        self._arm = PlanarArm(**{field: tuple(gp(p).value) for p, field in ARM_PARAMETERS})
        # With setpoints the reference is made at the first measurement (hold where the arm
        # is) and remade at each target.
        self._trajectory = (PAPER_TRAJECTORIES[trajectory]() if trajectory != 'setpoint'
                            else None)
        self._period = 1.0 / gp('control_rate_hz').value
        self._controller = build_controller(self._arm, self._config_from({}))
        # When the law steps and on what (fresh samples, dt from their stamps, the observer of
        # fmtej_rig): the rule the offline runner uses too.
        self._sampled = SampledController(self._controller, self._period,
                                          fresh_only=bool(gp('fresh_samples_only').value))

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._lockstep = bool(lockstep)
        self._cmd_pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                              reliable)
        # Deep: a recorder that falls behind a fast lockstep run must not lose any step.
        self._state_pub = self.create_publisher(
            JointState, 'fmtej/state',
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        # The same row as a stamped message whose fields name themselves (PlotJuggler and
        # Foxglove plot fmtej/controller_state.y by name); only while somebody reads it.
        self._named_pub = self.create_publisher(
            ControllerState, 'fmtej/controller_state',
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self._named_fields = controller_state_fields(ControllerState)
        self._named_msg = ControllerState()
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
        self._ticks = LockstepTicks()
        self._sent = None            # the command this tick sent (N m), if any
        self._cmd_msg = Float64MultiArray()
        self._state_msg = JointState(name=list(STATE_NAMES))
        self._state_check, self._state_read, self._named_read = 0, True, False
        self._state_readers = int(gp('wait_for_state_subscribers').value)
        if self._lockstep:
            self.create_subscription(Int64MultiArray, 'sim/lockstep', self._on_tick, reliable)
        if trajectory == 'setpoint':
            self.create_subscription(PointStamped, 'fmtej/setpoint', self._on_setpoint, reliable)
        # The drive's word on whether its output is this node's command (latched).
        self.create_subscription(
            DiagnosticStatus, OUTPUT_TOPIC, self._on_drive_output,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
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
                               lockstep=self._lockstep,
                               limits=shoulder_limits(gp('position_limits_rad').value,
                                                      gp('velocity_limit_radps').value,
                                                      gp('braking_decel_radps2').value),
                               pace=None if self._lockstep else law_step_pace(
                                   gp('stale_timeout_s').value, 1.0 / self._period),
                               zero_stamp_valid=self._sim_clock)
        # Live parameter changes from here on (every parameter is declared by now).
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        refuse_use_sim_time_changes(self)
        self._steps = 0
        self._timing = TimingStats()
        # The control step: on the timer, in the shoulder callback, or on the plant's ticks in
        # lockstep. A timer always supervises (holds, stale samples) except in lockstep.
        self._on_sample = trigger == 'sample' and not self._lockstep
        # Stepping on fresh samples, the timer runs only while there is something to do: a
        # sample arms it (the law steps one period after the sample came) and a tick that
        # finds nothing new stops it, so a node with no input, or a 1 kHz timer over 100 Hz
        # samples, costs no executor wake-ups for ticks that would do nothing. The quiet timer
        # is the deadline of the stale rule then: it fires stale_timeout_s after the newest
        # sample of any joint, or after the start, and every stale_timeout_s after that, and
        # holds (saying which measurement is missing or stale).
        self._armed = self._sampled.fresh_only and not self._on_sample and not self._lockstep
        self._timer = None if self._lockstep else self.create_timer(
            self._period * (10.0 if self._on_sample else 1.0), self._step,
            autostart=not self._armed)
        self._quiet = (self.create_timer(gp('stale_timeout_s').value, self._on_quiet)
                       if self._armed else None)
        self._diag_timer = self.create_timer(0.5, self._publish_diagnostics)
        # On the steady clock: it runs when the node clock (sim time) has stopped.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(0.05, self._check_watchdog, clock=steady)

    # --- parameters ------------------------------------------------------------------------

    def _config_from(self, changes):
        gp = self.get_parameter
        fields = {field: gp(name).value for name, field, *_ in self._tunable}
        return law_config(gp('controller').value, self._period, {**fields, **changes},
                          gp('filter_cutoff_hz').value, gp('observer_horizon_s').value)

    def _validate(self, params):
        changes = {field: p.value for p in params for name, field, *_ in self._tunable
                   if p.name == name}
        reason = refusal({p.name: p.value for p in params}, lambda: self._config_from(changes))
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _apply(self, params):
        self._sup.stale_timeout = self.get_parameter('stale_timeout_s').value
        if self._sup.pace is not None:
            self._sup.pace.max_gap_s = self._sup.stale_timeout
        if self._quiet is not None:
            self._quiet.timer_period_ns = round(self._sup.stale_timeout * 1e9)
        self._sup.setpoint_rate = self.get_parameter('setpoint_rate').value
        if self._live and any(p.name in {spec.name for spec in self._tunable} for p in params):
            # The new gains take effect now; the integral, the memory and the filter carry on.
            self._controller.retune(self._config_from({}))
            self.get_logger().info('gains changed: ' + ', '.join(
                f'{p.name}={p.value}' for p in params))

    # --- measurements and services ---------------------------------------------------------

    def _now(self):
        """
        Return the node time (s).

        The ROS clock (sim time) through integer ns, or the system clock read directly in real time
        (what the ROS system clock reads, at a tenth of its cost: this runs several times a step at
        1 kHz).
        """
        if self._sim_clock:
            return ns_to_time(self.get_clock().now().nanoseconds)
        return ns_to_time(time.time_ns())

    def _store(self, msg):
        """Take a joint message (True), or refuse it at the door: zero torque, WARN (False)."""
        reason = self._sup.store(msg.name, msg.position, msg.velocity,
                                 stamp_to_ns(msg.header.stamp))
        if reason is not None:
            self._send(self._sup.refuse_input(reason))
            return False
        if self._armed:
            if self._timer.is_canceled():
                self._timer.reset()          # the next tick, one period from now
            self._quiet.reset()              # the stale rule's deadline, from now
        if self._ticks.pending is not None:
            self._answer_tick()
        return True

    def _on_tick(self, msg):
        """
        Handle the plant's lockstep tick.

        The tick: [its number, its time, the stamps of the newest shoulder and elbow samples it has
        delivered (ns)]; answered once those samples are here.
        """
        warning = self._ticks.offer(msg.data)
        if warning is not None:
            self.get_logger().warn(warning, throttle_duration_sec=1.0)
            return
        self._answer_tick()

    def _answer_tick(self):
        """
        Step on the pending tick if every sample it announces has come.

        And, at the start, if every reader of fmtej/state is matched; the watchdog timer retries
        that.
        """
        if self._ticks.pending is None:
            return
        if self._state_readers > 0:
            if self._state_pub.get_subscription_count() < self._state_readers:
                return
            self._state_readers = 0
        due = self._ticks.due(self._sup.stamp_ns(0), self._sup.stamp_ns(1))
        if due is not None:
            number, tick, shoulder = due
            self._control(ns_to_time(tick), answer=(number, shoulder))

    def _on_shoulder(self, msg, info):
        if not self._inputs['joint_states'].admit(info.get('publication_sequence_number')):
            return                   # a flood: dropped before any work (counted)
        # On the sample: a flood of fresh stamps steps the law no faster than the guard
        # admits them (max_input_rate_hz).
        if self._store(msg) and self._on_sample:
            self._control(self._now())

    def _on_elbow(self, msg, info):
        if self._inputs['vision/joint_states'].admit(info.get('publication_sequence_number')):
            self._store(msg)

    def _on_setpoint(self, msg):
        """Take a new target y (m): the reference moves there from where it is now."""
        try:
            line = self._sup.reference.set_target(msg.point.y, self._now(),
                                                  self.get_parameter('setpoint_rate').value)
        except ValueError as exc:
            self.get_logger().warn(str(exc))
            return
        if line is not None:
            self.get_logger().info(line)

    def _on_drive_output(self, msg):
        """drive/output: hold while the drive's output is stopped, start afresh after it."""
        stop = next((kv.value for kv in msg.values if kv.key == 'stop'), None)
        if stop is None:
            self.get_logger().warn(f'ignoring a {OUTPUT_TOPIC} message without a stop value',
                                   throttle_duration_sec=1.0)
            return
        was = self._sup.output_stop
        self._send(self._sup.drive_output(stop, msg.message))
        now = self._sup.output_stop
        if now is not None and was is None:
            self.get_logger().warn(f'the drive output is stopped ({now}): holding')
        elif now is None and was is not None:
            self.get_logger().info('the drive output is back: starting afresh')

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
        """
        Run the control timer (not in lockstep).

        The trigger, or with ``trigger: sample`` the supervisor that notices missing and stale
        samples.
        """
        result = self._control(self._now(), supervising=self._on_sample)
        if self._armed and result.out is None and not result.zero:
            self._timer.cancel()             # nothing to do until the next sample arms it

    def _on_quiet(self):
        """No sample of any joint for stale_timeout_s (node clock): the tick that holds."""
        self._control(self._now(), supervising=True)

    def _control(self, now, answer=None, supervising=False):
        """
        Run one control tick at node time ``now`` (s).

        A law step on a fresh sample, a hold, or nothing
        (:meth:`fmtej_controller.supervisor.Supervisor.tick`). ``answer``: in lockstep, (tick
        number, the newest shoulder stamp in ns) of the tick the plant waits on; it is answered on
        fmtej/state whatever the tick did. ``supervising``: a supervisor's tick, not counted in the
        timing figures. Returns the supervisor's :class:`fmtej_controller.supervisor.TickResult`.
        """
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
        return result

    def _send(self, result):
        """Send the command of a tick's result: the law's, or a hold's or a refusal's zero."""
        if result.refused:
            self.get_logger().warn(self._sup.status, throttle_duration_sec=1.0)
        if result.zero:
            self._publish_command([0.0])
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

    def _publish_state(self, stamp_ns, tau, y_des, y, now, commanded, tick, internals):
        """
        Publish the step's state on fmtej/state and fmtej/controller_state.

        fmtej/state: the step's command, reference, end-effector and internals, stamped with the
        shoulder sample the step answers (so that bags join on stamps); the same row on
        fmtej/controller_state, in the named fields of fmtej_interfaces/ControllerState (only while
        somebody reads that, lockstep or not). Each is looked up at every step while nobody reads
        it. Not serialised while nobody reads it (looked up at every step while nobody does, so a
        recorder that joins misses nothing, and every 200 steps while somebody does; always
        published in lockstep).
        """
        self._state_check -= 1
        if self._state_check <= 0 or not (self._state_read and self._named_read):
            self._state_check = 200
            self._state_read = self._state_pub.get_subscription_count() > 0
            self._named_read = self._named_pub.get_subscription_count() > 0
        if not (self._state_read or self._named_read or self._lockstep):
            return
        row = state_row(tau, y_des, y, now, commanded, tick, internals)
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        if self._state_read or self._lockstep:
            msg = self._state_msg        # one message, refilled: built once, cheap to publish
            msg.position = row
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            self._state_pub.publish(msg)
        if self._named_read:
            named = self._named_msg
            for name, value in zip(self._named_fields, row):
                setattr(named, name, value)
            named.header.stamp.sec, named.header.stamp.nanosec = sec, nanosec
            self._named_pub.publish(named)

    def _check_watchdog(self):
        """
        Zero torque, and say why, when no measurement came for watchdog_timeout_s of wall time.

        The check is :meth:`fmtej_controller.supervisor.Supervisor.watchdog`. In lockstep it also
        retries a tick held back by ``wait_for_state_subscribers``.
        """
        self._answer_tick()
        result = self._sup.watchdog(self.get_parameter('watchdog_timeout_s').value)
        if result is not None:
            self._send(result)
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        inputs, floods = input_report(self._inputs)
        message = '; '.join([self._sup.status, *floods])
        ok = self._sup.status == 'running' and not floods
        values = {'controller': self.get_parameter('controller').value, 'steps': self._steps,
                  'refused_measurements': self._sup.refused_inputs,
                  **self._timing.summary(1.0 / self._period), **inputs}
        self._diag_pub.publish(diagnostics_message(
            self, 'fmtej_controller', message, values,
            DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR
            if self._sup.pace_level == 'error' else DiagnosticStatus.WARN))


def main(args=None):
    run_node(ControllerNode, args)


if __name__ == '__main__':
    main()
