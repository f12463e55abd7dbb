"""
What the controller node decides at each tick, without ROS (pure).

:class:`Supervisor` holds the newest joint samples, the reference (:class:`ReferenceSource`)
and the rules around the law's step (:class:`fmtej_controller.sampling.SampledController`):

- **hold**: zero torque, and the reason in :attr:`Supervisor.status`, when the controller is
  disabled, a joint has not been heard from, its sample is older than the stale timeout (on
  the node's clock), or the law refuses a measurement (not finite); the zero is sent at once
  and then every ``hold_repeat_s`` of steady time while that lasts (every tick in lockstep,
  where each tick is answered);
- **refusal at the door** (:meth:`Supervisor.judge`): a joint message with a value that is
  not finite, wrong lengths, none of the controller's joints, an unset stamp, or a stamp not
  newer than the newest accepted one of a joint it names touches no state; zero torque at once
  (then at most every ``hold_repeat_s`` while bad messages keep coming), and the next good
  sample steps on from the last good state;
- **refusal**: zero torque at once, and the next fresh sample a first step, when the active
  joints' stamp jumps by more than the stale timeout since the last step's;
- **the drive's stops** (:meth:`Supervisor.drive_output`): while the drive says its output is
  stopped every tick holds, and the first step after it is a fresh start's;
- **watchdog**: zero torque when no sample came for a wall-clock timeout, which the steps
  cannot notice themselves when the node's clock stops with the data (sim time).

The controller node (:mod:`fmtej_controller.controller_node`) only turns messages into calls
of this class and its results into messages. Times: ``clock()`` is the node's clock (s, sim
time when the node uses it), ``steady()`` a monotonic clock (s).
"""

from collections import deque
from collections.abc import Sequence
import math
from typing import Any, Callable, NamedTuple

from fmtej_controller.arm import task_position
from fmtej_controller.laws import MeasurementError
from fmtej_controller.safety import JointLimits, limited_torque, output_stopped, PaceWatch
from fmtej_controller.sampling import ns_to_time, SampleRefused, stamp_problem
from fmtej_controller.trajectories import (Constant, ExponentialStep, TaskTrajectory, Vector)
import numpy as np

HOLD_REPEAT_S = 0.02
"""While holding, the zero command is repeated this often (s, steady clock), not at every
tick: a timer at 1-2 kHz publishing zeros flooded the plant node it was waiting for (measured:
the direct HIL loop stalled at 2 kHz). Well below the drive node's command_timeout_s (0.1 s),
so the drive sees the controller's zeros, not its own timeout."""


