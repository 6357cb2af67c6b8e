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
~20x more (:mod:`flexctrl.controllers.mpc.integration`; the RTI step itself is
:mod:`flexctrl.controllers.mpc.rti`, the IPOPT problem :mod:`flexctrl.controllers.mpc.ipopt`).

Why not CasADi's ``sqpmethod`` for RTI: it would hand the sparse multiple-shooting QP
(N (n_x + n_u) variables) to a QP solver; with the symbolic Jacobian of the RK4 map that costs
~64 ms per sample for the two-link arm (measured), and the sparse QP solvers CasADi ships
(HPIPM, OSQP) were slower than condensing + DAQP on this size (``bench_mpc.py``).

State estimate
--------------
The controller reads only its named ``sensors``; an extended Kalman filter on the same RK4 model
(:func:`~flexctrl.controllers.mpc.estimators.extended_kalman_filter`) estimates the state unless
another ``estimator`` is given. With
``full_state=True`` the measurement vector *is* the plant state (``sensors`` are then the state
names): for benchmarks with a hand-written loop only; :func:`flexctrl.simulation.simulate` cannot feed it.

Failures: every QP/NLP status is checked; on failure ``ControllerStep.status`` says so
(``Status.INFEASIBLE`` or ``Status.SOLVER_FAILED``, with a ``reason``) and the torque is the next
move of the previous plan (while one is left) or else the LQR of the linearised model at the
design configuration, projected onto the actuator limits. ``solve`` returns the same
:class:`~flexctrl.controllers.mpc.solution.MPCSolution` as the linear MPC.

Workspace and threads: the description holds prototypes of its integrator and QP buffers but never
evaluates them; ``start()`` gives each running state its own (:class:`NMPCWorkspace`, with a
bounded cache of steady-state targets), and the EKF's state carries its own integrator buffers, so
one :class:`NonlinearMPC` can run in several threads at once, each on its own state. The builder,
:func:`~flexctrl.controllers.mpc.nonlinear_design.nonlinear_mpc`, is in
:mod:`flexctrl.controllers.mpc.nonlinear_design`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...models.arm import ArmDynamics
from ...models.linearize import static_equilibrium
from ..base import (ControllerStep, Status, check_measurement, check_reference, check_torque_limit,
                    project_onto_actuator_limits, tighter_limit)
from .ipopt import IpoptNLP
from .rti import rti_step
from .solution import MPCSolution

__all__ = ["NonlinearMPC", "NMPCState", "NMPCWorkspace", "TARGET_CACHE_SIZE"]

#: Steady-state targets (static equilibria) a running state keeps (references change smoothly).
TARGET_CACHE_SIZE = 64


