"""
Mamdani fuzzy gain tuner of the fuzzy MTEJ controller with integrator (eq. 13, Tables 2-3).

The tuner maps the task-space error ``e`` (m), its rate ``e'`` (m/s) and its acceleration
``e''`` (m/s^2) to the two gain modifiers of eq. (12)-(13),

    kI~ = (0.5 + D1) kI,    kD~ = (1 + D2) kD,

with D1 from the 16 rules of Table 2 (inputs e', e'') and D2 from the 8 rules of Table 3
(inputs e, e'). Inference is Mamdani: AND = min, each rule clips its output set (min), the
clipped sets are aggregated by max and the result is the centroid of the aggregate.

Everything that defines the fuzzy system lives here, once: the parameters (:class:`FuzzyParams`),
the membership functions, and the rule tables as data (:data:`D1_RULES`, :data:`D2_RULES`).
:class:`FuzzyGainTuner` is the fast path that runs in every 1 ms control step (pure Python, a
few microseconds a call); ``fuzzy_reference.SkfuzzyReference`` builds the same system with
scikit-fuzzy to check it.

Membership shapes. The paper's Figs. 1-2, which show the sets, are missing from the text; it
names the sets and their breakpoints (L for e; L1, L2 for e' and e'') and nothing else. The
shapes chosen here are the simplest ones those names admit:

* e: two complementary ramps EN, EP crossing at e = 0, saturating at -L and +L.
* e', e'': four sets per input. The outer ones ("big", RBN/RBP, ABN/ABP) are shoulders that are
  full beyond -L2/+L2 and vanish inside -L1/+L1; the inner ones ("small", RN/RP, AN/AP) are
  trapezoids that are full at -L1/+L1 and cross at 0. Adjacent sets overlap and sum to one (a
  partition of unity), so every input fires at least one rule with degree >= 1/2 and the
  centroid is always defined.
* Every input set is flat beyond its outermost breakpoint, so an input beyond the universe
  gets the edge membership (a large error is simply "big").
* Outputs: one ramp per term on the universe [lo, hi] of width w. N is 1 at lo and falls to 0
  at lo + output_spread * w; P mirrors it. With output_spread = 0.5 (default) the two sets are
  half-universe right triangles that touch at the centre: they do not overlap, so equal N and
  P activations give exactly the centre (the nominal gain) and a lone N (P) rule fired at 1
  gives lo + w/6 (hi - w/6). With output_spread = 1 they are complementary full-universe ramps
  (softer: the output range shrinks to lo + w/3 ... hi - w/3). Ramps peaking at the universe
  ends are chosen over triangles centred inside it so that a single term can push the gain
  towards the bound the paper gives for it (eq. 13).

Rig values (paper, section 4): L = 0.001 m; "L1 and L2 ... for rate and acceleration of error are
(0.01, 0.005) and (0.1, 0.2)", read by default (reading 'b') as L1 = 0.005 m/s and
L2 = 0.01 m/s for e', L1 = 0.1 m/s^2 and L2 = 0.2 m/s^2 for e'' (see
:func:`breakpoints_for_reading`, which also gives reading 'a').
"""

from collections.abc import Callable
from dataclasses import dataclass, fields
import math
from typing import Any

from fmtej_controller.parameters import described

ERROR_TERMS = ('EN', 'EP')
"""Fuzzy sets of the error e (m), in the row order of Table 3."""

RATE_TERMS = ('RBN', 'RN', 'RP', 'RBP')
"""Fuzzy sets of the error rate e' (m/s): rows of Table 2, columns of Table 3."""

ACCEL_TERMS = ('ABN', 'AN', 'AP', 'ABP')
"""Fuzzy sets of the error acceleration e'' (m/s^2): columns of Table 2."""

OUTPUT_TERMS = ('N', 'P')
"""Fuzzy sets of both outputs (the paper's ON1/OP1 for D1, ON2/OP2 for D2)."""

