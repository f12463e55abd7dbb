"""
Derive a planar chain's dynamics with sympy and write them as a plain Python module.

Run ``fmtej-derive-dynamics --out ros2_ws/src/fmtej_controller/fmtej_controller/generated``
(``--check``: only compare) to rewrite the committed modules
``fmtej_controller/generated/planar_n{1,2,3}[_gravity].py`` (a module
with g = 0 substituted, for a horizontal arm, costs less per call than one that carries g);
any other number of links is derived on first use into the cache directory
(:func:`module_path`). The modules import nothing but ``math``: the rig needs no sympy.

The derivation is Lagrange's, in joint coordinates, from the geometry alone: the centre of
mass of link k sits at ``sum_{a<k} l_a (cos th_a, sin th_a) + c_k (cos th_k, sin th_k)`` with
``th_k = q_0 + ... + q_k``; the kinetic energy is ``sum_k 1/2 m_k |v_k|^2 + 1/2 I_k th_k'^2``
and the potential ``sum_k m_k g y_k``. Then ``H_ij = d^2 T / dq'_i dq'_j`` (simplified with
``trigsimp``), ``C_i = sum_jk (dH_ij/dq_k - 1/2 dH_jk/dq_i) q'_j q'_k + dV/dq_i`` (the
Christoffel form of eq. 1's velocity and gravity terms), the end-effector position and its
Jacobian (eq. 3-4).

Every expression is a sum of terms ``coefficient * state part``, the coefficient a function of
the parameters only (``l``, ``c``, ``m``, ``I``, ``g``). Those coefficients are the module's
``constants(p)``: computed once per arm, so a call costs what the state parts cost, as the
hand-written generator's tables did. The code is straight-line, arithmetic and ``cos``/``sin``
only, so the same functions run on floats (one arm), on numpy arrays of shape (B,) (B arms
at once: :mod:`fmtej_controller.arm` rebinds ``cos``/``sin`` to numpy's), and under numba
(:mod:`fmtej_sim.batch`).

Per module, for n links (``mask``: the bits of the joints held at rest, ``act``/``task``: the
actuated joints and task rows of :class:`fmtej_controller.arm.PlanarArm`):

- ``constants(p)``: p = (l_0.., c_0.., m_0.., I_0.., g) -> tuple k;
- ``kinematics(q, k)`` -> (x, y, dx/dq, dy/dq);
- ``dynamics(q, qd, k)`` -> (H flat row-major n*n, C n);
- ``rk4_{mask}(x, drive, visc, h, k)``: one RK4 step of q'' = H^-1 (drive - visc q' - C)
  over the free joints (the stuck ones keep q' = q'' = 0);
- ``hold_{mask}(x, tau, k)``: the friction each stuck joint needs to stay at rest (row s of
  eq. 1 with q''_s = 0);
- ``solve{j}(A, b)``: A x = b, A SPD j*j flat row-major, unrolled elimination;
- ``task_terms_{act}_{task}(q, k)`` -> (x task, J flat m*n, Ja~ flat m*a): eq. (3)-(5).
"""

import argparse
from collections.abc import Iterable, Sequence
from functools import lru_cache
import hashlib
import itertools
import os
from pathlib import Path
import sys
import tempfile
from typing import Any

GENERATOR_VERSION = 1
"""Bump when the emitted code changes: cached modules of an older version are derived anew."""

COMMITTED = (1, 2, 3)
"""The numbers of links whose modules are committed in ``fmtej_controller/generated``."""


def parameter_names(n: int) -> tuple[str, ...]:
    """Return the names of the parameter tuple p of an n-link chain, in order."""
    return tuple(f'{kind}{i}' for kind in ('l', 'c', 'm', 'I') for i in range(n)) + ('g',)


