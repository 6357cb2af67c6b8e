"""Independent arbitrary-precision (mpmath) reference for the wave numbers and mode
shapes of one dimensionless Euler-Bernoulli link with a base spring and a tip body.

This module is deliberately self-contained (mpmath only) and shares no code with
``flexctrl``; the test-suite uses it as a high-precision oracle.

Problem (Tekweme, eqs. 13-25)
-----------------------------
``Phi''''(X) = alpha^4 Phi(X)`` on ``0 <= X <= 1`` with

* ``Phi(0) = 0``
* ``Phi''(0) = K Phi'(0)``            (``K = 0`` pinned, ``K = inf``: ``Phi'(0) = 0``)
* ``Phi''(1)  =  alpha^4 (Gamma Phi'(1) + mu Phi(1))``
* ``Phi'''(1) = -alpha^4 (Lambda Phi(1) + mu Phi'(1))``

Derivation of the 3x3 system (done here from scratch)
------------------------------------------------------
With ``a = alpha``, ``c = cos a``, ``s = sin a``, ``ch = cosh a``, ``sh = sinh a`` and

    Phi = C1 (cos aX - cosh aX) + C2 sin aX + C4 sinh aX          (Phi(0) = 0 built in)

the derivatives are ``Phi^(k)(X) = a^k P_k(X)`` with

    P0 = C1 (cos - cosh)  + C2 sin  + C4 sinh
    P1 = C1 (-sin - sinh) + C2 cos  + C4 cosh
    P2 = C1 (-cos - cosh) - C2 sin  + C4 sinh
    P3 = C1 (sin - sinh)  - C2 cos  + C4 cosh

so ``Phi'(0) = a (C2 + C4)`` and ``Phi''(0) = -2 a^2 C1``.  The three remaining
conditions, each divided by a positive factor (which changes neither the roots nor
the sign of the determinant for ``a > 0``), are the rows

    row 1 (base spring, / (a (1 + K + 2a))):
        [-2a, -K, -K] / (1 + K + 2a)          K = inf:  [0, -1, -1]  (Phi'(0) = 0)
    row 2 (tip moment, Phi''(1) - a^4 (Gamma Phi'(1) + mu Phi(1)) = 0, / (a^2 w2)):
        [P2 - Gamma a^3 P1 - mu a^2 P0] / w2,     w2 = 1 + Gamma a^3 + mu a^2
    row 3 (tip shear, Phi'''(1) + a^4 (Lambda Phi(1) + mu Phi'(1)) = 0, / (a^3 w3)):
        [P3 + Lambda a P0 + mu a^2 P1] / w3,      w3 = 1 + Lambda a + mu a^2

(``P_k`` evaluated at ``X = 1``, one column per coefficient ``C1, C2, C4``).  The
*scaled determinant* returned by :func:`mp_determinant` is ``det(rows) / cosh(a)``:
the ``cosh(a)^2`` parts cancel identically inside the 3x3 determinant (they come in
``cosh^2 - sinh^2`` combinations), so the remaining growth is ``cosh(a)`` and the
scaled determinant stays O(1) for all ``a`` (it is ``~ -2 (cos a + sech a)`` for the
clamped-free beam).  The cancellation of the ``cosh^2`` terms costs
``log10(cosh a) ~ 0.434 a`` decimal digits, and for ``a << 1`` the near-degeneracy
of the basis costs about ``2 log10(1/a)`` digits; both are paid for by raising the
working precision internally (see :func:`_guard_digits`), so the value returned is
correct to (almost) the caller's precision for every ``a``.

``alpha = 0`` is a root of the scaled determinant for every parameter set (the
basis degenerates there); it is a genuine eigenvalue (rigid mode ``Phi = X``) only
for ``K = 0``.  :func:`mp_wave_numbers` therefore scans ``a > 0`` only and
prepends the exact ``0`` when ``K == 0``.
"""

from __future__ import annotations

import math
from collections import namedtuple

from mpmath import mp

__all__ = [
    "mp_determinant",
    "mp_wave_numbers",
    "mp_mode_shape",
    "mp_mode_coefficients",
    "ModeShape",
    "SCAN_STEP",
]

