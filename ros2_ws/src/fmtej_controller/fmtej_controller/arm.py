"""
Planar serial-chain kinematics and rigid-body dynamics for n revolute links.

The arm moves in the x-y plane; joint i turns link i relative to link i-1 and the absolute angle
of link k is ``theta_k = q_1 + ... + q_k``. Written in absolute angles, the kinetic energy of a
planar chain has the compact form

    T = 1/2 sum_ab K_ab cos(theta_a - theta_b) theta'_a theta'_b,

with constants ``K_ab = sum_{k >= max(a, b)} m_k r_ka r_kb + delta_ab I_a``, where ``r_ka`` is
``l_a`` for a link a before k and ``lc_k`` for a = k. Lagrange's equations then give the mass
matrix ``K_ab cos(theta_a - theta_b)`` and the velocity terms ``K_ab sin(theta_a - theta_b)
theta'_b^2`` in absolute coordinates; ``theta = T q`` with T lower-triangular ones maps them to
the joint coordinates of eq. (1): ``H = T^T M T`` and ``C = T^T c``. Everything model-specific is
in the constant tables K and G, built once per arm, so the per-step cost is a few float
operations per joint pair.

Array conventions of the hot-path functions (names ending in ``_lists``): joint vectors are
sequences of per-joint values, each a Python float (one arm) or a numpy array of shape (B,)
(B arms at once, structure-of-arrays); the code generated for each arm (see
:class:`_Symbolic`) uses only arithmetic operators and ``cos``/``sin``, so it serves both.
The public functions take numpy arrays with the joint axis last and
any leading batch axes, ``q`` of shape (..., n), and return (..., n, n), (..., m, n) etc.

Units: lengths m, masses kg, inertias kg m^2 about the link's centre of mass, angles rad,
torques N m. The paper's plant is eq. (1)-(2).
"""

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any, TypeAlias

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
    _code_float: object = field(init=False, repr=False, compare=False)
    _code_array: object = field(init=False, repr=False, compare=False)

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
        object.__setattr__(self, '_code_float', _Compiled(self, math.cos, math.sin))
        object.__setattr__(self, '_code_array', _Compiled(self, np.cos, np.sin))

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


# --- hot path: straight-line code generated per arm -----------------------------------------
#
# The per-step cost of a simulation is dominated by Python's per-operation overhead, not by
# arithmetic: loops over joint pairs with list allocations cost ~10 us for n = 2, the same
# formulas as straight-line code ~1 us. So the tables K and G are turned into source code once
# per arm (the way sympy's lambdify does it) and compiled twice: with math.cos/sin for one arm
# (floats) and with numpy's for a batch of arms ((B,) arrays per joint).

def _collect(terms):
    """Render {symbol: coefficient} (symbol '' = constant) as a Python expression."""
    parts = []
    for sym, coef in terms.items():
        if coef == 0.0:
            continue
        parts.append(repr(coef) if sym == '' else f'{coef!r} * {sym}')
    return ' + '.join(parts) if parts else '0.0'