def derive(n: int, gravity: bool = True) -> dict[str, Any]:
    """
    Return the sympy expressions of an n-link planar chain.

    A dict with the symbols ``q``, ``w`` (joint angles and rates), ``params`` and the
    expressions ``H`` (n x n nested lists), ``C`` (n), ``pos`` ((x, y)) and ``jac`` ((dx/dq,
    dy/dq), n each). ``gravity`` False: g = 0 substituted (a horizontal arm's module).
    """
    import sympy as sp
    q, w = sp.symbols(f'q0:{n}'), sp.symbols(f'w0:{n}')
    params = sp.symbols(' '.join(parameter_names(n)))
    lengths, com, masses, inertias = (params[i * n:(i + 1) * n] for i in range(4))
    g = params[-1]
    th = [sum(q[:k + 1]) for k in range(n)]
    kinetic = potential = sp.Integer(0)
    for k in range(n):
        px = sum(lengths[a] * sp.cos(th[a]) for a in range(k)) + com[k] * sp.cos(th[k])
        py = sum(lengths[a] * sp.sin(th[a]) for a in range(k)) + com[k] * sp.sin(th[k])
        vx = sum(sp.diff(px, q[i]) * w[i] for i in range(n))
        vy = sum(sp.diff(py, q[i]) * w[i] for i in range(n))
        kinetic += (masses[k] * (vx ** 2 + vy ** 2) + inertias[k] * sum(w[:k + 1]) ** 2) / 2
        potential += masses[k] * (g if gravity else 0) * py
    H = [[sp.trigsimp(sp.expand(sp.diff(kinetic, w[i], w[j]))) for j in range(n)]
         for i in range(n)]
    C = [sp.expand(sum((sp.diff(H[i][j], q[k]) - sp.diff(H[j][k], q[i]) / 2) * w[j] * w[k]
                       for j in range(n) for k in range(n)) + sp.diff(potential, q[i]))
         for i in range(n)]
    pos = (sum(lengths[k] * sp.cos(th[k]) for k in range(n)),
           sum(lengths[k] * sp.sin(th[k]) for k in range(n)))
    jac = tuple(tuple(sp.diff(p, q[i]) for i in range(n)) for p in pos)
    return {'q': q, 'w': w, 'params': params, 'H': H, 'C': C, 'pos': pos, 'jac': jac}


class _Emitter:
    """Turns the derived expressions into source: constants shared, state parts per call."""

    def __init__(self, n, gravity):
        import sympy as sp
        self.sp = sp
        self.n = n
        d = derive(n, gravity)
        self.d = d
        self.params = set(d['params'])
        self.constants = []            # parameter-only expressions, k0, k1, ...
        self._index = {}
        self.H = [[self.split(d['H'][i][j]) for j in range(n)] for i in range(n)]
        self.C = [self.split(c) for c in d['C']]
        self.pos = [self.split(p) for p in d['pos']]
        self.jac = [[self.split(e) for e in row] for row in d['jac']]

    def _constant(self, expr):
        """Return the name of a parameter-only expression (k{i}), shared by equal ones."""
        key = self.sp.srepr(expr)
        if key not in self._index:
            self._index[key] = f'k{len(self.constants)}'
            self.constants.append(expr)
        return self._index[key]

    def split(self, expr):
        """Return expr as [(constant name, state part)], state part a sympy expression or 1."""
        sp = self.sp
        groups = {}
        for term in sp.Add.make_args(sp.expand(expr)):
            factors = sp.Mul.make_args(term)
            coef = sp.Mul(*[f for f in factors if f.free_symbols <= self.params])
            state = sp.Mul(*[f for f in factors if not f.free_symbols <= self.params])
            groups[state] = groups.get(state, 0) + coef
        out = []
        for state, coef in groups.items():
            coef = sp.factor(coef)
            if coef != 0:
                out.append((self._constant(coef), state))
        return out

    def render(self, terms, names):
        """Source of sum(constant * state part) with the state symbols renamed by ``names``."""
        if not terms:
            return '0.0'
        parts = []
        for const, state in terms:
            if state == 1:
                parts.append(const)
            else:
                parts.append(f'{const} * {self.state_code(state, names)}')
        return ' + '.join(parts)

    def state_code(self, state, names):
        """Source of a product of powers of rates and cos/sin of angle sums."""
        sp = self.sp
        out = []
        for factor in sp.Mul.make_args(state):
            base, power = factor.as_base_exp()
            if isinstance(base, (sp.cos, sp.sin)):
                code = names[(type(base).__name__, base.args[0])]
            else:
                code = names[base]
            out.extend([code] * int(power))
        return ' * '.join(out)


def _angle_key(arg, q):
    """Return the joint indices summed in an angle argument (q_i + q_i+1 + ... + q_j)."""
    return tuple(sorted(q.index(s) for s in arg.free_symbols))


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


