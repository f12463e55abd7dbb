"""
Task-space control laws of the paper behind one interface (sections 3.1-3.2).

Every law maps the measured joint state and the reference to active joint torques through the
effective Jacobian transpose, ``tau_a = Ja~^T tau^`` (eq. 6), and differs only in the task force
``tau^``:

=============  =================================================================  ========
law            task force tau^                                                    paper
=============  =================================================================  ========
``open_loop``  none: zero torque (the arm left to itself)                         -
``tej``        kP e + kD e'                                                        3.1
``mtej``       kP e + kD e' + kt tau^_{t-dt}                                       (9, 10)
``mtej_i*``    kP e + kD e' + kI int e dt + kt tau^_{t-dt}                         (11)
``fmtej``      kP e + kD~ e' + kI~ int e dt + kt tau^_{t-dt}, gains from fuzzy     (12, 13)
=============  =================================================================  ========

One class, :class:`TaskSpaceController`, runs the common pipeline (measure the task, estimate
e'', effective Jacobian, task force, eq. 6, saturation, low-pass filter, memory for the next
step) for all of them, so the offline simulation, the plant node and the rig run the same code.
Every reading the paper leaves open is a field of :class:`LawConfig`; docs/control-laws.md argues
the defaults.

Hot path: floats and short lists, no numpy, about 10-20 us per step for the 2-link rig.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any, TypeAlias

from fmtej_controller.arm import dynamics_lists, PlanarArm, task_terms_lists
from fmtej_controller.effective import (effective_jacobian_mass_free_lists, effective_terms_lists,
                                        task_space_inertia_lists)
from fmtej_controller.fuzzy import breakpoints_for_reading, FuzzyGainTuner, FuzzyParams
from fmtej_controller.observer import ObserverConfig
from fmtej_controller.parameters import described

LAW_NAMES = ('open_loop', 'tej', 'mtej', 'mtej_i100', 'mtej_i250', 'fmtej')
"""The paper's six laws, each with the literal reading of its equations."""

VARIANT_NAMES = ('fmtej_rig',)
"""Named configurations beyond the paper: ``fmtej_rig`` is the fuzzy MTEJ with integrator as
the rig runs it through its loop of sampled, delayed sensors (docs/control-laws.md, 'Through
the rig's loop'): the law of eq. (12) with the options of :data:`RIG_OPTIONS`."""

_INTEGRATING = ('mtej_i', 'mtej_i100', 'mtej_i250', 'fmtej')

DEFAULT_FUZZY_READING = breakpoints_for_reading('b')
"""Fuzzy breakpoints the laws use by default: reading 'b' of the paper's ambiguous L1/L2
sentence (rate 0.005/0.01 m/s, acceleration 0.1/0.2 m/s^2). Both readings were run on every
scenario (docs/control-laws.md has the table): 'b' gives the paper's full case-2 pattern on the
Table-5 arm (overshoot 16.2 % against 23.2 % under 'a'), the lower errors in case 1 on both
arms and in section 5 from branch +1, and keeps |Ja~| away from 0 from branch -1, where 'a'
reaches Ja~ = 0; 'a' has the smaller steady-state error in a few point-to-point runs (Table-5
and rig case 2, section 5 from branch -1). The data chose 'b' over the more literal 'a', and
:class:`fmtej_controller.fuzzy.FuzzyParams` defaults to it too."""

INTERNAL_NAMES = ('e', 'de', 'dde', 'D1', 'D2', 'kI_eff', 'kD_eff', 'kt', 'tau_hat',
                  'integral', 'integral_cmd', 'ja_eff')
"""Per-task-coordinate internals every law reports (NaN where a law has no such term)."""

Reference: TypeAlias = tuple[Sequence[float], Sequence[float], Sequence[float]]
"""What a law tracks at one instant: (x_d, x_d', x_d''), each m values (m, m/s, m/s^2)."""


class ControlConfigError(ValueError):
    """A controller configuration that cannot be run; the message says what to change."""


class MeasurementError(ValueError):
    """A measurement the controller refuses (wrong length or not finite)."""


