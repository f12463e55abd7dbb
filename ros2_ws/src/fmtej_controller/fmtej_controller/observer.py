"""
A model-based state observer for sampled, delayed joint measurements (pure, no ROS).

On the rig the controller never sees the arm as it is now: the shoulder encoder reaches it a
few milliseconds after the drive read it, the elbow angle tens of milliseconds after the
camera's exposure, and the command it computes acts on the motor a millisecond or two later
still. :class:`StateObserver` turns those samples, each with the stamp of the instant it was
taken, into an estimate of the whole joint state at the instant the next command will act:

- it integrates the controller's own arm model (eq. 1, :func:`fmtej_controller.arm.rk4_lists`)
  driven by the commands it was told about (each acting from the instant it acts), plus a
  slowly adapted torque disturbance on each active joint that stands for what the model does
  not know there (friction, deadband, a wrong inertia);
- each sample corrects the estimate *at its own stamp*: position and rate are pulled towards
  the measurement by fixed gains (:class:`ObserverConfig`), and on an active joint the rate
  innovation adapts the disturbance;
- because the samples arrive out of stamp order across sensors (the camera's are older than
  the encoder's), the estimate is kept at an *anchor*, the newest instant up to which every
  joint has been sampled; the newer samples are replayed on a copy of it at each
  :meth:`StateObserver.estimate`, and folded into the anchor once every joint has passed them.

It is a fixed-gain observer, not a Kalman filter: a covariance update per model step would cost
ten times the law's own step in this pure-Python hot path, and with one sensor per joint and
rates measured directly the fixed gains are the steady state such a filter reaches. The defaults
are argued in docs/control-laws.md ('Through the rig's loop').
"""

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
import math

from fmtej_controller.arm import dynamics_lists, PlanarArm, rk4_lists


class ObserverConfigError(ValueError):
    """Observer settings that cannot work; the message names the field."""


@dataclass(frozen=True)
class ObserverConfig:
    """
    Settings of :class:`StateObserver`.

    The corrections are time constants, not per-sample gains, so that the observer filters the
    same whatever the sensor's rate: a sample taken dt after the previous one of its joint
    takes in the share ``1 - exp(-dt / tau)`` of its innovation (0 for tau = 0 means: take it
    all, i.e. trust the sensor).

    :param horizon_s: the estimate is predicted this far beyond the time it is asked for (s):
        the loop's actuation delay, so that the law computes the command for the state it will
        act on.
    :param model_step_s: largest RK4 step of the model between two instants (s).
    :param active_position_tau_s: time constant of an active joint's position correction (s);
        0: the encoder is taken as it is.
    :param active_rate_tau_s: time constant of an active joint's rate correction (s).
    :param disturbance_tau_s: time constant over which an active joint's rate innovations are
        turned into its torque disturbance estimate (s; 0: no disturbance estimate).
    :param passive_position_tau_s: time constant of a passive joint's position correction (s).
    :param passive_rate_tau_s: time constant of a passive joint's rate correction (s).
    :param passive_damping: viscous damping the model assumes at the passive joints
        (N m s/rad); the controller is not told the plant's, so the default is 0.
    :param disturbance_limit: bound on each disturbance estimate (N m).
    :param max_gap_s: a sample or an estimate further than this from the anchor (s) is not
        predicted across: the observer starts again from the samples (a stamp that jumped, a
        sensor that stopped). It bounds the model integration of one call.
    """

    horizon_s: float = 0.0
    model_step_s: float = 0.002
    active_position_tau_s: float = 0.0
    active_rate_tau_s: float = 0.015
    disturbance_tau_s: float = 0.05
    passive_position_tau_s: float = 0.05
    passive_rate_tau_s: float = 0.05
    passive_damping: float = 0.0
    disturbance_limit: float = 1.0
    max_gap_s: float = 0.5

    def __post_init__(self):
        for name in ('horizon_s', 'active_position_tau_s', 'active_rate_tau_s',
                     'disturbance_tau_s', 'passive_position_tau_s', 'passive_rate_tau_s',
                     'passive_damping', 'disturbance_limit'):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value < 0):
                raise ObserverConfigError(f'observer.{name} must be a finite number >= 0, '
                                          f'got {value!r}')
        if not (isinstance(self.model_step_s, (int, float)) and 1e-5 <= self.model_step_s <= 0.1):
            raise ObserverConfigError(f'observer.model_step_s must be in [1e-5, 0.1] s, got '
                                      f'{self.model_step_s!r}')
        if not (isinstance(self.max_gap_s, (int, float)) and 0.0 < self.max_gap_s <= 10.0):
            raise ObserverConfigError(f'observer.max_gap_s must be in (0, 10] s, got '
                                      f'{self.max_gap_s!r}')


