"""
How a controller steps on sampled, delayed measurements.

It is the rule the controller node and the offline runner share (pure code, no ROS).

The law steps once per fresh sample of the active joints (a new stamp), not at every timer
tick: a timer faster than the drive would otherwise feed the law repeated samples, and its e''
estimate and kt tau^ memory limit-cycle on them. It integrates over the time between the two
samples it differences (their stamps), not between the ticks that picked them up.
:class:`InputGuard` keeps a flood of measurements from taking the node's time.
"""

from collections.abc import Callable, Mapping, Sequence
import math
import time
from typing import Any, NamedTuple, TYPE_CHECKING

from fmtej_controller.observer import StateObserver

if TYPE_CHECKING:
    from fmtej_controller.ann import AdaptiveNeuralController
    from fmtej_controller.laws import ControlOutput, Reference, TaskSpaceController


def time_to_ns(t: float) -> int:
    """Seconds as integer nanoseconds, the resolution of a ROS stamp."""
    return int(round(t * 1e9))


def ns_to_time(ns: int) -> float:
    """
    Return integer nanoseconds as seconds.

    It is the one conversion the controller node (stamps and its clock) and the offline runner (its
    ticks and sample stamps) share, so that a graph in lockstep computes from the very same floats
    as the offline run.
    """
    return ns * 1e-9


def at_stamp_resolution(t: float) -> float:
    """
    Return seconds rounded to whole nanoseconds, as a ROS stamp or clock carries them.

    Used for the offline runner's times, so that it computes from the floats the controller node
    reads.
    """
    return ns_to_time(time_to_ns(t))


def stamp_to_ns(stamp: Any) -> int:
    """
    Return a ROS stamp (``sec``, ``nanosec``) as integer nanoseconds.

    Plain ints, also from the numpy fields of a deserialised bag message, where ``sec * 10**9``
    would overflow.
    """
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_problem(stamp_ns: int, newest_ns: int | None, zero_valid: bool = False) -> str:
    """
    Return why a measurement stamped ``stamp_ns`` (ns) must be refused, or '' when it may pass.

    The one rule of every node that takes stamped measurements (issue #25): a stamp at or
    before 0 is an unset one (a source that does not stamp, or whose clock has not started),
    except 0 itself on a sim clock (``zero_valid``), which starts there; and a stamp not newer
    than the newest accepted one (``newest_ns``; None before any) is a repeat or a clock that
    ran backwards, whatever came in between.
    """
    if stamp_ns < 0 or (stamp_ns == 0 and not zero_valid):
        return f'stamped {ns_to_time(stamp_ns):.9f} s (an unset stamp)'
    if newest_ns is not None and stamp_ns <= newest_ns:
        return (f'stamped {ns_to_time(stamp_ns):.6f} s, not newer than the newest accepted '
                f'({ns_to_time(newest_ns):.6f} s)')
    return ''


class SampleRefused(ValueError):
    """
    A sample the law must not step on (stamps that do not advance, or jump).

    The message says what was wrong. The caller commands zero and says why.
    """


def step_dt(period: float, now: float, last_step: float | None, sample: float | None = None,
            last_sample: float | None = None) -> float:
    """
    Return the dt (s) a control step integrates over.

    The elapsed time, not the nominal period: a timer that drops a tick (sim time on a busy
    machine does) must still integrate over the time that passed; a gap is bounded by the
    stale timeout, beyond which the node holds instead. Stepping once per fresh sample
    (``sample``, its stamp), it is the time between the two samples the law differences: the
    timer's tick adds up to one period of jitter to the elapsed time (9 to 11 ms between 10 ms
    samples at 1 kHz), the stamps do not. The first step after a start or a hold
    (``last_step`` None) takes the nominal period.
    """
    if last_step is None:
        return period
    if sample is not None and last_sample is not None:
        return sample - last_sample
    return now - last_step


