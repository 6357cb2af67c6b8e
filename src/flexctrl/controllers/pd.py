"""Collocated joint PD: the baseline every other controller is compared with.

tau_i = u0_i + kp_i (r_i - theta_i) - kd_i theta_i_dot, sampled at ``dt`` with zero-order hold,
reading only the hub angle and rate of each joint (collocated, hence passive for an undamped
flexible arm in continuous time; sampling and a soft joint can still destabilise it, which is what
the robustness study measures).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .base import LinearController

__all__ = ["joint_pd"]


def _gains(name, value, n):
    v = np.asarray(value, dtype=float)
    v = np.full(n, float(v)) if v.ndim == 0 else v
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ParameterError(f"{name} must be a non-negative number or {n} of them (one per joint), got {value!r}")
    return v


def joint_pd(kp, kd, *, dt: float, n_joints: int, rate_filter: float | None = None, configuration=None,
             holding_torque=None) -> LinearController:
    """Collocated joint PD controller.

    Parameters
    ----------
    kp : float or array_like, shape (n_joints,)
        Proportional gains [N m/rad], >= 0.
    kd : float or array_like, shape (n_joints,)
        Derivative gains [N m s/rad], >= 0.
    dt : float
        Sample period [s].
    n_joints : int
        Number of joints.
    rate_filter : float, optional
        Cut-off omega_f [rad/s] of a first-order low-pass on each measured rate (exact discrete
        form: v+ = a v + (1 - a) theta_dot, a = exp(-omega_f dt)). Sampled derivative feedback on a
        light, stiff mode (e.g. a rotor on a soft coupling whose stator has little rotary inertia) is
        unstable once kd dt / J_eff exceeds ~2 even though the continuous loop is passive; the
        filter is the usual cure. None: no filter.
    configuration : array_like, optional
        Design joint angles r0 [rad] (default zeros); only sets the deviation origin.
    holding_torque : array_like, optional
        Feed-forward torque u0 [N m] (gravity compensation at the design point; default zeros).

    Returns
    -------
    LinearController
        Sensors ``theta1..n, theta1_dot..n_dot``; no internal state.
    """
    if not isinstance(n_joints, (int, np.integer)) or n_joints < 1:
        raise ParameterError(f"n_joints must be an integer >= 1, got {n_joints!r}")
    n = int(n_joints)
    kp, kd = _gains("kp", kp, n), _gains("kd", kd, n)
    r0 = np.zeros(n) if configuration is None else np.asarray(configuration, float)
    u0 = np.zeros(n) if holding_torque is None else np.asarray(holding_torque, float)
    if r0.shape != (n,) or u0.shape != (n,):
        raise ParameterError(f"configuration and holding_torque need {n} values, got {r0.shape} and {u0.shape}")
    sensors = tuple(f"theta{i + 1}" for i in range(n)) + tuple(f"theta{i + 1}_dot" for i in range(n))
    y0 = np.concatenate([r0, np.zeros(n)])
    info = {"kp": kp.tolist(), "kd": kd.tolist(), "rate_filter": rate_filter}
    if rate_filter is None:
        Ac, Bc, Cc = np.zeros((0, 0)), np.zeros((0, 3 * n)), np.zeros((n, 0))
        Dc = np.hstack([-np.diag(kp), -np.diag(kd), np.diag(kp)])
    else:
        if not (np.isfinite(rate_filter) and rate_filter > 0):
            raise ParameterError(f"rate_filter must be a positive cut-off in rad/s or None, got {rate_filter!r}")
        a = float(np.exp(-rate_filter * dt))
        Ac = a * np.eye(n)
        Bc = np.hstack([np.zeros((n, n)), (1 - a) * np.eye(n), np.zeros((n, n))])
        Cc = -np.diag(kd)
        Dc = np.hstack([-np.diag(kp), np.zeros((n, n)), np.diag(kp)])
    return LinearController(name="joint PD", dt=float(dt), sensors=sensors, n_joints=n, Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc,
                            y0=y0, r0=r0, u0=u0, info=info)
