r"""Simultaneous multi-mode ZV-family design: the shortest non-negative shaper with zero vibration.

For modes :math:`(r_j, \zeta_j)` (frequencies relative to the lowest one) the ZV, ZVD and ZVDD
conditions of every mode are imposed jointly (Singhose, Crain & Seering 1997): with the kernel
:math:`E_{jk}` of :mod:`flexctrl.controllers.shaping.kernel`,

.. math:: \sum_k A_k = 1, \qquad \sum_k A_k (\theta_k/s)^q E_{jk} = 0 \quad (q = 0 \dots \text{order}),

real and imaginary parts, with :math:`s` the convolved shaper's duration scaling the moments.
Data flow in nondimensional time :math:`\theta = \omega_{ref} t`:

1. :func:`_shortest_zero_grid`: equality-constrained feasibility LPs in the amplitudes on a
   uniform grid of 1/60 of the shortest damped period, the shortest feasible grid found by
   bisection below the convolution's duration (a known feasible shaper);
2. :func:`_projected`: vanishing impulses dropped and the amplitudes projected onto the
   equalities (minimum-norm least squares) until they hold to 1e-11;
3. :func:`_polish_zero`: SLSQP over continuous times and amplitudes minimising the duration,
   kept only if it is no longer and verifies like the LP solution.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize

from flexctrl.errors import SolverError

from .kernel import _cluster, _kernel, _kernel_grad
from .validation import _TWO_PI

__all__: list[str] = []


@dataclass(frozen=True)
class _ZeroConditions:
    """The zero-vibration equalities of modes (r, z) up to derivative ``order``, moments scaled by ``scale``."""

    r: np.ndarray
    z: np.ndarray
    order: int
    scale: float

    def rows(self, theta: np.ndarray) -> np.ndarray:
        """Equality matrix on impulse times ``theta``: the unit sum, then Re/Im per moment."""
        e = _kernel(theta, self.r, self.z)
        blocks = [np.ones((1, theta.size))]
        for q in range(self.order + 1):
            g = e * (theta / self.scale) ** q
            blocks += [g.real, g.imag]
        return np.vstack(blocks)

    def rhs(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mat = self.rows(theta)
        b = np.zeros(mat.shape[0])
        b[0] = 1.0
        return mat, b

    def lp(self, theta: np.ndarray) -> np.ndarray | None:
        """Non-negative amplitudes on ``theta`` meeting the equalities (HiGHS), or None."""
        mat, b = self.rhs(theta)
        res = linprog(np.zeros(theta.size), A_eq=mat, b_eq=b, bounds=[(0.0, None)] * theta.size,
                      method="highs")
        return None if res.status != 0 else np.clip(res.x, 0.0, None)

    def project(self, theta: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Minimum-norm correction of the amplitudes onto the equality constraints."""
        mat, b = self.rhs(theta)
        for _ in range(3):
            a = a + np.linalg.lstsq(mat, b - mat @ a, rcond=None)[0]
        return a

    def residual(self, theta: np.ndarray, a: np.ndarray) -> float:
        mat, b = self.rhs(theta)
        return float(np.max(np.abs(mat @ a - b)))

    def eqs(self, y: np.ndarray, m: int) -> np.ndarray:
        """The equalities at x = [A (m), delta (m-1)] (theta = cumsum(delta))."""
        out = [np.sum(y[:m]) - 1.0]
        for q in range(self.order + 1):
            g, _ = _kernel_grad(y, m, self.r, self.z, q, self.scale)
            out += [g.real, g.imag]
        return np.concatenate([np.atleast_1d(o) for o in out])

    def eqs_jac(self, y: np.ndarray, m: int) -> np.ndarray:
        out = [np.concatenate([np.ones(m), np.zeros(m - 1)])[None, :]]
        for q in range(self.order + 1):
            _, dg = _kernel_grad(y, m, self.r, self.z, q, self.scale)
            out += [dg.real, dg.imag]
        return np.vstack(out)


