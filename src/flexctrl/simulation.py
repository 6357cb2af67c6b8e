"""Closed-loop simulation of a sampled controller on a (possibly different) plant, and its metrics.

The controller runs at its period dt with a zero-order hold on its torques. The plant is either

* a :class:`~flexctrl.models.linearize.CoupledModel` (linear, any joint stiffness or mode count):
  propagated exactly over each hold interval by its ZOH discretisation, or
* an :class:`~flexctrl.models.arm.ArmDynamics` (the nonlinear arm): integrated over each hold
  interval by fixed-step RK4 compiled as one CasADi function (or CVODES, rtol 1e-9, on request).

The controller reads only the plant outputs it names (``controller.sensors``), so a controller
designed on a 2-mode model runs unchanged on a 6-mode truth plant with another joint stiffness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import control
import numpy as np

from ._casadi import BufferedFunction
from .errors import ParameterError
from .maneuver import Maneuver
from .models.arm import ArmDynamics, resolve_compile
from .models.linearize import CoupledModel, static_equilibrium

__all__ = ["Maneuver", "SimulationResult", "Metrics", "simulate", "metrics"]


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulationResult:
    """A closed-loop run, sampled at the controller period.

    Attributes
    ----------
    t : numpy.ndarray, shape (N + 1,)
        Sample times [s].
    x : numpy.ndarray, shape (N + 1, n_x)
        Plant states (absolute for the nonlinear plant; deviation from ``plant.x0`` for a linear one).
    y : numpy.ndarray, shape (N + 1, n_y)
        Plant outputs (absolute), named by ``output_names``.
    u : numpy.ndarray, shape (N, n_joints)
        Torques applied over each hold interval [N m] (after any actuator limit).
    u_command : numpy.ndarray, shape (N, n_joints)
        Torques the controller asked for [N m].
    reference : numpy.ndarray, shape (N + 1, n_joints)
        Joint reference fed to the controller (shaped, if a shaper was given) [rad].
    status : tuple of str
        The controller's status at each step ("ok" or the solver's reason).
    output_names : tuple of str
    dt : float
        Controller period [s].
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    u_command: np.ndarray
    reference: np.ndarray
    status: tuple[str, ...]
    output_names: tuple[str, ...]
    dt: float
    torque_limit: np.ndarray | None = None

    def output(self, name: str) -> np.ndarray:
        """The time series of output ``name``, shape (N + 1,)."""
        if name not in self.output_names:
            raise ParameterError(f"no output {name!r}; outputs are {list(self.output_names)}")
        return self.y[:, self.output_names.index(name)]


class _LinearPlant:
    def __init__(self, plant: CoupledModel, dt: float):
        d = control.c2d(plant.ss, dt, method="zoh")
        self.Ad, self.Bd, self.C = np.asarray(d.A), np.asarray(d.B), np.asarray(plant.ss.C)
        self.x0, self.u0, self.y0 = np.asarray(plant.x0), np.asarray(plant.u0), np.asarray(plant.y0)
        self.names = tuple(plant.ss.output_labels)
        self.n = plant.ss.ninputs

    def initial(self, theta):
        x = np.zeros(self.Ad.shape[0])
        x[: self.n] = np.asarray(theta) - self.x0[: self.n]
        return x

    def output(self, x):
        return self.y0 + self.C @ x

    def advance(self, x, u):
        return self.Ad @ x + self.Bd @ (u - self.u0)


#: RK4 substeps from which compiling the right-hand side (~0.5 s, once per structure and process)
#: pays for itself: the compiled step saves ~40 us per substep on the two-link, three-mode arm
_COMPILE_PAYS_OFF = 10_000


def _compile_pays(compile, plant: ArmDynamics, n_substeps: int) -> bool:
    if compile != "auto":
        return resolve_compile(compile)
    if plant.symbolic.forward_dynamics_is_compiled:
        return True
    return n_substeps >= _COMPILE_PAYS_OFF and resolve_compile("auto")


