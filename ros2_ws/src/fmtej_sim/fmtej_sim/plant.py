"""
Simulated underactuated arm: rigid-body dynamics, friction, actuator and sensor effects.

The plant integrates eq. (1) of the paper, ``H(q) q'' + C(q, q') = B tau_a + f(q')``, with the
dynamics of :mod:`fmtej_controller.arm` (the model the controller uses is the same code; what
the controller does not know is the friction, the deadband, the sensor imperfections).

Friction, per joint, active and passive alike:

- viscous ``-b q'``;
- Coulomb with stiction, a *stick-slip* (Karnopp-type) model that really holds a joint at rest,
  not a tanh smoothing: a joint at rest stays at rest (q' = 0 exactly, q'' = 0) while the torque
  needed to hold it, computed from the coupled dynamics of all joints, is within its breakaway
  level ``Fs``; it then slips with kinetic friction ``-Fc sign(q')``. A moving joint whose rate
  crosses zero within an integration substep sticks at that substep's end. Within a substep the
  friction direction is held constant, so RK4 never integrates across the discontinuity.

Actuator (each active joint, in this order): deadband on the commanded torque (``|u| <= d``
gives 0, above it ``u - d sign(u)`` passes: the amplifier and brushes eat the first d N m), then
saturation at ``+-torque_limit``.

Sensors (:meth:`Plant.measure`): optional measurement-side backlash of the active joints (the
encoder sits on the motor side of the gearhead, so it sees the link through a play of
``backlash`` rad), quantisation to ``encoder_counts`` per revolution, and Gaussian noise with a
seed. Rates come with their own noise (the drive's speed reading).

The state is ``x = [q, q']`` (rad, rad/s); :func:`rhs` is the vector field for a given set of
stuck joints and friction directions, :func:`rk4_step` one substep of it. Everything is plain
floats per joint, like the controller's hot path.
"""

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any

from fmtej_controller.arm import (dynamics_lists, holding_torques_lists, PlanarArm, rk4_lists,
                                  solve_lists)
import numpy as np


class PlantConfigError(ValueError):
    """Plant parameters that describe no physical plant; the message says what to change."""


class PlantDiverged(ArithmeticError):
    """
    The simulated state stopped being finite.

    The parameters (a tiny inertia, an enormous gain) make the integration blow up at the plant's
    step size.
    """


LOOP_FIELDS = ('shoulder_rate_hz', 'shoulder_latency_s', 'shoulder_jitter_s', 'elbow_rate_hz',
               'elbow_latency_s', 'elbow_jitter_s', 'actuation_delay_s', 'actuation_jitter_s')
"""The :class:`PlantParams` fields of the loop's timing (docs/plant.md, 'The loop')."""

MAX_RATE_HZ = 1e5     # a sensor faster than this is the ideal loop (rate 0)
MAX_DELAY_S = 10.0    # a latency beyond this is a broken loop, not a slow one


def _per_joint(name, value, count):
    if isinstance(value, (int, float, np.number)):
        value = (float(value),) * count
    value = tuple(float(v) for v in value)
    if len(value) != count:
        raise PlantConfigError(f'{name} needs {count} values (or one for all), got {len(value)}')
    if not all(math.isfinite(v) and v >= 0.0 for v in value) and name != 'torque_limit':
        raise PlantConfigError(f'{name} values must be finite and >= 0, got {value}')
    return value