class _Symbolic:
    """
    Straight-line expressions of one arm's H(q), C(q, q'), kinematics and eq. (5).

    Expressions read the locals ``q{i}``, ``w{i}`` (joint angle and rate); :attr:`prelude`
    defines the intermediate locals they use (absolute angles, cosines, sines).
    """

    def __init__(self, arm):
        n, K, G, L = arm.n, arm._K, arm._G, arm.lengths
        self.n = n
        self.pairs = [(a, b) for a in range(n) for b in range(a) if K[a][b] != 0.0]
        self.angles = ['    th0 = q0'] + [f'    th{k} = th{k - 1} + q{k}' for k in range(1, n)]
        self.trig = [f'    ct{k} = cos(th{k}); st{k} = sin(th{k})' for k in range(n)]
        self.pair_cos = [f'    c{a}_{b} = cos(th{a} - th{b})' for a, b in self.pairs]
        rates = ['    om0 = w0'] + [f'    om{k} = om{k - 1} + w{k}' for k in range(1, n)]
        rates += [f'    oo{k} = om{k} * om{k}' for k in range(n)]
        rates += [f'    s{a}_{b} = sin(th{a} - th{b})' for a, b in self.pairs]
        if arm.gravity != 0.0:
            rates += [f'    ct{k} = cos(th{k})' for k in range(n)]
        self.prelude = self.angles + self.pair_cos + rates
        self.H = {}
        for i in range(n):
            for j in range(n):
                terms = {'': 0.0}
                for a in range(i, n):
                    for b in range(j, n):
                        if a == b:
                            terms[''] += K[a][a]
                        elif K[a][b] != 0.0:
                            sym = f'c{max(a, b)}_{min(a, b)}'
                            terms[sym] = terms.get(sym, 0.0) + K[a][b]
                self.H[i, j] = _collect(terms)
        self.C = []
        for i in range(n):
            terms = {}
            for a in range(i, n):
                if arm.gravity != 0.0:
                    terms[f'ct{a}'] = terms.get(f'ct{a}', 0.0) + arm.gravity * G[a]
                for b in range(n):
                    if b != a and K[a][b] != 0.0:
                        sign = 1.0 if a > b else -1.0   # sin(th_a - th_b) = +-s_{max,min}
                        sym = f's{max(a, b)}_{min(a, b)} * oo{b}'
                        terms[sym] = terms.get(sym, 0.0) + sign * K[a][b]
            self.C.append(_collect(terms))
        self.pos = ([' + '.join(f'{L[k]!r} * ct{k}' for k in range(n)),
                     ' + '.join(f'{L[k]!r} * st{k}' for k in range(n))])
        self.jac = ([f'-({" + ".join(f"{L[k]!r} * st{k}" for k in range(i, n))})'
                     for i in range(n)],
                    [' + '.join(f'{L[k]!r} * ct{k}' for k in range(i, n)) for i in range(n)])

    def accelerations(self, stuck=()):
        """Lines setting x{i} = q''_i from locals q, w and forces u{i}, joints ``stuck`` at 0."""
        free = [i for i in range(self.n) if i not in stuck]
        lines = list(self.prelude)
        if free:
            idx = {i: r for r, i in enumerate(free)}
            lines += [f'    a{idx[i]}_{idx[j]} = {self.H[i, j]}'
                      for i in free for j in free if idx[j] >= idx[i]]
            lines += [f'    b{idx[i]} = u{i} - ({self.C[i]})' for i in free]
            lines += _solver_body(len(free), symmetric=True)
            if stuck:
                # The solver's outputs run over the free block: rename them to joint indices.
                lines += [f'    y{i} = x{idx[i]}' for i in free]
                lines += [f'    x{i} = y{i}' for i in free]
        lines += [f'    x{i} = 0.0' for i in stuck]
        return lines


def _generate_source(arm):
    """Source of kinematics(q), dynamics(q, qd), task_terms(q) for one arm."""
    sym, n = _Symbolic(arm), arm.n
    unpack_q = [f'    q{i} = q[{i}]' for i in range(n)]
    src = ['def kinematics(q):'] + unpack_q + sym.angles + sym.trig
    src += [f'    x = {sym.pos[0]}', f'    y = {sym.pos[1]}']
    src.append(f'    jx = ({", ".join(sym.jac[0])},)')
    src.append(f'    jy = ({", ".join(sym.jac[1])},)')
    src += ['    return x, y, jx, jy', '']
    src += ['def dynamics(q, qd):'] + [f'    q{i} = q[{i}]; w{i} = qd[{i}]' for i in range(n)]
    src += sym.prelude
    src.append('    H = (' + ', '.join(sym.H[i, j] for i in range(n) for j in range(n)) + ',)')
    src.append('    C = (' + ', '.join(sym.C) + ',)')
    src += ['    return H, C', '']
    # task_terms(q): task position, task Jacobian and effective Jacobian (eq. 5) in one pass.
    src += ['def task_terms(q):'] + unpack_q + sym.angles + sym.trig + sym.pair_cos
    rows = arm.task_rows
    for r, row in enumerate(rows):
        src += [f'    J{r}_{i} = {sym.jac[row][i]}' for i in range(n)]
    act, pas = arm.active, arm.passive
    if pas:
        src.append(f'    hpp = ({", ".join(sym.H[i, j] for i in pas for j in pas)},)')
        for c, j in enumerate(act):
            col = ', '.join(sym.H[i, j] for i in pas)
            src.append(f'    X{c} = solve{len(pas)}(hpp, ({col},))')
    ja = [f'J{r}_{j}' + ''.join(f' - J{r}_{p} * X{c}[{k}]' for k, p in enumerate(pas))
          for r in range(len(rows)) for c, j in enumerate(act)]
    src.append('    x = (' + ', '.join(sym.pos[row] for row in rows) + ',)')
    src.append('    J = (' + ', '.join(f'J{r}_{i}' for r in range(len(rows))
                                       for i in range(n)) + ',)')
    src.append('    ja = (' + ', '.join(ja) + ',)')
    src += ['    return x, J, ja', '']
    return '\n'.join(src) + '\n'