D1_RULES = (
    # ABN  AN   AP   ABP        e'' (columns), e' (rows)
    ('N', 'N', 'N', 'N'),   # RBN
    ('N', 'P', 'P', 'N'),   # RN
    ('N', 'P', 'P', 'N'),   # RP
    ('N', 'N', 'N', 'N'),   # RBP
)
"""Table 2 (D1, the integrator): ``D1_RULES[i][j]`` is the output term of the rule
"e' is RATE_TERMS[i] and e'' is ACCEL_TERMS[j]". The integrator is opened (P) only while both
the rate and the acceleration of the error are small, i.e. once the transient is over and what
is left is a permanent error (friction, deadband)."""

D2_RULES = (
    # RBN  RN   RP   RBP        e' (columns), e (rows)
    ('P', 'P', 'N', 'N'),   # EN
    ('N', 'N', 'P', 'P'),   # EP
)
"""Table 3 (D2, the damping): ``D2_RULES[i][j]`` is the output term of the rule
"e is ERROR_TERMS[i] and e' is RATE_TERMS[j]". kD is raised (P) when e and e' have the same sign
(the error is growing) and lowered (N) when they differ (it is already shrinking)."""


class FuzzyConfigError(ValueError):
    """Fuzzy tuner parameters that do not describe a valid set of membership functions."""


@dataclass(frozen=True)
class FuzzyParams:
    """
    Breakpoints and output universes of the fuzzy gain tuner (eq. 13, Tables 2-3).

    :param L: breakpoint of the error sets EN/EP (m): EN is full for e <= -L, EP for e >= L.
    :param L1_rate: inner breakpoint of the error-rate sets (m/s): RN (RP) is full at -L1 (+L1).
    :param L2_rate: outer breakpoint of the error-rate sets (m/s), > L1_rate: RBN (RBP) is full
        for e' <= -L2 (>= +L2).
    :param L1_accel: inner breakpoint of the error-acceleration sets (m/s^2).
    :param L2_accel: outer breakpoint of the error-acceleration sets (m/s^2), > L1_accel.
    :param d1_range: (lo, hi) universe of D1, the integrator modifier of eq. (13),
        ``kI~ = (0.5 + D1) kI``; the paper's -0.5 <= D1 <= 0.5. lo >= -0.5 keeps kI~ >= 0.
    :param d2_range: (lo, hi) universe of D2, the damping modifier ``kD~ = (1 + D2) kD``; the
        paper allows -1 < D2 < 1 and uses (-0.6, 0.6) on the rig. lo > -1 keeps kD~ > 0.
    :param output_spread: support of each output set as a fraction of its universe width, in
        (0, 1]: N falls from 1 at lo to 0 at lo + spread * w, P rises from 0 at
        hi - spread * w to 1 at hi. The paper gives no output shapes; see the module docstring.
    """

    # Reading 'b' of the paper's sentence (breakpoints_for_reading); the node parameters of the
    # law's fuzzy breakpoints (fmtej_controller.parameters.parameter_specs lists them).
    L: float = described(0.001, 'fuzzy error breakpoint L', unit='m', low=1e-6, high=1.0,
                         parameter='fuzzy_L_m')
    L1_rate: float = described(0.005, 'fuzzy inner error-rate breakpoint L1', unit='m/s',
                               low=1e-6, high=10.0, parameter='fuzzy_L1_rate_mps')
    L2_rate: float = described(0.01, 'fuzzy outer error-rate breakpoint L2 (> L1)', unit='m/s',
                               low=1e-6, high=10.0, parameter='fuzzy_L2_rate_mps')
    L1_accel: float = described(0.1, 'fuzzy inner error-acceleration breakpoint L1',
                                unit='m/s^2', low=1e-6, high=100.0,
                                parameter='fuzzy_L1_accel_mps2')
    L2_accel: float = described(0.2, 'fuzzy outer error-acceleration breakpoint L2 (> L1)',
                                unit='m/s^2', low=1e-6, high=100.0,
                                parameter='fuzzy_L2_accel_mps2')
    d1_range: tuple = (-0.5, 0.5)
    d2_range: tuple = (-0.6, 0.6)
    output_spread: float = 0.5

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith('_range'):
                try:
                    lo, hi = (float(v) for v in value)
                except (TypeError, ValueError):
                    raise FuzzyConfigError(
                        f'{f.name} must be a pair (lo, hi) of numbers, got {value!r}') from None
                # Normalise a list (e.g. from a ROS parameter) to a hashable tuple of floats.
                object.__setattr__(self, f.name, (lo, hi))
                if not (math.isfinite(lo) and math.isfinite(hi)):
                    raise FuzzyConfigError(f'{f.name} must be finite, got {value!r}')
                if not lo < hi:
                    raise FuzzyConfigError(
                        f'{f.name} must have lo < hi, got {value!r}; swap or widen the bounds')
            else:
                try:
                    number = float(value)
                except (TypeError, ValueError):
                    raise FuzzyConfigError(
                        f'{f.name} must be a number, got {value!r}') from None
                object.__setattr__(self, f.name, number)
                if not math.isfinite(number):
                    raise FuzzyConfigError(f'{f.name} must be finite, got {value!r}')
        if not self.L > 0.0:
            raise FuzzyConfigError(f'L must be > 0 m, got {self.L!r}')
        for kind, unit in (('rate', 'm/s'), ('accel', 'm/s^2')):
            low, high = getattr(self, f'L1_{kind}'), getattr(self, f'L2_{kind}')
            if not 0.0 < low < high:
                raise FuzzyConfigError(
                    f'need 0 < L1_{kind} < L2_{kind} ({unit}), got L1_{kind}={low!r}, '
                    f'L2_{kind}={high!r}; swap them or make L2_{kind} larger')
        if self.d1_range[0] < -0.5:
            raise FuzzyConfigError(
                f'd1_range lower bound must be >= -0.5 so that kI~ = (0.5 + D1) kI stays >= 0 '
                f'(eq. 13), got {self.d1_range!r}')
        if self.d2_range[0] <= -1.0:
            raise FuzzyConfigError(
                f'd2_range lower bound must be > -1 so that kD~ = (1 + D2) kD stays > 0 '
                f'(eq. 13), got {self.d2_range!r}')
        if not 0.0 < self.output_spread <= 1.0:
            raise FuzzyConfigError(
                f'output_spread must be in (0, 1], got {self.output_spread!r}')


