"""
Planar serial-chain kinematics and rigid-body dynamics for n revolute links.

The arm moves in the x-y plane; joint i turns link i relative to link i-1 and the absolute angle
of link k is ``theta_k = q_1 + ... + q_k``. The mass matrix H(q), the velocity and gravity
terms C(q, q'), the end-effector position and its Jacobian are derived with sympy by Lagrange's
method from the links' geometry (:mod:`fmtej_controller.derive_dynamics`) and written as
straight-line Python, one module per number of links, with the arm's numbers as arguments
(``constants(p)``, computed once per arm): the per-step cost is a few float operations per
joint pair. ``_K`` and ``_G`` below are the same model in closed form (absolute coordinates:
``T = 1/2 sum_ab K_ab cos(theta_a - theta_b) theta'_a theta'_b``, ``K_ab = sum_{k >= max(a,
b)} m_k r_ka r_kb + delta_ab I_a``); the energy functions use them, and the tests hold the
derived code against them.

Array conventions of the hot-path functions (names ending in ``_lists``): joint vectors are
sequences of per-joint values, each a Python float (one arm) or a numpy array of shape (B,)
(B arms at once, structure-of-arrays); the code derived for the chain
(:mod:`fmtej_controller.derive_dynamics`) uses only arithmetic operators and ``cos``/``sin``,
so it serves both.
The public functions take numpy arrays with the joint axis last and
any leading batch axes, ``q`` of shape (..., n), and return (..., n, n), (..., m, n) etc.

Units: lengths m, masses kg, inertias kg m^2 about the link's centre of mass, angles rad,
torques N m. The paper's plant is eq. (1)-(2).
"""

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
import importlib
import importlib.util
import math
import types
from typing import Any, TypeAlias

from fmtej_controller import derive_dynamics
import numpy as np
import numpy.typing as npt

TASK_COORDINATES = ('x', 'y')

JointValue: TypeAlias = float | np.ndarray
"""One joint's entry in the hot-path (``_lists``) functions: a float (one arm) or an array of
shape (B,) (B arms at once)."""


class ArmConfigError(ValueError):
    """An arm description that cannot describe a physical planar chain."""


@dataclass(frozen=True)
class PlanarArm:
    """
    A planar chain of n rigid links joined by revolute joints, some of them unactuated.

    :param lengths: link lengths l_i (m), joint i to joint i+1 (or the end-effector).
    :param com: distance lc_i from joint i to the centre of mass of link i (m).
    :param masses: link masses m_i (kg).
    :param inertias: link inertias I_i about their centre of mass (kg m^2); for the driven
        link this includes the reflected rotor inertia of the drive.
    :param active: indices (0-based) of the actuated joints, in the order of the torque vector.
    :param task: controlled end-effector coordinates, a subset of ('x', 'y') in that order.
    :param gravity: gravitational acceleration along -y of the arm's plane (m/s^2); 0 for an
        arm moving in a horizontal plane (the paper states no gravity term for its rig).

    Derived: ``n`` (joints), ``passive`` (the joints not in ``active``) and ``task_rows`` (the
    index of each task coordinate in ``('x', 'y')``, the rows of the kinematics it uses).
    """

    lengths: tuple
    com: tuple
    masses: tuple
    inertias: tuple
    active: tuple = (0,)
    task: tuple = ('y',)
    gravity: float = 0.0
    n: int = field(init=False, repr=False)
    passive: tuple = field(init=False, repr=False)
    _K: tuple = field(init=False, repr=False, compare=False)
    _G: tuple = field(init=False, repr=False, compare=False)
    task_rows: tuple = field(init=False, repr=False, compare=False)
    _code_float: Any = field(init=False, repr=False, compare=False)
    _code_array: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for name in ('lengths', 'com', 'masses', 'inertias', 'active', 'task'):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        n = len(self.lengths)
        if n < 1:
            raise ArmConfigError('an arm needs at least one link: give lengths=(l1, ...)')
        for name in ('com', 'masses', 'inertias'):
            if len(getattr(self, name)) != n:
                raise ArmConfigError(
                    f'{name} has {len(getattr(self, name))} entries but the arm has {n} links')
        values = self.lengths + self.com + self.masses + self.inertias + (self.gravity,)
        if not all(math.isfinite(v) for v in values):
            raise ArmConfigError('arm parameters must be finite numbers')
        if min(self.lengths) <= 0.0 or min(self.masses) <= 0.0:
            raise ArmConfigError('link lengths and masses must be positive')
        if min(self.inertias) < 0.0 or min(self.com) < 0.0:
            raise ArmConfigError('link inertias and centre-of-mass distances must be >= 0')
        if sorted(set(self.active)) != list(self.active) or not self.active:
            raise ArmConfigError('active must list distinct joint indices in increasing order')
        if self.active[0] < 0 or self.active[-1] >= n:
            raise ArmConfigError(f'active joint indices must lie in 0..{n - 1}')
        bad = [c for c in self.task if c not in TASK_COORDINATES]
        if bad or len(set(self.task)) != len(self.task) or not self.task:
            raise ArmConfigError(f'task must be distinct coordinates from {TASK_COORDINATES}')
        object.__setattr__(self, 'n', n)
        object.__setattr__(self, 'passive', tuple(i for i in range(n) if i not in self.active))
        object.__setattr__(self, 'task_rows', tuple(TASK_COORDINATES.index(c) for c in self.task))

        def r(k, a):
            # Lever of link a's rotation on the centre of mass of link k.
            if a < k:
                return self.lengths[a]
            return self.com[k] if a == k else 0.0

        K = tuple(tuple(sum(self.masses[k] * r(k, a) * r(k, b) for k in range(max(a, b), n))
                        + (self.inertias[a] if a == b else 0.0) for b in range(n))
                  for a in range(n))
        G = tuple(sum(self.masses[k] * r(k, a) for k in range(a, n)) for a in range(n))
        object.__setattr__(self, '_K', K)
        object.__setattr__(self, '_G', G)
        object.__setattr__(self, '_code_float', _Compiled(self, numpy_trig=False))
        object.__setattr__(self, '_code_array', _Compiled(self, numpy_trig=True))

    @property
    def m(self) -> int:
        """Return the number of task coordinates."""
        return len(self.task)

    @property
    def a(self) -> int:
        """Return the number of actuated joints."""
        return len(self.active)

    def with_changes(self, **changes: Any) -> 'PlanarArm':
        """Return a copy with some fields replaced (validated, derived tables and code rebuilt)."""
        return replace(self, **changes)