def _zero_design(modes: list[tuple[float, float]], order: int,
                 upper: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Shortest non-negative shaper with zero vibration (and derivatives up to ``order``).

    ``modes`` are (r, zeta) with r relative to omega_ref; ``upper`` is the nondimensional
    duration of a known feasible shaper (the convolution). Returns theta, amplitudes, info
    (``solution``, ``lp_duration_nondim``).
    """
    cond = _ZeroConditions(np.array([m[0] for m in modes]), np.array([m[1] for m in modes]),
                           order, upper)
    r_top = float(np.max(cond.r * np.sqrt(1 - cond.z * cond.z)))
    theta_grid, amps = _shortest_zero_grid(cond, _TWO_PI / r_top / 60.0, upper)
    th_lp, a_lp = _projected(cond, theta_grid, amps)
    best = (th_lp, a_lp, "linear programming on a time grid, amplitudes projected")
    polished = _polish_zero(cond, th_lp, a_lp, 0.05 * _TWO_PI / r_top)
    if polished is not None:
        best = (polished[0], polished[1],
                "LP on a time grid, polished with SLSQP, amplitudes projected")
    return best[0], best[1] / best[1].sum(), {"solution": best[2],
                                              "lp_duration_nondim": float(th_lp[-1])}


def _shortest_zero_grid(cond: _ZeroConditions, dth: float,
                        upper: float) -> tuple[np.ndarray, np.ndarray]:
    """Shortest feasible uniform grid of step ``dth``, searched below ``upper`` by bisection."""
    def lp_n(n: int) -> np.ndarray | None:
        return cond.lp(np.arange(n + 1) * dth)

    n_hi = int(math.ceil(upper / dth)) + 2
    amps_hi = lp_n(n_hi)
    while amps_hi is None:
        n_hi = int(n_hi * 1.5) + 1
        if n_hi * dth > 4 * upper:  # pragma: no cover - the convolution is feasible
            raise SolverError("simultaneous design: no feasible grid shaper found")
        amps_hi = lp_n(n_hi)
    n_lo = 0
    while n_hi - n_lo > 1:
        mid = (n_lo + n_hi) // 2
        amps = lp_n(mid)
        if amps is None:
            n_lo = mid
        else:
            n_hi, amps_hi = mid, amps
    return np.arange(n_hi + 1) * dth, amps_hi


def _projected(cond: _ZeroConditions, theta: np.ndarray,
               amps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop vanishing impulses and project onto the equalities; SolverError if that fails."""
    th_lp, a_lp = theta, amps
    for _ in range(5):  # drop vanishing impulses, project, repeat if any went negative
        keep = a_lp > 1e-9
        th_lp, a_lp = th_lp[keep] - th_lp[keep][0], a_lp[keep]
        a_lp = cond.project(th_lp, a_lp)
        if np.all(a_lp > 0):
            break
    if not (np.all(a_lp > 0) and cond.residual(th_lp, a_lp) < 1e-11):  # pragma: no cover
        raise SolverError(
            f"simultaneous design: the LP solution failed verification (min amplitude "
            f"{np.min(a_lp)!r}, constraint residual {cond.residual(th_lp, a_lp)!r})")
    return th_lp, a_lp


def _polish_zero(cond: _ZeroConditions, th_lp: np.ndarray, a_lp: np.ndarray,
                 gap: float) -> tuple[np.ndarray, np.ndarray] | None:
    """SLSQP on continuous times (equalities, minimum duration) from the clustered LP shaper.

    Returns the polished shaper if it has positive amplitudes, meets the equalities to 1e-11
    and is no longer than the LP one, else None.
    """
    th0, a0 = _cluster(th_lp, a_lp, gap)
    m = th0.size
    if m < 2:
        return None
    x0 = np.concatenate([a0, np.diff(th0)])
    cost = np.concatenate([np.zeros(m), np.ones(m - 1)])
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = minimize(lambda y: float(cost @ y), x0, jac=lambda y: cost, method="SLSQP",
                       bounds=[(0.0, 1.0)] * m + [(1e-9, None)] * (m - 1),
                       constraints=[{"type": "eq", "fun": cond.eqs, "jac": cond.eqs_jac,
                                     "args": (m,)}],
                       options={"maxiter": 500, "ftol": 1e-14})
    if not np.all(np.isfinite(res.x)):
        return None
    a = res.x[:m]
    th = np.concatenate([[0.0], np.cumsum(res.x[m:])])
    keep = a > 1e-10
    keep[0] = True
    th, a = th[keep], a[keep]
    th = th - th[0]
    if not (th.size > 1 and np.all(np.diff(th) > 1e-9)):
        return None
    a = cond.project(th, a)
    if np.all(a > 0) and cond.residual(th, a) < 1e-11 and th[-1] <= th_lp[-1] * (1 + 1e-12):
        return th, a
    return None
