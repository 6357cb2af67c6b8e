"""State estimators of the MPCs: the linear MPC's steady-state Kalman filter and the NMPC's extended Kalman filter.

Both read only named sensors. The linear filter runs in current-estimator form,
x_hat[k|k] = x_hat[k|k-1] + L_kalman (y[k] - y0 - C x_hat[k|k-1]), x_hat[k+1|k] = A x_hat[k|k] + B du
(its gains from :func:`flexctrl.controllers.kalman.steady_state_kalman`, the same noise model as
:func:`~flexctrl.controllers.lqr.lqg`). The EKF runs on the RK4-discretised nonlinear arm
(:mod:`flexctrl.controllers.mpc.integration`); its running state :class:`EKFState` carries its own
integrator workspace, created by ``start``, so one filter description can serve many runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import casadi as ca
import numpy as np

from ...errors import ParameterError
from ...models.arm import ArmDynamics, resolve_compile
from ..base import sensor_rows
from ..kalman import check_state_noise, noise_covariance, steady_state_kalman
from .checks import check_dt, default_sensors
from .integration import _RK4, _stage_function, check_substeps

__all__ = ["KalmanFilter", "kalman_filter", "StateEstimator", "EKFState", "ExtendedKalmanFilter",
           "extended_kalman_filter", "FullState"]

# measurement_noise 1e-4 (not lqg's 1e-6): a filter that trusts the model more keeps the modes the
# design model lacks quiet (on the two-link arm with a 3-mode truth, 1e-6 goes unstable)
_KF_DEFAULTS = {"process_noise": 1e-2, "measurement_noise": 1e-4, "state_noise": 1e-10}


@dataclass(frozen=True, kw_only=True, eq=False)
class KalmanFilter:
    """Steady-state Kalman filter, current-estimator form (module docstring); immutable.

    Attributes
    ----------
    A, B : numpy.ndarray
        ZOH model (deviation variables).
    C : numpy.ndarray, shape (n_y, n_x)
        Sensor rows.
    L_kalman : numpy.ndarray, shape (n_x, n_y)
        Measurement-update gain.
    L_pred : numpy.ndarray, shape (n_x, n_y)
        Predictor gain of ``control.dlqe`` (= A L_kalman).
    y0 : numpy.ndarray
        Sensor values at the design point.
    pinv : numpy.ndarray, shape (n_x, n_y)
        pinv(C): the first a-priori estimate is pinv (y - y0) (least squares).
    poles : numpy.ndarray
        Observer eigenvalues.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L_kalman: np.ndarray
    L_pred: np.ndarray
    y0: np.ndarray
    pinv: np.ndarray
    poles: np.ndarray

    def initial(self, y) -> np.ndarray:
        """A-priori estimate at k = 0: the state that best explains the first measurement."""
        return self.pinv @ (np.asarray(y, float) - self.y0)

    def correct(self, x_pri, y) -> np.ndarray:
        return x_pri + self.L_kalman @ (y - self.y0 - self.C @ x_pri)

    def predict(self, x_post, du) -> np.ndarray:
        return self.A @ x_post + self.B @ du


def kalman_filter(Ad, Bd, ss, sensors, y0, options) -> KalmanFilter:
    """The linear MPC's filter on ``sensors`` of ``ss``; ``options``: None or a dict of noise values."""
    opts = dict(_KF_DEFAULTS)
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
    Cs = np.asarray(ss.C)[rows]
    design = steady_state_kalman(Ad, Bd, Cs, sensors=sensors, **opts)
    return KalmanFilter(A=Ad, B=Bd, C=Cs, L_kalman=design.L_kalman, L_pred=design.L_pred,
                        y0=np.asarray(y0, float)[rows], pinv=np.linalg.pinv(Cs), poles=design.poles)


class StateEstimator(Protocol):
    """What :func:`~flexctrl.controllers.mpc.nonlinear_design.nonlinear_mpc` needs from a state estimator.

    ``start(y0, x_guess)`` returns the estimator's running state (with any workspace it needs);
    ``correct(state, y)`` folds in the measurement of this sample and returns ``(x_hat, state)``;
    ``predict(state, u)`` propagates over one sample with torque ``u`` [N m] and returns the new
    state. None of them may modify the estimator itself (absolute state of the dynamics).
    """

    sensors: tuple[str, ...]

    def start(self, y0: np.ndarray, x_guess: np.ndarray) -> Any: ...

    def correct(self, state: Any, y: np.ndarray) -> tuple[np.ndarray, Any]: ...

    def predict(self, state: Any, u: np.ndarray) -> Any: ...


@dataclass(frozen=True)
class EKFState:
    """Running state of an :class:`ExtendedKalmanFilter`: estimate x [model units], covariance P.

    ``workspace`` is the RK4 integrator's scratch memory (created by ``start``; shared by the
    states that follow from it, so one chain of states belongs to one thread at a time).
    """

    x: np.ndarray
    P: np.ndarray
    workspace: Any = field(default=None, repr=False, compare=False)


