"""
Effective Jacobian and effective inertia of an underactuated arm (paper eq. 5).

With the passive joints free (their torque is zero, eq. 2), the passive accelerations follow
from the active ones: ``qp'' = -Hpp^-1 (Hpa qa'' + Cp)``. Substituting into the task motion
``x' = Ja qa' + Jp qp'`` gives the effective Jacobian ``Ja~ = Ja - Jp Hpp^-1 Hpa`` and, in the
active rows of eq. (2), the effective inertia ``Haa~ = Haa - Hap Hpp^-1 Hpa``.

Hot-path functions take the per-joint lists of :mod:`fmtej_controller.arm`; the public ones take
numpy arrays (..., n) and return (..., m, a) and (..., a, a).
"""

from collections.abc import Sequence
import math

from fmtej_controller.arm import (dynamics_lists, joint_rows, JointValue, kinematics_lists,
                                  PlanarArm, solve_lists, stack_rows)
import numpy as np
import numpy.typing as npt


class EffectiveJacobianError(ValueError):
    """The requested form of the effective Jacobian does not apply to this arm."""


def effective_terms_lists(arm: PlanarArm, H: Sequence[JointValue],
                          J: Sequence[Sequence[JointValue]]
                          ) -> tuple[list[list[JointValue]], list[list[JointValue]]]:
    """
    Return (Ja~, Haa~) of eq. (5) from H (flat n*n) and task Jacobian rows J (m lists of n).

    Ja~ is a list of m rows of a entries; Haa~ a list of a rows of a entries.
    """
    n, act, pas = arm.n, arm.active, arm.passive
    if not pas:
        return ([[row[j] for j in act] for row in J],
                [[H[i * n + j] for j in act] for i in act])
    Hpp = [H[i * n + j] for i in pas for j in pas]
    # X = Hpp^-1 Hpa, one column per active joint: how the free passive joints react.
    X = [solve_lists(arm, Hpp, [H[i * n + j] for i in pas]) for j in act]
    Ja = [[row[j] - sum(row[p] * X[c][k] for k, p in enumerate(pas))
           for c, j in enumerate(act)] for row in J]
    Haa = [[H[i * n + j] - sum(H[i * n + p] * X[c][k] for k, p in enumerate(pas))
            for c, j in enumerate(act)] for i in act]
    return Ja, Haa


def effective_jacobian_mass_free_lists(arm: PlanarArm, q: Sequence[JointValue]
                                       ) -> list[list[JointValue]]:
    """
    Ja~ of eq. (5) for one passive, uniform last link, from link lengths alone.

    For a uniform slender last link (lc = l/2, I = m l^2/12) the ratio Hpa/Hpp is
    ``1 + sum_{j <= b < n-1} (3 l_b / (2 l_n)) cos(theta_n - theta_b)`` for active joint j:
    its mass cancels, which is the paper's "non-model-based" Jacobian (section 2).
    """
    n = arm.n
    if arm.passive != (n - 1,):
        raise EffectiveJacobianError(
            'the mass-free effective Jacobian needs exactly one passive joint, the last one; '
            "use jacobian='model' for this arm")
    _, _, jx, jy = kinematics_lists(arm, q)
    rows = (jx, jy)
    theta, acc = [], 0.0
    for qi in q:
        acc = acc + qi
        theta.append(acc)
    cos = math.cos if isinstance(q[0], float) else np.cos
    ln = arm.lengths[-1]
    out = []
    for r in arm.task_rows:
        row = rows[r]
        out_row = []
        for j in arm.active:
            ratio = 1.0
            for b in range(j, n - 1):
                ratio = ratio + 1.5 * arm.lengths[b] / ln * cos(theta[n - 1] - theta[b])
            out_row.append(row[j] - row[n - 1] * ratio)
        out.append(out_row)
    return out


def effective_jacobian(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """Model-based effective Jacobian Ja~ (..., m, a), eq. (5)."""
    qr = joint_rows(q)
    H, _ = dynamics_lists(arm, qr, [0.0 * v for v in qr])
    _, _, jx, jy = kinematics_lists(arm, qr)
    J = [(jx, jy)[i] for i in arm.task_rows]
    return stack_rows(effective_terms_lists(arm, H, J)[0])


def effective_inertia(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """Effective inertia Haa~ (..., a, a) of the active joints, eq. (5)."""
    qr = joint_rows(q)
    H, _ = dynamics_lists(arm, qr, [0.0 * v for v in qr])
    _, _, jx, jy = kinematics_lists(arm, qr)
    return stack_rows(effective_terms_lists(arm, H, [jx])[1])


def effective_jacobian_mass_free(arm: PlanarArm, q: npt.ArrayLike) -> np.ndarray:
    """Mass-free effective Jacobian Ja~ (..., m, a) for a uniform passive last link."""
    return stack_rows(effective_jacobian_mass_free_lists(arm, joint_rows(q)))


def task_space_inertia_lists(ja: Sequence[Sequence[float]], haa: Sequence[Sequence[float]]
                             ) -> list[list[float]]:
    """
    Task-space inertia ``H^ = Ja~^-T Haa~ Ja~^-1`` of eq. (8), for m = a.

    :param ja: Ja~ as m rows of a entries (m); ``haa``: Haa~ as a rows of a entries
        (kg m^2), both from :func:`effective_terms_lists`.
    :returns: H^ as m rows of m entries (kg); inf on the diagonal where Ja~ is singular (the
        task coordinate cannot be moved there: no finite force accelerates it).
    """
    m = len(ja)
    if m == 1:
        j = ja[0][0]
        return [[haa[0][0] / (j * j) if j != 0.0 else math.inf]]
    inv = _inverse(ja)
    if inv is None:
        return [[math.inf if r == c else 0.0 for c in range(m)] for r in range(m)]
    # H^ = inv^T Haa inv
    tmp = [[sum(haa[r][k] * inv[k][c] for k in range(m)) for c in range(m)] for r in range(m)]
    return [[sum(inv[k][r] * tmp[k][c] for k in range(m)) for c in range(m)] for r in range(m)]


def _inverse(a):
    """Inverse of a small square matrix (lists), or None when it is singular."""
    m = len(a)
    aug = [list(map(float, row)) + [1.0 if r == c else 0.0 for c in range(m)]
           for r, row in enumerate(a)]
    for c in range(m):
        p = max(range(c, m), key=lambda r: abs(aug[r][c]))
        if abs(aug[p][c]) < 1e-15:
            return None
        aug[c], aug[p] = aug[p], aug[c]
        piv = aug[c][c]
        aug[c] = [v / piv for v in aug[c]]
        for r in range(m):
            if r != c and aug[r][c] != 0.0:
                f = aug[r][c]
                aug[r] = [v - f * w for v, w in zip(aug[r], aug[c])]
    return [row[m:] for row in aug]
