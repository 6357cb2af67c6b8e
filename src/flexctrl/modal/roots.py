"""Certified roots of the frequency equation: the wave numbers alpha_j (eq. 21).

Certification is by the Wittrick-Williams algorithm (Wittrick & Williams, Q. J. Mech. Appl. Math.
24, 1971). With the link's end degrees of freedom (base slope theta_0, tip deflection w_1, tip
slope theta_1) and the member's exact dynamic stiffness matrix D(alpha), the number of wave numbers
strictly below a trial alpha is

    N(alpha) = J0(alpha) + s{ D(alpha) + K e_0 e_0^T - alpha^4 M_tip },

where s{.} counts negative eigenvalues (by the signs of the leading principal minors),
M_tip = [[Lambda, mu], [mu, Gamma]] acts on (w_1, theta_1), and J0 counts the clamped-clamped
member's wave numbers below alpha: J0 = i - (1 - (-1)^i sgn(1 - cos a cosh a)) / 2, i = floor(a/pi).
The count is exact (up to rounding within a few ulps of a root) for every admissible tip body
(M_tip positive semidefinite), which is what makes the result a proof of completeness.

The solver isolates every requested root in a bracket [lo, hi] with N(lo) = j - 1 and N(hi) = j
(count bisection from a grid of spacing pi/2 placed between the clamped-clamped wave numbers), then
converges on the bounded characteristic function
(:func:`~flexctrl.modal.frequency_equation.characteristic_function`) inside that bracket with
Newton's method safeguarded by bisection (analytic derivative), to a few ulps. The loop runs as compiled code (:mod:`._kernels`), in parallel
over parameter sets.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.optimize.elementwise import find_root

from ..errors import InadmissibleTipBodyError, InadmissibleTipBodyWarning, NotCertifiedWarning, ParameterError
from . import _kernels
from .frequency_equation import characteristic_function

__all__ = ["wave_numbers", "count_wave_numbers_below", "check_groups"]

_ADMISSIBLE_RTOL = 1e-12


def check_groups(K, Lambda, Gamma, mu, *, allow_inadmissible: bool = False):
    """Validate and broadcast the dimensionless groups (eqs. 9-12).

    Returns
    -------
    K, Lambda, Gamma, mu : numpy.ndarray
        Float arrays broadcast to one shape.
    admissible : numpy.ndarray of bool
        ``Lambda * Gamma >= mu**2`` (the tip body's mass matrix is positive semidefinite).

    Raises
    ------
    ParameterError
        A group is negative, NaN, or infinite (only K may be ``inf``).
    InadmissibleTipBodyError
        ``Lambda * Gamma < mu**2`` somewhere and ``allow_inadmissible`` is false.
    """
    arrays = []
    for name, v in (("K", K), ("Lambda", Lambda), ("Gamma", Gamma), ("mu", mu)):
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a real number or array, got {v!r}") from None
        bad = np.isnan(arr) | (arr < 0) | (np.isinf(arr) & (name != "K"))
        if np.any(bad):
            first = arr[bad].flat[0]
            rng = "[0, inf]" if name == "K" else "[0, inf)"
            raise ParameterError(
                f"{name} must lie in {rng}, got {first!r}"
                + ("; use K=numpy.inf for a clamped base" if name == "K" else "")
            )
        arrays.append(arr)
    try:
        K, L, G, m = np.broadcast_arrays(*arrays)
    except ValueError:
        raise ParameterError(
            "K, Lambda, Gamma and mu must broadcast to one shape, got shapes "
            + ", ".join(str(a.shape) for a in arrays)
        ) from None
    admissible = L * G >= m * m * (1 - _ADMISSIBLE_RTOL)
    if not allow_inadmissible and not np.all(admissible):
        i = np.flatnonzero(~admissible.ravel())[0]
        l_, g_, m_ = L.flat[i], G.flat[i], m.flat[i]
        raise InadmissibleTipBodyError(
            f"tip body Lambda={l_:g}, Gamma={g_:g}, mu={m_:g} is not admissible: its mass matrix "
            f"[[Lambda, mu], [mu, Gamma]] needs Lambda*Gamma >= mu**2 ({l_ * g_:g} < {m_ * m_:g}); "
            f"mu must be <= sqrt(Lambda*Gamma) = {math.sqrt(l_ * g_):g}. Pass allow_inadmissible=True "
            "to compute the roots anyway (uncertified)."
        )
    return K, L, G, m, admissible


def count_wave_numbers_below(alpha, K, Lambda=0.0, Gamma=0.0, mu=0.0) -> np.ndarray:
    """Number of wave numbers strictly below ``alpha`` (the Wittrick-Williams count).

    Parameters
    ----------
    alpha : array_like
        Trial wave number(s), > 0.
    K, Lambda, Gamma, mu : array_like
        Admissible dimensionless groups (eqs. 9-12), broadcast with ``alpha``. For ``K = 0`` the
        rigid mode alpha = 0 is counted.

    Returns
    -------
    numpy.ndarray of int
        N(alpha), exact except within a few ulps of a root.
    """
    K, L, G, m, _ = check_groups(K, Lambda, Gamma, mu)
    a = np.asarray(alpha, dtype=float)
    if np.any(~(a > 0)) or np.any(~np.isfinite(a)):
        raise ParameterError(f"alpha must be finite and > 0, got {a!r}")
    return _kernels.count_ufunc(a, K, L, G, m)


def _refine(lo, hi, K, L, G, m):
    """Converge on the root of the characteristic function in each sign-changing bracket."""
    res = find_root(characteristic_function, (lo, hi), args=(K, L, G, m))
    return res.x, res.success


def _solve_scanning(K, L, G, m, n: int, step: float = 0.01) -> np.ndarray:
    """Sign-change scan plus refinement, for inadmissible tip bodies (no count available)."""
    out = np.full((K.size, n), np.nan)
    for p in range(K.size):
        roots: list[float] = [0.0] if K[p] == 0.0 else []
        a0 = 1e-6 if K[p] == 0.0 else 0.0
        top = (n + 2) * math.pi
        while len(roots) < n:
            grid = np.arange(a0 + step, top, step)
            g = characteristic_function(grid, K[p], L[p], G[p], m[p])
            if K[p] == 0.0:
                g = g / grid
            sc = np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)
            if sc.size:
                x, _ = _refine(grid[sc], grid[sc + 1], K[p], L[p], G[p], m[p])
                roots.extend(float(v) for v in x if v > a0)
            roots = sorted(set(roots))
            a0, top = top, 2 * top
        out[p] = roots[:n]
    return out


def wave_numbers(K, Lambda=0.0, Gamma=0.0, mu=0.0, *, n_modes: int,
                 allow_inadmissible: bool = False) -> np.ndarray:
    """The first ``n_modes`` dimensionless wave numbers alpha_j (eq. 21), certified complete.

    Roots of the frequency equation (eq. 25) of a link with base spring K and tip body
    (Lambda, Gamma, mu); the natural frequencies are omega_j = alpha_j^2 / tau (eq. 3).

    Parameters
    ----------
    K : array_like
        Dimensionless joint stiffness sigma l / EI (eq. 9), in [0, inf]: 0 is a pinned base (the
        first alpha is then the rigid mode, exactly 0.0), ``numpy.inf`` a clamped base.
    Lambda, Gamma, mu : array_like
        Tip mass, rotary inertia and first moment (eqs. 12, 10, 11), >= 0, with
        ``Lambda * Gamma >= mu**2``.
    n_modes : int
        Number of wave numbers, >= 1.
    allow_inadmissible : bool
        Compute roots for tip bodies with ``Lambda * Gamma < mu**2`` anyway (the seed's
        Figures 10-11). Those roots come from a sign-change scan, are not certified, and a
        :class:`~flexctrl.errors.NotCertifiedWarning` says so.

    Returns
    -------
    numpy.ndarray, shape ``numpy.broadcast(K, Lambda, Gamma, mu).shape + (n_modes,)``
        Ascending wave numbers.

    Raises
    ------
    ParameterError
        Negative or non-finite groups, or ``n_modes < 1``.
    InadmissibleTipBodyError
        An inadmissible tip body without ``allow_inadmissible=True``.

    Notes
    -----
    Every admissible root is isolated by the Wittrick-Williams count (module docstring), so no root
    is missed or duplicated, then converged to a few ulps on the bounded characteristic function.
    """
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ParameterError(f"n_modes must be an integer >= 1, got {n_modes!r}")
    n = int(n_modes)
    K, L, G, m, admissible = check_groups(K, Lambda, Gamma, mu, allow_inadmissible=allow_inadmissible)
    shape = K.shape
    Kf, Lf, Gf, mf, adm = (v.ravel() for v in (K, L, G, m, admissible))
    out = np.empty((Kf.size, n))
    if np.any(adm):
        # a parallel region costs more than solving a few parameter sets on one thread
        solve = _kernels.solve_many if np.count_nonzero(adm) * n >= 256 else _kernels.solve_serial
        out[adm] = solve(Kf[adm], Lf[adm], Gf[adm], mf[adm], n)[0]
    if not np.all(adm):
        warnings.warn(
            "computing wave numbers of an inadmissible tip body (Lambda*Gamma < mu**2): the roots "
            "come from a sign-change scan and are not certified complete",
            NotCertifiedWarning, stacklevel=2,
        )
        warnings.warn("the tip body is not physically admissible", InadmissibleTipBodyWarning, stacklevel=2)
        out[~adm] = _solve_scanning(Kf[~adm], Lf[~adm], Gf[~adm], mf[~adm], n)
    return out.reshape(shape + (n,))