class _NonlinearPlant:
    def __init__(self, plant: ArmDynamics, dt: float, integrator: str, compile, n_steps: int):
        self.dyn = plant
        # Classic RK4 with substeps h <= 0.25 / omega_max (fastest constrained mode): well inside
        # RK4's stability interval and accurate to ~1e-6 per period of that mode.
        w_max = max(float(np.max(w)) for w in plant.modal_frequencies)
        n_sub = max(1, int(math.ceil(dt * w_max / 0.25)))
        self.compiled = integrator == "rk4" and _compile_pays(compile, plant, n_steps * n_sub)
        if self.compiled:
            # the structure's right-hand side compiled to C once per process, called from an MX
            # graph with this arm's parameters (faster than CasADi's interpreter on the SX step)
            x, u = ca.MX.sym("x", plant.n_x), ca.MX.sym("u", plant.n_links)
            fc, p = plant.symbolic.compiled_forward_dynamics, ca.DM(plant.parameters)

            def f(xv, uv):
                return fc(xv, uv, p)
        else:
            x, u = ca.SX.sym("x", plant.n_x), ca.SX.sym("u", plant.n_links)
            f = plant.forward_dynamics
        if integrator == "cvodes":
            ode = {"x": x, "p": u, "ode": f(x, u)}
            F = ca.integrator("plant", "cvodes", ode, 0.0, dt, {"abstol": 1e-10, "reltol": 1e-9})
            self.step = lambda xk, uk: F(x0=xk, p=uk)["xf"]
        else:
            h = dt / n_sub
            xk = x
            for _ in range(n_sub):
                k1 = f(xk, u)
                k2 = f(xk + h / 2 * k1, u)
                k3 = f(xk + h / 2 * k2, u)
                k4 = f(xk + h * k3, u)
                xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            self.step = BufferedFunction(ca.Function("plant_step", [x, u], [ca.densify(xk)]))
            self.n_sub = n_sub
        self.names = tuple(plant.output_names)
        self.n = plant.n_links
        self._outputs = BufferedFunction(plant.outputs)

    def initial(self, theta):
        delta, _ = static_equilibrium(self.dyn, np.asarray(theta, float))
        return np.concatenate([theta, delta, np.zeros(self.dyn.n_q)])

    def output(self, x):
        return self._outputs(x)

    def advance(self, x, u):
        return np.asarray(self.step(x, u)).ravel()


def simulate(controller, plant, *, t_final: float, reference: Callable[[float], np.ndarray],
             x0=None, shaper=None, torque_limit=None, integrator: str = "rk4",
             compile="auto") -> SimulationResult:
    """Run ``controller`` on ``plant`` for ``t_final`` seconds.

    Parameters
    ----------
    controller : Controller
        Any flexctrl controller (``dt``, ``sensors``, ``start``, ``step``).
    plant : CoupledModel or ArmDynamics
        Linear (exact ZOH propagation) or nonlinear (CVODES) plant; its outputs must include the
        controller's sensors.
    t_final : float
        Duration [s].
    reference : callable
        t [s] -> joint-angle reference [rad], shape (n_joints,), e.g. a :class:`Maneuver`.
    x0 : array_like, optional
        Initial plant state; default: at rest at ``reference(0)`` (statically deflected under gravity).
    shaper : InputShaper, optional
        Shapes the reference (applied to each joint's reference) before the controller sees it.
    torque_limit : float or array_like, optional
        Actuator saturation |tau_i| <= limit [N m]; commands beyond it are clipped and counted.
    integrator : {"rk4", "cvodes"}
        Nonlinear plant only: fixed-step RK4 with substeps h <= 0.25 / omega_max (fast), or
        CVODES with rtol 1e-9 (slow, for reference runs).
    compile : bool or "auto"
        Nonlinear plant with RK4 only: evaluate the right-hand side compiled to C
        (:attr:`~flexctrl.models.arm.ArmSymbolic.compiled_forward_dynamics`, built once per arm
        structure and process, ~0.5 s) instead of CasADi's interpreter (~3x faster per step).
        "auto": compiled if this process has compiled the structure already, or if a C compiler
        is on PATH and the run has at least 10,000 RK4 substeps (where compiling pays for itself).
        Same arithmetic, so results agree to rounding.

    Returns
    -------
    SimulationResult
    """
    if not (math.isfinite(t_final) and t_final > 0):
        raise ParameterError(f"t_final must be a positive duration in seconds, got {t_final!r}")
    dt = float(controller.dt)
    resolve_compile(compile)  # rejects anything but True, False and "auto"
    if compile is True and not (isinstance(plant, ArmDynamics) and integrator == "rk4"):
        raise ParameterError("compile=True applies to a nonlinear plant (ArmDynamics) with integrator='rk4'; "
                             "drop it (or pass 'auto') for this plant")
    if isinstance(plant, CoupledModel):
        P = _LinearPlant(plant, dt)
    elif isinstance(plant, ArmDynamics):
        if integrator not in ("rk4", "cvodes"):
            raise ParameterError(f"integrator must be 'rk4' or 'cvodes', got {integrator!r}")
        P = _NonlinearPlant(plant, dt, integrator, compile, int(round(t_final / dt)))
    else:
        raise ParameterError(f"plant must be a CoupledModel or ArmDynamics, got {type(plant).__name__}")
    if P.n != controller.n_joints:
        raise ParameterError(f"controller drives {controller.n_joints} joints, the plant has {P.n}")
    missing = [s for s in controller.sensors if s not in P.names]
    if missing:
        raise ParameterError(f"the plant has no output(s) {missing}; its outputs are {list(P.names)}")
    rows = np.array([P.names.index(s) for s in controller.sensors], dtype=int)
    N = int(round(t_final / dt))
    t = dt * np.arange(N + 1)
    r = np.array([np.broadcast_to(np.asarray(reference(tk), float), (P.n,)) for tk in t])
    if shaper is not None:
        r = np.column_stack([shaper.shape(t, r[:, i]) for i in range(P.n)])
    lim = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (P.n,))
    if lim is not None and np.any(~(lim > 0)):
        raise ParameterError(f"torque_limit must be > 0 N m, got {torque_limit!r}")
    x = P.initial(r[0]) if x0 is None else np.asarray(x0, float)
    X = np.empty((N + 1, x.size))
    Y = np.empty((N + 1, len(P.names)))
    U = np.empty((N, P.n))
    Uc = np.empty((N, P.n))
    status = []
    X[0] = x
    Y[0] = P.output(x)
    state = controller.start(Y[0, rows], r[0])
    for k in range(N):
        out = controller.step(state, Y[k, rows], r[k])
        state = out.state
        uc = np.asarray(out.u, float)
        u = uc if lim is None else np.clip(uc, -lim, lim)
        status.append(out.status)
        Uc[k], U[k] = uc, u
        x = P.advance(x, u)
        X[k + 1] = x
        Y[k + 1] = P.output(x)
    return SimulationResult(t=t, x=X, y=Y, u=U, u_command=Uc, reference=r, status=tuple(status),
                            output_names=P.names, dt=dt, torque_limit=None if lim is None else lim.copy())


