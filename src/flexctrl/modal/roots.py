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
import numbers
import warnings

import numpy as np
from scipy.optimize.elementwise import find_root

from ..errors import InadmissibleTipBodyError, InadmissibleTipBodyWarning, NotCertifiedWarning, ParameterError
from ..params import DimensionlessGroups
from . import _kernels
from .frequency_equation import characteristic_function

__all__ = [
    "wave_numbers",
    "count_wave_numbers_below",
    "check_groups",
    "check_n_modes",
    "MAX_N_MODES",
    "MAX_ROOTS_PER_CALL",
    "K_RANGE",
    "TIP_GROUP_MAX",
    "INBOARD_RATIO_MAX",
]

_ADMISSIBLE_RTOL = 1e-12

#: Largest ``n_modes`` per parameter set. At alpha ~ n pi = 3.1e6 the roots are still ~pi apart
#: against an ulp of 4.7e-10 and the count certifies them (docs/numerics.md section 6); a million
#: roots of one set take ~1.3 s and 24 MB.
MAX_N_MODES = 1_000_000
#: Largest number of roots (parameter sets x n_modes) one call computes: the result and its
#: certificates take 24 bytes a root, so 5e7 roots are 1.2 GB.
MAX_ROOTS_PER_CALL = 50_000_000
#: Supported finite, non-zero K (0 and ``inf`` are always supported): past it the kernels'
#: products (K Lambda alpha^4, ...) leave the double range together with a heavy tip body;
#: 1e-20 <= K <= 1e20 passed the certificate everywhere tested.
K_RANGE = (1e-16, 1e16)
#: Largest Lambda and Gamma (so |mu| <= sqrt(Lambda Gamma) <= it too): Lambda Gamma alpha^8 and the
#: count's minors overflow or lose their sign past ~1e100; 1e16 passed everywhere tested.
TIP_GROUP_MAX = 1e12
#: Largest (Lambda + Gamma + 2|mu|) / (1/3 + Lambda + Gamma + 2 mu) of an inboard tip body (mu < 0):
#: the terms of eq. 25 then cancel to the link-and-body inertia about the joint, and more than
#: ~1e4 of cancellation leaves the count uncertifiable next to the roots (measured).
INBOARD_RATIO_MAX = 1e3

_REAL_KINDS = "iuf"  # numpy dtype kinds accepted as real numbers (bool, str, object, complex refused)


def check_n_modes(n_modes, *, limit: int = MAX_N_MODES, why: str = "") -> int:
    """Validate a mode count: an int (Python or numpy, not bool) in ``[1, limit]``.

    Raises
    ------
    ParameterError
        Naming ``n_modes``, the value and type given, and the limit with its reason.
    """
    if isinstance(n_modes, (bool, np.bool_)) or not isinstance(n_modes, (numbers.Integral, np.integer)):
        raise ParameterError(
            f"n_modes must be an integer >= 1, got {n_modes!r} of type {type(n_modes).__name__}; "
            "pass an int such as n_modes=6"
        )
    n = int(n_modes)
    if n < 1:
        raise ParameterError(f"n_modes must be an integer >= 1, got {n}")
    if n > limit:
        reason = why or (f"{limit:,} roots of one parameter set reach alpha ~ {limit * math.pi:.2g}; the "
                         "limit keeps the certificate and the memory (24 bytes a root) bounded")
        raise ParameterError(f"n_modes={n} exceeds the supported maximum {limit:,}: {reason}")
    return n


def _real_array(name: str, v) -> np.ndarray:
    """``v`` as a float array if it is a real number or an array/sequence of real numbers."""
    if isinstance(v, (bool, np.bool_)) or isinstance(v, (str, bytes)):
        raise ParameterError(
            f"{name} must be a real number or array of real numbers, got {v!r} of type "
            f"{type(v).__name__}; pass a float"
        )
    if isinstance(v, numbers.Real):
        return np.asarray(float(v))
    if isinstance(v, np.ndarray):
        arr = v
    elif isinstance(v, (list, tuple)):
        # element by element: numpy would turn [1.0, True] into floats and ['1'] into strings
        arr = np.asarray(v, dtype=object)
        for x in arr.flat:
            if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
                raise ParameterError(
                    f"{name} must hold real numbers, got an element {x!r} of type {type(x).__name__}"
                )
        arr = arr.astype(float)
    else:
        raise ParameterError(
            f"{name} must be a real number or array of real numbers, got {v!r} of type "
            f"{type(v).__name__}"
        )
    if arr.dtype.kind not in _REAL_KINDS:
        raise ParameterError(
            f"{name} must be a real array, got dtype {arr.dtype} (bool, string, object and complex "
            "arrays are refused rather than coerced); pass a float array"
        )
    return np.asarray(arr, dtype=float)


