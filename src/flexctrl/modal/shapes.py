"""Eq. 30-normalised mode shapes of the link, evaluated without cancellation, and their integrals.

A mode Phi_j(X) solves Phi'''' = alpha_j^4 Phi on [0, 1] with the seed's boundary conditions
(eqs. 13-16). Evaluating eq. 23 literally mixes cosh(alpha X) ~ e^alpha / 2 with O(1) results and
loses every digit past mode ~12. Instead each mode is written in a basis that stays bounded:

* alpha >= 1: combinations of {cos aX, sin aX, e^{-aX}, e^{-a(1-X)}} (all bounded by 1 on [0, 1]);
* alpha < 1: the Krylov-Duncan functions T, U, V of z = aX (z^r/r! + z^(r+4)/(r+4)! + ...),
  summed as series, which do not cancel at small alpha where the bounded basis degenerates.

The base conditions (eqs. 13-14) are built into the basis (see :func:`_basis`), so each mode is a
combination of two functions; its two coefficients span the null space of the 2x2 tip matrix
(eqs. 15-16 with each row scaled to unit size), found by SVD. Normalisation is eq. 30 with P = 1 (the printed eq. 31 has a
typo in its mu term):

    <Phi_j, Phi_k> = int_0^1 Phi_j Phi_k dX + Lambda Phi_j(1) Phi_k(1) + Gamma Phi_j'(1) Phi_k'(1)
                     + mu [Phi_j'(1) Phi_k(1) + Phi_j(1) Phi_k'(1)] = delta_jk,

which makes every mode's modal mass the link mass rho*l in SI units. Sign convention: each mode has
Phi'(0) + Phi''(0) > 0, i.e. positive spring deflection for 0 < K < inf, positive base curvature for a
clamped base (K = inf) and positive base slope for a pinned one (K = 0). The rigid mode of a pinned
base (K = 0, alpha = 0) is Phi = X / sqrt(1/3 + Lambda + Gamma + 2 mu).

Integrals use Gauss-Legendre quadrature with enough nodes for the highest mode kept (its error is
below 1e-14 for the products of two modes, checked in the tests against an independent reference).

This module is over the upper layers' ~500-line guideline on purpose: the bounded basis, its numba
kernels and the eq. 30 normalisation share one set of conventions (row scalings, the Krylov switch
at alpha = 1), and splitting them would spread those invariants over files that each need all of them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from ..errors import ParameterError
from . import _kernels
from .roots import INBOARD_RATIO_MAX, K_RANGE, TIP_GROUP_MAX, _ADMISSIBLE_RTOL, check_groups, check_n_modes, wave_numbers

__all__ = ["ModeShapes", "ModalIntegrals", "mode_shapes", "modal_integrals", "quadrature", "MAX_SHAPE_MODES"]

_SMALL = 1.0
#: Largest ``n_modes`` of :func:`mode_shapes` / :func:`modal_integrals`: the shapes are tabulated at
#: 64 + 1.2 alpha_max ~ 3.8 n_modes quadrature nodes, so memory grows like n_modes^2 (measured peak
#: ~1 GB at 1000 modes, where the eq. 30 orthonormality error has grown to 2e-12).
MAX_SHAPE_MODES = 1000


def _krylov_all(z: np.ndarray) -> np.ndarray:
    """Krylov functions S, T, U, V of z (|z| <= 1): sums of z^(4k+r)/(4k+r)!, shape (4,) + z.shape."""
    out = np.zeros((4,) + z.shape)
    term = np.ones_like(z)
    for k in range(36):  # z^35/35! < 1e-40 for |z| <= 1
        out[k % 4] += term
        term = term * z / (k + 1)
    return out


def _base_all(alpha: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Scaled derivatives d = 0..3 (divided by alpha^d) of three solutions of Phi^(4) = a^4 Phi.

    Each has Phi(0) = 0; at X = 0 their (Phi'/a, Phi''/a^2) are (1, 0), (0, 1) and (0, 0):

    * alpha >= 1: g_a = sin aX, g_b = (e^{-aX} + sin aX - cos aX) / 2,
      g_c = e^{-a(1-X)} - e^{-a} (2 sin aX + e^{-aX}), all bounded on [0, 1];
    * alpha < 1: the Krylov functions T, U, V of z = aX (sums of z^(4k+r)/(4k+r)!, r = 1, 2, 3).

    Returns an array of shape (4, 3, n_modes, len(X)): [derivative, function, mode, point].
    """
    a = alpha[:, None]
    z = a * X[None, :]
    big = alpha >= _SMALL
    out = np.empty((4, 3) + z.shape)
    if np.any(big):
        zb, ab = z[big], a[big]
        cz, sz = np.cos(zb), np.sin(zb)
        em = np.exp(-zb)
        ep = np.exp(-ab * (1.0 - X[None, :]))
        ea = np.exp(-ab)
        for d, (cos_d, sin_d) in enumerate(((cz, sz), (-sz, cz), (-cz, -sz), (sz, -cz))):
            em_d = em if d % 2 == 0 else -em
            out[d, 0][big] = sin_d
            out[d, 1][big] = 0.5 * (em_d + sin_d - cos_d)
            out[d, 2][big] = ep - ea * (2.0 * sin_d + em_d)
    if not np.all(big):
        kr = _krylov_all(z[~big])
        # d/dz of Krylov order r is order r - 1 (mod 4); T, U, V are orders 1, 2, 3
        for d in range(4):
            for i, r in enumerate((1, 2, 3)):
                out[d, i][~big] = kr[(r - d) % 4]
    return out