@dataclass(frozen=True, kw_only=True, eq=False)
class ExtendedKalmanFilter:
    """Extended Kalman filter on the RK4-discretised arm, reading the named sensors only.

    x_post = x_pri + G (y - h(x_pri)), G = P H' (H P H' + R_n)^-1 (Joseph-form covariance update);
    x_pri+ = F(x_post, u), P+ = Phi P Phi' + Gam Q_n Gam' + q_s I, with H = dh/dx and Phi, Gam the
    exact Jacobians of the RK4 map. Build it with :func:`extended_kalman_filter`; immutable.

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
    _rk4: Any = field(repr=False, default=None)   # prototype: copied into each state, never evaluated
    _h: Any = field(repr=False, default=None)     # CasADi Function (thread-safe call)

    def start(self, y0, x_guess) -> EKFState:
        """Initial state: the guess ``x_guess`` (shape (n_x,)) with ``initial_covariance`` and a fresh workspace."""
        return EKFState(x=np.asarray(x_guess, float).copy(), P=self.initial_covariance.copy(),
                        workspace=self._rk4.copy())

    def correct(self, state: EKFState, y) -> tuple[np.ndarray, EKFState]:
        """Measurement update with ``y`` (ordered as ``sensors``)."""
        res = self._h(state.x)
        yh, H = np.asarray(res[0]).ravel(), np.asarray(res[1])
        P = state.P
        S = H @ P @ H.T + self.measurement_noise
        gain = np.linalg.solve(S, H @ P).T
        x = state.x + gain @ (np.asarray(y, float) - yh)
        IGH = np.eye(P.shape[0]) - gain @ H
        P = IGH @ P @ IGH.T + gain @ self.measurement_noise @ gain.T
        return x, EKFState(x=x, P=0.5 * (P + P.T), workspace=state.workspace)

    def predict(self, state: EKFState, u) -> EKFState:
        """Time update over one sample with torque ``u`` [N m]."""
        ws = state.workspace if state.workspace is not None else self._rk4.copy()
        xf, Phi, Gam = ws(state.x[None, :], np.asarray(u, float)[None, :])
        Phi, Gam = Phi[0], Gam[0]
        P = Phi @ state.P @ Phi.T + Gam @ self.process_noise @ Gam.T + self.state_noise * np.eye(Phi.shape[0])
        return EKFState(x=xf[0], P=0.5 * (P + P.T), workspace=ws)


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
        robust choice of :func:`~flexctrl.controllers.mpc.linear_mpc`); positive definite.
    state_noise : float
        Covariance added on every state per sample (keeps the filter well posed).
    initial_covariance : float or array_like
        Initial P: scalar (times identity), diagonal, or matrix.
    compile : bool or "auto"
        JIT-compile the model's stage function (see :mod:`flexctrl.controllers.mpc.integration`).

    Returns
    -------
    ExtendedKalmanFilter
    """
    if not isinstance(dynamics, ArmDynamics):
        raise ParameterError(f"dynamics must be an ArmDynamics (flexctrl.models.arm.arm_dynamics), got "
                             f"{type(dynamics).__name__}")
    dt = check_dt(dt)
    substeps = check_substeps(substeps)
    n, n_x = dynamics.n_links, dynamics.n_x
    sensors = default_sensors(n) if sensors is None else tuple(sensors)
    names = list(dynamics.output_names)
    missing = [s for s in sensors if s not in names]
    if missing or not sensors:
        raise ParameterError(f"sensors {missing or sensors!r} are not outputs of the model; choose from {names}")
    rows = [names.index(s) for s in sensors]
    Qn = noise_covariance("process_noise", process_noise, n)
    Rn = noise_covariance("measurement_noise", measurement_noise, len(sensors), definite=True)
    P0 = noise_covariance("initial_covariance", initial_covariance, n_x)
    qs = check_state_noise(state_noise)
    stage = _stage_function(dynamics.n_modes, resolve_compile(compile))
    rk4 = _RK4(stage, dynamics.parameters, 1, n_x, n, dt, substeps)
    x = ca.SX.sym("x", n_x)
    y = dynamics.symbolic.outputs(x, ca.DM(dynamics.parameters))[rows]
    h = ca.Function("ekf_h", [x], [y, ca.jacobian(y, x)])
    return ExtendedKalmanFilter(sensors=sensors, dt=dt, process_noise=Qn, measurement_noise=Rn,
                                state_noise=qs, initial_covariance=P0, _rk4=rk4, _h=h)


class FullState:
    """Pass-through 'estimator' for ``full_state=True``: the measurement is the state."""

    def __init__(self, names):
        self.sensors = tuple(names)

    def start(self, y0, x_guess):
        return None

    def correct(self, state, y):
        return np.asarray(y, float).copy(), None

    def predict(self, state, u):
        return None