class SampledController:
    """
    A controller as the loop runs it: timestamped samples in, one law step per fresh sample.

    The one place where the offline runner (:func:`fmtej_sim.experiment.run_closed_loop`) and
    the controller node decide when the law steps and on what:

    - :meth:`observe` takes each delivered sample (joint indices, positions, rates, the stamp
      of the instant it was taken) and keeps the newest per joint;
    - :meth:`due` is true once every joint has been heard from and a sample of the active
      joints newer than the one the last step used has come;
    - :meth:`step` steps the law once: on the newest samples as they are, or, when the
      controller's configuration has an ``observer``
      (:class:`fmtej_controller.observer.ObserverConfig`), on the state the observer predicts
      to the instant the command acts (``now + horizon_s``), against the reference of that
      instant (on the samples as they are while the observer has no estimate: before every
      joint was sampled, or across a gap of its ``max_gap_s``); it integrates over the time
      between the two active-joint stamps (:func:`step_dt`);
    - :meth:`commanded` tells the observer about a command sent without a step (a hold).

    :param controller: anything with ``reset()`` and ``compute(q, qd, reference, dt=None)``
        (:mod:`fmtej_controller.registry`), with ``arm`` and ``config``.
    :param period: the timer period (s): the dt of a first step.
    :param fresh_only: step only on a fresh active sample (default); False: at every call of
        :meth:`step` once every joint has been heard from, over the elapsed time (the node's
        ``fresh_samples_only: false``).
    """

    stamps: list[float | None]
    _last_stamp: float | None
    _last_step: float | None
    _refused: float | None

    def __init__(self, controller: 'TaskSpaceController | AdaptiveNeuralController',
                 period: float, fresh_only: bool = True) -> None:
        self.controller = controller
        self.period = period
        self.fresh_only = fresh_only
        arm = controller.arm
        self._active = tuple(arm.active)
        observer = getattr(controller.config, 'observer', None)
        self.observer = StateObserver(arm, observer) if observer is not None else None
        self.horizon = observer.horizon_s if observer is not None else 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the samples and the law's state (integral, memory, filters, observer)."""
        n = self.controller.arm.n
        self.q, self.qd = [math.nan] * n, [math.nan] * n
        self.stamps = [None] * n
        self._last_stamp = None
        self._last_step = None
        self._refused = None
        self.controller.reset()
        if self.observer is not None:
            self.observer.reset()

    def observe(self, joints: Sequence[int], q: Sequence[float], qd: Sequence[float],
                stamp: float) -> None:
        """Record a delivered sample of ``joints`` (indices) taken at ``stamp`` (s)."""
        for j, qj, qdj in zip(joints, q, qd):
            self.q[j], self.qd[j], self.stamps[j] = qj, qdj, stamp
        if self.observer is not None:
            self.observer.sample(joints, q, qd, stamp)

    @property
    def active_stamp(self) -> float | None:
        """Stamp of the newest sample of the active joints (the oldest of them), or None."""
        stamps = [self.stamps[j] for j in self._active]
        return None if None in stamps else min(stamps)

    def due(self) -> bool:
        """Return True when every joint has been heard from and a fresh active sample has come."""
        stamp = self.active_stamp
        if None in self.stamps or stamp == self._refused:
            return False
        return not self.fresh_only or stamp != self._last_stamp

    def step(self, now: float, reference_at: 'Callable[[float], Reference]',
             max_dt: float = math.inf) -> 'ControlOutput':
        """
        One law step at ``now`` (s); ``reference_at(t)`` gives (x_d, x_d', x_d'') at t.

        :param max_dt: the longest time the law may integrate over in one step (s): the stale
            timeout. A sample further from the last one than that is refused.
        :returns: the controller's :class:`fmtej_controller.laws.ControlOutput`.
        :raises SampleRefused: when the active-joint stamp is not newer than the last step's,
            or jumped by more than ``max_dt``: the law is not stepped over such a dt and the
            sample is not taken up again. The next fresh sample is a first step (dt = the
            period), so the node recovers on it whether the bad stamp was a glitch or the
            sensor's clock really moved (a drive restarted, a stall of the process longer than
            ``max_dt``: differencing against the last good stamp refused every later sample
            of a stalled HIL run, issue #13).
        :raises fmtej_controller.laws.MeasurementError: as ``compute`` does.
        """
        stamp = self.active_stamp
        if self.fresh_only:
            h = step_dt(self.period, now, self._last_stamp, stamp, self._last_stamp)
        else:
            h = step_dt(self.period, now, self._last_step)
        if not (0.0 < h <= max_dt):
            self._refused = stamp
            self.restart()
            what = 'shoulder sample' if self.fresh_only else 'control step'
            if not h > 0.0:
                raise SampleRefused(f'{what} not newer than the last one (stamp {stamp:.6f} s, '
                                    f'{-h * 1e3:.3f} ms behind it)')
            raise SampleRefused(f'{what} {h:.6g} s after the last one, more than the '
                                f'{max_dt:g} s a step may integrate over')
        dt = None if abs(h - self.period) <= 1e-9 * self.period else h
        estimate = self.observer.estimate(now) if self.observer is not None else None
        if estimate is not None:
            q, qd = estimate
            reference = reference_at(now + self.horizon)
        else:              # no observer, or none yet / any more: the samples as they are
            q, qd, reference = list(self.q), list(self.qd), reference_at(now)
        out = self.controller.compute(q, qd, reference, dt=dt)
        self._last_stamp, self._last_step = stamp, now
        if self.observer is not None:
            self.observer.command(out.tau, now)
        return out

    def commanded(self, tau: Sequence[float], now: float) -> None:
        """Record a command sent at ``now`` without a law step (a hold's zero)."""
        if self.observer is not None:
            self.observer.command(tau, now)

    def restart(self) -> None:
        """Make the next step a first one (dt = the period): after a hold."""
        self._last_stamp = self._last_step = None