def breakpoints_for_reading(reading: str = 'b') -> dict[str, float]:
    """
    Rate and acceleration breakpoints for one reading of the paper's rig values.

    The paper (section 4) says: "L1 and L2 in Fig. 2 for rate and acceleration of error are
    (0.01, 0.005) and (0.1, 0.2), respectively", which parses two ways:

    * ``'a'``: L1 = (0.01, 0.005) and L2 = (0.1, 0.2) for (rate, acceleration), i.e.
      L1_rate = 0.01 m/s, L2_rate = 0.1 m/s, L1_accel = 0.005 m/s^2, L2_accel = 0.2 m/s^2. It
      keeps L1 < L2 for both inputs as written.
    * ``'b'`` (default): rate (L1, L2) = (0.01, 0.005) and acceleration (L1, L2) =
      (0.1, 0.2). Taken literally it has L1 > L2 for the rate, which is no valid set of
      breakpoints, so this reading sorts them: L1_rate = 0.005 m/s, L2_rate = 0.01 m/s,
      L1_accel = 0.1 m/s^2, L2_accel = 0.2 m/s^2. Both were run on every scenario; the data
      chose 'b' (docs/control-laws.md has the table), so it is the default of this function,
      of :class:`FuzzyParams` and of the laws.

    :param reading: ``'a'`` or ``'b'``.
    :returns: dict with keys L1_rate, L2_rate (m/s), L1_accel, L2_accel (m/s^2), to be passed
        as ``FuzzyParams(**breakpoints_for_reading('b'))``.
    :raises FuzzyConfigError: for any other reading.
    """
    if reading == 'a':
        return {'L1_rate': 0.01, 'L2_rate': 0.1, 'L1_accel': 0.005, 'L2_accel': 0.2}
    if reading == 'b':
        rate = sorted((0.01, 0.005))
        return {'L1_rate': rate[0], 'L2_rate': rate[1], 'L1_accel': 0.1, 'L2_accel': 0.2}
    raise FuzzyConfigError(f"unknown reading {reading!r} of the rig breakpoints; use 'a' or 'b'")