class ReferenceSource:
    """
    The reference the law tracks: a named trajectory from its start, or setpoints.

    :param trajectory: a :class:`fmtej_controller.trajectories.TaskTrajectory`, or None for
        setpoints: the reference then holds the end-effector where the first measurement
        finds it and moves to each target as eq. (29) at the setpoint rate.
    :param arm: the controller's arm model (its reach bounds a target).
    :param reference_at_zero: the trajectory's t = 0 is node time 0 (a simulation starting at
        0) instead of the first control step.
    """

    def __init__(self, trajectory: TaskTrajectory | None, arm: Any,
                 reference_at_zero: bool = False):
        self.arm = arm
        self.setpoints = trajectory is None
        self.reference_at_zero = reference_at_zero
        self._trajectory = trajectory
        self._start: float | None = None
        self._pending: float | None = None   # a target that came before the first measurement

    @property
    def started(self) -> bool:
        return self._start is not None

    def start(self, now: float, q: list[float], rate: float) -> None:
        """
        Start the reference at the first measurement ``q`` (rad) at node time ``now``.

        With setpoints it holds the measured y, then moves to a target that came before.
        """
        self._start = 0.0 if self.reference_at_zero else now
        if self.setpoints:
            y = float(task_position(self.arm, q)[0])
            self._trajectory = (TaskTrajectory((Constant(y),)) if self._pending is None
                                else self._move(y, self._pending, rate))
            self._pending = None

    def restart(self) -> None:
        """
        Make the next measurement start the reference again.

        Called after the controller was re-enabled.
        """
        self._start = None

    def set_target(self, target: float, now: float, rate: float) -> str | None:
        """
        Set a new target y (m) at node time ``now``.

        The reference moves there from where it is now. Returns a line for the log (None while
        waiting for the first measurement).

        :raises ValueError: a target that is not finite or beyond the arm's reach.
        """
        reach = sum(self.arm.lengths)
        if not math.isfinite(target) or abs(target) >= reach:
            raise ValueError(f'ignoring setpoint y = {target} m: it must be finite and within '
                             f'the reach of {reach:g} m')
        if self._trajectory is None or self._start is None:
            self._pending = float(target)     # applied at the first measurement
            return None
        here = self._trajectory.sample(now - self._start)[0][0]
        self._trajectory = self._move(here, target, rate)
        self._start = now
        return f'setpoint y = {target:g} m (from {here:.4f} m)'

    @staticmethod
    def _move(initial, target, rate):
        """
        Return the reference from ``initial`` to ``target`` (m) as eq. (29).

        Its rate is ``rate`` (1/s).
        """
        return TaskTrajectory((ExponentialStep(final=target, rate=rate, initial=initial),))

    def at(self, t: float) -> tuple[Vector, Vector, Vector]:
        """(x_d, x_d', x_d'') at node time ``t`` (s), once started."""
        if self._trajectory is None or self._start is None:
            raise RuntimeError('the reference starts at the first measurement')
        return self._trajectory.sample(t - self._start)


BEHIND_GAPS = 2
"""More gaps than this between law steps, each over the stale timeout, within BEHIND_WINDOW_S:
the loop is behind (one stall is the stale rule's; a run of them is a machine that cannot keep
up)."""
BEHIND_WINDOW_S = 2.0
BEHIND_RECOVER_S = 1.0
"""Clean pace (s) before a loop found behind steps again."""


def law_step_pace(stale_timeout: float, rate_hz: float) -> PaceWatch:
    """Return the controller's :class:`PaceWatch` of its law steps (node time)."""
    return PaceWatch(rate_hz, 0.0, window_s=BEHIND_WINDOW_S, max_gap_s=stale_timeout,
                     max_gaps=BEHIND_GAPS, recover_s=BEHIND_RECOVER_S)


class TickResult(NamedTuple):
    """What one tick asks the node to send."""

    out: Any            # the law's ControlOutput to publish, or None
    zero: bool          # send a zero command now
    refused: bool       # it was a refusal (the node logs the status at WARN)


NOTHING = TickResult(None, False, False)


