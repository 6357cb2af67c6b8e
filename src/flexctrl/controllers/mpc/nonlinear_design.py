"""The builder of the nonlinear MPC, :func:`nonlinear_mpc` (the problem: :mod:`~flexctrl.controllers.mpc.nonlinear`).

The build follows the data flow: the linearisation at the design configuration (dict weights, the
terminal weight P and the fallback LQR), the estimator, then the solver prototypes (RTI's QP or
IPOPT's NLP) that ``start()`` copies into each running state.
"""

from __future__ import annotations

import control
import numpy as np

from ...errors import ParameterError, SolverError
from ...models.arm import ArmDynamics, resolve_compile
from ...models.linearize import static_equilibrium
from .. import riccati
from ..qp import QPSolver, check_solver
from .checks import check_count, check_dt, check_horizon, positive_vector, symmetric_weight
from .estimators import FullState, StateEstimator, extended_kalman_filter
from .integration import _RK4, _stage_function, check_substeps
from .ipopt import build_ipopt
from .nonlinear import NonlinearMPC
from .rti import rate_rows

__all__ = ["nonlinear_mpc"]


def nonlinear_mpc(dynamics: ArmDynamics, *, dt: float, horizon: int, Q, R, torque_limit=None, P=None,
                  torque_rate_limit=None, configuration=None, substeps: int = 2, real_time_iteration: bool = True,
                  sqp_iterations: int = 1, sensors=None, estimator: StateEstimator | None = None,
                  full_state: bool = False, solver: str = "auto", ipopt_options: dict | None = None,
                  compile="auto") -> NonlinearMPC:
    """Nonlinear MPC of the flexible arm by multiple shooting (:mod:`flexctrl.controllers.mpc.nonlinear`).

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
    torque_limit : float or array_like, optional
        |u_i| <= torque_limit_i [N m] (hard); None (default): no limit in the problem, as in
        :func:`~flexctrl.controllers.mpc.linear_design.linear_mpc` (:func:`flexctrl.simulate`
        passes its actuator limit through ``with_torque_limit``).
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
        Outputs read by the default estimator (an
        :func:`~flexctrl.controllers.mpc.estimators.extended_kalman_filter` on ``dynamics``);
        default ``theta{i}`` and ``joint_deflection{i}``.
    estimator : StateEstimator, optional
        Another estimator (its ``sensors`` are the controller's).
    full_state : bool
        Read the plant state directly (benchmarks with a custom loop).
    solver : str
        QP solver of the RTI ("auto" = "daqp"; any key of :data:`flexctrl.controllers.qp.QP_SOLVERS`).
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
        For wrong arguments, and when the weights admit no stabilising LQR at ``configuration``
        (the message names the modes).
    SolverError
        If the Riccati solvers fail on data that have a solution, or compilation fails.
    """
    if not isinstance(dynamics, ArmDynamics):
        raise ParameterError(f"dynamics must be an ArmDynamics (flexctrl.models.arm.arm_dynamics), got "
                             f"{type(dynamics).__name__}")
    dt, N, substeps = check_dt(dt), check_horizon(horizon), check_substeps(substeps)
    sqp_iterations = check_count("sqp_iterations", sqp_iterations, "Gauss-Newton steps per sample")
    n, nx = dynamics.n_links, dynamics.n_x
    cfg = np.zeros(n) if configuration is None else np.asarray(configuration, float).ravel()
    if cfg.shape != (n,) or not np.all(np.isfinite(cfg)):
        raise ParameterError(f"configuration must be {n} finite joint angles [rad], got {configuration!r}")
    tl = positive_vector("torque_limit", torque_limit, n, unit="N m")
    rl = positive_vector("torque_rate_limit", torque_rate_limit, n, unit="N m/s")
    solver = check_solver(solver)
    compiled = resolve_compile(compile)
    stage = _stage_function(dynamics.n_modes, compiled)
    rk4_1 = _RK4(stage, dynamics.parameters, 1, nx, n, dt, substeps)
    Qm, Rm, K_lqr, Pm = _design_point(dynamics, rk4_1, cfg, Q, R, P)
    est = _estimator(dynamics, dt, substeps, compiled, sensors=sensors, estimator=estimator, full_state=full_state)
    rk4 = _RK4(stage, dynamics.parameters, N, nx, n, dt, substeps)
    qp = nlp = None
    if real_time_iteration:
        qp = QPSolver("nmpc_rti_qp", solver, np.eye(N * n), rate_rows(N, n, rl is not None),
                      h_pattern=np.ones((N * n, N * n), bool))
    else:
        nlp = build_ipopt(dynamics, N=N, dt=dt, substeps=substeps, Q=Qm, R=Rm, P=Pm, torque_limit=tl, rate=rl,
                          options=ipopt_options)
    mode = "RTI" if real_time_iteration else "IPOPT"
    info = dict(mode=mode, horizon=N, substeps=substeps, solver=solver if real_time_iteration else "ipopt",
                compiled=compiled, K=K_lqr.tolist(), configuration=cfg.tolist())
    return NonlinearMPC(
        name=f"nonlinear MPC ({mode})", dt=dt, sensors=tuple(est.sensors), n_joints=n, horizon=N, substeps=substeps,
        Q=Qm, R=Rm, P=Pm, torque_limit=tl, torque_rate_limit=rl, real_time_iteration=bool(real_time_iteration),
        sqp_iterations=sqp_iterations, full_state=bool(full_state), K=K_lqr,
        configuration=tuple(cfg.tolist()), dynamics=dynamics, estimator=est, info=info, _rk4=rk4, _rk4_1=rk4_1,
        _qp=qp, _nlp=nlp,
    )