@dataclass(frozen=True)
class PlantParams:
    """
    Everything the simulated plant is made of.

    Per-joint tuples run over all n joints, per-actuator tuples over the active joints; a single
    number applies to all.

    :param arm: the rigid-body arm (:class:`fmtej_controller.arm.PlanarArm`).
    :param viscous: viscous friction b per joint (N m s/rad).
    :param coulomb: kinetic Coulomb friction Fc per joint (N m).
    :param static: breakaway (stiction) level Fs >= Fc per joint (N m); None: equal to Fc.
    :param deadband: actuator deadband d per active joint (N m).
    :param torque_limit: actuator saturation per active joint (N m, > 0; inf for none).
    :param backlash: play between the active joint's encoder and its link (rad).
    :param encoder_counts: position quantisation per joint in counts per revolution (0: ideal).
    :param position_noise: standard deviation of the position reading per joint (rad).
    :param velocity_noise: standard deviation of the rate reading per joint (rad/s).
    :param substeps: RK4 substeps per call of :meth:`Plant.step`.
    :param event_splits: how many stops of sliding joints one substep locates by splitting
        itself at the interpolated stop time (docs/plant.md has the convergence study behind
        the defaults).

    The loop's timing (what :class:`fmtej_sim.loop.SensorLoop` does with the plant; all
    0 by default, the ideal loop: every sensor read and every command applied at each
    control tick). ``shoulder_*`` is the encoder of the active joints (read through the
    drive), ``elbow_*`` the camera that sees the passive joints:

    :param shoulder_rate_hz: sample rate of the active joints (Hz; 0: at every tick).
    :param shoulder_latency_s: delay from a shoulder sample to its delivery (s).
    :param shoulder_jitter_s: extra delay per sample, uniform in [0, jitter] (s).
    :param elbow_rate_hz: sample rate of the passive joints, the camera's frame rate (Hz).
    :param elbow_latency_s: delay from an elbow sample (mid-exposure) to its delivery (s).
    :param elbow_jitter_s: extra delay per elbow sample, uniform in [0, jitter] (s).
    :param actuation_delay_s: delay from a command's computation to the torque (s).
    :param actuation_jitter_s: extra delay per command, uniform in [0, jitter] (s).
    """

    # Per-joint (or per-actuator) values: one number for all, or a sequence; __post_init__
    # stores tuples.
    arm: PlanarArm
    viscous: Any = 0.0
    coulomb: Any = 0.0
    static: Any = None
    deadband: Any = 0.0
    torque_limit: Any = math.inf
    backlash: Any = 0.0
    encoder_counts: Any = 0.0
    position_noise: Any = 0.0
    velocity_noise: Any = 0.0
    substeps: int = 1
    event_splits: int = 4
    shoulder_rate_hz: float = 0.0
    shoulder_latency_s: float = 0.0
    shoulder_jitter_s: float = 0.0
    elbow_rate_hz: float = 0.0
    elbow_latency_s: float = 0.0
    elbow_jitter_s: float = 0.0
    actuation_delay_s: float = 0.0
    actuation_jitter_s: float = 0.0
    _sticky: tuple = field(init=False, repr=False, compare=False)
    _static_given: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        n, a = self.arm.n, self.arm.a
        for name in ('viscous', 'coulomb', 'encoder_counts', 'position_noise',
                     'velocity_noise'):
            object.__setattr__(self, name, _per_joint(name, getattr(self, name), n))
        # Remember whether static was given: with static=None it follows coulomb, also in
        # with_changes(coulomb=...).
        object.__setattr__(self, '_static_given', self.static is not None)
        static = self.coulomb if self.static is None else self.static
        object.__setattr__(self, 'static', _per_joint('static', static, n))
        if any(s < c for s, c in zip(self.static, self.coulomb)):
            raise PlantConfigError('static (breakaway) friction must be >= coulomb friction')
        for name in ('deadband', 'backlash'):
            object.__setattr__(self, name, _per_joint(name, getattr(self, name), a))
        limit = _per_joint('torque_limit', self.torque_limit, a)
        if not all(v > 0.0 for v in limit):
            raise PlantConfigError('torque_limit must be > 0 for every actuator (inf: none)')
        object.__setattr__(self, 'torque_limit', limit)
        for name, low in (('substeps', 1), ('event_splits', 0)):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise PlantConfigError(f'{name} must be an integer >= {low}, got {value!r}')
        for name in LOOP_FIELDS:
            value = getattr(self, name)
            high = MAX_RATE_HZ if name.endswith('_hz') else MAX_DELAY_S
            unit = 'Hz' if name.endswith('_hz') else 's'
            if (isinstance(value, bool) or not isinstance(value, (int, float, np.number))
                    or not math.isfinite(value) or not 0.0 <= value <= high):
                raise PlantConfigError(f'{name} must be a number in [0, {high:g}] {unit} '
                                       f'(0: ideal), got {value!r}')
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, '_sticky', tuple(
            i for i in range(n) if self.static[i] > 0.0 or self.coulomb[i] > 0.0))

    def with_changes(self, **changes: Any) -> 'PlantParams':
        """Return a copy with some fields replaced (validated again)."""
        if 'static' not in changes and not self._static_given:
            changes = dict(changes, static=None)
        return replace(self, **changes)


