"""The dynamics derived by sympy (fmtej_controller.derive_dynamics) and their modules."""

import functools
import math
import traceback

from fmtej_controller import arm as arm_mod
from fmtej_controller import derive_dynamics
from fmtej_controller.arm import (mass_matrix, PlanarArm, rk4_lists, task_terms_lists,
                                  uniform_arm)
import numpy as np
import pytest


def _closed_form_h(arm, q):
    """H = T^T M T with M_ab = K_ab cos(theta_a - theta_b), the absolute-coordinate form."""
    n = arm.n
    theta = np.cumsum(q)
    K = np.asarray(arm._K)
    M = K * np.cos(theta[:, None] - theta[None, :])
    T = np.tril(np.ones((n, n)))
    return T.T @ M @ T


@pytest.mark.parametrize('arm', [
    uniform_arm((0.3, 0.25), (0.2, 0.1)),
    uniform_arm((0.4, 0.3, 0.25), (0.3, 0.2, 0.1), active=(0, 2), task=('x', 'y')),
    uniform_arm((0.4, 0.3), (0.3, 0.2), gravity=9.81),
    PlanarArm(lengths=(0.5,), com=(0.2,), masses=(1.0,), inertias=(0.01,)),
])
def test_the_derived_mass_matrix_is_the_closed_form_one(arm):
    rng = np.random.default_rng(3)
    for q in rng.uniform(-math.pi, math.pi, (20, arm.n)):
        np.testing.assert_allclose(mass_matrix(arm, q), _closed_form_h(arm, q), rtol=1e-13,
                                   atol=1e-15)


def test_the_committed_modules_are_what_the_derivation_gives(tmp_path, monkeypatch):
    # Each module derived once (sympy: about 20 s for the six), its text then reused by the
    # three runs of main below, which check its modes, not the derivation again.
    monkeypatch.setattr(derive_dynamics, 'emit_source',
                        functools.cache(derive_dynamics.emit_source))
    assert derive_dynamics.main(['--check']) == 0
    # Written elsewhere (--out), the same files; a changed one fails the check by name.
    assert derive_dynamics.main(['--out', str(tmp_path)]) == 0
    for n in derive_dynamics.COMMITTED:
        for gravity in (False, True):
            path = derive_dynamics.committed_path(n, gravity)
            assert (tmp_path / path.name).read_text() == path.read_text()
    (tmp_path / 'planar_n2.py').write_text('# edited by hand\n')
    assert derive_dynamics.main(['--check', '--out', str(tmp_path)]) == 1


def test_a_chain_beyond_the_committed_ones_is_derived_into_the_cache(tmp_path, monkeypatch):
    # Two links derived afresh into an empty cache, as a five-link arm would be: the same
    # numbers as the committed module, from a file in the cache.
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    monkeypatch.setattr(derive_dynamics, 'COMMITTED', ())
    derive_dynamics.module_path.cache_clear()
    monkeypatch.setattr(arm_mod, '_MODULES', {})
    try:
        arm = uniform_arm((0.3, 0.25), (0.2, 0.1))
        assert arm._code_float.module.__file__.startswith(str(tmp_path))
        x = [0.3, 0.7, 0.1, -0.2]
        fresh = rk4_lists(arm, x, [0.01, 0.0], [0.001, 0.002], 0.001)
    finally:
        derive_dynamics.module_path.cache_clear()
    monkeypatch.undo()
    committed = uniform_arm((0.3, 0.25), (0.2, 0.1))
    assert committed._code_float.module.__file__ == str(derive_dynamics.committed_path(2))
    assert fresh == rk4_lists(committed, x, [0.01, 0.0], [0.001, 0.002], 0.001)


def test_a_traceback_through_the_derived_code_shows_its_source_line():
    # A link with no inertia about its joint makes the passive block of H singular: eq. (5)
    # divides by zero inside the derived task terms.
    arm = PlanarArm(lengths=(0.3, 0.2), com=(0.15, 0.0), masses=(0.2, 0.1), inertias=(0.01, 0.0))
    with pytest.raises(ZeroDivisionError) as info:
        task_terms_lists(arm, [0.1, 0.2])
    frame = traceback.extract_tb(info.tb)[-1]
    assert frame.filename == str(derive_dynamics.committed_path(2))
    assert frame.name == 'task_terms_0_y'
    assert '1.0 /' in frame.line
