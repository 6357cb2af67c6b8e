"""Linearised coupled model of the planar flexible arm at a configuration (DESIGN §2.3).

The nonlinear model of :func:`flexctrl.models.arm.arm_dynamics` is linearised at joint angles
``theta0`` and zero velocity. Without gravity that point is an equilibrium with zero deflection and
zero torque. With gravity the links sag: the modal coordinates solve the static equilibrium
``dV/ddelta (theta0, delta) = 0`` (Newton's method on the exact Hessian of V), and the joints need
the holding torque ``u0 = dV/dtheta (theta0, delta_eq)``; the model is linearised there.

At such an equilibrium (qdot = 0, ``B u0 = dV/dq``) the velocity terms are quadratic in qdot and the
force residual vanishes, so the linearisation is exactly the second-order model

    M qddot + D qdot + K q = B u,   K = d2V/dq2 (elastic plus gravity stiffness),

i.e. ``A = [[0, I], [-M^-1 K, -M^-1 D]]`` and ``B_ss = [[0], [M^-1 B]]`` in deviation variables.
The state-space matrices are nevertheless computed by automatic differentiation of the nonlinear
forward dynamics, and the second-order matrices are reported alongside.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np
import scipy.linalg

from ..errors import ParameterError, SolverError
from ..params import Arm
from .arm import ArmDynamics, arm_dynamics
from .lumping import LumpingPolicy

__all__ = ["CoupledModel", "coupled_model", "static_equilibrium", "newton_deflection"]


@dataclass(frozen=True, eq=False)
class CoupledModel:
    """Linearised coupled arm at an operating point (deviation variables).

    With ``n_q = n_links + sum(n_modes)``, state ``x = [q; qdot]`` (``2 n_q``), input ``tau``
    (``n_links``) and output ``y`` (``5 n_links + 2``; names and units in
    :class:`~flexctrl.models.arm.ArmDynamics`), the model is

        d/dt (x - x0) = A (x - x0) + B (u - u0),    y - y0 = C (x - x0)

    and, in second-order form with ``dq = q - q0``, ``M dq'' + D dq' + K dq = B (u - u0)``,
    ``y - y0 = Cq dq + Cv dq'``. The fields ``M``, ``D`` and ``K`` are these second-order mass,
    damping and stiffness matrices (K here is never the seed's dimensionless joint stiffness, nor a
    controller gain).

    Attributes
    ----------
    ss : control.StateSpace
        (A, B, C, D = 0) with named signals: states ``theta{i}``, ``delta{i}_{j}``, their ``_dot``;
        inputs ``tau{i}``; outputs ``theta{i}``, ``theta{i}_dot``, ``joint_deflection{i}``,
        ``base_curvature{i}``, ``tip_deflection{i}`` (link by link), ``ee_x``, ``ee_y``.
    M : numpy.ndarray, shape (n_q, n_q)
        Mass matrix M(q0) [kg m^2 / kg m / kg blocks], symmetric positive definite.
    D : numpy.ndarray, shape (n_q, n_q)
        Modal damping matrix.
    K : numpy.ndarray, shape (n_q, n_q)
        Stiffness d2V/dq2 at q0 (elastic and joint springs, plus gravity stiffness).
    B : numpy.ndarray, shape (n_q, n_links)
        Torque input matrix (identity on the joint angles).
    Cq, Cv : numpy.ndarray, shape (n_y, n_q)
        Output matrices on positions and on velocities.
    x0 : numpy.ndarray, shape (2 n_q,)
        Operating point ``[theta0, delta_eq, 0]`` [rad, m, rad/s, m/s].
    u0 : numpy.ndarray, shape (n_links,)
        Equilibrium (holding) torque [N m]; zero without gravity.
    y0 : numpy.ndarray, shape (n_y,)
        Outputs at the operating point.
    configuration : tuple of float
        Joint angles theta0 [rad].
    dynamics : ArmDynamics or None
        The nonlinear model that was linearised (None for a model assembled from matrices, as
        :meth:`flexctrl.robustness.truth.TruthPlants.linear_plant` does).
    arm : Arm or None
        The SI parameters of the arm it models (``dynamics.arm`` when there is a nonlinear model).
    """

    ss: control.StateSpace
    M: np.ndarray = field(repr=False)
    D: np.ndarray = field(repr=False)
    K: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)
    Cq: np.ndarray = field(repr=False)
    Cv: np.ndarray = field(repr=False)
    x0: np.ndarray = field(repr=False)
    u0: np.ndarray = field(repr=False)
    y0: np.ndarray = field(repr=False)
    configuration: tuple[float, ...]
    dynamics: ArmDynamics | None = field(repr=False)
    arm: Arm | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.arm is None and self.dynamics is not None:
            object.__setattr__(self, "arm", self.dynamics.arm)

    @property
    def omega_squared(self) -> np.ndarray:
        """Undamped eigenvalues omega^2 of (K, M) [rad^2/s^2], ascending, shape (n_q,).

        Without gravity the first n_links are zero (the joints have no stiffness); a negative
        value means a statically unstable equilibrium (e.g. links pointing up, soft joints).
        """
        return scipy.linalg.eigh(self.K, self.M, eigvals_only=True)

    @property
    def natural_frequencies(self) -> np.ndarray:
        """Undamped natural frequencies sqrt(max(omega^2, 0)) [rad/s], ascending, shape (n_q,)."""
        return np.sqrt(np.clip(self.omega_squared, 0.0, None))


def _check_configuration(configuration, n_links: int) -> np.ndarray:
    try:
        cfg = np.asarray(configuration, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            f"configuration must be {n_links} joint angles [rad], got {configuration!r}"
        ) from None
    if cfg.ndim == 0:
        cfg = cfg.reshape(1)
    if cfg.ndim != 1 or cfg.size != n_links:
        raise ParameterError(
            f"configuration must hold one joint angle [rad] per link ({n_links}), got "
            f"{configuration!r} of shape {cfg.shape}; pass e.g. configuration={[0.0] * n_links}"
        )
    if not np.all(np.isfinite(cfg)):
        raise ParameterError(f"configuration must be finite joint angles [rad], got {configuration!r}")
    return cfg


def static_equilibrium(dynamics: ArmDynamics, configuration, *, tol: float = 1e-13,
                       max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Modal deflections and holding torques in static equilibrium at joint angles ``configuration``.

    Solves ``dV/ddelta (theta0, delta) = 0`` by Newton's method (exact Hessian of V; V is quadratic
    in delta plus gravity terms trigonometric in the tip slopes, so a few steps suffice), then
    ``u0 = dV/dtheta (theta0, delta_eq)``.

    Parameters
    ----------
    dynamics : ArmDynamics
    configuration : array_like, shape (n_links,)
        theta0 [rad].
    tol : float
        Convergence: Newton step below ``tol`` times the largest deflection, or below 1e-3 tol
        times the arm's length (for an equilibrium with no sag at all, e.g. hanging straight).
    max_iter : int
        Newton iterations before giving up.

    Returns
    -------
    delta_eq : numpy.ndarray, shape (sum(n_modes),)
        [m].
    u0 : numpy.ndarray, shape (n_links,)
        [N m].

    Raises
    ------
    SolverError
        If Newton's method does not converge (e.g. the links buckle under their own weight).
    """
    n = dynamics.n_links
    cfg = _check_configuration(configuration, n)
    sym, p = dynamics.symbolic, dynamics.parameters
    q = np.concatenate([cfg, np.zeros(dynamics.n_q - n)])
    if dynamics.arm.gravity > 0.0:

        def gradient_and_hessian(q):
            return (np.asarray(sym.potential_gradient(q, p)).ravel()[n:],
                    np.asarray(sym.potential_hessian(q, p))[n:, n:])

        newton_deflection(gradient_and_hessian, q, n, reach=sum(link.length for link in dynamics.arm.links),
                          tol=tol, max_iter=max_iter)
    u0 = np.asarray(sym.potential_gradient(q, p)).ravel()[:n]
    return q[n:].copy(), u0