@dataclass(frozen=True)
class LawConfig:
    """
    Gains and the paper's open choices. Units: task in m, torques in N m, time in s.

    :param law: one of :data:`LAW_NAMES` or ``'mtej_i'`` (MTEJ with a fixed integrator of gain
        ki; ``mtej_i100``/``mtej_i250`` are the same law with the paper's two gains).
    :param kp: proportional gain kP (N/m), Table 4: 40.
    :param kd: derivative gain kD (N s/m), Table 4: 70.
    :param ki: integral gain kI (N/(m s)); Table 4: 350 fuzzy, 250 big, 100 small.
    :param e_max: eq. (10) error threshold e_max (m). The paper prints "3 m"; the default
        reads it as 3 mm, the only reading under which kt acts as a switch (docs argue it).
    :param de_max: eq. (10) rate threshold e'_max (m/s); the paper prints "30 m/s".
    :param use_memory: include the kt tau^_{t-dt} term (False gives TEJ).
    :param memory_source: what tau^_{t-dt} is: ``'raw'``, the previous task force as computed
        (the literal eq. 9), or ``'applied'``, the task force that the saturated and filtered
        torque actually delivered (Ja~^-T tau_applied, only while Ja~ is regular).
    :param torque_limit: symmetric limit on each active joint's command (N m); inf for none.
    :param filter_cutoff_hz: first-order low-pass on the joint command (Hz); 0 turns it off.
        The paper filters its commands but gives no cut-off.
    :param dde_cutoff_hz: cut-off of the low-pass on the differenced e' that estimates e''.
    :param jacobian: ``'model'`` (eq. 5 with the arm's masses) or ``'mass_free'`` (uniform
        passive last link, lengths only).
    :param ja_min: below this |det Ja~| (m for one task coordinate) the arm is at the null-motion
        singularity where the task cannot be moved; see :meth:`TaskSpaceController.compute`.
    :param fuzzy: membership parameters of the gain tuner (eq. 13); default: the paper's rig
        values under reading ``'b'`` of its L1/L2 sentence (:data:`DEFAULT_FUZZY_READING`).
    :param dt: control period (s).

    Options for a loop with sampled, delayed sensors (docs/control-laws.md, 'Through the rig's
    loop'); each default is the paper's literal law:

    :param rate_discretisation: how the damping term kD~ e' is applied by a law that steps
        every dt and holds its command in between: ``'none'`` (as written), or ``'exact'``:
        the gain whose force, held over the step, slows the task-space inertia H^ of eq. (8)
        as the continuous damper kD~ would (:func:`sampled_damping_gain`). Held over a long
        step, the literal gain overshoots: kD~ dt / H^ beyond 2 is unstable.
    :param integral_form: ``'gain_times_integral'``, eq. (12) as written (kI~ times the
        integral of e), or ``'integral_of_gained_error'``, the integral of kI~ e: the fuzzy
        gain then scales what is added, and a jump of D1 cannot make the integral command
        jump.
    :param memory_time_s: 0: the memory term kt tau^_{t-dt} of eq. (9) per control step, as
        written; > 0: the same memory in continuous time with this time constant
        (:func:`continuous_memory`), so that what it does per second does not depend on dt
        (the literal law is this with memory_time_s = dt).
    :param memory_gain_limit: upper bound on kt of eq. (10) (1: none). With kt near 1 the
        memory's steady force P / (1 - kt) tends to kP e_max sign(e) whatever the error: a
        relay whose sign follows the noise. A bound keeps it a gain of 1 / (1 - limit).
    :param rest_error_m: 0: no rest band; > 0: while |e| < rest_error_m and
        |e'| < rest_rate_mps the integral and the memory hold (the arm is at rest within the
        accuracy asked for, and integrating against stiction only makes it hunt). Once in,
        the band is left only beyond ``rest_hysteresis`` times both bounds.
    :param rest_rate_mps: the rate bound of the rest band (m/s).
    :param rest_hysteresis: factor (>= 1) by which the rest band widens once entered.
    :param rest_leak_s: 0: in the rest band the integral and the memory hold their values;
        > 0: they decay with this time constant (s), so that the torque that broke the
        stiction on the way in does not keep pushing the arm at rest (a horizontal arm held
        by stiction stays where it is while its torque falls; with gravity keep 0).
    :param observer: None: the law steps on the newest samples as they are; an
        :class:`fmtej_controller.observer.ObserverConfig`: the runner and the node step it on
        the state that observer predicts to the instant the command acts
        (:class:`fmtej_controller.sampling.SampledController`).
    """

    law: str = 'fmtej'
    kp: float = described(40.0, 'proportional gain kP, Table 4', unit='N/m', low=0.0,
                          high=1000.0)
    kd: float = described(70.0, 'derivative gain kD, Table 4', unit='N s/m', low=0.0,
                          high=1000.0)
    ki: float = described(350.0, 'integral gain kI, Table 4 (fuzzy MTEJ)', unit='N/(m s)',
                          low=0.0, high=10000.0)
    e_max: float = described(0.003, 'eq. (10) error threshold e_max', unit='m', low=1e-6,
                             high=10.0, parameter='e_max_m')
    de_max: float = described(0.03, "eq. (10) rate threshold e'_max", unit='m/s', low=1e-6,
                              high=100.0, parameter='de_max_mps')
    use_memory: bool = True
    memory_source: str = 'raw'
    torque_limit: float = described(0.5, 'command saturation', unit='N m', low=1e-3,
                                    high=10.0, parameter='torque_limit_nm')
    filter_cutoff_hz: float = 100.0
    dde_cutoff_hz: float = 50.0
    jacobian: str = 'model'
    ja_min: float = described(0.01, '|Ja~| below which the accumulators freeze', unit='m',
                              low=0.0, high=1.0, parameter='ja_min_m')
    fuzzy: FuzzyParams = field(default_factory=FuzzyParams)
    dt: float = 0.001
    rate_discretisation: str = 'none'
    integral_form: str = 'gain_times_integral'
    memory_time_s: float = 0.0
    memory_gain_limit: float = 1.0
    rest_error_m: float = 0.0
    rest_rate_mps: float = 0.0
    rest_hysteresis: float = 2.0
    rest_leak_s: float = 0.0
    observer: ObserverConfig | None = None

    def __post_init__(self):
        if self.law not in LAW_NAMES + ('mtej_i',):
            raise ControlConfigError(f'unknown law {self.law!r}; choose one of {LAW_NAMES}')
        numbers = {'kp': self.kp, 'kd': self.kd, 'ki': self.ki, 'e_max': self.e_max,
                   'de_max': self.de_max, 'filter_cutoff_hz': self.filter_cutoff_hz,
                   'dde_cutoff_hz': self.dde_cutoff_hz, 'ja_min': self.ja_min, 'dt': self.dt}
        for name, value in numbers.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ControlConfigError(f'{name} must be a finite number >= 0, got {value!r}')
        if self.e_max <= 0 or self.de_max <= 0 or self.dt <= 0:
            raise ControlConfigError('e_max, de_max and dt must be > 0')
        if not self.torque_limit > 0:
            raise ControlConfigError('torque_limit must be > 0 (use inf for no limit)')
        if self.memory_source not in ('raw', 'applied'):
            raise ControlConfigError("memory_source must be 'raw' or 'applied'")
        if self.jacobian not in ('model', 'mass_free'):
            raise ControlConfigError("jacobian must be 'model' or 'mass_free'")
        if self.filter_cutoff_hz * self.dt >= 0.5 and self.filter_cutoff_hz > 0:
            raise ControlConfigError('filter_cutoff_hz must be below the Nyquist rate 1/(2 dt)')
        if self.rate_discretisation not in RATE_DISCRETISATIONS:
            raise ControlConfigError(f'rate_discretisation must be one of '
                                     f'{RATE_DISCRETISATIONS}, got {self.rate_discretisation!r}')
        if self.integral_form not in INTEGRAL_FORMS:
            raise ControlConfigError(f'integral_form must be one of {INTEGRAL_FORMS}, got '
                                     f'{self.integral_form!r}')
        options = {'memory_time_s': self.memory_time_s, 'rest_error_m': self.rest_error_m,
                   'rest_rate_mps': self.rest_rate_mps, 'rest_leak_s': self.rest_leak_s}
        for name, value in options.items():
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value < 0):
                raise ControlConfigError(f'{name} must be a finite number >= 0, got {value!r}')
        if not (isinstance(self.memory_gain_limit, (int, float))
                and 0.0 <= self.memory_gain_limit <= 1.0):
            raise ControlConfigError(f'memory_gain_limit must be in [0, 1], got '
                                     f'{self.memory_gain_limit!r}')
        if self.rest_error_m > 0 and not self.rest_rate_mps > 0:
            raise ControlConfigError('a rest band (rest_error_m > 0) needs rest_rate_mps > 0')
        if not (isinstance(self.rest_hysteresis, (int, float))
                and 1.0 <= self.rest_hysteresis < math.inf):
            raise ControlConfigError(f'rest_hysteresis must be a finite number >= 1, got '
                                     f'{self.rest_hysteresis!r}')
        if self.observer is not None and not isinstance(self.observer, ObserverConfig):
            raise ControlConfigError('observer must be None or an ObserverConfig')