def _generate_motion(arm, stuck):
    """
    Source of rk4(x, drive, visc, h) and hold(x, tau) with the joints ``stuck`` held.

    rk4: one Runge-Kutta step of q'' = H^-1 (drive - visc q' - C) over the free joints (the
    stuck ones keep q' = q'' = 0). hold: the friction torque each stuck joint needs to stay at
    rest, ``sum_j H_sj q''_j + C_s - tau_s`` (row s of eq. 1), with the free joints' q''
    for the forces ``tau`` (friction of the free joints included by the caller).
    """
    sym, n = _Symbolic(arm), arm.n
    accel = sym.accelerations(stuck)
    src = ['def rk4(x, drive, visc, h):']
    src += [f'    p{i} = x[{i}]; v{i} = x[{n + i}]; d{i} = drive[{i}]; b_{i} = visc[{i}]'
            for i in range(n)]
    src.append('    hh = 0.5 * h')
    for stage, (scale, prev) in enumerate([(None, None), ('hh', 1), ('hh', 2), ('h', 3)], 1):
        for i in range(n):
            if scale is None:
                src.append(f'    q{i} = p{i}; w{i} = v{i}')
            else:
                src.append(f'    q{i} = p{i} + {scale} * kq{prev}_{i}; '
                           f'w{i} = v{i} + {scale} * kw{prev}_{i}')
        src += [f'    u{i} = d{i} - b_{i} * w{i}' for i in range(n)]
        src += accel
        src += [f'    kq{stage}_{i} = w{i}; kw{stage}_{i} = x{i}' for i in range(n)]
    src.append('    h6 = h / 6.0')
    src.append('    return [' + ', '.join(
        [f'p{i} + h6 * (kq1_{i} + 2.0 * (kq2_{i} + kq3_{i}) + kq4_{i})' for i in range(n)]
        + [f'v{i} + h6 * (kw1_{i} + 2.0 * (kw2_{i} + kw3_{i}) + kw4_{i})' for i in range(n)])
        + ']')
    src.append('')
    src.append('def hold(x, tau):')
    src += [f'    q{i} = x[{i}]; w{i} = x[{n + i}]; u{i} = tau[{i}]' for i in range(n)]
    src += accel
    src.append('    return (' + ''.join(
        ' + '.join([f'({sym.H[s, j]}) * x{j}' for j in range(n) if j not in stuck]
                   + [f'({sym.C[s]})', f'-u{s}']) + ', ' for s in stuck) + ')')
    return '\n'.join(src) + '\n'


def _solver_body(k, symmetric=False):
    """
    Unrolled Gaussian elimination on locals a{i}_{j}, b{i} into x{i} (SPD, no pivoting).

    With ``symmetric`` only the upper triangle a{i}_{j}, j >= i, is defined; the lower entries
    are read from it.
    """
    def entry(i, j):
        return f'a{j}_{i}' if symmetric and j < i else f'a{i}_{j}'

    src = []
    for p in range(k):
        src.append(f'    inv{p} = 1.0 / a{p}_{p}')
        for i in range(p + 1, k):
            src.append(f'    f = {entry(i, p)} * inv{p}')
            for j in range(p + 1, k):
                if not symmetric or j >= i:
                    src.append(f'    a{i}_{j} = a{i}_{j} - f * {entry(p, j)}')
            src.append(f'    b{i} = b{i} - f * b{p}')
    for p in range(k - 1, -1, -1):
        rest = ''.join(f' - {entry(p, j)} * x{j}' for j in range(p + 1, k))
        src.append(f'    x{p} = (b{p}{rest}) * inv{p}')
    return src


