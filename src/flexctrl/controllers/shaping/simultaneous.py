r"""Simultaneous multi-mode ZV-family design: the shortest non-negative shaper with zero vibration.

For modes :math:`(r_j, \zeta_j)` (frequencies relative to the lowest one) the ZV, ZVD and ZVDD
conditions of every mode are imposed jointly (Singhose, Crain & Seering 1997):

.. math:: \sum_k A_k\, (\theta_k/s)^q\, e^{(\zeta_j r_j + i r_j\sqrt{1-\zeta_j^2})\,\theta_k} = 0
    \qquad (q = 0 \dots \text{order}),

real and imaginary parts, with :math:`s` the convolved shaper's duration scaling the moments.

Conditioning. The conditions are homogeneous in the amplitudes, so they are solved for scaled
amplitudes :math:`B_k = A_k e^{\sigma\theta_k}` normalised by :math:`\sum_k B_k = 1`, with
:math:`\sigma` the mid-range of the decay rates :math:`\zeta_j r_j`, and each mode's rows divided
by their largest entry; :math:`A_k \propto B_k e^{-\sigma\theta_k}` at the end. For one mode the
terms :math:`B_k e^{(\zeta r - \sigma)\theta_k}` of the optimum are then all of one size (for ZV
both are :math:`1/2`), whereas in the amplitudes :math:`A_k` they span :math:`e^{-\zeta r\theta_N}`
(:math:`10^{-9}` for ZVDD at :math:`\zeta = 0.9`, :math:`10^{-10}` for ZV at 0.99), below the LP
solver's tolerances: that is why designs in :math:`A_k` failed for heavily damped modes.
With several modes whose decay rates differ the spread cannot be scaled away: the row entries
span :math:`e^{D}` with :math:`D = \tfrac12(\max_j \zeta_j\omega_j - \min_j \zeta_j\omega_j)\,T_{conv}`
(:math:`T_{conv}` [s] the convolved shaper's duration). Designs verify up to :math:`D \approx 21`
(probed over ZV/ZVD/ZVDD, damping 0.9-0.995 against an undamped mode) and fail beyond;
:func:`_check_decay_spread` refuses :math:`D >` :data:`MAX_DECAY_SPREAD` up front.

Data flow in nondimensional time :math:`\theta = \omega_{ref} t`:

1. :func:`_shortest_zero_grid`: equality-constrained feasibility LPs on a uniform grid of 1/60
   of the shortest damped period, the shortest feasible grid found by bisection below the
   convolution's duration (a known feasible shaper);
2. :func:`_projected`: vanishing impulses dropped and the scaled amplitudes projected onto the
   equalities (minimum-norm least squares) until they hold to 1e-11;
3. :func:`_polish_zero`: SLSQP over continuous times and scaled amplitudes minimising the
   duration, kept only if it is no longer and verifies like the LP solution.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize

from flexctrl.errors import ParameterError, SolverError

from .kernel import _bisect_feasible, _cluster, _delta_chain
from .validation import _TWO_PI

__all__ = ["MAX_DECAY_SPREAD"]

#: Largest spread D of the modes' decay over the convolved duration (module docs) that
#: ``method="simultaneous"`` accepts for the ZV family; e^18 = 7e7 keeps a margin to the e^21
#: where the LPs stop verifying.
MAX_DECAY_SPREAD = 18.0


def _check_decay_spread(kind: str, omegas: list[float], zetas: list[float],
                        conv_duration: float) -> None:
    """Refuse modes whose decay rates differ too much for the joint zero-vibration LP."""
    rates = [z * w for w, z in zip(omegas, zetas)]
    spread = 0.5 * (max(rates) - min(rates)) * conv_duration
    if spread > MAX_DECAY_SPREAD:
        raise ParameterError(
            f"method='simultaneous' cannot design a {kind!r} shaper for these modes: their decay "
            f"rates zeta*omega run from {min(rates):.4g} to {max(rates):.4g} 1/s, a spread "
            f"D = (max - min)/2 * T_conv = {spread:.3g} over the convolved duration T_conv = "
            f"{conv_duration:.4g} s, above the {MAX_DECAY_SPREAD:g} the linear programs resolve "
            f"(their terms would span e^D). Use method='convolve' (exact at any damping) or leave "
            f"the heavily damped mode out of the shaped modes"
        )


@dataclass(frozen=True)
class _ZeroConditions:
    """The zero-vibration equalities up to derivative ``order`` in scaled amplitudes B (module docs).

    Mode j enters through its exponent ``lam[j] = zeta_j r_j - sigma + i r_j sqrt(1 - zeta_j^2)``
    and its row scale ``exp(-rho[j])`` (largest entry 1 on ``[0, upper]``); ``scale`` is the
    moment scale s.
    """

    lam: np.ndarray
    rho: np.ndarray
    sigma: float
    order: int
    scale: float

    @classmethod
    def build(cls, r: np.ndarray, z: np.ndarray, order: int, upper: float) -> "_ZeroConditions":
        rate = z * r
        sigma = 0.5 * float(rate.min() + rate.max())
        lam = (rate - sigma) + 1j * r * np.sqrt(1 - z * z)
        return cls(lam, np.maximum(lam.real, 0.0) * upper, sigma, order, upper)

    def _terms(self, theta: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore", under="ignore"):
            return np.exp(self.lam[:, None] * theta - self.rho[:, None])

    def rows(self, theta: np.ndarray) -> np.ndarray:
        """Equality matrix on impulse times ``theta``: the unit sum, then Re/Im per moment."""
        e = self._terms(theta)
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
        """Non-negative scaled amplitudes on ``theta`` meeting the equalities (HiGHS), or None."""
        mat, b = self.rhs(theta)
        res = linprog(np.zeros(theta.size), A_eq=mat, b_eq=b, bounds=[(0.0, None)] * theta.size,
                      method="highs")
        return None if res.status != 0 else np.clip(res.x, 0.0, None)

    def project(self, theta: np.ndarray, b_amps: np.ndarray) -> np.ndarray:
        """Minimum-norm correction of the scaled amplitudes onto the equality constraints."""
        mat, b = self.rhs(theta)
        for _ in range(3):
            b_amps = b_amps + np.linalg.lstsq(mat, b - mat @ b_amps, rcond=None)[0]
        return b_amps

    def residual(self, theta: np.ndarray, b_amps: np.ndarray) -> float:
        mat, b = self.rhs(theta)
        return float(np.max(np.abs(mat @ b_amps - b)))

    def amplitudes(self, theta: np.ndarray, b_amps: np.ndarray) -> np.ndarray:
        """The shaper's amplitudes A (sum 1) from scaled ones: A_k ~ B_k exp(-sigma theta_k)."""
        a = b_amps * np.exp(-self.sigma * theta)  # <= B: underflows only where the closed form would
        return a / a.sum()

    def eqs(self, y: np.ndarray, m: int) -> np.ndarray:
        """The equalities at x = [B (m), delta (m-1)] (theta = cumsum(delta))."""
        theta = np.concatenate([[0.0], np.cumsum(y[m:])])
        mat, b = self.rhs(theta)
        return mat @ y[:m] - b

    def eqs_jac(self, y: np.ndarray, m: int) -> np.ndarray:
        b_amps = y[:m]
        theta = np.concatenate([[0.0], np.cumsum(y[m:])])
        e = self._terms(theta)
        out = [np.concatenate([np.ones(m), np.zeros(m - 1)])[None, :]]
        for q in range(self.order + 1):
            p = (theta / self.scale) ** q
            dp = q * theta ** max(q - 1, 0) / self.scale**q if q > 0 else np.zeros_like(theta)
            d_theta = e * b_amps * (dp + p * self.lam[:, None])  # d/dtheta_k of the k-th term
            dg = np.hstack([e * p, _delta_chain(d_theta)])
            out += [dg.real, dg.imag]
        return np.vstack(out)