RATE_DISCRETISATIONS = ('none', 'exact')
INTEGRAL_FORMS = ('gain_times_integral', 'integral_of_gained_error')

RIG_OBSERVER = ObserverConfig(horizon_s=0.0015)
"""The observer of ``fmtej_rig``: predicts 1.5 ms ahead, the rig's nominal actuation delay
(the ``rig`` plant preset's ``actuation_delay_s``, docs/plant.md); other settings default."""

RIG_OPTIONS = {'rate_discretisation': 'exact', 'integral_form': 'integral_of_gained_error',
               'memory_time_s': 0.01, 'memory_gain_limit': 0.8, 'rest_error_m': 0.00015,
               'rest_rate_mps': 0.002, 'rest_hysteresis': 2.0, 'rest_leak_s': 1.0,
               'observer': RIG_OBSERVER}
"""What ``fmtej_rig`` changes in the literal fuzzy MTEJ with integrator, each argued with the
measurements behind it in docs/control-laws.md ('Through the rig's loop')."""

_PRESETS: dict[str, dict[str, Any]] = {
    'open_loop': {'law': 'open_loop', 'ki': 0.0, 'use_memory': False},
    'tej': {'law': 'tej', 'ki': 0.0, 'use_memory': False},
    'mtej': {'law': 'mtej', 'ki': 0.0},
    'mtej_i100': {'law': 'mtej_i100', 'ki': 100.0},
    'mtej_i250': {'law': 'mtej_i250', 'ki': 250.0},
    'fmtej': {'law': 'fmtej', 'ki': 350.0},
    'fmtej_rig': {'law': 'fmtej', 'ki': 350.0, **RIG_OPTIONS},
}