def uniform_arm(lengths: Sequence[float], masses: Sequence[float],
                active: tuple[int, ...] = (0,), task: tuple[str, ...] = ('y',),
                gravity: float = 0.0, extra_inertia: Iterable[float] | None = None) -> PlanarArm:
    """Return an arm of uniform slender links: lc = l/2, I = m l^2 / 12 (+ extra_inertia)."""
    extra = tuple(extra_inertia) if extra_inertia is not None else (0.0,) * len(lengths)
    return PlanarArm(lengths=tuple(lengths), com=tuple(0.5 * v for v in lengths),
                     masses=tuple(masses),
                     inertias=tuple(mk * lk * lk / 12.0 + x
                                    for mk, lk, x in zip(masses, lengths, extra)),
                     active=active, task=task, gravity=gravity)


# --- hot path: straight-line code derived by sympy ---------------------------------------
#
# The per-step cost of a simulation is dominated by Python's per-operation overhead, not by
# arithmetic: loops over joint pairs with list allocations cost ~10 us for n = 2, the same
# formulas as straight-line code ~1 us. fmtej_controller.derive_dynamics derives the chain's
# dynamics with sympy and writes them as such code, a real module per number of links
# (committed in fmtej_controller/generated for 1-3 links, derived into the cache beyond), with
# the arm's numbers as arguments: the coefficients ``constants(p)`` are computed once per arm.
# The same functions run on floats (one arm), on numpy arrays of shape (B,) (``cos``/``sin``
# rebound to numpy's) and under numba (fmtej_sim.batch).