def _subsets(n):
    for r in range(1, n + 1):
        yield from itertools.combinations(range(n), r)


def mask_of(joints: Iterable[int]) -> int:
    """Return the bit mask of a set of joint indices (the suffix of rk4_/hold_)."""
    return sum(1 << j for j in joints)


def emit_source(n: int, gravity: bool = False) -> str:
    """Return the source of the module of an n-link chain (see the module docstring)."""
    import sympy
    em = _Emitter(n, gravity)
    q, w = em.d['q'], em.d['w']
    # Locals of the generated functions: angle sums, their cos/sin, rates.
    names = {}
    angle_sums = set()

    def collect(terms):
        for _, state in terms:
            for factor in sympy.Mul.make_args(state):
                base = factor.as_base_exp()[0]
                if isinstance(base, (sympy.cos, sympy.sin)):
                    key = _angle_key(base.args[0], q)
                    angle_sums.add(key)
                    names[(type(base).__name__, base.args[0])] = (
                        f'{type(base).__name__[0]}{"_".join(map(str, key))}')
    for terms in [t for row in em.H for t in row] + em.C + em.pos + [t for r in em.jac for t in r]:
        collect(terms)
    for i in range(n):
        names[q[i]] = f'q{i}'
        names[w[i]] = f'w{i}'

    def angle_code(key):
        return ' + '.join(f'q{i}' for i in key)

    def trig_lines(used):
        """cos/sin locals for the angle sums the expressions ``used`` need (in their order)."""
        lines = []
        for key in sorted(angle_sums, key=lambda k: (len(k), k)):
            tag = '_'.join(map(str, key))
            for fn in ('cos', 'sin'):
                if f'{fn[0]}{tag}' in used:
                    lines.append(f'    {fn[0]}{tag} = {fn}({angle_code(key)})')
        return lines

    def body(exprs):
        """(trig lines, constants used) for a list of rendered expression strings."""
        text = ' '.join(exprs)
        used = set(text.replace('(', ' ').replace(')', ' ').replace(',', ' ').split())
        consts = [f'k{i}' for i in range(len(em.constants)) if f'k{i}' in used]
        lines = [f'    {c} = k[{c[1:]}]' for c in consts]
        return trig_lines(used), lines

    H = [[em.render(em.H[i][j], names) for j in range(n)] for i in range(n)]
    C = [em.render(c, names) for c in em.C]
    pos = [em.render(p, names) for p in em.pos]
    jac = [[em.render(e, names) for e in row] for row in em.jac]

    src = ['"""',
           f'Planar {n}-link chain{" under gravity" if gravity else " (g = 0)"}: kinematics and '
           'dynamics derived by sympy.',
           '',
           'Generated by fmtej_controller.derive_dynamics (generator version '
           f'{GENERATOR_VERSION},',
           f'sympy {sympy.__version__}): do not edit, run fmtej-derive-dynamics instead.',
           '"""',
           '# flake8: noqa',
           '',
           'from math import cos, sin',
           '',
           f'N = {n}',
           f'GRAVITY = {bool(gravity)}',
           f'GENERATOR_VERSION = {GENERATOR_VERSION}',
           f'PARAMETERS = {parameter_names(n)!r}',
           '', '']
    # constants
    pnames = parameter_names(n)
    from sympy.printing.pycode import PythonCodePrinter
    printer = PythonCodePrinter({'fully_qualified_modules': False})
    src.append('def constants(p):')
    src.append('    """Return the parameter-only coefficients k of the expressions below."""')
    src += [f'    {name} = p[{i}]' for i, name in enumerate(pnames)]
    src.append('    return (' + ''.join(f'{printer.doprint(c)}, ' for c in em.constants) + ')')
    src += ['', '']

    def unpack_q():
        return [f'    q{i} = q[{i}]' for i in range(n)]

    # kinematics
    trig, consts = body(pos + [e for row in jac for e in row])
    src += ['def kinematics(q, k):', '    """End-effector (x, y), dx/dq, dy/dq, eq. (3)-(4)."""']
    src += unpack_q() + consts + trig
    src += [f'    return ({pos[0]}), ({pos[1]}), ({", ".join(jac[0])},), ({", ".join(jac[1])},)',
            '', '']
    # dynamics
    trig, consts = body([e for row in H for e in row] + C)
    src += ['def dynamics(q, qd, k):', '    """H(q) flat row-major and C(q, qd) of eq. (1)."""']
    src += [f'    q{i} = q[{i}]; w{i} = qd[{i}]' for i in range(n)] + consts + trig
    src.append('    return (' + ', '.join(f'({e})' for row in H for e in row) + ',), ('
               + ', '.join(f'({c})' for c in C) + ',)')
    src += ['', '']

    def accelerations(stuck):
        """Lines setting x{i} = q''_i from locals q, w, forces u{i}; ``stuck`` held at 0."""
        free = [i for i in range(n) if i not in stuck]
        lines = []
        if free:
            idx = {i: r for r, i in enumerate(free)}
            lines += [f'    a{idx[i]}_{idx[j]} = {H[i][j]}'
                      for i in free for j in free if idx[j] >= idx[i]]
            lines += [f'    b{idx[i]} = u{i} - ({C[i]})' for i in free]
            lines += _solver_body(len(free), symmetric=True)
            if stuck:
                lines += [f'    y{i} = x{idx[i]}' for i in free]
                lines += [f'    x{i} = y{i}' for i in free]
        lines += [f'    x{i} = 0.0' for i in stuck]
        return lines

    for stuck in [()] + list(_subsets(n)):
        mask = mask_of(stuck)
        accel = accelerations(stuck)
        trig, consts = body(accel + [C[s] for s in stuck] + [H[s][j] for s in stuck
                                                             for j in range(n)])
        src.append(f'def rk4_{mask}(x, drive, visc, h, k):')
        src.append(f'    """One RK4 step, joints {stuck} held at rest."""')
        src += [f'    p{i} = x[{i}]; v{i} = x[{n + i}]; d{i} = drive[{i}]; b_{i} = visc[{i}]'
                for i in range(n)]
        src += consts
        src.append('    hh = 0.5 * h')
        for stage, (scale, prev) in enumerate([(None, None), ('hh', 1), ('hh', 2), ('h', 3)],
                                              1):
            for i in range(n):
                if scale is None:
                    src.append(f'    q{i} = p{i}; w{i} = v{i}')
                else:
                    src.append(f'    q{i} = p{i} + {scale} * kq{prev}_{i}; '
                               f'w{i} = v{i} + {scale} * kw{prev}_{i}')
            src += [f'    u{i} = d{i} - b_{i} * w{i}' for i in range(n)]
            src += trig + accel
            src += [f'    kq{stage}_{i} = w{i}; kw{stage}_{i} = x{i}' for i in range(n)]
        src.append('    h6 = h / 6.0')
        src.append('    return (' + ', '.join(
            [f'p{i} + h6 * (kq1_{i} + 2.0 * (kq2_{i} + kq3_{i}) + kq4_{i})' for i in range(n)]
            + [f'v{i} + h6 * (kw1_{i} + 2.0 * (kw2_{i} + kw3_{i}) + kw4_{i})'
               for i in range(n)]) + ',)')
        src += ['', '']
        if stuck:
            src.append(f'def hold_{mask}(x, tau, k):')
            src.append(f'    """Friction holding joints {stuck} at rest (row s of eq. 1)."""')
            src += [f'    q{i} = x[{i}]; w{i} = x[{n + i}]; u{i} = tau[{i}]' for i in range(n)]
            src += consts + trig + accel
            src.append('    return (' + ''.join(
                ' + '.join([f'({H[s][j]}) * x{j}' for j in range(n) if j not in stuck]
                           + [f'({C[s]})', f'-u{s}']) + ', ' for s in stuck) + ')')
            src += ['', '']
    for j in range(1, n + 1):
        src.append(f'def solve{j}(A, b):')
        src.append(f'    """Solve A x = b for SPD A ({j} x {j}, flat row-major)."""')
        src += [f'    a{r}_{c} = A[{r * j + c}]' for r in range(j) for c in range(j)]
        src += [f'    b{r} = b[{r}]' for r in range(j)]
        src += _solver_body(j)
        src.append('    return (' + ''.join(f'x{r}, ' for r in range(j)) + ')')
        src += ['', '']
    # task terms for every actuated set and task rows: eq. (5), Ja~ = J_a - J_p Hpp^-1 Hpa
    for active in _subsets(n):
        passive = [i for i in range(n) if i not in active]
        for rows in ((0,), (1,), (0, 1)):
            pieces = [pos[r] for r in rows] + [jac[r][i] for r in rows for i in range(n)]
            pieces += [H[i][j] for i in passive for j in passive + list(active)]
            trig, consts = body(pieces)
            src.append(f'def {task_terms_name(active, rows)}(q, k):')
            src.append(f'    """Task x, J and the effective Jacobian Ja~ of eq. (5): actuated '
                       f'{active}, rows {rows}."""')
            src += unpack_q() + consts + trig
            for t, r in enumerate(rows):
                src += [f'    J{t}_{i} = {jac[r][i]}' for i in range(n)]
            p = len(passive)
            for c, j in enumerate(active):
                if not passive:
                    break
                # X{c} = Hpp^-1 Hp,j by the unrolled solver (inlined: no calls, for numba).
                src += [f'    a{r}_{s} = {H[passive[r]][passive[s]]}'
                        for r in range(p) for s in range(p)]
                src += [f'    b{r} = {H[passive[r]][j]}' for r in range(p)]
                src += _solver_body(p)
                src += [f'    X{c}_{r} = x{r}' for r in range(p)]
            ja = [f'J{t}_{j}' + ''.join(f' - J{t}_{pj} * X{c}_{r}' for r, pj in enumerate(passive))
                  for t in range(len(rows)) for c, j in enumerate(active)]
            src.append('    return (' + ''.join(f'{pos[r]}, ' for r in rows) + '), ('
                       + ''.join(f'J{t}_{i}, ' for t in range(len(rows)) for i in range(n))
                       + '), (' + ''.join(f'{e}, ' for e in ja) + ')')
            src += ['', '']
    return '\n'.join(src).rstrip() + '\n'


