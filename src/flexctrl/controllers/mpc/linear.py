"""Linear model predictive control on the discretised coupled model (DESIGN §4), QPs solved by CasADi.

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
*is* the LQR move u0 + u_s - K e_0 of ``control.dlqr`` with the same Q, R.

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
fills vectors. The solver is a CasADi ``conic`` built once with a fixed sparsity and called
through a :class:`casadi.FunctionBuffer` (no per-call conversion; :mod:`flexctrl.controllers.qp`).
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
says so (it is never "ok") and the torque is the documented fallback:

1. with hard output limits: the same problem with those limits made soft (status
   "... fallback: soft output limits");
2. otherwise ``fallback="lqr"`` (default): the LQR move u0 + u_s - K e_0 projected onto the
   actuator limits (torque box intersected with the rate box; where the two contradict, the torque
   box wins, since that is the physical one); or ``fallback="shifted"``: the next move of the last
   successful plan (while one is left), projected the same way, else the LQR move.

State estimate
--------------
The controller reads only its named ``sensors``. A steady-state Kalman filter designed with
``control.dlqe`` (same noise model as :func:`flexctrl.controllers.lqr.lqg`) runs in current-estimator
form: x_hat[k|k] = x_hat[k|k-1] + M (y[k] - C x_hat[k|k-1]) (the MPC is solved from x_hat[k|k], so
the measurement of this sample is used), x_hat[k+1|k] = A x_hat[k|k] + B (u[k] - u0).

Default sensors are the hub angles and joint deflections, with a measurement noise of 1e-4 (the
filter trusts the model more than ``lqg``'s 1e-6). Both are robustness choices measured on the
two-link arm designed on 2 modes per link and run on 3: the truth's hub-on-spring modes (~610
and ~820 rad/s) lie above the Nyquist frequency at dt = 0.01 s and alias; feeding back the hub
rates, or trusting the sensors at 1e-6, makes that loop unstable (spectral radius 1.4), while
angles + joint deflections at 1e-4 keep it stable (0.98).

Thread safety: a controller holds one CasADi solver (and its scratch buffers); run one
simulation per controller at a time, or build one controller per thread.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import scipy.linalg

from ...errors import ParameterError, SolverError
from ...models.linearize import CoupledModel
from .. import riccati
from ..base import (ControllerStep, LinearController, check_measurement, check_reference, check_torque_limit,
                   project_onto_actuator_limits, sensor_rows, tighter_limit)
from ..lqr import _check_model, _weight_matrix
from ..qp import _DEFAULT_SOLVER, QP_SOLVERS, qp_solver

__all__ = ["LinearMPC", "MPCState", "MPCSolution", "linear_mpc", "QP_SOLVERS"]



# --------------------------------------------------------------------------------------------
# Validation helpers (shared with nmpc.py)
# --------------------------------------------------------------------------------------------


def _positive_vector(name: str, value, n: int, *, unit: str, allow_none: bool = True):
    """None, or a length-n vector of finite numbers > 0 from a scalar or a sequence."""
    if value is None:
        if allow_none:
            return None
        raise ParameterError(f"{name} is required: give a number [{unit}] or one per joint ({n})")
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number [{unit}] or {n} of them, got {value!r}") from None
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ParameterError(
            f"{name} must be a finite number > 0 [{unit}] or {n} of them (one per joint), got {value!r}"
        )
    return v


def _check_dt(dt) -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive sample period in seconds, got {dt!r}")
    return float(dt)


def _check_horizon(horizon) -> int:
    if isinstance(horizon, (bool, np.bool_)) or not isinstance(horizon, numbers.Integral) or horizon < 1:
        raise ParameterError(f"horizon must be an integer number of samples >= 1, got {horizon!r}")
    return int(horizon)


def _symmetric_weight(name, W, n, ss=None, *, definite=False):
    """Q/R/P through lqr's parser, symmetrised (dict weights C'WC are symmetric only to rounding)."""
    M = _weight_matrix(name, W, n, ss)
    M = 0.5 * (M + M.T)
    ev = np.linalg.eigvalsh(M)
    if definite and np.min(ev) <= 0:
        raise ParameterError(f"{name} must be positive definite, its smallest eigenvalue is {np.min(ev):.3g}")
    if np.min(ev) < -1e-10 * max(1.0, np.max(np.abs(ev))):
        raise ParameterError(f"{name} must be positive semidefinite, its smallest eigenvalue is {np.min(ev):.3g}")
    return M


def _output_limits(name: str, limits, ss, *, y0) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    """{output name: limit > 0} -> (names, C rows (n_l, n_x), limits (n_l,), y0 of those outputs)."""
    if limits is None:
        return (), np.zeros((0, ss.nstates)), np.zeros(0), np.zeros(0)
    if not isinstance(limits, dict) or not limits:
        raise ParameterError(
            f"{name} must be a dict {{output name: limit}}, e.g. {{'joint_deflection1': 0.05}}, got {limits!r}"
        )
    names = tuple(limits)
    rows = sensor_rows(ss, names)
    lim = []
    for k, v in limits.items():
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = float("nan")
        if not (math.isfinite(f) and f > 0):
            raise ParameterError(f"{name}[{k!r}] must be a finite limit > 0 (in the output's unit), got {v!r}")
        lim.append(f)
    C = np.asarray(ss.C)[rows]
    return names, C, np.array(lim), np.asarray(y0, float)[rows]


# --------------------------------------------------------------------------------------------
# Kalman filter (current-estimator form) on named sensors
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _KalmanFilter:
    """Steady-state Kalman filter x_post = x_pri + M (y - y0 - C x_pri), x_pri+ = A x_post + B du."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    M: np.ndarray
    L: np.ndarray
    y0: np.ndarray
    pinv: np.ndarray
    poles: np.ndarray

    def initial(self, y) -> np.ndarray:
        # a-priori estimate at k = 0: the state that best explains the first measurement
        return self.pinv @ (np.asarray(y, float) - self.y0)

    def correct(self, x_pri, y) -> np.ndarray:
        return x_pri + self.M @ (y - self.y0 - self.C @ x_pri)

    def predict(self, x_post, du) -> np.ndarray:
        return self.A @ x_post + self.B @ du


