"""The link's dimensionless frequency equation (seed eqs. 23-25, 32, 33).

The dimensionless mode shape (eq. 23) is

    Phi(X) = C1 (cos aX - cosh aX) + C2 sin aX + C4 sinh aX,

and the base-spring and tip-body conditions (eqs. 14-16) give the homogeneous system
F(alpha) [C1, C2, C4]^T = 0 of eq. 24, whose determinant is eq. 25:

    det F = -alpha * A(alpha) + K * B(alpha),
    A = P (1 - (Gamma Lambda - mu^2) a^4) + 2 Lambda a R + 2 Gamma a^3 cC + 2 mu a^2 Q,
    B = (1 + cC) - Lambda a P - Gamma a^3 Q + (Gamma Lambda - mu^2) a^4 (1 - cC) - 2 mu a^2 R,

with a = alpha, P = sin a cosh a - cos a sinh a, Q = sin a cosh a + cos a sinh a,
R = sin a sinh a and cC = cos a cosh a. K -> inf leaves B = 0 (eq. 32); a bare tip leaves
-a P + K (1 + cC) = 0 (eq. 33).

``frequency_matrix``, ``frequency_determinant`` and ``eq25`` evaluate the printed forms literally
(they overflow past alpha ~ 710 and lose digits to cancellation long before: use them for checks).
``characteristic_function`` is the form the solver uses: eq. 25 divided by ``cosh(alpha) (1 + K)``,
written with tanh and sech so that it stays bounded and cancellation-free at every alpha, with
Taylor series for the two differences that cancel at small alpha.

Erratum: det F = -2 x (eq. 25) identically (the printed eq. 25 drops a constant factor -2, which
does not move the roots).
"""

from __future__ import annotations

import numpy as np

from . import _kernels

__all__ = [
    "frequency_matrix",
    "frequency_determinant",
    "eq25",
    "characteristic_function",
]


def frequency_matrix(alpha, K, Lambda=0.0, Gamma=0.0, mu=0.0) -> np.ndarray:
    """The 3x3 coefficient matrix F(alpha) of eq. 24 (literal cos/cosh form).

    Parameters
    ----------
    alpha : array_like
        Dimensionless wave number(s) alpha (eq. 21).
    K, Lambda, Gamma, mu : array_like
        Dimensionless groups (eqs. 9-12), broadcast with ``alpha``. ``K = inf`` replaces the first
        row (the base-spring condition, eq. 14, divided by K) by the clamped condition Phi'(0) = 0.

    Returns
    -------
    numpy.ndarray, shape ``broadcast(...).shape + (3, 3)``
        Rows: eq. 14 / alpha, eq. 15 / alpha^2, eq. 16 / alpha^3; columns: C1, C2, C4.
    """
    a, K, L, G, m = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, K, Lambda, Gamma, mu)))
    c, s, ch, sh = np.cos(a), np.sin(a), np.cosh(a), np.sinh(a)
    F = np.empty(a.shape + (3, 3))
    clamped = np.isinf(K)
    Kf = np.where(clamped, 0.0, K)
    F[..., 0, 0] = np.where(clamped, 0.0, -2 * a)
    F[..., 0, 1] = np.where(clamped, -1.0, -Kf)
    F[..., 0, 2] = np.where(clamped, -1.0, -Kf)
    F[..., 1, 0] = -c - ch + G * a**3 * (s + sh) - m * a**2 * (c - ch)
    F[..., 1, 1] = -s - G * a**3 * c - m * a**2 * s
    F[..., 1, 2] = sh - G * a**3 * ch - m * a**2 * sh
    F[..., 2, 0] = s - sh + L * a * (c - ch) + m * a**2 * (-s - sh)
    F[..., 2, 1] = -c + L * a * s + m * a**2 * c
    F[..., 2, 2] = ch + L * a * sh + m * a**2 * ch
    return F


def frequency_determinant(alpha, K, Lambda=0.0, Gamma=0.0, mu=0.0) -> np.ndarray:
    """det F(alpha) of eq. 24, by LU factorisation of :func:`frequency_matrix`."""
    return np.linalg.det(frequency_matrix(alpha, K, Lambda, Gamma, mu))


def eq25(alpha, K, Lambda=0.0, Gamma=0.0, mu=0.0) -> np.ndarray:
    """The closed-form determinant of eq. 25, literally as printed (finite K only).

    Equals :func:`frequency_determinant`; see the module docstring for the grouping into A and B.
    """
    a, K, L, G, m = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, K, Lambda, Gamma, mu)))
    c, s, ch, sh = np.cos(a), np.sin(a), np.cosh(a), np.sinh(a)
    braces_a = (s * ch - c * sh + 2 * L * a * s * sh + 2 * G * a**3 * c * ch
                + 2 * m * a**2 * (s * ch + c * sh) + G * L * a**4 * (sh * c - s * ch)
                + m**2 * a**4 * (s * ch - c * sh))
    braces_b = (1 + c * ch - L * a * (s * ch - c * sh) - G * a**3 * (s * ch + c * sh)
                + G * L * a**4 * (1 - c * ch) - m**2 * a**4 * (1 - c * ch) - 2 * m * a**2 * s * sh)
    return -a * braces_a + K * braces_b


def characteristic_function(alpha, K, Lambda=0.0, Gamma=0.0, mu=0.0) -> np.ndarray:
    """Bounded form of eq. 25: ``(-alpha A + K B) / (cosh(alpha) (1 + K))``.

    Its zeros in alpha > 0 are exactly the wave numbers (eq. 21); it is B / cosh alpha for
    ``K = inf`` (eq. 32) and ``-alpha A / cosh alpha`` for ``K = 0``, whose fourfold zero at alpha = 0
    is the rigid mode. Written with sin, cos, tanh and sech, every term is bounded by a polynomial
    in alpha, so it evaluates at any alpha without overflow; P and 1 - cos cosh, which cancel at
    small alpha, come from their Taylor series below alpha = 1.

    Parameters
    ----------
    alpha, K, Lambda, Gamma, mu : array_like
        Wave number and dimensionless groups, broadcast together.

    Returns
    -------
    numpy.ndarray
        Same sign as eq. 25 (and opposite to det F, which is -2 times eq. 25).
    """
    return _kernels.char_ufunc(alpha, K, Lambda, Gamma, mu)
