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
    """Wittrick-Williams count: number of wave numbers strictly below a > 0 (see :func:`count_char`)."""
    return count_char(a, K, L, G, m)[0]


@numba.njit(**_JIT)
def count_char(a, K, L, G, m):
    """Wittrick-Williams count N(a), and :func:`char` at a, which it computes on the way.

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
        g = B
        s0 = (a3 * (s + c * t) - a4 * L * den) >= 0.0
        s1 = dsign == (B >= 0.0)
        neg = (0 if s0 else 1) + (1 if s1 != s0 else 0)
        ndof = 2
    else:
        s0 = (a * P + K * den) >= 0.0
        x = 2.0 * a4 * c + K * a3 * (s + c * t) - L * a4 * a * P - L * K * a4 * den
        s1 = dsign == (x >= 0.0)
        g = (-a * A + K * B) / (1.0 + K)
        s2 = g >= 0.0
        neg = (0 if s0 else 1) + (1 if s1 != s0 else 0) + (1 if s2 != s1 else 0)
        ndof = 3
    if den < 0:
        neg = ndof - neg
    i = int(math.floor(a / math.pi))
    sg = 1.0 if den > 0 else (-1.0 if den < 0 else 0.0)
    par = 1.0 if i % 2 == 0 else -1.0
    j0 = i - int(round((1.0 - par * sg) / 2.0))
    return j0 + neg, g


@numba.njit(**_JIT)
def char_d(a, K, L, G, m):
    """:func:`char` and its derivative in a, from the derivatives of the bounded terms.

    With every term divided by cosh a (the trailing -tanh a * term comes from d/da sech a):
    P' = 2R - tP, Q' = 2cos - tQ, R' = Q - tR, (cos cosh)' = -P - t cos,
    (1 + cos cosh)' = -P - t Cp, (1 - cos cosh)' = P - t Cm.
    """
    s, c, t, sech, P, Cm = terms(a)
    Q = s + c * t
    R = s * t
    Cp = sech + c
    dP = 2.0 * R - t * P
    dQ = 2.0 * c - t * Q
    dR = Q - t * R
    dc = -P - t * c
    dCp = -P - t * Cp
    dCm = P - t * Cm
    d = G * L - m * m
    a2 = a * a
    a3 = a2 * a
    a4 = a2 * a2
    B = Cp - L * a * P - G * a3 * Q + d * a4 * Cm - 2.0 * m * a2 * R
    dB = (dCp - L * (P + a * dP) - G * (3.0 * a2 * Q + a3 * dQ) + d * (4.0 * a3 * Cm + a4 * dCm)
          - 2.0 * m * (2.0 * a * R + a2 * dR))
    if math.isinf(K):
        return B, dB
    A = P * (1.0 - d * a4) + 2.0 * L * a * R + 2.0 * G * a3 * c + 2.0 * m * a2 * Q
    dA = (dP * (1.0 - d * a4) - 4.0 * d * a3 * P + 2.0 * L * (R + a * dR) + 2.0 * G * (3.0 * a2 * c + a3 * dc)
          + 2.0 * m * (2.0 * a * Q + a2 * dQ))
    w = 1.0 / (1.0 + K)
    return (-a * A + K * B) * w, (-A - a * dA + K * dB) * w


NEWTON_MAX_ITER = 200  # a root in a certified bracket converges in ~5 Newton steps; 200 is a wide margin


@numba.njit(**_JIT)
def newton_bracketed(lo, hi, flo, fhi, K, L, G, m, max_iter):
    """Root of ``char`` in a sign-changing bracket by Newton's method, safeguarded by bisection.

    The bracket is kept (a Newton step that would leave it, or that does not halve the step before
    last, is replaced by a bisection), so the root stays inside the certified bracket. ``flo`` and
    ``fhi`` are char at the ends (known from the counts); ``max_iter`` caps the iterations.
    Returns (root, ok); ok is False when the bracket does not change sign or the iteration did not
    converge to 2 eps |root| within ``max_iter`` steps (the caller then bisects on the count).
    """
    if flo == 0.0:
        return lo, True
    if fhi == 0.0:
        return hi, True
    if (flo > 0) == (fhi > 0):
        return 0.5 * (lo + hi), False
    if flo > 0:  # orient so that f(lo) < 0 < f(hi); lo may then exceed hi
        lo, hi = hi, lo
        flo, fhi = fhi, flo
    # Newton-Raphson safeguarded by bisection (the classic rtsafe scheme), from the regula falsi point
    x = lo - flo * (hi - lo) / (fhi - flo)
    dx_old = abs(hi - lo)
    dx = dx_old
    f, df = char_d(x, K, L, G, m)
    for _ in range(max_iter):
        if f == 0.0:
            return x, True
        if f < 0.0:
            lo = x
        else:
            hi = x
        # rtsafe's product test, plus the Newton point tested directly against the bracket: the
        # product underflows to 0 for roots below ~1e-50 and then lets a step leave the bracket.
        outside = True
        step = 0.0
        if df != 0.0:
            step = f / df
            xn = x - step
            outside = not ((lo <= xn <= hi) or (hi <= xn <= lo))
        if (outside or ((x - hi) * df - f) * ((x - lo) * df - f) > 0.0
                or abs(2.0 * f) > abs(dx_old * df)):
            dx_old = dx
            dx = 0.5 * (hi - lo)
            x = lo + dx
        else:
            dx_old = dx
            dx = step
            x = x - dx
        if abs(dx) <= 2.0 * _EPS * abs(x):
            return x, True
        f, df = char_d(x, K, L, G, m)
    return x, False


@numba.njit(**_JIT)
def solve_one(K, L, G, m, n, out, brackets, max_iter):
    """First n certified wave numbers of one admissible parameter set, written to out[:n].

    brackets[j] receives (lo, hi) with N(lo) = j and N(hi) = j + 1 (0-based j): the certificate.
    Grid points sit at odd multiples of pi/4, between the clamped-clamped wave numbers (near odd
    multiples of pi/2), where
    the count is best conditioned; alpha_n < n pi guarantees the grid reaches every root.
    ``max_iter`` caps the Newton iterations per root (:data:`NEWTON_MAX_ITER`); a root whose
    Newton iteration does not converge is found by bisection on the count instead.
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
    lo_f = char(0.0, K, L, G, m)
    k = 1
    hi_a = h * (k - 0.5)
    hi_n, hi_f = count_char(hi_a, K, L, G, m)
    while j <= n:
        while hi_n < j:
            lo_a = hi_a
            lo_n = hi_n
            lo_f = hi_f
            k += 1
            hi_a = h * (k - 0.5)
            hi_n, hi_f = count_char(hi_a, K, L, G, m)
        a_lo, n_lo, f_lo, a_hi, n_hi, f_hi = lo_a, lo_n, lo_f, hi_a, hi_n, hi_f
        for _ in range(2000):
            if n_lo == j - 1 and n_hi == j:
                break
            mid = 0.5 * (a_lo + a_hi)
            if mid <= a_lo or mid >= a_hi:
                break
            nm, fm = count_char(mid, K, L, G, m)
            if nm >= j:
                a_hi = mid
                n_hi = nm
                f_hi = fm
            else:
                a_lo = mid
                n_lo = nm
                f_lo = fm
        root, ok = newton_bracketed(a_lo, a_hi, f_lo, f_hi, K, L, G, m, max_iter)
        if not ok:
            # Root within ulps of an end of its bracket, or Newton did not converge: the count
            # alone is exact, bisect on it.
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
        lo_f = f_hi
        j += 1