def _kalman_filter(Ad, Bd, ss, sensors, y0, options) -> _KalmanFilter:
    # measurement_noise 1e-4 (not lqg's 1e-6): a filter that trusts the model more keeps the modes
    # the design model lacks quiet (on the two-link arm with a 3-mode truth, 1e-6 goes unstable)
    opts = {"process_noise": 1e-2, "measurement_noise": 1e-4, "state_noise": 1e-10}
    if options is not None:
        if not isinstance(options, dict):
            raise ParameterError(
                "observer must be None or a dict with any of 'process_noise' [(N m)^2], "
                f"'measurement_noise' [sensor unit^2], 'state_noise', got {type(options).__name__}"
            )
        unknown = set(options) - set(opts)
        if unknown:
            raise ParameterError(f"observer options {sorted(unknown)} unknown; valid: {sorted(opts)}")
        opts.update(options)
    rows = sensor_rows(ss, sensors)
    n_x, n = Bd.shape
    Cs = np.asarray(ss.C)[rows]
    QN = np.atleast_1d(np.asarray(opts["process_noise"], float))
    QN = np.diag(np.broadcast_to(QN, (n,))) if QN.ndim == 1 else QN
    RN = np.atleast_1d(np.asarray(opts["measurement_noise"], float))
    RN = np.diag(np.broadcast_to(RN, (len(sensors),))) if RN.ndim == 1 else RN
    sn = float(opts["state_noise"])
    if QN.shape != (n, n) or RN.shape != (len(sensors),) * 2 or not (sn >= 0):
        raise ParameterError(
            f"observer noise: process_noise needs {n} values, measurement_noise {len(sensors)}, "
            f"state_noise a number >= 0; got {opts!r}"
        )
    G = np.hstack([Bd, np.eye(n_x)])
    QG = scipy.linalg.block_diag(QN, sn * np.eye(n_x))
    try:
        L, P, poles = riccati.dlqe(Ad, G, Cs, QG, RN)
    except Exception as exc:  # python-control raises several types for an undetectable pair
        raise ParameterError(
            f"the Kalman filter on sensors {list(sensors)} cannot be designed ({exc}); the sensors must "
            "make the design model detectable (add e.g. joint_deflection or tip_deflection sensors)"
        ) from exc
    P = np.asarray(P)
    M = P @ Cs.T @ np.linalg.inv(Cs @ P @ Cs.T + RN)
    return _KalmanFilter(A=Ad, B=Bd, C=Cs, M=M, L=np.asarray(L), y0=np.asarray(y0, float)[rows],
                         pinv=np.linalg.pinv(Cs), poles=np.asarray(poles))