def _unpack_groups(K, Lambda, Gamma, mu):
    """(K, Lambda, Gamma, mu) from four values or a DimensionlessGroups given as ``K``."""
    if isinstance(K, DimensionlessGroups):
        given = [n for n, v in (("Lambda", Lambda), ("Gamma", Gamma), ("mu", mu)) if v is not None]
        if given:
            raise ParameterError(
                f"pass either a DimensionlessGroups or the four groups, not both: got a "
                f"DimensionlessGroups and {', '.join(given)}"
            )
        return K.as_tuple()
    return (K, 0.0 if Lambda is None else Lambda, 0.0 if Gamma is None else Gamma, 0.0 if mu is None else mu)


def _first(arr: np.ndarray, bad: np.ndarray) -> float:
    return float(np.asarray(arr)[bad].flat[0])


def _check_ranges(K, L, G, m) -> None:
    """The value checks of :func:`check_groups`, on each real array before broadcasting.

    One combined test per group on the fast path (sweeps pass 1e4-element arrays); the
    diagnosis of what is wrong runs only on the error path.
    """
    lo, hi = K_RANGE
    ok = (K == 0) | (K == math.inf) | ((K >= lo) & (K <= hi))
    if not np.all(ok):
        v = _first(K, ~ok)
        if math.isnan(v) or v < 0:
            raise ParameterError(f"K must lie in [0, inf], got {v!r}; use K=numpy.inf for a clamped base")
        raise ParameterError(
            f"K={v!r} is outside the supported range: K must be 0 (pinned), numpy.inf "
            f"(clamped) or in [{lo:g}, {hi:g}], where the solver is certified in double precision; "
            f"model a weaker joint as pinned (K=0) and a stiffer one as clamped (K=numpy.inf)"
        )
    for name, arr in (("Lambda", L), ("Gamma", G)):
        ok = (arr >= 0) & (arr <= TIP_GROUP_MAX)
        if np.all(ok):
            continue
        v = _first(arr, ~ok)
        if not (math.isfinite(v) and v >= 0):
            raise ParameterError(f"{name} must lie in [0, inf), got {v!r}")
        raise ParameterError(
            f"{name}={v!r} exceeds the supported maximum {TIP_GROUP_MAX:g}: a tip body "
            f"{TIP_GROUP_MAX:g} times the link's mass (inertia) drives the lowest wave numbers towards "
            f"alpha^4 ~ 1/{name}, where the frequency equation's terms leave the double range; "
            "model such a link as rigid"
        )
    ok = np.abs(m) <= TIP_GROUP_MAX
    if not np.all(ok):
        v = _first(m, ~ok)
        if not math.isfinite(v):
            raise ParameterError(f"mu must be finite, got {v!r}")
        raise ParameterError(f"|mu|={abs(v)!r} exceeds the supported maximum {TIP_GROUP_MAX:g}")


def check_groups(K, Lambda=None, Gamma=None, mu=None, *, allow_inadmissible: bool = False):
    """Validate and broadcast the dimensionless groups (eqs. 9-12).

    Parameters
    ----------
    K : array_like or DimensionlessGroups
        K (eq. 9), or all four groups as a :class:`~flexctrl.params.DimensionlessGroups` (then
        ``Lambda``, ``Gamma`` and ``mu`` must be omitted).
    Lambda, Gamma, mu : array_like, optional
        Eqs. 12, 10, 11; 0 when omitted. ``mu`` is signed (negative: the tip body's centre of mass
        lies inboard of the tip).
    allow_inadmissible : bool
        Return instead of raising when ``Lambda * Gamma < mu**2``.

    Returns
    -------
    K, Lambda, Gamma, mu : numpy.ndarray
        Float arrays broadcast to one shape.
    admissible : numpy.ndarray of bool
        ``Lambda * Gamma >= mu**2`` (the tip body's mass matrix is positive semidefinite).

    Raises
    ------
    ParameterError
        A group that is not a real number or array (strings and bools are refused, not coerced),
        NaN, negative (``mu`` may be negative), infinite (only K may be ``inf``), or outside the
        supported range: K in {0, inf} or ``K_RANGE``; Lambda, Gamma, |mu| <= ``TIP_GROUP_MAX``;
        an inboard body (mu < 0) with (Lambda + Gamma + 2|mu|) / (1/3 + Lambda + Gamma + 2 mu)
        <= ``INBOARD_RATIO_MAX`` (docs/numerics.md section 6).
    InadmissibleTipBodyError
        ``Lambda * Gamma < mu**2`` somewhere and ``allow_inadmissible`` is false.
    """
    values = _unpack_groups(K, Lambda, Gamma, mu)
    arrays = [_real_array(name, v) for name, v in zip(("K", "Lambda", "Gamma", "mu"), values)]
    _check_ranges(*arrays)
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
            f"|mu| must be <= sqrt(Lambda*Gamma) = {math.sqrt(l_ * g_):g}. Pass allow_inadmissible=True "
            "to compute the roots anyway (uncertified)."
        )
    inboard = admissible & (m < 0)
    if np.any(inboard):
        ratio = (L + G + 2 * np.abs(m)) / (1.0 / 3.0 + L + G + 2 * m)
        bad = inboard & (ratio > INBOARD_RATIO_MAX)
        if np.any(bad):
            i = np.flatnonzero(bad.ravel())[0]
            raise ParameterError(
                f"mu={m.flat[i]:g} with Lambda={L.flat[i]:g}, Gamma={G.flat[i]:g} is outside the supported "
                f"range: the tip body's centre lies so far inboard that its inertia about the joint, "
                f"1/3 + Lambda + Gamma + 2 mu = {1 / 3 + L.flat[i] + G.flat[i] + 2 * m.flat[i]:g}, is "
                f"{ratio.flat[i]:.3g} times smaller than Lambda + Gamma + 2|mu| (at most "
                f"{INBOARD_RATIO_MAX:g} is supported): eq. 25 would lose that factor to cancellation and "
                "the count could not certify the roots"
            )
    return K, L, G, m, admissible


