"""Linear model predictive control on the discretised coupled model (DESIGN §4), QPs solved by CasADi.

(Slightly over 500 lines on purpose: most of it is this problem statement and the numpydoc of
:class:`LinearMPC`; the code itself is the controller's step, its solve and fallbacks.)

Problem solved at every sample
------------------------------
The design model (a :class:`~flexctrl.models.linearize.CoupledModel`, deviation variables about
its operating point x0, u0, y0) is discretised with a zero-order hold at the controller period
``dt`` (``control.c2d``): x+ = A x + B (u - u0). A reference r (joint angles [rad] by default)
maps to the steady state (x_s, u_s) = (N_x, N_u)(r - r0) of :mod:`flexctrl.controllers.lqr`, so
that with e = x - x_s and v = u - u0 - u_s the dynamics are exactly e+ = A e + B v. With the
horizon N the controller solves

    min   sum_{k=0}^{N-1} e_k' Q e_k + v_k' R v_k  +  e_N' P e_N  +  sum_j (rho1_j s_j + rho2_j s_j^2)
    s.t.  e_0 = x_hat - x_s,  e_{k+1} = A e_k + B v_k,
          |u0 + u_s + v_k| <= torque_limit                        (hard)
          |u_k - u_{k-1}| <= torque_rate_limit * dt,  u_{-1} = last torque   (hard)
          |y0_j + c_j (x_s + e_k)| <= soft_limit_j + s_j,  s_j >= 0,  k = 1..N   (soft)
          |y0_j + c_j (x_s + e_k)| <= hard_limit_j                 (hard, optional)

and applies the first torque u0 + u_s + v_0. The terminal weight P defaults to the solution of the
discrete algebraic Riccati equation (``control.dare``), so with no constraint active the first move
*is* the LQR move u0 + u_s - K e_0 of ``control.dlqr`` with the same Q, R (K: the LQR gain,
attribute ``K`` / ``gain``).

Preview (``preview=True``, the default): when the reference is known over the horizon (a window
r_0 .. r_N of the samples k .. k + N, as :func:`flexctrl.simulate` passes for a manoeuvre), every
stage k has its own target (x_s,k, u_s,k) = (N_x, N_u)(r_k - r0), e_k = x_k - x_s,k and
v_k = u_k - u0 - u_s,k. Since A x_s + B u_s = x_s at every steady state, the error dynamics become
e_{k+1} = A e_k + B v_k + (x_s,k - x_s,k+1): the same QP with the known offsets in its vectors, so
the MPC moves ahead of a reference it knows instead of lagging it. With a single reference (or a
window whose rows are equal) it is exactly the problem above.

Formulation and solver
----------------------
The QP is condensed (e_k eliminated, E = Phi e_0 + Gamma V): its Hessian, constraint matrix and
the maps from (e_0, r, u_{-1}) to its vectors are computed once at construction; every step only
fills vectors (:mod:`flexctrl.controllers.mpc.condensed`). The solver is a CasADi ``conic`` built
once with a fixed sparsity and called through a :class:`casadi.FunctionBuffer` (no per-call
conversion; :mod:`flexctrl.controllers.qp`).
The default, ``"daqp"`` (dual active set on the dense condensed QP), was chosen by accuracy and
speed against the other QP solvers CasADi ships; ``benchmarks/bench_mpc.py`` prints the comparison
(accuracy against a KKT-polished reference solution and time per step for each candidate). Every
candidate runs with tolerances that give the first move to better than 1e-6 N m where it can.
DAQP receives the QP in least-distance form (the constant Hessian factorised once, H = L L', the
variables w = L' V): the same problem, but CasADi's plugin would otherwise refactorise H at every
call (:class:`~flexctrl.controllers.qp.LeastDistanceQP`; 0.36 -> 0.16 ms per QP on the benchmark).

Exact unconstrained shortcut: the Hessian is factorised once, so the unconstrained minimiser
V* = -H^-1 g costs one matrix-vector product. If it satisfies every constraint it *is* the QP
solution (the QP is strictly convex and its slacks are zero there) and the solver is skipped;
``shortcut=False`` always calls the solver (the tests check both agree with the LQR).

Soft constraints use one slack per limited output shared by all stages (``slack="horizon"``: the
penalty acts on the largest violation over the horizon, the smallest QP) or one per output and
stage (``slack="stage"``). The L1 term makes the penalty exact: whenever the hard-constrained
problem is feasible and rho1 exceeds the (dual) norm of its multipliers, the soft problem returns
the hard solution; the quadratic term keeps the QP strictly convex. The defaults for rho are
scaled by the problem (see :func:`linear_mpc`).

Warm start and failures
-----------------------
The previous solution, shifted by one sample, is passed to the solver as its initial guess
(primal and dual); the active-set solvers that CasADi calls cold (DAQP) or hot-starts from its own
last working set (qpOASES) ignore it, the first-order and interior-point ones use it. The status
of every solve is checked. If the QP is infeasible or the solver fails, ``ControllerStep.status``
says so (a :class:`~flexctrl.controllers.base.Status` other than OK, with a ``reason``) and the
torque is the documented fallback:

1. with hard output limits: the same problem with those limits made soft (status SOFTENED,
   reason "... fallback: soft output limits");
2. otherwise (status INFEASIBLE or SOLVER_FAILED) ``fallback="lqr"`` (default): the LQR move
   u0 + u_s - K e_0 projected onto the actuator limits (torque box intersected with the rate box;
   where the two contradict, the torque box wins, since that is the physical one); or
   ``fallback="shifted"``: the next move of the last successful plan (while one is left),
   projected the same way, else the LQR move.

State estimate
--------------
The controller reads only its named ``sensors``. A steady-state Kalman filter designed with
``control.dlqe`` (same noise model as :func:`flexctrl.controllers.lqr.lqg`) runs in current-estimator
form: x_hat[k|k] = x_hat[k|k-1] + L_kalman (y[k] - C x_hat[k|k-1]) (the MPC is solved from x_hat[k|k], so
the measurement of this sample is used), x_hat[k+1|k] = A x_hat[k|k] + B (u[k] - u0).

Default sensors are the hub angles and joint deflections, with a measurement noise of 1e-4 (the
filter trusts the model more than ``lqg``'s 1e-6). Both are robustness choices measured on the
two-link arm designed on 2 modes per link and run on 3: the truth's hub-on-spring modes (~610
and ~820 rad/s) lie above the Nyquist frequency at dt = 0.01 s and alias; feeding back the hub
rates, or trusting the sensors at 1e-6, makes that loop unstable (spectral radius 1.4), while
angles + joint deflections at 1e-4 keep it stable (0.98).

Workspace and threads: the description holds the compiled QP solver but never fills or runs it;
``start()`` gives each running state its own solver workspace (:class:`MPCWorkspace`: buffers and
solver memory), so one :class:`LinearMPC` can run in several threads at once, each on its own
state (:mod:`flexctrl.controllers.base`). The builder, :func:`linear_mpc`, is in
:mod:`flexctrl.controllers.mpc.linear_design`.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...models.linearize import CoupledModel
from ..base import (ControllerStep, LinearController, Status, check_measurement, check_reference, check_torque_limit,
                    project_onto_actuator_limits, tighter_limit)
from .condensed import CondensedQP
from .estimators import KalmanFilter
from .solution import MPCSolution

__all__ = ["LinearMPC", "MPCState", "MPCWorkspace", "MPCSolution"]


@dataclass(eq=False)
class MPCWorkspace:
    """Scratch memory of one running :class:`LinearMPC`: its QP solver workspaces (mutable; not data).

    Attributes
    ----------
    qp : QPSolver or LeastDistanceQP
        Workspace of the QP with the hard limits.
    qp_soft : QPSolver or LeastDistanceQP or None
        Workspace of the fallback QP with the hard output limits made soft (None without any).
    """

    qp: Any
    qp_soft: Any = None


@dataclass(frozen=True)
class MPCState:
    """Running state of a :class:`LinearMPC` (returned anew by every step).

    Attributes
    ----------
    x_hat : numpy.ndarray, shape (n_x,)
        A-priori state estimate x_hat[k|k-1] for the coming sample (deviation from ``model.x0``).
    u_prev : numpy.ndarray, shape (n_joints,)
        Torque applied at the previous sample [N m] (the rate limit's reference).
    plan : numpy.ndarray or None, shape (N, n_joints)
        Torque plan of the last successful solve [N m]; ``plan_age`` samples old.
    plan_age : int
        Samples since ``plan`` was computed (its next move is ``plan[plan_age]``).
    z, lam_x, lam_a : numpy.ndarray or None
        Last QP primal/dual solution (warm start, shifted before use).
    slack : float
        Largest predicted soft-limit violation of the last plan, relative to the limit [-].
    workspace : MPCWorkspace or None
        The solver scratch memory ``start`` created (None: a step creates one). Not part of the
        state's value (excluded from comparison); shared by the states that follow from it.
    """

    x_hat: np.ndarray
    u_prev: np.ndarray
    plan: np.ndarray | None = None
    plan_age: int = 0
    z: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    lam_a: np.ndarray | None = field(default=None, repr=False)
    slack: float = 0.0
    workspace: MPCWorkspace | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True, kw_only=True, eq=False)
class LinearMPC:
    """Linear MPC on the ZOH-discretised coupled model (module docstring): an immutable description.

    Build it with :func:`~flexctrl.controllers.mpc.linear_design.linear_mpc`. It follows the
    controller contract of :mod:`flexctrl.controllers.base`: ``start(y0, r0)`` returns an
    :class:`MPCState` (with its workspace), ``step(state, y, r)`` a
    :class:`~flexctrl.controllers.base.ControllerStep` whose ``status`` is ``Status.OK`` or says
    what failed (its ``reason`` which fallback produced the torque).

    Attributes
    ----------
    name : str
        "linear MPC".
    dt : float
        Sample period [s].
    sensors : tuple of str
        Plant outputs read, in the order of the measurement vector.
    n_joints : int
        Number of torques.
    horizon : int
        Prediction horizon N [samples].
    tracking : tuple of str
        Outputs the reference r sets (``theta1..n`` by default; ``ee_x, ee_y`` for end-effector
        references) [rad or m, absolute].
    Ad, Bd : numpy.ndarray, shapes (n_x, n_x), (n_x, n_joints)
        ZOH-discretised design model (deviation variables).
    Q, R, P : numpy.ndarray
        Stage and terminal weights used.
    K : numpy.ndarray, shape (n_joints, n_x)
        LQR gain of (Ad, Bd, Q, R) (``control.dlqr``; the fallback law and the unconstrained MPC);
        also :attr:`gain` (not a stiffness matrix).
    Nx, Nu : numpy.ndarray, shapes (n_x, n_t), (n_joints, n_t)
        Steady-state maps (x_s, u_s) = (Nx, Nu) (r - r0), n_t = len(tracking)
        (:func:`flexctrl.controllers.steady_state.steady_state_maps`).
    torque_limit, torque_rate_limit : numpy.ndarray or None
        |u_i| <= torque_limit_i [N m]; |u_i[k] - u_i[k-1]| <= torque_rate_limit_i dt [N m/s].
        Both optional (None: no limit).
    preview_steps : int
        Samples of reference preview the MPC uses: ``horizon`` with preview, 0 without. When > 0,
        ``step`` and ``solve`` accept a reference window of shape (preview_steps + 1, n_t).
    soft_limits, hard_limits : dict
        {output name: limit} on absolute outputs (soft with slack, or hard).
    soft_penalty : tuple of numpy.ndarray
        (rho1, rho2) per soft-limited output: L1 and quadratic slack weights.
    solver : str
        CasADi QP plugin.
    fallback : str
        "lqr" or "shifted" (module docstring).
    shortcut : bool
        Skip the solver when the unconstrained minimiser is feasible.
    initial_torque : numpy.ndarray or None
        Torque before the first sample [N m] (None: the holding torque of the first reference).
    model : CoupledModel
        The design model.
    r0, u0, y0 : numpy.ndarray
        Reference at the design point (``y0`` of the tracked outputs), design torque, sensor
        values at the design point.
    estimator : KalmanFilter
        The steady-state Kalman filter on ``sensors`` (:mod:`flexctrl.controllers.mpc.estimators`).
    info : dict
        Design data for reports.
    """

    name: str
    dt: float
    sensors: tuple[str, ...]
    n_joints: int
    horizon: int
    tracking: tuple[str, ...]
    Ad: np.ndarray = field(repr=False)
    Bd: np.ndarray = field(repr=False)
    Q: np.ndarray = field(repr=False)
    R: np.ndarray = field(repr=False)
    P: np.ndarray = field(repr=False)
    K: np.ndarray = field(repr=False)
    Nx: np.ndarray = field(repr=False)
    Nu: np.ndarray = field(repr=False)
    torque_limit: np.ndarray | None
    torque_rate_limit: np.ndarray | None
    soft_limits: dict
    hard_limits: dict
    soft_penalty: tuple = field(repr=False)
    solver: str
    fallback: str
    shortcut: bool
    initial_torque: np.ndarray | None = field(repr=False)
    model: CoupledModel = field(repr=False)
    r0: np.ndarray = field(repr=False)
    u0: np.ndarray = field(repr=False)
    y0: np.ndarray = field(repr=False)
    estimator: KalmanFilter = field(repr=False)
    info: dict = field(default_factory=dict, repr=False)
    _condensed: CondensedQP = field(repr=False, default=None)
    _condensed_soft: CondensedQP | None = field(repr=False, default=None)
    preview_steps: int = 0

    @property
    def gain(self) -> np.ndarray:
        """The LQR gain :attr:`K` (n_joints, n_x)."""
        return self.K

    # -- contract ---------------------------------------------------------------------------
    def workspace(self) -> MPCWorkspace:
        """Fresh solver scratch memory for one running state (``start`` calls it)."""
        soft = self._condensed_soft
        return MPCWorkspace(qp=self._condensed.workspace(), qp_soft=None if soft is None else soft.workspace())

    def start(self, y0, r0) -> MPCState:
        """Initial running state from the first measurement ``y0`` (ordered as ``sensors``).

        The a-priori estimate is the state that best explains ``y0`` (least squares); the
        previous torque (reference of the rate limit) is ``initial_torque`` if given, else the
        steady-state torque that holds the arm at ``r0``. The state carries a fresh workspace.
        """
        y0 = self._measurement(y0)
        r0 = self._reference(r0)
        if self.initial_torque is not None:
            u_prev = self.initial_torque.copy()
        else:
            u_prev = self.u0 + self.Nu @ (r0 - self.r0)
        return MPCState(x_hat=self.estimator.initial(y0), u_prev=u_prev, workspace=self.workspace())

    def step(self, state: MPCState, y, r) -> ControllerStep:
        """One sample: Kalman correction with ``y``, MPC solve for reference ``r``, prediction.

        ``r``: the reference now, shape (n_t,), or with preview a window of the references at
        samples k .. k + preview_steps, shape (m, n_t), 1 <= m <= preview_steps + 1 (a shorter
        window is held at its last row).
        """
        y = self._measurement(y)
        r, window = self._window(r)
        ws = state.workspace if state.workspace is not None else self.workspace()
        x_post = self.estimator.correct(state.x_hat, y)
        sol = self._solve(ws, x_post, r, state, window)
        if sol.plan is not None:
            plan, age = sol.plan, 0
            z, lx, la = sol.z, sol.lam_x, sol.lam_a
        else:  # keep the last good plan (for fallback="shifted"), one sample older
            plan, age = state.plan, state.plan_age + 1
            z, lx, la = state.z, state.lam_x, state.lam_a
        x_pri = self.estimator.predict(x_post, sol.u - self.u0)
        new = MPCState(x_hat=x_pri, u_prev=sol.u, plan=plan, plan_age=age, z=z, lam_x=lx, lam_a=la,
                       slack=sol.slack, workspace=ws)
        return ControllerStep(u=sol.u, state=new, status=sol.status, reason=sol.reason)

    def unconstrained_controller(self) -> LinearController:
        """This MPC's control law while no constraint is active, as an exact :class:`LinearController`.

        The law holds the current reference over the horizon (what the MPC does with ``preview=False``);
        with preview the MPC adds a feed-forward of the coming reference, which changes its torques
        along a move but not the feedback loop, so stability intervals and margins are the same.

        With no constraint active the QP's minimiser is V* = -K_full e_0 (module docstring), so a
        step is linear: the Kalman correction x_post = x_pri + L_kalman (y - y0 - C x_pri), the move
        u = u0 + u_s - K_1 (x_post - x_s) (K_1 the first rows of K_full; the ``control.dlqr``
        gain when P is the Riccati solution), the prediction x_pri+ = A x_post + B (u - u0). With
        the controller state x_c = x_pri, e = [y - y0; r - r0] and L = L_kalman:

            Cc = -K_1 (I - L C),   Dc = [-K_1 L, N_u + K_1 N_x],
            Ac = A (I - L C) + B Cc,   Bc = [A L, 0] + B Dc,   xc0 = [pinv(C), 0] (as ``start``).

        It makes the linear robustness tools (:func:`flexctrl.stability_interval`, sweeps,
        margins) apply to the MPC's small-signal behaviour; the torque, rate and output limits are
        not part of it (a saturated MPC is a different, nonlinear loop: simulate it).

        Returns
        -------
        LinearController
            Named ``"<name> (unconstrained)"``, same period, sensors and reference (joint angles).

        Raises
        ------
        ParameterError
            If the MPC tracks outputs other than the joint angles (the linear-controller form takes
            a joint-angle reference).
        """
        theta = tuple(f"theta{i + 1}" for i in range(self.n_joints))
        if tuple(self.tracking) != theta:
            raise ParameterError(f"unconstrained_controller needs an MPC tracking the joint angles {list(theta)}, "
                                 f"this one tracks {list(self.tracking)}; build it with the default tracking")
        kf, n_x, n = self.estimator, self.Ad.shape[0], self.n_joints
        K1 = self._condensed.Kfull[:n]
        L = kf.L_kalman
        ILC = np.eye(n_x) - L @ kf.C
        Cc = -K1 @ ILC
        Dc = np.hstack([-K1 @ L, self.Nu + K1 @ self.Nx])
        Ac = self.Ad @ ILC + self.Bd @ Cc
        Bc = np.hstack([self.Ad @ L, np.zeros((n_x, n))]) + self.Bd @ Dc
        xc0 = np.hstack([kf.pinv, np.zeros((n_x, n))])
        # under a limit (with_torque_limit) the filter predicts with the applied torque: Baw = B
        return LinearController(name=f"{self.name} (unconstrained)", dt=self.dt, sensors=self.sensors,
                                n_joints=n, Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc, y0=np.asarray(kf.y0),
                                r0=np.asarray(self.r0, float), u0=np.asarray(self.u0, float), xc0=xc0,
                                info=dict(K=K1.tolist(), L_kalman=L.tolist(),
                                          source="linear MPC, no constraint active"),
                                Baw=self.Bd.copy())

    def with_torque_limit(self, limit) -> "LinearMPC":
        """A copy that knows the actuator limit |tau_i| <= limit_i [N m] (scalar or per joint).

        The copy's QP bounds every planned torque by the tighter of ``limit`` and its own
        ``torque_limit`` (where its own is tighter it is kept), its fallback projects onto the same
        box, and its Kalman filter predicts with that projected torque, i.e. the torque applied.
        The copy shares this MPC's compiled QP solver (not its workspaces: each state has its own).
        """
        lim = tighter_limit(self.torque_limit, check_torque_limit(limit, self.n_joints, name="limit"))
        if self.torque_limit is not None and np.array_equal(lim, self.torque_limit):
            return self
        cond = copy.copy(self._condensed)
        cond.torque_limit = lim
        soft = None
        if self._condensed_soft is not None:
            soft = copy.copy(self._condensed_soft)
            soft.torque_limit = lim
        return dataclasses.replace(self, torque_limit=lim, _condensed=cond, _condensed_soft=soft)

    # -- the optimisation problem -----------------------------------------------------------
    def steady_state(self, r) -> tuple[np.ndarray, np.ndarray]:
        """(x_s, u_s) for reference ``r`` (deviation state [model units], torque deviation [N m])."""
        d = self._reference(r) - self.r0
        return self.Nx @ d, self.Nu @ d

    def solve(self, x, r, *, u_prev=None, warm_start: MPCState | None = None) -> MPCSolution:
        """Solve the MPC problem from state ``x`` for reference ``r``.

        Parameters
        ----------
        x : array_like, shape (n_x,)
            State estimate, deviation from ``model.x0`` (the ``model.ss`` state) [rad, m, rad/s, m/s].
        r : array_like, shape (n_t,) or (m, n_t)
            Reference of the tracked outputs (absolute) [rad or m], or with preview the window of
            references at samples k .. k + m - 1 (m <= preview_steps + 1; held at its last row).
        u_prev : array_like, shape (n_joints,), optional
            Torque applied at the previous sample [N m] (for the rate limit); default: the
            steady-state torque of ``r``.
        warm_start : MPCState, optional
            A running state whose last solution seeds the solver and whose workspace is used.
            Without one a fresh workspace is made (~0.8 ms for the benchmark's N = 50 QP): pass
            a state from :meth:`start` to solve repeatedly.

        Returns
        -------
        MPCSolution
        """
        x = np.asarray(x, float)
        if x.shape != (self.Ad.shape[0],) or not np.all(np.isfinite(x)):
            raise ParameterError(f"x must be {self.Ad.shape[0]} finite state deviations, got shape {x.shape}")
        r, window = self._window(r)
        if u_prev is None:
            u_prev = self.u0 + self.Nu @ (r - self.r0)
        u_prev = np.asarray(u_prev, float)
        if u_prev.shape != (self.n_joints,) or not np.all(np.isfinite(u_prev)):
            raise ParameterError(f"u_prev must be {self.n_joints} finite torques [N m], got {u_prev!r}")
        st = warm_start if warm_start is not None else MPCState(x_hat=x, u_prev=u_prev)
        st = dataclasses.replace(st, x_hat=x, u_prev=u_prev)
        ws = st.workspace if st.workspace is not None else self.workspace()
        return self._solve(ws, x, r, st, window)

    def _solve(self, ws: MPCWorkspace, x, r, state: MPCState, window=None) -> MPCSolution:
        d = r - self.r0
        xs, us = self.Nx @ d, self.Nu @ d
        e0 = x - xs
        stages = None
        if window is not None:  # stage targets of the previewed reference
            dW = window - self.r0
            XS = dW @ self.Nx.T
            stages = (XS, dW[:-1] @ self.Nu.T, (XS[:-1] - XS[1:]).ravel())
        u_prev = state.u_prev
        lo, hi = self._condensed.first_move_bounds(us, u_prev)
        if (lo > hi).any():
            i = int(np.argmax(lo - hi))
            reason = (f"infeasible: joint {i + 1} cannot reach the torque limit +/-{self.torque_limit[i]:.4g} N m "
                      f"from the previous torque {u_prev[i]:.4g} N m within the rate limit "
                      f"{self.torque_rate_limit[i]:.4g} N m/s")
            return self._fallback_move(e0, us, u_prev, state, Status.INFEASIBLE, reason)
        sol = self._run(self._condensed, ws.qp, e0, xs, us, u_prev, state, first=(lo, hi), stages=stages)
        if isinstance(sol, MPCSolution):
            return sol
        reasons = [sol]
        if self._condensed_soft is not None:
            sol2 = self._run(self._condensed_soft, ws.qp_soft, e0, xs, us, u_prev, state, stages=stages)
            if isinstance(sol2, MPCSolution):
                return dataclasses.replace(sol2, status=Status.SOFTENED,
                                           reason=f"{reasons[0]}; fallback: soft output limits")
            reasons.append(f"soft fallback: {sol2}")
        # last resort: a closed-form move inside the actuator limits
        return self._fallback_move(e0, us, u_prev, state, Status.SOLVER_FAILED, "; ".join(reasons))

    def _run(self, cond: CondensedQP, qp, e0, xs, us, u_prev, state: MPCState, first=None, stages=None):
        """Solve one condensed QP in workspace ``qp``: an MPCSolution, or (failure) the reason as a str."""
        cond.fill(qp, e0, xs, us, u_prev, first, stages)
        it, used, z = 0, self.solver, None
        if self.shortcut:
            z_unc, feasible = cond.unconstrained(qp, e0, None if stages is None else stages[2])
            if feasible:
                z, lam_x, lam_a, used = z_unc, np.zeros(cond.nz), np.zeros(cond.m), "unconstrained"
        if z is None:
            if cond is self._condensed and state.z is not None and state.z.size == cond.nz:
                qp.x0[:], qp.lam_x0[:], qp.lam_a0[:] = cond.shifted_guess(state.z, state.lam_x, state.lam_a)
            else:
                qp.x0[:] = 0.0
                qp.lam_x0[:] = 0.0
                qp.lam_a0[:] = 0.0
            ok, why, it = qp.solve()
            if not ok:
                return f"QP failed ({why})"
            z, lam_x, lam_a = qp.x.copy(), qp.lam_x.copy(), qp.lam_a.copy()
        plan = z[:cond.nv].reshape(cond.N, cond.n_u) + (self.u0 + (us if stages is None else stages[1]))
        u = plan[0].copy()
        if used != "unconstrained":  # (the shortcut's plan was checked against every bound exactly)
            lim = self.torque_limit
            # guard against solver tolerance: the torque box is physical, never exceed it
            if lim is not None:
                excess = float((np.abs(plan) - lim).max())
                if excess > 1e-6 * max(1.0, float(lim.max())):
                    return f"QP solution violates the torque limit by {excess:.3g} N m"
                np.minimum(np.maximum(plan, -lim, out=plan), lim, out=plan)  # (np.clip's wrapper costs 15 us)
                u = plan[0].copy()
            if self.torque_rate_limit is not None:
                u = self._project(u, u_prev)
        return MPCSolution(u=u, plan=plan, status=Status.OK, slack=cond.slack_ratio(z) if cond.ns else 0.0,
                           iterations=it, solver=used, z=z, lam_x=lam_x, lam_a=lam_a)

    def _project(self, u, u_prev):
        return project_onto_actuator_limits(u, u_prev, torque_limit=self.torque_limit,
                                            torque_rate_limit=self.torque_rate_limit, dt=self.dt)

    def _fallback_move(self, e0, us, u_prev, state, status: Status, reason: str) -> MPCSolution:
        if self.fallback == "shifted" and state.plan is not None and state.plan_age + 1 < state.plan.shape[0]:
            u = self._project(state.plan[state.plan_age + 1].copy(), u_prev)
            return MPCSolution(u=u, plan=None, status=status, reason=f"{reason}; fallback: previous plan shifted",
                               solver="shifted")
        u = self._project(self.u0 + us - self.K @ e0, u_prev)
        return MPCSolution(u=u, plan=None, status=status, reason=f"{reason}; fallback: LQR within the actuator limits",
                           solver="lqr")

    # -- input checks -------------------------------------------------------------------------
    def _measurement(self, y):
        return check_measurement(y, self.sensors)

    def _reference(self, r):
        return check_reference(r, self.tracking)

    def _window(self, r):
        """(reference now, window (N + 1, n_t) or None): None when the target does not move."""
        a = np.asarray(r, float)
        if a.ndim <= 1 or a.shape[0] == 1:
            return self._reference(a[0] if a.ndim == 2 else a), None
        nt, N = len(self.tracking), self.horizon
        if self.preview_steps == 0:
            raise ParameterError(f"this MPC was built with preview=False: pass the reference now ({nt} values), "
                                 f"not a window of shape {a.shape}, or build it with preview=True")
        if a.ndim != 2 or a.shape[1] != nt or a.shape[0] > N + 1 or not np.all(np.isfinite(a)):
            raise ParameterError(f"reference window must be finite with shape (m, {nt}), 1 <= m <= "
                                 f"{N + 1} (samples k .. k + {N} of {list(self.tracking)}), got shape {a.shape}")
        if (a == a[0]).all():
            return a[0].copy(), None
        W = np.empty((N + 1, nt))
        W[:a.shape[0]] = a
        W[a.shape[0]:] = a[-1]
        return W[0].copy(), W