def _design_point(dynamics, rk4_1, cfg, Q, R, P):
    """(Q, R, K_lqr, P) from the RK4 linearisation at the static equilibrium at ``cfg``."""
    nx, n = dynamics.n_x, dynamics.n_links
    delta0, u0 = static_equilibrium(dynamics, cfg)
    x0 = np.concatenate([cfg, delta0, np.zeros(dynamics.n_q)])
    _, Ad, Bd = rk4_1.copy()(x0[None, :], np.asarray(u0, float)[None, :])
    Ad, Bd = Ad[0], Bd[0]
    ss = None
    if isinstance(Q, dict):  # output weights through the output Jacobian at the design point
        _, _, C = (np.asarray(v) for v in dynamics.symbolic.linearization(x0, u0, dynamics.parameters))
        ss = control.ss(np.zeros((nx, nx)), np.zeros((nx, n)), C, np.zeros((C.shape[0], n)),
                        outputs=list(dynamics.output_names))
    Qm = symmetric_weight("Q", Q, nx, ss)
    Rm = symmetric_weight("R", R, n, definite=True)
    try:
        K_lqr, S, _ = riccati.dlqr(Ad, Bd, Qm, Rm)
    except ParameterError as exc:
        raise ParameterError(f"nonlinear MPC: no stabilising LQR of the linearisation at configuration="
                             f"{cfg.tolist()} (fallback law and default terminal weight): {exc}") from None
    except SolverError as exc:
        raise SolverError(f"nonlinear MPC: the LQR at configuration={cfg.tolist()} could not be computed: "
                          f"{exc}") from None
    Pm = 0.5 * (S + S.T) if P is None else symmetric_weight("P", P, nx)
    return Qm, Rm, np.asarray(K_lqr), Pm


def _estimator(dynamics, dt, substeps, compiled, *, sensors, estimator, full_state):
    """The state estimator: pass-through (full_state), the given one, or an EKF on ``sensors``."""
    if full_state:
        if estimator is not None or sensors is not None:
            raise ParameterError("full_state=True reads the plant state: do not pass sensors or estimator")
        return FullState(dynamics.state_names)
    if estimator is not None:
        if not all(hasattr(estimator, a) for a in ("sensors", "start", "correct", "predict")):
            raise ParameterError("estimator must have sensors, start(y0, x_guess), correct(state, y) and "
                                 "predict(state, u) (see StateEstimator)")
        if sensors is not None and tuple(sensors) != tuple(estimator.sensors):
            raise ParameterError("sensors and estimator.sensors differ; pass only the estimator")
        return estimator
    return extended_kalman_filter(dynamics, dt=dt, sensors=sensors, substeps=substeps, compile=compiled)
