"""Closed-loop simulation of a sampled controller on a (possibly different) plant.

The controller runs at its period dt with a zero-order hold on its torques. The plant is either

* a :class:`~flexctrl.models.linearize.CoupledModel` (linear, any joint stiffness or mode count):
  propagated exactly over each hold interval by its ZOH discretisation, or
* an :class:`~flexctrl.models.arm.ArmDynamics` (the nonlinear arm): integrated over each hold
  interval by fixed-step RK4 compiled as one CasADi function (or CVODES, rtol 1e-9, on request).

The controller reads only the plant outputs it names (``controller.sensors``), so a controller
designed on a 2-mode model runs unchanged on a 6-mode truth plant with another joint stiffness.

Conventions (docs/metrics.md):

* computation delay ``delay`` = d whole samples: the torque applied over [t_k, t_k+1) is the
  command computed from y[k - d], u_applied[k] = u_command[k - d]; for k < d the loop is taken to
  have been at rest before t = 0, so the buffer holds the first command u_command[0];
* divergence: the run stops at the first sample whose state is not finite, whose tip deflection
  exceeds its link's length (|w_j(l_j)| > l_j), or whose joint rate exceeds
  :data:`JOINT_RATE_BOUND`; the result is marked ``diverged`` and holds the samples up to and
  including that one.

The metrics (:class:`Metrics`, :func:`metrics`) are defined in :mod:`flexctrl.performance` and
re-exported here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from ._casadi import BufferedFunction
from .errors import ParameterError
from .integrators import MAX_UNROLLED_SUBSTEPS, resolve_compile, rk4
from .maneuver import Maneuver
from .performance import Metrics, metrics
from .models.arm import ArmDynamics
from .models.discretize import check_delay, zoh
from .models.linearize import CoupledModel, static_equilibrium

__all__ = ["Maneuver", "SimulationResult", "Metrics", "simulate", "metrics", "rk4_substeps", "JOINT_RATE_BOUND",
           "MAX_RK4_SUBSTEPS", "MAX_UNROLLED_SUBSTEPS", "MAX_RESULT_BYTES"]

#: [rad/s] a joint rate beyond which a run counts as diverged (~160 revolutions per second at the
#: link: no geared flexible-arm actuator gets near it; a sampled loop that is blowing up passes it)
JOINT_RATE_BOUND = 1.0e3
#: RK4 substeps (over the whole run) above which ``simulate`` refuses a nonlinear run up front:
#: ~ minutes of compiled evaluation on the two-link arm, hours interpreted
MAX_RK4_SUBSTEPS = 20_000_000
# MAX_UNROLLED_SUBSTEPS (re-exported from flexctrl.integrators): RK4 substeps unrolled into one
# CasADi graph; a sample needing more runs that block repeatedly (CasADi ``mapaccum``), so neither
# the graph nor its construction time grows with dt omega_max
#: [bytes] memory of the result arrays (t, x, y, u, u_command, reference) above which ``simulate``
#: refuses a run before allocating anything (1 GiB)
MAX_RESULT_BYTES = 1 << 30


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulationResult:
    """A closed-loop run, sampled at the controller period.

    With N the number of hold intervals simulated (``round(t_final / dt)``, fewer if the run
    diverged and stopped):

    Attributes
    ----------
    t : numpy.ndarray, shape (N + 1,)
        Sample times [s].
    x : numpy.ndarray, shape (N + 1, n_x)
        Plant states (absolute for the nonlinear plant; deviation from ``plant.x0`` for a linear one).
    y : numpy.ndarray, shape (N + 1, n_y)
        Plant outputs (absolute), named by ``output_names``.
    u : numpy.ndarray, shape (N, n_joints)
        Torques applied over each hold interval [N m] (after any actuator limit and the delay).
    u_command : numpy.ndarray, shape (N, n_joints)
        Torques the controller asked for at each sample, before any limit [N m] (its
        ``u_unsaturated`` if its step reports one).
    reference : numpy.ndarray, shape (N + 1, n_joints)
        Joint reference fed to the controller (shaped, if a shaper was given) [rad].
    status : tuple of str
        The controller's status at each step ("ok" or the solver's reason).
    output_names : tuple of str
    dt : float
        Controller period [s].
    torque_limit : numpy.ndarray or None, shape (n_joints,)
        Actuator limit [N m], None if unlimited.
    delay : int
        Computation delay [samples] (see module docstring).
    diverged : bool
        The run stopped on divergence (module docstring); the arrays end at the offending sample.
    diverged_at : float or None
        [s] time of that sample, None if the run did not diverge.
    divergence : str or None
        Which bound was crossed, None if the run did not diverge.
    static_output : callable or None
        theta [rad], shape (n_joints,) -> plant outputs y (absolute, shape (n_y,)) at rest in static
        equilibrium at joint angles theta (gravity sag as the plant model computes it); used for
        :attr:`Metrics.ee_error`.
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
    delay: int = 0
    diverged: bool = False
    diverged_at: float | None = None
    divergence: str | None = None
    static_output: Callable[[np.ndarray], np.ndarray] | None = None

    def output(self, name: str) -> np.ndarray:
        """The time series of output ``name``, shape (N + 1,)."""
        if name not in self.output_names:
            raise ParameterError(f"no output {name!r}; outputs are {list(self.output_names)}")
        return self.y[:, self.output_names.index(name)]