def _basis_all(alpha: np.ndarray, K: float, X: np.ndarray) -> np.ndarray:
    """Scaled derivatives of each mode's two basis functions, shape (4, n_modes, 2, len(X)).

    F1 = (a g_a + K g_b) / (a + K) satisfies the base conditions (eqs. 13-14) exactly
    (F1 = g_b for K = inf); F2 = g_c has zero value, slope and curvature at the base. Building
    eq. 14 into the basis, rather than imposing it as a row, keeps Phi''(0) = K Phi'(0) to
    rounding even when Phi'(0) ~ 1/K is tiny.
    """
    g = _base_all(alpha, X)
    a = alpha[None, :, None]
    if math.isinf(K):
        f1 = g[:, 1]
    elif K == 0.0:
        f1 = g[:, 0]  # also at the rigid mode's a = 0, whose shape is added separately
    else:
        f1 = (a * g[:, 0] + K * g[:, 1]) / (a + K)
    return np.stack([f1, g[:, 2]], axis=2)


def _combine(coef: np.ndarray, alpha: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Derivatives d = 0..3 of the modes from basis values: shape (4, n_modes, n_points)."""
    vals = np.einsum("mi,dmix->dmx", coef, basis)
    return vals * (alpha[None, :, None] ** np.arange(4)[:, None, None])


@dataclass(frozen=True, eq=False)
class ModeShapes:
    """Eq. 30-normalised modes of one link (see module docstring for basis and sign convention).

    Attributes
    ----------
    K, Lambda, Gamma, mu : float
        Dimensionless groups (eqs. 9-12).
    alpha : numpy.ndarray, shape (n_modes,)
        Wave numbers (eq. 21), ascending; the natural frequencies are alpha^2 / tau rad/s (eq. 3).
    mass_matrix : numpy.ndarray, shape (n_modes, n_modes)
        Eq. 30 inner products <Phi_j, Phi_k> (the identity to rounding).
    stiffness_matrix : numpy.ndarray, shape (n_modes, n_modes)
        int Phi_j'' Phi_k'' dX + K Phi_j'(0) Phi_k'(0) (diag(alpha^4) to rounding).
    int_phi : numpy.ndarray, shape (n_modes,)
        int_0^1 Phi_j dX.
    int_x_phi : numpy.ndarray, shape (n_modes,)
        int_0^1 X Phi_j dX.
    int_phi_phi : numpy.ndarray, shape (n_modes, n_modes)
        int_0^1 Phi_j Phi_k dX (without the tip-body terms).
    phi_tip, dphi_tip : numpy.ndarray, shape (n_modes,)
        Phi_j(1) and Phi_j'(1).
    dphi_base, ddphi_base : numpy.ndarray, shape (n_modes,)
        Phi_j'(0) (spring deflection per unit modal coordinate) and Phi_j''(0) (base curvature).
    """

    K: float
    Lambda: float
    Gamma: float
    mu: float
    alpha: np.ndarray
    _coef: np.ndarray = field(repr=False)
    mass_matrix: np.ndarray = field(init=False, repr=False)
    stiffness_matrix: np.ndarray = field(init=False, repr=False)
    int_phi: np.ndarray = field(init=False, repr=False)
    int_x_phi: np.ndarray = field(init=False, repr=False)
    int_phi_phi: np.ndarray = field(init=False, repr=False)
    phi_tip: np.ndarray = field(init=False, repr=False)
    dphi_tip: np.ndarray = field(init=False, repr=False)
    dphi_base: np.ndarray = field(init=False, repr=False)
    ddphi_base: np.ndarray = field(init=False, repr=False)
    _values: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        X, w = self.quadrature()
        # one evaluation at the nodes and both ends (``mode_shapes`` passes it in)
        v = self._values if self._values is not None else self._evaluate_all(np.concatenate([X, [0.0, 1.0]]))
        object.__setattr__(self, "_values", None)
        phi, dd = v[0, :, :-2], v[2, :, :-2]
        tip, dtip = v[0, :, -1], v[1, :, -1]
        dbase, ddbase = v[1, :, -2], v[2, :, -2]
        ipp = (phi * w) @ phi.T
        L, G, m = self.Lambda, self.Gamma, self.mu
        mass = ipp + L * np.outer(tip, tip) + G * np.outer(dtip, dtip) + m * (np.outer(dtip, tip) + np.outer(tip, dtip))
        if math.isinf(self.K):
            spring = np.zeros((self.n_modes, self.n_modes))
        else:
            spring = self.K * np.outer(dbase, dbase)
        stiff = (dd * w) @ dd.T + spring
        # symmetric by construction; remove the rounding asymmetry of the products
        mass, stiff, ipp = ((v + v.T) / 2 for v in (mass, stiff, ipp))
        values = dict(
            mass_matrix=mass, stiffness_matrix=stiff, int_phi=phi @ w, int_x_phi=phi @ (w * X),
            int_phi_phi=ipp, phi_tip=tip, dphi_tip=dtip, dphi_base=dbase, ddphi_base=ddbase,
        )
        for name, v in values.items():
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def n_modes(self) -> int:
        """Number of modes."""
        return self.alpha.size

    def quadrature(self, n_nodes: int | None = None):
        """Gauss-Legendre nodes X and weights w on [0, 1], enough for products of two modes."""
        return quadrature(float(np.max(self.alpha)), n_nodes)

    def evaluate(self, X, derivative: int = 0) -> np.ndarray:
        """Derivative ``derivative`` (0..3) of every mode at points X in [0, 1].

        Parameters
        ----------
        X : array_like, shape (n_points,)
            Dimensionless abscissae x / l.
        derivative : int
            d in 0..3: d^d Phi_j / dX^d.

        Returns
        -------
        numpy.ndarray, shape (n_modes, n_points)
        """
        if derivative not in (0, 1, 2, 3):
            raise ParameterError(f"derivative must be 0, 1, 2 or 3, got {derivative!r}")
        X = np.atleast_1d(np.asarray(X, dtype=float))
        if X.ndim != 1 or np.any(~np.isfinite(X)) or np.any(X < 0) or np.any(X > 1):
            raise ParameterError(f"X must be a 1-D array of points in [0, 1], got {X!r}")
        return self._evaluate_all(X)[derivative]

    def _evaluate_all(self, X: np.ndarray) -> np.ndarray:
        """Derivatives 0..3 of every mode at X, shape (4, n_modes, len(X))."""
        vals = _combine(self._coef, self.alpha, _basis_all(self.alpha, self.K, X))
        if self.K == 0.0:
            c = 1.0 / math.sqrt(1.0 / 3.0 + self.Lambda + self.Gamma + 2.0 * self.mu)
            vals[0, 0] += c * X
            vals[1, 0] += c
        return vals


def quadrature(alpha_max: float, n_nodes: int | None = None):
    """Gauss-Legendre nodes X and weights w on [0, 1] for products of modes up to ``alpha_max``.

    The default ``64 + 1.2 alpha_max`` nodes resolve both the oscillation (wave number up to
    2 alpha_max in a product) and the boundary layers e^{-aX} of the highest mode.
    """
    if n_nodes is None:
        n_nodes = 64 + int(math.ceil(1.2 * alpha_max))
    return _gauss_legendre(int(n_nodes))


@functools.lru_cache(maxsize=64)
def _gauss_legendre(n_nodes: int):
    # leggauss costs ~10 ms at a few hundred nodes; parameter sweeps rebuild modes thousands of times
    x, w = np.polynomial.legendre.leggauss(n_nodes)
    X, W = 0.5 * (x + 1.0), 0.5 * w
    X.setflags(write=False)
    W.setflags(write=False)
    return X, W


def _tip_matrix(alpha, K, L, G, m) -> np.ndarray:
    """Scaled 2x2 tip-condition matrices (eqs. 15-16) of each alpha in the modes' basis, (n, 2, 2)."""
    b1 = _basis_all(alpha, K, np.array([1.0]))[..., 0]
    a = alpha[:, None]
    B = np.empty((alpha.size, 2, 2))
    # rows scaled by their size; |mu| because a signed mu (inboard centre) could zero 1 + a^2 mu
    B[:, 0] = (b1[2] - a**3 * G * b1[1] - a**2 * m * b1[0]) / (1.0 + a**3 * G + a**2 * abs(m))
    B[:, 1] = (b1[3] + a * L * b1[0] + a**2 * m * b1[1]) / (1.0 + a * L + a**2 * abs(m))
    return B


_SHAPE_LIMIT_WHY = ("mode shapes are tabulated at ~3.8 n_modes quadrature nodes, so their memory grows like "
                    "n_modes**2 (about 1 GB at the limit); use wave_numbers for the frequencies alone")


def mode_shapes(K, Lambda=None, Gamma=None, mu=None, *, n_modes: int,
                allow_inadmissible: bool = False) -> ModeShapes:
    """The first ``n_modes`` eq. 30-normalised mode shapes of a link.

    Parameters
    ----------
    K : float or DimensionlessGroups
        Scalar K (eq. 9), ``numpy.inf`` for a clamped base; or all four groups as a
        :class:`~flexctrl.params.DimensionlessGroups` (then omit the other three).
    Lambda, Gamma, mu : float, optional
        Scalar dimensionless groups (eqs. 10-12), 0 when omitted; mu is signed. Types and supported
        ranges as in :func:`~flexctrl.modal.roots.wave_numbers`.
    n_modes : int
        Number of modes, 1 <= n_modes <= ``MAX_SHAPE_MODES`` = 1000 (memory grows like n_modes^2).
    allow_inadmissible : bool
        As in :func:`~flexctrl.modal.roots.wave_numbers` (a non-physical tip body; the eq. 30
        "norm" may then be indefinite and normalisation fails for such a mode).

    Returns
    -------
    ModeShapes
        With ``.alpha``, ``.evaluate(X, derivative)``, the mass and stiffness inner-product
        matrices and the modal integrals.
    """
    n_modes = check_n_modes(n_modes, limit=MAX_SHAPE_MODES, why=_SHAPE_LIMIT_WHY)
    K, L, G, m, _ = check_groups(K, Lambda, Gamma, mu, allow_inadmissible=allow_inadmissible)
    if K.ndim != 0:
        raise ParameterError(
            f"mode_shapes takes scalar groups, got arrays of shape {K.shape}; loop over parameter sets"
        )
    K, L, G, m = float(K), float(L), float(G), float(m)
    alpha = np.asarray(wave_numbers(K, L, G, m, n_modes=n_modes, allow_inadmissible=allow_inadmissible))
    coef = np.zeros((alpha.size, 2))
    flex = alpha > 0
    if np.any(flex):
        _, _, vh = np.linalg.svd(_tip_matrix(alpha[flex], K, L, G, m))
        coef[flex] = vh[:, -1, :]
    # Normalise (eq. 30) and fix the sign, using the unnormalised shapes at the nodes and ends.
    X, w = quadrature(float(np.max(alpha)))
    vals = _combine(coef, alpha, _basis_all(alpha, K, np.concatenate([X, [0.0, 1.0]])))
    phi = vals[0, :, :-2]
    v0 = vals[0, :, -2:]
    v1 = vals[1, :, -2:]
    v2, v3 = vals[2, :, -2], vals[3, :, -2]
    norm2 = (phi**2) @ w + L * v0[:, 1] ** 2 + G * v1[:, 1] ** 2 + 2 * m * v0[:, 1] * v1[:, 1]
    if np.any(norm2[flex] <= 0):
        raise ParameterError(
            f"the eq. 30 norm of a mode is not positive for Lambda={L}, Gamma={G}, mu={m}: the tip "
            "body is inadmissible and its modes cannot be normalised"
        )
    scale = np.ones_like(alpha)
    scale[flex] = 1.0 / np.sqrt(norm2[flex])
    key = v1[:, 0] + v2
    tiny = np.abs(key) <= 1e-10 * (np.abs(v1[:, 0]) + np.abs(v2) + np.abs(v3))
    key = np.where(tiny, v3, key)
    scale = np.where(key < 0, -scale, scale)
    coef = coef * scale[:, None]
    vals *= scale[None, :, None]
    if K == 0.0:  # the rigid mode (alpha = 0): Phi = c X
        c = 1.0 / math.sqrt(1.0 / 3.0 + L + G + 2.0 * m)
        Xall = np.concatenate([X, [0.0, 1.0]])
        vals[0, 0] += c * Xall
        vals[1, 0] += c
    return ModeShapes(K=K, Lambda=L, Gamma=G, mu=m, alpha=alpha, _coef=coef, _values=vals)


# --------------------------------------------------------------------------------------------
# Lean path for parameter sweeps: the modal integrals only, as one compiled kernel
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ModalIntegrals:
    """What a model needs of one link's modes (the numbers :class:`ModeShapes` also holds).

    Attributes
    ----------
    alpha : numpy.ndarray, shape (n_modes,)
        Certified wave numbers (eq. 21), ascending.
    int_phi, int_x_phi : numpy.ndarray, shape (n_modes,)
        int_0^1 Phi_j dX and int_0^1 X Phi_j dX.
    int_phi_phi : numpy.ndarray, shape (n_modes, n_modes)
        int_0^1 Phi_j Phi_k dX (symmetric).
    phi_tip, dphi_tip, dphi_base, ddphi_base : numpy.ndarray, shape (n_modes,)
        Phi_j(1), Phi_j'(1), Phi_j'(0), Phi_j''(0).
    """

    alpha: np.ndarray
    int_phi: np.ndarray
    int_x_phi: np.ndarray
    int_phi_phi: np.ndarray
    phi_tip: np.ndarray
    dphi_tip: np.ndarray
    dphi_base: np.ndarray
    ddphi_base: np.ndarray


@numba.njit(**_kernels._JIT)
def _base_point(a, x, out):
    """Scaled derivatives of g_a, g_b, g_c at one point (as :func:`_base_all`): out[d, i]."""
    z = a * x
    if a >= _SMALL:
        cz, sz = math.cos(z), math.sin(z)
        em = math.exp(-z)
        ep = math.exp(-a * (1.0 - x))
        ea = math.exp(-a)
        for d in range(4):
            r = d % 4
            if r == 0:
                cd, sd = cz, sz
            elif r == 1:
                cd, sd = -sz, cz
            elif r == 2:
                cd, sd = -cz, -sz
            else:
                cd, sd = sz, -cz
            emd = em if d % 2 == 0 else -em
            out[d, 0] = sd
            out[d, 1] = 0.5 * (emd + sd - cd)
            out[d, 2] = ep - ea * (2.0 * sd + emd)
    else:
        kr = np.zeros(4)
        term = 1.0
        for k in range(36):
            kr[k % 4] += term
            term = term * z / (k + 1)
        for d in range(4):
            for i in range(3):
                out[d, i] = kr[(i + 1 - d) % 4]


@numba.njit(**_kernels._JIT)
def _basis_point(a, K, x, out2, tmp):
    """Scaled derivatives of F1, F2 (as :func:`_basis_all`) at one point: out2[d, 0..1]."""
    _base_point(a, x, tmp)
    for d in range(4):
        if math.isinf(K):
            out2[d, 0] = tmp[d, 1]
        elif K == 0.0:
            out2[d, 0] = tmp[d, 0]
        else:
            out2[d, 0] = (a * tmp[d, 0] + K * tmp[d, 1]) / (a + K)
        out2[d, 1] = tmp[d, 2]


@numba.njit(**_kernels._JIT)
def _modal_integrals_kernel(alpha, K, L, G, m, X, W):
    """Compiled transcription of :func:`mode_shapes` restricted to the modal integrals (alpha > 0).

    Returns (vec, ipp, ok): vec rows int_phi, int_x_phi, phi_tip, dphi_tip, dphi_base, ddphi_base;
    ipp = int Phi_j Phi_k dX (symmetric by construction); ok False if a norm is not positive.
    """
    n = alpha.size
    nx = X.size
    phi = np.empty((n, nx))
    ends = np.empty((n, 4, 2))  # [mode, derivative, (X = 0, X = 1)]
    tmp = np.empty((4, 3))
    b = np.empty((4, 2))
    Bm = np.empty((2, 2))
    coef = np.empty(2)
    for j in range(n):
        a = alpha[j]
        # the 2x2 tip matrix (eqs. 15-16, rows scaled) and its null vector
        _basis_point(a, K, 1.0, b, tmp)
        d0 = 1.0 + a**3 * G + a**2 * abs(m)  # |mu|: see _tip_matrix
        d1 = 1.0 + a * L + a**2 * abs(m)
        for i in range(2):
            Bm[0, i] = (b[2, i] - a**3 * G * b[1, i] - a**2 * m * b[0, i]) / d0
            Bm[1, i] = (b[3, i] + a * L * b[0, i] + a**2 * m * b[1, i]) / d1
        # null vector = the perpendicular of the dominant right singular vector (in 2-D the right
        # singular vectors are orthogonal): the dominant eigenvector of S = B^T B, well separated
        p = Bm[0, 0] ** 2 + Bm[1, 0] ** 2
        q = Bm[0, 0] * Bm[0, 1] + Bm[1, 0] * Bm[1, 1]
        r = Bm[0, 1] ** 2 + Bm[1, 1] ** 2
        lam = 0.5 * (p + r) + math.hypot(0.5 * (p - r), q)
        u0, u1 = lam - r, q
        w0, w1 = q, lam - p
        if u0 * u0 + u1 * u1 < w0 * w0 + w1 * w1:
            u0, u1 = w0, w1
        nu = math.hypot(u0, u1)
        coef[0] = -u1 / nu
        coef[1] = u0 / nu
        if a >= _SMALL:  # values only (d = 0) at the nodes: the hot loop
            ea = math.exp(-a)
            if math.isinf(K):
                c1, c2 = 0.0, 1.0
            else:
                c1, c2 = a / (a + K), K / (a + K)
            for k in range(nx):
                z = a * X[k]
                sz, cz, em = math.sin(z), math.cos(z), math.exp(-z)
                f1 = c1 * sz + c2 * 0.5 * (em + sz - cz)
                f2 = math.exp(-a * (1.0 - X[k])) - ea * (2.0 * sz + em)
                phi[j, k] = coef[0] * f1 + coef[1] * f2
        else:
            for k in range(nx):
                _basis_point(a, K, X[k], b, tmp)
                phi[j, k] = coef[0] * b[0, 0] + coef[1] * b[0, 1]
        for e in range(2):
            _basis_point(a, K, float(e), b, tmp)
            ad = 1.0
            for d in range(4):
                ends[j, d, e] = (coef[0] * b[d, 0] + coef[1] * b[d, 1]) * ad
                ad *= a
        norm2 = 0.0
        for k in range(nx):
            norm2 += phi[j, k] ** 2 * W[k]
        tip, dtip = ends[j, 0, 1], ends[j, 1, 1]
        norm2 += L * tip**2 + G * dtip**2 + 2.0 * m * tip * dtip
        if not norm2 > 0.0:
            return np.zeros((6, n)), np.zeros((n, n)), False
        scale = 1.0 / math.sqrt(norm2)
        v1, v2, v3 = ends[j, 1, 0], ends[j, 2, 0], ends[j, 3, 0]
        key = v1 + v2
        if abs(key) <= 1e-10 * (abs(v1) + abs(v2) + abs(v3)):
            key = v3
        if key < 0.0:
            scale = -scale
        for k in range(nx):
            phi[j, k] *= scale
        for d in range(4):
            for e in range(2):
                ends[j, d, e] *= scale
    vec = np.zeros((6, n))  # int_phi, int_x_phi, phi_tip, dphi_tip, dphi_base, ddphi_base
    ipp = np.zeros((n, n))
    for j in range(n):
        for k in range(nx):
            pw = phi[j, k] * W[k]
            vec[0, j] += pw
            vec[1, j] += pw * X[k]
            for i in range(j + 1):
                ipp[j, i] += pw * phi[i, k]
        vec[2, j] = ends[j, 0, 1]
        vec[3, j] = ends[j, 1, 1]
        vec[4, j] = ends[j, 1, 0]
        vec[5, j] = ends[j, 2, 0]
    for j in range(n):
        for i in range(j):
            ipp[i, j] = ipp[j, i]
    return vec, ipp, True


@functools.lru_cache(maxsize=64)
def _writable_quadrature(n_nodes: int):
    # numba types read-only arrays through a slow path (~25 us per call): keep writable copies
    # (private to this module, never handed out)
    X, W = _gauss_legendre(n_nodes)
    return X.copy(), W.copy()


def _lean_groups(K, L, G, m, n_modes) -> bool:
    """True if the groups can skip :func:`check_groups` (plain floats in the supported range)."""
    if any(isinstance(v, bool) or not isinstance(v, (float, int)) for v in (K, L, G, m)):
        return False  # numpy float64 is a float; anything else goes through check_groups
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)):
        return False
    if not (1 <= n_modes <= MAX_SHAPE_MODES and K_RANGE[0] <= K <= K_RANGE[1]):
        return False
    if not (0.0 <= L <= TIP_GROUP_MAX and 0.0 <= G <= TIP_GROUP_MAX and L * G >= m * m * (1 - _ADMISSIBLE_RTOL)):
        return False
    return m >= 0.0 or (L + G - 2.0 * m) <= INBOARD_RATIO_MAX * (1.0 / 3.0 + L + G + 2.0 * m)


