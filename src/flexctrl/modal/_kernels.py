"""Compiled scalar kernels of the frequency equation and the Wittrick-Williams count.

Why compiled: a certified root costs a handful of count evaluations and about ten evaluations of the
characteristic function, each a few transcendental functions. As numpy array expressions that is
dominated by temporaries and by the iteration bookkeeping of a vectorised bracketing solver; as
compiled scalar code it is ~1 microsecond per root, which is what parameter sweeps need. The
mathematics is documented in :mod:`flexctrl.modal.frequency_equation` and
:mod:`flexctrl.modal.roots`; these kernels are its literal scalar transcription.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_EPS = 2.220446049250313e-16
_SMALL = 1.0  # below this alpha, P and (1 - cos cosh) come from their Taylor series
_JIT = dict(cache=True, nogil=True, error_model="numpy")


@numba.njit(**_JIT)
def terms(a):
    """sin a, cos a, tanh a, sech a, P/cosh a, (1 - cos a cosh a)/cosh a (bounded, cancellation-free)."""
    s = math.sin(a)
    c = math.cos(a)
    e1 = math.exp(-a)
    e2 = e1 * e1
    t = (1.0 - e2) / (1.0 + e2)
    sech = 2.0 * e1 / (1.0 + e2)
    if a < _SMALL:
        # P = sum_n (-1)^n 4^(n+1) a^(4n+3)/(4n+3)!,  1 - cC = -sum_{n>=1} (-4)^n a^(4n)/(4n)!
        a4 = a * a * a * a
        tp = 4.0 * a * a * a / 6.0
        tc = a4 / 6.0
        p = 0.0
        cm = 0.0
        for n in range(8):
            p += tp
            cm += tc
            k = 4 * n
            tp *= -4.0 * a4 / ((k + 4) * (k + 5) * (k + 6) * (k + 7))
            tc *= -4.0 * a4 / ((k + 5) * (k + 6) * (k + 7) * (k + 8))
        return s, c, t, sech, p * sech, cm * sech
    return s, c, t, sech, s - c * t, sech - c


@numba.njit(**_JIT)
def _ab(a, L, G, m, s, c, t, sech, P, Cm):
    """A / cosh a and B / cosh a of eq. 25 (det F / -2 = -a A + K B), from :func:`terms`."""
    Q = s + c * t
    R = s * t
    Cp = sech + c
    d = G * L - m * m
    a2 = a * a
    A = P * (1.0 - d * a2 * a2) + 2.0 * L * a * R + 2.0 * G * a2 * a * c + 2.0 * m * a2 * Q
    B = Cp - L * a * P - G * a2 * a * Q + d * a2 * a2 * Cm - 2.0 * m * a2 * R
    return A, B


@numba.njit(**_JIT)
def char(a, K, L, G, m):
    """Eq. 25 divided by cosh(a) (1 + K); B/cosh(a) for K = inf (eq. 32)."""
    s, c, t, sech, P, Cm = terms(a)
    A, B = _ab(a, L, G, m, s, c, t, sech, P, Cm)
    if math.isinf(K):
        return B
    w = 1.0 / (1.0 + K)
    return -a * A * w + B * (K * w)


@numba.njit(**_JIT)
def count(a, K, L, G, m):
    """Wittrick-Williams count: number of wave numbers strictly below a > 0.

    The structure's dynamic stiffness D (DOFs theta_0, w_1, theta_1; theta_0 dropped for K = inf)
    has poles at the member's clamped-clamped wave numbers; den * D is entire, with
    den = (1 - cos a cosh a) / cosh a. Its leading principal minors have closed forms without
    cancellation (formed numerically they cancel to noise near every pole, where the structure's
    own roots also crowd at high alpha):

        m1 = a P + K den
        m2 = den (2 a^4 cos a + K a^3 Q - Lambda a^5 P - Lambda K a^4 den)
        m3 = a^4 den^2 (-a A + K B)                        (eq. 25 / cosh a)

    and for K = inf, m1 = a^3 Q - Lambda a^4 den, m2 = a^4 den B (P, Q, A, B divided by cosh a).
    Negative eigenvalues of den * D are the sign changes along (1, m1, m2, m3); a minor that is
    exactly zero counts as positive (for a symmetric matrix its neighbours then have opposite
    signs, and either choice gives the same count). s{D} is that count, or n_dof minus it where
    den < 0, and N = J0 + s{D} with J0 the clamped-clamped count.
    """
    s, c, t, sech, P, den = terms(a)
    A, B = _ab(a, L, G, m, s, c, t, sech, P, den)
    a3 = a * a * a
    a4 = a3 * a
    dsign = den >= 0.0
    if math.isinf(K):
        s0 = (a3 * (s + c * t) - a4 * L * den) >= 0.0
        s1 = dsign == (B >= 0.0)
        neg = (0 if s0 else 1) + (1 if s1 != s0 else 0)
        ndof = 2
    else:
        s0 = (a * P + K * den) >= 0.0
        x = 2.0 * a4 * c + K * a3 * (s + c * t) - L * a4 * a * P - L * K * a4 * den
        s1 = dsign == (x >= 0.0)
        s2 = (-a * A + K * B) >= 0.0
        neg = (0 if s0 else 1) + (1 if s1 != s0 else 0) + (1 if s2 != s1 else 0)
        ndof = 3
    if den < 0:
        neg = ndof - neg
    i = int(math.floor(a / math.pi))
    sg = 1.0 if den > 0 else (-1.0 if den < 0 else 0.0)
    par = 1.0 if i % 2 == 0 else -1.0
    j0 = i - int(round((1.0 - par * sg) / 2.0))
    return j0 + neg


@numba.njit(**_JIT)
def chandrupatla(x0, x1, K, L, G, m):
    """Root of ``char`` in a sign-changing bracket (Chandrupatla, Adv. Eng. Softw. 28, 1997).

    Returns (root, ok); ok is False when the bracket does not change sign.
    """
    b = x0
    a = x1
    fa = char(a, K, L, G, m)
    fb = char(b, K, L, G, m)
    if fa == 0.0:
        return a, True
    if fb == 0.0:
        return b, True
    if (fa > 0) == (fb > 0):
        return 0.5 * (x0 + x1), False
    c = a
    fc = fa
    t = 0.5
    for _ in range(200):
        xt = a + t * (b - a)
        ft = char(xt, K, L, G, m)
        if (ft > 0) == (fa > 0):
            c = a
            fc = fa
        else:
            c = b
            b = a
            fc = fb
            fb = fa
        a = xt
        fa = ft
        if abs(fa) < abs(fb):
            xm = a
            fm = fa
        else:
            xm = b
            fm = fb
        if fm == 0.0:
            return xm, True
        tol = 2.0 * _EPS * abs(xm) + 1e-300
        tlim = tol / abs(b - c)
        if tlim > 0.5:
            return xm, True
        xi = (a - b) / (c - b)
        phi = (fa - fb) / (fc - fb)
        if phi * phi < xi and (1.0 - phi) * (1.0 - phi) < 1.0 - xi:
            t = fa / (fb - fa) * fc / (fb - fc) + (c - a) / (b - a) * fa / (fc - fa) * fb / (fc - fb)
        else:
            t = 0.5
        if t < tlim:
            t = tlim
        if t > 1.0 - tlim:
            t = 1.0 - tlim
    return xm, True


@numba.njit(**_JIT)
def solve_one(K, L, G, m, n, out, brackets):
    """First n certified wave numbers of one admissible parameter set, written to out[:n].

    brackets[j] receives (lo, hi) with N(lo) = j and N(hi) = j + 1 (0-based j): the certificate.
    Grid points sit between the clamped-clamped wave numbers (near odd multiples of pi/2), where
    the count is best conditioned; alpha_n < n pi guarantees the grid reaches every root.
    """
    h = 0.5 * math.pi
    j = 1
    if K == 0.0:
        out[0] = 0.0
        brackets[0, 0] = 0.0
        brackets[0, 1] = 0.0
        j = 2
    lo_a = 0.0
    lo_n = 0  # alpha = 0: nothing strictly below (K = 0: the first bisection step moves lo > 0)
    k = 1
    hi_a = h * (k - 0.5)
    hi_n = count(hi_a, K, L, G, m)
    while j <= n:
        while hi_n < j:
            lo_a = hi_a
            lo_n = hi_n
            k += 1
            hi_a = h * (k - 0.5)
            hi_n = count(hi_a, K, L, G, m)
        a_lo, n_lo, a_hi, n_hi = lo_a, lo_n, hi_a, hi_n
        for _ in range(2000):
            if n_lo == j - 1 and n_hi == j:
                break
            mid = 0.5 * (a_lo + a_hi)
            if mid <= a_lo or mid >= a_hi:
                break
            nm = count(mid, K, L, G, m)
            if nm >= j:
                a_hi = mid
                n_hi = nm
            else:
                a_lo = mid
                n_lo = nm
        root, ok = chandrupatla(a_lo, a_hi, K, L, G, m)
        if not ok:
            # Root within ulps of an end of its bracket: the count alone is exact, bisect on it.
            x_lo, x_hi = a_lo, a_hi
            for _ in range(2000):
                mid = 0.5 * (x_lo + x_hi)
                if mid <= x_lo or mid >= x_hi:
                    break
                if count(mid, K, L, G, m) >= j:
                    x_hi = mid
                else:
                    x_lo = mid
            root = 0.5 * (x_lo + x_hi)
        out[j - 1] = root
        brackets[j - 1, 0] = a_lo
        brackets[j - 1, 1] = a_hi
        lo_a = a_hi
        lo_n = n_hi
        j += 1


@numba.njit(parallel=True, **_JIT)
def solve_many(K, L, G, m, n):
    """solve_one over flattened parameter arrays, in parallel over parameter sets."""
    P = K.shape[0]
    out = np.empty((P, n))
    brackets = np.empty((P, n, 2))
    for p in numba.prange(P):
        solve_one(K[p], L[p], G[p], m[p], n, out[p], brackets[p])
    return out, brackets


@numba.vectorize(["float64(float64, float64, float64, float64, float64)"], cache=True)
def char_ufunc(a, K, L, G, m):
    """Vectorised :func:`char`."""
    return char(a, K, L, G, m)


@numba.vectorize(["int64(float64, float64, float64, float64, float64)"], cache=True)
def count_ufunc(a, K, L, G, m):
    """Vectorised :func:`count`."""
    return count(a, K, L, G, m)
