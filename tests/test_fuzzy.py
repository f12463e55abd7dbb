"""Fuzzy gain tuner (eq. 13, Tables 2-3): the fast path against scikit-fuzzy, and the rules."""

import math

from hypothesis import given, settings, strategies as st
import pytest

from fmtej_controller.fuzzy import (
    breakpoints_for_reading, four_set_memberships, FuzzyConfigError, FuzzyGainTuner,
    FuzzyParams)
from fmtej_controller.laws import DEFAULT_FUZZY_READING, LawConfig

# The rule tests below pick inputs against reading 'a''s breakpoints (L1 0.01 m/s and
# 0.005 m/s^2, L2 0.1 and 0.2), on which they were written; FuzzyParams() is reading 'b'.
DEFAULT = FuzzyParams(**breakpoints_for_reading('a'))
WIDE = FuzzyParams(output_spread=1.0)


def _values_for(breakpoints):
    """Inputs across and well beyond a universe: breakpoints, their neighbourhoods, 0, +-inf."""
    points = tuple(breakpoints) + tuple(-b for b in breakpoints)
    outer = max(abs(b) for b in breakpoints)
    return st.one_of(
        st.just(0.0),
        st.sampled_from(points),
        st.builds(lambda b, d: b + d, st.sampled_from(points),
                  st.floats(-1e-6 * outer, 1e-6 * outer)),
        st.floats(-3.0 * outer, 3.0 * outer),
        st.floats(-1e6, 1e6),
        st.sampled_from((math.inf, -math.inf)),
    )


E = _values_for((DEFAULT.L,))
DE = _values_for((DEFAULT.L1_rate, DEFAULT.L2_rate))
DDE = _values_for((DEFAULT.L1_accel, DEFAULT.L2_accel))


@pytest.fixture(scope='module')
def reference():
    skfuzzy_ref = pytest.importorskip('fmtej_controller.fuzzy_reference')
    # For output_spread <= 1/2 the N and P sets never overlap, so scikit-fuzzy's own clip
    # points make its polyline exact whatever the sampling (see fuzzy_reference): a coarser
    # universe gives the same result to rounding at a fraction of the time per call.
    return skfuzzy_ref.SkfuzzyReference(DEFAULT, output_points=2001)


@pytest.fixture(scope='module')
def reference_wide():
    skfuzzy_ref = pytest.importorskip('fmtej_controller.fuzzy_reference')
    # Overlapping sets: the one kink scikit-fuzzy does not sample costs at most
    # w h^2 / (3 D^2) ~ 1e-9 with the default 20001 points.
    return skfuzzy_ref.SkfuzzyReference(WIDE)


@settings(max_examples=300, deadline=None)
@given(e=E, de=DE, dde=DDE)
def test_fast_path_matches_skfuzzy(reference, e, de, dde):
    fast = FuzzyGainTuner(DEFAULT).evaluate(e, de, dde)
    ref = reference.evaluate(e, de, dde)
    assert fast == pytest.approx(ref, abs=1e-6, rel=0.0)


@settings(max_examples=80, deadline=None)
@given(e=E, de=DE, dde=DDE)
def test_fast_path_matches_skfuzzy_full_ramps(reference_wide, e, de, dde):
    fast = FuzzyGainTuner(WIDE).evaluate(e, de, dde)
    ref = reference_wide.evaluate(e, de, dde)
    assert fast == pytest.approx(ref, abs=1e-6, rel=0.0)


@pytest.mark.parametrize('params', [DEFAULT, WIDE], ids=['spread0.5', 'spread1.0'])
@settings(max_examples=500, deadline=None)
@given(e=E, de=DE, dde=DDE)
def test_sparse_rule_walk_equals_all_24_rules(params, e, de, dde):
    # The fast path visits only the 2 x 2 rules between neighbouring non-zero sets; the
    # debugging path fires all 24 rules of Tables 2-3. Both feed the same defuzzifier.
    tuner = FuzzyGainTuner(params)
    assert tuner.evaluate(e, de, dde) == tuner.evaluate_with_memberships(e, de, dde)['outputs']


