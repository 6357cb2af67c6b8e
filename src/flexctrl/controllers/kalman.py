"""Steady-state Kalman design on named sensors, and the noise-covariance parser every estimator uses.

One place for what :func:`~flexctrl.controllers.lqr.lqg`, the linear MPC's filter and the
extended Kalman filter (:mod:`flexctrl.controllers.mpc.estimators`) share: a covariance given as a
scalar, one variance per channel, or a matrix (:func:`noise_covariance`), and the discrete
steady-state filter of the ZOH model with torque disturbances entering through B_d plus a small
covariance on every state (:func:`steady_state_kalman`, ``control.dlqe`` through
:mod:`flexctrl.controllers.riccati`):

    x+ = A_d x + B_d (u + w) + v,   y = C x + n,   cov(w) = Q_n, cov(v) = q_s I, cov(n) = R_n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ParameterError, SolverError
from . import riccati

__all__ = ["KalmanDesign", "noise_covariance", "steady_state_kalman"]


def noise_covariance(name: str, value, k: int, *, definite: bool = False) -> np.ndarray:
    """``value`` as a (k, k) covariance: a scalar (times I), k variances (diagonal) or a matrix.

    Symmetrised; must be finite and positive semidefinite (positive definite with ``definite``).
    ParameterError naming ``name`` otherwise.
    """
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        a = np.full((k + 1, k + 1), np.nan)
    if a.ndim <= 1 and a.size in (1, k):
        a = np.diag(np.broadcast_to(a.ravel(), (k,)))
    ok = a.shape == (k, k) and bool(np.all(np.isfinite(a)))
    if ok:
        a = 0.5 * (a + a.T)
        ev = np.linalg.eigvalsh(a)
        ok = ev.min() > 0 if definite else ev.min() >= -1e-12 * max(1.0, float(np.abs(ev).max()))
    if not ok:
        kind = "positive definite" if definite else "positive semidefinite"
        raise ParameterError(f"{name} must be a covariance: a scalar, {k} variances or a ({k}, {k}) {kind} matrix, "
                             f"got {value!r}")
    return a


def check_state_noise(value) -> float:
    """``state_noise`` q_s as a float >= 0 (ParameterError otherwise)."""
    try:
        q = float(value)
    except (TypeError, ValueError):
        q = float("nan")
    if not (np.isfinite(q) and q >= 0):
        raise ParameterError(f"state_noise must be a variance >= 0 added on every state, got {value!r}")
    return q


@dataclass(frozen=True, kw_only=True, eq=False)
class KalmanDesign:
    """A steady-state Kalman filter of (A_d, B_d, C) (module docstring).

    Attributes
    ----------
    L_pred : numpy.ndarray, shape (n_x, n_y)
        Predictor gain of ``control.dlqe``: x[k+1|k] = A_d x[k|k-1] + B_d u + L_pred (y - C x[k|k-1]).
    L_kalman : numpy.ndarray, shape (n_x, n_y)
        Current-estimator (measurement-update) gain P C' (C P C' + R_n)^-1: x[k|k] = x[k|k-1] +
        L_kalman (y - C x[k|k-1]); L_pred = A_d L_kalman.
    P : numpy.ndarray, shape (n_x, n_x)
        A-priori error covariance (DARE solution).
    poles : numpy.ndarray
        Observer eigenvalues eig(A_d - L_pred C) (z-plane).
    """

    L_pred: np.ndarray
    L_kalman: np.ndarray
    P: np.ndarray
    poles: np.ndarray


def steady_state_kalman(Ad, Bd, C, *, process_noise, measurement_noise, state_noise,
                        sensors=()) -> KalmanDesign:
    """The steady-state Kalman filter of the sampled model (module docstring).

    Parameters
    ----------
    Ad, Bd : numpy.ndarray, shapes (n_x, n_x), (n_x, n_u)
        ZOH model.
    C : numpy.ndarray, shape (n_y, n_x)
        Rows of the sensors read.
    process_noise, measurement_noise : float or array_like
        Q_n [(N m)^2] and R_n [sensor unit^2] as :func:`noise_covariance` reads them.
    state_noise : float
        q_s >= 0.
    sensors : sequence of str
        Sensor names (for the error message).

    Raises
    ------
    ParameterError
        For a malformed covariance, or when no stabilising filter exists for these sensors (the
        sensors must make the model detectable: a user-fixable choice).
    """
    n_x, n_u = Bd.shape
    Qn = noise_covariance("process_noise", process_noise, n_u)
    Rn = noise_covariance("measurement_noise", measurement_noise, C.shape[0], definite=True)
    qs = check_state_noise(state_noise)
    G = np.hstack([Bd, np.eye(n_x)])
    QG = scipy.linalg.block_diag(Qn, qs * np.eye(n_x))
    try:
        L, P, poles = riccati.dlqe(Ad, G, C, QG, Rn)
    except (SolverError, ParameterError) as exc:
        raise ParameterError(
            f"the Kalman filter on sensors {list(sensors)} cannot be designed ({exc}); the sensors must make the "
            "design model detectable (add e.g. joint_deflection or tip_deflection sensors)"
        ) from exc
    L_kalman = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)
    return KalmanDesign(L_pred=np.asarray(L), L_kalman=L_kalman, P=np.asarray(P), poles=np.asarray(poles))