def count_wave_numbers_below(alpha, K, Lambda=None, Gamma=None, mu=None) -> np.ndarray:
    """Number of wave numbers strictly below ``alpha`` (the Wittrick-Williams count).

    Parameters
    ----------
    alpha : array_like
        Trial wave number(s), > 0.
    K : array_like or DimensionlessGroups
        K (eq. 9), or all four groups (then omit ``Lambda``, ``Gamma``, ``mu``).
    Lambda, Gamma, mu : array_like, optional
        Admissible dimensionless groups (eqs. 9-12) in the supported range (:func:`check_groups`),
        broadcast with ``alpha``; 0 when omitted. For ``K = 0`` the rigid mode alpha = 0 is counted.

    Returns
    -------
    numpy.ndarray of int
        N(alpha), exact except within a few ulps of a root.
    """
    K, L, G, m, _ = check_groups(K, Lambda, Gamma, mu)
    a = _real_array("alpha", alpha)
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


def wave_numbers(K, Lambda=None, Gamma=None, mu=None, *, n_modes: int,
                 allow_inadmissible: bool = False) -> np.ndarray:
    """The first ``n_modes`` dimensionless wave numbers alpha_j (eq. 21), certified complete.

    Roots of the frequency equation (eq. 25) of a link with base spring K and tip body
    (Lambda, Gamma, mu); the natural frequencies are omega_j = alpha_j^2 / tau (eq. 3).

    Parameters
    ----------
    K : array_like or DimensionlessGroups
        Dimensionless joint stiffness sigma l / EI (eq. 9): 0 is a pinned base (the first alpha is
        then the rigid mode, exactly 0.0), ``numpy.inf`` a clamped base, and finite K > 0 must lie
        in ``K_RANGE`` = [1e-16, 1e16]. Or all four groups as a
        :class:`~flexctrl.params.DimensionlessGroups` (``wave_numbers(groups, n_modes=6)``; then
        omit ``Lambda``, ``Gamma``, ``mu``).
    Lambda, Gamma, mu : array_like, optional
        Tip mass, rotary inertia about the tip and first moment (eqs. 12, 10, 11); 0 when omitted.
        0 <= Lambda, Gamma <= ``TIP_GROUP_MAX`` = 1e12; mu is signed (negative when the tip body's
        centre of mass lies inboard of the tip) with ``Lambda * Gamma >= mu**2``, and an inboard
        body needs (Lambda + Gamma + 2|mu|) / (1/3 + Lambda + Gamma + 2 mu) <= 1e3
        (``INBOARD_RATIO_MAX``). Real numbers or real arrays only: strings and bools are refused.
    n_modes : int
        Number of wave numbers, 1 <= n_modes <= ``MAX_N_MODES`` = 1,000,000, and at most
        ``MAX_ROOTS_PER_CALL`` = 5e7 roots over all parameter sets (24 bytes a root).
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
        A group of the wrong type, negative (except mu), non-finite (except K = inf) or outside
        the supported range above; ``n_modes`` not an int, < 1 or past its limits. The ranges are
        where the count certifies every root in double precision (docs/numerics.md section 6).
    InadmissibleTipBodyError
        An inadmissible tip body without ``allow_inadmissible=True``.

    Notes
    -----
    Every admissible root is isolated by the Wittrick-Williams count (module docstring), so no root
    is missed or duplicated, then converged to a few ulps on the bounded characteristic function.
    """
    n = check_n_modes(n_modes)
    K, L, G, m, admissible = check_groups(K, Lambda, Gamma, mu, allow_inadmissible=allow_inadmissible)
    shape = K.shape
    if K.size * n > MAX_ROOTS_PER_CALL:
        raise ParameterError(
            f"n_modes={n} for {K.size:,} parameter sets is {K.size * n:,} roots, more than the "
            f"{MAX_ROOTS_PER_CALL:,} one call computes (24 bytes a root: "
            f"{K.size * n * 24 / 2**30:.1f} GiB); split the parameter sets into chunks"
        )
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