def correction_share(dt: float, tau: float) -> float:
    """
    Return the share of an innovation taken in after dt seconds with time constant tau (s).

    It is 1 for tau = 0 (trust the sample), else ``1 - exp(-dt / tau)``.
    """
    if tau <= 0.0:
        return 1.0
    return -math.expm1(-dt / tau) if dt > 0.0 else 0.0


class StateObserver:
    """
    Joint state of ``arm`` at the instant the next command acts, from delayed samples.

    :param arm: the controller's model (:class:`fmtej_controller.arm.PlanarArm`).
    :param config: :class:`ObserverConfig`.

    Feed it every delivered sample (:meth:`sample`) and every command it computes
    (:meth:`command`); :meth:`estimate` returns the predicted state, or None until every
    joint has been sampled once.
    """

    _first: list[tuple[float, float, float] | None]
    _pending: list[tuple[float, tuple[int, ...], list[float], list[float]]]
    _commands: deque[tuple[float, list[float]]]

    def __init__(self, arm: PlanarArm, config: ObserverConfig | None = None) -> None:
        self.arm = arm
        self.config = config if config is not None else ObserverConfig()
        n = arm.n
        self._active_index = {j: k for k, j in enumerate(arm.active)}
        self._viscous = [0.0 if j in self._active_index else self.config.passive_damping
                         for j in range(n)]
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next samples start a new estimate."""
        n = self.arm.n
        self._first = [None] * n          # joint -> (stamp, q, qd) until initialised
        self._anchor_t = None             # the anchor's time (s)
        self._anchor_x = None             # state [q, q'] at the anchor
        self._d = [0.0] * self.arm.a      # torque disturbance per active joint (N m)
        self._last_fused = [None] * n     # stamp of the last sample fused per joint
        self._latest = [-math.inf] * n    # newest stamp received per joint
        self._pending = []                # samples newer than the anchor, stamp order
        self._commands = deque()          # (time it acts, u), oldest first
        self._u0 = [0.0] * self.arm.a     # the command acting before the oldest kept one

    # --- inputs ----------------------------------------------------------------------------

    def command(self, u: Sequence[float], t: float) -> None:
        """
        Take the command ``u`` (N m per active joint) computed at ``t`` (s).

        It acts from ``t + horizon_s``. One equal to the last is no change and is not kept (the
        model's integration is then not split at it).
        """
        u = list(u)
        last = self._commands[-1][1] if self._commands else self._u0
        if u != last:
            self._commands.append((t + self.config.horizon_s, u))

    def sample(self, joints: Sequence[int], q: Sequence[float], qd: Sequence[float],
               stamp: float) -> None:
        """
        Add a measurement of ``joints`` (indices) taken at ``stamp`` (s).

        q (rad), qd (rad/s).
        """
        for j in joints:
            self._latest[j] = max(self._latest[j], stamp)
        if self._anchor_x is None:
            for j, qj, qdj in zip(joints, q, qd):
                self._first[j] = (stamp, qj, qdj)
            if all(f is not None for f in self._first):
                self._initialise()
            return
        if abs(stamp - self._anchor_t) > self.config.max_gap_s:
            self.reset()                  # a jump or a gap: start again from the samples
            self.sample(joints, q, qd, stamp)
            return
        if stamp < self._anchor_t:
            return                        # older than what is already folded in: too late
        self._pending.append((stamp, tuple(joints), list(q), list(qd)))
        # By stamp, then joint: the order samples of one instant are fused in must not depend
        # on which topic delivered first.
        self._pending.sort(key=lambda s: (s[0], s[1]))
        self._fold()

    def _initialise(self):
        n = self.arm.n
        t0 = max(f[0] for f in self._first)
        self._anchor_t = t0
        self._anchor_x = [f[1] for f in self._first] + [f[2] for f in self._first]
        self._last_fused = [f[0] for f in self._first]
        del n

    # --- the estimate ----------------------------------------------------------------------

    def _command_at(self, t):
        """Return the command acting at ``t`` and the time the next one starts (inf: none)."""
        u, nxt = self._u0, math.inf
        for when, cmd in self._commands:
            if when <= t:
                u = cmd
            else:
                nxt = when
                break
        return u, nxt

    def _propagate(self, x, d, t0, t1):
        """Return the model state at t1 from x at t0 under the commands and disturbance d."""
        arm, h_max, visc = self.arm, self.config.model_step_s, self._viscous
        active = self._active_index
        t = t0
        while t1 - t > 1e-9:
            u, nxt = self._command_at(t)
            end = min(t1, nxt)
            span = end - t
            steps = max(1, math.ceil(span / h_max - 1e-9))
            h = span / steps
            drive = [0.0] * arm.n
            for j, k in active.items():
                drive[j] = u[k] + d[k]
            for _ in range(steps):
                x = rk4_lists(arm, x, drive, visc, h)
            t = end
        return x

    def _fuse(self, x, d, stamp, joints, q, qd, last_fused):
        """Correct x (and d) in place with one sample taken at ``stamp``."""
        cfg, n, active = self.config, self.arm.n, self._active_index
        for j, qj, qdj in zip(joints, q, qd):
            previous = last_fused[j]
            gap = stamp - previous if previous is not None else math.inf
            rate_innovation = qdj - x[n + j]
            if j in active:
                x[j] += correction_share(gap, cfg.active_position_tau_s) * (qj - x[j])
                x[n + j] += correction_share(gap, cfg.active_rate_tau_s) * rate_innovation
                if cfg.disturbance_tau_s > 0.0 and math.isfinite(gap) and gap > 0.0:
                    # The torque that explains the rate innovation over the gap, taken in
                    # over disturbance_tau_s.
                    H, _ = dynamics_lists(self.arm, x[:n], x[n:])
                    k, lim = active[j], cfg.disturbance_limit
                    change = (correction_share(gap, cfg.disturbance_tau_s)
                              * H[j * n + j] * rate_innovation / gap)
                    d[k] = min(lim, max(-lim, d[k] + change))
            else:
                x[j] += correction_share(gap, cfg.passive_position_tau_s) * (qj - x[j])
                x[n + j] += correction_share(gap, cfg.passive_rate_tau_s) * rate_innovation
            last_fused[j] = stamp

    def _fold(self):
        """Move the anchor to the newest instant every joint has been sampled up to."""
        horizon = min(self._latest)
        if horizon <= self._anchor_t:
            return
        x, d, t = self._anchor_x, self._d, self._anchor_t
        keep = []
        for s in self._pending:
            if s[0] <= horizon:
                x = self._propagate(x, d, t, s[0])
                t = s[0]
                self._fuse(x, d, s[0], s[1], s[2], s[3], self._last_fused)
            else:
                keep.append(s)
        self._pending = keep
        self._anchor_x, self._anchor_t = x, t
        # Commands that stopped acting before the anchor are no longer needed.
        commands = self._commands
        while len(commands) > 1 and commands[1][0] <= t:
            self._u0 = commands.popleft()[1]
        if commands and commands[0][0] <= t:
            self._u0 = commands.popleft()[1]

    def estimate(self, now: float) -> tuple[list[float], list[float]] | None:
        """
        Return the joint state (q, qd) predicted to ``now + horizon_s``.

        None before every joint has been sampled once, and when ``now`` lies more than
        ``max_gap_s`` from the anchor (the caller then has only the samples themselves).
        """
        if self._anchor_x is None:
            return None
        if abs(now + self.config.horizon_s - self._anchor_t) > self.config.max_gap_s:
            return None
        x, d = list(self._anchor_x), list(self._d)
        last = list(self._last_fused)
        t = self._anchor_t
        for stamp, joints, q, qd in self._pending:
            x = self._propagate(x, d, t, stamp)
            t = stamp
            self._fuse(x, d, stamp, joints, q, qd, last)
        x = self._propagate(x, d, t, now + self.config.horizon_s)
        n = self.arm.n
        return x[:n], x[n:]

    @property
    def disturbance(self) -> list[float]:
        """Return the torque disturbance estimate per active joint (N m)."""
        return list(self._d)