def _generate_solver(k):
    """Source of solve{k}(A, b): A x = b for SPD A (flat row-major tuple), unrolled."""
    src = [f'def solve{k}(A, b):']
    src += [f'    a{i}_{j} = A[{i * k + j}]' for i in range(k) for j in range(k)]
    src += [f'    b{i} = b[{i}]' for i in range(k)]
    src += _solver_body(k)
    src.append('    return (' + ', '.join(f'x{i}' for i in range(k)) + ',)')
    return '\n'.join(src) + '\n'


class _Compiled:
    """
    Generated kinematics, dynamics and linear solvers of one arm for one number type.

    The motion functions (RK4 step, holding torques) are generated per set of stuck joints on
    first use: a plant with stiction on s joints needs at most 2^s variants.
    """

    def __init__(self, arm, cos, sin):
        self._arm = arm
        self._globals = {'cos': cos, 'sin': sin}
        source = _generate_source(arm) + ''.join(_generate_solver(k)
                                                 for k in range(1, arm.n + 1))
        exec(compile(source, '<fmtej arm>', 'exec'), self._globals)  # noqa: S102 (own source)
        self.kinematics = self._globals['kinematics']
        self.dynamics = self._globals['dynamics']
        self.task_terms = self._globals['task_terms']
        self.solvers = {k: self._globals[f'solve{k}'] for k in range(1, arm.n + 1)}
        self._motion = {}

    def motion(self, stuck):
        """(rk4, hold) functions for the sorted tuple of stuck joints."""
        found = self._motion.get(stuck)
        if found is None:
            namespace = dict(self._globals)
            code = compile(_generate_motion(self._arm, stuck), '<fmtej motion>', 'exec')
            exec(code, namespace)  # noqa: S102 (own generated source)
            found = self._motion[stuck] = (namespace['rk4'], namespace['hold'])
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
    return _compiled(arm, q[0]).kinematics(q)


def dynamics_lists(arm: PlanarArm, q: Sequence[JointValue], qd: Sequence[JointValue]
                   ) -> tuple[tuple[JointValue, ...], tuple[JointValue, ...]]:
    """Hot path: (H flat row-major n*n, C n) of eq. (1) for per-joint values q, q'."""
    return _compiled(arm, q[0]).dynamics(q, qd)


def rk4_lists(arm: PlanarArm, x: Sequence[JointValue], drive: Sequence[JointValue],
              viscous: Sequence[JointValue], h: float, stuck: tuple[int, ...] = ()
              ) -> list[JointValue]:
    """
    Hot path: one RK4 step of q'' = H^-1 (drive - viscous q' - C) over h seconds.

    :param x: state [q, q'] (2n values); drive: joint forces held over the step (N m);
        viscous: per-joint viscous coefficients (N m s/rad); stuck: sorted tuple of joints held
        at rest (their q' must be 0). Returns the new state list.
    """
    return _compiled(arm, x[0]).motion(stuck)[0](x, drive, viscous, h)


def holding_torques_lists(arm: PlanarArm, x: Sequence[JointValue], tau: Sequence[JointValue],
                          stuck: tuple[int, ...]) -> tuple[JointValue, ...]:
    """
    Hot path: friction torque each joint of ``stuck`` needs to stay at rest (N m).

    Row s of eq. (1) with q''_s = 0: ``sum_j H_sj q''_j + C_s - tau_s``, where the free
    joints accelerate under the joint forces ``tau`` (n values, their friction included).
    """
    return _compiled(arm, x[0]).motion(stuck)[1](x, tau)


def task_terms_lists(arm: PlanarArm, q: Sequence[JointValue]
                     ) -> tuple[tuple[JointValue, ...], tuple[JointValue, ...],
                                tuple[JointValue, ...]]:
    """
    Hot path: (x task m, J flat m*n row-major, Ja~ flat m*a row-major) at joint angles q.

    Ja~ is the model-based effective Jacobian of eq. (5), generated per arm by
    :func:`_generate_source`; :func:`fmtej_controller.effective.effective_terms_lists` is the
    plain reference it is tested against.
    """
    return _compiled(arm, q[0]).task_terms(q)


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