@dataclass(eq=False)
class NMPCWorkspace:
    """Scratch memory of one running :class:`NonlinearMPC` (mutable; not part of the state's value).

    Attributes
    ----------
    rk4, rk4_1 : _RK4
        Integrator workspaces over the horizon and for one point.
    qp : QPSolver or None
        The RTI's QP workspace (None with IPOPT).
    nlp : IpoptWorkspace or None
        IPOPT's buffers (None with RTI).
    targets : dict
        Cache {reference: (x_s, u_s)} of at most :data:`TARGET_CACHE_SIZE` entries (cleared when
        full; :meth:`clear` empties it).
    """

    rk4: Any
    rk4_1: Any
    qp: Any = None
    nlp: Any = None
    targets: dict = field(default_factory=dict)

    def clear(self) -> None:
        """Empty the target cache."""
        self.targets.clear()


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
    workspace : NMPCWorkspace or None
        Scratch memory from ``start`` (None: a step creates one); excluded from comparison.
    """

    estimator: Any
    u_prev: np.ndarray
    X: np.ndarray | None = field(default=None, repr=False)
    U: np.ndarray | None = field(default=None, repr=False)
    plan_age: int = 0
    lam_g: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    x_hat: np.ndarray | None = field(default=None, repr=False)
    workspace: NMPCWorkspace | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True, kw_only=True, eq=False)
class NonlinearMPC:
    """Nonlinear MPC on the arm model (module docstring): an immutable description.

    Build it with :func:`~flexctrl.controllers.mpc.nonlinear_design.nonlinear_mpc`; it follows the
    controller contract of :mod:`flexctrl.controllers.base` (``start`` -> :class:`NMPCState` with
    its workspace, ``step`` -> :class:`~flexctrl.controllers.base.ControllerStep`).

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
        [N m], [N m/s]; both optional (None: no limit in the problem).
    real_time_iteration : bool
        RTI (True) or IPOPT to convergence (False).
    sqp_iterations : int
        Gauss-Newton SQP iterations per sample in RTI mode.
    full_state : bool
        The measurement is the plant state.
    K : numpy.ndarray, shape (n_joints, n_x)
        LQR gain of the linearised model at ``configuration`` (fallback law); also :attr:`gain`.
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
    # prototypes (copied into each running state's workspace, never evaluated themselves)
    _rk4: Any = field(repr=False, default=None)
    _rk4_1: Any = field(repr=False, default=None)
    _qp: Any = field(repr=False, default=None)
    _nlp: IpoptNLP | None = field(repr=False, default=None)

    @property
    def gain(self) -> np.ndarray:
        """The fallback LQR gain :attr:`K` (n_joints, n_x)."""
        return self.K

    # -- contract ---------------------------------------------------------------------------
    def workspace(self) -> NMPCWorkspace:
        """Fresh scratch memory for one running state (``start`` calls it)."""
        return NMPCWorkspace(rk4=self._rk4.copy(), rk4_1=self._rk4_1.copy(),
                             qp=None if self._qp is None else self._qp.copy(),
                             nlp=None if self._nlp is None else self._nlp.workspace())

    def start(self, y0, r0) -> NMPCState:
        """Initial state: estimator started at the arm at rest at ``r0`` (measured hub angles if read)."""
        y0 = self._measurement(y0)
        r0 = self._reference(r0)
        ws = self.workspace()
        theta = r0.copy()
        for i in range(self.n_joints):  # start the estimate at the measured hub angles where there are some
            name = f"theta{i + 1}"
            if name in self.sensors and not self.full_state:
                theta[i] = y0[self.sensors.index(name)]
        xg, _ = self._target(ws, theta)
        return NMPCState(estimator=self.estimator.start(y0, xg), u_prev=self._target(ws, r0)[1].copy(),
                         workspace=ws)

    def step(self, state: NMPCState, y, r) -> ControllerStep:
        """One sample: estimator correction, NMPC solve (or fallback), estimator prediction."""
        y = self._measurement(y)
        r = self._reference(r)
        ws = state.workspace if state.workspace is not None else self.workspace()
        x_hat, est = self.estimator.correct(state.estimator, y)
        sol, new = self._solve(ws, x_hat, r, state)
        est = self.estimator.predict(est, sol.u)
        nxt = dataclasses.replace(new, estimator=est, x_hat=x_hat, workspace=ws)
        return ControllerStep(u=sol.u, state=nxt, status=sol.status, reason=sol.reason)

    def with_torque_limit(self, limit) -> "NonlinearMPC":
        """A copy that knows the actuator limit |tau_i| <= limit_i [N m] (scalar or per joint).

        Its problem bounds every planned torque by the tighter of ``limit`` and its own
        ``torque_limit`` (where its own is tighter it is kept), its output is projected onto that
        box, and its estimator predicts with the projected torque, i.e. the torque applied.
        """
        lim = tighter_limit(self.torque_limit, check_torque_limit(limit, self.n_joints, name="limit"))
        if self.torque_limit is not None and np.array_equal(lim, self.torque_limit):
            return self
        nlp = None if self._nlp is None else self._nlp.with_torque_bounds(lim, self.horizon)
        return dataclasses.replace(self, torque_limit=lim, _nlp=nlp)

    # -- problem ----------------------------------------------------------------------------
    def target(self, r) -> tuple[np.ndarray, np.ndarray]:
        """(x_s, u_s): the arm at rest at joint angles ``r``, statically deflected, and its holding torque."""
        r = self._reference(r)
        delta, u = static_equilibrium(self.dynamics, r)
        return np.concatenate([r, delta, np.zeros(self.dynamics.n_q)]), np.asarray(u, float)

    def _target(self, ws: NMPCWorkspace, r):
        """:meth:`target` through the workspace's bounded cache."""
        key = tuple(np.round(r, 15))
        hit = ws.targets.get(key)
        if hit is None:
            if len(ws.targets) >= TARGET_CACHE_SIZE:
                ws.clear()
            hit = ws.targets[key] = self.target(r)
        return hit

    def solve(self, x, r, *, u_prev=None, warm_start: NMPCState | None = None,
              sqp_iterations: int | None = None) -> MPCSolution:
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
            Previous solution to start from (and whose workspace is used).
        sqp_iterations : int, optional
            Override of the RTI iteration count (e.g. many, to converge).

        Returns
        -------
        MPCSolution
            ``u`` the first torque [N m], ``plan`` the torques U (N, n_joints), ``states`` the
            shooting states X (N + 1, n_x), ``status``/``reason``; IPOPT's multipliers in
            ``lam_g``/``lam_x``.
        """
        x = np.asarray(x, float)
        if x.shape != (self.dynamics.n_x,) or not np.all(np.isfinite(x)):
            raise ParameterError(f"x must be {self.dynamics.n_x} finite state values, got shape {x.shape}")
        r = self._reference(r)
        ws = warm_start.workspace if warm_start is not None and warm_start.workspace is not None \
            else self.workspace()
        u_prev = self._target(ws, r)[1] if u_prev is None else np.asarray(u_prev, float)
        st = warm_start if warm_start is not None else NMPCState(estimator=None, u_prev=u_prev)
        st = NMPCState(estimator=None, u_prev=u_prev, X=st.X, U=st.U, plan_age=st.plan_age, lam_g=st.lam_g,
                       lam_x=st.lam_x)
        return self._solve(ws, x, r, st, sqp_iterations=sqp_iterations)[0]

    def _initial_guess(self, ws: NMPCWorkspace, x_hat, us, state: NMPCState):
        N = self.horizon
        if state.X is not None and state.plan_age == 0:
            X = np.vstack([state.X[1:], state.X[-1:]])
            U = np.vstack([state.U[1:], state.U[-1:]])
        else:  # cold: hold the steady torque and roll the model out from the estimate
            U = np.tile(us, (N, 1))
            X = np.empty((N + 1, x_hat.size))
            X[0] = x_hat
            for k in range(N):
                X[k + 1] = ws.rk4_1(X[k][None, :], U[k][None, :])[0][0]
        X = X.copy()
        X[0] = x_hat
        return X, U

    def _solve(self, ws: NMPCWorkspace, x_hat, r, state: NMPCState, *, sqp_iterations=None):
        """(MPCSolution, the NMPCState fields it leaves: X, U, plan age, multipliers)."""
        xs, us = self._target(ws, r)
        if self.torque_limit is not None and self.torque_rate_limit is not None:
            lo = np.maximum(-self.torque_limit, state.u_prev - self.torque_rate_limit * self.dt)
            hi = np.minimum(self.torque_limit, state.u_prev + self.torque_rate_limit * self.dt)
            if np.any(lo > hi):
                return self._fallback(x_hat, xs, us, state, Status.INFEASIBLE, "infeasible: the torque limit cannot "
                                      "be reached from the previous torque within the rate limit")
        X, U = self._initial_guess(ws, x_hat, us, state)
        lam_g = lam_x = None
        if self.real_time_iteration:
            its = self.sqp_iterations if sqp_iterations is None else int(sqp_iterations)
            rate = None if self.torque_rate_limit is None else self.torque_rate_limit * self.dt
            for _ in range(its):
                ok, why, X, U = rti_step(ws.rk4, ws.qp, X, U, xs, us, state.u_prev, Q=self.Q, R=self.R, P=self.P,
                                         torque_limit=self.torque_limit, rate_per_sample=rate)
                if not ok:
                    return self._fallback(x_hat, xs, us, state, Status.SOLVER_FAILED, f"QP failed ({why})")
            used = self.info.get("solver", "daqp")
        else:
            ok, why, X, U, lam_g, lam_x = self._ipopt(ws, X, U, x_hat, xs, us, state)
            if not ok:
                return self._fallback(x_hat, xs, us, state, Status.SOLVER_FAILED, f"NLP failed ({why})")
            used = "ipopt"
        u = self._project(U[0].copy(), state.u_prev)
        sol = MPCSolution(u=u, plan=U, status=Status.OK, solver=used, states=X, lam_g=lam_g, lam_x=lam_x,
                          iterations=-1)
        return sol, NMPCState(estimator=None, u_prev=u, X=X, U=U, plan_age=0, lam_g=lam_g, lam_x=lam_x)

    def _project(self, u, u_prev):
        return project_onto_actuator_limits(u, u_prev, torque_limit=self.torque_limit,
                                            torque_rate_limit=self.torque_rate_limit, dt=self.dt)

    def _fallback(self, x_hat, xs, us, state: NMPCState, status: Status, reason: str):
        if state.U is not None and state.plan_age + 1 < self.horizon:
            u = self._project(state.U[state.plan_age + 1].copy(), state.u_prev)
            new = NMPCState(estimator=None, u_prev=u, X=state.X, U=state.U, plan_age=state.plan_age + 1)
            return MPCSolution(u=u, plan=None, status=status, reason=f"{reason}; fallback: previous plan shifted",
                               solver="shifted"), new
        u = self._project(us - self.K @ (x_hat - xs), state.u_prev)
        return MPCSolution(u=u, plan=None, status=status, reason=f"{reason}; fallback: LQR within the actuator "
                           "limits", solver="lqr"), NMPCState(estimator=None, u_prev=u)

    # -- IPOPT ----------------------------------------------------------------------------------
    def _ipopt(self, ws: NMPCWorkspace, X, U, x_hat, xs, us, state: NMPCState):
        N, nu, nx = self.horizon, self.n_joints, X.shape[1]
        w0 = np.concatenate([X.reshape(-1), U.reshape(-1)])
        p = np.concatenate([x_hat, xs, us, state.u_prev])
        lg = None
        if state.lam_g is not None and state.plan_age == 0:
            lg = state.lam_g.copy()
            # shift the dynamics multipliers with the trajectory
            lg[nx:nx + (N - 1) * nx] = state.lam_g[2 * nx:nx + N * nx]
        ok, why, w, lam_g, lam_x = ws.nlp.solve(self._nlp, w0, p, lg)
        if not ok:
            return False, why, X, U, None, None
        Xn = w[:(N + 1) * nx].reshape(N + 1, nx)
        Un = w[(N + 1) * nx:].reshape(N, nu)
        return True, "ok", Xn, Un, lam_g, lam_x

    # -- checks -----------------------------------------------------------------------------------
    def _measurement(self, y):
        return check_measurement(y, self.sensors)

    def _reference(self, r):
        return check_reference(r, [f"theta{i + 1}" for i in range(self.n_joints)], unit="rad")