def newton_deflection(gradient_and_hessian, q: np.ndarray, n: int, *, reach: float, tol: float = 1e-13,
                      max_iter: int = 50) -> np.ndarray:
    """Newton's method on dV/ddelta (q) = 0 over the modal block q[n:] of ``q`` (updated in place).

    Shared by :func:`static_equilibrium` and the robustness truth plants, which evaluate V's
    derivatives through their own buffered CasADi functions.

    Parameters
    ----------
    gradient_and_hessian : callable
        ``q -> (dV/ddelta, d2V/ddelta2)`` at q, shapes (n_d,) [N] and (n_d, n_d) [N/m].
    q : numpy.ndarray, shape (n + n_d,)
        Joint angles [rad] (kept) and the modal start [m] (overwritten by the solution).
    n : int
        Number of joints (the leading entries of q that stay fixed).
    reach : float
        The arm's length [m], for the absolute part of the convergence test.
    tol, max_iter : float, int
        As in :func:`static_equilibrium`.

    Returns
    -------
    numpy.ndarray
        ``q`` itself, with q[n:] = delta_eq.

    Raises
    ------
    SolverError
        On a singular d2V/ddelta2 (buckling) or without convergence.
    """
    for _ in range(max_iter):
        g, H = gradient_and_hessian(q)
        try:
            step = np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            raise SolverError(
                f"static equilibrium at configuration={q[:n].tolist()}: singular stiffness "
                "d2V/ddelta2 (the links buckle under gravity); check EI, joint_stiffness, gravity"
            ) from None
        q[n:] -= step
        if np.max(np.abs(step)) <= tol * max(np.max(np.abs(q[n:])), 1e-3 * reach):
            return q
    raise SolverError(
        f"static equilibrium at configuration={q[:n].tolist()}: Newton's method did not converge "
        f"in {max_iter} iterations (last step {np.max(np.abs(step)):.3e} m)"
    )