def _zero_design(modes: list[tuple[float, float]], order: int,
                 upper: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Shortest non-negative shaper with zero vibration (and derivatives up to ``order``).

    ``modes`` are (r, zeta) with r relative to omega_ref; ``upper`` is the nondimensional
    duration of a known feasible shaper (the convolution). Returns theta, amplitudes, info
    (``solution``, ``lp_duration_nondim``).
    """
    r = np.array([m[0] for m in modes])
    z = np.array([m[1] for m in modes])
    cond = _ZeroConditions.build(r, z, order, upper)
    r_top = float(np.max(r * np.sqrt(1 - z * z)))
    theta_grid, amps = _shortest_zero_grid(cond, _TWO_PI / r_top / 60.0, upper)
    th_lp, a_lp = _projected(cond, theta_grid, amps)
    best = (th_lp, a_lp, "linear programming on a time grid, amplitudes projected")
    polished = _polish_zero(cond, th_lp, a_lp, 0.05 * _TWO_PI / r_top)
    if polished is not None:
        best = (polished[0], polished[1],
                "LP on a time grid, polished with SLSQP, amplitudes projected")
    return best[0], cond.amplitudes(best[0], best[1]), {"solution": best[2],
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
    n_hi, amps_hi = _bisect_feasible(lp_n, n_lo, n_hi, amps_hi)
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