@pytest.mark.parametrize('params', [DEFAULT, WIDE], ids=['spread0.5', 'spread1.0'])
@settings(max_examples=500, deadline=None)
@given(e=E, de=DE, dde=DDE)
def test_outputs_stay_in_their_universes(params, e, de, dde):
    d1, d2 = FuzzyGainTuner(params).evaluate(e, de, dde)
    assert params.d1_range[0] <= d1 <= params.d1_range[1]
    assert params.d2_range[0] <= d2 <= params.d2_range[1]


# --- the rules, with values computed by hand ------------------------------------------------

def _clipped_n_centroid(lo, hi, c, spread=0.5):
    """Centroid of the N set (1 at lo, 0 at lo + spread w) clipped at c, by elementary shapes.

    Rectangle [lo, lo + (1 - c) D] of height c, then a right triangle of height c and base c D.
    """
    D = spread * (hi - lo)
    rect_area, rect_x = c * (1.0 - c) * D, lo + 0.5 * (1.0 - c) * D
    tri_area, tri_x = 0.5 * c * c * D, lo + (1.0 - c) * D + c * D / 3.0
    return (rect_area * rect_x + tri_area * tri_x) / (rect_area + tri_area)


def _clipped_p_centroid(lo, hi, c, spread=0.5):
    # P is N mirrored about the universe's midpoint.
    return lo + hi - _clipped_n_centroid(lo, hi, c, spread)


def test_integrator_opens_when_rate_and_acceleration_vanish():
    # e' = e'' = 0: RN = RP = AN = AP = 1/2, so only P rules fire, at 1/2 (Table 2).
    lo, hi = DEFAULT.d1_range
    d1, _ = FuzzyGainTuner(DEFAULT).evaluate(0.0, 0.0, 0.0)
    assert d1 > 0.0
    assert d1 == pytest.approx(_clipped_p_centroid(lo, hi, 0.5), abs=1e-15)
    assert d1 == pytest.approx(11.0 / 36.0, abs=1e-15)   # on (-0.5, 0.5)


@pytest.mark.parametrize('de, dde', [(0.002, -0.001), (-0.009, 0.004), (0.0099, 0.0049)])
def test_integrator_opens_for_small_rate_and_acceleration(de, dde):
    # Well inside L1 for both: memberships only in RN/RP and AN/AP, so D1 is P-only.
    p = DEFAULT
    lo, hi = p.d1_range
    _, rn, rp, _ = four_set_memberships(de, p.L1_rate, p.L2_rate)
    _, an, ap, _ = four_set_memberships(dde, p.L1_accel, p.L2_accel)
    c = min(max(rn, rp), max(an, ap))
    d1, _ = FuzzyGainTuner(DEFAULT).evaluate(0.0, de, dde)
    assert d1 > 0.0
    assert d1 == pytest.approx(_clipped_p_centroid(lo, hi, c), abs=1e-12)


@pytest.mark.parametrize('de', [0.1, -0.1, 0.5, -3.0, math.inf])
@pytest.mark.parametrize('dde', [0.2, -0.2, 0.005, -0.005, 10.0])
def test_large_rate_closes_integrator_to_lone_n_triangle(de, dde):
    # |e'| >= L2 and e'' where one acceleration set is full: only "RB* -> N" fires, at 1, so D1
    # is the centroid of the whole N triangle on [lo, lo + w/2] with its peak at lo: lo + w/6.
    lo, hi = DEFAULT.d1_range
    d1, _ = FuzzyGainTuner(DEFAULT).evaluate(0.0, de, dde)
    assert d1 == pytest.approx(lo + (hi - lo) / 6.0, abs=1e-15)