# --- membership functions ------------------------------------------------------------------
# Each input is a partition of unity in which only neighbouring sets overlap, so a crisp input
# has at most two non-zero memberships, and they belong to adjacent sets. The private
# ``_pair`` functions return that as (k, mu_k, mu_k+1); the fast path then only has to look at
# 2 x 2 rules per table instead of all of them. The formulas are written mirror-symmetrically
# (the membership of -x in a set is computed by the same floating-point operations as that of
# +x in its mirror set), so the tuner's symmetries hold bit for bit.

def _error_pair(e, L):
    """(0, EN(e), EP(e)) for the error e (m) and breakpoint L (m)."""
    if e <= -L:
        return 0, 1.0, 0.0
    if e >= L:
        return 0, 0.0, 1.0
    half = e / (2.0 * L)
    return 0, 0.5 - half, 0.5 + half


def _four_pair(x, L1, L2):
    """(k, mu_k, mu_k+1) of x in the four sets (BN, N, P, BP) with breakpoints L1 < L2."""
    if x <= -L1:
        if x <= -L2:
            return 0, 1.0, 0.0
        big = (-x - L1) / (L2 - L1)
        return 0, big, 1.0 - big
    if x >= L1:
        if x >= L2:
            return 2, 0.0, 1.0
        big = (x - L1) / (L2 - L1)
        return 2, 1.0 - big, big
    half = x / (2.0 * L1)
    return 1, 0.5 - half, 0.5 + half


def _expand(pair, n):
    k, mu_k, mu_next = pair
    memberships = [0.0] * n
    memberships[k] = mu_k
    memberships[k + 1] = mu_next
    return tuple(memberships)


def error_memberships(e: float, L: float) -> tuple[float, float]:
    """
    Memberships (EN, EP) of the error ``e`` (m) with breakpoint ``L`` (m).

    EN is 1 for e <= -L and falls linearly to 0 at e = +L; EP = 1 - EN.
    """
    return _expand(_error_pair(e, L), 2)


def four_set_memberships(x: float, L1: float, L2: float) -> tuple[float, float, float, float]:
    """
    Memberships (BN, N, P, BP) of x in the four rate or acceleration sets.

    Used for e' (m/s; RBN, RN, RP, RBP) and e'' (m/s^2; ABN, AN, AP, ABP). BN is 1 for
    x <= -L2 and falls to 0 at -L1; N rises from 0 at -L2 to 1 at -L1 and falls to 0 at +L1;
    P and BP mirror N and BN. The four sum to 1 everywhere.

    :param x: crisp input, in the units of L1 and L2.
    :param L1: inner breakpoint, 0 < L1 < L2.
    :param L2: outer breakpoint.
    """
    return _expand(_four_pair(x, L1, L2), 4)


def output_memberships(x: float, lo: float, hi: float, spread: float) -> tuple[float, float]:
    """
    Memberships (N, P) of the output value x on the universe [lo, hi].

    N is 1 at lo and falls linearly to 0 at lo + spread * (hi - lo), then stays 0; P is 0 up to
    hi - spread * (hi - lo) and rises linearly to 1 at hi. Outside [lo, hi] the sets are
    continued flat (the defuzzifier only integrates over [lo, hi]).
    """
    support = spread * (hi - lo)
    n = min(max((lo + support - x) / support, 0.0), 1.0)
    p = min(max((x - (hi - support)) / support, 0.0), 1.0)
    return n, p


