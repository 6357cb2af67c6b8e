r"""Band-limited shapers: the shortest non-negative shaper with :math:`V \le V_{tol}` on given bands.

Used for the specified-insensitivity kind ``"si"`` (Singhose, Seering & Singer 1996) and for
simultaneous multi-mode EI designs. Data flow, all in nondimensional time
:math:`\theta = \omega_{ref} t` with bands of relative frequency :math:`r = \omega/\omega_{ref}`:

1. :func:`_shortest_grid`: feasibility linear programs in the amplitudes (:func:`_band_lp`) on
   a uniform time grid of 1/16 of the shortest damped period; the shortest feasible grid is
   found by doubling and bisection.
2. :func:`_merge_and_polish`: clusters of adjacent impulses are merged (amplitudes re-solved by
   LP) and SLSQP (:func:`_band_polish`) minimises the duration over continuous times and
   amplitudes.
3. Only if that fails, :func:`_refined_grid`: the grid is refined 8x around the impulses found,
   the duration bisected as a continuous variable, and the polish repeated.

Every candidate is verified on a 6001-point grid per band (:class:`_BandGrids`); the shortest
verified one is kept. Designs are memoised (:data:`BAND_DESIGNS_CACHED` of them, least recently
used dropped first); :func:`~flexctrl.controllers.shaping.clear_shaper_caches` empties the cache.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize

from flexctrl.errors import SolverError

from .kernel import _bisect_feasible, _cluster, _kernel, _kernel_grad
from .validation import _TWO_PI

__all__ = ["BAND_DESIGNS_CACHED"]

_Bands = list[tuple[float, float, float]]  # (r_lo, r_hi, zeta) per band
_N_FINE, _N_CHECK = 400, 6001  # frequencies per band: polish exchange set, verification


def _band_lp(theta: np.ndarray, bands: list[tuple[float, float, float]], vtol: float,
             r_check: np.ndarray, z_check: np.ndarray) -> np.ndarray | None:
    r"""Feasibility LP in the amplitudes on fixed impulse times ``theta`` (ascending, 0 first).

    Constraints: A >= 0, sum A = 1, the last amplitude >= 1e-6 (so the decay reference
    :math:`t_N` is ``theta[-1]``) and :math:`|Z(r)| \le V_{tol}`, with the disc replaced by
    the inscribed regular 24-gon (conservative by at most 0.86 %, removed again by the
    polishing step) on a grid of 16 points per period of the highest harmonic; check
    frequencies where the solution still exceeds ``vtol`` get their 24-gon too and the LP is
    solved again. All constraints are inner approximations, so a returned solution is
    feasible; None means the (slightly conservative) LP is infeasible or not verified within
    20 rounds (the caller then treats the grid as infeasible, which only lengthens it).
    """
    n = theta.size
    per_band = [max(30, int(math.ceil(16 * (hi - lo) * theta[-1] / _TWO_PI)))
                for lo, hi, _ in bands]
    r_grid = np.concatenate([np.linspace(lo, hi, k) for (lo, hi, _), k in zip(bands, per_band)])
    z_grid = np.concatenate([np.full(k, z) for (_, _, z), k in zip(bands, per_band)])
    n_dir = 24
    phis = np.exp(-1j * np.arange(n_dir) * (_TWO_PI / n_dir))
    bound = vtol * math.cos(math.pi / n_dir) * (1.0 - 1e-4)
    e_check = _kernel(theta, r_check, z_check)
    a_ub = np.real(phis[:, None, None] * _kernel(theta, r_grid, z_grid)[None]).reshape(-1, n)
    for _ in range(20):
        res = linprog(np.zeros(n), A_ub=a_ub, b_ub=np.full(a_ub.shape[0], bound),
                      A_eq=np.ones((1, n)), b_eq=[1.0],
                      bounds=[(0.0, None)] * (n - 1) + [(1e-6, None)], method="highs")
        if res.status != 0:
            return None
        amps = np.clip(res.x, 0.0, None)
        amps /= amps.sum()
        mag = np.abs(e_check @ amps)
        if np.max(mag) <= vtol * (1.0 - 1e-6):
            return amps
        over = mag > vtol * (1.0 - 1e-6)
        peak = over & (mag >= np.roll(mag, 1)) & (mag >= np.roll(mag, -1))
        bad = np.nonzero(peak if np.any(peak) else over)[0]
        a_ub = np.vstack([a_ub, np.real(phis[:, None, None] * e_check[bad][None]).reshape(-1, n)])
    return None


@dataclass(frozen=True)
class _BandGrids:
    """The frequency grids of one band design: ``fine`` (polish) and ``check`` (verification)."""

    bands: _Bands
    vtol: float
    r_fine: np.ndarray
    z_fine: np.ndarray
    seg: np.ndarray  # band segments of the fine grid: band b is r_fine[seg[b]:seg[b + 1]]
    r_check: np.ndarray
    z_check: np.ndarray

    @classmethod
    def build(cls, bands: _Bands, vtol: float) -> "_BandGrids":
        def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
            return (np.concatenate([np.linspace(lo, hi, n) for lo, hi, _ in bands]),
                    np.concatenate([np.full(n, z) for _, _, z in bands]))

        r_fine, z_fine = grid(_N_FINE)
        r_check, z_check = grid(_N_CHECK)
        return cls(bands, vtol, r_fine, z_fine, np.arange(len(bands) + 1) * _N_FINE,
                   r_check, z_check)

    def lp(self, theta: np.ndarray) -> np.ndarray | None:
        """Amplitudes on the impulse times ``theta`` from :func:`_band_lp`, or None."""
        return _band_lp(theta, self.bands, self.vtol, self.r_check, self.z_check)

    def max_v(self, th: np.ndarray, a: np.ndarray) -> float:
        return float(np.max(np.abs(_kernel(th, self.r_check, self.z_check) @ a)))

    def verified(self, th: np.ndarray, a: np.ndarray) -> bool:
        return bool(th.size >= 1 and th[0] == 0.0 and np.all(a >= 0)
                    and np.all(np.diff(th) > 0) and self.max_v(th, a) <= self.vtol)


_Candidate = tuple[np.ndarray, np.ndarray, str]  # theta, amplitudes, how it was obtained


def _band_design(bands: _Bands, vtol: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Shortest non-negative shaper with V <= vtol on every band (r_lo, r_hi, zeta).

    Steps 1-3 of the module docstring. Returns nondimensional theta (ascending,
    theta[0] = 0), amplitudes and info (``solution``, ``lp_duration_nondim``).
    """
    grids = _BandGrids.build(bands, vtol)
    r_top = max(hi * math.sqrt(1 - z * z) for _, hi, z in bands)
    r_low = min(lo * math.sqrt(1 - z * z) for lo, _, z in bands)
    dth = _TWO_PI / r_top / 16.0
    theta, amps = _shortest_grid(grids, dth, r_top, r_low)
    lp_duration = float(theta[-1])
    theta, amps = _drop_vanishing(theta, amps)
    if not grids.verified(theta, amps):  # pragma: no cover - _band_lp checks the same grid
        raise SolverError(
            f"the LP shaper failed verification on the check grid (max V = "
            f"{grids.max_v(theta, amps)!r}, vtol = {vtol!r})")
    best = _merge_and_polish(grids, (theta, amps, "LP on a uniform time grid"), theta, amps,
                             dth, "LP on a uniform time grid")
    if not best[2].endswith("SLSQP"):
        theta, amps = _refined_grid(grids, theta, amps, dth)
        if grids.verified(theta, amps) and theta[-1] < best[0][-1]:
            best = (theta, amps, "LP on a locally refined time grid")
        best = _merge_and_polish(grids, best, theta, amps, dth / 8.0,
                                 "LP on a locally refined time grid")
    return best[0], best[1], {"solution": best[2], "lp_duration_nondim": lp_duration}