def test_lone_n_rule_with_full_ramps():
    # output_spread = 1: N is the full ramp from lo to hi, whose centroid is lo + w/3.
    lo, hi = WIDE.d1_range
    d1, _ = FuzzyGainTuner(WIDE).evaluate(0.0, 0.5, 0.5)
    assert d1 == pytest.approx(lo + (hi - lo) / 3.0, abs=1e-15)


@pytest.mark.parametrize('de', [0.1, -0.25])
@pytest.mark.parametrize('dde', [0.0, 0.05, -0.1, 0.003])
def test_large_rate_closes_integrator_for_any_acceleration(de, dde):
    # Between acceleration sets the N clip is the larger of the two memberships (>= 1/2).
    p = DEFAULT
    lo, hi = p.d1_range
    c = max(four_set_memberships(dde, p.L1_accel, p.L2_accel))
    d1, _ = FuzzyGainTuner(DEFAULT).evaluate(0.0, de, dde)
    assert d1 < 0.0
    assert d1 == pytest.approx(_clipped_n_centroid(lo, hi, c), abs=1e-12)


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_damping_raised_when_error_grows(sign):
    # e and e' large with the same sign: only "EP & RBP -> P" (or EN & RBN) fires, at 1.
    lo, hi = DEFAULT.d2_range
    _, d2 = FuzzyGainTuner(DEFAULT).evaluate(sign * 0.01, sign * 0.5, 0.0)
    assert d2 > 0.0
    assert d2 == pytest.approx(hi - (hi - lo) / 6.0, abs=1e-15)   # 0.4 on (-0.6, 0.6)


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_damping_lowered_when_error_shrinks(sign):
    lo, hi = DEFAULT.d2_range
    _, d2 = FuzzyGainTuner(DEFAULT).evaluate(sign * 0.01, -sign * 0.5, 0.0)
    assert d2 < 0.0
    assert d2 == pytest.approx(lo + (hi - lo) / 6.0, abs=1e-15)


@pytest.mark.parametrize('e, de', [(0.0005, 0.02), (0.002, 0.005), (-0.0003, -0.05)])
def test_damping_sign_follows_the_sign_agreement(e, de):
    # Same sign: P rules dominate; flip e' and N rules dominate by the same amount.
    tuner = FuzzyGainTuner(DEFAULT)
    assert tuner.evaluate(e, de, 0.0)[1] > 0.0
    assert tuner.evaluate(e, -de, 0.0)[1] < 0.0
    assert tuner.evaluate(e, -de, 0.0)[1] == -tuner.evaluate(e, de, 0.0)[1]


@pytest.mark.parametrize('params', [DEFAULT, WIDE], ids=['spread0.5', 'spread1.0'])
@settings(max_examples=500, deadline=None)
@given(e=E, de=DE, dde=DDE)
def test_symmetries(params, e, de, dde):
    tuner = FuzzyGainTuner(params)
    d1, d2 = tuner.evaluate(e, de, dde)
    # Table 3 is unchanged by flipping both e and e' (EN <-> EP, RBN <-> RBP, RN <-> RP).
    assert tuner.evaluate(-e, -de, dde)[1] == d2
    # Table 2 is unchanged by flipping e' or e'' (rows and columns are palindromes).
    for s_de, s_dde in ((-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)):
        assert tuner.evaluate(e, s_de * de, s_dde * dde)[0] == d1
    # D1 does not depend on e, nor D2 on e''.
    assert tuner.evaluate(0.0, de, dde)[0] == d1
    assert tuner.evaluate(e, de, 0.0)[1] == d2


def test_error_at_zero_rate_gives_no_damping_change():
    # e' = 0: RN = RP = 1/2 and EN + EP = 1, so P and N fire equally for any e.
    tuner = FuzzyGainTuner(DEFAULT)
    for e in (-1.0, -0.0005, 0.0, 0.0007, 2.0):
        assert tuner.evaluate(e, 0.0, 0.0)[1] == pytest.approx(0.0, abs=1e-15)