class _LinearPlant:
    def __init__(self, plant: CoupledModel, dt: float):
        d = zoh(plant.ss, dt)
        self.Ad, self.Bd, self.C = np.asarray(d.A), np.asarray(d.B), np.asarray(plant.ss.C)
        self.x0, self.u0, self.y0 = np.asarray(plant.x0), np.asarray(plant.u0), np.asarray(plant.y0)
        self.stiffness = np.asarray(plant.K)  # d2V/dq2, (n_q, n_q)
        self.names = tuple(plant.ss.output_labels)
        self.n = plant.ss.ninputs
        self.lengths = [] if plant.arm is None else [link.length for link in plant.arm.links]

    def _static_deviation(self, theta) -> np.ndarray:
        """Deviation state at rest with joint angles theta: K_dd ddelta = -K_dtheta dtheta (K the
        stiffness matrix; no torque on the modal rows, B being the identity on the joint angles)."""
        n, stiffness = self.n, self.stiffness
        dth = np.asarray(theta, float) - self.x0[:n]
        dq = np.concatenate([dth, -np.linalg.solve(stiffness[n:, n:], stiffness[n:, :n] @ dth)])
        return np.concatenate([dq, np.zeros_like(dq)])

    def initial(self, theta):
        return self._static_deviation(theta)

    def static_output(self, theta):
        return self.output(self._static_deviation(theta))

    def output(self, x):
        return self.y0 + self.C @ x

    def advance(self, x, u):
        return self.Ad @ x + self.Bd @ (u - self.u0)


#: RK4 substeps from which compiling the right-hand side (~0.4 s, once per structure and process)
#: pays for itself: the compiled step saves ~40 us per substep on the two-link, three-mode arm
_COMPILE_PAYS_OFF = 10_000


def _compile_pays(compile, plant: ArmDynamics, n_substeps: int) -> bool:
    if compile != "auto":
        return resolve_compile(compile)
    if plant.symbolic.forward_dynamics_is_compiled:
        return True
    return n_substeps >= _COMPILE_PAYS_OFF and resolve_compile("auto")