class InputWindow(NamedTuple):
    """An input topic's figures since the last :meth:`InputGuard.window`."""

    published_hz: float   # what its publishers sent (from the sequence numbers), msg/s
    taken_hz: float       # what the executor took, msg/s
    dropped: int          # of those, dropped by the guard
    skipped: int          # published but never taken (DDS's history overwrote them, or lost)
    flood: bool           # published beyond the limit, or anything dropped


class InputGuard:
    """
    A measurement topic's flood guard.

    A token bucket of ``limit`` msg/s holding ``burst_s`` of it, and a count of what was published
    but never taken.

    :meth:`admit` is the first thing a measurement callback calls. Over the sustained limit it
    says no: the message is dropped before any work and counted, so a flood cannot take the
    executor's time from the control step, the watchdog or the diagnostics. Bursts up to the
    bucket pass, so samples bunched by a scheduling stall are kept. The publication sequence
    number (rclpy's message info; None where the RMW gives none) counts the messages a flood
    made DDS overwrite before the executor could take them: with sensor QoS the subscription
    keeps the newest 5, so most of a flood never reaches the node, and only the sequence
    numbers say how large it was. ``limit`` 0 admits everything and reports no flood.
    ``clock``: a monotonic clock in seconds.
    """

    _seq: int | None

    def __init__(self, limit: float, burst_s: float = 0.05,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.limit, self.burst_s, self._clock = float(limit), float(burst_s), clock
        self.received = self.dropped = self.skipped = 0
        self._tokens = self.limit * self.burst_s
        self._at = clock()
        self._seq = None
        self._window = (self._at, 0, 0, 0)     # (time, received, dropped, skipped)

    def admit(self, sequence: int | None = None) -> bool:
        """Whether to take this message (``sequence``: its publication sequence number)."""
        if sequence is not None:
            if self._seq is not None and sequence > self._seq + 1:
                self.skipped += sequence - self._seq - 1
            self._seq = sequence     # not larger: another publisher or a restart, counted anew
        if self.limit <= 0.0:
            self.received += 1
            return True
        now = self._clock()
        self._tokens = min(self.limit * self.burst_s,
                           self._tokens + (now - self._at) * self.limit)
        self._at = now
        if self._tokens < 1.0:
            self.dropped += 1
            return False
        self._tokens -= 1.0
        self.received += 1
        return True

    def window(self) -> InputWindow:
        """Return the :class:`InputWindow` since the last call (or since the guard was made)."""
        now, (then, received, dropped, skipped) = self._clock(), self._window
        self._window = (now, self.received, self.dropped, self.skipped)
        span = max(now - then, 1e-9)
        taken = self.received - received + self.dropped - dropped
        dropped, skipped = self.dropped - dropped, self.skipped - skipped
        published_hz = (taken + skipped) / span
        return InputWindow(published_hz, taken / span, dropped, skipped,
                           self.limit > 0.0 and (dropped > 0 or published_hz > self.limit))


def input_report(guards: Mapping[str, InputGuard]) -> tuple[dict[str, float], list[str]]:
    """
    Return the /diagnostics figures of the input guards since the last call.

    The guards are ``{topic: InputGuard}``; the figures are ``({key: value}, [one warning per
    flooded topic])``, keys ``<topic>_published_hz``, ``_taken_hz``, ``_dropped`` and
    ``_not_taken`` with '/' in the topic made '_'.
    """
    values, floods = {}, []
    for topic, guard in guards.items():
        window = guard.window()
        key = topic.replace('/', '_')
        values.update({f'{key}_published_hz': window.published_hz,
                       f'{key}_taken_hz': window.taken_hz,
                       f'{key}_dropped': guard.dropped, f'{key}_not_taken': guard.skipped})
        if window.flood:
            floods.append(f'input flood on {topic}: {window.published_hz:.0f} msg/s published, '
                          f'over max_input_rate_hz {guard.limit:g}; {window.taken_hz:.0f}/s '
                          f'taken, {window.dropped} dropped on arrival, {window.skipped} never '
                          'taken (DDS keeps the newest)')
    return values, floods
