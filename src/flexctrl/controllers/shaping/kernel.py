r"""The residual-vibration kernel every shaper computation shares, its gradient, and the designs' common steps.

For impulses :math:`A_k` at nondimensional times :math:`\theta_k` (ascending, last
:math:`\theta_N`) and a mode of relative frequency :math:`r` and damping ratio :math:`\zeta`,

.. math:: Z(r, \zeta) = \sum_k A_k\, e^{\zeta r (\theta_k - \theta_N)}\, e^{i r\sqrt{1-\zeta^2}\,\theta_k},

and the percentage residual vibration is :math:`V = |Z|` (Singer & Seering 1990, written with the
decay referred to the last impulse so that no exponential exceeds 1). The same kernel serves the
analysis of a shaper in seconds and rad/s (:math:`\theta = t`, :math:`r = \omega`) and the
numerical designs in nondimensional time :math:`\theta = \omega_{ref} t`,
:math:`r = \omega/\omega_{ref}`. The band and the simultaneous designs also share the merging of
adjacent impulses (:func:`_cluster`), the chain rule from impulse times to gaps
(:func:`_delta_chain`) and the bisection for the shortest feasible time grid
(:func:`_bisect_feasible`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__: list[str] = []


def _kernel(theta: np.ndarray, r: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """E[..., k] = exp(zeta r (theta_k - theta_N)) exp(i r sqrt(1 - zeta^2) theta_k).

    ``r`` and ``zeta`` broadcast against each other (any shape); the result has their shape plus
    a last axis of length ``theta.size``, so ``_kernel(theta, r, zeta) @ amplitudes`` is Z.
    """
    rr = r[..., None]
    zz = zeta[..., None]
    with np.errstate(over="ignore", under="ignore"):
        return np.exp(zz * rr * (theta - theta[-1])) * np.exp(1j * rr * np.sqrt(1 - zz * zz) * theta)


def _kernel_grad(x: np.ndarray, m: int, r: np.ndarray,
                 zeta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z_j = sum_k A_k E_jk and dZ_j/dx at x = [A (m), delta (m-1)] (theta = cumsum(delta))."""
    amps = x[:m]
    theta = np.concatenate([[0.0], np.cumsum(x[m:])])
    e = _kernel(theta, r, zeta)
    g = e @ amps
    s = (r * (zeta + 1j * np.sqrt(1 - zeta * zeta)))[:, None]
    dth = e * amps * s  # d/dtheta_k of the k-th term
    dth[:, -1] -= (r * zeta) * g  # the reference time theta_N moves every decay factor
    return g, np.hstack([e, _delta_chain(dth)])


def _delta_chain(d_theta: np.ndarray) -> np.ndarray:
    """Derivatives by the gaps delta_l from those by the times theta_k (theta_0 = 0 fixed).

    theta_k = sum_{l <= k} delta_l, so d/d delta_l = sum_{k >= l} d/d theta_k.
    """
    return np.cumsum(d_theta[:, ::-1], axis=1)[:, ::-1][:, 1:]


def _cluster(theta: np.ndarray, amps: np.ndarray, gap: float) -> tuple[np.ndarray, np.ndarray]:
    keep = amps > 1e-9
    theta, amps = theta[keep], amps[keep]
    out_t: list[float] = []
    out_a: list[float] = []
    gt, ga = [theta[0]], [amps[0]]
    for t, a in zip(theta[1:], amps[1:]):
        if t - gt[-1] < gap:
            gt.append(t)
            ga.append(a)
        else:
            out_t.append(float(np.dot(gt, ga) / sum(ga)))
            out_a.append(float(sum(ga)))
            gt, ga = [t], [a]
    out_t.append(float(np.dot(gt, ga) / sum(ga)))
    out_a.append(float(sum(ga)))
    th = np.array(out_t)
    th -= th[0]
    a = np.array(out_a)
    return th, a / a.sum()



def _bisect_feasible(lp_n: Callable[[int], np.ndarray | None], n_lo: int, n_hi: int,
                     amps_hi: np.ndarray) -> tuple[int, np.ndarray]:
    """Smallest grid length in (n_lo, n_hi] with a feasible LP, by bisection.

    ``lp_n(n)`` returns the amplitudes on an n-step grid or None; ``n_lo`` is infeasible (or 0)
    and ``n_hi`` feasible with amplitudes ``amps_hi``. Returns the length and its amplitudes.
    """
    while n_hi - n_lo > 1:
        mid = (n_lo + n_hi) // 2
        amps = lp_n(mid)
        if amps is None:
            n_lo = mid
        else:
            n_hi, amps_hi = mid, amps
    return n_hi, amps_hi