def law_config(name: str, **overrides: Any) -> LawConfig:
    """
    Return the configuration of a named law, with field overrides.

    Table 4 gains; :data:`VARIANT_NAMES` with their options.
    """
    if name not in _PRESETS:
        raise ControlConfigError(f'unknown controller {name!r}; choose one of '
                                 f'{LAW_NAMES + VARIANT_NAMES}')
    fields = dict(_PRESETS[name])
    fields.update(overrides)
    return LawConfig(**fields)


# --- the paper's equations, one function each -------------------------------------------------

def soft_switch_gain(e: float, de: float, e_max: float, de_max: float) -> float:
    """kt_ii = exp(-(|e_i|/e_max_i + |e'_i|/e'_max_i)), eq. (10)."""
    return math.exp(-(abs(e) / e_max + abs(de) / de_max))


def fuzzy_tuned_gains(d1: float, d2: float, ki: float, kd: float) -> tuple[float, float]:
    """kI~ = (0.5 + D1) kI and kD~ = (1 + D2) kD, eq. (13)."""
    return (0.5 + d1) * ki, (1.0 + d2) * kd


def task_force(e: float, de: float, integral: float, tau_prev: float, kp: float, kd: float,
               ki: float, kt: float) -> float:
    """
    tau^ = kP e + kD e' + kI int e dt + kt tau^_{t-dt} for one task coordinate.

    Eq. (12) with the fuzzy gains of eq. (13) substituted for kD and kI; eq. (11) with fixed
    gains; eq. (9) with ki = 0; TEJ with ki = kt = 0.
    """
    return kp * e + kd * de + ki * integral + kt * tau_prev


def sampled_damping_gain(kd: float, inertia: float, dt: float) -> float:
    """
    Return the damping gain for a force held over dt: ``(H^/dt) (1 - exp(-kd dt / H^))`` (N s/m).

    A free task-space inertia H^ (eq. 8) under the continuous damper kd slows from v to
    v exp(-kd dt / H^) in dt; this is the gain whose force, computed from v and held over dt
    (a zero-order hold), does the same. It tends to kd as dt -> 0 and never exceeds H^ / dt
    (a deadbeat step), where kd itself, held over dt, overshoots once kd dt / H^ > 1 and is
    unstable beyond 2. Option ``rate_discretisation='exact'``.
    """
    if not inertia > 0.0:
        return kd
    x = kd * dt / inertia
    return kd if x < 1e-9 else inertia / dt * -math.expm1(-x)