# ---------------------------------------------------------------------------
# Scan step.  The roots alpha_n are separated by ~pi asymptotically; the closest
# pairs occur at low alpha, where the tip body adds "rigid-body-like" modes.  Over
# the whole reference table (K in [0, inf], Lambda, Gamma <= 100) the smallest
# spacing of consecutive roots is 0.290 (K = 1, Lambda = Gamma = 100, roots 0.236
# and 0.526; make_wave_number_table.py records the minimum spacing of every set),
# so a step of 0.02 is ~15 times finer than the closest pair; for alpha < 1 the
# grid is geometric with a 2 % relative step (the first root of a weak spring,
# alpha_1 ~ (K / I)^(1/4), can be as small as ~0.05 in the table).  On top of
# this, every same-sign local minimum of |D| on the grid (the signature of a pair
# of roots hiding inside one step, or of a near-tangency) is re-scanned
# recursively on a grid 8x finer than the parent (16 sub-steps over two parent
# steps), four levels deep, i.e. down to a step of ~5e-6, so a missed pair would have
# to be closer than that.  (No such rescan was triggered anywhere in the table,
# and an independent run with step 0.013 finds the same roots.)
# ---------------------------------------------------------------------------
SCAN_STEP = 0.02
_LOG_RATIO = 1.02  # geometric grid for a < 1 (relative step 2 %, = 0.02 at a = 1)
_SUBDIV = 16
_MAX_DEPTH = 4


def _to_mpf(x):
    """Convert a parameter to mpf at the current precision.

    Python floats are taken at their *decimal* value (shortest repr), so ``3.76``
    means exactly 376/100 and not the nearest binary double 3.7599999999999997868...
    (the difference would show in the 16th digit of the 25-digit reference values).
    ints, decimal strings and mpf values are used as given."""
    if isinstance(x, float):
        return mp.mpf(repr(x))
    return mp.mpf(x)


def _parse_K(K):
    """Return None for a clamped base (K = inf), else K as an mpf >= 0."""
    if isinstance(K, str):
        if K.strip().lower() in ("inf", "+inf", "infinity"):
            return None
    if K is None:
        return None
    K = _to_mpf(K)
    if mp.isinf(K) and K > 0:
        return None
    if mp.isnan(K) or K < 0:
        raise ValueError(f"K must be >= 0 or inf, got {K}")
    return K


def _guard_digits(a):
    """Extra decimal digits needed to evaluate the determinant / mode at ``a``."""
    a = float(a)
    g = 10 + math.ceil(0.4343 * abs(a))
    if 0 < abs(a) < 1:
        g += math.ceil(3 * math.log10(1 / abs(a)))
    return g


def _rows(a, Kp, L, G, m):
    """The 3x3 matrix at the *current* precision (no guard digits added).

    Returns the rows *without* their positive scale factors, plus the product
    ``w1 * w2 * w3 * cosh(a)`` that the determinant is divided by."""
    c, s = mp.cos(a), mp.sin(a)
    ch, sh = mp.cosh(a), mp.sinh(a)
    P0 = (c - ch, s, sh)
    P1 = (-s - sh, c, ch)
    P2 = (-c - ch, -s, sh)
    P3 = (s - sh, -c, ch)
    if Kp is None:
        r1 = (mp.zero, -mp.one, -mp.one)
        w1 = mp.one
    else:
        r1 = (-2 * a, -Kp, -Kp)
        w1 = 1 + Kp + 2 * a
    a2 = a * a
    ga3 = G * a2 * a
    ma2 = m * a2
    la = L * a
    w2 = 1 + ga3 + ma2
    w3 = 1 + la + ma2
    r2 = tuple(P2[j] - ga3 * P1[j] - ma2 * P0[j] for j in range(3))
    r3 = tuple(P3[j] + la * P0[j] + ma2 * P1[j] for j in range(3))
    return r1, r2, r3, w1 * w2 * w3 * ch


def _det3(r1, r2, r3):
    return (r1[0] * (r2[1] * r3[2] - r2[2] * r3[1])
            - r1[1] * (r2[0] * r3[2] - r2[2] * r3[0])
            + r1[2] * (r2[0] * r3[1] - r2[1] * r3[0]))


def _det_here(a, Kp, L, G, m):
    """Scaled determinant at the current working precision (no guard)."""
    r1, r2, r3, scale = _rows(a, Kp, L, G, m)
    return _det3(r1, r2, r3) / scale


def _params(Lambda, Gamma, mu):
    return _to_mpf(Lambda), _to_mpf(Gamma), _to_mpf(mu)


def mp_determinant(alpha, K, Lambda, Gamma, mu):
    """Scaled determinant ``D(alpha) = det(M(alpha)) / cosh(alpha)`` (see module doc).

    Evaluated internally with ``mp.dps + _guard_digits(alpha)`` digits and returned
    rounded to the caller's current ``mp.dps``.  ``K`` may be a number, ``inf``,
    ``mpmath.inf`` or the string ``"inf"``.
    """
    dps0 = mp.dps
    with mp.workdps(dps0 + _guard_digits(alpha)):
        Kp = _parse_K(K)
        a = _to_mpf(alpha)
        L, G, m = _params(Lambda, Gamma, mu)
        d = _det_here(a, Kp, L, G, m)
    return +d  # round to the caller's precision