class Supervisor:
    """
    The newest samples, the reference, and the hold, refusal and watchdog rules.

    :param sampled: the :class:`fmtej_controller.sampling.SampledController` of the law.
    :param reference: the :class:`ReferenceSource`.
    :param joint_names: the arm model's joints in order (the names in the joint messages).
    :param clock: the node's clock (s); ``steady`` a monotonic clock (s).
    :param stale_timeout: a sample older than this (node time, s) holds; see the module.
    :param setpoint_rate: the rate (1/s) of eq. (29) by which the reference moves to a target
        that came before the first measurement (with setpoints).
    :param lockstep: every tick is answered (a hold's zero goes with each).
    :param hold_repeat_s: the repetition of a hold's zero (steady s).
    :param limits: the shoulder's soft limits, mirrored from the drive's (which enforces them
        whatever the controller sends): a law torque that pushes joint 0 beyond one, on the
        sample the step used, goes out as zero and the status says why. None: no check.
    :param pace: a :class:`fmtej_controller.safety.PaceWatch` of the fresh samples the law
        would step on (node time): while it finds the loop behind (gaps between law steps
        over the stale timeout, repeatedly) every tick holds, saying so with the figures, and
        :attr:`pace_level` is ``'warn'``, then ``'error'``. None: no watch (lockstep).
    :param zero_stamp_valid: a stamp of 0 is an instant (a sim clock's start), not an unset
        stamp (:meth:`judge`).
    """

    def __init__(self, sampled: Any, reference: ReferenceSource, joint_names: tuple[str, ...],
                 clock: Callable[[], float], steady: Callable[[], float],
                 stale_timeout: float, setpoint_rate: float, lockstep: bool = False,
                 hold_repeat_s: float = HOLD_REPEAT_S, limits: JointLimits | None = None,
                 pace: PaceWatch | None = None, zero_stamp_valid: bool = False):
        self.sampled = sampled
        self.reference = reference
        self.joint_names = tuple(joint_names)
        if len(set(self.joint_names)) != len(self.joint_names) or not all(self.joint_names):
            raise ValueError(f'joint_names must be distinct and not empty, got {joint_names}')
        self._index = {name: j for j, name in enumerate(self.joint_names)}
        self.clock, self.steady = clock, steady
        self.stale_timeout = stale_timeout
        self.lockstep = lockstep
        self.hold_repeat_s = hold_repeat_s
        self.setpoint_rate = setpoint_rate
        self.limits = limits
        self.pace = pace
        self._paced: float | None = None     # the newest active stamp the pace has counted
        self.pace_level = 'ok'
        self.enabled = True
        self.status = 'starting'
        # name -> (position, velocity, receive time s, stamp s, stamp ns)
        self.samples: dict[str, tuple[float, float, float, float, int]] = {}
        self._newest = [-1] * len(self.joint_names)  # newest accepted stamp per joint (ns)
        self.zero_stamp_valid = zero_stamp_valid
        self.output_stop: str | None = None      # why the drive's output is stopped, if it is
        self.refused_inputs = 0
        self.last_tau: list[float] | None = None     # the last command computed
        self._held_at: float | None = None  # steady time of the last zero sent while holding
        self.last_input = self.last_tick = steady()

    # --- inputs ----------------------------------------------------------------------------

    def store(self, names: Sequence[str], positions: Sequence[float],
              velocities: Sequence[float], stamp_ns: int) -> str | None:
        """
        Take one joint message: its names, positions (rad), rates (rad/s) and stamp (ns).

        Return None once taken, or why it was refused (:meth:`judge`); a refused message
        touches no state (no sample, no observer), the status says why, and the caller sends
        the zero of :meth:`refuse_input` when it returns a result that asks for one.
        """
        reason = self.judge(names, positions, velocities, stamp_ns)
        if reason is not None:
            self.refused_inputs += 1
            return reason
        now = self.clock()
        self.last_input = self.steady()
        stamp = ns_to_time(stamp_ns)
        joints, q, qd = [], [], []
        for name, pos, vel in zip(names, positions, velocities):
            j = self._index.get(name)
            if j is None:
                continue
            self.samples[name] = (pos, vel, now, stamp, stamp_ns)
            self._newest[j] = stamp_ns
            joints.append(j)
            q.append(pos)
            qd.append(vel)
        self.sampled.observe(joints, q, qd, stamp)
        return None

    def judge(self, names: Sequence[str], positions: Sequence[float],
              velocities: Sequence[float], stamp_ns: int) -> str | None:
        """
        Return why a joint message must not touch any state, or None when it may.

        Refused: a position or rate missing for a name (wrong lengths), a duplicated name, no
        joint of :attr:`joint_names` named (other names, such as the camera's
        ``shoulder_vision``, are passed over), a value of a joint of :attr:`joint_names` that
        is not finite, a stamp at or before 0 (an unset stamp; on a sim clock, which starts
        at 0, only before 0), and a stamp not newer than the newest accepted sample of a joint
        it names, whatever came in between (only :meth:`enable` forgets those stamps, so a
        source whose clock restarted is taken again after a disable and enable).
        """
        if len(positions) != len(names) or len(velocities) != len(names):
            return (f'{len(names)} names with {len(positions)} positions and '
                    f'{len(velocities)} rates (one of each per name)')
        if len(set(names)) != len(names):
            return f'a joint named twice in {list(names)}'
        known = [(self._index[name], pos, vel) for name, pos, vel
                 in zip(names, positions, velocities) if name in self._index]
        if not known:
            return (f'it names none of the joints {list(self.joint_names)} '
                    f'(names {list(names)})')
        for j, pos, vel in known:
            if not (math.isfinite(pos) and math.isfinite(vel)):
                return (f'{self.joint_names[j]} position {pos} rad, rate {vel} rad/s: not '
                        'finite')
        for j, *_ in known:
            newest = self._newest[j]
            problem = stamp_problem(stamp_ns, newest if newest >= 0 else None,
                                    self.zero_stamp_valid)
            if problem:
                return (f'{self.joint_names[j]} {problem}' + (
                    '; if its source restarted its clock, disable and enable the controller'
                    if newest >= 0 and stamp_ns > 0 else ''))
        return None

    def stamp_ns(self, joint: int) -> int:
        """Stamp (ns) of the newest sample of joint ``joint``, -1 before any."""
        sample = self.samples.get(self.joint_names[joint])
        return -1 if sample is None else sample[4]

    def sample_of(self, joint: int) -> tuple[float, float, float, float, int]:
        """
        Return the newest sample of joint ``joint``.

        It is (position, velocity, receive time, stamp s, stamp ns).
        """
        return self.samples[self.joint_names[joint]]

    def enable(self, enabled: bool) -> None:
        """Enable (the next sample starts a fresh law step and reference) or disable."""
        self.enabled = bool(enabled)
        self._fresh_start(law=self.enabled)

    def _fresh_start(self, law: bool = True) -> None:
        """
        Make the next sample start as a freshly started controller does.

        The stamps, the pace watch and (``law``) the law's state, the observer's and the
        reference are forgotten.
        """
        self._newest = [-1] * len(self.joint_names)
        if self.pace is not None:
            self.pace.reset(None)
            self._paced, self.pace_level = None, 'ok'
        if law:
            self.sampled.reset()
            self.reference.restart()

    def drive_output(self, stop: str, reason: str) -> TickResult:
        """
        Take the drive's word on its output (``stop`` on drive/output, and why).

        While the output is stopped (:func:`fmtej_controller.safety.output_stopped`: the
        e-stop, a fault, the drive not active, its cycle behind) every
        tick holds: zero torque, no law step, so nothing integrates against an arm the motor
        does not move; the zero goes out at once. Once the output is back the next sample
        starts afresh (the law, the observer and the reference from rest): the first command
        after a stop is the one a fresh start gives.
        """
        if output_stopped(stop):
            self.output_stop = f'{stop}: {reason}' if reason else stop
            return self.hold(f'the drive output is stopped ({self.output_stop})')
        if self.output_stop is not None:
            self.output_stop = None
            self._fresh_start()
        return NOTHING

    # --- the tick --------------------------------------------------------------------------

    def measurement(self, now: float) -> tuple[tuple[list[float], list[float]] | None, str]:
        """(q, qd) of every joint at node time ``now``, or (None, why there is none)."""
        q, qd = [], []
        for name in self.joint_names:
            if name not in self.samples:
                return None, f'no {name} measurement received yet'
            pos, vel, received = self.samples[name][:3]
            if now - received > self.stale_timeout:
                return None, f'{name} measurement is stale ({now - received:.3f} s old)'
            q.append(pos)
            qd.append(vel)
        return (q, qd), ''

    def tick(self, now: float) -> TickResult:
        """
        Run one control tick at node time ``now``.

        A law step on a fresh sample, a hold, a refusal, or nothing.
        """
        self.last_tick = self.steady()
        if not self.enabled:
            return self.hold('disabled')
        if self.output_stop is not None:
            return self.hold(f'the drive output is stopped ({self.output_stop})')
        measured, reason = self.measurement(now)
        if measured is None:
            return self.hold(reason)
        if not self.reference.started:
            self.reference.start(now, measured[0], self.setpoint_rate)
        if self.pace is not None and self._behind(now):
            return self.hold(f'falling behind: {self.pace.reason}')
        if not self.sampled.due():
            # No new sample: the plant or drive holds the last command, for as long as the
            # samples are late by the stale timeout (samples whose stamp does not advance are
            # refused at the door and so go stale).
            return NOTHING
        # The law's accumulators are kept, to be put back if a soft limit changes this step's
        # torque (the neural network has none that this covers).
        law = self.sampled.controller
        kept = (law.accumulators() if self.limits is not None
                and hasattr(law, 'accumulators') else None)
        try:
            out = self.sampled.step(now, self.reference.at, max_dt=self.stale_timeout)
        except SampleRefused as exc:
            # Zero torque and say why; the next sample is a first step (the nominal period),
            # so nothing is integrated over the bad stamp.
            return self.refuse(str(exc))
        except MeasurementError as exc:
            return self.hold(str(exc))
        self.status = out.status or 'running'
        if self.limits is not None:
            tau, why = limited_torque(out.tau[0], measured[0][0], measured[1][0], self.limits,
                                      law.config.torque_limit)
            if why is not None:
                out.tau[0] = tau
                self.status = f'soft limit: {why}'
                if kept is not None:
                    law.restore_accumulators(kept)    # no wind-up against the limit
                self.sampled.commanded(out.tau, now)  # the observer: what really goes out
        self.last_tau = out.tau
        self._held_at = None
        return TickResult(out, False, False)

    def _behind(self, now: float) -> bool:
        """
        Count a fresh active sample (one the law would step on); judge the pace at ``now``.

        While behind, the hold spends each sample (it restarts the law), so a sample is
        counted once, by its stamp.
        """
        pace = self.pace
        assert pace is not None
        stamp = self.sampled.active_stamp
        if self.sampled.due() and stamp != self._paced:
            pace.event(now)
            self._paced = stamp
        behind = pace.check(now)
        self.pace_level = pace.level(now)
        return behind

    def hold(self, reason: str) -> TickResult:
        """
        Zero torque and say why; the next active step starts a fresh dt.

        The zero goes out
        now and then every ``hold_repeat_s`` (in lockstep with every tick: the repetition
        interval would make the answer depend on the wall clock).
        """
        self.status = reason + ': commanding zero torque'
        self.last_tau = None
        self.sampled.restart()
        return TickResult(None, True, False) if self._zero_due(self.lockstep) else NOTHING

    def _zero_due(self, every_tick: bool) -> bool:
        """
        Return whether a hold's zero goes out now, and record it if it does.

        At once, then every ``hold_repeat_s`` of steady time (``every_tick``: every time); the
        observer is told the zero that goes out.
        """
        steady = self.steady()
        if not (every_tick or self._held_at is None
                or steady - self._held_at >= self.hold_repeat_s):
            return False
        self._held_at = steady
        self.sampled.commanded([0.0], self.clock())
        return True

    def refuse_input(self, reason: str) -> TickResult:
        """
        Refuse a measurement at the door (:meth:`store`): zero torque, the reason at WARN.

        The law, the observer and the samples keep their last good state, so the next good
        sample steps on as if the refused one had never come. The zero goes out at once and
        then at most every ``hold_repeat_s`` while bad messages keep coming (a flood of them
        does not become a flood of commands).
        """
        self.status = f'refused a measurement: {reason}: commanding zero torque'
        self.last_tau = None
        return TickResult(None, self._zero_due(False), True)

    def refuse(self, reason: str) -> TickResult:
        """Refuse a sample: zero torque now, and the reason at WARN."""
        self.status = f'refused a sample: {reason}: commanding zero torque'
        self.last_tau = None
        self._held_at = self.steady()
        self.sampled.commanded([0.0], self.clock())
        return TickResult(None, True, True)

    def watchdog(self, timeout: float) -> TickResult | None:
        """
        Run the watchdog's check (steady clock).

        Return None while samples or ticks came within ``timeout`` s; else a hold (in lockstep only
        the status: the simulated plant waits for its answer and applies nothing else, and a
        wall-clock hold would make the run depend on how busy the machine is).
        """
        now = self.steady()
        quiet, idle = now - self.last_input, now - self.last_tick
        if quiet <= timeout or idle <= timeout:       # while steps run, they judge staleness
            return None
        if self.lockstep:
            self.status = (f'no tick for {quiet:.2f} s of wall time (lockstep: the plant is '
                           'waiting or gone)')
            return NOTHING
        return self.hold(f'no measurement for {quiet:.2f} s of wall time')


