"""The builder of the linear MPC, :func:`linear_mpc`, and its grouped, validated options.

:func:`linear_mpc` keeps its keyword API; inside, the keywords are gathered into frozen option
records (:class:`OutputLimitOptions`, :class:`QPOptions`) validated once, and the build is split
along the data flow: weights and the LQR/terminal weight, steady-state maps, output limits and
penalties, Kalman filter, condensed QPs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError, SolverError
from ...models.discretize import zoh
from ...models.linearize import CoupledModel
from .. import riccati
from ..lqr import _check_model
from ..qp import check_solver
from ..steady_state import steady_state_maps
from .checks import (check_dt, check_flag, check_horizon, default_sensors, joint_torques, output_limits,
                     positive_vector, symmetric_weight, tracking_outputs)
from .condensed import CondensedQP
from .estimators import kalman_filter
from .linear import LinearMPC

__all__ = ["linear_mpc", "OutputLimitOptions", "QPOptions"]


@dataclass(frozen=True, kw_only=True)
class OutputLimitOptions:
    """Output limits of the linear MPC (see :func:`linear_mpc` for each field's meaning).

    Attributes
    ----------
    soft_limits, hard_limits : dict or None
        {output name: limit > 0} (names are checked against the model when the MPC is built).
    soft_penalty : tuple (rho1, rho2) or None
        Slack weights (None: the scaled defaults).
    slack : {"horizon", "stage"}
        One slack per soft output, or per output and stage.
    """

    soft_limits: dict | None = None
    hard_limits: dict | None = None
    soft_penalty: tuple | None = None
    slack: str = "horizon"

    def __post_init__(self):
        if self.slack not in ("horizon", "stage"):
            raise ParameterError(f"slack must be 'horizon' or 'stage', got {self.slack!r}")
        if self.soft_penalty is not None:
            try:
                _, _ = self.soft_penalty
            except (TypeError, ValueError):
                raise ParameterError(f"soft_penalty must be a pair (rho1, rho2), got {self.soft_penalty!r}") from None

    def penalties(self, ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(rho1, rho2), each (ns,); NaN where the scaled default applies (no soft_penalty given)."""
        if not ns or self.soft_penalty is None:
            return np.full(ns, np.nan), np.full(ns, np.nan)
        try:
            rho1, rho2 = (np.broadcast_to(np.asarray(v, float), (ns,)).copy() for v in self.soft_penalty)
        except ValueError:
            raise ParameterError(f"soft_penalty entries must be scalars or {ns} values (one per soft output), "
                                 f"got {self.soft_penalty!r}") from None
        if not (np.all(np.isfinite(rho1)) and np.all(rho1 > 0) and np.all(np.isfinite(rho2)) and np.all(rho2 > 0)):
            raise ParameterError(f"soft_penalty (rho1, rho2) must be finite and > 0 (rho2 keeps the QP strictly "
                                 f"convex), got {self.soft_penalty!r}")
        return rho1, rho2


@dataclass(frozen=True, kw_only=True)
class QPOptions:
    """How the linear MPC solves its QP (see :func:`linear_mpc`).

    Attributes
    ----------
    solver : str
        A key of :data:`flexctrl.controllers.qp.QP_SOLVERS` ("auto" is resolved to "daqp").
    solver_options : dict or None
        Extra CasADi plugin options.
    fallback : {"lqr", "shifted"}
        Torque used when the QP fails.
    shortcut : bool
        Skip the solver when the unconstrained minimiser is feasible.
    """

    solver: str = "auto"
    solver_options: dict | None = None
    fallback: str = "lqr"
    shortcut: bool = True

    def __post_init__(self):
        object.__setattr__(self, "solver", check_solver(self.solver))
        if self.solver_options is not None and not isinstance(self.solver_options, dict):
            raise ParameterError(f"solver_options must be a dict of CasADi options, got "
                                 f"{type(self.solver_options).__name__}")
        if self.fallback not in ("lqr", "shifted"):
            raise ParameterError(f"fallback must be 'lqr' or 'shifted', got {self.fallback!r}")
        object.__setattr__(self, "shortcut", bool(self.shortcut))


def linear_mpc(model: CoupledModel, *, dt: float, horizon: int, Q, R, P=None, torque_limit=None,
               torque_rate_limit=None, soft_limits=None, hard_limits=None, soft_penalty=None,
               slack: str = "horizon", sensors=None, observer=None, tracking="joints", solver: str = "auto",
               solver_options: dict | None = None, fallback: str = "lqr", shortcut: bool = True,
               initial_torque=None, preview: bool = True) -> LinearMPC:
    """Linear MPC on the ZOH-discretised coupled model (see :mod:`flexctrl.controllers.mpc.linear` for the problem).

    Parameters
    ----------
    model : CoupledModel
        Design model (deviation variables about its operating point).
    dt : float
        Sample period [s] (ZOH discretisation, :func:`flexctrl.models.discretize.zoh`).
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
        |u_i| <= torque_limit_i [N m] (hard, on the absolute torque); None: no limit in the
        problem (as in :func:`~flexctrl.controllers.mpc.nonlinear_design.nonlinear_mpc`).
        :func:`flexctrl.simulate` passes its actuator limit through ``with_torque_limit``.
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
        "auto" (= "daqp") or a key of :data:`~flexctrl.controllers.qp.QP_SOLVERS`.
    solver_options : dict, optional
        Extra CasADi options for the QP plugin (merged over :data:`~flexctrl.controllers.qp.QP_SOLVERS`).
    fallback : {"lqr", "shifted"}
        Torque used when the QP fails (module docstring of :mod:`flexctrl.controllers.mpc.linear`).
    shortcut : bool
        Skip the solver when the unconstrained minimiser is feasible (exact).
    initial_torque : array_like, optional
        Torque applied before the first sample [N m] (the rate limit's first reference); default:
        the steady-state torque of the first reference.
    preview : bool
        Use the reference over the horizon when it is given; ``preview_steps = horizon`` if True,
        0 if False. The small-signal loop (:meth:`LinearMPC.unconstrained_controller`) does not
        depend on it.

    Returns
    -------
    LinearMPC

    Raises
    ------
    ParameterError
        For a wrong model, dimension, weight, limit, solver name or option, and when the weights
        admit no stabilising LQR (the message names the modes, :func:`flexctrl.controllers.riccati.diagnose`).
    SolverError
        If the Riccati solvers fail on data that have a stabilising solution.
    """
    _check_model(model)
    dt, N = check_dt(dt), check_horizon(horizon)
    ss = model.ss
    n_x, n = ss.nstates, ss.ninputs
    limits = OutputLimitOptions(soft_limits=soft_limits, hard_limits=hard_limits, soft_penalty=soft_penalty,
                                slack=slack)
    qpo = QPOptions(solver=solver, solver_options=solver_options, fallback=fallback, shortcut=shortcut)
    preview = check_flag("preview", preview)
    Qm = symmetric_weight("Q", Q, n_x, ss)
    Rm = symmetric_weight("R", R, n, definite=True)
    sysd = zoh(ss, dt)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    K_lqr, Pm = _lqr_and_terminal_weight(Ad, Bd, Qm, Rm, P)
    tl = positive_vector("torque_limit", torque_limit, n, unit="N m")
    rl = positive_vector("torque_rate_limit", torque_rate_limit, n, unit="N m/s")
    it = joint_torques("initial_torque", initial_torque, n)
    track = tracking_outputs(tracking, n)
    maps = steady_state_maps(ss, track)
    r0 = np.asarray(model.y0, float)[[list(ss.output_labels).index(t) for t in track]]
    sensors = default_sensors(n) if sensors is None else tuple(sensors)
    if not sensors:
        raise ParameterError("sensors must name at least one model output, e.g. ('theta1',)")
    kf = kalman_filter(Ad, Bd, ss, sensors, model.y0, observer)
    u0 = np.asarray(model.u0, float)
    common = dict(A=Ad, B=Bd, Q=Qm, R=Rm, P=Pm, N=N, u_abs_offset=u0, torque_limit=tl,
                  rate=None if rl is None else rl * dt, slack=limits.slack, solver=qpo.solver,
                  solver_options=qpo.solver_options, preview=preview)
    qp, qp_soft = _condensed_qps(model, limits, common)
    info = dict(K=K_lqr.tolist(), P_is_dare=P is None, horizon=N, solver=qpo.solver, slack=limits.slack,
                closed_loop_poles=np.linalg.eigvals(Ad - Bd @ K_lqr).tolist(),
                observer_poles=kf.poles.tolist(), n_variables=qp.nz, n_constraints=qp.m, preview=preview)
    return LinearMPC(
        name="linear MPC", dt=dt, sensors=sensors, n_joints=n, horizon=N, tracking=track, Ad=Ad, Bd=Bd, Q=Qm, R=Rm,
        P=Pm, K=K_lqr, Nx=maps.Nx, Nu=maps.Nu, torque_limit=tl, torque_rate_limit=rl,
        soft_limits=dict(zip(qp.soft_names, qp.soft_lim.tolist())),
        hard_limits=dict(zip(qp.hard_names, qp.hard_lim.tolist())),
        soft_penalty=(qp.rho1, qp.rho2), solver=qpo.solver, fallback=qpo.fallback, shortcut=qpo.shortcut,
        initial_torque=it, model=model, r0=r0, u0=u0, y0=kf.y0, estimator=kf, info=info, _condensed=qp,
        _condensed_soft=qp_soft, preview_steps=N if preview else 0,
    )


def _lqr_and_terminal_weight(Ad, Bd, Qm, Rm, P):
    """(K_lqr, P): the LQR gain of (Ad, Bd, Q, R) and the terminal weight (the DARE solution by default)."""
    try:
        K_lqr, S, _ = riccati.dlqr(Ad, Bd, Qm, Rm)
    except ParameterError as exc:  # no stabilising gain for these weights: the user can fix it
        raise ParameterError(f"linear MPC: the LQR of (Ad, Bd, Q, R) (fallback law and default terminal weight) "
                             f"does not exist: {exc}") from None
    except SolverError as exc:
        raise SolverError(f"linear MPC: the LQR of (Ad, Bd, Q, R) could not be computed: {exc}") from None
    if P is None:
        Pm = np.asarray(S)
        return np.asarray(K_lqr), 0.5 * (Pm + Pm.T)
    return np.asarray(K_lqr), symmetric_weight("P", P, Ad.shape[0])


def _condensed_qps(model, limits: OutputLimitOptions, common: dict):
    """The QP with the hard output limits and, if there are any, its soft fallback (the same limits soft)."""
    ss = model.ss
    soft = output_limits("soft_limits", limits.soft_limits, ss, y0=model.y0)
    hard = output_limits("hard_limits", limits.hard_limits, ss, y0=model.y0)
    rho1, rho2 = limits.penalties(len(soft[0]))
    qp = CondensedQP(soft=soft, hard=hard, rho1=rho1, rho2=rho2, name="linear_mpc_qp", **common)
    if not hard[0]:
        return qp, None
    merged = (soft[0] + hard[0], np.vstack([soft[1], hard[1]]), np.concatenate([soft[2], hard[2]]),
              np.concatenate([soft[3], hard[3]]))
    nan = np.full(len(hard[0]), np.nan)
    qp_soft = CondensedQP(soft=merged, hard=output_limits("hard_limits", None, ss, y0=model.y0),
                          rho1=np.concatenate([qp.rho1, nan]), rho2=np.concatenate([qp.rho2, nan]),
                          name="linear_mpc_qp_soft", **common)
    return qp, qp_soft
