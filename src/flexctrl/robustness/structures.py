"""Tunable controller structures for :func:`flexctrl.robustness.tuning.robust_tune`.

A structure is a small frozen description of a controller family with free parameters: their
names, bounds and the nominal design's values (all positive, searched in log10), and
``build(params) -> LinearController``. Structures are picklable (they hold the arm, not a built
model), so a tuning can run its local searches in worker processes; a design model is built once
per process and cached.

- :class:`PDStructure`: collocated joint PD (:func:`flexctrl.controllers.pd.joint_pd`), parameters
  ``kp<i>`` [N m/rad] and ``kd<i>`` [N m s/rad] per joint.
- :class:`LQRStructure`: LQR/LQI through a fixed Kalman filter (:func:`~flexctrl.controllers.lqr.lqr_design`
  + :func:`~flexctrl.controllers.lqr.lqg`), parameters the output weights ``Q.<output>`` and, for
  LQI, ``integral_weight<i>``; R stays fixed (scaling Q and R together gives the same gain, so
  fixing R loses nothing).
- :class:`LQGStructure`: the same weights plus the Kalman filter's noise levels
  ``process_noise<i>`` [(N m)^2] and ``measurement_noise.<sensor>`` (only their ratios shape the
  filter; the redundant common scale is harmless to the search).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from ..controllers.base import LinearController
from ..controllers.lqr import lqg, lqr_design
from ..controllers.pd import joint_pd
from ..errors import ParameterError
from ..models.linearize import CoupledModel, coupled_model
from ..models.lumping import LumpingPolicy
from ..params import Arm

__all__ = ["PDStructure", "LQRStructure", "LQGStructure", "design_model"]


def _positive_vector(name, value, n):
    v = np.asarray(value, float)
    v = np.full(n, float(v)) if v.ndim == 0 else v.ravel()
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ParameterError(f"{name} must be a positive number or {n} of them, got {value!r}")
    return tuple(float(x) for x in v)


def _check_span(span):
    if not (isinstance(span, (int, float)) and math.isfinite(span) and span > 1):
        raise ParameterError(f"span must be a factor > 1 (bounds initial / span .. initial * span), got {span!r}")


def _resolve_bounds(names, initial, bounds, span):
    """(lower, upper) per parameter: ``bounds[name] = (lo, hi)`` where given, else initial / span .. * span."""
    bounds = dict(bounds or {})
    unknown = sorted(set(bounds) - set(names))
    if unknown:
        raise ParameterError(f"bounds name unknown parameter(s) {unknown}; the parameters are {list(names)}")
    lo, hi = [], []
    for name, x0 in zip(names, initial):
        a, b = bounds.get(name, (x0 / span, x0 * span))
        a, b = float(a), float(b)
        if not (0 < a <= x0 <= b < math.inf):
            raise ParameterError(f"bounds of {name} must satisfy 0 < lower <= initial ({x0:g}) <= upper, got ({a!r}, "
                                 f"{b!r})")
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def _check_params(structure, params) -> np.ndarray:
    p = np.asarray(params, float).ravel()
    if p.shape != (len(structure.names),) or not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise ParameterError(f"params must be {len(structure.names)} positive values ordered as "
                             f"{list(structure.names)}, "
                             f"got {params!r}")
    return p


class _Bounded:
    """The search box of a structure: :attr:`lower` and :attr:`upper` from its ``bounds`` and ``span``."""

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds, ordered as :attr:`names`."""
        return _resolve_bounds(self.names, self.initial, self.bounds, self.span)[0]

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds, ordered as :attr:`names`."""
        return _resolve_bounds(self.names, self.initial, self.bounds, self.span)[1]


@dataclass(frozen=True, kw_only=True)
class PDStructure(_Bounded):
    """Collocated joint PD with free gains kp_i [N m/rad], kd_i [N m s/rad] (all joints).

    Parameters
    ----------
    kp, kd : float or sequence of float
        The nominal design's gains (the first start of the search), > 0.
    dt : float
        Sample period [s].
    n_joints : int
        Number of joints.
    bounds : dict, optional
        ``{"kp1": (lo, hi), ...}``; parameters not named get ``initial / span .. initial * span``.
    span : float
        Default bound factor (> 1).
    rate_filter : float, optional
        Fixed rate-filter cut-off [rad/s] (see :func:`~flexctrl.controllers.pd.joint_pd`).
    configuration, holding_torque : sequence of float, optional
        Design point r0 [rad] and feed-forward u0 [N m] (default zeros).
    """

    kp: tuple
    kd: tuple
    dt: float
    n_joints: int
    bounds: dict | None = None
    span: float = 10.0
    rate_filter: float | None = None
    configuration: tuple | None = None
    holding_torque: tuple | None = None

    def __post_init__(self):
        if isinstance(self.n_joints, bool) or not isinstance(self.n_joints, (int, np.integer)) or self.n_joints < 1:
            raise ParameterError(f"n_joints must be an integer >= 1, got {self.n_joints!r}")
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt must be a positive sample period in seconds, got {self.dt!r}")
        _check_span(self.span)
        object.__setattr__(self, "kp", _positive_vector("kp", self.kp, self.n_joints))
        object.__setattr__(self, "kd", _positive_vector("kd", self.kd, self.n_joints))
        for name in ("configuration", "holding_torque"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, tuple(float(x) for x in np.ravel(v)))
        _resolve_bounds(self.names, self.initial, self.bounds, self.span)  # validate now, not in a worker

    @property
    def names(self) -> tuple:
        """Parameter names, ``kp1..n, kd1..n``."""
        n = self.n_joints
        return tuple(f"kp{i + 1}" for i in range(n)) + tuple(f"kd{i + 1}" for i in range(n))

    @property
    def initial(self) -> np.ndarray:
        """The nominal design's parameters, ordered as :attr:`names`."""
        return np.array(self.kp + self.kd)

    @property
    def sensors(self) -> tuple:
        """Plant outputs the built controllers read."""
        n = self.n_joints
        return tuple(f"theta{i + 1}" for i in range(n)) + tuple(f"theta{i + 1}_dot" for i in range(n))

    def build(self, params) -> LinearController:
        """The joint PD with gains ``params`` (ordered as :attr:`names`)."""
        p = _check_params(self, params)
        n = self.n_joints
        return joint_pd(p[:n], p[n:], dt=self.dt, n_joints=n, rate_filter=self.rate_filter,
                        configuration=self.configuration, holding_torque=self.holding_torque)