def actuator_output(u: float, deadband: float, limit: float) -> float:
    """Torque one actuator delivers for the command u (N m): deadband, then saturation."""
    v = 0.0 if abs(u) <= deadband else u - math.copysign(deadband, u)
    return min(limit, max(-limit, v))


def actuator_torque(params: PlantParams, u: Iterable[float]) -> list[float]:
    """Torque each actuator delivers for commands u (N m): :func:`actuator_output` each."""
    return [actuator_output(ui, d, lim)
            for ui, d, lim in zip(u, params.deadband, params.torque_limit)]


def _generalised_torque(params, tau_a):
    """Joint torque vector B tau_a (n entries, zero at passive joints), eq. (1)."""
    tau = [0.0] * params.arm.n
    for j, t in zip(params.arm.active, tau_a):
        tau[j] = t
    return tau


def rhs(t: float, x: Sequence[float], tau: Sequence[float], params: PlantParams,
        stuck: Iterable[int] = (), direction: Sequence[float] | None = None) -> list[float]:
    """
    State derivative [q', q''] of the plant for joint torques tau (n entries, N m).

    :param t: time (s); the plant is time-invariant, t is accepted for the usual signature.
    :param x: state [q, q'] (2n floats).
    :param stuck: joints held at rest by stiction: their q'' is 0 and their friction is
        whatever holds them.
    :param direction: per-joint sign (+1, -1, 0) of the kinetic Coulomb friction's motion,
        held fixed over a substep; None: the sign of q'.
    """
    del t
    return _derivative(params, x, _kinetic_drive(params, x, tau, direction), stuck)


def _kinetic_drive(params, x, tau, direction):
    """Joint torques minus kinetic Coulomb friction, its direction held (None: sign of q')."""
    n = params.arm.n
    if direction is None:
        direction = [(v > 0.0) - (v < 0.0) for v in x[n:]]
    return [tau[i] - params.coulomb[i] * direction[i] for i in range(n)]


def _derivative(params, x, drive, stuck):
    """[q', q''] for the joint forces ``drive`` (torque minus kinetic Coulomb friction)."""
    n = params.arm.n
    q, qd = x[:n], x[n:]
    b = params.viscous
    f = [drive[i] - b[i] * qd[i] for i in range(n)]
    H, C = dynamics_lists(params.arm, q, qd)
    free = [i for i in range(n) if i not in stuck]
    qdd = [0.0] * n
    if free:
        sub = solve_lists(params.arm, [H[i * n + j] for i in free for j in free],
                          [f[i] - C[i] for i in free])
        for i, v in zip(free, sub):
            qdd[i] = v
    return list(qd) + qdd


def rk4_step(x: Sequence[float], tau: Sequence[float], h: float, params: PlantParams,
             stuck: Iterable[int] = (), direction: Sequence[float] | None = None) -> list[float]:
    """
    One classical Runge-Kutta step of :func:`rhs` over h seconds, inputs held.

    The Coulomb friction direction is held over the step (see the module docstring), so the
    vector field is smooth within it. Runs the straight-line code generated for the arm and the
    stuck set (:func:`fmtej_controller.arm.rk4_lists`); :func:`rhs` is its readable reference.
    """
    drive = _kinetic_drive(params, x, tau, direction)
    return rk4_lists(params.arm, x, drive, params.viscous, h, tuple(stuck))