# ---------------------------------------------------------------------------
# root finding
# ---------------------------------------------------------------------------

def _sign(x):
    return 1 if x > 0 else (-1 if x < 0 else 0)


def _refine(f, lo, hi, flo, fhi):
    """Root of f in the sign-change bracket [lo, hi] at the current precision."""
    if flo == 0:
        return lo
    if fhi == 0:
        return hi
    try:
        r = mp.findroot(f, (lo, hi), solver="anderson")
        if lo <= r <= hi:
            return r
    except (ValueError, ZeroDivisionError):
        pass
    # fallback: Illinois, then plain bisection
    try:
        r = mp.findroot(f, (lo, hi), solver="illinois")
        if lo <= r <= hi:
            return r
    except (ValueError, ZeroDivisionError):
        pass
    tol = mp.eps * 4 * (1 + abs(hi))
    slo = _sign(flo)
    while hi - lo > tol:
        mid = (lo + hi) / 2
        fm = f(mid)
        if fm == 0:
            return mid
        if _sign(fm) == slo:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def _verify_root(f, r, dps):
    """Check that r is a simple root of f: sign change across r, |f(r)| tiny."""
    delta = mp.mpf(10) ** (-(dps // 2)) * (1 + r)
    fp, fm, f0 = f(r + delta), f(r - delta), f(r)
    if _sign(fp) * _sign(fm) >= 0:
        raise RuntimeError(f"root {r} is not a simple sign change")
    slope = abs(fp - fm) / (2 * delta)
    # Newton-step estimate of the root error must be at round-off level
    if abs(f0) > mp.mpf(10) ** (5 - dps) * slope * (1 + r):
        raise RuntimeError(f"|D({r})| = {f0} is not tiny (slope {slope})")
    return f0, slope


def mp_wave_numbers(K, Lambda, Gamma, mu, n_modes, dps=40, *, scan_step=SCAN_STEP,
                    return_info=False):
    """First ``n_modes`` wave numbers (ascending mpf list, exact 0 first if K == 0).

    Every root is located by a sign change of the scaled determinant evaluated in
    mpmath on a grid (geometric with ratio 1.02 for alpha < 1, uniform step
    ``scan_step`` above), same-sign local minima of |D| are re-scanned recursively
    with a finer grid, each bracket is refined with ``mpmath.findroot`` (Anderson,
    falling back to Illinois / bisection), and each root is verified to be a simple
    sign change with a Newton-step error at round-off level.  Result precision is
    ~``dps - 2`` digits (the determinant itself is evaluated with guard digits).

    With ``return_info=True`` a dict of diagnostics is returned as second value.
    """
    Kp = _parse_K(K)
    n_modes = int(n_modes)
    if n_modes <= 0:
        return ([], {}) if return_info else []
    info = {"n_evals": 0, "n_local_min_rescans": 0, "near_misses": []}
    with mp.workdps(dps):
        L, G, m = _params(Lambda, Gamma, mu)

        def f(x):
            info["n_evals"] += 1
            return mp_determinant(x, K, Lambda, Gamma, mu)

        roots = [mp.mpf(0)] if Kp is not None and Kp == 0 else []
        if len(roots) >= n_modes:
            return (roots[:n_modes], info) if return_info else roots[:n_modes]

        # lower end of the scan: far below the first positive root.  For K > 0 the
        # Rayleigh quotient of the rigid trial function X bounds alpha_1^4 <= K / I
        # with I = 1/3 + Lambda + Gamma + 2 mu, and alpha_1 is close to that bound
        # when K is small; for K = 0 the first elastic root is O(1).
        inertia = mp.mpf(1) / 3 + L + G + 2 * abs(m)
        a_lo = mp.mpf("1e-3")
        if Kp is not None and Kp > 0:
            a_lo = a_lo * min(mp.one, (Kp / inertia) ** mp.mpf(0.25))
        a_max = mp.pi * (n_modes + 10) + 10
        step = mp.mpf(scan_step)

        def grid():
            x = a_lo
            while x < 1:
                yield x
                x = x * _LOG_RATIO
            x = mp.one
            while x <= a_max:
                yield x
                x = x + step

        found = []

        sep = mp.mpf(10) ** (-(dps // 2))

        def add_root(lo, hi, flo, fhi):
            r = _refine(f, lo, hi, flo, fhi)
            # a grid point landing exactly on a root (D == 0) brackets it twice
            if any(abs(r - q) <= sep * (1 + r) for q in found[-2:]):
                return
            _verify_root(f, r, dps)
            found.append(r)

        def rescan(lo, hi, depth):
            """Finer scan of [lo, hi] (both ends have the same sign)."""
            info["n_local_min_rescans"] += 1
            n = _SUBDIV
            xs = [lo + (hi - lo) * k / n for k in range(n + 1)]
            fs = [f(x) for x in xs]
            for k in range(n):
                if _sign(fs[k]) != _sign(fs[k + 1]):
                    add_root(xs[k], xs[k + 1], fs[k], fs[k + 1])
            if depth >= _MAX_DEPTH:
                # still a same-sign minimum at the finest level: record it
                for k in range(1, n):
                    if (abs(fs[k]) < abs(fs[k - 1]) and abs(fs[k]) < abs(fs[k + 1])
                            and _sign(fs[k - 1]) == _sign(fs[k]) == _sign(fs[k + 1])):
                        info["near_misses"].append((xs[k], fs[k]))
                return
            for k in range(1, n):
                if (abs(fs[k]) < abs(fs[k - 1]) and abs(fs[k]) < abs(fs[k + 1])
                        and _sign(fs[k - 1]) == _sign(fs[k]) == _sign(fs[k + 1])):
                    rescan(xs[k - 1], xs[k + 1], depth + 1)

        it = grid()
        x_prev2, f_prev2 = None, None
        x_prev = next(it)
        f_prev = f(x_prev)
        for x in it:
            fx = f(x)
            if _sign(fx) != _sign(f_prev):
                add_root(x_prev, x, f_prev, fx)
            elif (f_prev2 is not None and abs(f_prev) < abs(f_prev2)
                  and abs(f_prev) < abs(fx) and _sign(f_prev2) == _sign(f_prev)):
                rescan(x_prev2, x, 1)
            x_prev2, f_prev2 = x_prev, f_prev
            x_prev, f_prev = x, fx
            if len(roots) + len(found) >= n_modes:
                break  # every root below x has been bracketed by now
        found.sort()
        roots.extend(found)
        if len(roots) < n_modes:
            raise RuntimeError(
                f"only {len(roots)} roots found below alpha = {a_max} "
                f"(K={K}, Lambda={Lambda}, Gamma={Gamma}, mu={mu})")
        for r1, r2 in zip(roots, roots[1:]):
            if not r2 > r1 + mp.mpf(10) ** (-(dps // 2)):
                raise RuntimeError(f"roots not distinct/ascending: {r1}, {r2}")
        roots = roots[:n_modes]
        info["min_spacing"] = min((b - a for a, b in zip(roots, roots[1:])), default=None)
    return (roots, info) if return_info else roots


# ---------------------------------------------------------------------------
# mode shapes
# ---------------------------------------------------------------------------

ModeShape = namedtuple("ModeShape", ["phi", "dphi", "d2phi", "d3phi"])


def _null_vector(r1, r2, r3):
    """Null vector of the (singular) 3x3 matrix: the largest of the three row cross
    products (they are all parallel for an exactly singular matrix)."""
    def cross(u, v):
        return (u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0])
    best, best_n = None, -1
    for u, v in ((r1, r2), (r1, r3), (r2, r3)):
        w = cross(u, v)
        n = mp.sqrt(sum(x * x for x in w))
        if n > best_n:
            best, best_n = w, n
    return tuple(x / best_n for x in best)


def mp_mode_coefficients(alpha, K, Lambda, Gamma, mu, dps=40):
    """Return ``(alpha, C1, C2, C4, work_dps)`` of the normalised mode (see
    :func:`mp_mode_shape`), all as mpf at ``work_dps`` digits.  ``alpha`` is first
    polished to ``work_dps`` digits with a secant iteration on the determinant."""
    with mp.workdps(dps):
        if _to_mpf(alpha) == 0:
            raise ValueError("alpha = 0 has no (C1, C2, C4) representation")
        wdps = dps + 2 * _guard_digits(_to_mpf(alpha)) + 10
    with mp.workdps(wdps):
        Kp = _parse_K(K)
        L, G, m = _params(Lambda, Gamma, mu)
        a0 = _to_mpf(alpha)
        a = mp.findroot(lambda x: _det_here(x, Kp, L, G, m), a0, solver="secant")
        if abs(a - a0) > mp.mpf(10) ** (-min(dps, 30) // 2) * (1 + abs(a0)):
            raise ValueError(f"alpha = {alpha} is not a root (polished to {a})")
        r1, r2, r3, _ = _rows(a, Kp, L, G, m)
        C1, C2, C4 = _null_vector(r1, r2, r3)
        # tip values for the norm
        c, s, chh, sh = mp.cos(a), mp.sin(a), mp.cosh(a), mp.sinh(a)
        y0 = C1 * (c - chh) + C2 * s + C4 * sh
        y1 = a * (C1 * (-s - sh) + C2 * c + C4 * chh)
        y2 = a ** 2 * (C1 * (-c - chh) - C2 * s + C4 * sh)
        y3 = a ** 3 * (C1 * (s - sh) - C2 * c + C4 * chh)
        # int_0^1 Phi^2 via the exact identity (valid for Phi'''' = a^4 Phi)
        #   4 a^4 int y^2 = [3 y y''' - y' y'' + X (a^4 y^2 - 2 y' y''' + y''^2)]_0^1
        # at X = 0: y = 0, y' = a (C2 + C4), y'' = -2 a^2 C1
        z1 = a * (C2 + C4)
        z2 = -2 * a ** 2 * C1
        upper = 3 * y0 * y3 - y1 * y2 + (a ** 4 * y0 ** 2 - 2 * y1 * y3 + y2 ** 2)
        lower = -z1 * z2
        integral = (upper - lower) / (4 * a ** 4)
        norm2 = integral + L * y0 ** 2 + G * y1 ** 2 + 2 * m * y0 * y1
        if not norm2 > 0:
            raise ValueError(f"non-positive modal mass {norm2} (inadmissible tip body?)")
        scale = 1 / mp.sqrt(norm2)
        # sign: Phi'(0) + Phi''(0) > 0
        if z1 + z2 < 0:
            scale = -scale
        elif z1 + z2 == 0:
            raise ValueError("Phi'(0) + Phi''(0) == 0: sign convention undefined")
        return a, C1 * scale, C2 * scale, C4 * scale, wdps


def mp_mode_shape(alpha, K, Lambda, Gamma, mu, dps=40):
    """Normalised mode shape at wave number ``alpha`` as a :class:`ModeShape`
    ``(phi, dphi, d2phi, d3phi)`` of mpmath callables ``X -> mpf``.

    Normalisation: ``int_0^1 Phi^2 dX + Lambda Phi(1)^2 + Gamma Phi'(1)^2
    + 2 mu Phi(1) Phi'(1) = 1``; sign: ``Phi'(0) + Phi''(0) > 0``.  ``alpha = 0``
    (only a root for K = 0) gives the rigid mode ``Phi = X / sqrt(1/3 + Lambda +
    Gamma + 2 mu)``.  Values are computed internally with guard digits (the
    cos/cosh basis cancels by ~0.434 alpha digits) and returned rounded to ``dps``.
    """
    Kp = _parse_K(K)
    if _to_mpf(alpha) == 0:
        if Kp is None or Kp != 0:
            raise ValueError("alpha = 0 is a wave number only for K = 0")
        with mp.workdps(dps + 10):
            L, G, m = _params(Lambda, Gamma, mu)
            n2 = mp.mpf(1) / 3 + L + G + 2 * m
            if not n2 > 0:
                raise ValueError("non-positive modal mass of the rigid mode")
            k = 1 / mp.sqrt(n2)

        def _r(v):
            with mp.workdps(dps):
                return +v

        return ModeShape(lambda X: _r(k * _to_mpf(X)), lambda X: _r(k),
                         lambda X: _r(mp.zero), lambda X: _r(mp.zero))

    a, C1, C2, C4, wdps = mp_mode_coefficients(alpha, K, Lambda, Gamma, mu, dps=dps)

    def make(order):
        def fun(X):
            with mp.workdps(wdps):
                x = a * _to_mpf(X)
                c, s, ch, sh = mp.cos(x), mp.sin(x), mp.cosh(x), mp.sinh(x)
                if order == 0:
                    v = C1 * (c - ch) + C2 * s + C4 * sh
                elif order == 1:
                    v = a * (C1 * (-s - sh) + C2 * c + C4 * ch)
                elif order == 2:
                    v = a ** 2 * (C1 * (-c - ch) - C2 * s + C4 * sh)
                else:
                    v = a ** 3 * (C1 * (s - sh) - C2 * c + C4 * ch)
            with mp.workdps(dps):
                return +v
        fun.__name__ = ["phi", "dphi", "d2phi", "d3phi"][order]
        return fun

    return ModeShape(make(0), make(1), make(2), make(3))