# --------------------------------------------------------------------------------------------
# QP solver wrapper (CasADi conic behind a FunctionBuffer)
# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------
# Controller
# --------------------------------------------------------------------------------------------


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
    """

    x_hat: np.ndarray
    u_prev: np.ndarray
    plan: np.ndarray | None = None
    plan_age: int = 0
    z: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    lam_a: np.ndarray | None = field(default=None, repr=False)
    slack: float = 0.0


@dataclass(frozen=True)
class MPCSolution:
    """Result of one MPC problem (:meth:`LinearMPC.solve`).

    Attributes
    ----------
    u : numpy.ndarray, shape (n_joints,)
        Torque to apply now [N m] (the first move, or the fallback).
    plan : numpy.ndarray or None, shape (N, n_joints)
        Optimal torque sequence [N m] (None when the fallback was used).
    status : str
        "ok", or what failed and which fallback produced ``u``.
    slack : float
        Largest predicted soft-limit violation relative to its limit [-] (0 when all are met).
    iterations : int
        Solver iterations (0 for the exact unconstrained shortcut, -1 if the solver does not say).
    solver : str
        What produced the plan: the QP plugin, "unconstrained", or the fallback.
    z, lam_x, lam_a : numpy.ndarray or None
        Raw QP primal and dual solution (for warm starts).
    """

    u: np.ndarray
    plan: np.ndarray | None
    status: str
    slack: float = 0.0
    iterations: int = 0
    solver: str = ""
    z: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    lam_a: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """True when the MPC problem itself was solved."""
        return self.status == "ok"


class _Condensed:
    """Condensed QP data of one constraint configuration (built once, vectors filled per step)."""

    def __init__(self, *, A, B, Q, R, P, N, u_abs_offset, torque_limit, rate, soft, hard, slack,
                 rho1, rho2, solver, solver_options, name, preview=False):
        # rho1, rho2: per soft output; NaN entries take the scaled defaults (see linear_mpc)
        n_x, n_u = B.shape
        self.N, self.n_x, self.n_u = N, n_x, n_u
        # prediction matrices: E = [e_1..e_N] = Phi e_0 + Gamma V
        powers = [np.eye(n_x)]
        for _ in range(N):
            powers.append(A @ powers[-1])
        Phi = np.vstack(powers[1:])
        AB = [p @ B for p in powers[:N]]
        Gam = np.zeros((N * n_x, N * n_u))
        for k in range(N):
            for j in range(k + 1):
                Gam[k * n_x:(k + 1) * n_x, j * n_u:(j + 1) * n_u] = AB[k - j]
        Qbar_blocks = [Q] * (N - 1) + [P]
        QG = np.vstack([Qb @ Gam[k * n_x:(k + 1) * n_x] for k, Qb in enumerate(Qbar_blocks)])
        QP_ = np.vstack([Qb @ Phi[k * n_x:(k + 1) * n_x] for k, Qb in enumerate(Qbar_blocks)])
        Hv = 2.0 * (Gam.T @ QG + np.kron(np.eye(N), R))
        Hv = 0.5 * (Hv + Hv.T)
        Gv = 2.0 * Gam.T @ QP_
        self.preview = bool(preview)
        if self.preview:
            # a moving target: e_{k+1} = A e_k + B v_k + d_k, d_k = x_s,k - x_s,k+1, so
            # E = Phi e_0 + Gam V + Gd D with Gd block lower-triangular in powers of A
            Gd = np.zeros((N * n_x, N * n_x))
            for k in range(N):
                for j in range(k + 1):
                    Gd[k * n_x:(k + 1) * n_x, j * n_x:(j + 1) * n_x] = powers[k - j]
            QGd = np.vstack([Qb @ Gd[k * n_x:(k + 1) * n_x] for k, Qb in enumerate(Qbar_blocks)])
            self.Gvd = 2.0 * Gam.T @ QGd        # gradient per unit of D
            self.Gd = Gd
        # scale the objective to O(1): solver tolerances are absolute
        self.scale = 1.0 / float(np.max(np.diag(Hv)))
        nv = N * n_u
        self.nv = nv
        self.u_abs_offset = u_abs_offset            # u0 (absolute torque = u0 + u_s + v)
        self.torque_limit = torque_limit
        self.rate = rate                            # max change per sample [N m] or None
        # soft rows: outputs j at stages 1..N
        self.soft_names, Cs, self.soft_lim, self.soft_y0 = soft
        self.hard_names, Ch, self.hard_lim, self.hard_y0 = hard
        ns, nh = Cs.shape[0], Ch.shape[0]
        if ns:
            # default penalties from the problem's own scales (documented in linear_mpc)
            hbar = 0.5 * float(np.mean(np.diag(Hv)))
            gbar = np.array([np.max(np.abs(np.kron(np.eye(N), c[None, :]) @ Gam)) for c in Cs])
            gbar = np.where(gbar > 0, gbar, 1.0)
            ubar = float(np.max(torque_limit)) if torque_limit is not None else 1.0
            rho1 = np.where(np.isnan(rho1), 100.0 * N * hbar * ubar / gbar, rho1)
            rho2 = np.where(np.isnan(rho2), 1e4 * hbar / gbar**2, rho2)
        self.rho1, self.rho2 = np.asarray(rho1, float), np.asarray(rho2, float)
        if ns:
            n_sl = ns if slack == "horizon" else N * ns
            Es = np.kron(np.ones((N, 1)), np.eye(ns)) if slack == "horizon" else np.eye(N * ns)
        else:
            n_sl, Es = 0, np.zeros((0, 0))
        self.n_slack = n_sl
        self.ns, self.nh = ns, nh
        nz = nv + n_sl
        self.nz = nz
        H = np.zeros((nz, nz))
        H[:nv, :nv] = Hv
        if n_sl:
            r2 = np.tile(rho2, n_sl // ns)
            H[nv:, nv:] = np.diag(2.0 * r2)
            self.g_slack = np.tile(rho1, n_sl // ns)
        else:
            self.g_slack = np.zeros(0)
        rows = []
        # rate rows v_k - v_{k-1} (k = 1..N-1); the first move's rate limit is a bound
        if rate is not None and N > 1:
            D = np.zeros(((N - 1) * n_u, nz))
            for k in range(1, N):
                D[(k - 1) * n_u:k * n_u, k * n_u:(k + 1) * n_u] = np.eye(n_u)
                D[(k - 1) * n_u:k * n_u, (k - 1) * n_u:k * n_u] = -np.eye(n_u)
            rows.append(D)
        self.n_rate = (N - 1) * n_u if (rate is not None and N > 1) else 0
        Cbar_s = np.kron(np.eye(N), Cs)
        Cbar_h = np.kron(np.eye(N), Ch)
        if ns:
            Gs = Cbar_s @ Gam
            rows.append(np.hstack([Gs, Es]))     # y + s >= -lim
            rows.append(np.hstack([Gs, -Es]))    # y - s <= lim
            self.Psi_s = Cbar_s @ Phi
            self.Cs = Cs
            if self.preview:
                self.Psi_sd = Cbar_s @ self.Gd
        if nh:
            rows.append(np.hstack([Cbar_h @ Gam, np.zeros((N * nh, n_sl))]))
            self.Psi_h = Cbar_h @ Phi
            self.Ch = Ch
            if self.preview:
                self.Psi_hd = Cbar_h @ self.Gd
        Acon = np.vstack(rows) if rows else np.zeros((0, nz))
        self.Acon = Acon
        self.Gv = Gv
        self.Phi, self.Gam = Phi, Gam
        # exact unconstrained minimiser: V* = -Kfull e_0 (the scaling cancels)
        self.Kfull = np.linalg.solve(Hv, Gv)
        if self.preview:
            self.Kd = np.linalg.solve(Hv, self.Gvd)  # V* = -(Kfull e_0 + Kd D)
            del self.Gd
        self.H = H * self.scale                     # the QP's (scaled) Hessian, kept for benchmarks
        self.qp = qp_solver(name, solver, self.H, Acon, nv, options=solver_options)
        m = Acon.shape[0]
        self.m = m
        inf = np.inf
        # static parts of the vectors
        self.qp.g[nv:] = self.g_slack * self.scale
        self.qp.lbx[nv:] = 0.0
        self.qp.ubx[nv:] = inf
        if self.n_rate:
            self._rate_rows = np.tile(rate, N - 1)
            self.qp.lba[:self.n_rate] = -self._rate_rows
            self.qp.uba[:self.n_rate] = self._rate_rows
        o = self.n_rate
        if ns:
            self.qp.uba[o:o + N * ns] = inf
            self.qp.lba[o + N * ns:o + 2 * N * ns] = -inf
        self._o_soft = o
        self._o_hard = o + 2 * N * ns

    # -- per-step data ---------------------------------------------------------------------
    # (written with broadcasting into views of the solver's buffers: np.tile and temporaries cost
    # more than the arithmetic at these sizes)
    def first_move_bounds(self, us, u_prev):
        """Bounds of v_0: torque box intersected with the rate box around u_prev."""
        base = self.u_abs_offset + us
        if self.torque_limit is not None:
            lo, hi = -self.torque_limit - base, self.torque_limit - base
            if self.rate is not None:
                d = u_prev - base
                lo, hi = np.maximum(lo, d - self.rate), np.minimum(hi, d + self.rate)
            return lo, hi
        if self.rate is not None:
            d = u_prev - base
            return d - self.rate, d + self.rate
        return np.full(self.n_u, -np.inf), np.full(self.n_u, np.inf)

    def fill(self, e0, xs, us, u_prev, first=None, window=None):
        """Fill the QP vectors for initial error e0, steady state (xs, us), last torque u_prev.

        ``window``: None (the target is constant over the horizon) or (XS, US, D) of a previewed
        reference: stage targets XS (N + 1, n_x) and US (N, n_u), D = (x_s,k - x_s,k+1) stacked.
        """
        qp, N, nu, nv = self.qp, self.N, self.n_u, self.nv
        XS, US, D = (None, None, None) if window is None else window
        g = self.Gv @ e0
        if D is not None:
            g += self.Gvd @ D
        np.multiply(g, self.scale, out=qp.g[:nv])
        lbx, ubx = qp.lbx[:nv].reshape(N, nu), qp.ubx[:nv].reshape(N, nu)
        if self.torque_limit is None:
            lbx[:] = -np.inf
            ubx[:] = np.inf
        else:
            base = self.u_abs_offset + (us if US is None else US)
            lbx[:] = -self.torque_limit - base
            ubx[:] = self.torque_limit - base
        lbx[0], ubx[0] = self.first_move_bounds(us, u_prev) if first is None else first
        if self.n_rate:  # u_k - u_k-1 = v_k - v_k-1 + (u_s,k - u_s,k-1)
            dus = 0.0 if US is None else (US[1:] - US[:-1]).ravel()
            np.subtract(-self._rate_rows, dus, out=qp.lba[:self.n_rate])
            np.subtract(self._rate_rows, dus, out=qp.uba[:self.n_rate])
        if self.ns:
            o, ns = self._o_soft, self.ns
            off = (self.Psi_s @ e0).reshape(N, ns)
            if D is None:
                off = off + (self.Cs @ xs + self.soft_y0)
            else:
                off = off + (self.Psi_sd @ D).reshape(N, ns) + (XS[1:] @ self.Cs.T + self.soft_y0)
            np.subtract(-self.soft_lim, off, out=qp.lba[o:o + N * ns].reshape(N, ns))
            np.subtract(self.soft_lim, off, out=qp.uba[o + N * ns:o + 2 * N * ns].reshape(N, ns))
        if self.nh:
            o, nh = self._o_hard, self.nh
            off = (self.Psi_h @ e0).reshape(N, nh)
            if D is None:
                off = off + (self.Ch @ xs + self.hard_y0)
            else:
                off = off + (self.Psi_hd @ D).reshape(N, nh) + (XS[1:] @ self.Ch.T + self.hard_y0)
            np.subtract(-self.hard_lim, off, out=qp.lba[o:o + N * nh].reshape(N, nh))
            np.subtract(self.hard_lim, off, out=qp.uba[o:o + N * nh].reshape(N, nh))

    def unconstrained(self, e0, D=None):
        """The exact unconstrained minimiser z* = (-(Kfull e0 + Kd D), 0) and whether it is feasible."""
        qp, nv = self.qp, self.nv
        z = np.zeros(self.nz)
        v = z[:nv]
        np.negative(self.Kfull @ e0 if D is None else self.Kfull @ e0 + self.Kd @ D, out=v)
        # the slacks (zero) always satisfy their bounds; only v and the rows need checking
        if not ((v >= qp.lbx[:nv]).all() and (v <= qp.ubx[:nv]).all()):
            return z, False
        if self.m:
            Az = self.Acon[:, :nv] @ v
            if not ((Az >= qp.lba).all() and (Az <= qp.uba).all()):
                return z, False
        return z, True

    def slack_ratio(self, z) -> float:
        """Largest predicted soft violation relative to its limit."""
        if not self.ns:
            return 0.0
        s = z[self.nv:].reshape(-1, self.ns)
        return float(np.max(s / self.soft_lim[None, :]))

    def shifted_guess(self, z, lam_x, lam_a):
        """Previous solution shifted by one sample (last move repeated), for the solver's x0/lam0."""
        nu, nv = self.n_u, self.nv
        zz = z.copy()
        zz[:nv - nu] = z[nu:nv]
        lx = lam_x.copy()
        lx[:nv - nu] = lam_x[nu:nv]
        return zz, lx, lam_a