def task_terms_name(active: Iterable[int], rows: Iterable[int]) -> str:
    """Return the name of the task-terms function of an actuated set and task rows."""
    return 'task_terms_{}_{}'.format(''.join(map(str, active)), ''.join('xy'[r] for r in rows))


def module_name(n: int, gravity: bool) -> str:
    """Return the module name of an n-link chain with or without gravity."""
    return f'planar_n{n}' + ('_gravity' if gravity else '')


def committed_path(n: int, gravity: bool = False) -> Path:
    """Return the path of the committed module of an n-link chain."""
    return Path(__file__).resolve().parent / 'generated' / f'{module_name(n, gravity)}.py'


def cache_dir() -> Path:
    """Return the directory of derived modules beyond the committed ones (created)."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    for root in (Path(base), Path(tempfile.gettempdir())):
        path = root / 'fmtej' / 'dynamics'
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                return path
        except OSError:
            continue
    raise OSError('no writable cache directory for the derived dynamics (set XDG_CACHE_HOME)')


@lru_cache(maxsize=None)
def module_path(n: int, gravity: bool = False) -> Path:
    """
    Return the file of the n-link module: the committed one, or one derived into the cache.

    A cached file is named by a hash of this generator's own source, so an edit of the
    generator derives it anew.
    """
    path = committed_path(n, gravity)
    if n in COMMITTED and path.exists():
        return path
    digest = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]
    path = cache_dir() / f'{module_name(n, gravity)}_{digest}.py'
    if not path.exists():
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(emit_source(n, gravity))
        os.replace(tmp, path)          # atomic: concurrent processes write the same text
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Rewrite the committed modules (or check them with --check)."""
    parser = argparse.ArgumentParser(prog='fmtej-derive-dynamics', description=__doc__.split(
        '\n\n')[0].strip())
    parser.add_argument('--check', action='store_true',
                        help='exit 1 if a committed module differs from a fresh derivation')
    parser.add_argument('--out', type=Path, default=committed_path(1).parent,
                        help='the folder of the modules (default: generated/ beside this '
                        'file; for an installed package give the source tree one, '
                        'ros2_ws/src/fmtej_controller/fmtej_controller/generated)')
    args = parser.parse_args(argv)
    stale = []
    for n, gravity in itertools.product(COMMITTED, (False, True)):
        text = emit_source(n, gravity)
        path = args.out / committed_path(n, gravity).name
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(str(path))
        else:
            path.parent.mkdir(exist_ok=True)
            path.write_text(text)
            print(f'wrote {path}')
    if stale:
        print('out of date (run fmtej-derive-dynamics): ' + ', '.join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
