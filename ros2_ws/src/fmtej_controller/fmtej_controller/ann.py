"""
Adaptive RBF neural-network task-space controller, the paper's section-5 baseline.

Naghibi et al. (2017) compare the fuzzy MTEJ with an adaptive neural network controller "based
on" Ge, Hang and Woon (1997), "Adaptive neural network control of robot manipulators in task
space" (IEEE Trans. Ind. Electron. 44(6)). With the task-space model of eqs. (7, 8),
``H^ x'' + C^ = tau^``, and a torque error ``Delta tau^`` from deadzone and friction, three
Gaussian RBF networks model ``H^(q)``, ``C^(q, q')`` and ``Delta tau^(tau, qa, qa')`` (eq. 32):

    e = x_d - x                                                                      (33)
    x_r' = x_d' + Lambda e                                                            (34)
    r = x_r' - x' = e' + Lambda e                                                     (35)
    tau^_c = W_H^T xi(q) x_r'' + W_C^T eta(q, q') + W_tau^T zeta(tau, qa, qa') + chi r (37)
    W_H' = Gamma xi(q) x_r'' r,  W_C' = Q eta(q, q') r,  W_tau' = N zeta(tau, qa, qa') r (38)

with ``x_r'' = x_d'' + Lambda e'``; the Lyapunov function ``V = 1/2 r^T H^ r`` (36) then has
``V' = -r^T chi r`` (39). The joint torque is ``tau_a = Ja~^T tau^_c`` (eq. 6) with Ja~ known,
as the paper assumes; the saturation and the command filter are those of the paper laws.

Readings this module had to choose (each a field of :class:`AnnConfig`):

- **The C network.** Eqs. (37, 38) as printed have ``W_C^T eta`` and ``W_C' = Q eta r``: C^ is
  the task-space bias *vector* of eq. (7). Ge et al. (and the Ge-Lee-Harris book) model the
  Coriolis *matrix* and use ``W_C^T eta x_r'`` with ``W_C' = Q eta x_r' r``.
  ``coriolis_form='vector'`` (default) is the paper's print, ``'matrix'`` Ge's form. With
  m = 1 the vector form is a learned bias of (q, q'), which can also absorb friction.
- **The Gaussian.** "Radiuses fixed at 2" is read as ``xi_i(z) = exp(-|z - c_i|^2 /
  width^2)``, no factor 2: the form of the Ge-Lee-Harris line of work and of its common
  reproductions (``exp(-|x - c|^2 / b^2)``). The other reading, ``exp(-|z - c|^2 / (2 w^2))``,
  is ``width = 2 sqrt(2)`` here.
- **The inputs.** xi takes all n joint angles, eta the n angles and n rates, zeta the a previous
  applied commands (after saturation and filter), a active angles and a active rates. Each is
  scaled by :attr:`AnnConfig.input_scale` so that the centres in [-1, 1] cover the motion.
- **The centres.** 256 nodes per network, spread over [centre_low, centre_high]^d: a full grid
  where 256 is a d-th power (16^2 for xi, 4^4 for eta on the 2-link arm), else a seeded random
  Latin hypercube (zeta: d = 3), whose 256 levels per dimension include both ends.
- **The robust term** ``k_s sgn(r)`` of Ge et al. is not in eq. (37) and is left out.
- **Integration.** Explicit Euler at the control period: tau^_c uses W(t_k), then
  ``W(t_k + dt) = W(t_k) + dt W'(t_k)``. The weights start (and :meth:`reset` returns them) at
  zero, as in Ge et al., so the first steps are the PD-like ``chi r`` alone.

Hot path: one (768, 11) matrix-vector product, one exp over the 768 stacked features and a few
numpy vector operations, about 50 us a step for the 2-link arm (the fuzzy MTEJ step: about 20 us).
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace
import math
from typing import Any

from fmtej_controller.arm import PlanarArm
from fmtej_controller.laws import (actuate, check_transpose_arm, ControlConfigError,
                                   ControlOutput, INTERNAL_NAMES, low_pass_coefficient,
                                   measure_task, MeasurementError, Reference, task_error)
from fmtej_controller.parameters import described
import numpy as np
import numpy.typing as npt

_NAN_INTERNALS = tuple(name for name in INTERNAL_NAMES
                       if name not in ('e', 'de', 'tau_hat', 'ja_eff'))


@dataclass(frozen=True)
class AnnConfig:
    """
    Constants of the adaptive neural controller. Units: task in m, torques in N m, time s.

    Defaults are the paper's section-5 values where it gives one.

    :param nodes: RBF nodes per network (paper: 256).
    :param centre_low: lower end of the centre range in every scaled input (paper: -1).
    :param centre_high: upper end of the centre range (paper: 1).
    :param width: Gaussian width (paper: 2) in scaled input units; the basis is
        ``exp(-|z - c|^2 / width^2)`` (Ge et al.'s form; the paper says only "radius 2").
    :param lam: Lambda of eqs. (34, 35) (1/s), paper 3.
    :param chi: chi of eq. (37), the gain on r (N s/m), paper 20.
    :param gamma: Gamma of eq. (38), learning rate of W_H (paper 0.0005); 0 freezes W_H.
    :param q_rate: Q of eq. (38), learning rate of W_C (paper 0.001); 0 freezes W_C.
    :param n_rate: N of eq. (38), learning rate of W_tau (paper 0.001); 0 freezes W_tau.
    :param centres: ``'grid'``: a full grid in each network whose input dimension d has
        ``nodes = k^d`` (16^2, 4^4 for 256 nodes), a seeded random Latin hypercube otherwise;
        ``'random'``: a seeded random Latin hypercube in every network. A Latin hypercube puts
        its ``nodes`` levels per dimension on an even grid from centre_low to centre_high, each
        level used once, in a random order per dimension.
    :param seed: seed of the Latin hypercubes (network i uses ``default_rng([seed, i])``).
    :param input_scale: (angle rad, rate rad/s, torque N m) that map the network inputs to
        about [-1, 1]: angles / pi, rates / 2 rad/s (case 2 on the Table-5 arm peaks near
        1 rad/s), torques / 0.5 N m (the paper's torque limit, fixed here so that changing
        torque_limit does not move the networks' inputs). Inputs are not clipped; outside the
        centre range the Gaussians fade smoothly. (1, 1, 1) feeds raw SI values.
    :param coriolis_form: ``'vector'`` (eqs. 37, 38 as printed: ``W_C^T eta``) or
        ``'matrix'`` (Ge et al.: ``W_C^T eta x_r'`` and ``W_C' = Q eta x_r' r``).
    :param torque_limit: symmetric limit on each active joint's command (N m); inf for none.
    :param filter_cutoff_hz: first-order low-pass on the joint command (Hz); 0 turns it off.
    :param jacobian: ``'model'`` (eq. 5 with the arm's masses) or ``'mass_free'``.
    :param ja_min: below this |det Ja~| (m for one task coordinate) the weight updates freeze.
    :param dt: control period (s), also the Euler step of eq. (38).
    """

    nodes: int = 256
    centre_low: float = -1.0
    centre_high: float = 1.0
    width: float = 2.0
    lam: float = 3.0
    chi: float = 20.0
    gamma: float = 0.0005
    q_rate: float = 0.001
    n_rate: float = 0.001
    centres: str = 'grid'
    seed: int = 0
    input_scale: tuple = (math.pi, 2.0, 0.5)
    coriolis_form: str = 'vector'
    torque_limit: float = described(0.5, 'command saturation', unit='N m', low=1e-3,
                                    high=10.0, parameter='torque_limit_nm')
    filter_cutoff_hz: float = 100.0
    jacobian: str = 'model'
    ja_min: float = described(0.01, '|Ja~| below which the weight updates freeze', unit='m',
                              low=0.0, high=1.0, parameter='ja_min_m')
    dt: float = 0.001

    def __post_init__(self):
        if isinstance(self.nodes, bool) or not isinstance(self.nodes, int) or self.nodes < 2:
            raise ControlConfigError(f'nodes must be an integer >= 2 (paper: 256), '
                                     f'got {self.nodes!r}')
        numbers = {'centre_low': self.centre_low, 'centre_high': self.centre_high,
                   'width': self.width, 'lam': self.lam, 'chi': self.chi, 'gamma': self.gamma,
                   'q_rate': self.q_rate, 'n_rate': self.n_rate,
                   'filter_cutoff_hz': self.filter_cutoff_hz, 'ja_min': self.ja_min,
                   'dt': self.dt}
        for name, value in numbers.items():
            if not _finite(value):
                raise ControlConfigError(f'{name} must be a finite number, got {value!r}')
        for name in ('lam', 'chi', 'gamma', 'q_rate', 'n_rate', 'filter_cutoff_hz', 'ja_min'):
            if numbers[name] < 0:
                raise ControlConfigError(f'{name} must be >= 0, got {numbers[name]!r}')
        if not self.centre_low < self.centre_high:
            raise ControlConfigError('centre_low must be below centre_high (paper: -1 and 1)')
        if self.width <= 0 or self.dt <= 0:
            raise ControlConfigError('width and dt must be > 0')
        if self.lam == 0 or self.chi == 0:
            raise ControlConfigError('lam and chi must be > 0 (eqs. 35, 37 need them positive '
                                     'definite; paper: 3 and 20)')
        if self.centres not in ('grid', 'random'):
            raise ControlConfigError("centres must be 'grid' or 'random'")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ControlConfigError(f'seed must be an integer >= 0, got {self.seed!r}')
        scale = tuple(self.input_scale) if isinstance(self.input_scale, (tuple, list)) else ()
        if len(scale) != 3 or not all(_finite(v) and v > 0 for v in scale):
            raise ControlConfigError('input_scale must be three finite numbers > 0: '
                                     '(angle rad, rate rad/s, torque N m)')
        object.__setattr__(self, 'input_scale', tuple(float(v) for v in scale))
        if self.coriolis_form not in ('vector', 'matrix'):
            raise ControlConfigError("coriolis_form must be 'vector' (eq. 37 as printed) or "
                                     "'matrix' (Ge et al.: times x_r')")
        if not self.torque_limit > 0:
            raise ControlConfigError('torque_limit must be > 0 (use inf for no limit)')
        if self.jacobian not in ('model', 'mass_free'):
            raise ControlConfigError("jacobian must be 'model' or 'mass_free'")
        if self.filter_cutoff_hz * self.dt >= 0.5 and self.filter_cutoff_hz > 0:
            raise ControlConfigError('filter_cutoff_hz must be below the Nyquist rate 1/(2 dt)')


def _finite(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isfinite(value)


def ann_config(**overrides: Any) -> AnnConfig:
    """
    Return the paper's section-5 configuration of the neural controller.

    With field overrides.
    """
    return AnnConfig(**overrides)


# --- the networks -----------------------------------------------------------------------------

def rbf_centres(dim: int, nodes: int, low: float, high: float, layout: str,
                seed: int | Sequence[int] | np.random.SeedSequence | np.random.BitGenerator
                | np.random.Generator | None) -> np.ndarray:
    """
    Centres of one network: (nodes, dim) array in [low, high]^dim, each dimension spanning it.

    :param layout: ``'grid'`` (a full grid if ``nodes = k^dim``, else as ``'random'``) or
        ``'random'`` (a Latin hypercube: the ``nodes`` levels of ``linspace(low, high)`` in
        each dimension, each used once, in an order drawn from ``default_rng(seed)``).
    :param seed: anything :func:`numpy.random.default_rng` accepts (the controller passes
        ``[config.seed, network index]``).
    """
    k = round(nodes ** (1.0 / dim))
    if layout == 'grid' and k ** dim == nodes:
        axes = np.meshgrid(*[np.linspace(low, high, k)] * dim, indexing='ij')
        return np.stack([axis.ravel() for axis in axes], axis=1)
    rng = np.random.default_rng(seed)
    levels = np.linspace(low, high, nodes)
    return np.stack([rng.permutation(levels) for _ in range(dim)], axis=1)


def gaussian_features(z: npt.ArrayLike, centres: npt.ArrayLike, width: float) -> np.ndarray:
    """
    Gaussian basis ``exp(-|z - c_i|^2 / width^2)`` of each centre (the xi, eta, zeta of 37).

    :param z: scaled input, shape (d,); ``centres`` shape (nodes, d); ``width`` > 0.
    :returns: shape (nodes,), each in (0, 1].
    """
    d = np.asarray(centres) - np.asarray(z, dtype=float)
    return np.exp(-np.einsum('ij,ij->i', d, d) / width ** 2)


class FeatureMap:
    """
    The three networks' bases at once: ``exp(P u)`` with ``u = (s, s*s, 1)``.

    ``s = (q, q', tau)`` is the raw measurement (2n + a values, rad, rad/s, N m). Each network
    k sees the scaled inputs ``z_k = sigma_k * s[sel_k]``, and ``|z_k - c|^2 / width^2`` is
    linear in u, so one (3 nodes, 2 (2n + a) + 1) matrix-vector product and one exp give all
    three bases with the numbers of :func:`gaussian_features`.

    :param selections: per network, the indices into s of its inputs.
    :param scales: per network, the factor sigma of each input (1/rad, s/rad, 1/(N m)).
    :param centres: per network, a (nodes, d_k) array.
    :param width: Gaussian width (scaled input units).
    :param size: length of s.
    """

    def __init__(self, selections: Sequence[Sequence[int]], scales: Sequence[Sequence[float]],
                 centres: Sequence[np.ndarray], width: float, size: int) -> None:
        inv = 1.0 / float(width) ** 2
        rows = []
        for sel, sigma, cen in zip(selections, scales, centres):
            block = np.zeros((len(cen), 2 * size + 1))
            for j, (idx, sig) in enumerate(zip(sel, sigma)):
                block[:, idx] += 2.0 * inv * sig * cen[:, j]
                block[:, size + idx] -= inv * sig * sig
            block[:, -1] = -inv * np.einsum('ij,ij->i', cen, cen)
            rows.append(block)
        self.matrix = np.vstack(rows)
        self.bounds = np.cumsum([0] + [len(c) for c in centres])
        self.size = size

    def __call__(self, s: list[float], out: np.ndarray | None = None) -> np.ndarray:
        """All features, shape (sum of nodes,), for the raw measurement s (a list)."""
        u = np.array(s + [v * v for v in s] + [1.0])
        if out is None:
            return np.exp(self.matrix @ u)
        return np.exp(np.matmul(self.matrix, u, out=out), out=out)

    def split(self, phi: np.ndarray) -> tuple[np.ndarray, ...]:
        """(xi, eta, zeta) views of the stacked features."""
        b = self.bounds
        return tuple(phi[b[k]:b[k + 1]] for k in range(len(b) - 1))


class AdaptiveNeuralController:
    """
    The section-5 adaptive RBF controller (eqs. 33-38) behind the paper laws' interface.

    :meth:`compute` runs the same pipeline as :class:`fmtej_controller.laws.TaskSpaceController`
    (measure the task, effective Jacobian, task force, eq. 6, saturation, filter) with the task
    force of eq. (37) and the weight updates of eq. (38), so ``run_closed_loop``, the plant node
    and the rig can run it unchanged.

    Eq. (37) is linear in the weights, ``tau^_c,k = Y . W[:, k] + chi r_k``, with the regressor
    ``Y = (xi (x) x_r'', eta [(x) x_r'], zeta)``, and eq. (38) is ``W' = R Y r^T`` with
    R = Gamma, Q, N on the three blocks: one weight array serves all three networks
    (:attr:`weights`; :meth:`network_weights` gives W_H, W_C, W_tau).
    """

    def __init__(self, arm: PlanarArm, config: AnnConfig | None = None) -> None:
        if config is None:
            config = AnnConfig()
        check_transpose_arm(arm, config.jacobian)
        self.arm = arm
        self.config = config
        n, m, a = arm.n, arm.m, arm.a
        act = list(arm.active)
        angle, rate, torque = config.input_scale
        # s = (q, q', tau_prev): xi(q), eta(q, q'), zeta(tau, qa, qa').
        selections = (list(range(n)), list(range(2 * n)),
                      [2 * n + j for j in range(a)] + act + [n + j for j in act])
        scales = ([1.0 / angle] * n, [1.0 / angle] * n + [1.0 / rate] * n,
                  [1.0 / torque] * a + [1.0 / angle] * a + [1.0 / rate] * a)
        self.centres = tuple(
            rbf_centres(len(sel), config.nodes, config.centre_low, config.centre_high,
                        config.centres, [config.seed, k]) for k, sel in enumerate(selections))
        self.scales = tuple(np.array(s) for s in scales)
        self.selections = selections
        self._map = FeatureMap(selections, scales, self.centres, config.width, 2 * n + a)
        nodes = config.nodes
        self._c_matrix = config.coriolis_form == 'matrix'
        # Regressor blocks (rows of W): H^ is m x m (node i, column l at row i m + l), the
        # matrix-form C^ likewise, the vector-form C^ and Delta tau^ one row per node.
        widths = (m, m if self._c_matrix else 1, 1)
        self._rows = tuple(nodes * w for w in widths)
        edges = np.cumsum((0,) + self._rows)
        self._edges = edges
        self._Y = np.zeros(edges[-1])
        self._views = tuple(self._Y[edges[k]:edges[k + 1]].reshape(nodes, widths[k])
                            for k in range(3))
        # With one task coordinate every block has one row per node: the regressor is the
        # stacked features with the H (and matrix-C) block scaled, so the exp writes into it.
        self._phi = self._Y if m == 1 else np.zeros(3 * nodes)
        self._bases = self._map.split(self._phi)
        self._rate_dt = np.concatenate([np.full(rows, rate * config.dt) for rows, rate in
                                        zip(self._rows, (config.gamma, config.q_rate,
                                                         config.n_rate))])
        self._step = np.zeros(edges[-1])
        self._learns = bool(np.any(self._rate_dt))
        self._alpha = low_pass_coefficient(config.filter_cutoff_hz, config.dt)
        self.weights = np.zeros((edges[-1], m))
        self._w0 = self.weights[:, 0]     # a contiguous view when m = 1
        self.reset()

    @property
    def name(self) -> str:
        return 'ann'

    def with_config(self, **changes: Any) -> 'AdaptiveNeuralController':
        """Return a new controller for the same arm with some configuration fields changed."""
        return AdaptiveNeuralController(self.arm, replace(self.config, **changes))

    def reset(self) -> None:
        """Weights back to zero (their initial value, as in Ge et al.) and the filter cleared."""
        self.weights.fill(0.0)
        self._filtered = [0.0] * self.arm.a

    def network_weights(self) -> tuple[np.ndarray, ...]:
        """
        Return the network weights as (W_H, W_C, W_tau) views.

        W_H (nodes, m, m) with W_H[i, l, k] the weight of node i on x_r''_l in task force k; W_C
        (nodes, m, m) likewise on x_r'_l (matrix form) or (nodes, 1, m) (vector form); W_tau
        (nodes, 1, m).
        """
        nodes, m = self.config.nodes, self.arm.m
        e = self._edges
        return tuple(self.weights[e[k]:e[k + 1]].reshape(nodes, -1, m) for k in range(3))

    def weight_norms(self) -> tuple[float, ...]:
        """Frobenius norms of (W_H, W_C, W_tau)."""
        sq = np.add.reduceat((self.weights * self.weights).sum(axis=1), self._edges[:-1])
        return tuple(float(v) for v in np.sqrt(sq))

    def features(self, q: Sequence[float], qd: Sequence[float],
                 tau_prev: Sequence[float]) -> tuple[np.ndarray, ...]:
        """
        Return the basis vectors (xi, eta, zeta) of eqs. (37, 38).

        (xi, eta, zeta) at joint angles q, rates qd (n values) and applied command tau_prev (a
        values), each shape (nodes,): the basis vectors of eqs. (37, 38).
        """
        s = [float(v) for v in list(q) + list(qd) + list(tau_prev)]
        return tuple(f.copy() for f in self._map.split(self._map(s)))

    def compute(self, q: Sequence[float], qd: Sequence[float], reference: Reference,
                dt: float | None = None) -> ControlOutput:
        """
        One control step: eqs. (33)-(38), then eq. (6), saturation and filter.

        :param q: measured joint angles, n values (rad), active and passive.
        :param qd: measured joint rates, n values (rad/s).
        :param reference: (x_d, x_d', x_d'') each m values (m, m/s, m/s^2).
        :param dt: time since the previous step (s), the Euler step of eq. (38) and the
            filter's; ``None`` is the configured period (as in the paper laws' ``compute``).
        :returns: :class:`fmtej_controller.laws.ControlOutput`; internals hold e, e', tau^ and
            det Ja~ under :data:`INTERNAL_NAMES` (NaN for the paper laws' fuzzy, integral and
            kt terms, and for e'', which this law does not estimate). The weights are
            :attr:`weights` (:meth:`weight_norms` for their size); they are not copied into
            every step's output, which would cost more than the step itself.
        :raises MeasurementError: for a wrong length or a non-finite value.

        While |det Ja~| < ja_min the task cannot move, r does not shrink, and eq. (38) would
        wind the weights up as the paper laws' integral would; there the weights hold, the
        bounded transpose torque of eq. (37) is still applied, and ``degenerate`` is reported.
        """
        arm, cfg = self.arm, self.config
        m = arm.m
        q, qd, xs, J, ja, det = measure_task(arm, cfg.jacobian, q, qd)
        degenerate = abs(det) < cfg.ja_min
        x_d, xd_d, xdd_d = reference
        e, de = task_error(x_d, xd_d, xs, J, qd)                                    # (33)
        lam = cfg.lam
        r = [de[i] + lam * e[i] for i in range(m)]                                   # (35)
        xr_dd = [xdd_d[i] + lam * de[i] for i in range(m)]
        # zeta sees the command applied in the previous period (the paper's tau).
        self._map(q + qd + self._filtered, out=self._phi)
        xi, eta, zeta = self._bases
        y_h, y_c, y_t = self._views
        if m == 1:                        # the features already sit in the regressor
            xi *= xr_dd[0]
            if self._c_matrix:
                eta *= xd_d[0] + lam * e[0]                                          # (34)
        else:
            np.multiply(xi[:, None], xr_dd, out=y_h)
            if self._c_matrix:
                np.multiply(eta[:, None], [xd_d[i] + lam * e[i] for i in range(m)], out=y_c)
            else:
                y_c[:, 0] = eta
            y_t[:, 0] = zeta
        Y, W, chi = self._Y, self.weights, cfg.chi
        tau_hat = [f + chi * r[i] for i, f in enumerate((Y @ W).tolist())]          # (37)
        scale, alpha = 1.0, self._alpha
        if dt is not None and abs(dt - cfg.dt) > 1e-6 * cfg.dt:
            if not dt > 0.0:
                raise MeasurementError(f'the step needs dt > 0, got {dt}')
            scale, alpha = dt / cfg.dt, low_pass_coefficient(cfg.filter_cutoff_hz, dt)
        tau, tau_raw = actuate(ja, tau_hat, cfg.torque_limit, alpha, self._filtered)

        status = ''
        if degenerate:
            status = (f'|det Ja~| = {abs(det):.3g} below ja_min = {cfg.ja_min:g}: the task '
                      'coordinate cannot be moved here; weight updates frozen')
        elif self._learns:                                          # (38), explicit Euler
            step = np.multiply(self._rate_dt, Y, out=self._step)
            if scale != 1.0:
                step *= scale
            if m == 1:
                step *= r[0]
                self._w0 += step
            else:
                W += np.multiply.outer(step, r)
        nan = [math.nan] * m
        internals = {name: nan for name in _NAN_INTERNALS}
        internals.update(e=e, de=de, tau_hat=tau_hat, ja_eff=[det] * m)
        return ControlOutput(tau, tau_raw, internals, degenerate, status, list(xs), list(x_d))


def make_ann_controller(arm: PlanarArm, **overrides: Any) -> AdaptiveNeuralController:
    """
    Return an :class:`AdaptiveNeuralController`.

    It has the paper's section-5 constants and overrides.
    """
    return AdaptiveNeuralController(arm, ann_config(**overrides))