class LockstepTicks:
    """
    The simulated plant's lockstep ticks, each answered once (issue #13, item 1).

    A tick is [its number, its time (ns), the stamps (ns) of the newest shoulder and elbow
    samples the plant has delivered]: :meth:`offer` keeps the newest, :meth:`due` hands it
    out once every sample it announces has been stored, so the answer computes on exactly the
    samples the offline run computes on.
    """

    def __init__(self) -> None:
        self.pending: tuple[int, int, int, int] | None = None

    def offer(self, data: Sequence[int]) -> str | None:
        """Keep the tick ``data``; a warning instead when it is not four values."""
        if len(data) != 4:
            return (f'ignoring a sim/lockstep message of {len(data)} values: need [tick, '
                    'time, shoulder stamp, elbow stamp]')
        number, tick, shoulder, elbow = (int(v) for v in data)
        self.pending = (number, tick, shoulder, elbow)
        return None

    def due(self, shoulder_ns: int, elbow_ns: int) -> tuple[int, int, int] | None:
        """
        Take the pending tick when its samples are here.

        Return (number, time ns, shoulder stamp ns) of the pending tick once the newest stored
        samples (their stamps) are the ones it announces, taking it; else None.
        """
        if self.pending is None:
            return None
        number, tick, shoulder, elbow = self.pending
        if shoulder_ns < shoulder or elbow_ns < elbow:
            return None              # a sample still in flight: its callback asks again
        self.pending = None
        return number, tick, shoulder


