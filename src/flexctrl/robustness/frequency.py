"""Frequency responses of sampled loops, frequency grids refined at their poles, and the mu upper bound.

The building blocks of :mod:`flexctrl.robustness.loop_analysis` (its docstring gives the
conventions): :func:`response` evaluates C (zI - A)^-1 B + D by batched LU solves on A itself (no
transfer function: at 10-50 states its coefficients lose every digit), :func:`frequency_grid` puts
dense stretches around lightly damped poles, and :func:`structured_singular_value` is the D-scaled
upper bound of mu for independent complex scalar perturbations.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

__all__ = ["LIGHT_DAMPING", "frequency_grid", "response", "structured_singular_value"]

#: damping ratio below which a pole gets its own dense stretch of frequency grid
LIGHT_DAMPING = 0.3
#: grid spacing around a lightly damped pole, in units of its half-power half-width |Re s|
_STEP = 0.125
#: half-span of that stretch, in the same units
_SPAN = 10.0


def response(A, B, C, D, z) -> np.ndarray:
    """C (z I - A)^-1 B + D at the points z by batched LU solves on A itself, shape (n_z, p, m).

    A point on a pole (a singular z I - A) gives inf entries instead of an exception.
    """
    A, B, C, D = (np.asarray(v, float) for v in (A, B, C, D))
    z = np.atleast_1d(np.asarray(z, complex))
    n, m = B.shape
    out = np.empty((z.size, C.shape[0], m), complex)
    ident = np.eye(n)
    Bc = B.astype(complex)
    for k in range(0, z.size, 128):
        zz = z[k:k + 128]
        M = zz[:, None, None] * ident - A
        try:
            X = np.linalg.solve(M, np.broadcast_to(Bc, (zz.size, n, m)))
        except np.linalg.LinAlgError:  # a point exactly on a pole: evaluate one by one
            X = np.empty((zz.size, n, m), complex)
            for j in range(zz.size):
                try:
                    X[j] = np.linalg.solve(M[j], Bc)
                except np.linalg.LinAlgError:
                    X[j] = np.inf
        out[k:k + 128] = C @ X + D
    return out


def _continuous_poles(z, dt):
    """s = ln z / dt (z = 0, a buffer or deadbeat pole, maps to -inf)."""
    z = np.asarray(z, complex)
    out = np.full(z.shape, complex(-math.inf, 0.0))
    nz = z != 0
    out[nz] = np.log(z[nz]) / dt
    return out


def frequency_grid(poles_s, dt: float, *, n_log: int = 400, w_min: float | None = None) -> np.ndarray:
    """Frequency grid [rad/s] on [w_min, pi/dt] that resolves every lightly damped pole.

    Rule: a log grid of ``n_log`` points from ``w_min`` to Nyquist pi/dt, plus, around every pole
    s = -zeta omega_n + j omega_d with omega_d > 0, omega_n >= w_min and zeta < 0.3, the points
    omega_d + (k + 1/2) h, |k + 1/2| <= 80, with h = |Re s| / 8: an eighth of the resonance's
    half-power half-width zeta omega_n, floored at 1e-6 omega_n for an undamped pole. A pole's
    response 1 / (j omega - s) peaks at omega_d with half-width |Re s|; sampled every h, the
    sampled peak is within 1 - 1 / sqrt(1 + (h / 2 |Re s|)^2) = 0.2 % of the true one. The
    half-step offset keeps the grid off an undamped pole itself.

    Parameters
    ----------
    poles_s : array_like of complex
        Continuous-equivalent poles s = ln z / dt [1/s] (open and closed loop; -inf entries, the
        images of z = 0, are ignored).
    dt : float
        Sample period [s].
    w_min : float, optional
        Lowest frequency [rad/s]; default the smaller of 0.01 rad/s and a tenth of the slowest
        pole's natural frequency above 1e-4 rad/s (poles below that are rigid-body or integrator
        poles at z = 1, moved off it only by rounding).
    """
    nyq = math.pi / dt
    s = np.asarray(poles_s, complex).ravel()
    s = s[np.isfinite(s)]
    wn = np.abs(s)
    if w_min is None:
        slow = wn[wn > 1e-4]
        w_min = min(1e-2, 0.1 * float(slow.min())) if slow.size else 1e-2
    parts = [np.geomspace(w_min, nyq, n_log), [nyq]]
    offsets = (np.arange(-_SPAN / _STEP, _SPAN / _STEP) + 0.5) * _STEP
    for p in s[(s.imag > 0) & (wn >= w_min)]:
        if -p.real / abs(p) < LIGHT_DAMPING:
            h = max(abs(p.real), 1e-6 * abs(p))
            parts.append(p.imag + offsets * h)
    w = np.concatenate(parts)
    return np.unique(w[(w >= w_min) & (w <= nyq)])


def structured_singular_value(M: np.ndarray) -> float:
    """D-scaled upper bound of mu(M) for n independent complex scalar perturbations.

    inf over positive diagonal D of sigma_max(D M D^-1): a convex problem in log D (Sezginer and
    Overton 1990), started from an Osborne balance and finished by Brent's method (n = 2) or
    Nelder-Mead; for n <= 3 scalar blocks the bound is mu itself (Doyle 1982). ``M`` has shape
    (n, n); n = 1 gives |M|.
    """
    M = np.asarray(M, complex)
    n = M.shape[0]
    if n == 1:
        return float(abs(M[0, 0]))
    x0 = _osborne(M[None])[0]
    x0 = x0[1:] - x0[0]

    def f(x):
        d = np.exp(np.concatenate([[0.0], np.atleast_1d(x)]))
        return float(np.linalg.norm(d[:, None] * M / d[None, :], 2))

    if n == 2:
        r = scipy.optimize.minimize_scalar(f, bracket=(x0[0] - 0.5, x0[0] + 0.5), method="brent",
                                           options={"xtol": 1e-10})
    else:
        r = scipy.optimize.minimize(f, x0, method="Nelder-Mead",
                                    options={"xatol": 1e-10, "fatol": 1e-13, "maxiter": 4000})
    return float(min(r.fun, f(x0), np.linalg.norm(M, 2)))


def _osborne(M: np.ndarray, iterations: int = 20) -> np.ndarray:
    """log d of the Osborne balance of each |M_k| (off-diagonal row and column norms of D M D^-1
    made equal), M of shape (n_w, n, n); returns shape (n_w, n)."""
    a = np.abs(M)
    idx = np.arange(M.shape[1])
    a[:, idx, idx] = 0.0
    x = np.zeros(M.shape[:2])
    for _ in range(iterations):
        for i in idx:
            e = np.exp(x - x[:, i:i + 1])
            r = np.linalg.norm(a[:, i, :] / e, axis=1)  # row i of D |M| D^-1
            c = np.linalg.norm(a[:, :, i] * e, axis=1)  # column i
            ok = (r > 0) & (c > 0)
            x[ok, i] += 0.5 * np.log(c[ok] / r[ok])
    return x


def _balanced_norm(M: np.ndarray) -> np.ndarray:
    """sigma_max(D M D^-1) with D the Osborne balance of each M_k: a cheap upper bound of mu."""
    d = np.exp(_osborne(M))
    return np.linalg.norm(d[:, :, None] * M / d[:, None, :], 2, axis=(1, 2))