_MODELS: dict = {}
_MODELS_LOCK = threading.Lock()


def design_model(arm: Arm, configuration, n_modes, lumping: LumpingPolicy | None = None) -> CoupledModel:
    """``coupled_model(arm, configuration, n_modes=..., lumping=...)``, built once per process (cached, 4 kept)."""
    key = (arm, tuple(float(v) for v in np.ravel(configuration)), tuple(np.ravel(n_modes).tolist()), lumping)
    with _MODELS_LOCK:  # one build per key even when threads of a pool ask at once
        model = _MODELS.get(key)
        if model is None:
            model = coupled_model(arm, key[1], n_modes=n_modes, lumping=lumping)
            while len(_MODELS) >= 4:
                _MODELS.pop(next(iter(_MODELS)))
            _MODELS[key] = model
        return model


def _check_lq_fields(s):
    if not isinstance(s.arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(s.arm).__name__}")
    n = s.arm.n_links
    if not (isinstance(s.dt, (int, float)) and math.isfinite(s.dt) and s.dt > 0):
        raise ParameterError(f"dt must be a positive sample period in seconds, got {s.dt!r}")
    if not isinstance(s.Q, dict) or not s.Q:
        raise ParameterError(f"Q must be a non-empty dict {{output name: weight}}, e.g. {{'theta1': 400.0}}, "
                             f"got {s.Q!r}")
    object.__setattr__(s, "Q", {str(k): float(v) for k, v in s.Q.items()})
    _positive_vector("Q weights", list(s.Q.values()), len(s.Q))
    object.__setattr__(s, "sensors", tuple(s.sensors))
    if not s.sensors:
        raise ParameterError("sensors must name at least one plant output, e.g. ('theta1',)")
    object.__setattr__(s, "configuration", tuple(float(v) for v in np.ravel(s.configuration)))
    if len(s.configuration) != n:
        raise ParameterError(f"configuration must hold {n} joint angles [rad], got {s.configuration!r}")
    object.__setattr__(s, "integral_weight", _positive_vector("integral_weight", s.integral_weight, n))
    object.__setattr__(s, "process_noise", _positive_vector("process_noise", s.process_noise, n))
    object.__setattr__(s, "measurement_noise", _positive_vector("measurement_noise", s.measurement_noise,
                                                                len(s.sensors)))
    _check_span(s.span)


