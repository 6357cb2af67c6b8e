"""LQR, LQI and LQG designs on the coupled model (python-control does the Riccati work).

Designs are discrete-time, at the controller's sample period ``dt``: the design model's
StateSpace is discretised with a zero-order hold (:func:`flexctrl.models.discretize.zoh`), the gain comes from
``control.dlqr`` and the Kalman gain from ``control.dlqe`` (through :mod:`flexctrl.controllers.riccati`,
which fixes the back-end policy: scipy first, then slycot where installed).

Tracking: a joint-angle reference r maps to the steady state (x_s, u_s) = (N_x, N_u) (r - r0)
solving A x_s + B u_s = 0, theta(x_s) = r - r0 (the arm at rest at the target, deflected as
gravity requires). The law is u = u0 + u_s - K_x (x_hat - x_s) - K_z z, with z the integral of
(r - theta) for LQI (``integral=True``) and x_hat the Kalman estimate (predictor form,
x_hat+ = A x_hat + B u + L (y - C x_hat)) built from the sensors the design names: the controller
never reads plant states.

Saturation (:func:`lqg`, ``anti_windup``): under an actuator limit the observer is propagated with
the torque actually applied, and the LQI's integrator is corrected by back-calculation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, SolverError
from ..models.discretize import zoh
from ..models.linearize import CoupledModel
from . import riccati
from .base import LinearController, sensor_rows
from .kalman import steady_state_kalman
from .steady_state import steady_state_maps

__all__ = ["LQRDesign", "lqr_design", "lqg"]


def _weight_matrix(name, W, n, ss=None):
    """Q/R from a matrix, a diagonal, a scalar, or {output name: weight} (Q = sum w c_y^T c_y)."""
    if isinstance(W, dict):
        if ss is None:
            raise ParameterError(f"{name} as a dict of output weights needs a model with named outputs")
        rows = sensor_rows(ss, list(W))
        C = np.asarray(ss.C)[rows]
        w = np.array([float(v) for v in W.values()])
        if np.any(~np.isfinite(w)) or np.any(w < 0):
            raise ParameterError(f"{name} weights must be finite and >= 0, got {W!r}")
        Q = C.T @ np.diag(w) @ C
        return (Q + Q.T) / 2  # symmetric to the bit: python-control checks it exactly
    W = np.asarray(W, dtype=float)
    if W.ndim == 0:
        W = np.full(n, float(W))
    if W.ndim == 1:
        W = np.diag(W)
    if W.shape != (n, n) or not np.all(np.isfinite(W)):
        raise ParameterError(f"{name} must be a scalar, {n} diagonal weights or a ({n}, {n}) matrix, "
                             f"got shape {W.shape}")
    if not np.allclose(W, W.T):
        raise ParameterError(f"{name} must be symmetric")
    return W


def _check_model(model):
    from ..models.link import LinkModel

    if isinstance(model, LinkModel):
        # a link model holds the hubs of the links before it still and has no operating point, so a
        # controller designed on it would not be the one that runs on the arm: say how to get that one
        raise ParameterError(
            f"model is the link model of link {model.index + 1}; design on the one-link arm instead: "
            f"flexctrl.coupled_model(flexctrl.Arm(links=(arm.links[{model.index}],), payload=...), [0.0], "
            f"n_modes={len(model.omega)}) (a one-link arm: its signals are theta1, tau1, ...; give it the "
            "payload the link carries, or its lumped tip body as a Payload)"
        )
    if not isinstance(model, CoupledModel):
        raise ParameterError(
            f"model must be a CoupledModel (flexctrl.coupled_model(...)), got {type(model).__name__}; a single "
            "link is a one-link Arm"
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class LQRDesign:
    """A discrete LQR/LQI design (gains and the discretised model it was computed on).

    Attributes
    ----------
    K : numpy.ndarray, shape (n_joints, n_x [+ n_joints])
        The LQR state-feedback gain (u = u0 + u_s - K [x - x_s; z]) of ``control.dlqr`` on [x; z]
        (z: integral states when ``integral``); also available as :attr:`gain`. (Not a stiffness:
        flexctrl's models call their stiffness matrix K too.)
    Ad, Bd : numpy.ndarray
        ZOH-discretised design model (deviation variables); augmented with z for LQI.
    Q, R : numpy.ndarray
        Weights actually used (augmented for LQI).
    Nx, Nu : numpy.ndarray, shapes (n_x, n_joints), (n_joints, n_joints)
        Reference maps of the steady state (module docstring).
    poles : numpy.ndarray
        Closed-loop eigenvalues eig(Ad - Bd K) (z-plane).
    dt : float
        Sample period [s].
    integral : bool
        LQI (integral of joint-angle error) or plain LQR.
    method : str
        "discrete" (dlqr at dt) or "continuous" (lqr, emulated at dt).
    model : CoupledModel
        The design model.
    """

    K: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    Nx: np.ndarray
    Nu: np.ndarray
    poles: np.ndarray
    dt: float
    integral: bool
    method: str
    model: CoupledModel = field(repr=False)

    @property
    def gain(self) -> np.ndarray:
        """The LQR gain :attr:`K` under a name that cannot be mistaken for a stiffness matrix."""
        return self.K


def _theta_rows(ss, n):
    return sensor_rows(ss, [f"theta{i + 1}" for i in range(n)])


def lqr_design(model: CoupledModel, Q, R, *, dt: float, integral: bool = False,
               integral_weight=1.0, method: str = "discrete") -> LQRDesign:
    """Discrete LQR (or LQI) gain on the ZOH-discretised coupled model.

    Parameters
    ----------
    model : CoupledModel
        Design model (deviation variables about its operating point).
    Q : array_like or dict
        State weight: (n_x, n_x) matrix, n_x diagonal weights, scalar, or {output name: weight}
        meaning Q = sum_w w C_y^T C_y (e.g. {"theta1": 100, "tip_deflection1": 1e4}).
    R : array_like
        Torque weight [1/(N m)^2]: scalar, n_joints diagonal, or matrix.
    dt : float
        Sample period [s].
    integral : bool
        Add integral states z_i of (r_i - theta_i) [rad s] (LQI), weighted by ``integral_weight``.
    integral_weight : float or array_like
        Diagonal weight of z in Q (LQI only).
    method : {"discrete", "continuous"}
        "discrete": ``control.dlqr`` on the ZOH model at dt (exact for the sampled loop).
        "continuous": ``control.lqr`` on the continuous model (integral states z' = r - theta),
        then implemented sampled at dt (emulation; close to the discrete design when dt is small
        against the closed-loop time constants).

    Returns
    -------
    LQRDesign
    """
    _check_model(model)
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive sample period in seconds, got {dt!r}")
    ss = model.ss
    n_x, n = ss.nstates, ss.ninputs
    Qx = _weight_matrix("Q", Q, n_x, ss)
    Rm = _weight_matrix("R", R, n)
    if np.any(np.linalg.eigvalsh(Rm) <= 0):
        raise ParameterError("R must be positive definite")
    sysd = zoh(ss, dt)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    A, B = np.asarray(ss.A), np.asarray(ss.B)
    maps = steady_state_maps(ss, [f"theta{i + 1}" for i in range(n)])
    Ct = np.asarray(ss.C)[_theta_rows(ss, n)]
    if integral:
        Aa = np.block([[Ad, np.zeros((n_x, n))], [-dt * Ct, np.eye(n)]])
        Ba = np.vstack([Bd, np.zeros((n, n))])
        Qz = _weight_matrix("integral_weight", integral_weight, n)
        Qa = np.block([[Qx, np.zeros((n_x, n))], [np.zeros((n, n_x)), Qz]])
    else:
        Aa, Ba, Qa = Ad, Bd, Qx
    if method not in ("discrete", "continuous"):
        raise ParameterError(f"method must be 'discrete' or 'continuous', got {method!r}")
    what = f"{method} {'LQI' if integral else 'LQR'} design"
    try:
        if method == "continuous":
            Acont, Bcont = A, B
            if integral:
                Acont = np.block([[A, np.zeros((n_x, n))], [-Ct, np.zeros((n, n))]])
                Bcont = np.vstack([B, np.zeros((n, n))])
            K_lqr, _, _ = riccati.lqr(Acont, Bcont, Qa, Rm)
            poles = np.linalg.eigvals(Aa - Ba @ K_lqr)  # of the sampled loop it will run as
        else:
            K_lqr, _, poles = riccati.dlqr(Aa, Ba, Qa, Rm)
    except ParameterError as exc:  # the weights (or the model) admit no stabilising gain: user-fixable
        raise ParameterError(f"{what} failed for these weights: {exc}") from None
    except SolverError as exc:  # the data have a solution the back ends did not find
        other = "a smaller dt" if method == "continuous" else "method='continuous'"
        raise SolverError(f"{what}: {exc}; try {other} or rescale the weights") from None
    return LQRDesign(K=np.asarray(K_lqr), Ad=Aa, Bd=Ba, Q=Qa, R=Rm, Nx=maps.Nx, Nu=maps.Nu, poles=np.asarray(poles),
                     dt=float(dt),
                     integral=bool(integral), method=method, model=model)


def _anti_windup_rows(Kz: np.ndarray, dt: float, tracking_time) -> tuple[np.ndarray, float]:
    """Integrator rows of Baw for back-calculation, and the tracking time T_t used [s]."""
    if tracking_time is None:
        tracking_time = dt
    try:
        Tt = float(tracking_time)
    except (TypeError, ValueError):
        Tt = math.nan
    if not (math.isfinite(Tt) and Tt >= dt):
        raise ParameterError(f"tracking_time must be a time [s] >= the sample period dt = {dt:g} s (dt/T_t <= 1: "
                             f"at most the whole excess is removed per sample), got {tracking_time!r}")
    if np.linalg.cond(Kz) > 1e12:
        raise ParameterError("anti_windup: the integral gain K_z is singular, so the integrators cannot be "
                             "tracked back to the applied torque; weight every integral state "
                             "(integral_weight > 0 per joint) or pass anti_windup=False")
    return -(dt / Tt) * np.linalg.inv(Kz), Tt


def lqg(design: LQRDesign, *, sensors, process_noise=1e-2, measurement_noise=1e-6,
        state_noise=1e-10, anti_windup: bool = True, tracking_time: float | None = None) -> LinearController:
    """LQG: the LQR/LQI gain closed through a steady-state Kalman filter on named sensors.

    Under an actuator limit (the controller's :meth:`~flexctrl.controllers.base.LinearController.with_torque_limit`,
    which :func:`flexctrl.simulate` applies for its ``torque_limit``) the command u_cmd is clipped
    to u and the state update gets Baw (u - u_cmd):

    * observer rows, always: Baw_x = B_d, so x_hat+ = A x_hat + B_d (u - u0) + L (y - C x_hat)
      is propagated with the torque actually applied (not the command);
    * integrator rows of an LQI, with ``anti_windup`` (back-calculation): the integral's torque
      contribution -K_z z is pulled towards the applied torque with tracking time T_t,

          z+ = z + dt (r - theta) - (dt / T_t) K_z^-1 (u - u_cmd),

      i.e. -K_z z moves by (dt / T_t)(u - u_cmd) per sample while saturated. The default
      T_t = dt removes the whole excess in one sample; a larger T_t unwinds more gently.
      ``anti_windup=False`` leaves the integrators free to wind up (the observer still sees the
      applied torque).

    Unsaturated, u = u_cmd and none of this acts: the LTI form (closed loop, stability
    intervals, margins) does not depend on ``anti_windup``.

    Parameters
    ----------
    design : LQRDesign
        From :func:`lqr_design`.
    sensors : sequence of str
        Plant outputs the controller reads (e.g. ``["theta1", "theta2", "joint_deflection1",
        "tip_deflection2"]``); each must be an output of the design model.
    process_noise : float or array_like
        Covariance of torque disturbances [(N m)^2] (G = B_d), scalar or per joint.
    measurement_noise : float or array_like
        Sensor noise covariance (in each sensor's unit squared), scalar or per sensor.
    state_noise : float
        Small covariance added on every state (keeps the filter well posed).
    anti_windup : bool
        LQI only: back-calculation of the integrators under saturation (above); default on.
    tracking_time : float, optional
        Back-calculation tracking time T_t [s], >= dt; default dt.

    Returns
    -------
    LinearController
        States [x_hat; z]; ``info`` holds K, L, the controller and observer poles, and the
        anti-windup law (``anti_windup``, ``tracking_time``).
    """
    if not isinstance(design, LQRDesign):
        raise ParameterError(f"design must be an LQRDesign from lqr_design(...), got {type(design).__name__}")
    model, ss = design.model, design.model.ss
    sensors = tuple(sensors)
    if not sensors:
        raise ParameterError("sensors must name at least one model output, e.g. ('theta1',)")
    rows = sensor_rows(ss, sensors)
    n_x, n = ss.nstates, ss.ninputs
    Cs = np.asarray(ss.C)[rows]
    sysd = zoh(ss, design.dt)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    kalman = steady_state_kalman(Ad, Bd, Cs, process_noise=process_noise, measurement_noise=measurement_noise,
                                 state_noise=state_noise, sensors=sensors)
    L_pred, obs_poles = kalman.L_pred, kalman.poles
    Ac, Bc, Cc, Dc = _lqg_matrices(design, Ad, Bd, Cs, L_pred, sensors)
    ny, dt = len(sensors), design.dt
    if not isinstance(anti_windup, (bool, np.bool_)):
        raise ParameterError(f"anti_windup must be True or False, got {anti_windup!r}")
    Baw = np.zeros((n_x + (n if design.integral else 0), n))
    Baw[:n_x] = Bd  # the observer sees the applied torque (not optional: DESIGN 4.1)
    Tt = None
    if design.integral and anti_windup:
        Baw[n_x:], Tt = _anti_windup_rows(design.K[:, n_x:], dt, tracking_time)
    elif tracking_time is not None:
        raise ParameterError("tracking_time is the LQI's back-calculation constant: it needs an integral design "
                             "and anti_windup=True; drop it")
    # initial state: the observer at the state that best explains the first measurement (least
    # squares), integrators at zero: xc0 @ [y - y0; r - r0] with xc0 = [pinv(C_s) 0; 0 0]
    xc0 = np.zeros((Ac.shape[0], ny + n))
    xc0[:n_x, :ny] = np.linalg.pinv(Cs)
    y0 = np.asarray(model.y0)[rows]
    r0 = np.asarray(model.configuration, float)
    info = dict(K=design.K.tolist(), L=L_pred.tolist(), controller_poles=np.asarray(design.poles).tolist(),
                observer_poles=np.asarray(obs_poles).tolist(), integral=design.integral,
                anti_windup=bool(design.integral and anti_windup), tracking_time=Tt)
    return LinearController(name="LQI" if design.integral else "LQG", dt=dt, sensors=sensors, n_joints=n, Ac=Ac,
                            Bc=Bc, Cc=Cc, Dc=Dc, y0=y0, r0=r0, u0=np.asarray(model.u0, float), xc0=xc0,
                            info=info, Baw=Baw)


def _lqg_matrices(design: LQRDesign, Ad, Bd, Cs, L_pred, sensors):
    """(Ac, Bc, Cc, Dc) of the LQG/LQI controller on inputs [y - y0; r - r0] (see :func:`lqg`)."""
    ss = design.model.ss
    n_x, n = ss.nstates, ss.ninputs
    Kx = design.K[:, :n_x]
    ff = Kx @ design.Nx + design.Nu  # reference feed-forward
    ny, dt = len(sensors), design.dt
    theta_names = [f"theta{i + 1}" for i in range(n)]
    if design.integral:
        Kz = design.K[:, n_x:]
        Cc = np.hstack([-Kx, -Kz])
        Ac = np.zeros((n_x + n, n_x + n))
        Bc = np.zeros((n_x + n, ny + n))
        Ac[:n_x, :n_x] = Ad - L_pred @ Cs - Bd @ Kx
        Ac[:n_x, n_x:] = -Bd @ Kz
        Ac[n_x:, n_x:] = np.eye(n)
        Bc[:n_x, :ny] = L_pred
        Bc[:n_x, ny:] = Bd @ ff
        Bc[n_x:, ny:] = dt * np.eye(n)
        for i, name in enumerate(theta_names):  # integrate the measured angle where there is one
            if name in sensors:
                Bc[n_x + i, sensors.index(name)] = -dt
            else:
                Ac[n_x + i, :n_x] = -dt * np.asarray(ss.C)[sensor_rows(ss, [name])[0]]
    else:
        Cc = -Kx
        Ac = Ad - L_pred @ Cs - Bd @ Kx
        Bc = np.hstack([L_pred, Bd @ ff])
    Dc = np.hstack([np.zeros((n, ny)), ff])
    return Ac, Bc, Cc, Dc