@numba.njit(**_JIT)
def solve_serial(K, L, G, m, n, max_iter=NEWTON_MAX_ITER):
    """solve_one over flattened parameter arrays, one thread (no parallel start-up cost)."""
    P = K.shape[0]
    out = np.empty((P, n))
    brackets = np.empty((P, n, 2))
    for p in range(P):
        solve_one(K[p], L[p], G[p], m[p], n, out[p], brackets[p], max_iter)
    return out, brackets


@numba.njit(parallel=True, **_JIT)
def solve_many(K, L, G, m, n, max_iter=NEWTON_MAX_ITER):
    """solve_one over flattened parameter arrays, in parallel over parameter sets."""
    P = K.shape[0]
    out = np.empty((P, n))
    brackets = np.empty((P, n, 2))
    for p in numba.prange(P):
        solve_one(K[p], L[p], G[p], m[p], n, out[p], brackets[p], max_iter)
    return out, brackets


@numba.vectorize(["float64(float64, float64, float64, float64, float64)"], cache=True)
def char_ufunc(a, K, L, G, m):
    """Vectorised :func:`char`."""
    return char(a, K, L, G, m)


@numba.vectorize(["int64(float64, float64, float64, float64, float64)"], cache=True)
def count_ufunc(a, K, L, G, m):
    """Vectorised :func:`count`."""
    return count(a, K, L, G, m)