def membership_breakpoints(params: FuzzyParams) -> dict[str, tuple[float, ...]]:
    """
    Every breakpoint of every membership function, per variable.

    The piecewise-linear membership functions are linear between consecutive breakpoints, so a
    sampled universe that contains them reproduces the functions exactly under linear
    interpolation (this is how the scikit-fuzzy reference is made exact).

    :param params: :class:`FuzzyParams`.
    :returns: dict mapping 'e' (m), 'de' (m/s), 'dde' (m/s^2), 'D1', 'D2' (dimensionless) to a
        sorted tuple of breakpoints; the outputs' tuples include the universe ends and centre.
    """
    p = params
    out = {
        'e': (-p.L, p.L),
        'de': (-p.L2_rate, -p.L1_rate, p.L1_rate, p.L2_rate),
        'dde': (-p.L2_accel, -p.L1_accel, p.L1_accel, p.L2_accel),
    }
    for name, (lo, hi) in (('D1', p.d1_range), ('D2', p.d2_range)):
        support = p.output_spread * (hi - lo)
        out[name] = tuple(sorted({lo, lo + support, 0.5 * (lo + hi), hi - support, hi}))
    return out


# --- defuzzification -----------------------------------------------------------------------

def output_centroid(lo: float, hi: float, spread: float) -> Callable[[float, float], float]:
    """
    Exact centroid of the aggregated output set, as a function of the two activations.

    Builds ``centroid(wN, wP)``: the centroid over [lo, hi] of the aggregate
    max(min(wN, N(x)), min(wP, P(x))), with N and P the output sets of
    :func:`output_memberships` and wN, wP in [0, 1] the aggregated (max) firing degrees of the
    rules that conclude N and P. Returns 0.0 if both are zero (no rule fired, which the
    partitions of unity exclude).

    The aggregate is piecewise linear, with kinks at the universe ends, the sets' feet and
    peaks, the clip points N(x) = wN and P(x) = wP, and the crossing of the two clipped
    curves. Rather than locating and sorting those kinks on every call, the integral is split
    with max(u, v) = u + v - min(u, v):

    * a ramp of support D = spread * (hi - lo) clipped at c is a rectangle [0, (1 - c) D] of
      height c plus a triangle [(1 - c) D, D] of height c, so its area is D c (1 - c/2) and its
      moment about its full end is D^2 (c - c^2 + c^3/3) / 2;
    * min(min(wN, N), min(wP, P)) = min(m, N, P) with m = min(wN, wP): the overlap triangle of
      N and P (base B = (2 spread - 1)(hi - lo), height B / 2D, empty for spread <= 1/2) clipped
      at m, a trapezoid of area m (B - m D) that is symmetric about the universe's midpoint
      and so removes area but no moment about it.

    This is the exact integral of the piecewise-linear aggregate, the same as integrating it
    between all its breakpoints; nothing is sampled.

    :param lo: lower end of the output universe.
    :param hi: upper end, > lo.
    :param spread: support of each output set as a fraction of hi - lo, in (0, 1].
    :returns: function (wN, wP) -> crisp output in [lo, hi].
    """
    lo, hi, mid, half, D, D_sq, B, t = centroid_constants(lo, hi, spread)

    # Closure over precomputed constants: no attribute or global lookups in the control loop.
    def centroid(wN, wP):
        return centroid_of(wN, wP, lo, hi, mid, half, D, D_sq, B, t)

    return centroid


