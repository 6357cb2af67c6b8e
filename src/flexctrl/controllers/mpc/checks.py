"""Argument checks shared by the linear and the nonlinear MPC (one message per mistake, naming the fix)."""

from __future__ import annotations

import math
import numbers

import numpy as np

from ...errors import ParameterError
from ..base import sensor_rows
from ..lqr import _weight_matrix

__all__ = ["positive_vector", "check_dt", "check_horizon", "check_count", "check_flag", "symmetric_weight",
           "output_limits", "default_sensors", "tracking_outputs", "joint_torques"]


def positive_vector(name: str, value, n: int, *, unit: str) -> np.ndarray | None:
    """None, or a length-n vector of finite numbers > 0 from a scalar or a sequence."""
    if value is None:
        return None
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


def joint_torques(name: str, value, n: int) -> np.ndarray | None:
    """None, or n finite torques [N m] (a scalar is broadcast)."""
    if value is None:
        return None
    v = np.asarray(value, float)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be {n} finite torques [N m], got {value!r}")
    return v


def check_dt(dt) -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive sample period in seconds, got {dt!r}")
    return float(dt)


def check_count(name: str, value, what: str) -> int:
    """An integer >= 1 (``what`` says what it counts)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < 1:
        raise ParameterError(f"{name} must be an integer >= 1 ({what}), got {value!r}")
    return int(value)


def check_horizon(horizon) -> int:
    return check_count("horizon", horizon, "number of samples")


def check_flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def symmetric_weight(name, W, n, ss=None, *, definite=False) -> np.ndarray:
    """Q/R/P through lqr's parser, symmetrised (dict weights C'WC are symmetric only to rounding)."""
    Wm = _weight_matrix(name, W, n, ss)
    Wm = 0.5 * (Wm + Wm.T)
    ev = np.linalg.eigvalsh(Wm)
    if definite and np.min(ev) <= 0:
        raise ParameterError(f"{name} must be positive definite, its smallest eigenvalue is {np.min(ev):.3g}")
    if np.min(ev) < -1e-10 * max(1.0, np.max(np.abs(ev))):
        raise ParameterError(f"{name} must be positive semidefinite, its smallest eigenvalue is {np.min(ev):.3g}")
    return Wm


def output_limits(name: str, limits, ss, *, y0) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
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


def default_sensors(n: int) -> tuple[str, ...]:
    """Hub encoders and joint strain gauges. No hub tachometers on purpose: feeding the hub rate back
    at dt = 0.01 s destabilises the hub-on-spring modes a 2-mode design model does not contain
    (they sit above the Nyquist frequency); the angles and joint deflections do not."""
    return tuple(f"theta{i + 1}" for i in range(n)) + tuple(f"joint_deflection{i + 1}" for i in range(n))


def tracking_outputs(tracking, n: int) -> tuple[str, ...]:
    """The outputs a reference sets: "joints", "end_effector" (two-link arms) or n output names."""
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
