"""Independent finite-element reference for one flexible link on an elastic joint.

This module is deliberately self-contained (numpy + scipy only) and shares no code
with ``flexctrl``; the test-suite uses it as an oracle for natural frequencies.

Physical model (SI units, small motion in a horizontal plane, no gravity)
------------------------------------------------------------------------
* Hub of rotary inertia ``J_h`` turning about a fixed axis, shaft angle ``theta``.
* Euler-Bernoulli link ``0 <= x <= l`` (flexural rigidity ``EI``, linear density
  ``rho``) described by its *inertial* transverse displacement ``w(x)`` and slope
  ``w'(x)``.  The base point sits on the axis: ``w(0) = 0``.
* Rotational spring ``sigma`` between the shaft and the base slope:
  potential ``1/2 sigma (w'(0) - theta)^2``; ``sigma = inf`` ties ``w'(0) = theta``.
* Rigid tip body at ``x = l``: kinetic energy
  ``1/2 (M_L w_t^2 + J_L s_t^2 + 2 MD w_t s_t)``, ``w_t`` / ``s_t`` being the tip
  transverse velocity and the rotation rate of the tip tangent.

Discretisation
--------------
``n_elements`` equal two-node Hermite-cubic beam elements (exact bending
stiffness, consistent mass), nodal DOFs ``(w_i, w'_i)``, plus the hub angle
``theta`` as one extra DOF.  The hub inertia sits on ``theta``, the joint spring
couples ``theta`` and ``w'_0``, and the tip body is a 2x2 mass block on the last
node's ``(w_N, w'_N)``.  Constraints (``w_0 = 0``; ``w'_0 = theta`` when
``sigma = inf``; ``theta = 0`` when ``clamp_shaft``) are imposed exactly by a
0/1 reduction matrix ``T`` (``u_full = T q``).

Eigen-solution
--------------
The generalized symmetric problem ``K v = omega^2 M v`` is reduced to standard
form with the Cholesky factor ``M = L L^T``.  Plain ``scipy.linalg.eigh(K, M)``
(available as ``method="eigh"``) returns the eigenvalues of
``C = L^-1 K L^-T`` with an *absolute* error ~``eps * omega_max^2``; since
``omega_max^2 / omega_1^2 ~ n_elements^4`` this limits ``omega_1`` to ~1e-7
relative at 100 elements and ~1e-6 at 200, i.e. round-off swamps the
discretisation error and the required 1e-8 accuracy is not reachable.  The
default ``method="svd"`` therefore uses the exact factorisation ``K = G^T G``
(two rows per element: ``sqrt(h)`` times the mid-element curvature and
``sqrt(h^3/12)`` times the constant third derivative of the Hermite cubic,
plus the row ``sqrt(sigma) (w'_0 - theta)`` of the spring), so that
``C = A^T A`` with ``A = G L^-T``: the same eigenvalues, obtained as squared
singular values of ``A`` (``scipy.linalg.svdvals``).  The absolute error is then
~``eps * omega_max`` on ``omega`` itself (observed round-off <= ~1e-11
relative at 200 elements, ~1e-10 at 400-800, versus a discretisation error
that falls like ``n_elements**-4``).  Slope DOFs are scaled by the element length and the problem
is non-dimensionalised with ``l``, ``EI``, ``rho`` so that ``M`` is well
conditioned whatever the SI magnitudes.

Rigid-body modes
----------------
``G`` has full row rank and its null space is exactly the rigid-body motion,
so the number of rigid modes is ``n_dof - rank(G) = n_dof - n_rows(G)``; they
are reported as **exactly 0.0** at the front of the returned array:

* free shaft, ``J_h > 0``, ``sigma > 0`` (incl. ``inf``): 1 (whole arm rotates);
* free shaft, ``J_h > 0``, ``sigma == 0``: 2 (hub and link rotate independently);
* free shaft, ``J_h == 0``: the massless ``theta`` is statically condensed out
  (the shaft follows the base slope, the spring carries no load): a pinned-free
  link, 1 rigid mode;
* ``clamp_shaft`` and ``sigma == 0``: 1 (pinned-free link);
* ``clamp_shaft`` and ``sigma > 0``: 0.

``hub_inertia = inf`` is accepted and is equivalent to ``clamp_shaft=True``.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

__all__ = ["fem_link_frequencies", "fem_link_matrices", "LinkFEModel"]


@contextlib.contextmanager
def _single_threaded_openblas():
    """Run scipy's bundled OpenBLAS single-threaded (thread-locally) if possible.

    The dense problems here are small (a few hundred DOFs); OpenBLAS threading
    only adds overhead and, on a loaded machine, makes calls 10-50x slower.
    Uses ``openblas_set_num_threads_local`` (OpenBLAS >= 0.3.27), restoring the
    previous value on exit; silently does nothing where unavailable.
    """
    setter = None
    try:
        with open("/proc/self/maps") as fh:
            paths = {ln.split()[-1] for ln in fh if "openblas" in ln and "/" in ln}
        for path in sorted(paths, key=lambda q: "scipy.libs" not in q):
            fn = getattr(ctypes.CDLL(path), "openblas_set_num_threads_local", None)
            if fn is not None:
                fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
                setter = fn
                break
    except Exception:  # pragma: no cover - non-Linux or unusual BLAS
        setter = None
    previous = setter(1) if setter is not None else None
    try:
        yield
    finally:
        if setter is not None:
            setter(previous)


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return value


def _check_nonnegative(name: str, value: float, *, allow_inf: bool) -> float:
    value = float(value)
    if math.isnan(value) or value < 0.0 or (math.isinf(value) and not allow_inf):
        kind = "non-negative (inf allowed)" if allow_inf else "finite non-negative"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return value


@dataclass(frozen=True)
class LinkFEModel:
    """Reduced, non-dimensional FE model.

    ``K = G.T @ G`` and ``M`` act on the independent DOFs (lengths scaled by
    ``l``, slope DOFs multiplied by the non-dimensional element length ``h``,
    stiffness by ``EI``, mass by ``rho``); the physical frequencies are
    ``omega_scale * sqrt(eig(K, M))`` with ``omega_scale = sqrt(EI/(rho l^4))``.
    ``n_rigid`` is the number of zero-frequency modes.
    """

    G: np.ndarray
    M: np.ndarray
    omega_scale: float
    n_rigid: int

    @property
    def K(self) -> np.ndarray:
        return self.G.T @ self.G


def fem_link_matrices(
    *,
    length: float,
    flexural_rigidity: float,
    linear_density: float,
    joint_stiffness: float,
    hub_inertia: float,
    tip_mass: float = 0.0,
    tip_inertia: float = 0.0,
    tip_first_moment: float = 0.0,
    n_elements: int = 100,
    clamp_shaft: bool = False,
) -> LinkFEModel:
    """Assemble the reduced FE model (same arguments as :func:`fem_link_frequencies`)."""
    l = _check_positive("length", length)
    ei = _check_positive("flexural_rigidity", flexural_rigidity)
    rho = _check_positive("linear_density", linear_density)
    sigma = _check_nonnegative("joint_stiffness", joint_stiffness, allow_inf=True)
    jh = _check_nonnegative("hub_inertia", hub_inertia, allow_inf=True)
    ml = _check_nonnegative("tip_mass", tip_mass, allow_inf=False)
    jl = _check_nonnegative("tip_inertia", tip_inertia, allow_inf=False)
    md = float(tip_first_moment)
    if not math.isfinite(md):
        raise ValueError(f"tip_first_moment must be finite, got {md!r}")
    if md * md > ml * jl * (1.0 + 1e-12):
        raise ValueError(
            "tip body mass matrix [[M_L, MD], [MD, J_L]] must be positive "
            f"semi-definite (MD^2 <= M_L J_L); got M_L={ml}, J_L={jl}, MD={md}"
        )
    if isinstance(n_elements, bool) or not isinstance(n_elements, numbers.Integral):
        raise TypeError(f"n_elements must be an integer, got {n_elements!r}")
    n = int(n_elements)
    if n < 1:
        raise ValueError(f"n_elements must be >= 1, got {n}")
    clamp = bool(clamp_shaft) or math.isinf(jh)

    # Non-dimensional parameters (l, EI, rho -> 1).
    h = 1.0 / n
    jh_n = 0.0 if clamp else jh / (rho * l**3)
    sigma_n = sigma * l / ei  # inf stays inf
    ml_n = ml / (rho * l)
    jl_n = jl / (rho * l**3)
    md_n = md / (rho * l**2)
    omega_scale = math.sqrt(ei / (rho * l**4))

    # Full DOF vector u = [theta, w_0, t_0, w_1, t_1, ..., w_N, t_N] with the
    # scaled slope t_i = h * w'_i (so every beam DOF is a length).  The hub
    # angle stays an angle (its inertia and the spring are scaled accordingly).
    nfull = 2 * n + 3
    TH, W0, S0 = 0, 1, 2
    WN, SN = 2 * n + 1, 2 * n + 2

    # Element mass in (w1, t1, w2, t2): the usual consistent mass with h -> 1.
    me = (h / 420.0) * np.array(
        [
            [156.0, 22.0, 54.0, -13.0],
            [22.0, 4.0, 13.0, -3.0],
            [54.0, 13.0, 156.0, -22.0],
            [-13.0, -3.0, -22.0, 4.0],
        ]
    )
    # Element stiffness square root: w'' is linear on the element,
    #   int_0^h (w'')^2 dx = h * w''(h/2)^2 + h^3/12 * (w''')^2,
    #   w''(h/2) = (w'_2 - w'_1)/h = (t2 - t1)/h^2,
    #   w'''     = 12 (w1 - w2)/h^3 + 6 (w'_1 + w'_2)/h^2 = (12 (w1 - w2) + 6 (t1 + t2))/h^3.
    ge = np.array(
        [
            [0.0, -1.0, 0.0, 1.0],
            [12.0 / math.sqrt(12.0), 6.0 / math.sqrt(12.0), -12.0 / math.sqrt(12.0), 6.0 / math.sqrt(12.0)],
        ]
    ) * (h**-1.5)

    M = np.zeros((nfull, nfull))
    g_rows: list[np.ndarray] = []
    for e in range(n):
        idx = slice(1 + 2 * e, 1 + 2 * e + 4)
        M[idx, idx] += me
        rows = np.zeros((2, nfull))
        rows[:, idx] = ge
        g_rows.append(rows)
    M[TH, TH] += jh_n
    # Tip block on (w_N, w'_N) = (w_N, t_N / h).
    M[np.ix_([WN, SN], [WN, SN])] += np.array(
        [[ml_n, md_n / h], [md_n / h, jl_n / h**2]]
    )

    # theta is dropped when held at zero, or statically condensed when massless
    # (J_h = 0: the shaft follows the base slope, the spring carries no load).
    keep_theta = (not clamp) and jh_n > 0.0
    finite_spring = math.isfinite(sigma_n) and sigma_n > 0.0
    if finite_spring and keep_theta:
        row = np.zeros((1, nfull))
        row[0, S0] = math.sqrt(sigma_n) / h
        row[0, TH] = -math.sqrt(sigma_n)
        g_rows.append(row)
    elif finite_spring and clamp:
        row = np.zeros((1, nfull))
        row[0, S0] = math.sqrt(sigma_n) / h  # spring to the fixed shaft
        g_rows.append(row)
    G_full = np.vstack(g_rows)

    # Reduction u_full = T q.
    columns: list[np.ndarray] = []

    def col(entries: dict[int, float]) -> np.ndarray:
        c = np.zeros(nfull)
        for k, v in entries.items():
            c[k] = v
        return c

    if math.isinf(sigma_n):
        if keep_theta:
            columns.append(col({TH: 1.0, S0: h}))  # t_0 = h w'_0 = h theta
        elif not clamp:
            columns.append(col({S0: 1.0}))  # massless shaft follows the link
        # clamped shaft: w'_0 = theta = 0 -> no column
    else:
        if keep_theta:
            columns.append(col({TH: 1.0}))
        columns.append(col({S0: 1.0}))
    for dof in range(3, nfull):
        columns.append(col({dof: 1.0}))
    T = scipy.sparse.csc_array(np.column_stack(columns))

    G = np.asarray((T.T @ G_full.T).T)
    Mr = np.asarray(T.T @ np.asarray(T.T @ M).T)  # T^T M T (M symmetric)
    Mr = 0.5 * (Mr + Mr.T)
    n_rigid = G.shape[1] - G.shape[0]
    expected = (
        (2 if sigma_n == 0.0 else 1) if keep_theta else (1 if (not clamp or sigma_n == 0.0) else 0)
    )
    if n_rigid != expected:  # pragma: no cover - internal consistency
        raise AssertionError(f"internal error: {n_rigid} rigid modes, expected {expected}")
    return LinkFEModel(G=G, M=Mr, omega_scale=omega_scale, n_rigid=n_rigid)


def fem_link_frequencies(
    *,
    length: float,
    flexural_rigidity: float,
    linear_density: float,
    joint_stiffness: float,
    hub_inertia: float,
    tip_mass: float = 0.0,
    tip_inertia: float = 0.0,
    tip_first_moment: float = 0.0,
    n_elements: int = 100,
    clamp_shaft: bool = False,
    method: str = "svd",
) -> np.ndarray:
    """Ascending natural frequencies [rad/s] of hub + elastic joint + link + tip body.

    Parameters (SI, keyword-only): ``length`` l [m], ``flexural_rigidity`` EI
    [N m^2], ``linear_density`` rho [kg/m], ``joint_stiffness`` sigma [N m/rad]
    (``math.inf`` = rigid joint, ``0`` = pin), ``hub_inertia`` J_h [kg m^2]
    (``math.inf`` = same as ``clamp_shaft=True``; ``0`` = massless shaft),
    ``tip_mass`` M_L [kg], ``tip_inertia`` J_L [kg m^2] about the tip point,
    ``tip_first_moment`` MD [kg m] (``MD^2 <= M_L J_L``), ``n_elements`` number
    of Hermite-cubic elements, ``clamp_shaft`` holds theta = 0, ``method``
    ``"svd"`` (default, accurate) or ``"eigh"`` (plain
    ``scipy.linalg.eigh(K, M)``, round-off limited; for cross-checks).

    Returns all ``n_dof`` eigen-frequencies of the discrete model (``2 N + 2``
    for the free system with a finite spring) in ascending order.  Rigid-body
    modes come first and are returned as **exactly 0.0** (see module
    docstring for their number).  Only the lowest flexible frequencies are
    meaningful approximations of the continuum; the error decays like
    ``n_elements**-4``.
    """
    model = fem_link_matrices(
        length=length,
        flexural_rigidity=flexural_rigidity,
        linear_density=linear_density,
        joint_stiffness=joint_stiffness,
        hub_inertia=hub_inertia,
        tip_mass=tip_mass,
        tip_inertia=tip_inertia,
        tip_first_moment=tip_first_moment,
        n_elements=n_elements,
        clamp_shaft=clamp_shaft,
    )
    if method not in ("svd", "eigh"):
        raise ValueError(f"method must be 'svd' or 'eigh', got {method!r}")
    with _single_threaded_openblas():
        if method == "eigh":
            lam = scipy.linalg.eigh(model.K, model.M, eigvals_only=True)
            lam = np.sort(lam)[model.n_rigid :]
            if np.any(lam <= 0.0):  # pragma: no cover
                raise AssertionError("round-off produced a non-positive flexible eigenvalue")
            flex = np.sqrt(lam)
        else:  # "svd"
            L = scipy.linalg.cholesky(model.M, lower=True)
            # A = G L^-T, so that A^T A = L^-1 K L^-T.
            A = scipy.linalg.solve_triangular(L, model.G.T, lower=True).T
            sv = scipy.linalg.svdvals(A)
            if sv.size != model.G.shape[0] or np.any(sv <= 0.0):  # pragma: no cover
                raise AssertionError("internal error: stiffness factor lost rank")
            flex = np.sort(sv)
    return np.concatenate([np.zeros(model.n_rigid), flex]) * model.omega_scale