def centroid_of(wN: float, wP: float, lo: float, hi: float, mid: float, half: float, D: float,
                D_sq: float, B: float, t: float) -> float:
    """
    Return the centroid of :func:`output_centroid` from its precomputed constants.

    ``mid``, ``half``: the universe's midpoint and half-width; ``D`` the sets' support,
    ``D_sq`` its square, ``B`` the overlap's base and ``t`` the overlap's height. Plain float
    arithmetic, so that the compiled closed loop (fmtej_sim.batch) runs this very function.
    """
    area_n = D * wN * (1.0 - 0.5 * wN)
    area_p = D * wP * (1.0 - 0.5 * wP)
    area = area_n + area_p
    if B > 0.0:
        m = wN if wN < wP else wP
        if m > t:
            m = t
        area -= m * (B - m * D)
    if area <= 0.0:
        return 0.0
    # Moments about the midpoint: each ramp's moment is known about its full end.
    moment = (half * (area_p - area_n)
              + 0.5 * D_sq * (wN * (1.0 - wN * (1.0 - wN / 3.0))
                              - wP * (1.0 - wP * (1.0 - wP / 3.0))))
    x = mid + moment / area
    # Rounding must not push the value outside the universe the gains are designed for.
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def centroid_constants(lo: float, hi: float, spread: float) -> tuple[float, ...]:
    """Return (lo, hi, mid, half, D, D_sq, B, t): the arguments of :func:`centroid_of`."""
    D = spread * (hi - lo)
    B = max(2.0 * D - (hi - lo), 0.0)
    return lo, hi, 0.5 * (lo + hi), 0.5 * (hi - lo), D, D * D, B, B / (2.0 * D)


def _neighbour_rules(table):
    """
    Rule table -> for each pair (i, j) of first non-zero sets, the 2 x 2 neighbouring rules.

    ``result[i][j]`` is (P?(i, j), P?(i, j+1), P?(i+1, j), P?(i+1, j+1)), True where the rule
    "row set i and column set j" concludes P (False: N). Precomputed from the table data so
    the fast path does no lookups by name.
    """
    is_p = [[label == 'P' for label in row] for row in table]
    return tuple(
        tuple((is_p[i][j], is_p[i][j + 1], is_p[i + 1][j], is_p[i + 1][j + 1])
              for j in range(len(table[0]) - 1))
        for i in range(len(table) - 1))


def _check_tables():
    # The tables are data; make a malformed edit fail at import, not in a control loop.
    for table, n_rows, n_cols in ((D1_RULES, len(RATE_TERMS), len(ACCEL_TERMS)),
                                  (D2_RULES, len(ERROR_TERMS), len(RATE_TERMS))):
        if len(table) != n_rows or any(len(row) != n_cols for row in table):
            raise FuzzyConfigError(f'rule table must be {n_rows} x {n_cols}')
        if any(label not in OUTPUT_TERMS for row in table for label in row):
            raise FuzzyConfigError(f'rule outputs must be one of {OUTPUT_TERMS}')


_check_tables()


# --- the fast path -------------------------------------------------------------------------

def _fire(pattern, x0, x1, y0, y1):
    """
    Return the aggregated (N, P) activations of the 2 x 2 rules between two inputs' non-zero sets.

    ``pattern`` holds, for the rule pairs (x0, y0), (x0, y1), (x1, y0), (x1, y1), True where
    the rule's output is P. A firing degree is an AND (min); the activations of one output term
    are aggregated by max.
    """
    wn = wp = 0.0
    for is_p, w in zip(pattern, (x0 if x0 < y0 else y0, x0 if x0 < y1 else y1,
                                 x1 if x1 < y0 else y0, x1 if x1 < y1 else y1)):
        if is_p:
            if w > wp:
                wp = w
        elif w > wn:
            wn = w
    return wn, wp