class TimingStats:
    """
    The control timer's achieved rate, period jitter and state-to-command latency.

    Times are on the node's clock (sim time when ``use_sim_time``), over the last ``window``
    steps. Latency is the command's publication time minus the header stamp of the newest
    shoulder and elbow measurements it used (what the sensor saw to what the motor is told);
    the shoulder's arrival is the part of it before this node had the sample (its stamp to
    the start of its callback: the publisher's publish, transport and this executor's wake).
    """

    def __init__(self, window: int = 2000):
        self._ticks: deque[float] = deque(maxlen=window + 1)
        self._shoulder: deque[float] = deque(maxlen=window)
        self._elbow: deque[float] = deque(maxlen=window)
        self._arrival: deque[float] = deque(maxlen=window)

    def tick(self, now: float) -> None:
        self._ticks.append(now)

    def latency(self, shoulder: float, elbow: float, arrival: float) -> None:
        """
        Record one command's latencies (s).

        They are measured from the shoulder and elbow stamps it used, and the shoulder sample's
        arrival.
        """
        self._shoulder.append(shoulder)
        self._elbow.append(elbow)
        self._arrival.append(arrival)

    def summary(self, nominal_hz: float) -> dict[str, float]:
        """{key: value} for /diagnostics: rate (Hz), period std/p99/max and latencies (ms)."""
        out: dict[str, float] = {'nominal_rate_hz': nominal_hz}
        if len(self._ticks) > 2:
            periods = np.diff(np.asarray(self._ticks))
            out.update(rate_hz=len(periods) / max(self._ticks[-1] - self._ticks[0], 1e-12),
                       period_std_ms=1e3 * periods.std(),
                       period_p99_ms=1e3 * np.percentile(periods, 99),
                       period_max_ms=1e3 * periods.max())
        for name, samples in (('shoulder', self._shoulder), ('elbow', self._elbow),
                              ('shoulder_arrival', self._arrival)):
            if samples:
                p50, p99 = np.percentile(np.asarray(samples), [50, 99])
                out[f'{name}_latency_p50_ms'] = 1e3 * p50
                out[f'{name}_latency_p99_ms'] = 1e3 * p99
        return out
