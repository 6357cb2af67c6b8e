"""Nonlinear model predictive control on the CasADi arm model (DESIGN §4): multiple shooting.

Problem
-------
With the nonlinear arm x' = f(x, u) of :func:`flexctrl.models.arm.arm_dynamics` (x = [q; qdot],
absolute), discretised over each sample dt by ``substeps`` classical Runge-Kutta (RK4) steps,
x+ = F(x, u), and a joint reference r whose steady state (x_s, u_s) is the arm at rest at r,
statically deflected, holding u_s (:func:`~flexctrl.models.linearize.static_equilibrium`), every
sample solves

    min  sum_{k=0}^{N-1} (x_k - x_s)' Q (x_k - x_s) + (u_k - u_s)' R (u_k - u_s) + (x_N - x_s)' P (x_N - x_s)
    s.t. x_0 = x_hat,  x_{k+1} = F(x_k, u_k),  |u_k| <= torque_limit,  |u_k - u_{k-1}| <= rate dt

over the shooting states x_0..x_N and torques u_0..u_{N-1} (multiple shooting) and applies u_0.
P defaults to the DARE solution of the linearised discrete model at the design configuration.

Two solution methods (``real_time_iteration``):

* ``True`` (default): real-time iteration (RTI). One Gauss-Newton SQP step per sample (or
  ``sqp_iterations`` of them) from the previous solution shifted by one sample. The cost is
  quadratic, so its Hessian is exact; the dynamics are linearised exactly (the Jacobian of the RK4
  map, propagated through the RK4 stages with the model's analytic continuous Jacobians). The
  shooting defects are condensed out (O(N^2) forward/backward recursions) and the dense QP in the
  torque steps is solved by DAQP (the linear MPC's solver). Iterated, RTI converges to the same
  optimum as IPOPT (tested).
* ``False``: IPOPT solves the multiple-shooting NLP (RK4 in CasADi SX) to convergence,
  warm-started from the shifted previous primal and dual solution. Exact but slow: use it as a
  reference (``benchmarks/bench_mpc.py`` measures both).

The model's stage function (x_dot, df/dx, df/du) is compiled to C once per arm structure and
process (``compile="auto"`` when a C compiler is on PATH; ~2 s): interpreted, an RTI step costs
~20x more.

Why not CasADi's ``sqpmethod`` for RTI: it would hand the sparse multiple-shooting QP
(N (n_x + n_u) variables) to a QP solver; with the symbolic Jacobian of the RK4 map that costs
~64 ms per sample for the two-link arm (measured), and the sparse QP solvers CasADi ships
(HPIPM, OSQP) were slower than condensing + DAQP on this size (``bench_mpc.py``).

State estimate
--------------
The controller reads only its named ``sensors``; an extended Kalman filter on the same RK4 model
(:func:`extended_kalman_filter`) estimates the state unless another ``estimator`` is given. With
``full_state=True`` the measurement vector *is* the plant state (``sensors`` are then the state
names): for benchmarks with a hand-written loop only; :func:`flexctrl.simulation.simulate` cannot feed it.

Failures: every QP/NLP status is checked; on failure ``ControllerStep.status`` says so (never "ok")
and the torque is the next move of the previous plan (while one is left) or else the LQR of the
linearised model at the design configuration, projected onto the actuator limits.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from typing import Any, Protocol

import casadi as ca
import control
import numpy as np

from ...errors import ParameterError, SolverError
from ...models.arm import ArmDynamics, resolve_compile
from ...models.linearize import static_equilibrium
from .. import riccati
from ..base import (ControllerStep, check_measurement, check_reference, check_torque_limit, project_onto_actuator_limits,
                   tighter_limit)
from ..lqr import _weight_matrix
from .linear import _check_dt, _check_horizon, _default_sensors, _positive_vector
from ..qp import QP_SOLVERS, QPSolver

__all__ = ["NonlinearMPC", "NMPCState", "ExtendedKalmanFilter", "EKFState", "StateEstimator",
           "nonlinear_mpc", "extended_kalman_filter"]


# --------------------------------------------------------------------------------------------
# Stage function (x_dot, A, B), compiled once per structure
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def _stage_function(n_modes: tuple[int, ...], compiled: bool) -> ca.Function:
    """(x, u, p) -> (x_dot, df/dx, df/du) of the arm structure ``n_modes``, JIT-compiled if asked."""
    from ...models.arm import arm_symbolic

    sym = arm_symbolic(n_modes)
    x = ca.SX.sym("x", 2 * sym.n_q)
    u = ca.SX.sym("u", len(n_modes))
    p = ca.SX.sym("p", sym.n_p)
    f = sym.forward_dynamics(x, u, p)
    A, B, _ = sym.linearization(x, u, p)  # analytic chain rule of arm.py: exact, and a small graph
    if not compiled:
        return ca.Function("arm_stage", [x, u, p], [f, A, B], ["x", "u", "p"], ["f", "A", "B"])
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        raise SolverError("compile=True needs a C compiler (gcc or cc) on PATH; pass compile=False")
    opts = {"jit": True, "compiler": "shell", "jit_cleanup": True,
            "jit_options": {"compiler": compiler, "flags": ["-O1"],
                            "directory": tempfile.mkdtemp(prefix="flexctrl_nmpc_") + os.sep}}
    try:
        return ca.Function("arm_stage_jit", [x, u, p], [f, A, B], ["x", "u", "p"], ["f", "A", "B"], opts)
    except RuntimeError as exc:  # compiler failures surface as RuntimeError
        raise SolverError(f"compiling the NMPC stage function failed: {exc}") from exc


class _MappedStage:
    """The stage function evaluated at n points in one call: (X (n, n_x), U (n, n_u)) -> f, A, B."""

    def __init__(self, stage: ca.Function, p: np.ndarray, n: int, n_x: int, n_u: int):
        X = ca.MX.sym("X", n_x)
        U = ca.MX.sym("U", n_u)
        # dense outputs: the buffers below are laid out densely (df/dx is structurally sparse)
        bound = ca.Function("stage", [X, U], [ca.densify(o) for o in stage(X, U, ca.DM(p))])
        self.f = bound.map(n) if n > 1 else bound
        self.buf, self._eval = self.f.buffer()
        self.X = np.zeros((n, n_x))
        self.U = np.zeros((n, n_u))
        # CasADi (n_x x n) column-major == numpy (n, n_x) row-major: no copies needed
        self.buf.set_arg(0, memoryview(self.X.reshape(-1)))
        self.buf.set_arg(1, memoryview(self.U.reshape(-1)))
        self.F = np.zeros((n, n_x))
        self._A = np.zeros((n, n_x, n_x))  # A_k transposed (column-major blocks)
        self._B = np.zeros((n, n_u, n_x))
        self.buf.set_res(0, memoryview(self.F.reshape(-1)))
        self.buf.set_res(1, memoryview(self._A.reshape(-1)))
        self.buf.set_res(2, memoryview(self._B.reshape(-1)))

    def __call__(self, X, U):
        self.X[:] = X
        self.U[:] = U
        self._eval()
        return self.F.copy(), self._A.transpose(0, 2, 1).copy(), self._B.transpose(0, 2, 1).copy()


class _RK4:
    """x+ = F(x, u) by ``substeps`` RK4 steps, with the exact Jacobians dF/dx, dF/du, for n points."""

    def __init__(self, stage: ca.Function, p, n: int, n_x: int, n_u: int, dt: float, substeps: int):
        self.m = _MappedStage(stage, p, n, n_x, n_u)
        self.h = dt / substeps
        self.M = substeps
        self.I = np.broadcast_to(np.eye(n_x), (n, n_x, n_x))

    def __call__(self, X, U):
        h, mm = self.h, np.matmul
        x = np.array(X, float)
        Phi = np.array(self.I)
        Gam = np.zeros((x.shape[0], x.shape[1], U.shape[1]))
        for _ in range(self.M):
            f1, A1, B1 = self.m(x, U)
            f2, A2, B2 = self.m(x + 0.5 * h * f1, U)
            f3, A3, B3 = self.m(x + 0.5 * h * f2, U)
            f4, A4, B4 = self.m(x + h * f3, U)
            # sensitivities of the stage slopes to the substep's start state and to u
            k1x, k1u = A1, B1
            k2x = A2 + 0.5 * h * mm(A2, k1x)
            k2u = B2 + 0.5 * h * mm(A2, k1u)
            k3x = A3 + 0.5 * h * mm(A3, k2x)
            k3u = B3 + 0.5 * h * mm(A3, k2u)
            k4x = A4 + h * mm(A4, k3x)
            k4u = B4 + h * mm(A4, k3u)
            Sx = self.I + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            Su = (h / 6.0) * (k1u + 2.0 * k2u + 2.0 * k3u + k4u)
            x = x + (h / 6.0) * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
            Phi = mm(Sx, Phi)
            Gam = mm(Sx, Gam) + Su
        return x, Phi, Gam


def _sx_rk4(dynamics: ArmDynamics, dt: float, substeps: int) -> ca.Function:
    """The same RK4 map as a CasADi SX Function (for IPOPT, which differentiates it itself)."""
    sym, p = dynamics.symbolic, ca.DM(dynamics.parameters)
    x = ca.SX.sym("x", dynamics.n_x)
    u = ca.SX.sym("u", dynamics.n_links)
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = sym.forward_dynamics(xk, u, p)
        k2 = sym.forward_dynamics(xk + 0.5 * h * k1, u, p)
        k3 = sym.forward_dynamics(xk + 0.5 * h * k2, u, p)
        k4 = sym.forward_dynamics(xk + h * k3, u, p)
        xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4", [x, u], [xk], ["x", "u"], ["xf"])


def _check_substeps(substeps) -> int:
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ParameterError(f"substeps must be an integer >= 1 (RK4 steps per sample), got {substeps!r}")
    return int(substeps)


# --------------------------------------------------------------------------------------------
# Estimators
# --------------------------------------------------------------------------------------------


class StateEstimator(Protocol):
    """What :func:`nonlinear_mpc` needs from a state estimator (absolute state of ``dynamics``).

    ``start(y0, x_guess)`` returns the estimator's running state; ``correct(state, y)`` folds in the
    measurement of this sample and returns ``(x_hat, state)``; ``predict(state, u)`` propagates
    over one sample with torque ``u`` [N m] and returns the new state.
    """

    sensors: tuple[str, ...]

    def start(self, y0: np.ndarray, x_guess: np.ndarray) -> Any: ...

    def correct(self, state: Any, y: np.ndarray) -> tuple[np.ndarray, Any]: ...

    def predict(self, state: Any, u: np.ndarray) -> Any: ...


@dataclass(frozen=True)
class EKFState:
    """Running state of an :class:`ExtendedKalmanFilter`: estimate x [model units], covariance P."""

    x: np.ndarray
    P: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class ExtendedKalmanFilter:
    """Extended Kalman filter on the RK4-discretised arm, reading the named sensors only.

    x_post = x_pri + K (y - h(x_pri)), K = P H' (H P H' + R_n)^-1 (Joseph-form covariance update);
    x_pri+ = F(x_post, u), P+ = Phi P Phi' + Gam Q_n Gam' + q_s I, with H = dh/dx and Phi, Gam the
    exact Jacobians of the RK4 map. Build it with :func:`extended_kalman_filter`.

    Attributes
    ----------
    sensors : tuple of str
        Outputs of ``dynamics`` read (e.g. ``theta1``, ``joint_deflection2``).
    dt : float
        Sample period [s].
    process_noise : numpy.ndarray, shape (n_joints, n_joints)
        Torque disturbance covariance Q_n [(N m)^2].
    measurement_noise : numpy.ndarray, shape (n_s, n_s)
        Sensor noise covariance R_n [sensor unit^2].
    state_noise : float
        q_s, added on every state [state unit^2].
    initial_covariance : numpy.ndarray, shape (n_x, n_x)
        P at start.
    """

    sensors: tuple[str, ...]
    dt: float
    process_noise: np.ndarray = field(repr=False)
    measurement_noise: np.ndarray = field(repr=False)
    state_noise: float
    initial_covariance: np.ndarray = field(repr=False)
    _rk4: Any = field(repr=False, default=None)
    _h: Any = field(repr=False, default=None)

    def start(self, y0, x_guess) -> EKFState:
        """Initial state: the guess ``x_guess`` (shape (n_x,)) with ``initial_covariance``."""
        return EKFState(x=np.asarray(x_guess, float).copy(), P=self.initial_covariance.copy())

    def correct(self, state: EKFState, y) -> tuple[np.ndarray, EKFState]:
        """Measurement update with ``y`` (ordered as ``sensors``)."""
        res = self._h(state.x)
        yh, H = np.asarray(res[0]).ravel(), np.asarray(res[1])
        P = state.P
        S = H @ P @ H.T + self.measurement_noise
        K = np.linalg.solve(S, H @ P).T
        x = state.x + K @ (np.asarray(y, float) - yh)
        IKH = np.eye(P.shape[0]) - K @ H
        P = IKH @ P @ IKH.T + K @ self.measurement_noise @ K.T
        return x, EKFState(x=x, P=0.5 * (P + P.T))

    def predict(self, state: EKFState, u) -> EKFState:
        """Time update over one sample with torque ``u`` [N m]."""
        xf, Phi, Gam = self._rk4(state.x[None, :], np.asarray(u, float)[None, :])
        Phi, Gam = Phi[0], Gam[0]
        P = Phi @ state.P @ Phi.T + Gam @ self.process_noise @ Gam.T + self.state_noise * np.eye(Phi.shape[0])
        return EKFState(x=xf[0], P=0.5 * (P + P.T))


def extended_kalman_filter(dynamics: ArmDynamics, *, dt: float, sensors=None, substeps: int = 2,
                           process_noise=1e-2, measurement_noise=1e-4, state_noise=1e-10,
                           initial_covariance=1e-6, compile="auto") -> ExtendedKalmanFilter:
    """Extended Kalman filter on the RK4-discretised nonlinear arm.

    Parameters
    ----------
    dynamics : ArmDynamics
        Model the filter runs (usually the NMPC's design model).
    dt : float
        Sample period [s].
    sensors : sequence of str, optional
        Outputs read; default ``theta{i}`` and ``joint_deflection{i}`` of every joint (as the linear
        MPC, :func:`flexctrl.controllers.mpc.linear_mpc`: hub-rate feedback destabilises the modes
        a reduced model lacks).
    substeps : int
        RK4 steps per sample.
    process_noise : float or array_like
        Torque disturbance covariance [(N m)^2]: scalar, per joint, or matrix.
    measurement_noise : float or array_like
        Sensor noise covariance [sensor unit^2]: scalar, per sensor, or matrix (default 1e-4, the
        robust choice of :func:`~flexctrl.controllers.mpc.linear_mpc`).
    state_noise : float
        Covariance added on every state per sample (keeps the filter well posed).
    initial_covariance : float or array_like
        Initial P: scalar (times identity), diagonal, or matrix.
    compile : bool or "auto"
        JIT-compile the model's stage function (see :mod:`flexctrl.controllers.nmpc`).

    Returns
    -------
    ExtendedKalmanFilter
    """
    if not isinstance(dynamics, ArmDynamics):
        raise ParameterError(f"dynamics must be an ArmDynamics (flexctrl.models.arm.arm_dynamics), got "
                             f"{type(dynamics).__name__}")
    dt = _check_dt(dt)
    substeps = _check_substeps(substeps)
    n, n_x = dynamics.n_links, dynamics.n_x
    sensors = _default_sensors(n) if sensors is None else tuple(sensors)
    names = list(dynamics.output_names)
    missing = [s for s in sensors if s not in names]
    if missing or not sensors:
        raise ParameterError(f"sensors {missing or sensors!r} are not outputs of the model; choose from {names}")
    rows = [names.index(s) for s in sensors]

    def cov(name, v, k):
        a = np.asarray(v, float)
        a = np.diag(np.broadcast_to(a, (k,))) if a.ndim <= 1 else a
        if a.shape != (k, k) or not np.all(np.isfinite(a)) or np.any(np.linalg.eigvalsh(0.5 * (a + a.T)) < 0):
            raise ParameterError(f"{name} must be a covariance: scalar, {k} variances or a ({k}, {k}) PSD matrix, "
                                 f"got {v!r}")
        return 0.5 * (a + a.T)

    Qn = cov("process_noise", process_noise, n)
    Rn = cov("measurement_noise", measurement_noise, len(sensors))
    if np.any(np.linalg.eigvalsh(Rn) <= 0):
        raise ParameterError("measurement_noise must be positive definite")
    P0 = cov("initial_covariance", initial_covariance, n_x)
    if not (np.isfinite(state_noise) and state_noise >= 0):
        raise ParameterError(f"state_noise must be >= 0, got {state_noise!r}")
    stage = _stage_function(dynamics.n_modes, resolve_compile(compile))
    rk4 = _RK4(stage, dynamics.parameters, 1, n_x, n, dt, substeps)
    x = ca.SX.sym("x", n_x)
    y = dynamics.symbolic.outputs(x, ca.DM(dynamics.parameters))[rows]
    h = ca.Function("ekf_h", [x], [y, ca.jacobian(y, x)])
    return ExtendedKalmanFilter(sensors=sensors, dt=dt, process_noise=Qn, measurement_noise=Rn,
                                state_noise=float(state_noise), initial_covariance=P0, _rk4=rk4, _h=h)


class _FullState:
    """Pass-through 'estimator' for full_state=True: the measurement is the state."""

    def __init__(self, names):
        self.sensors = tuple(names)

    def start(self, y0, x_guess):
        return None

    def correct(self, state, y):
        return np.asarray(y, float).copy(), None

    def predict(self, state, u):
        return None


# --------------------------------------------------------------------------------------------
# Controller
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NMPCState:
    """Running state of a :class:`NonlinearMPC`.

    Attributes
    ----------
    estimator : object
        The estimator's running state.
    u_prev : numpy.ndarray, shape (n_joints,)
        Torque applied at the previous sample [N m].
    X : numpy.ndarray or None, shape (N + 1, n_x)
        Shooting states of the last solution [model units] (the warm start, shifted before use).
    U : numpy.ndarray or None, shape (N, n_joints)
        Torques of the last solution [N m].
    plan_age : int
        Samples since (X, U) were computed by a successful solve.
    lam_g, lam_x : numpy.ndarray or None
        IPOPT multipliers (warm start).
    x_hat : numpy.ndarray or None
        The state estimate the last solve started from.
    """

    estimator: Any
    u_prev: np.ndarray
    X: np.ndarray | None = field(default=None, repr=False)
    U: np.ndarray | None = field(default=None, repr=False)
    plan_age: int = 0
    lam_g: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    x_hat: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True, kw_only=True, eq=False)
class NonlinearMPC:
    """Nonlinear MPC on the arm model (module docstring): an immutable description.

    Build it with :func:`nonlinear_mpc`; it follows the controller contract of
    :mod:`flexctrl.controllers.base` (``start`` -> :class:`NMPCState`, ``step`` ->
    :class:`~flexctrl.controllers.base.ControllerStep`).

    Attributes
    ----------
    name : str
        "nonlinear MPC (RTI)" or "nonlinear MPC (IPOPT)".
    dt : float
        Sample period [s].
    sensors : tuple of str
        Measurement vector (plant outputs, or the state names with ``full_state``).
    n_joints : int
        Number of torques.
    horizon : int
        N [samples].
    substeps : int
        RK4 steps per sample.
    Q, R, P : numpy.ndarray
        Weights on (x - x_s), (u - u_s), terminal (x_N - x_s).
    torque_limit, torque_rate_limit : numpy.ndarray or None
        [N m], [N m/s].
    real_time_iteration : bool
        RTI (True) or IPOPT to convergence (False).
    sqp_iterations : int
        Gauss-Newton SQP iterations per sample in RTI mode.
    full_state : bool
        The measurement is the plant state.
    K : numpy.ndarray, shape (n_joints, n_x)
        LQR gain of the linearised model at ``configuration`` (fallback law).
    configuration : tuple of float
        Design joint angles [rad] (for P, dict weights and the fallback).
    dynamics : ArmDynamics
        The prediction model.
    estimator : StateEstimator
        State estimator in use.
    info : dict
        Design data.
    """

    name: str
    dt: float
    sensors: tuple[str, ...]
    n_joints: int
    horizon: int
    substeps: int
    Q: np.ndarray = field(repr=False)
    R: np.ndarray = field(repr=False)
    P: np.ndarray = field(repr=False)
    torque_limit: np.ndarray | None
    torque_rate_limit: np.ndarray | None
    real_time_iteration: bool
    sqp_iterations: int
    full_state: bool
    K: np.ndarray = field(repr=False)
    configuration: tuple[float, ...]
    dynamics: ArmDynamics = field(repr=False)
    estimator: Any = field(repr=False)
    info: dict = field(default_factory=dict, repr=False)
    _rk4: Any = field(repr=False, default=None)
    _rk4_1: Any = field(repr=False, default=None)
    _qp: Any = field(repr=False, default=None)
    _nlp: Any = field(repr=False, default=None)
    _target_cache: dict = field(repr=False, default_factory=dict)

    # -- contract ---------------------------------------------------------------------------
    def start(self, y0, r0) -> NMPCState:
        """Initial state: estimator started at the arm at rest at ``r0`` (measured hub angles if read)."""
        y0 = self._measurement(y0)
        r0 = self._reference(r0)
        theta = r0.copy()
        for i in range(self.n_joints):  # start the estimate at the measured hub angles where there are some
            name = f"theta{i + 1}"
            if name in self.sensors and not self.full_state:
                theta[i] = y0[self.sensors.index(name)]
        xg, _ = self.target(theta)
        return NMPCState(estimator=self.estimator.start(y0, xg), u_prev=self.target(r0)[1].copy())

    def step(self, state: NMPCState, y, r) -> ControllerStep:
        """One sample: estimator correction, NMPC solve (or fallback), estimator prediction."""
        y = self._measurement(y)
        r = self._reference(r)
        x_hat, est = self.estimator.correct(state.estimator, y)
        u, new, status = self._solve(x_hat, r, state)
        est = self.estimator.predict(est, u)
        return ControllerStep(u=u, state=NMPCState(estimator=est, u_prev=u, X=new.X, U=new.U, plan_age=new.plan_age,
                                                   lam_g=new.lam_g, lam_x=new.lam_x, x_hat=x_hat),
                              status=status)

    def with_torque_limit(self, limit) -> "NonlinearMPC":
        """A copy that knows the actuator limit |tau_i| <= limit_i [N m] (scalar or per joint).

        Its problem bounds every planned torque by the tighter of ``limit`` and its own
        ``torque_limit`` (where its own is tighter it is kept), its output is projected onto that
        box, and its estimator predicts with the projected torque, i.e. the torque applied.
        """
        lim = tighter_limit(self.torque_limit, check_torque_limit(limit, self.n_joints, name="limit"))
        if self.torque_limit is not None and np.array_equal(lim, self.torque_limit):
            return self
        nlp = self._nlp
        if nlp is not None:  # IPOPT: the torque bounds are the last N n_u variable bounds
            nlp = dict(nlp, lbx=nlp["lbx"].copy(), ubx=nlp["ubx"].copy())
            k = self.horizon * self.n_joints
            nlp["lbx"][-k:] = -np.tile(lim, self.horizon)
            nlp["ubx"][-k:] = np.tile(lim, self.horizon)
        return dataclasses.replace(self, torque_limit=lim, _nlp=nlp, _target_cache={})

    # -- problem ----------------------------------------------------------------------------
    def target(self, r) -> tuple[np.ndarray, np.ndarray]:
        """(x_s, u_s): the arm at rest at joint angles ``r``, statically deflected, and its holding torque."""
        r = self._reference(r)
        key = tuple(np.round(r, 15))
        hit = self._target_cache.get(key)
        if hit is not None:
            return hit
        delta, u = static_equilibrium(self.dynamics, r)
        xs = np.concatenate([r, delta, np.zeros(self.dynamics.n_q)])
        if len(self._target_cache) > 64:  # references change smoothly; keep the cache small
            self._target_cache.clear()
        self._target_cache[key] = (xs, np.asarray(u, float))
        return xs, np.asarray(u, float)

    def solve(self, x, r, *, u_prev=None, warm_start: NMPCState | None = None,
              sqp_iterations: int | None = None) -> tuple[np.ndarray, NMPCState, str]:
        """Solve the NMPC problem from absolute state ``x`` for joint reference ``r``.

        Parameters
        ----------
        x : array_like, shape (n_x,)
            State [rad, m, rad/s, m/s] (absolute, ``dynamics.state_names``).
        r : array_like, shape (n_joints,)
            Joint reference [rad].
        u_prev : array_like, optional
            Previous torque [N m] (rate limit); default the holding torque of ``r``.
        warm_start : NMPCState, optional
            Previous solution to start from.
        sqp_iterations : int, optional
            Override of the RTI iteration count (e.g. many, to converge).

        Returns
        -------
        u : numpy.ndarray, shape (n_joints,)
            First torque [N m].
        state : NMPCState
            Holds the solution trajectory (X, U).
        status : str
            "ok" or the failure and fallback.
        """
        x = np.asarray(x, float)
        if x.shape != (self.dynamics.n_x,) or not np.all(np.isfinite(x)):
            raise ParameterError(f"x must be {self.dynamics.n_x} finite state values, got shape {x.shape}")
        r = self._reference(r)
        u_prev = self.target(r)[1] if u_prev is None else np.asarray(u_prev, float)
        st = warm_start if warm_start is not None else NMPCState(estimator=None, u_prev=u_prev)
        st = NMPCState(estimator=None, u_prev=u_prev, X=st.X, U=st.U, plan_age=st.plan_age, lam_g=st.lam_g,
                       lam_x=st.lam_x)
        u, new, status = self._solve(x, r, st, sqp_iterations=sqp_iterations)
        return u, new, status

    def _initial_guess(self, x_hat, us, state: NMPCState):
        N = self.horizon
        if state.X is not None and state.plan_age == 0:
            X = np.vstack([state.X[1:], state.X[-1:]])
            U = np.vstack([state.U[1:], state.U[-1:]])
        else:  # cold: hold the steady torque and roll the model out from the estimate
            U = np.tile(us, (N, 1))
            X = np.empty((N + 1, x_hat.size))
            X[0] = x_hat
            for k in range(N):
                X[k + 1] = self._rk4_1(X[k][None, :], U[k][None, :])[0][0]
        X = X.copy()
        X[0] = x_hat
        return X, U

    def _solve(self, x_hat, r, state: NMPCState, *, sqp_iterations=None):
        xs, us = self.target(r)
        if self.torque_limit is not None and self.torque_rate_limit is not None:
            lo = np.maximum(-self.torque_limit, state.u_prev - self.torque_rate_limit * self.dt)
            hi = np.minimum(self.torque_limit, state.u_prev + self.torque_rate_limit * self.dt)
            if np.any(lo > hi):
                return self._fallback(x_hat, xs, us, state, "infeasible: the torque limit cannot be reached from the "
                                                           "previous torque within the rate limit")
        X, U = self._initial_guess(x_hat, us, state)
        if self.real_time_iteration:
            its = self.sqp_iterations if sqp_iterations is None else int(sqp_iterations)
            for _ in range(its):
                ok, why, X, U = self._rti_step(X, U, xs, us, state.u_prev)
                if not ok:
                    return self._fallback(x_hat, xs, us, state, f"QP failed ({why})")
            lam_g = lam_x = None
        else:
            ok, why, X, U, lam_g, lam_x = self._ipopt(X, U, x_hat, xs, us, state)
            if not ok:
                return self._fallback(x_hat, xs, us, state, f"NLP failed ({why})")
        u = self._project(U[0].copy(), state.u_prev)
        new = NMPCState(estimator=None, u_prev=u, X=X, U=U, plan_age=0, lam_g=lam_g, lam_x=lam_x)
        return u, new, "ok"

    def _project(self, u, u_prev):
        return project_onto_actuator_limits(u, u_prev, torque_limit=self.torque_limit,
                                            torque_rate_limit=self.torque_rate_limit, dt=self.dt)

    def _fallback(self, x_hat, xs, us, state: NMPCState, reason):
        if state.U is not None and state.plan_age + 1 < self.horizon:
            u = self._project(state.U[state.plan_age + 1].copy(), state.u_prev)
            new = NMPCState(estimator=None, u_prev=u, X=state.X, U=state.U, plan_age=state.plan_age + 1)
            return u, new, f"{reason}; fallback: previous plan shifted"
        u = self._project(us - self.K @ (x_hat - xs), state.u_prev)
        return u, NMPCState(estimator=None, u_prev=u), f"{reason}; fallback: LQR within the actuator limits"

    # -- real-time iteration ------------------------------------------------------------------
    def _rti_step(self, X, U, xs, us, u_prev):
        """One Gauss-Newton SQP step on the multiple-shooting problem, condensed, solved by DAQP."""
        N, nu = self.horizon, self.n_joints
        nx = X.shape[1]
        F, Phi, Gam = self._rk4(X[:-1], U)
        c = F - X[1:]                                  # shooting defects
        # forward: dX_k = S_k dU + d_k (dX_0 = 0: X_0 is the estimate)
        S = np.zeros((N + 1, nx, N * nu))
        d = np.zeros((N + 1, nx))
        for k in range(N):
            S[k + 1, :, :k * nu] = Phi[k] @ S[k, :, :k * nu]
            S[k + 1, :, k * nu:(k + 1) * nu] = Gam[k]
            d[k + 1] = Phi[k] @ d[k] + c[k]
        eps = X + d - xs                              # predicted error at dU = 0
        # backward: T_k = W_k S_k + Phi_k' T_{k+1}, lam_k = W_k eps_k + Phi_k' lam_{k+1}
        T = self.P @ S[N]
        lam = self.P @ eps[N]
        Hrows = np.empty((N, nu, N * nu))
        grows = np.empty((N, nu))
        for k in range(N - 1, -1, -1):
            Hrows[k] = Gam[k].T @ T
            grows[k] = Gam[k].T @ lam
            if k > 0:
                T = self.Q @ S[k] + Phi[k].T @ T
                lam = self.Q @ eps[k] + Phi[k].T @ lam
        H = 2.0 * Hrows.reshape(N * nu, N * nu)
        H += np.kron(np.eye(N), 2.0 * self.R)
        H = 0.5 * (H + H.T)
        g = 2.0 * grows.reshape(-1) + 2.0 * ((U - us) @ self.R.T).reshape(-1)
        qp = self._qp
        scale = 1.0 / float(np.max(np.diag(H)))
        qp.set_hessian(H * scale)
        qp.g[:] = g * scale
        Uf = U.reshape(-1)
        if self.torque_limit is not None:
            lim = np.tile(self.torque_limit, N)
            qp.lbx[:] = -lim - Uf
            qp.ubx[:] = lim - Uf
        else:
            qp.lbx[:] = -np.inf
            qp.ubx[:] = np.inf
        if self.torque_rate_limit is not None:
            dlt = self.torque_rate_limit * self.dt
            qp.lbx[:nu] = np.maximum(qp.lbx[:nu], u_prev - dlt - U[0])
            qp.ubx[:nu] = np.minimum(qp.ubx[:nu], u_prev + dlt - U[0])
            if N > 1:
                dU = (U[1:] - U[:-1]).reshape(-1)
                qp.lba[:] = -np.tile(dlt, N - 1) - dU
                qp.uba[:] = np.tile(dlt, N - 1) - dU
        qp.x0[:] = 0.0
        ok, why, _ = qp.solve()
        if not ok:
            return False, why, X, U
        dU = qp.x.copy()
        Xn = X + d + S @ dU
        Xn[0] = X[0]
        Un = U + dU.reshape(N, nu)
        if self.torque_limit is not None:
            Un = np.clip(Un, -self.torque_limit, self.torque_limit)  # solver tolerance only
        return True, "ok", Xn, Un

    # -- IPOPT ----------------------------------------------------------------------------------
    def _ipopt(self, X, U, x_hat, xs, us, state: NMPCState):
        nlp = self._nlp
        N, nu, nx = self.horizon, self.n_joints, X.shape[1]
        w0 = np.concatenate([X.reshape(-1), U.reshape(-1)])
        p = np.concatenate([x_hat, xs, us, state.u_prev])
        args = dict(x0=w0, p=p, lbx=nlp["lbx"], ubx=nlp["ubx"], lbg=nlp["lbg"], ubg=nlp["ubg"])
        if state.lam_g is not None and state.plan_age == 0:
            lg = state.lam_g.copy()
            # shift the dynamics multipliers with the trajectory
            lg[nx:nx + (N - 1) * nx] = state.lam_g[2 * nx:nx + N * nx]
            args.update(lam_g0=lg, lam_x0=np.zeros_like(w0))
        try:
            sol = nlp["solver"](**args)
        except RuntimeError as exc:
            return False, str(exc).splitlines()[-1][:200], X, U, None, None
        st = nlp["solver"].stats()
        if not st.get("success", False):
            return False, f"ipopt: {st.get('return_status', '?')}", X, U, None, None
        w = np.asarray(sol["x"]).ravel()
        Xn = w[:(N + 1) * nx].reshape(N + 1, nx)
        Un = w[(N + 1) * nx:].reshape(N, nu)
        return True, "ok", Xn, Un, np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()

    # -- checks -----------------------------------------------------------------------------------
    def _measurement(self, y):
        return check_measurement(y, self.sensors)

    def _reference(self, r):
        return check_reference(r, [f"theta{i + 1}" for i in range(self.n_joints)], unit="rad")


def _build_ipopt(dynamics, *, N, dt, substeps, Q, R, P, torque_limit, rate, options):
    nx, nu = dynamics.n_x, dynamics.n_links
    F = _sx_rk4(dynamics, dt, substeps)
    # MX on top of the mapped SX stage map: CasADi then differentiates one stage, not N copies
    # (building the NLP drops from ~45 s to seconds for N = 50)
    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", nu, N)
    p = ca.MX.sym("p", 2 * nx + 2 * nu)
    x_hat, xs, us, u_prev = p[:nx], p[nx:2 * nx], p[2 * nx:2 * nx + nu], p[2 * nx + nu:]
    Fm = F.map(N)
    Xn = Fm(X[:, :N], U)
    g = [X[:, 0] - x_hat, ca.vec(Xn - X[:, 1:])]
    J = 0
    Qd, Rd, Pd = ca.DM(Q), ca.DM(R), ca.DM(P)
    for k in range(N):
        e = X[:, k] - xs
        v = U[:, k] - us
        J += ca.bilin(Qd, e, e) + ca.bilin(Rd, v, v)
    e = X[:, N] - xs
    J += ca.bilin(Pd, e, e)
    lbg = [np.zeros(nx), np.zeros(N * nx)]
    ubg = [np.zeros(nx), np.zeros(N * nx)]
    if rate is not None:
        dlt = rate * dt
        g.append(U[:, 0] - u_prev)
        lbg.append(-dlt)
        ubg.append(dlt)
        if N > 1:
            g.append(ca.vec(U[:, 1:] - U[:, :-1]))
            lbg.append(-np.tile(dlt, N - 1))
            ubg.append(np.tile(dlt, N - 1))
    # variables ordered [X (column by column); U]: matches NMPCState.X.reshape(-1), U.reshape(-1)
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
            "ipopt.acceptable_tol": 1e-8, "ipopt.max_iter": 200, "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-3, "error_on_fail": False}
    if options:
        opts.update(options)
    solver = ca.nlpsol("nmpc_ipopt", "ipopt", {"x": w, "p": p, "f": J, "g": ca.vertcat(*g)}, opts)
    lbx = np.full(w.shape[0], -np.inf)
    ubx = np.full(w.shape[0], np.inf)
    if torque_limit is not None:
        lbx[(N + 1) * nx:] = -np.tile(torque_limit, N)
        ubx[(N + 1) * nx:] = np.tile(torque_limit, N)
    return {"solver": solver, "lbx": lbx, "ubx": ubx, "lbg": np.concatenate(lbg), "ubg": np.concatenate(ubg)}


def nonlinear_mpc(dynamics: ArmDynamics, *, dt: float, horizon: int, Q, R, torque_limit, P=None,
                  torque_rate_limit=None, configuration=None, substeps: int = 2, real_time_iteration: bool = True,
                  sqp_iterations: int = 1, sensors=None, estimator: StateEstimator | None = None,
                  full_state: bool = False, solver: str = "auto", ipopt_options: dict | None = None,
                  compile="auto") -> NonlinearMPC:
    """Nonlinear MPC of the flexible arm by multiple shooting (module docstring for the problem).

    Parameters
    ----------
    dynamics : ArmDynamics
        Prediction model (e.g. ``arm_dynamics(arm, n_modes=2)``).
    dt : float
        Sample period [s].
    horizon : int
        N [samples].
    Q : array_like or dict
        State weight on (x - x_s): (n_x, n_x) matrix, n_x diagonal or scalar, or {output name:
        weight} converted to C' W C with the output Jacobian C at ``configuration``.
    R : array_like
        Torque weight [1/(N m)^2], positive definite.
    torque_limit : float or array_like or None
        |u_i| <= torque_limit_i [N m] (hard). Required (pass None explicitly for none).
    P : array_like, optional
        Terminal weight; default: DARE of the RK4-discretised linearisation at ``configuration``.
    torque_rate_limit : float or array_like, optional
        |u_i[k] - u_i[k-1]| <= torque_rate_limit_i dt [N m/s] (hard).
    configuration : array_like, optional
        Design joint angles [rad] for P, dict weights and the fallback LQR; default zeros.
    substeps : int
        RK4 steps per sample (2 keeps the RK4 stable and accurate to ~1 % up to ~300 rad/s at
        dt = 0.01 s; raise it for stiffer models).
    real_time_iteration : bool
        One Gauss-Newton SQP step per sample (True) or IPOPT to convergence (False).
    sqp_iterations : int
        SQP steps per sample in RTI mode (1 = RTI).
    sensors : sequence of str, optional
        Outputs read by the default estimator (an :func:`extended_kalman_filter` on ``dynamics``);
        default ``theta{i}`` and ``joint_deflection{i}``.
    estimator : StateEstimator, optional
        Another estimator (its ``sensors`` are the controller's).
    full_state : bool
        Read the plant state directly (benchmarks with a custom loop; module docstring).
    solver : str
        QP solver of the RTI ("auto" = "daqp"; any key of :data:`flexctrl.controllers.mpc.QP_SOLVERS`).
    ipopt_options : dict, optional
        Extra CasADi/IPOPT options (``"ipopt.tol"`` etc.) for ``real_time_iteration=False``.
    compile : bool or "auto"
        JIT-compile the model's stage function (~2 s once per arm structure and process).

    Returns
    -------
    NonlinearMPC

    Raises
    ------
    ParameterError
        For wrong arguments.
    SolverError
        If the Riccati equation for P has no stabilising solution, or compilation fails.
    """
    if not isinstance(dynamics, ArmDynamics):
        raise ParameterError(f"dynamics must be an ArmDynamics (flexctrl.models.arm.arm_dynamics), got "
                             f"{type(dynamics).__name__}")
    dt = _check_dt(dt)
    N = _check_horizon(horizon)
    substeps = _check_substeps(substeps)
    if isinstance(sqp_iterations, bool) or not isinstance(sqp_iterations, (int, np.integer)) or sqp_iterations < 1:
        raise ParameterError(f"sqp_iterations must be an integer >= 1, got {sqp_iterations!r}")
    n, nx = dynamics.n_links, dynamics.n_x
    cfg = np.zeros(n) if configuration is None else np.asarray(configuration, float).ravel()
    if cfg.shape != (n,) or not np.all(np.isfinite(cfg)):
        raise ParameterError(f"configuration must be {n} finite joint angles [rad], got {configuration!r}")
    tl = _positive_vector("torque_limit", torque_limit, n, unit="N m")
    rl = _positive_vector("torque_rate_limit", torque_rate_limit, n, unit="N m/s")
    if solver == "auto":
        solver = "daqp"
    if solver not in QP_SOLVERS:
        raise ParameterError(f"solver must be 'auto' or one of {sorted(QP_SOLVERS)}, got {solver!r}")
    compiled = resolve_compile(compile)

    # linearisation at the design configuration: dict weights, P and the fallback LQR
    delta0, u0 = static_equilibrium(dynamics, cfg)
    x0 = np.concatenate([cfg, delta0, np.zeros(dynamics.n_q)])
    stage = _stage_function(dynamics.n_modes, compiled)
    rk4_1 = _RK4(stage, dynamics.parameters, 1, nx, n, dt, substeps)
    _, Ad, Bd = rk4_1(x0[None, :], np.asarray(u0, float)[None, :])
    Ad, Bd = Ad[0], Bd[0]
    if isinstance(Q, dict):
        _, _, C = (np.asarray(v) for v in dynamics.symbolic.linearization(x0, u0, dynamics.parameters))
        ss = control.ss(np.zeros((nx, nx)), np.zeros((nx, n)), C, np.zeros((C.shape[0], n)),
                        outputs=list(dynamics.output_names))
        Qm = _weight_matrix("Q", Q, nx, ss)
    else:
        Qm = _weight_matrix("Q", Q, nx)
    Qm = 0.5 * (Qm + Qm.T)
    Rm = _weight_matrix("R", R, n)
    Rm = 0.5 * (Rm + Rm.T)
    if np.any(np.linalg.eigvalsh(Rm) <= 0):
        raise ParameterError("R must be positive definite")
    if np.min(np.linalg.eigvalsh(Qm)) < -1e-10 * max(1.0, np.abs(Qm).max()):
        raise ParameterError("Q must be positive semidefinite")
    try:
        K, S, _ = riccati.dlqr(Ad, Bd, Qm, Rm)
    except Exception as exc:
        raise SolverError(f"the discrete Riccati equation at configuration={cfg.tolist()} has no stabilising "
                          f"solution ({exc}); weight the joint angles in Q") from exc
    Pm = 0.5 * (np.asarray(S) + np.asarray(S).T) if P is None else _weight_matrix("P", P, nx)
    Pm = 0.5 * (Pm + Pm.T)

    if full_state:
        if estimator is not None or sensors is not None:
            raise ParameterError("full_state=True reads the plant state: do not pass sensors or estimator")
        est = _FullState(dynamics.state_names)
    elif estimator is not None:
        if not all(hasattr(estimator, a) for a in ("sensors", "start", "correct", "predict")):
            raise ParameterError("estimator must have sensors, start(y0, x_guess), correct(state, y) and "
                                 "predict(state, u) (see StateEstimator)")
        if sensors is not None and tuple(sensors) != tuple(estimator.sensors):
            raise ParameterError("sensors and estimator.sensors differ; pass only the estimator")
        est = estimator
    else:
        est = extended_kalman_filter(dynamics, dt=dt, sensors=sensors, substeps=substeps, compile=compiled)

    rk4 = _RK4(stage, dynamics.parameters, N, nx, n, dt, substeps)
    qp = None
    nlp = None
    if real_time_iteration:
        m = (N - 1) * n if rl is not None else 0
        D = np.zeros((m, N * n))
        for k in range(1, N if rl is not None else 1):
            D[(k - 1) * n:k * n, k * n:(k + 1) * n] = np.eye(n)
            D[(k - 1) * n:k * n, (k - 1) * n:k * n] = -np.eye(n)
        qp = QPSolver("nmpc_rti_qp", solver, np.eye(N * n), D, h_pattern=np.ones((N * n, N * n), bool))
    else:
        nlp = _build_ipopt(dynamics, N=N, dt=dt, substeps=substeps, Q=Qm, R=Rm, P=Pm, torque_limit=tl, rate=rl,
                           options=ipopt_options)
    mode = "RTI" if real_time_iteration else "IPOPT"
    info = dict(mode=mode, horizon=N, substeps=substeps, solver=solver if real_time_iteration else "ipopt",
                compiled=compiled, K=np.asarray(K).tolist(), configuration=cfg.tolist())
    return NonlinearMPC(
        name=f"nonlinear MPC ({mode})", dt=dt, sensors=tuple(est.sensors), n_joints=n, horizon=N, substeps=substeps,
        Q=Qm, R=Rm, P=Pm, torque_limit=tl, torque_rate_limit=rl, real_time_iteration=bool(real_time_iteration),
        sqp_iterations=int(sqp_iterations), full_state=bool(full_state), K=np.asarray(K),
        configuration=tuple(cfg.tolist()), dynamics=dynamics, estimator=est, info=info, _rk4=rk4, _rk4_1=rk4_1,
        _qp=qp, _nlp=nlp,
    )