class FuzzyGainTuner:
    """
    Fast evaluation of the fuzzy gain modifiers D1, D2 of eq. (13) (Tables 2-3).

    Pure Python floats and ``min``/``max``, a few microseconds a call in CPython, for use in
    every control step. Same definition as ``fuzzy_reference.SkfuzzyReference`` (the
    scikit-fuzzy ControlSystem), which it matches to rounding error.

    :param params: :class:`FuzzyParams`; the defaults are the paper's rig values (reading 'b').
    """

    def __init__(self, params: FuzzyParams | None = None) -> None:
        if params is None:
            params = FuzzyParams()
        if not isinstance(params, FuzzyParams):
            raise TypeError(f'params must be a FuzzyParams, got {type(params).__name__}')
        self.params = p = params
        self._breakpoints = (p.L, p.L1_rate, p.L2_rate, p.L1_accel, p.L2_accel)
        self._d1_rules = _neighbour_rules(D1_RULES)
        self._d2_rules = _neighbour_rules(D2_RULES)
        self._d1 = output_centroid(p.d1_range[0], p.d1_range[1], p.output_spread)
        self._d2 = output_centroid(p.d2_range[0], p.d2_range[1], p.output_spread)

    def evaluate(self, e: float, de: float, dde: float) -> tuple[float, float]:
        """
        Gain modifiers (D1, D2) for one control step.

        :param e: task-space error x_d - x (m).
        :param de: its rate e' (m/s).
        :param dde: its acceleration e'' (m/s^2).
        :returns: (D1, D2): D1 in d1_range scales the integral gain, kI~ = (0.5 + D1) kI;
            D2 in d2_range scales the derivative gain, kD~ = (1 + D2) kD (eq. 13).
        :raises ValueError: if an input is NaN (infinite inputs are fine: the sets are flat
            beyond their breakpoints).
        """
        if e != e or de != de or dde != dde:
            raise ValueError(f'fuzzy tuner inputs must not be NaN, got e={e!r}, de={de!r}, '
                             f'dde={dde!r}; check the error estimate (filter, differentiator)')
        L, L1r, L2r, L1a, L2a = self._breakpoints
        _, en, ep = _error_pair(e, L)
        kr, r0, r1 = _four_pair(de, L1r, L2r)
        ka, a0, a1 = _four_pair(dde, L1a, L2a)

        # Only the 2 x 2 rules between the (at most two) non-zero sets of each input can fire.
        d1 = self._d1(*_fire(self._d1_rules[kr][ka], r0, r1, a0, a1))
        return d1, self._d2(*_fire(self._d2_rules[0][kr], en, ep, r0, r1))

    def evaluate_with_memberships(self, e: float, de: float, dde: float) -> dict[str, Any]:
        """
        Slow, explicit evaluation for debugging and plots: all 24 rules, every membership.

        Fires every rule of Tables 2 and 3 (not only the neighbouring ones the fast path
        visits), so it also serves as an independent check of :meth:`evaluate`.

        :returns: dict with 'e', 'de', 'dde' (term -> membership), 'D1', 'D2' (term ->
            aggregated activation) and 'outputs' (D1, D2).
        """
        if e != e or de != de or dde != dde:
            raise ValueError(f'fuzzy tuner inputs must not be NaN, got e={e!r}, de={de!r}, '
                             f'dde={dde!r}')
        p = self.params
        mu_e = dict(zip(ERROR_TERMS, error_memberships(e, p.L)))
        mu_de = dict(zip(RATE_TERMS, four_set_memberships(de, p.L1_rate, p.L2_rate)))
        mu_dde = dict(zip(ACCEL_TERMS, four_set_memberships(dde, p.L1_accel, p.L2_accel)))
        result: dict[str, Any] = {'e': mu_e, 'de': mu_de, 'dde': mu_dde}
        for name, table, rows, cols in (('D1', D1_RULES, mu_de, mu_dde),
                                        ('D2', D2_RULES, mu_e, mu_de)):
            activation = dict.fromkeys(OUTPUT_TERMS, 0.0)
            for row_term, row in zip(rows, table):
                for col_term, label in zip(cols, row):
                    fire = min(rows[row_term], cols[col_term])
                    activation[label] = max(activation[label], fire)
            result[name] = activation
        result['outputs'] = (self._d1(result['D1']['N'], result['D1']['P']),
                             self._d2(result['D2']['N'], result['D2']['P']))
        return result
