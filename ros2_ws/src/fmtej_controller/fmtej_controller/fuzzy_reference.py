"""
scikit-fuzzy reference of the fuzzy gain tuner (eq. 13, Tables 2-3), for tests and benchmarks.

Built with ``skfuzzy.control`` from the definition objects of :mod:`fmtej_controller.fuzzy`
(parameters, membership functions, rule tables), so that the fast path is checked against an
independent Mamdani implementation of the *same* system. It takes tens of milliseconds a call
(networkx re-derives the rule order on every compute(), and the centroid is a Python loop over
the dense output universe): never use it in a control loop.

What makes the agreement exact rather than lucky (scikit-fuzzy 0.5.0, ``control/controlsystem.py``
and ``defuzzify/defuzz.py``):

* Fuzzification is ``np.interp`` over the sampled universe, 0 outside it. Each input universe
  therefore consists of the membership breakpoints themselves plus one point beyond each
  outermost breakpoint: the sampled functions are then the exact piecewise-linear functions,
  and inputs are clipped to the universe first (the sets are flat beyond their breakpoints, so
  clipping does not change any membership, and nothing falls off the edge to 0).
* Rules: AND is ``np.fmin``, the rule clips its consequent by its firing degree (weight 1),
  accumulation is ``np.fmax`` - Mamdani min/max, as in the fast path.
* Defuzzification: scikit-fuzzy adds to the output universe the points where each set crosses
  its clip level, evaluates min(clip, set) by ``np.interp`` and takes the centroid of the
  resulting polyline exactly (trapezoids). The output universe is dense (20001 points by
  default) and contains every set breakpoint and the midpoint, so the only kink it can miss is
  where one clipped set crosses the other's clip level, which exists only for
  output_spread > 1/2. There the polyline cuts the corner inside one grid cell of width h: the
  slope changes by 1/D (D = output_spread * w) so the missed area is at most h^2 / (8 D), and
  since some rule always fires with degree >= 1/2 the total area is at least D * 3/8, so the
  centroid moves by at most w h^2 / (3 D^2): below 1e-9 w for output_spread = 1 and 20001
  points. For output_spread <= 1/2 the two sets never overlap and the result is exact to rounding.
"""

import warnings

from fmtej_controller import fuzzy
import numpy as np
import skfuzzy.control as ctrl


def _input_universe(breakpoints):
    """Return the breakpoints plus one point beyond each end and 0, as a sorted float array."""
    outer = max(abs(b) for b in breakpoints)
    return np.array(sorted({-2.0 * outer, 0.0, 2.0 * outer, *breakpoints}), dtype=float)


def _output_universe(breakpoints, points):
    """``points`` evenly spaced samples of [lo, hi] merged with the exact set breakpoints."""
    lo, hi = breakpoints[0], breakpoints[-1]
    return np.union1d(np.linspace(lo, hi, points), np.asarray(breakpoints, dtype=float))


class SkfuzzyReference:
    """
    The fuzzy tuner as a scikit-fuzzy ``ControlSystemSimulation`` (slow, for checks only).

    :param params: :class:`~fmtej_controller.fuzzy.FuzzyParams`; defaults as in the fast path.
    :param output_points: evenly spaced samples of each output universe (the exact set
        breakpoints are added). For output_spread <= 1/2 any number gives the exact centroid
        (to rounding); above it the error is at most w h^2 / (3 D^2) with h = w /
        (output_points - 1), about 1e-9 for the default and output_spread = 1.
    """

    def __init__(self, params: fuzzy.FuzzyParams | None = None,
                 output_points: int = 20001) -> None:
        self.params = fuzzy.FuzzyParams() if params is None else params
        p = self.params
        bp = fuzzy.membership_breakpoints(p)

        e = ctrl.Antecedent(_input_universe(bp['e']), 'e')
        de = ctrl.Antecedent(_input_universe(bp['de']), 'de')
        dde = ctrl.Antecedent(_input_universe(bp['dde']), 'dde')
        self._antecedents = (e, de, dde)
        # Sample the fast path's own membership functions: one definition for both.
        mu = np.array([fuzzy.error_memberships(x, p.L) for x in e.universe])
        for k, term in enumerate(fuzzy.ERROR_TERMS):
            e[term] = mu[:, k]
        for var, terms, L1, L2 in ((de, fuzzy.RATE_TERMS, p.L1_rate, p.L2_rate),
                                   (dde, fuzzy.ACCEL_TERMS, p.L1_accel, p.L2_accel)):
            mu = np.array([fuzzy.four_set_memberships(x, L1, L2) for x in var.universe])
            for k, term in enumerate(terms):
                var[term] = mu[:, k]

        outputs = {}
        for name, (lo, hi) in (('D1', p.d1_range), ('D2', p.d2_range)):
            var = ctrl.Consequent(_output_universe(bp[name], output_points), name,
                                  defuzzify_method='centroid')
            mu = np.array([fuzzy.output_memberships(x, lo, hi, p.output_spread)
                           for x in var.universe])
            for k, term in enumerate(fuzzy.OUTPUT_TERMS):
                var[term] = mu[:, k]
            outputs[name] = var

        rules = []
        for table, rows, row_terms, cols, col_terms, out in (
                (fuzzy.D1_RULES, de, fuzzy.RATE_TERMS, dde, fuzzy.ACCEL_TERMS, outputs['D1']),
                (fuzzy.D2_RULES, e, fuzzy.ERROR_TERMS, de, fuzzy.RATE_TERMS, outputs['D2'])):
            for row_term, row in zip(row_terms, table):
                for col_term, label in zip(col_terms, row):
                    rules.append(ctrl.Rule(rows[row_term] & cols[col_term], out[label],
                                           label=f'{out.label}:{row_term}&{col_term}'))
        self.rules = tuple(rules)
        self.system = ctrl.ControlSystem(rules)
        # Default settings (cache=True: a repeated input is looked up, a new one is computed;
        # cache=False would also rebuild the rule order with networkx after every call).
        self.simulation = ctrl.ControlSystemSimulation(self.system)

    def evaluate(self, e: float, de: float, dde: float) -> tuple[float, float]:
        """
        (D1, D2) for the error e (m), rate de (m/s) and acceleration dde (m/s^2).

        Inputs are clipped to the antecedent universes; the sets are flat there, so this is the
        same function as the fast path's on the whole real line.
        """
        sim = self.simulation
        for var, value in zip(self._antecedents, (e, de, dde)):
            lo, hi = var.universe[0], var.universe[-1]
            sim.input[var.label] = float(min(max(value, lo), hi))
        with warnings.catch_warnings():
            # scikit-fuzzy 0.5.0 calls np.maximum(a, b, out) positionally, which numpy 2.4
            # deprecates; the result is unaffected.
            warnings.filterwarnings('ignore', message='Passing more than 2 positional',
                                    category=DeprecationWarning)
            sim.compute()
        # scikit-fuzzy drops an output whose aggregate is empty; the fast path returns 0 then.
        return float(sim.output.get('D1', 0.0)), float(sim.output.get('D2', 0.0))