def rk4_substeps(dt: float, plant: ArmDynamics) -> tuple[int, int]:
    """(blocks, substeps per block) of the RK4 plant step over one period ``dt`` [s].

    At least ceil(dt omega_max / 0.25) substeps (omega_max the fastest constrained mode [rad/s]), as
    ``blocks`` repetitions of at most :data:`MAX_UNROLLED_SUBSTEPS` unrolled ones.
    """
    w_max = max(float(np.max(w)) for w in plant.modal_frequencies)
    need = max(1, int(math.ceil(dt * w_max / 0.25)))
    blocks = -(-need // MAX_UNROLLED_SUBSTEPS)
    return blocks, -(-need // blocks)


class _NonlinearPlant:
    def __init__(self, plant: ArmDynamics, dt: float, integrator: str, compile, n_steps: int):
        self.dyn = plant
        # Classic RK4 with substeps h <= 0.25 / omega_max (fastest constrained mode): well inside
        # RK4's stability interval and accurate to ~1e-6 per period of that mode.
        blocks, per_block = rk4_substeps(dt, plant)
        self.n_sub = blocks * per_block
        self.compiled = integrator == "rk4" and _compile_pays(compile, plant, n_steps * self.n_sub)
        if integrator == "cvodes":
            x, u = ca.SX.sym("x", plant.n_x), ca.SX.sym("u", plant.n_links)
            ode = {"x": x, "p": u, "ode": plant.forward_dynamics(x, u)}
            F = ca.integrator("plant", "cvodes", ode, 0.0, dt, {"abstol": 1e-10, "reltol": 1e-9})
            self.step = lambda xk, uk: F(x0=xk, p=uk)["xf"]
        else:
            if self.compiled:
                # the structure's right-hand side compiled to C once per process, called from an MX
                # graph with this arm's parameters (faster than CasADi's interpreter on the SX step)
                x, u = ca.MX.sym("x", plant.n_x), ca.MX.sym("u", plant.n_links)
                fc, p = plant.symbolic.compiled_forward_dynamics, ca.DM(plant.parameters)
                f = ca.Function("forward_dynamics", [x, u], [fc(x, u, p)], ["x", "u"], ["xdot"])
            else:
                f = plant.forward_dynamics
            self.step = BufferedFunction(rk4(f, dt, substeps=self.n_sub, max_unrolled=MAX_UNROLLED_SUBSTEPS,
                                             graph="mx" if self.compiled else "sx", name="plant_step"))
        self.names = tuple(plant.output_names)
        self.n = plant.n_links
        self.lengths = [link.length for link in plant.arm.links]
        self._outputs = BufferedFunction(plant.outputs)

    def initial(self, theta):
        delta, _ = static_equilibrium(self.dyn, np.asarray(theta, float))
        return np.concatenate([theta, delta, np.zeros(self.dyn.n_q)])

    def static_output(self, theta):
        return self.output(self.initial(np.asarray(theta, float)))

    def output(self, x):
        return np.asarray(self._outputs(x)).ravel()

    def advance(self, x, u):
        return np.asarray(self.step(x, u)).ravel()


def _check_run_size(plant, dt: float, t_final: float, integrator: str, n_joints: int, preview: int) -> int:
    """N = round(t_final / dt), refused (ParameterError) above the memory and RK4-work bounds."""
    if not (math.isfinite(t_final) and t_final >= dt * (1 - 1e-9)):
        raise ParameterError(f"t_final must be a duration of at least one sample period dt={dt:g} s, got {t_final!r}")
    N = int(round(t_final / dt))
    if isinstance(plant, CoupledModel):
        n_x, n_y = plant.ss.nstates, plant.ss.noutputs
    else:
        n_x, n_y = plant.n_x, len(plant.output_names)
    n_bytes = 8 * ((N + 1) * (1 + n_x + n_y) + (N + 1 + preview) * n_joints + 2 * N * n_joints)
    if n_bytes > MAX_RESULT_BYTES:
        raise ParameterError(f"t_final / dt = {t_final:g} / {dt:g} = {N} samples would need {n_bytes / 2**30:.2f} GiB "
                             f"of result arrays, above the limit {MAX_RESULT_BYTES / 2**30:g} GiB; shorten t_final")
    if isinstance(plant, ArmDynamics) and integrator == "rk4":
        blocks, per_block = rk4_substeps(dt, plant)
        total = N * blocks * per_block
        if total > MAX_RK4_SUBSTEPS:
            w_max = max(float(np.max(w)) for w in plant.modal_frequencies)
            raise ParameterError(
                f"dt={dt:g} s with the fastest mode omega_max={w_max:.6g} rad/s ({w_max / (2 * math.pi):.6g} Hz) needs "
                f"{blocks * per_block} RK4 substeps per sample, {total} over t_final={t_final:g} s, above the limit "
                f"{MAX_RK4_SUBSTEPS}; shorten t_final or dt, use fewer modes (n_modes), a linear plant "
                "(coupled_model) or integrator='cvodes'")
    return N


def _reference_samples(reference, shaper, t, n: int) -> np.ndarray:
    r = np.array([np.broadcast_to(np.asarray(reference(tk), float), (n,)) for tk in t])
    if shaper is not None:
        r = np.column_stack([shaper.shape(t, r[:, i]) for i in range(n)])
    return r


class _Bounds:
    """The divergence test of the module docstring on one sample (x, y)."""

    def __init__(self, names, lengths, n: int):
        self.tips = [(names.index(f"tip_deflection{j + 1}"), L) for j, L in enumerate(lengths)
                     if f"tip_deflection{j + 1}" in names]
        self.rates = [names.index(f"theta{i + 1}_dot") for i in range(n) if f"theta{i + 1}_dot" in names]

    def violated(self, x, y) -> str | None:
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            return "the state is not finite"
        for j, (row, L) in enumerate(self.tips):
            if abs(y[row]) > L:
                return f"tip deflection of link {j + 1} {y[row]:.3g} m beyond its length {L:g} m"
        for i, row in enumerate(self.rates):
            if abs(y[row]) > JOINT_RATE_BOUND:
                return f"rate of joint {i + 1} {y[row]:.3g} rad/s beyond {JOINT_RATE_BOUND:g} rad/s"
        return None


def _build_plant(plant, dt: float, integrator: str, compile, N: int):
    resolve_compile(compile)  # rejects anything but True, False and "auto"
    if compile is True and not (isinstance(plant, ArmDynamics) and integrator == "rk4"):
        raise ParameterError("compile=True applies to a nonlinear plant (ArmDynamics) with integrator='rk4'; "
                             "drop it (or pass 'auto') for this plant")
    if isinstance(plant, CoupledModel):
        return _LinearPlant(plant, dt)
    return _NonlinearPlant(plant, dt, integrator, compile, N)


def simulate(controller, plant, *, t_final: float, reference: Callable[[float], np.ndarray],
             x0=None, shaper=None, torque_limit=None, delay: int = 0, integrator: str = "rk4",
             compile="auto") -> SimulationResult:
    """Run ``controller`` on ``plant`` for ``t_final`` seconds.

    Parameters
    ----------
    controller : Controller
        Any flexctrl controller (``dt``, ``sensors``, ``start``, ``step``). If it has
        ``preview_steps`` = p > 0, each step receives the reference at samples k .. k + p, shape
        (p + 1, n_joints) (sampled beyond ``t_final`` from ``reference`` and ``shaper`` as needed);
        ``start`` still receives r[0].
    plant : CoupledModel or ArmDynamics
        Linear (exact ZOH propagation) or nonlinear (RK4 or CVODES) plant; its outputs must include
        the controller's sensors.
    t_final : float
        Duration [s], at least one period; N = round(t_final / dt) samples, refused if the result
        arrays would exceed :data:`MAX_RESULT_BYTES`.
    reference : callable
        t [s] -> joint-angle reference [rad], shape (n_joints,), e.g. a :class:`Maneuver`.
    x0 : array_like, optional
        Initial plant state; default: at rest at ``reference(0)`` in static equilibrium (deflected
        under gravity; for a linear plant, by its own static equations).
    shaper : InputShaper, optional
        Shapes the reference (applied to each joint's reference) before the controller sees it.
    torque_limit : float or array_like, optional
        Actuator saturation |tau_i| <= limit [N m]. Applied torques are clipped; a controller with
        a ``with_torque_limit(limit)`` method is replaced by ``controller.with_torque_limit(limit)``
        so that it sees (and its observer and integrators are updated with) the torque applied.
    delay : int
        Computation delay [samples] between measurement and applied torque (module docstring):
        u_applied[k] = u_command[k - delay], u_command[0] before the first command arrives.
    integrator : {"rk4", "cvodes"}
        Nonlinear plant only: fixed-step RK4 with substeps h <= 0.25 / omega_max (fast; at most
        :data:`MAX_UNROLLED_SUBSTEPS` unrolled, runs above :data:`MAX_RK4_SUBSTEPS` substeps
        refused), or CVODES with rtol 1e-9 (slow, for reference runs).
    compile : bool or "auto"
        Nonlinear plant with RK4 only: evaluate the right-hand side compiled to C
        (:attr:`~flexctrl.models.arm.ArmSymbolic.compiled_forward_dynamics`, built once per arm
        structure and process, ~0.4 s) instead of CasADi's interpreter (~3x faster per step).
        "auto": compiled if this process has compiled the structure already, or if a C compiler
        is on PATH and the run has at least 10,000 RK4 substeps (where compiling pays for itself).
        Same arithmetic, so results agree to rounding.

    Returns
    -------
    SimulationResult
        Stopped early and marked ``diverged`` if the state leaves the bounds of the module docstring.
    """
    if not (isinstance(t_final, (int, float, np.floating, np.integer)) and math.isfinite(t_final) and t_final > 0):
        raise ParameterError(f"t_final must be a positive duration in seconds, got {t_final!r}")
    # the one delay check (shared with the loop analysis); imported here because the robustness
    # package imports this module at load time

    dt = float(controller.dt)
    delay = check_delay(delay)
    if not isinstance(plant, (CoupledModel, ArmDynamics)):
        raise ParameterError(f"plant must be a CoupledModel or ArmDynamics, got {type(plant).__name__}")
    if isinstance(plant, ArmDynamics) and integrator not in ("rk4", "cvodes"):
        raise ParameterError(f"integrator must be 'rk4' or 'cvodes', got {integrator!r}")
    preview = getattr(controller, "preview_steps", 0) or 0
    if isinstance(preview, bool) or not isinstance(preview, (int, np.integer)) or preview < 0:
        raise ParameterError(f"controller.preview_steps must be a whole number of samples >= 0, got {preview!r}")
    n = controller.n_joints
    N = _check_run_size(plant, dt, float(t_final), integrator, n, int(preview))
    P = _build_plant(plant, dt, integrator, compile, N)
    if P.n != n:
        raise ParameterError(f"controller drives {n} joints, the plant has {P.n}")
    missing = [s for s in controller.sensors if s not in P.names]
    if missing:
        raise ParameterError(f"the plant has no output(s) {missing}; its outputs are {list(P.names)}")
    lim = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (n,)).copy()
    if lim is not None and np.any(~(lim > 0)):
        raise ParameterError(f"torque_limit must be > 0 N m, got {torque_limit!r}")
    if lim is not None and hasattr(controller, "with_torque_limit"):
        controller = controller.with_torque_limit(lim)
    r_ext = _reference_samples(reference, shaper, dt * np.arange(N + 1 + preview), n)
    x = P.initial(r_ext[0]) if x0 is None else np.asarray(x0, float)
    return _run(controller, P, x, r_ext, N, dt, lim, delay, int(preview))


def _run(controller, P, x, r_ext, N: int, dt: float, lim, delay: int, preview: int) -> SimulationResult:
    """The sampled loop of :func:`simulate` (stops at the first sample out of bounds)."""
    n = P.n
    rows = np.array([P.names.index(s) for s in controller.sensors], dtype=int)
    bounds = _Bounds(P.names, P.lengths, n)
    X, Y = np.empty((N + 1, x.size)), np.empty((N + 1, len(P.names)))
    U, Uc = np.empty((N, n)), np.empty((N, n))
    status, pending = [], deque()
    X[0], Y[0] = x, P.output(x)
    state = controller.start(Y[0, rows], r_ext[0])
    stop = N
    reason = bounds.violated(X[0], Y[0])
    for k in range(N if reason is None else 0):
        out = controller.step(state, Y[k, rows], r_ext[k:k + preview + 1] if preview else r_ext[k])
        state = out.state
        cmd = np.asarray(out.u, float)
        u_now = cmd if lim is None else np.clip(cmd, -lim, lim)
        if delay:
            if not pending:  # at rest before t = 0: the first command is held until it is due
                pending.extend([u_now] * delay)
            pending.append(u_now)
            u_now = pending.popleft()
        status.append(out.status)
        unsat = getattr(out, "u_unsaturated", None)  # None: the controller did not clip
        Uc[k], U[k] = (cmd if unsat is None else np.asarray(unsat, float)), u_now
        x = P.advance(x, u_now)
        X[k + 1], Y[k + 1] = x, P.output(x)
        reason = bounds.violated(X[k + 1], Y[k + 1])
        if reason is not None:
            stop = k + 1
            break
    t = dt * np.arange(stop + 1)
    diverged = reason is not None
    return SimulationResult(t=t, x=X[:stop + 1], y=Y[:stop + 1], u=U[:stop], u_command=Uc[:stop],
                            reference=r_ext[:stop + 1].copy(), status=tuple(status), output_names=P.names, dt=dt,
                            torque_limit=lim, delay=delay, diverged=diverged,
                            diverged_at=float(t[-1]) if diverged else None, divergence=reason,
                            static_output=P.static_output)