def test_memberships_form_partitions_of_unity():
    tuner = FuzzyGainTuner(DEFAULT)
    for x in (-1.0, -0.2, -0.05, -0.01, -0.003, 0.0, 0.004, 0.01, 0.07, 0.1, 5.0):
        m = tuner.evaluate_with_memberships(x * 0.01, x, x)
        for var in ('e', 'de', 'dde'):
            assert sum(m[var].values()) == pytest.approx(1.0, abs=1e-15)
            assert all(0.0 <= v <= 1.0 for v in m[var].values())


def test_nan_input_is_rejected():
    with pytest.raises(ValueError, match='NaN'):
        FuzzyGainTuner(DEFAULT).evaluate(0.0, math.nan, 0.0)


# --- parameters ------------------------------------------------------------------------------

@pytest.mark.parametrize('kwargs', [
    {'L': 0.0}, {'L': -0.001},
    {'L1_rate': 0.1, 'L2_rate': 0.1}, {'L1_rate': 0.2, 'L2_rate': 0.1}, {'L1_rate': 0.0},
    {'L1_accel': 0.3}, {'L1_accel': -0.005},
    {'L': math.nan}, {'L2_rate': math.nan}, {'L1_accel': math.nan}, {'output_spread': math.nan},
    {'L2_accel': math.inf},
    {'d1_range': (0.5, -0.5)}, {'d1_range': (0.1, 0.1)}, {'d1_range': (-0.6, 0.5)},
    {'d2_range': (-1.0, 0.6)}, {'d2_range': (math.nan, 0.6)}, {'d2_range': (0.0,)},
    {'d2_range': 'wide'},
    {'output_spread': 0.0}, {'output_spread': 1.5}, {'output_spread': -0.5},
    {'L': 'small'},
])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(FuzzyConfigError):
        FuzzyParams(**kwargs)


@given(low=st.floats(1e-6, 10.0), high=st.floats(1e-6, 10.0),
       kind=st.sampled_from(('rate', 'accel')))
def test_breakpoints_must_be_ordered(low, high, kind):
    kwargs = {f'L1_{kind}': low, f'L2_{kind}': high}
    if low < high:
        assert getattr(FuzzyParams(**kwargs), f'L2_{kind}') == high
    else:
        with pytest.raises(FuzzyConfigError, match=f'L1_{kind} < L2_{kind}'):
            FuzzyParams(**kwargs)


def test_ranges_from_lists_are_normalised():
    params = FuzzyParams(d1_range=[-0.4, 0.4], d2_range=[-0.5, 0.5])
    assert params.d1_range == (-0.4, 0.4)
    hash(params)


def test_paper_readings():
    # One default everywhere: the laws', the tuner's and this function's are reading 'b'.
    assert FuzzyParams(**breakpoints_for_reading()) == FuzzyParams() \
        == FuzzyParams(**DEFAULT_FUZZY_READING) == LawConfig().fuzzy
    a = breakpoints_for_reading('a')
    assert (a['L1_rate'], a['L2_rate'], a['L1_accel'], a['L2_accel']) == (0.01, 0.1, 0.005, 0.2)
    b = breakpoints_for_reading('b')
    assert (b['L1_rate'], b['L2_rate'], b['L1_accel'], b['L2_accel']) == (0.005, 0.01, 0.1, 0.2)
    FuzzyParams(**b)
    with pytest.raises(FuzzyConfigError, match='reading'):
        breakpoints_for_reading('c')


def test_reading_b_against_skfuzzy():
    skfuzzy_ref = pytest.importorskip('fmtej_controller.fuzzy_reference')
    params = FuzzyParams(**breakpoints_for_reading('b'))
    ref = skfuzzy_ref.SkfuzzyReference(params, output_points=2001)
    tuner = FuzzyGainTuner(params)
    for x in ((0.0, 0.0, 0.0), (0.0004, 0.007, 0.15), (-0.002, -0.006, -0.12),
              (0.0001, 0.02, 0.05)):
        assert tuner.evaluate(*x) == pytest.approx(ref.evaluate(*x), abs=1e-9, rel=0.0)