def _lq_names(s, noise: bool) -> tuple:
    n = s.arm.n_links
    names = tuple(f"Q.{k}" for k in s.Q)
    if s.integral:
        names += tuple(f"integral_weight{i + 1}" for i in range(n))
    if noise:
        names += tuple(f"process_noise{i + 1}" for i in range(n)) + tuple(f"measurement_noise.{k}" for k in s.sensors)
    return names


def _lq_initial(s, noise: bool) -> np.ndarray:
    x = list(s.Q.values()) + (list(s.integral_weight) if s.integral else [])
    if noise:
        x += list(s.process_noise) + list(s.measurement_noise)
    return np.array(x)


def _lq_build(s, p: np.ndarray, noise: bool) -> LinearController:
    n, nq = s.arm.n_links, len(s.Q)
    model = design_model(s.arm, s.configuration, s.n_modes, s.lumping)
    Q = dict(zip(s.Q, p[:nq].tolist()))
    k = nq
    iw = s.integral_weight
    if s.integral:
        iw, k = p[k:k + n], k + n
    pn, mn = (p[k:k + n], p[k + n:]) if noise else (s.process_noise, s.measurement_noise)
    d = lqr_design(model, Q, s.R, dt=s.dt, integral=s.integral, integral_weight=np.asarray(iw, float))
    return lqg(d, sensors=s.sensors, process_noise=np.asarray(pn, float), measurement_noise=np.asarray(mn, float))


@dataclass(frozen=True, kw_only=True)
class LQRStructure(_Bounded):
    """LQR/LQI weights on the design model, closed through a fixed Kalman filter.

    Parameters
    ----------
    arm : Arm
        Nominal arm (the design model is ``coupled_model(arm, configuration, n_modes=n_modes)``).
    configuration : sequence of float
        Design joint angles [rad].
    n_modes : int or sequence of int
        Design-model modes per link.
    dt : float
        Sample period [s].
    sensors : sequence of str
        Plant outputs the controller reads (as :func:`~flexctrl.controllers.lqr.lqg`).
    Q : dict
        Nominal output weights ``{output name: weight}`` (each one a tuned parameter ``Q.<name>``).
    R : float or array_like
        Fixed torque weight [1/(N m)^2].
    integral : bool
        LQI (integral states, tuned ``integral_weight<i>``) or LQR.
    integral_weight : float or sequence of float
        Nominal integral weights (LQI).
    process_noise, measurement_noise : float or sequence of float
        Kalman filter covariances (fixed here; tuned by :class:`LQGStructure`).
    bounds, span :
        As in :class:`PDStructure` (default span 100: two decades each way).
    lumping : LumpingPolicy, optional
        As in :func:`flexctrl.coupled_model`.
    """

    arm: Arm
    configuration: tuple
    n_modes: object
    dt: float
    sensors: tuple
    Q: dict
    R: object = 1.0
    integral: bool = True
    integral_weight: object = 1.0
    process_noise: object = 1e-2
    measurement_noise: object = 1e-6
    bounds: dict | None = None
    span: float = 100.0
    lumping: LumpingPolicy | None = None

    _noise = False

    def __post_init__(self):
        _check_lq_fields(self)
        _resolve_bounds(self.names, self.initial, self.bounds, self.span)

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return self.arm.n_links

    @property
    def names(self) -> tuple:
        """Parameter names: ``Q.<output>``, then ``integral_weight<i>`` (LQI)."""
        return _lq_names(self, self._noise)

    @property
    def initial(self) -> np.ndarray:
        """The nominal design's parameters, ordered as :attr:`names`."""
        return _lq_initial(self, self._noise)

    def build(self, params) -> LinearController:
        """The LQI/LQG controller with weights ``params`` (ordered as :attr:`names`).

        Raises
        ------
        ParameterError
            When the Riccati equations have no stabilising solution for these weights.
        """
        return _lq_build(self, _check_params(self, params), self._noise)


@dataclass(frozen=True, kw_only=True)
class LQGStructure(LQRStructure):
    """:class:`LQRStructure` whose Kalman noise levels are tuned too.

    Extra parameters ``process_noise<i>`` [(N m)^2] per joint and ``measurement_noise.<sensor>``
    (sensor unit squared) per sensor, after the weights.
    """

    _noise = True