@dataclass(frozen=True, kw_only=True, eq=False)
class LinearMPC:
    """Linear MPC on the ZOH-discretised coupled model (module docstring): an immutable description.

    Build it with :func:`linear_mpc`. It follows the controller contract of
    :mod:`flexctrl.controllers.base`: ``start(y0, r0)`` returns an :class:`MPCState`,
    ``step(state, y, r)`` a :class:`~flexctrl.controllers.base.ControllerStep` whose ``status`` is
    "ok" or says what failed and which fallback produced the torque.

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
        LQR gain of (Ad, Bd, Q, R) (``control.dlqr``; the fallback law and the unconstrained MPC).
    Nx, Nu : numpy.ndarray, shapes (n_x, n_t), (n_joints, n_t)
        Steady-state maps (x_s, u_s) = (Nx, Nu) (r - r0), n_t = len(tracking).
    torque_limit, torque_rate_limit : numpy.ndarray or None
        |u_i| <= torque_limit_i [N m]; |u_i[k] - u_i[k-1]| <= torque_rate_limit_i dt [N m/s].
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
    model : CoupledModel
        The design model.
    r0, u0, y0 : numpy.ndarray
        Reference at the design point (``y0`` of the tracked outputs), design torque, sensor
        values at the design point.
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
    info: dict = field(default_factory=dict, repr=False)
    _kf: Any = field(repr=False, default=None)
    _qp: Any = field(repr=False, default=None)
    _qp_soft: Any = field(repr=False, default=None)
    preview_steps: int = 0

    # -- contract ---------------------------------------------------------------------------
    def start(self, y0, r0) -> MPCState:
        """Initial running state from the first measurement ``y0`` (ordered as ``sensors``).

        The a-priori estimate is the state that best explains ``y0`` (least squares); the
        previous torque (reference of the rate limit) is ``initial_torque`` if given, else the
        steady-state torque that holds the arm at ``r0``.
        """
        y0 = self._measurement(y0)
        r0 = self._reference(r0)
        if self.initial_torque is not None:
            u_prev = self.initial_torque.copy()
        else:
            u_prev = self.u0 + self.Nu @ (r0 - self.r0)
        return MPCState(x_hat=self._kf.initial(y0), u_prev=u_prev)

    def step(self, state: MPCState, y, r) -> ControllerStep:
        """One sample: Kalman correction with ``y``, MPC solve for reference ``r``, prediction.

        ``r``: the reference now, shape (n_t,), or with preview a window of the references at
        samples k .. k + preview_steps, shape (m, n_t), 1 <= m <= preview_steps + 1 (a shorter
        window is held at its last row).
        """
        y = self._measurement(y)
        r, window = self._window(r)
        x_post = self._kf.correct(state.x_hat, y)
        sol = self._solve(x_post, r, state, window)
        if sol.plan is not None:
            plan, age = sol.plan, 0
            z, lx, la = sol.z, sol.lam_x, sol.lam_a
        else:  # keep the last good plan (for fallback="shifted"), one sample older
            plan, age = state.plan, state.plan_age + 1
            z, lx, la = state.z, state.lam_x, state.lam_a
        x_pri = self._kf.predict(x_post, sol.u - self.u0)
        new = MPCState(x_hat=x_pri, u_prev=sol.u, plan=plan, plan_age=age, z=z, lam_x=lx, lam_a=la,
                       slack=sol.slack)
        return ControllerStep(u=sol.u, state=new, status=sol.status)

    def unconstrained_controller(self) -> LinearController:
        """This MPC's control law while no constraint is active, as an exact :class:`LinearController`.

        The law holds the current reference over the horizon (what the MPC does with ``preview=False``);
        with preview the MPC adds a feed-forward of the coming reference, which changes its torques
        along a move but not the feedback loop, so stability intervals and margins are the same.

        With no constraint active the QP's minimiser is V* = -K_full e_0 (module docstring), so a
        step is linear: the Kalman correction x_post = x_pri + M (y - y0 - C x_pri), the move
        u = u0 + u_s - K_1 (x_post - x_s) (K_1 the first rows of K_full; the ``control.dlqr``
        gain when P is the Riccati solution), the prediction x_pri+ = A x_post + B (u - u0). With
        the controller state x_c = x_pri and e = [y - y0; r - r0]:

            Cc = -K_1 (I - M C),   Dc = [-K_1 M, N_u + K_1 N_x],
            Ac = A (I - M C) + B Cc,   Bc = [A M, 0] + B Dc.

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
        kf, n_x = self._kf, self.Ad.shape[0]
        K1 = self._qp.Kfull[:self.n_joints]
        IMC = np.eye(n_x) - kf.M @ kf.C
        Cc = -K1 @ IMC
        Dc = np.hstack([-K1 @ kf.M, self.Nu + K1 @ self.Nx])
        Ac = self.Ad @ IMC + self.Bd @ Cc
        Bc = np.hstack([self.Ad @ kf.M, np.zeros((n_x, self.n_joints))]) + self.Bd @ Dc
        pinv = kf.pinv

        def xc0(yd, rd):  # as start(): the state that best explains the first measurement
            return pinv @ np.asarray(yd, float)

        # under a limit (with_torque_limit) the filter predicts with the applied torque: Baw = B
        return LinearController(name=f"{self.name} (unconstrained)", dt=self.dt, sensors=self.sensors,
                                n_joints=self.n_joints, Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc, y0=np.asarray(kf.y0),
                                r0=np.asarray(self.r0, float), u0=np.asarray(self.u0, float), xc0=xc0,
                                info=dict(K=K1.tolist(), M=kf.M.tolist(), source="linear MPC, no constraint active"),
                                Baw=self.Bd.copy())

    def with_torque_limit(self, limit) -> "LinearMPC":
        """A copy that knows the actuator limit |tau_i| <= limit_i [N m] (scalar or per joint).

        The copy's QP bounds every planned torque by the tighter of ``limit`` and its own
        ``torque_limit`` (where its own is tighter it is kept), its fallback projects onto the same
        box, and its Kalman filter predicts with that projected torque, i.e. the torque applied.
        The copy shares this MPC's QP solver (and its buffers): run one of them at a time.
        """
        lim = tighter_limit(self.torque_limit, check_torque_limit(limit, self.n_joints, name="limit"))
        if self.torque_limit is not None and np.array_equal(lim, self.torque_limit):
            return self
        qp = copy.copy(self._qp)
        qp.torque_limit = lim
        qp_soft = None
        if self._qp_soft is not None:
            qp_soft = copy.copy(self._qp_soft)
            qp_soft.torque_limit = lim
        return dataclasses.replace(self, torque_limit=lim, _qp=qp, _qp_soft=qp_soft)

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
            A running state whose last solution seeds the solver.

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
        st = MPCState(x_hat=x, u_prev=u_prev, plan=st.plan, plan_age=st.plan_age, z=st.z, lam_x=st.lam_x,
                      lam_a=st.lam_a)
        return self._solve(x, r, st, window)

    def _solve(self, x, r, state: MPCState, window=None) -> MPCSolution:
        d = r - self.r0
        xs, us = self.Nx @ d, self.Nu @ d
        e0 = x - xs
        stages = None
        if window is not None:  # stage targets of the previewed reference
            dW = window - self.r0
            XS = dW @ self.Nx.T
            stages = (XS, dW[:-1] @ self.Nu.T, (XS[:-1] - XS[1:]).ravel())
        u_prev = state.u_prev
        reasons = []
        cond = self._qp
        lo, hi = cond.first_move_bounds(us, u_prev)
        if (lo > hi).any():
            i = int(np.argmax(lo - hi))
            reasons.append(
                f"infeasible: joint {i + 1} cannot reach the torque limit +/-{self.torque_limit[i]:.4g} N m "
                f"from the previous torque {u_prev[i]:.4g} N m within the rate limit "
                f"{self.torque_rate_limit[i]:.4g} N m/s"
            )
        else:
            sol = self._run(cond, e0, xs, us, u_prev, state, first=(lo, hi), stages=stages)
            if sol is not None and not isinstance(sol, str):
                return sol
            reasons.append(sol)
            if self._qp_soft is not None:
                sol2 = self._run(self._qp_soft, e0, xs, us, u_prev, state, stages=stages)
                if sol2 is not None and not isinstance(sol2, str):
                    return MPCSolution(u=sol2.u, plan=sol2.plan, status=f"{reasons[0]}; fallback: soft output limits",
                                       slack=sol2.slack, iterations=sol2.iterations, solver=sol2.solver)
                reasons.append(f"soft fallback: {sol2}")
        # last resort: a closed-form move inside the actuator limits
        return self._fallback_move(e0, us, u_prev, state, "; ".join(reasons))

    def _run(self, cond: _Condensed, e0, xs, us, u_prev, state: MPCState, first=None, stages=None):
        """Solve one condensed QP: an MPCSolution, or a string saying why not."""
        cond.fill(e0, xs, us, u_prev, first, stages)
        qp = cond.qp
        it = 0
        used = self.solver
        z = None
        if self.shortcut:
            z_unc, feasible = cond.unconstrained(e0, None if stages is None else stages[2])
            if feasible:
                z, lam_x, lam_a, used = z_unc, np.zeros(cond.nz), np.zeros(cond.m), "unconstrained"
        if z is None:
            if cond is self._qp and state.z is not None and state.z.size == cond.nz:
                zz, lx, la = cond.shifted_guess(state.z, state.lam_x, state.lam_a)
                qp.x0[:], qp.lam_x0[:], qp.lam_a0[:] = zz, lx, la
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
        return MPCSolution(u=u, plan=plan, status="ok", slack=cond.slack_ratio(z) if cond.ns else 0.0,
                           iterations=it, solver=used, z=z, lam_x=lam_x, lam_a=lam_a)

    def _project(self, u, u_prev):
        return project_onto_actuator_limits(u, u_prev, torque_limit=self.torque_limit,
                                            torque_rate_limit=self.torque_rate_limit, dt=self.dt)

    def _fallback_move(self, e0, us, u_prev, state, reason) -> MPCSolution:
        if self.fallback == "shifted" and state.plan is not None and state.plan_age + 1 < state.plan.shape[0]:
            u = self._project(state.plan[state.plan_age + 1].copy(), u_prev)
            return MPCSolution(u=u, plan=None, status=f"{reason}; fallback: previous plan shifted", solver="shifted")
        u = self._project(self.u0 + us - self.K @ e0, u_prev)
        return MPCSolution(u=u, plan=None, status=f"{reason}; fallback: LQR within the actuator limits",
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

def _default_sensors(n: int) -> tuple[str, ...]:
    """Hub encoders and joint strain gauges. No hub tachometers on purpose: feeding the hub rate back
    at dt = 0.01 s destabilises the hub-on-spring modes a 2-mode design model does not contain
    (they sit above the Nyquist frequency); the angles and joint deflections do not."""
    return tuple(f"theta{i + 1}" for i in range(n)) + tuple(f"joint_deflection{i + 1}" for i in range(n))


def _tracking_outputs(tracking, n: int) -> tuple[str, ...]:
    if isinstance(tracking, str):
        if tracking == "joints":
            return tuple(f"theta{i + 1}" for i in range(n))
        if tracking == "end_effector":
            if n != 2:
                raise ParameterError(
                    f"tracking='end_effector' sets (ee_x, ee_y) with the torques of a two-link arm; this arm has "
                    f"{n} joints: pass tracking=<{n} output names> instead"
                )
            return ("ee_x", "ee_y")
        raise ParameterError(f"tracking must be 'joints', 'end_effector' or {n} output names, got {tracking!r}")
    names = tuple(tracking)
    if len(names) != n:
        raise ParameterError(f"tracking needs one output per joint ({n}), got {names!r}")
    return names


def linear_mpc(model: CoupledModel, *, dt: float, horizon: int, Q, R, P=None, torque_limit=None,
               torque_rate_limit=None, soft_limits=None, hard_limits=None, soft_penalty=None,
               slack: str = "horizon", sensors=None, observer=None, tracking="joints", solver: str = "auto",
               solver_options: dict | None = None, fallback: str = "lqr", shortcut: bool = True,
               initial_torque=None, preview: bool = True) -> LinearMPC:
    """Linear MPC on the ZOH-discretised coupled model (see the module docstring for the problem).

    Parameters
    ----------
    model : CoupledModel
        Design model (deviation variables about its operating point).
    dt : float
        Sample period [s] (ZOH discretisation, ``control.c2d``).
    horizon : int
        Prediction horizon N [samples] (N dt seconds).
    Q : array_like or dict
        State weight (as :func:`~flexctrl.controllers.lqr.lqr_design`: (n_x, n_x) matrix, n_x
        diagonal, scalar, or {output name: weight} meaning sum w C_y' C_y).
    R : array_like
        Torque weight [1/(N m)^2]: scalar, n_joints diagonal, or matrix; positive definite.
    P : array_like, optional
        Terminal weight (n_x, n_x); default: the DARE solution of (Ad, Bd, Q, R), which makes the
        unconstrained MPC equal to the LQR.
    torque_limit : float or array_like, optional
        |u_i| <= torque_limit_i [N m] (hard, on the absolute torque).
    torque_rate_limit : float or array_like, optional
        |u_i[k] - u_i[k-1]| <= torque_rate_limit_i * dt [N m/s] (hard), including the first move
        relative to the previous torque.
    soft_limits : dict, optional
        {output name: limit} on absolute outputs, e.g. ``{"joint_deflection1": 0.05}`` [rad] or
        ``{"base_curvature2": 0.5}`` [1/m], enforced softly at stages 1..N.
    hard_limits : dict, optional
        Same, enforced as hard constraints (if they make the QP infeasible, the step falls back
        to the soft version and says so in its status).
    soft_penalty : tuple (rho1, rho2), optional
        L1 and quadratic slack weights (scalars or one per soft output) in the QP's cost units
        per output unit (rho1) and per output unit squared (rho2); both > 0. Default:
        rho1_j = 100 N hbar ubar / gbar_j and rho2_j = 1e4 hbar / gbar_j^2, with hbar the mean
        diagonal of the condensed Hessian (cost per N m^2 of one torque sample), gbar_j the largest
        sensitivity of output j to one torque sample and ubar the torque limit (1 N m without).
        rho1 must exceed the multipliers of the hard problem for the penalty to be exact; the
        default leaves a wide margin for the arms in the tests (checked there).
    slack : {"horizon", "stage"}
        One slack per soft output (on the largest violation over the horizon; smallest QP) or one
        per output and stage.
    sensors : sequence of str, optional
        Outputs the controller reads; default: ``theta{i}`` and ``joint_deflection{i}`` of every
        joint (encoders and joint strain gauges; no hub-rate sensors, see the module notes).
    observer : dict, optional
        Kalman filter noise model: ``process_noise`` [(N m)^2] (default 1e-2),
        ``measurement_noise`` [sensor unit^2] (default 1e-4), ``state_noise`` (1e-10), as in
        :func:`~flexctrl.controllers.lqr.lqg`. The default trusts the model more than ``lqg``'s
        (1e-6): with 1e-6, or with hub-rate sensors, the loop designed on 2 modes per link goes
        unstable on the 3-mode two-link arm at dt = 0.01 s (the missing hub-on-spring modes near
        610 and 820 rad/s alias below the Nyquist frequency).
    tracking : "joints", "end_effector" or sequence of str
        What the reference sets: joint angles (default), the end effector (ee_x, ee_y) [m]
        (two-link arms; through the linearised kinematics at the design point), or n_joints
        named outputs.
    solver : str
        "auto" (= "daqp") or a key of :data:`QP_SOLVERS`.
    solver_options : dict, optional
        Extra CasADi options for the QP plugin (merged over :data:`QP_SOLVERS`).
    fallback : {"lqr", "shifted"}
        Torque used when the QP fails (module docstring).
    shortcut : bool
        Skip the solver when the unconstrained minimiser is feasible (exact; module docstring).
    initial_torque : array_like, optional
        Torque applied before the first sample [N m] (the rate limit's first reference); default:
        the steady-state torque of the first reference.
    preview : bool
        Use the reference over the horizon when it is given (module docstring);
        ``preview_steps = horizon`` if True, 0 if False. The small-signal loop
        (:meth:`LinearMPC.unconstrained_controller`) does not depend on it.

    Returns
    -------
    LinearMPC

    Raises
    ------
    ParameterError
        For a wrong model, dimension, weight, limit, solver name or option.
    SolverError
        If the Riccati equation for P has no stabilising solution.
    """
    _check_model(model)
    dt = _check_dt(dt)
    N = _check_horizon(horizon)
    ss = model.ss
    n_x, n = ss.nstates, ss.ninputs
    Qm = _symmetric_weight("Q", Q, n_x, ss)
    Rm = _symmetric_weight("R", R, n, definite=True)
    sysd = control.c2d(ss, dt, method="zoh")
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    try:
        K, S, _ = riccati.dlqr(Ad, Bd, Qm, Rm)
    except Exception as exc:
        raise SolverError(
            f"the discrete Riccati equation of (Ad, Bd, Q, R) has no stabilising solution ({exc}); Q must "
            "make every unstable or marginal mode observable (weight the joint angles)"
        ) from exc
    K = np.asarray(K)
    if P is None:
        Pm = np.asarray(S)
        Pm = 0.5 * (Pm + Pm.T)
    else:
        Pm = _symmetric_weight("P", P, n_x)
    tl = _positive_vector("torque_limit", torque_limit, n, unit="N m")
    rl = _positive_vector("torque_rate_limit", torque_rate_limit, n, unit="N m/s")
    if slack not in ("horizon", "stage"):
        raise ParameterError(f"slack must be 'horizon' or 'stage', got {slack!r}")
    if fallback not in ("lqr", "shifted"):
        raise ParameterError(f"fallback must be 'lqr' or 'shifted', got {fallback!r}")
    if solver == "auto":
        solver = _DEFAULT_SOLVER
    if solver not in QP_SOLVERS:
        raise ParameterError(f"solver must be 'auto' or one of {sorted(QP_SOLVERS)}, got {solver!r}")
    if solver_options is not None and not isinstance(solver_options, dict):
        raise ParameterError(f"solver_options must be a dict of CasADi options, got {type(solver_options).__name__}")
    u0 = np.asarray(model.u0, float)
    it = None
    if initial_torque is not None:
        it = np.asarray(initial_torque, float)
        if it.ndim == 0:
            it = np.full(n, float(it))
        if it.shape != (n,) or not np.all(np.isfinite(it)):
            raise ParameterError(f"initial_torque must be {n} finite torques [N m], got {initial_torque!r}")

    # tracking: steady state of the reference (as lqr.py for joint angles)
    track = _tracking_outputs(tracking, n)
    rows_t = sensor_rows(ss, track)
    A, B = np.asarray(ss.A), np.asarray(ss.B)
    Ct = np.asarray(ss.C)[rows_t]
    Mss = np.block([[A, B], [Ct, np.zeros((len(track), n))]])
    rhs = np.vstack([np.zeros((n_x, len(track))), np.eye(len(track))])
    Nsol = np.linalg.lstsq(Mss, rhs, rcond=None)[0]
    if not np.allclose(Mss @ Nsol, rhs, atol=1e-8 * max(1.0, np.abs(Mss).max())):
        raise ParameterError(f"tracking: the outputs {list(track)} cannot be held at an arbitrary steady state by "
                             "the torques (the steady-state equations are singular, e.g. the end effector of a "
                             "stretched arm); choose another design configuration or other tracked outputs")
    Nx, Nu = Nsol[:n_x], Nsol[n_x:]
    r0 = np.asarray(model.y0, float)[rows_t]

    soft = _output_limits("soft_limits", soft_limits, ss, y0=model.y0)
    hard = _output_limits("hard_limits", hard_limits, ss, y0=model.y0)
    ns = len(soft[0])
    if ns and soft_penalty is not None:
        try:
            rho1, rho2 = soft_penalty
        except (TypeError, ValueError):
            raise ParameterError(f"soft_penalty must be a pair (rho1, rho2), got {soft_penalty!r}") from None
        try:
            rho1 = np.broadcast_to(np.asarray(rho1, float), (ns,)).copy()
            rho2 = np.broadcast_to(np.asarray(rho2, float), (ns,)).copy()
        except ValueError:
            raise ParameterError(f"soft_penalty entries must be scalars or {ns} values (one per soft output), "
                                 f"got {soft_penalty!r}") from None
        if not (np.all(np.isfinite(rho1)) and np.all(rho1 > 0) and np.all(np.isfinite(rho2)) and np.all(rho2 > 0)):
            raise ParameterError(f"soft_penalty (rho1, rho2) must be finite and > 0 (rho2 keeps the QP strictly "
                                 f"convex), got {soft_penalty!r}")
    else:
        rho1 = np.full(ns, np.nan)
        rho2 = np.full(ns, np.nan)
    if sensors is None:
        sensors = _default_sensors(n)
    sensors = tuple(sensors)
    if not sensors:
        raise ParameterError("sensors must name at least one model output, e.g. ('theta1',)")
    kf = _kalman_filter(Ad, Bd, ss, sensors, model.y0, observer)

    if not isinstance(preview, (bool, np.bool_)):
        raise ParameterError(f"preview must be True or False, got {preview!r}")
    common = dict(A=Ad, B=Bd, Q=Qm, R=Rm, P=Pm, N=N, u_abs_offset=u0, torque_limit=tl,
                  rate=None if rl is None else rl * dt, soft=soft, slack=slack, rho1=rho1, rho2=rho2,
                  solver=solver, solver_options=solver_options, preview=bool(preview))
    qp = _Condensed(hard=hard, name="linear_mpc_qp", **common)
    qp_soft = None
    if hard[0]:
        # the documented fallback for infeasible hard output limits: the same limits, soft
        names = soft[0] + hard[0]
        merged = (names, np.vstack([soft[1], hard[1]]), np.concatenate([soft[2], hard[2]]),
                  np.concatenate([soft[3], hard[3]]))
        r1 = np.concatenate([qp.rho1, np.full(len(hard[0]), np.nan)])
        r2 = np.concatenate([qp.rho2, np.full(len(hard[0]), np.nan)])
        common2 = dict(common, soft=merged, rho1=r1, rho2=r2)
        qp_soft = _Condensed(hard=_output_limits("hard_limits", None, ss, y0=model.y0), name="linear_mpc_qp_soft",
                             **common2)
    info = dict(K=K.tolist(), P_is_dare=P is None, horizon=N, solver=solver, slack=slack,
                closed_loop_poles=np.linalg.eigvals(Ad - Bd @ K).tolist(),
                observer_poles=kf.poles.tolist(), n_variables=qp.nz, n_constraints=qp.m, preview=bool(preview))
    return LinearMPC(
        name="linear MPC", dt=dt, sensors=sensors, n_joints=n, horizon=N, tracking=track, Ad=Ad, Bd=Bd, Q=Qm, R=Rm,
        P=Pm, K=K, Nx=Nx, Nu=Nu, torque_limit=tl, torque_rate_limit=rl,
        soft_limits=dict(zip(soft[0], soft[2].tolist())), hard_limits=dict(zip(hard[0], hard[2].tolist())),
        soft_penalty=(qp.rho1, qp.rho2), solver=solver, fallback=fallback, shortcut=bool(shortcut), initial_torque=it,
        model=model, r0=r0, u0=u0, y0=kf.y0, info=info, _kf=kf, _qp=qp, _qp_soft=qp_soft,
        preview_steps=N if preview else 0,
    )