class Plant:
    """
    A simulated arm with state, advanced by :meth:`step` and read by :meth:`measure`.

    :param params: :class:`PlantParams`.
    :param q0: initial joint angles (rad), n values; ``qd0`` initial rates (rad/s).
    :param seed: seed of the measurement noise.
    """

    def __init__(self, params, q0, qd0=None, seed=0):
        n = params.arm.n
        if len(q0) != n or (qd0 is not None and len(qd0) != n):
            raise PlantConfigError(f'initial state needs {n} angles and {n} rates')
        self.params = params
        self.t = 0.0
        qd0 = qd0 if qd0 is not None else [0.0] * n
        self.x = [float(v) for v in q0] + [float(v) for v in qd0]
        if not all(math.isfinite(v) for v in self.x):
            raise PlantConfigError('initial state must be finite')
        self.stuck = {i for i in params._sticky if self.x[n + i] == 0.0}
        self._rng = np.random.default_rng(seed)
        self._noise = []
        self._encoder_side = [self.x[j] for j in params.arm.active]
        # The sensor effects present, as (joint, value) pairs: measure() skips the absent ones.
        self._backlash = [(k, j, 0.5 * params.backlash[k])
                          for k, j in enumerate(params.arm.active) if params.backlash[k] > 0]
        self._quantised = [(i, 2.0 * math.pi / c) for i, c in enumerate(params.encoder_counts)
                           if c > 0]
        self._position_noise = [(i, s) for i, s in enumerate(params.position_noise) if s > 0]
        self._velocity_noise = [(i, s) for i, s in enumerate(params.velocity_noise) if s > 0]
        self.tau_applied = [0.0] * params.arm.a

    @property
    def q(self) -> list[float]:
        return self.x[:self.params.arm.n]

    @property
    def qd(self) -> list[float]:
        return self.x[self.params.arm.n:]

    def _release(self, tau):
        """
        Release stuck joints whose holding torque exceeds their stiction level.

        The holding torque of stuck joint s is the friction that row s of eq. (1) needs for
        q''_s = 0 while the free joints accelerate (with their own friction). The joint with
        the largest excess is released first (that changes the others' need), then the check
        repeats. Returns {joint: direction of its motion} for the released ones.
        """
        p, x, stuck_set = self.params, self.x, self.stuck
        n, coulomb, viscous = p.arm.n, p.coulomb, p.viscous
        released = {}
        while stuck_set:
            stuck = tuple(sorted(stuck_set))
            forces = list(tau)
            for i in range(n):
                v = x[n + i]
                if v != 0.0 or i in released:
                    d = released[i] if i in released else (v > 0.0) - (v < 0.0)
                    forces[i] -= coulomb[i] * d + viscous[i] * v
            hold = holding_torques_lists(p.arm, x, forces, stuck)
            worst, worst_ratio, worst_dir = None, 1.0, 0
            for s, h in zip(stuck, hold):
                ratio = abs(h) / p.static[s]
                if ratio > worst_ratio:
                    worst, worst_ratio, worst_dir = s, ratio, (-1 if h > 0 else 1)
            if worst is None:
                break
            stuck_set.discard(worst)
            released[worst] = worst_dir
        return released

    def _substep(self, tau, h):
        """
        Integrate h seconds, locating up to ``event_splits`` stops of sliding joints.

        Each pass releases the stuck joints whose holding torque exceeds their stiction, holds
        the kinetic friction direction, and takes one RK4 step over the time left. If a sliding
        joint's rate crossed zero in it, the stop time is interpolated linearly in that joint's
        rate, the step is taken again up to that time, the joint sticks there, and the next
        pass integrates the rest. After ``event_splits`` located stops, any further crossing
        sticks at the end of the step.
        """
        p = self.params
        n = p.arm.n
        arm, coulomb, viscous, sticky = p.arm, p.coulomb, p.viscous, p._sticky
        stuck_set = self.stuck
        direction = [0] * n
        remaining = h
        for splits_left in range(p.event_splits, -1, -1):
            x = self.x
            drive = list(tau)
            # Kinetic Coulomb friction opposes the motion at the step's start (held over it).
            for i in sticky:
                v = x[n + i]
                direction[i] = d = (v > 0.0) - (v < 0.0)
                drive[i] -= coulomb[i] * d
            stuck = ()
            if stuck_set:
                for i, d in self._release(tau).items():
                    direction[i] = d
                    drive[i] = tau[i] - coulomb[i] * d
                stuck = tuple(sorted(stuck_set))
            x1 = rk4_lists(arm, x, drive, viscous, remaining, stuck)
            # Motion against its friction direction means the rate crossed zero in the step.
            first, frac = None, 1.0
            for i in sticky:
                if i not in stuck_set and x1[n + i] * direction[i] <= 0.0:
                    v0, v1 = x[n + i], x1[n + i]
                    f = v0 / (v0 - v1) if v0 != v1 else 0.0
                    if splits_left == 0:
                        x1[n + i] = 0.0          # out of splits: stick at the step's end
                        stuck_set.add(i)
                    elif f < frac or first is None:
                        first, frac = i, f
            if first is None:
                self.x = x1
                self.t += remaining
                return
            if frac < 1.0:
                x1 = rk4_lists(arm, x, drive, viscous, frac * remaining, stuck)
            x1[n + first] = 0.0
            stuck_set.add(first)
            self.x = x1
            self.t += frac * remaining
            remaining -= frac * remaining

    def step(self, u: Sequence[float], dt: float) -> list[float]:
        """Advance the plant by dt seconds with actuator commands u (N m) held constant."""
        p = self.params
        if not (dt > 0.0 and math.isfinite(dt)):
            raise PlantConfigError(f'dt must be a positive finite time step (s), got {dt!r}')
        if len(u) != p.arm.a or not math.isfinite(sum(u)):
            raise PlantConfigError(f'command must be {p.arm.a} finite torques, got {u}')
        tau_a = actuator_torque(p, u)
        self.tau_applied = tau_a
        tau = _generalised_torque(p, tau_a)
        h = dt / p.substeps
        for _ in range(p.substeps):
            self._substep(tau, h)
        if not math.isfinite(sum(self.x)):
            raise PlantDiverged(
                f'the simulated arm diverged at t = {self.t:.4f} s (its state is no longer '
                "finite): check the arm's masses and inertias against the gains and the "
                'torque limit, or raise substeps')
        return tau_a

    def _gauss(self):
        """
        Return a standard normal sample from the seeded stream.

        It is drawn in blocks: cheap per call.
        """
        if not self._noise:
            self._noise = self._rng.standard_normal(4096).tolist()
        return self._noise.pop()

    def measure(self) -> tuple[list[float], list[float]]:
        """
        Return what the sensors read now.

        That is (q, q') lists with backlash, quantisation and noise.
        """
        p = self.params
        n = p.arm.n
        x = self.x
        q, qd = x[:n], x[n:]
        for k, j, half in self._backlash:
            # The motor side follows the link only once the play is taken up.
            side = min(q[j] + half, max(q[j] - half, self._encoder_side[k]))
            self._encoder_side[k] = q[j] = side
        for i, step in self._quantised:
            q[i] = step * round(q[i] / step)
        for i, std in self._position_noise:
            q[i] += std * self._gauss()
        for i, std in self._velocity_noise:
            qd[i] += std * self._gauss()
        return q, qd