def coupled_model(arm: Arm, configuration, *, n_modes,
                  lumping: LumpingPolicy | None = None) -> CoupledModel:
    """Linearise the coupled flexible arm at joint angles ``configuration`` (and zero velocity).

    Parameters
    ----------
    arm : Arm
        Links, payload and gravity (SI units).
    configuration : array_like, shape (n_links,)
        Joint angles theta0 [rad] (relative angles, as the generalised coordinates).
    n_modes : int or sequence of int
        Modes per link (see :func:`~flexctrl.models.arm.arm_dynamics`).
    lumping : LumpingPolicy or None
        Tip bodies of the mode problems (see :mod:`flexctrl.models.lumping`).

    Returns
    -------
    CoupledModel
        Named StateSpace in deviation variables, second-order matrices, operating point
        (``x0`` with the static deflections under gravity, ``u0`` the holding torque).

    Raises
    ------
    ParameterError
        For a wrong ``configuration`` (size n_links, finite), ``n_modes`` or ``lumping``.
    SolverError
        If the static equilibrium under gravity cannot be found.
    """
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(arm).__name__}; build one with Arm(links=[...])")
    cfg = _check_configuration(configuration, arm.n_links)
    dyn = arm_dynamics(arm, n_modes=n_modes, lumping=lumping)
    sym, p = dyn.symbolic, dyn.parameters
    nq, n = dyn.n_q, dyn.n_links
    delta_eq, u0 = static_equilibrium(dyn, cfg)
    q0 = np.concatenate([cfg, delta_eq])
    x0 = np.concatenate([q0, np.zeros(nq)])
    A, Bss, C = (np.asarray(v) for v in sym.linearization(x0, u0, p))
    mass = np.asarray(sym.mass_matrix(q0, p))
    mass = 0.5 * (mass + mass.T)
    stiffness = np.asarray(sym.potential_hessian(q0, p))
    stiffness = 0.5 * (stiffness + stiffness.T)
    y0 = np.asarray(sym.outputs(x0, p)).ravel()
    Dss = np.zeros((C.shape[0], n))
    sys = control.ss(A, Bss, C, Dss, states=list(dyn.state_names), inputs=list(dyn.input_names),
                     outputs=list(dyn.output_names), name="coupled_arm")
    for a in (mass, stiffness, x0, u0, y0):
        a.setflags(write=False)
    return CoupledModel(
        ss=sys, M=mass, D=dyn.damping_matrix, K=stiffness, B=dyn.input_matrix, Cq=C[:, :nq].copy(),
        Cv=C[:, nq:].copy(), x0=x0, u0=u0, y0=y0, configuration=tuple(float(v) for v in cfg),
        dynamics=dyn,
    )