def continuous_memory(memory: float, p: float, kt: float, dt: float,
                      time_constant: float) -> float:
    """
    Return the memory term of eq. (9) in continuous time: ``T M' = kt (P + M) - M`` over dt.

    Eq. (9) adds ``M_k = kt tau^_{k-1} = kt (P_{k-1} + M_{k-1})`` per control step, so what it
    does per second grows with the control rate. With a time constant T the same update is
    integrated exactly over dt with P and kt held: M relaxes towards its fixed point
    ``kt P / (1 - kt)`` at the rate ``(1 - kt) / T`` (and integrates ``kt P / T`` when kt = 1).
    Eq. (9) is its forward-Euler step with T = dt. Option ``memory_time_s``.
    """
    leak = 1.0 - kt
    if leak * dt < 1e-12 * time_constant:
        return memory + kt * p * dt / time_constant
    target = kt * p / leak
    return target + (memory - target) * math.exp(-leak * dt / time_constant)


def transpose_torque(ja: Sequence[Sequence[float]], tau_hat: Sequence[float]) -> list[float]:
    """tau_a = Ja~^T tau^, eq. (6): ja is m rows of a entries, tau_hat m entries."""
    if len(tau_hat) == 1:
        f = tau_hat[0]
        return [v * f for v in ja[0]]
    return [sum(row[j] * f for row, f in zip(ja, tau_hat)) for j in range(len(ja[0]))]


def low_pass_coefficient(cutoff_hz: float, dt: float) -> float:
    """Smoothing factor of a first-order low-pass sampled at dt: exact for a held input."""
    if cutoff_hz <= 0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


def _determinant(rows):
    k = len(rows)
    if k == 1:
        return rows[0][0]
    if k == 2:
        return rows[0][0] * rows[1][1] - rows[0][1] * rows[1][0]
    total = 0.0
    for j in range(k):
        minor = [row[:j] + row[j + 1:] for row in rows[1:]]
        total += (-1) ** j * rows[0][j] * _determinant(minor)
    return total


def _solve_transpose(ja, tau):
    """Solve Ja~^T f = tau for the task force f (Ja~ square, regular), small Cramer's rule."""
    k = len(tau)
    jt = [[ja[i][j] for i in range(k)] for j in range(k)]
    det = _determinant(jt)
    out = []
    for c in range(k):
        m = [row[:c] + [tau[r]] + row[c + 1:] for r, row in enumerate(jt)]
        out.append(_determinant(m) / det)
    return out


def check_transpose_arm(arm: PlanarArm, jacobian: str) -> None:
    """Raise ControlConfigError unless eq. (6) and the chosen Ja~ form apply to ``arm``."""
    if arm.m != arm.a:
        raise ControlConfigError(
            f'the transpose law needs as many task coordinates as active joints '
            f'(m = a), this arm has m = {arm.m}, a = {arm.a}')
    if jacobian == 'mass_free':
        effective_jacobian_mass_free_lists(arm, [0.0] * arm.n)  # raises if inapplicable


def measure_task(arm: PlanarArm, jacobian: str, q: Sequence[float], qd: Sequence[float]
                 ) -> tuple[list[float], list[float], tuple[float, ...], tuple[float, ...],
                            Sequence[Sequence[float]], float]:
    """
    Return the validated joint state and the task terms every law starts from.

    :param jacobian: ``'model'`` (eq. 5) or ``'mass_free'``.
    :returns: (q, qd) as float lists, task coordinates x (m values), task Jacobian J (flat
        m*n), effective Jacobian Ja~ (m rows of a) and its determinant.
    :raises MeasurementError: for a wrong length or a non-finite value.
    """
    n, m, na = arm.n, arm.m, arm.a
    if len(q) != n or len(qd) != n:
        raise MeasurementError(f'expected {n} joint positions and rates, got '
                               f'{len(q)} and {len(qd)}')
    if type(q) is not list or type(qd) is not list:   # e.g. numpy arrays from a node
        q, qd = list(map(float, q)), list(map(float, qd))
    if not math.isfinite(sum(q) + sum(qd)):
        raise MeasurementError('joint measurement is not finite (NaN or inf)')
    xs, J, ja_flat = task_terms_lists(arm, q)
    if jacobian == 'mass_free':
        ja: Sequence[Sequence[float]] = effective_jacobian_mass_free_lists(arm, q)
    else:
        ja = [ja_flat] if m == 1 else [ja_flat[i * na:(i + 1) * na] for i in range(m)]
    det = ja[0][0] if m == 1 else _determinant(ja)
    return q, qd, xs, J, ja, det