def chain_module(n: int, gravity: bool) -> types.ModuleType:
    """Return the derived module of an n-link chain, with or without gravity (from its file)."""
    key = (n, bool(gravity))
    if key in _MODULES:
        return _MODULES[key]
    name = derive_dynamics.module_name(n, gravity)
    if n in derive_dynamics.COMMITTED:
        module = importlib.import_module(f'fmtej_controller.generated.{name}')
    else:
        path = derive_dynamics.module_path(n, bool(gravity))
        spec = importlib.util.spec_from_file_location(f'fmtej_{name}', path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    _MODULES[key] = module
    return module


_MODULES: dict[tuple[int, bool], types.ModuleType] = {}


def chain_parameters(arm: 'PlanarArm') -> tuple[float, ...]:
    """Return the arm's parameter tuple p of the derived module (lengths, com, masses, ...)."""
    return arm.lengths + arm.com + arm.masses + arm.inertias + (float(arm.gravity),)


def chain_constants(arm: 'PlanarArm') -> tuple[float, ...]:
    """Return the arm's coefficients k (``constants(p)`` of its module, computed once per arm)."""
    return arm._code_float.k


class _Compiled:
    """
    The derived functions of one arm for one number type, with the arm's coefficients.

    ``k`` is the tuple of coefficients (``constants(p)``); every function takes it last.
    """

    def __init__(self, arm, numpy_trig):
        module = chain_module(arm.n, arm.gravity != 0.0)
        self.module = module
        functions = {name: getattr(module, name) for name in dir(module)
                     if isinstance(getattr(module, name), types.FunctionType)}
        if numpy_trig:
            # The same code objects (tracebacks show the module's lines) with numpy's cos/sin.
            namespace = dict(vars(module), cos=np.cos, sin=np.sin)
            functions = {name: types.FunctionType(f.__code__, namespace, name)
                         for name, f in functions.items()}
        self.functions = functions
        self.k = module.constants(chain_parameters(arm))
        self.kinematics = functions['kinematics']
        self.dynamics = functions['dynamics']
        self.task_terms = functions[derive_dynamics.task_terms_name(arm.active, arm.task_rows)]
        self.solvers = {k: functions[f'solve{k}'] for k in range(1, arm.n + 1)}
        self._motion = {}

    def motion(self, stuck):
        """(rk4, hold) functions for the sorted tuple of stuck joints (hold None: none)."""
        found = self._motion.get(stuck)
        if found is None:
            mask = derive_dynamics.mask_of(stuck)
            found = self._motion[stuck] = (self.functions[f'rk4_{mask}'],
                                           self.functions.get(f'hold_{mask}'))
        return found


def _compiled(arm, sample):
    """Return the compiled functions of ``arm`` for ``sample``'s type (float or array)."""
    return arm._code_float if isinstance(sample, float) else arm._code_array


# --- public numpy API: joint axis last, any leading batch axes -------------------------------

def joint_rows(v: npt.ArrayLike) -> list[float] | list[np.ndarray]:
    """Split an array (..., n) into a list of per-joint floats or (...)-arrays."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return [float(x) for x in v]
    return [v[..., i] for i in range(v.shape[-1])]


def stack_rows(nested: Sequence[Sequence[npt.ArrayLike]]) -> np.ndarray:
    """Inverse of joint_rows for nested lists: lists of rows -> array (..., r, c)."""
    arr = np.asarray(np.broadcast_arrays(*[np.asarray(x, dtype=float)
                                           for row in nested for x in row]))
    r, c = len(nested), len(nested[0])
    arr = arr.reshape((r, c) + arr.shape[1:])
    return np.moveaxis(np.moveaxis(arr, 0, -1), 0, -1)


def _stack_vector(values):
    arr = np.asarray(np.broadcast_arrays(*[np.asarray(x, dtype=float) for x in values]))
    return np.moveaxis(arr, 0, -1)


def kinematics_lists(arm: PlanarArm, q: Sequence[JointValue]
                     ) -> tuple[JointValue, JointValue, tuple[JointValue, ...],
                                tuple[JointValue, ...]]:
    """Hot path: (x, y, dx/dq, dy/dq) of the end-effector for per-joint values q, eq. (3)."""
    c = _compiled(arm, q[0])
    return c.kinematics(q, c.k)


def dynamics_lists(arm: PlanarArm, q: Sequence[JointValue], qd: Sequence[JointValue]
                   ) -> tuple[tuple[JointValue, ...], tuple[JointValue, ...]]:
    """Hot path: (H flat row-major n*n, C n) of eq. (1) for per-joint values q, q'."""
    c = _compiled(arm, q[0])
    return c.dynamics(q, qd, c.k)


def rk4_lists(arm: PlanarArm, x: Sequence[JointValue], drive: Sequence[JointValue],
              viscous: Sequence[JointValue], h: float, stuck: tuple[int, ...] = ()
              ) -> list[JointValue]:
    """
    Hot path: one RK4 step of q'' = H^-1 (drive - viscous q' - C) over h seconds.

    :param x: state [q, q'] (2n values); drive: joint forces held over the step (N m);
        viscous: per-joint viscous coefficients (N m s/rad); stuck: sorted tuple of joints held
        at rest (their q' must be 0). Returns the new state list.
    """
    c = _compiled(arm, x[0])
    return list(c.motion(stuck)[0](x, drive, viscous, h, c.k))


def holding_torques_lists(arm: PlanarArm, x: Sequence[JointValue], tau: Sequence[JointValue],
                          stuck: tuple[int, ...]) -> tuple[JointValue, ...]:
    """
    Hot path: friction torque each joint of ``stuck`` needs to stay at rest (N m).

    Row s of eq. (1) with q''_s = 0: ``sum_j H_sj q''_j + C_s - tau_s``, where the free
    joints accelerate under the joint forces ``tau`` (n values, their friction included).
    """
    c = _compiled(arm, x[0])
    return c.motion(stuck)[1](x, tau, c.k)


def task_terms_lists(arm: PlanarArm, q: Sequence[JointValue]
                     ) -> tuple[tuple[JointValue, ...], tuple[JointValue, ...],
                                tuple[JointValue, ...]]:
    """
    Hot path: (x task m, J flat m*n row-major, Ja~ flat m*a row-major) at joint angles q.

    Ja~ is the model-based effective Jacobian of eq. (5), derived with sympy
    (:mod:`fmtej_controller.derive_dynamics`);
    :func:`fmtej_controller.effective.effective_terms_lists` is the plain reference it is
    tested against.
    """
    c = _compiled(arm, q[0])
    return c.task_terms(q, c.k)


def solve_lists(arm: PlanarArm, A: Sequence[JointValue], b: Sequence[JointValue]
                ) -> tuple[JointValue, ...]:
    """Hot path: solve A x = b, A SPD flat row-major k*k (k <= n), entries floats or arrays."""
    return _compiled(arm, b[0]).solvers[len(b)](A, b)


def forward_kinematics(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """End-effector position (..., 2) = [x, y] in metres for joint angles q (..., n)."""
    x, y, _, _ = kinematics_lists(arm, joint_rows(q))
    return _stack_vector([x, y])


def task_position(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """Task coordinates x (..., m) of the end-effector, eq. (3)."""
    p = forward_kinematics(arm, q)
    return p[..., list(arm.task_rows)]


def task_jacobian(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """Task Jacobian J (..., m, n) with x' = J(q) q', eq. (3)-(4)."""
    _, _, jx, jy = kinematics_lists(arm, joint_rows(q))
    rows = (jx, jy)
    return stack_rows([rows[i] for i in arm.task_rows])


def mass_matrix(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """Mass matrix H(q) (..., n, n), symmetric positive definite, eq. (1)."""
    qr = joint_rows(q)
    H, _ = dynamics_lists(arm, qr, [0.0 * v for v in qr])
    n = arm.n
    return stack_rows([H[i * n:(i + 1) * n] for i in range(n)])


def bias_vector(arm: PlanarArm, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
    """Coriolis/centrifugal/gravity vector C(q, q') (..., n) in N m, eq. (1)."""
    _, C = dynamics_lists(arm, joint_rows(q), joint_rows(qd))
    return _stack_vector(C)


def kinetic_energy(arm: PlanarArm, q: npt.ArrayLike, qd: npt.ArrayLike
                   ) -> np.float64 | np.ndarray:
    """Kinetic energy 1/2 q'^T H q' (J), (...)."""
    H = mass_matrix(arm, q)
    qd = np.asarray(qd, dtype=float)
    return 0.5 * np.einsum('...i,...ij,...j->...', qd, H, qd)


def potential_energy(arm: PlanarArm, q: npt.ArrayLike) -> np.float64 | np.ndarray:
    """Gravitational potential energy (J), zero at y = 0 of every centre of mass, (...)."""
    theta = np.cumsum(np.asarray(q, dtype=float), axis=-1)
    return arm.gravity * np.sum(np.asarray(arm._G) * np.sin(theta), axis=-1)


def joint_accelerations(arm: PlanarArm, q: npt.ArrayLike, qd: npt.ArrayLike,
                        tau: npt.ArrayLike) -> np.ndarray:
    """Forward dynamics q'' = H^-1 (tau - C) (..., n) for joint torques tau (..., n)."""
    qr, qdr, tr = joint_rows(q), joint_rows(qd), joint_rows(tau)
    H, C = dynamics_lists(arm, qr, qdr)
    return _stack_vector(solve_lists(arm, H, [t - c for t, c in zip(tr, C)]))