@dataclass(frozen=True, kw_only=True)
class Metrics:
    """Performance figures of one run (per joint where it says so).

    Attributes
    ----------
    settling_time : tuple of float
        [s] last time each joint angle is outside goal +/- ``band`` x |move| (nan if never inside).
    overshoot : tuple of float
        [-] max excursion past the goal over |move| (0 if none).
    residual_vibration : float
        [m] RMS of the tip deflections of all links after ``t_move``.
    tip_error_rms, tip_error_peak : float
        [m] end-effector distance from its final rest position after ``t_move`` (RMS, peak).
    peak_torque : tuple of float
        [N m] max |tau_i|.
    torque_violations : int
        Steps whose commanded torque exceeded the actuator limit.
    failed_steps : int
        Steps whose controller status was not "ok".
    """

    settling_time: tuple
    overshoot: tuple
    residual_vibration: float
    tip_error_rms: float
    tip_error_peak: float
    peak_torque: tuple
    torque_violations: int
    failed_steps: int

    def as_dict(self) -> dict:
        """Plain-Python dictionary (for JSON)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def metrics(result: SimulationResult, *, goal, t_move: float, band: float = 0.02) -> Metrics:
    """Performance figures of ``result`` for a move to joint angles ``goal`` ending at ``t_move`` [s]."""
    goal = np.atleast_1d(np.asarray(goal, float))
    n = goal.size
    theta = np.column_stack([result.output(f"theta{i + 1}") for i in range(n)])
    start = theta[0]
    move = np.where(np.abs(goal - start) > 1e-12, np.abs(goal - start), 1.0)
    settle, over = [], []
    for i in range(n):
        err = np.abs(theta[:, i] - goal[i])
        outside = np.flatnonzero(err > band * move[i])
        settle.append(float(result.t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < result.t.size
                      else (float("nan") if outside.size else 0.0))
        sgn = np.sign(goal[i] - start[i]) or 1.0
        over.append(float(max(0.0, np.max(sgn * (theta[:, i] - goal[i])) / move[i])))
    after = result.t >= t_move
    tips = [f"tip_deflection{i + 1}" for i in range(n) if f"tip_deflection{i + 1}" in result.output_names]
    resid = float(np.sqrt(np.mean(np.column_stack([result.output(s) for s in tips])[after] ** 2))) if tips else 0.0
    if "ee_x" in result.output_names:
        ee = np.column_stack([result.output("ee_x"), result.output("ee_y")])
        d = np.linalg.norm(ee[after] - ee[-1], axis=1)
        e_rms, e_peak = float(np.sqrt(np.mean(d**2))), float(np.max(d))
    else:
        e_rms = e_peak = float("nan")
    lim = result.torque_limit
    viol = 0 if lim is None else int(np.sum(np.any(np.abs(result.u_command) > lim * (1 + 1e-9), axis=1)))
    return Metrics(settling_time=tuple(settle), overshoot=tuple(over), residual_vibration=resid,
                   tip_error_rms=e_rms, tip_error_peak=e_peak,
                   peak_torque=tuple(float(v) for v in np.max(np.abs(result.u), axis=0)),
                   torque_violations=viol, failed_steps=sum(s != "ok" for s in result.status))