def task_error(x_d: Sequence[float], xd_d: Sequence[float], xs: Sequence[float],
               J: Sequence[float], qd: Sequence[float]) -> tuple[list[float], list[float]]:
    """Return e = x_d - x and e' = x_d' - J q' per task coordinate (m, m/s); J flat m*n."""
    n = len(qd)
    e, de = [], []
    for i, x in enumerate(xs):
        rate = xd_d[i]
        for j in range(n):
            rate -= J[i * n + j] * qd[j]
        e.append(x_d[i] - x)
        de.append(rate)
    return e, de


def actuate(ja: Sequence[Sequence[float]], tau_hat: Sequence[float], limit: float, alpha: float,
            filtered: list[float]) -> tuple[list[float], list[float]]:
    """
    Joint command from a task force: eq. (6), saturation at +-limit, then the low-pass.

    ``filtered`` (a values) is the filter state, updated in place. Returns (tau, tau_raw).
    """
    tau_raw = transpose_torque(ja, tau_hat)
    for j, t in enumerate(tau_raw):
        sat = limit if t > limit else (-limit if t < -limit else t)
        filtered[j] += alpha * (sat - filtered[j])
    return list(filtered), tau_raw


@dataclass(slots=True)
class ControlOutput:
    """
    What one control step produced.

    :param tau: commanded torque of each active joint after saturation and filter (N m).
    :param tau_raw: torque before saturation and filter (N m).
    :param internals: per task coordinate lists under the names of :data:`INTERNAL_NAMES`.
    :param degenerate: True when |det Ja~| < ja_min (accumulators frozen).
    :param status: '' or a sentence saying why the law did something special.
    :param x: measured task coordinates (m); ``x_des`` the reference (m).
    """

    tau: list
    tau_raw: list
    internals: dict
    degenerate: bool
    status: str
    x: list
    x_des: list


