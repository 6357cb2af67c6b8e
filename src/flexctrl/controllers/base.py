"""What every controller is: an immutable description plus an explicit running state.

A controller runs at its sample period ``dt`` [s] (zero-order hold on its torques). It reads the
plant outputs it names in ``sensors`` (python-control output names such as ``theta1``,
``joint_deflection2``), the joint-angle reference r [rad] (one per joint, absolute), and returns
the actuator torques [N m]. Its running state (observer estimate, integrator, warm start) lives in
a separate state object that ``start`` creates and ``step`` returns anew, so one description can
drive many simulations.

One interface (as a Drake ``Context`` holds a system's scratch memory): ``start(y0, r0)`` returns
the running state *including its workspace* (solver buffers, integrator buffers, caches), and
``step(state, y, r)`` reads and writes nothing but that state and its arguments. The description
itself is never mutated, so one description may be shared across threads, each thread running
its own state (tests/test_controller_interface.py checks that two threads give the serial results). A
state, however, belongs to one thread at a time: the state ``step`` returns shares the workspace
of the state it was given. Every step reports a :class:`Status` (``"ok"`` or why not) and a
``reason`` text; the MPCs also return one solution type,
:class:`~flexctrl.controllers.mpc.solution.MPCSolution`.

Linear controllers are discrete-time LTI systems in deviation variables about their design point
(y0, r0 = theta0, u0):

    xc[k+1] = Ac xc[k] + Bc [y[k] - y0; r[k] - r0],   u[k] = u0 + Cc xc[k] + Dc [y[k] - y0; r[k] - r0],

available as a named python-control system by :meth:`LinearController.as_lti` (for a user's own
interconnections; :func:`flexctrl.closed_loop` assembles the sampled loop's matrices directly).

Actuator saturation (DESIGN 4.1: controllers see the torque actually applied). A controller that
knows the actuator limit |tau_i| <= torque_limit_i (:meth:`LinearController.with_torque_limit`)
clips its own command and corrects its running state with the difference between the applied and
the commanded torque:

    u_cmd[k] = u0 + Cc xc[k] + Dc e[k],   u[k] = clip(u_cmd[k], -torque_limit, torque_limit),
    xc[k+1] = Ac xc[k] + Bc e[k] + Baw (u[k] - u_cmd[k]).

``Baw`` puts the applied torque into an observer (rows B_d: the estimate is propagated with the
torque the plant received) and implements anti-windup of integrators (back-calculation, see
:func:`flexctrl.controllers.lqr.lqg`). While no limit is active u = u_cmd and the correction is
zero, so the LTI form above (closed loop, stability intervals, margins) is unchanged.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from typing import Any, Protocol

import control
import numpy as np

from ..errors import ParameterError

__all__ = ["Controller", "ControllerStep", "LinearController", "LinearControllerState", "Status",
           "check_torque_limit", "tighter_limit"]


class Status(enum.StrEnum):
    """Outcome of a controller step or an MPC solve (a ``str``: ``Status.OK == "ok"``).

    Members: ``OK`` ("ok", the problem was solved as posed); ``SOFTENED`` ("softened", hard output
    limits could not be met and the problem with them made soft was solved); ``INFEASIBLE``
    ("infeasible", the actuator bounds of the first move contradict each other, e.g. the torque
    limit cannot be reached from the previous torque within the rate limit; the torque is a
    fallback); ``SOLVER_FAILED`` ("solver_failed", the QP/NLP solver failed or returned a plan
    outside the torque box; the torque is a fallback). The accompanying ``reason`` text says what
    failed and which fallback produced the torque.
    """

    OK = "ok"
    SOFTENED = "softened"
    INFEASIBLE = "infeasible"
    SOLVER_FAILED = "solver_failed"


@dataclass(frozen=True)
class ControllerStep:
    """One controller step.

    Attributes
    ----------
    u : numpy.ndarray, shape (n_joints,)
        Torques to apply [N m] (within the actuator limit the controller knows).
    state : Any
        The new running state.
    status : Status
        ``Status.OK`` or why not (a ``str`` enum: compares equal to ``"ok"``).
    u_unsaturated : numpy.ndarray or None, shape (n_joints,)
        The command before the controller clipped it to its torque limit [N m] (None: not
        clipped, ``u`` is the command).
    reason : str
        What failed and which fallback produced ``u`` ("" when ``status`` is OK).
    """

    u: np.ndarray
    state: Any
    status: Status = Status.OK
    u_unsaturated: np.ndarray | None = None
    reason: str = ""


def check_torque_limit(limit, n: int, *, name: str = "torque_limit") -> np.ndarray:
    """``limit`` [N m] as n finite values > 0 (a scalar is broadcast); ParameterError naming ``name``."""
    try:
        v = np.asarray(limit, dtype=float)
    except (TypeError, ValueError):
        v = np.array(np.nan)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ParameterError(f"{name} must be a finite torque > 0 [N m] or {n} of them (one per joint), "
                             f"got {limit!r}")
    return v


def tighter_limit(own, given) -> np.ndarray:
    """Element-wise the tighter of two torque limits [N m] (either may be None)."""
    if own is None:
        return np.array(given, float)
    if given is None:
        return np.array(own, float)
    return np.minimum(own, given)


class Controller(Protocol):
    """Interface of every controller (see module docstring)."""

    dt: float
    sensors: tuple[str, ...]
    n_joints: int

    def start(self, y0: np.ndarray, r0: np.ndarray) -> Any:
        """Initial running state from the first measurement (ordered as ``sensors``) and reference."""

    def step(self, state: Any, y: np.ndarray, r: np.ndarray) -> ControllerStep:
        """Torques for measurement ``y`` and reference ``r`` at this sample."""


@dataclass(frozen=True)
class LinearControllerState:
    """Running state of a :class:`LinearController`: its LTI state vector xc."""

    xc: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class LinearController:
    """A discrete-time LTI controller in deviation variables (see module docstring).

    Attributes
    ----------
    name : str
        What it is (e.g. "joint PD", "LQG").
    dt : float
        Sample period [s].
    sensors : tuple of str
        Plant outputs read, in the order of the measurement vector.
    n_joints : int
        Number of torques (and references).
    Ac, Bc, Cc, Dc : numpy.ndarray
        Controller matrices; inputs [y - y0 (len(sensors)); r - r0 (n_joints)].
    y0 : numpy.ndarray, shape (len(sensors),)
        Sensor values at the design point.
    r0 : numpy.ndarray, shape (n_joints,)
        Joint angles of the design point [rad].
    u0 : numpy.ndarray, shape (n_joints,)
        Torque at the design point (holding torque under gravity) [N m].
    xc0 : numpy.ndarray or None, shape (n_c, len(sensors) + n_joints)
        Initial-state matrix X0: ``start(y0, r0)`` returns xc = X0 @ [y - y0; r - r0] in deviation
        variables (e.g. an observer starting at the state that best explains the first
        measurement); zeros if None. An array (not a callable) so the controller pickles and
        compares as data.
    info : dict
        Design data (gains, weights, poles) for reports.
    torque_limit : numpy.ndarray or None, shape (n_joints,)
        Actuator limit |tau_i| <= torque_limit_i [N m] the controller clips its command to (set by
        :meth:`with_torque_limit`); None: no clipping.
    Baw : numpy.ndarray or None, shape (n_c, n_joints)
        Applied-torque correction of the state update (module docstring); None means zeros.
    """

    name: str
    dt: float
    sensors: tuple[str, ...]
    n_joints: int
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    y0: np.ndarray
    r0: np.ndarray
    u0: np.ndarray
    xc0: Any = None
    info: dict = field(default_factory=dict)
    torque_limit: np.ndarray | None = None
    Baw: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt must be a positive sample period in seconds, got {self.dt!r}")
        nc, ni, no = self.Ac.shape[0], len(self.sensors) + self.n_joints, self.n_joints
        shapes = {"Ac": (nc, nc), "Bc": (nc, ni), "Cc": (no, nc), "Dc": (no, ni)}
        for k, s in shapes.items():
            if getattr(self, k).shape != s:
                raise ParameterError(f"LinearController.{k} must have shape {s}, got {getattr(self, k).shape}")
        if self.Baw is not None:
            Baw = np.asarray(self.Baw, float)
            if Baw.shape != (nc, self.n_joints) or not np.all(np.isfinite(Baw)):
                raise ParameterError(f"LinearController.Baw must be finite with shape {(nc, self.n_joints)}, "
                                     f"got {Baw.shape}")
            object.__setattr__(self, "Baw", Baw)
        if self.torque_limit is not None:
            object.__setattr__(self, "torque_limit", check_torque_limit(self.torque_limit, self.n_joints))
        if self.xc0 is not None:
            X0 = np.asarray(self.xc0, float) if not callable(self.xc0) else None
            if X0 is None or X0.shape != (nc, ni) or not np.all(np.isfinite(X0)):
                raise ParameterError(f"LinearController.xc0 must be None or a finite matrix of shape {(nc, ni)} "
                                     f"(xc = xc0 @ [y - y0; r - r0]), got {self.xc0!r:.80}")
            object.__setattr__(self, "xc0", X0)

    def with_torque_limit(self, limit) -> "LinearController":
        """A copy that knows the actuator limit |tau_i| <= limit_i [N m] (scalar or per joint).

        The copy clips its command to the limit (the tighter of ``limit`` and any it already
        has) and updates its state with the clipped torque through ``Baw`` (module docstring).
        """
        lim = check_torque_limit(limit, self.n_joints, name="limit")
        return dataclasses.replace(self, torque_limit=tighter_limit(self.torque_limit, lim))

    def start(self, y0: np.ndarray, r0: np.ndarray) -> LinearControllerState:
        """Initial state: zeros, or ``xc0 @ [y - y0; r - r0]`` (first measurement and reference, as deviations)."""
        if self.xc0 is None:
            return LinearControllerState(np.zeros(self.Ac.shape[0]))
        e = np.concatenate([np.asarray(y0, float) - self.y0, np.asarray(r0, float) - self.r0])
        return LinearControllerState(self.xc0 @ e)

    def step(self, state: LinearControllerState, y: np.ndarray, r: np.ndarray) -> ControllerStep:
        """u_cmd = u0 + Cc xc + Dc e, u = clip(u_cmd), xc+ = Ac xc + Bc e + Baw (u - u_cmd), e = [y - y0; r - r0]."""
        e = np.concatenate([np.asarray(y, float) - self.y0, np.asarray(r, float) - self.r0])
        u_cmd = self.u0 + self.Cc @ state.xc + self.Dc @ e
        xc = self.Ac @ state.xc + self.Bc @ e
        if self.torque_limit is None:
            return ControllerStep(u=u_cmd, state=LinearControllerState(xc))
        u = np.clip(u_cmd, -self.torque_limit, self.torque_limit)
        if self.Baw is not None:
            xc = xc + self.Baw @ (u - u_cmd)
        return ControllerStep(u=u, state=LinearControllerState(xc), u_unsaturated=u_cmd)

    def as_lti(self) -> control.StateSpace:
        """The controller as a discrete python-control system on deviation signals.

        Inputs ``<sensor>`` (deviation from y0) and ``r<i>`` (reference deviation); outputs
        ``tau<i>`` (deviation from u0); sample time ``dt``.
        """
        inputs = list(self.sensors) + [f"r{i + 1}" for i in range(self.n_joints)]
        outputs = [f"tau{i + 1}" for i in range(self.n_joints)]
        states = [f"xc{i}" for i in range(self.Ac.shape[0])]
        return control.ss(self.Ac, self.Bc, self.Cc, self.Dc, self.dt, inputs=inputs, outputs=outputs,
                          states=states or None, name=self.name.replace(" ", "_"))


def sensor_rows(ss: control.StateSpace, sensors) -> np.ndarray:
    """Row indices of the named outputs ``sensors`` of ``ss`` (ParameterError with the valid names)."""
    names = list(ss.output_labels)
    rows = []
    for s in sensors:
        if s not in names:
            raise ParameterError(f"sensor {s!r} is not an output of the model; choose from {names}")
        rows.append(names.index(s))
    return np.array(rows, dtype=int)


def check_measurement(y, sensors) -> np.ndarray:
    """``y`` as a float vector of one value per named sensor (ParameterError naming them if not)."""
    y = np.asarray(y, float).ravel()
    if y.shape != (len(sensors),):
        raise ParameterError(f"measurement must hold {len(sensors)} values ordered as {list(sensors)}, "
                             f"got shape {y.shape}")
    return y


def check_reference(r, names, *, unit: str = "") -> np.ndarray:
    """``r`` as a finite float vector, one value per tracked output ``names`` (a scalar is broadcast)."""
    r = np.asarray(r, float).ravel()
    n = len(names)
    if r.size == 1 and n > 1:
        r = np.full(n, float(r[0]))
    if r.shape != (n,) or not np.all(np.isfinite(r)):
        raise ParameterError(f"reference must be {n} finite values{f' [{unit}]' if unit else ''} for {list(names)}, "
                             f"got {r!r}")
    return r


def project_onto_actuator_limits(u, u_prev, *, torque_limit, torque_rate_limit, dt: float) -> np.ndarray:
    """``u`` [N m] projected onto the actuator set: the rate box |u - u_prev| <= rate dt, then the
    torque box |u| <= torque_limit, which wins where the two conflict (it is the physical one).
    Either limit may be None."""
    if torque_rate_limit is not None:
        d = torque_rate_limit * dt
        u = np.clip(u, u_prev - d, u_prev + d)
    if torque_limit is not None:
        u = np.clip(u, -torque_limit, torque_limit)
    return u