def modal_integrals(K, Lambda=None, Gamma=None, mu=None, *, n_modes: int) -> ModalIntegrals:
    """The modal integrals of the first ``n_modes`` eq. 30 modes: :func:`mode_shapes`' numbers, fast.

    The lean path of parameter sweeps (a truth plant rebuilt at every sample of joint stiffness):
    the same certified wave numbers, the same bounded basis, normalisation and sign convention as
    :func:`mode_shapes`, evaluated as one compiled kernel (~20 us instead of ~1.5 ms, which is
    numpy call overhead on arrays of a few hundred entries). Agrees with :func:`mode_shapes` to
    rounding (tested). Only floats with ``0 < K < inf`` and an admissible tip body in the supported
    range take the compiled path; anything else (a DimensionlessGroups, K = 0 or inf, bad input) is
    delegated to :func:`mode_shapes` (same result, same errors).

    Parameters
    ----------
    K, Lambda, Gamma, mu : float, or a DimensionlessGroups as K
        Scalar dimensionless groups (eqs. 9-12), as in :func:`mode_shapes`; mu is signed.
    n_modes : int
        Number of modes, 1 <= n_modes <= ``MAX_SHAPE_MODES``.

    Returns
    -------
    ModalIntegrals
    """
    lean = (Lambda is not None and Gamma is not None and mu is not None
            and _lean_groups(K, Lambda, Gamma, mu, n_modes))
    if not lean:
        ms = mode_shapes(K, Lambda, Gamma, mu, n_modes=n_modes)
        ipp = 0.5 * (ms.int_phi_phi + ms.int_phi_phi.T)
        return ModalIntegrals(alpha=ms.alpha, int_phi=ms.int_phi, int_x_phi=ms.int_x_phi, int_phi_phi=ipp,
                              phi_tip=ms.phi_tip, dphi_tip=ms.dphi_tip, dphi_base=ms.dphi_base,
                              ddphi_base=ms.ddphi_base)
    n = int(n_modes)
    K, L, G, m = float(K), float(Lambda), float(Gamma), float(mu)
    one = np.ones(1)
    alpha = _kernels.solve_serial(K * one, L * one, G * one, m * one, n)[0][0]
    X, W = _writable_quadrature(64 + int(math.ceil(1.2 * float(alpha[-1]))))
    vec, ipp, ok = _modal_integrals_kernel(alpha, K, L, G, m, X, W)
    if not ok:  # pragma: no cover - admissible tip bodies have a positive eq. 30 norm
        raise ParameterError(
            f"the eq. 30 norm of a mode is not positive for Lambda={L}, Gamma={G}, mu={m}: the tip "
            "body is inadmissible and its modes cannot be normalised"
        )
    return ModalIntegrals(alpha, vec[0], vec[1], ipp, vec[2], vec[3], vec[4], vec[5])