class TaskSpaceController:
    """
    The paper's controllers (open loop, TEJ, MTEJ, MTEJ+I, fuzzy MTEJ+I) for one arm.

    Call :meth:`compute` once per control period with the measured joint state; the controller
    keeps its own state (integral, tau^ memory, e' history, filter) and :meth:`reset` clears it.
    The same object runs in the offline simulation, the plant node and on the rig.
    """

    _de_prev: list[float] | None

    def __init__(self, arm: PlanarArm, config: LawConfig | None = None) -> None:
        if config is None:
            config = LawConfig()
        self.arm = arm
        self.retune(config)
        self.reset()

    def retune(self, config: LawConfig) -> None:
        """
        Switch to ``config`` (same arm) keeping the state: integral, memory, filters.

        This is how a node applies a live gain change without a bump.
        """
        check_transpose_arm(self.arm, config.jacobian)
        self.config = config
        self._fuzzy = FuzzyGainTuner(config.fuzzy) if config.law == 'fmtej' else None
        self._alpha_cmd = low_pass_coefficient(config.filter_cutoff_hz, config.dt)
        self._alpha_dde = low_pass_coefficient(config.dde_cutoff_hz, config.dt)
        # Which terms of eq. (12) this law has, decided once (the step runs at 1 kHz).
        law = config.law
        self._acts = law != 'open_loop'
        self._integrates = law in _INTEGRATING
        self._fixed_ki = config.ki if law in _INTEGRATING and law != 'fmtej' else 0.0
        self._memory = config.use_memory and law not in ('tej', 'open_loop')
        self._options = (config.rate_discretisation != 'none'
                         or config.integral_form != 'gain_times_integral'
                         or config.memory_time_s > 0 or config.memory_gain_limit < 1.0
                         or config.rest_error_m > 0)

    @property
    def name(self) -> str:
        return self.config.law

    def with_config(self, **changes: Any) -> 'TaskSpaceController':
        """Return a new controller for the same arm with some configuration fields changed."""
        return TaskSpaceController(self.arm, replace(self.config, **changes))

    def reset(self) -> None:
        """Clear the integral, the tau^ memory, the e'' estimator and the command filter."""
        m, a = self.arm.m, self.arm.a
        self._integral = [0.0] * m
        self._tau_prev = [0.0] * m
        self._de_prev = None
        self._dde = [0.0] * m
        self._filtered = [0.0] * a
        self._memory_state = [0.0] * m       # M of continuous_memory (memory_time_s > 0)
        self._at_rest = [False] * m

    def accumulators(self) -> tuple[list[float], list[float], list[float]]:
        """Return what the law accumulates: the integral, the tau^ memory and its state M."""
        return list(self._integral), list(self._tau_prev), list(self._memory_state)

    def restore_accumulators(self, state: tuple[list[float], list[float], list[float]]
                             ) -> None:
        """
        Put back the accumulators of :meth:`accumulators` (anti-windup).

        For a step whose torque was not applied (a soft limit zeroed it): the integral and the
        memory then hold, as they do at a singular Ja~, instead of winding up against the limit.
        """
        self._integral, self._tau_prev, self._memory_state = (list(v) for v in state)

    def _optioned_step(self, q, qd, ja, e, de, dt, alpha_dde, integrate, degenerate,
                       d1s, d2s, kis, kds, kts, icmd, tau_hat):
        """
        Return the task force with the loop options of :class:`LawConfig`; fill the output lists.

        Those options: rate discretisation, integral form, continuous or bounded memory, rest band
        and its leak.
        """
        cfg, arm = self.config, self.arm
        m = arm.m
        dde, integral, de_prev = self._dde, self._integral, self._de_prev
        tau_prev, memory_state, at_rest = self._tau_prev, self._memory_state, self._at_rest
        inertia = None
        if cfg.rate_discretisation == 'exact':
            H, _ = dynamics_lists(arm, q, qd)
            # Haa~ of eq. (5) needs no task rows: none are passed, so no kinematics is built.
            _, haa = effective_terms_lists(arm, H, ())
            inertia = task_space_inertia_lists(ja, haa)
        gained = cfg.integral_form == 'integral_of_gained_error'
        for i in range(m):
            e_i, de_i = e[i], de[i]
            if de_prev is not None:
                dde[i] += alpha_dde * ((de_i - de_prev[i]) / dt - dde[i])
            if not self._acts:
                continue
            kd, ki = cfg.kd, self._fixed_ki
            if self._fuzzy is not None:
                d1s[i], d2s[i] = self._fuzzy.evaluate(e_i, de_i, dde[i])
                ki, kd = fuzzy_tuned_gains(d1s[i], d2s[i], cfg.ki, cfg.kd)
            if inertia is not None:
                kd = sampled_damping_gain(kd, inertia[i][i], dt)
            rest = False
            if cfg.rest_error_m > 0:
                widen = cfg.rest_hysteresis if at_rest[i] else 1.0
                rest = (abs(e_i) < widen * cfg.rest_error_m
                        and abs(de_i) < widen * cfg.rest_rate_mps)
                at_rest[i] = rest
            leak = (math.exp(-dt / cfg.rest_leak_s) if rest and cfg.rest_leak_s > 0
                    and not degenerate else 1.0)
            if integrate and not rest:
                integral[i] += (ki * e_i if gained else e_i) * dt
            elif leak < 1.0:
                integral[i] *= leak
            icmd[i] = integral[i] if gained else ki * integral[i]
            p = cfg.kp * e_i + kd * de_i + icmd[i]
            kis[i], kds[i] = ki, kd
            mem = 0.0
            if self._memory:
                kt = kts[i] = min(soft_switch_gain(e_i, de_i, cfg.e_max, cfg.de_max),
                                  cfg.memory_gain_limit)
                if cfg.memory_time_s > 0:
                    mem = memory_state[i]
                    if not (rest or degenerate):
                        previous_p = tau_prev[i] - mem
                        mem = continuous_memory(mem, previous_p, kt, dt, cfg.memory_time_s)
                elif rest or degenerate:
                    mem = memory_state[i]           # held: the memory of the last step
                else:
                    mem = kt * tau_prev[i]
                if leak < 1.0:
                    mem *= leak
                memory_state[i] = mem
            tau_hat[i] = p + mem

    def compute(self, q: Sequence[float], qd: Sequence[float], reference: Reference,
                dt: float | None = None) -> ControlOutput:
        """
        One control step.

        :param q: measured joint angles, n values (rad), active and passive.
        :param qd: measured joint rates, n values (rad/s).
        :param reference: (x_d, x_d', x_d'') each m values (m, m/s, m/s^2).
        :param dt: time since the previous step (s), for the integral, the e'' estimate and
            the command filter; ``None`` is the configured period. A node whose timer drops a
            tick passes the elapsed time, so the integral stays an integral over time.
        :returns: :class:`ControlOutput`.
        :raises MeasurementError: for a wrong length or a non-finite value; the caller must then
            command zero torque (the nodes do, and say so).

        Near the null-motion singularity (|det Ja~| < ja_min) eq. (6) still gives a bounded
        torque, since it multiplies by Ja~ rather than dividing by it, but the task cannot move,
        so the integral and the kt tau^ memory would wind up and throw a large command once the
        arm leaves the singularity. There the controller freezes both (integral and memory hold
        their last values), still applies the bounded transpose torque of the other terms, and
        reports ``degenerate`` with a status sentence.
        """
        arm, cfg = self.arm, self.config
        m = arm.m
        q, qd, xs, J, ja, det = measure_task(arm, cfg.jacobian, q, qd)
        degenerate = abs(det) < cfg.ja_min
        x_d, xd_d, _ = reference

        if dt is None or dt == cfg.dt:
            dt, alpha_cmd, alpha_dde = cfg.dt, self._alpha_cmd, self._alpha_dde
        elif not dt > 0.0:
            raise MeasurementError(f'the step needs dt > 0, got {dt}')
        else:
            alpha_cmd = low_pass_coefficient(cfg.filter_cutoff_hz, dt)
            alpha_dde = low_pass_coefficient(cfg.dde_cutoff_hz, dt)
        integrate = self._integrates and not degenerate
        fuzzy, memory, acts = self._fuzzy, self._memory, self._acts
        kp, kd0, ki0, e_max, de_max = cfg.kp, cfg.kd, self._fixed_ki, cfg.e_max, cfg.de_max
        e, de = task_error(x_d, xd_d, xs, J, qd)
        dde = self._dde
        nan = math.nan
        d1s, d2s, kis, kds, kts = [nan] * m, [nan] * m, [nan] * m, [nan] * m, [nan] * m
        icmd, tau_hat = [nan] * m, [0.0] * m
        integral, de_prev, tau_prev = self._integral, self._de_prev, self._tau_prev
        if self._options:
            self._optioned_step(q, qd, ja, e, de, dt, alpha_dde, integrate, degenerate,
                                d1s, d2s, kis, kds, kts, icmd, tau_hat)
        else:
            for i in range(m):
                e_i, de_i = e[i], de[i]
                if de_prev is not None:
                    dde[i] += alpha_dde * ((de_i - de_prev[i]) / dt - dde[i])
                if integrate:
                    integral[i] += e_i * dt
                if not acts:
                    continue
                kd, ki, kt = kd0, ki0, 0.0
                if fuzzy is not None:
                    d1s[i], d2s[i] = fuzzy.evaluate(e_i, de_i, dde[i])
                    ki, kd = fuzzy_tuned_gains(d1s[i], d2s[i], cfg.ki, kd0)
                if memory:
                    kt = kts[i] = soft_switch_gain(e_i, de_i, e_max, de_max)
                kis[i], kds[i] = ki, kd
                icmd[i] = ki * integral[i]
                tau_hat[i] = task_force(e_i, de_i, integral[i], tau_prev[i], kp, kd, ki, kt)
        self._de_prev = de

        tau, tau_raw = actuate(ja, tau_hat, cfg.torque_limit, alpha_cmd, self._filtered)

        status = ''
        if degenerate:
            status = (f'|det Ja~| = {abs(det):.3g} below ja_min = {cfg.ja_min:g}: the task '
                      'coordinate cannot be moved here; integral and tau^ memory frozen')
        elif cfg.memory_source == 'applied':
            self._tau_prev = _solve_transpose(ja, tau)
        else:
            self._tau_prev = tau_hat
        internals = {'e': e, 'de': de, 'dde': list(dde), 'D1': d1s, 'D2': d2s,
                     'kI_eff': kis, 'kD_eff': kds, 'kt': kts, 'tau_hat': tau_hat,
                     'integral': list(integral), 'integral_cmd': icmd, 'ja_eff': [det] * m}
        # Positional: this runs every control period (fields in declaration order).
        return ControlOutput(tau, tau_raw, internals, degenerate, status, list(xs), list(x_d))


def make_controller(arm: PlanarArm, name: str, **overrides: Any) -> TaskSpaceController:
    """
    Return a :class:`TaskSpaceController` for a named law.

    It has the paper's gains and overrides.
    """
    return TaskSpaceController(arm, law_config(name, **overrides))