def _drop_vanishing(theta: np.ndarray, amps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop impulses below 1e-10 (the last one stays: it fixes the duration), renormalise."""
    keep = amps > 1e-10
    keep[-1] = True
    return theta[keep] - theta[keep][0], amps[keep] / amps[keep].sum()


def _shortest_grid(grids: _BandGrids, dth: float, r_top: float,
                   r_low: float) -> tuple[np.ndarray, np.ndarray]:
    """Shortest feasible uniform grid of step ``dth``: exponential search, then bisection."""
    n_max = int(math.ceil(40 * _TWO_PI / r_low / dth))

    def lp_n(n: int) -> np.ndarray | None:
        return grids.lp(np.arange(n + 1) * dth)

    n_hi = max(2, int(math.ceil(0.5 * _TWO_PI / r_top / dth)))
    amps_hi = lp_n(n_hi)
    n_lo = 0
    while amps_hi is None:
        n_lo = n_hi
        n_hi *= 2
        if n_hi > n_max:
            raise SolverError(
                f"no shaper of duration <= 40 periods keeps V <= {grids.vtol} on the bands "
                f"{[(lo, hi) for lo, hi, _ in grids.bands]} (relative frequencies); narrow the "
                f"band or raise vtol"
            )
        amps_hi = lp_n(n_hi)
    n_hi, amps_hi = _bisect_feasible(lp_n, n_lo, n_hi, amps_hi)
    return np.arange(n_hi + 1) * dth, amps_hi


def _merge_and_polish(grids: _BandGrids, best: _Candidate, th: np.ndarray, a: np.ndarray,
                      step: float, label: str) -> _Candidate:
    """Merge impulses closer than 1.5 ``step`` (amplitudes re-solved by LP), polish with SLSQP.

    Returns the shortest verified of ``best``, the merged start and the polished shaper.
    """
    th_m, _ = _cluster(th, a, 1.5 * step)
    a_m = grids.lp(th_m) if th_m.size > 1 else None
    start = (th_m, a_m) if a_m is not None and grids.verified(th_m, a_m) else (th, a)
    if start[0][-1] < best[0][-1]:
        best = (start[0], start[1], label)
    if start[0].size > 16:  # SLSQP is dense: polish only shapers with few impulses
        return best
    out = _band_polish(start[0], start[1], grids, gap=1.5 * step)
    if out is not None and grids.verified(*out) and out[0][-1] <= best[0][-1]:
        best = (out[0], out[1], label + ", polished with SLSQP")
    return best


def _refined_grid(grids: _BandGrids, theta: np.ndarray, amps: np.ndarray,
                  dth: float) -> tuple[np.ndarray, np.ndarray]:
    """Refine the grid 8x (+-1 coarse step) around the support; bisect on the duration."""
    h = dth / 8.0
    support = theta[amps > 1e-9]
    base = np.unique(np.round((support[:, None] + np.arange(-8, 9)[None, :] * h).ravel() / h) * h)
    base = base[base >= 0.0]
    t_hi, t_lo = float(theta[-1]), max(float(theta[-1]) - 2.0 * dth, 0.0)
    best_grid = (theta, amps)
    for _ in range(6):
        t_mid = 0.5 * (t_lo + t_hi)
        grid = np.unique(np.concatenate([[0.0], base[base < t_mid - 0.5 * h], [t_mid]]))
        a_mid = grids.lp(grid)
        if a_mid is None:
            t_lo = t_mid
        else:
            t_hi, best_grid = t_mid, (grid, a_mid)
    return _drop_vanishing(*best_grid)


def _local_max_set(mag: np.ndarray, seg: np.ndarray, vtol: float) -> np.ndarray:
    """Indices of local maxima of ``mag`` above vtol/4 within each band segment, +-2 neighbours,
    plus the segment ends."""
    idx: set[int] = set()
    for lo, hi in zip(seg[:-1], seg[1:]):
        part = mag[lo:hi]
        idx.update((lo, hi - 1))
        inner = np.nonzero((part[1:-1] >= part[:-2]) & (part[1:-1] >= part[2:])
                           & (part[1:-1] > 0.25 * vtol))[0] + 1
        for k in inner:
            idx.update(range(lo + max(k - 2, 0), lo + min(k + 3, hi - lo)))
    return np.array(sorted(idx), dtype=int)



def _band_polish(theta: np.ndarray, amps: np.ndarray, grids: _BandGrids,
                 gap: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Minimise the duration over continuous times/amplitudes from a clustered LP start.

    SLSQP on x = [A (m), delta (m-1)] (theta = cumsum(delta)) minimising theta_N subject to
    ``|Z(r_j)|^2 <= vtol^2`` (scaled by 1/vtol^2) on an exchange set: the local maxima of
    ``|Z|`` on ``r_fine`` (with neighbours and band ends, ``seg`` marks the band segments)
    plus every check frequency found violated so far. After each round impulses closer than
    ``gap/100`` are merged and vanishing ones dropped; the result is checked on ``r_check``.
    Returns the shortest verified shaper or None.
    """
    vtol, r_fine, z_fine, seg = grids.vtol, grids.r_fine, grids.z_fine, grids.seg
    r_check, z_check = grids.r_check, grids.z_check
    th, a = _cluster(theta, amps, gap)
    bound = (1.0 - 1e-5) ** 2
    inv = 1.0 / vtol**2
    extra_r = np.zeros(0)
    extra_z = np.zeros(0)
    best: tuple[np.ndarray, np.ndarray] | None = None
    for _ in range(5):
        m = th.size
        if m < 2:
            break
        mag = np.abs(_kernel(th, r_fine, z_fine) @ a)
        act = _local_max_set(mag, seg, vtol)
        r_c = np.concatenate([r_fine[act], extra_r])
        z_c = np.concatenate([z_fine[act], extra_z])

        def cons(y: np.ndarray, m: int = m, r_c: np.ndarray = r_c,
                 z_c: np.ndarray = z_c) -> np.ndarray:
            g, _ = _kernel_grad(y, m, r_c, z_c)
            return bound - inv * np.abs(g) ** 2

        def cons_jac(y: np.ndarray, m: int = m, r_c: np.ndarray = r_c,
                     z_c: np.ndarray = z_c) -> np.ndarray:
            g, dg = _kernel_grad(y, m, r_c, z_c)
            return -2.0 * inv * np.real(np.conj(g)[:, None] * dg)

        cost = np.concatenate([np.zeros(m), np.ones(m - 1)])
        eq_jac = np.concatenate([np.ones(m), np.zeros(m - 1)])
        x = np.concatenate([a, np.diff(th)])
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            res = minimize(lambda y: float(cost @ y), x, jac=lambda y: cost, method="SLSQP",
                           bounds=[(0.0, 1.0)] * m + [(0.0, None)] * (m - 1),
                           constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac},
                                        {"type": "eq", "fun": lambda y: np.sum(y[:m]) - 1.0,
                                         "jac": lambda y: eq_jac}],
                           options={"maxiter": 100, "ftol": 1e-13})
        if not np.all(np.isfinite(res.x)):
            break
        a_new = np.clip(res.x[:m], 0.0, None)
        th_new = np.concatenate([[0.0], np.cumsum(np.clip(res.x[m:], 0.0, None))])
        th_new, a_new = _cluster(th_new, a_new, gap / 100.0)
        mag = np.abs(_kernel(th_new, r_check, z_check) @ a_new)
        if np.max(mag) <= vtol and th_new.size > 1 and np.all(np.diff(th_new) > 0):
            improved = best is None or th_new[-1] < best[0][-1] * (1 - 1e-5)
            if best is None or th_new[-1] < best[0][-1]:
                best = (th_new, a_new)
            if not improved or res.status != 9:
                break
        else:
            worst = np.nonzero(mag > vtol * (1 - 1e-6))[0]
            extra_r = np.concatenate([extra_r, r_check[worst]])
            extra_z = np.concatenate([extra_z, z_check[worst]])
        th, a = th_new, a_new
    return best


#: How many band designs :func:`_cached_band_design` keeps (least recently used dropped first).
#: A design takes 0.2-15 s and ~10 kB, so a program revisiting a few dozen bands stays fast.
BAND_DESIGNS_CACHED = 64


@functools.lru_cache(maxsize=BAND_DESIGNS_CACHED)
def _cached_band_design(bands: tuple[tuple[float, float, float], ...],
                        vtol: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """:func:`_band_design` memoised per (nondimensional bands, vtol); arrays read-only.

    Callers copy ``info`` before changing it (the cached dict is shared).
    """
    theta, amps, info = _band_design(list(bands), vtol)
    theta.setflags(write=False)
    amps.setflags(write=False)
    return theta, amps, info
