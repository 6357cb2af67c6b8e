"""Loop analysis of a sampled linear controller on a linear plant: margins, disk margins, Ms, Mt.

Convention (DESIGN 4.1, the same sampled loop as :func:`flexctrl.robustness.closed_loop.closed_loop`):
the plant is discretised with a zero-order hold at the controller's period dt; ``delay`` whole
samples of computation delay sit at the plant input as buffers
(:func:`flexctrl.robustness.closed_loop.delay_augmented`). Every transfer function below is at
the **plant input** (the actuator torques), in the negative-feedback convention:

* ``L(z) = -K(z) P_d(z)`` (n x n), with ``K`` the controller's feedback part (sensors to torques)
  and ``P_d`` the sampled plant (torques to sensors, delay included): a signal v injected at the
  plant inputs returns as the controller's torques w = -L v. The loop is closed with I + L.
* ``S = (I + L)^-1`` (input disturbance to plant input), ``T = L (I + L)^-1 = I - S``.
* ``L_i``: the loop broken at plant input i alone, the other loops closed
  (:func:`flexctrl.robustness.evaluate.loop_at_input`); its classical margins are those of
  ``k L_i`` crossing -1 (gain factor k) and of ``e^{-j phi} L_i`` crossing -1 (phase phi).

A delay of d samples multiplies every SISO loop by z^-d (the delay is the same in every channel,
so it commutes with the controller): the gain crossover stays put and the phase margin drops by
exactly omega_c d dt.

Frequencies: omega in rad/s on [0, pi/dt] (the sampled response is periodic beyond Nyquist);
results in Hz (f = omega / 2 pi) where the field name says ``_hz``.

Why no transfer functions: the loops have 10-50 states and a rigid-body Jordan block at z = 1; the
coefficients of a transfer function lose every digit at those orders. Responses are
C (zI - A)^-1 B + D by direct batched LU solves on A itself (see :mod:`flexctrl.robustness.evaluate`).

python-control's :func:`control.disk_margins` is used for the per-loop (SISO) disk margins, on
this module's mode-refined grid. The multivariable disk margin is computed here: its MIMO form in
python-control needs slycot's ``ab13md`` (not a dependency of flexctrl); the same quantity, the
D-scaled upper bound of the structured singular value mu of S - I/2 for n independent complex
scalar perturbations (one per actuator), is computed by minimising sigma_max(D M D^-1) over
positive diagonal D (a convex problem in log D; the bound equals mu for up to 3 actuators).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.optimize

from ..controllers.base import LinearController, sensor_rows
from ..errors import ParameterError
from ..models.discretize import zoh
from ..models.linearize import CoupledModel
from .closed_loop import closed_loop_matrix, delay_augmented
from .evaluate import loop_at_input
from .frequency import (LIGHT_DAMPING, _balanced_norm, _continuous_poles, frequency_grid, response,  # noqa: F401
                        structured_singular_value)

__all__ = ["LoopAnalysis", "LoopFrequencyResponse", "frequency_grid", "loop_analysis", "response",
           "structured_singular_value"]

def _disk_equivalents(alpha: float):
    """Symmetric (skew 0) disk: gain margin [dB] (2 + a)/(2 - a) and phase margin [deg] 2 atan(a/2)."""
    gm = math.inf if alpha >= 2 else 20.0 * math.log10((2.0 + alpha) / (2.0 - alpha))
    return gm, math.degrees(2.0 * math.atan(alpha / 2.0))


@dataclass(frozen=True, kw_only=True, eq=False)
class LoopFrequencyResponse:
    """L, S and T at the plant input on a frequency grid.

    Attributes
    ----------
    omega : numpy.ndarray, shape (n_w,)
        Frequencies [rad/s].
    L, S, T : numpy.ndarray, shape (n_w, n, n), complex
        Loop gain, sensitivity and complementary sensitivity at z = exp(j omega dt).
    """

    omega: np.ndarray
    L: np.ndarray
    S: np.ndarray
    T: np.ndarray

    @property
    def frequency_hz(self) -> np.ndarray:
        """omega / 2 pi [Hz]."""
        return self.omega / (2.0 * math.pi)

    def singular_values(self, which: str) -> np.ndarray:
        """Singular values of ``which`` ("L", "S" or "T"), shape (n_w, n), descending."""
        if which not in ("L", "S", "T"):
            raise ParameterError(f"which must be 'L', 'S' or 'T', got {which!r}")
        return np.linalg.svd(getattr(self, which), compute_uv=False)


@dataclass(frozen=True, kw_only=True, eq=False)
class LoopAnalysis:
    """Margins and frequency-response peaks of a sampled loop at the plant input (module docstring).

    Every margin of an unstable loop is NaN (``stable`` False): an unstable loop has no margins.
    For a stable loop, a margin that does not exist is infinite (no phase crossover above the
    nominal gain: ``gain_margin_upper_db`` = +inf; none below: ``gain_margin_lower_db`` = -inf; no
    gain crossover: ``phase_margin_deg`` = +inf) and its frequency is NaN.

    Attributes
    ----------
    controller_name : str
    dt : float
        Sample period [s].
    delay : int
        Computation delay [samples].
    n_inputs : int
        Plant inputs (actuators) n.
    stable : bool
        All closed-loop poles strictly inside the unit circle.
    spectral_radius : float
        max |z| of the closed loop (sample-time dependent: do not compare across dt).
    spectral_abscissa : float
        max Re s of the continuous-equivalent poles s = ln z / dt [1/s] (< 0: stable).
    least_damping : float
        min -Re s / |s| over the oscillatory poles (|Im s| > 1e-6) [-]; +inf if none.
    poles : numpy.ndarray of complex
        Closed-loop continuous-equivalent poles s = ln z / dt [1/s] (-inf for z = 0).
    gain_margin_lower_db, gain_margin_upper_db : numpy.ndarray, shape (n,)
        Per actuator loop L_i (others closed): 20 log10 of the largest critical gain factor below
        1 (negative) and of the smallest above 1 (positive) [dB].
    phase_crossover_lower_hz, phase_crossover_upper_hz : numpy.ndarray, shape (n,)
        Frequencies of those critical gains [Hz] (L_i real and negative there).
    phase_margin_deg : numpy.ndarray, shape (n,)
        180 deg + arg L_i at the gain crossover (|L_i| = 1) of smallest |margin|, in (-180, 180]
        [deg]; positive: the phase lag that can be added before -1 is reached.
    gain_crossover_hz : numpy.ndarray, shape (n,)
        That gain crossover [Hz].
    loop_disk_margin : numpy.ndarray, shape (n,)
        Per-loop symmetric disk margin alpha_i = 1 / max |S_i - 1/2|, S_i = 1 / (1 + L_i)
        (``control.disk_margins``, skew 0) [-].
    loop_disk_gain_margin_db, loop_disk_phase_margin_deg : numpy.ndarray, shape (n,)
        The gain [dB] ((2 + a)/(2 - a)) and phase [deg] (2 atan(a/2)) margins the disk guarantees.
    disk_margin : float
        Multivariable disk margin at the plant input: alpha = 1 / max_omega mu(S - I/2), mu for
        independent complex perturbations, one per actuator: the loop stays stable when every
        actuator's torque is multiplied at once by its own factor f_i = (2 + alpha d_i) /
        (2 - alpha d_i), |d_i| < 1 (gain factors in [(2 - a)/(2 + a), (2 + a)/(2 - a)], phases up
        to 2 atan(a/2), and their combinations). Never above min(``loop_disk_margin``).
    disk_gain_margin_db, disk_phase_margin_deg : float
        Its equivalent symmetric gain [dB] and phase [deg] margins.
    disk_margin_hz : float
        Frequency of the worst mu [Hz].
    sensitivity_peak, complementary_sensitivity_peak : float
        Ms = max sigma_max(S), Mt = max sigma_max(T) at the plant input [-].
    sensitivity_peak_hz, complementary_sensitivity_peak_hz : float
        Their frequencies [Hz].
    plant_mode_hz : numpy.ndarray
        Natural frequencies |s| / 2 pi of the plant's oscillatory open-loop poles [Hz], ascending.
    omega : numpy.ndarray
        The default frequency grid [rad/s] (:func:`frequency_grid` of the open- and closed-loop
        poles), on which the margins were found.
    loop, sensitivity : control.StateSpace
        L and S at the plant input (discrete, dt), inputs/outputs ``u<i>``.
    joint_loops : tuple of control.StateSpace
        L_i, i = 0 .. n-1 (SISO, discrete).
    """

    controller_name: str
    dt: float
    delay: int
    n_inputs: int
    stable: bool
    spectral_radius: float
    spectral_abscissa: float
    least_damping: float
    poles: np.ndarray
    gain_margin_lower_db: np.ndarray
    gain_margin_upper_db: np.ndarray
    phase_crossover_lower_hz: np.ndarray
    phase_crossover_upper_hz: np.ndarray
    phase_margin_deg: np.ndarray
    gain_crossover_hz: np.ndarray
    loop_disk_margin: np.ndarray
    loop_disk_gain_margin_db: np.ndarray
    loop_disk_phase_margin_deg: np.ndarray
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    disk_margin_hz: float
    sensitivity_peak: float
    sensitivity_peak_hz: float
    complementary_sensitivity_peak: float
    complementary_sensitivity_peak_hz: float
    plant_mode_hz: np.ndarray
    omega: np.ndarray
    loop: control.StateSpace
    sensitivity: control.StateSpace
    joint_loops: tuple

    def _omega(self, omega):
        w = self.omega if omega is None else np.atleast_1d(np.asarray(omega, float))
        if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w < 0) or np.any(w > math.pi / self.dt * (1 + 1e-12)):
            raise ParameterError(f"omega must be frequencies in rad/s within [0, pi/dt] = [0, {math.pi / self.dt:g}] "
                                 f"(the sampled response repeats beyond Nyquist), got {omega!r}")
        return w

    def frequency_response(self, omega=None) -> LoopFrequencyResponse:
        """L, S, T at the plant input at ``omega`` [rad/s] (default: :attr:`omega`), each (n_w, n, n).

        For an unstable loop S and T are still evaluated, but they are not the gains of a loop
        that exists (its signals grow); read :attr:`stable` first.
        """
        w = self._omega(omega)
        z = np.exp(1j * w * self.dt)
        L = response(self.loop.A, self.loop.B, self.loop.C, self.loop.D, z)
        S = response(self.sensitivity.A, self.sensitivity.B, self.sensitivity.C, self.sensitivity.D, z)
        return LoopFrequencyResponse(omega=w, L=L, S=S, T=np.eye(self.n_inputs) - S)

    def joint_loop_response(self, omega=None) -> np.ndarray:
        """L_i(exp(j omega dt)) of each actuator loop (others closed), shape (n_w, n), complex."""
        w = self._omega(omega)
        z = np.exp(1j * w * self.dt)
        return np.stack([response(s.A, s.B, s.C, s.D, z)[:, 0, 0] for s in self.joint_loops], axis=1)


# ---------------------------------------------------------------------------------------------
def _sampled_plant(controller, plant, delay):
    """(Ad, Bd, Cs) of the ZOH plant with the delay buffers, and the plant's continuous poles."""
    if not isinstance(controller, LinearController):
        raise ParameterError(f"loop_analysis needs a linear controller (joint PD, LQR/LQI/LQG), "
                             f"got {type(controller).__name__}")
    if isinstance(plant, CoupledModel):
        ss = plant.ss
    elif isinstance(plant, control.StateSpace) and plant.isctime(strict=True):
        ss = plant
    else:
        raise ParameterError(f"plant must be a CoupledModel or a continuous control.StateSpace with named outputs, "
                             f"got {type(plant).__name__}")
    if ss.ninputs != controller.n_joints:
        raise ParameterError(f"controller drives {controller.n_joints} joints, the plant has {ss.ninputs} inputs")
    if np.any(np.asarray(ss.D) != 0):
        raise ParameterError("plant must be strictly proper (D = 0): a sampled plant with feedthrough and a "
                             "controller with feedthrough form an algebraic loop")
    rows = sensor_rows(ss, controller.sensors)
    d = zoh(ss, controller.dt)
    Ad, Bd, C = delay_augmented(np.asarray(d.A), np.asarray(d.B), np.asarray(ss.C), delay)
    return Ad, Bd, C[rows], np.linalg.eigvals(np.asarray(ss.A))


def _brent(g, a, b):
    try:
        return scipy.optimize.brentq(g, a, b, xtol=1e-12 * max(a, 1e-12), rtol=1e-13)
    except ValueError:  # pragma: no cover - a sign change lost to rounding
        return None


def _siso_margins(sys: control.StateSpace, w: np.ndarray, dt: float) -> dict:
    """Gain margins below/above 1, phase margin and their frequencies [rad/s] of a stable SISO loop."""
    A, B, C, D = sys.A, sys.B, sys.C, sys.D
    nyq = math.pi / dt

    def f(om):
        return response(A, B, C, D, np.exp(1j * om * dt))[0, 0, 0]

    H = response(A, B, C, D, np.exp(1j * w * dt))[:, 0, 0]
    crit = []  # (critical gain factor k, frequency)
    im = H.imag
    for k in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        if not (np.isfinite(H[k]) and np.isfinite(H[k + 1])) or min(H.real[k], H.real[k + 1]) >= 0:
            continue
        om = _brent(lambda x: f(x).imag, w[k], w[k + 1])
        if om is not None and f(om).real < 0:
            crit.append((-1.0 / f(om).real, om))
    poles = np.linalg.eigvals(A)
    for om, z_end in ((0.0, 1.0), (nyq, -1.0)):  # L is real at z = 1 and at z = -1 (unless a pole is there)
        if poles.size and np.min(np.abs(poles - z_end)) < 1e-8:
            continue
        v = f(om)
        if np.isfinite(v) and v.real < 0:
            crit.append((-1.0 / v.real, om))
    up = [c for c in crit if c[0] > 1.0]
    lo = [c for c in crit if 0.0 < c[0] < 1.0]
    upper = min(up) if up else (math.inf, math.nan)
    lower = max(lo) if lo else (0.0, math.nan)
    pms = []
    mag = np.abs(H) - 1.0
    for k in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
        if not (np.isfinite(mag[k]) and np.isfinite(mag[k + 1])):
            continue
        om = _brent(lambda x: abs(f(x)) - 1.0, w[k], w[k + 1])
        if om is not None:
            pm = (math.degrees(np.angle(f(om))) + 360.0) % 360.0 - 180.0  # 180 + arg L in [-180, 180)
            pms.append((180.0 if pm == -180.0 else pm, om))
    pm = min(pms, key=lambda p: abs(p[0])) if pms else (math.inf, math.nan)
    return {"gm_lower": 20 * math.log10(lower[0]) if lower[0] > 0 else -math.inf, "w_lower": lower[1],
            "gm_upper": 20 * math.log10(upper[0]) if math.isfinite(upper[0]) else math.inf, "w_upper": upper[1],
            "pm": pm[0], "w_c": pm[1]}


def _peak(fun, w, *, k=None, value=None):
    """max over omega of fun (vectorised, >= 0), refined by bounded Brent around the grid maximum
    (grid point ``k`` with ``value`` if already known): (peak, omega [rad/s])."""
    if k is None:
        v = fun(w)
        k = int(np.argmax(v))
        value = float(v[k])
    a, b = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    if b > a:
        r = scipy.optimize.minimize_scalar(lambda x: -fun(np.array([x]))[0], bounds=(a, b), method="bounded",
                                           options={"xatol": 1e-10 * b})
        if -r.fun > value:
            return float(-r.fun), float(r.x)
    return float(value), float(w[k])


def _local(w, k, n=401):
    """A fine grid between the neighbours of grid point k."""
    a, b = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    return np.linspace(a, b, n)


def _mimo_disk_margin(S_sys, S: np.ndarray, w: np.ndarray, dt: float):
    """(alpha, omega of the worst mu) from S on the grid: mu(S - I/2) bounded cheaply everywhere,
    refined in order of the cheap bound until no unrefined point can exceed the best refined one,
    then the worst point refined by bounded Brent between its grid neighbours."""
    half = 0.5 * np.eye(S.shape[1])
    cheap = _balanced_norm(S - half)  # >= mu at every frequency
    best, kbest = -1.0, 0
    for k in np.argsort(-cheap):
        if cheap[k] <= best:
            break
        mu = structured_singular_value(S[k] - half)
        if mu > best:
            best, kbest = mu, int(k)

    def mu_at(om):
        Sw = response(S_sys.A, S_sys.B, S_sys.C, S_sys.D, np.exp(1j * np.atleast_1d(om) * dt))
        return np.array([structured_singular_value(m - half) for m in Sw])

    best, where = _peak(mu_at, w, k=kbest, value=best)
    return (1.0 / best if best > 0 else math.inf), where


def _loop_disk_margin(L_i, w):
    """``control.disk_margins`` (skew 0) of a SISO loop on the grid, then on a fine grid between
    the neighbours of the worst point: (alpha, gain margin [dB], phase margin [deg])."""
    dm = control.disk_margins(L_i, w, skew=0.0, returnall=True)[0]
    k = int(np.argmin(dm))
    fine = control.disk_margins(L_i, _local(w, k), skew=0.0)
    return tuple(float(v) for v in fine) if fine[0] < dm[k] else tuple(
        float(v) for v in control.disk_margins(L_i, w[k:k + 1], skew=0.0))


def _nan_margins(n):
    nan = np.full(n, math.nan)
    return dict(gain_margin_lower_db=nan, gain_margin_upper_db=nan, phase_crossover_lower_hz=nan,
                phase_crossover_upper_hz=nan, phase_margin_deg=nan, gain_crossover_hz=nan, loop_disk_margin=nan,
                loop_disk_gain_margin_db=nan, loop_disk_phase_margin_deg=nan, disk_margin=math.nan,
                disk_gain_margin_db=math.nan, disk_phase_margin_deg=math.nan, disk_margin_hz=math.nan,
                sensitivity_peak=math.nan, sensitivity_peak_hz=math.nan, complementary_sensitivity_peak=math.nan,
                complementary_sensitivity_peak_hz=math.nan)


def _margins(joint_loops, S_sys, w, dt, n):
    """Every margin of a stable loop (see :class:`LoopAnalysis`)."""
    hz = 1.0 / (2.0 * math.pi)
    per = [_siso_margins(L_i, w, dt) for L_i in joint_loops]
    disk = [_loop_disk_margin(L_i, w) for L_i in joint_loops]
    S = response(S_sys.A, S_sys.B, S_sys.C, S_sys.D, np.exp(1j * w * dt))
    alpha, w_alpha = _mimo_disk_margin(S_sys, S, w, dt)
    dgm, dpm = _disk_equivalents(alpha)
    eye = np.eye(n)

    def sv(which):
        def fun(om):
            Sw = response(S_sys.A, S_sys.B, S_sys.C, S_sys.D, np.exp(1j * om * dt))
            return np.linalg.norm(Sw if which == "S" else eye - Sw, 2, axis=(1, 2))
        return fun

    ms, w_ms = _peak(sv("S"), w)
    mt, w_mt = _peak(sv("T"), w)
    return dict(
        gain_margin_lower_db=np.array([p["gm_lower"] for p in per]),
        gain_margin_upper_db=np.array([p["gm_upper"] for p in per]),
        phase_crossover_lower_hz=np.array([p["w_lower"] for p in per]) * hz,
        phase_crossover_upper_hz=np.array([p["w_upper"] for p in per]) * hz,
        phase_margin_deg=np.array([p["pm"] for p in per]),
        gain_crossover_hz=np.array([p["w_c"] for p in per]) * hz,
        loop_disk_margin=np.array([d[0] for d in disk]),
        loop_disk_gain_margin_db=np.array([d[1] for d in disk]),
        loop_disk_phase_margin_deg=np.array([d[2] for d in disk]),
        disk_margin=alpha, disk_gain_margin_db=dgm, disk_phase_margin_deg=dpm, disk_margin_hz=w_alpha * hz,
        sensitivity_peak=ms, sensitivity_peak_hz=w_ms * hz, complementary_sensitivity_peak=mt,
        complementary_sensitivity_peak_hz=w_mt * hz)


def _loop_systems(controller, Ad, Bd, Cs):
    """L (broken at every plant input) and S at the plant input, as discrete state-space systems."""
    n, nc, ny, dt = controller.n_joints, controller.Ac.shape[0], Cs.shape[0], controller.dt
    Bcy, Dcy = controller.Bc[:, :ny], controller.Dc[:, :ny]
    N = Ad.shape[0]
    A_open = np.block([[Ad, np.zeros((N, nc))], [Bcy @ Cs, controller.Ac]])
    B_in = np.vstack([Bd, np.zeros((nc, n))])
    C_w = np.hstack([Dcy @ Cs, controller.Cc])  # the controller's torque w from the loop state
    names = [f"u{i + 1}" for i in range(n)]
    L = control.ss(A_open, B_in, -C_w, np.zeros((n, n)), dt, inputs=names, outputs=names, name="L")
    A_cl = closed_loop_matrix(controller, Ad, Bd, Cs)
    S = control.ss(A_cl, B_in, C_w, np.eye(n), dt, inputs=names, outputs=names, name="S")
    return L, S, A_cl


def loop_analysis(controller: LinearController, plant, *, delay: int = 0) -> LoopAnalysis:
    """Margins, disk margins and sensitivity peaks of ``controller`` closed on ``plant``.

    Parameters
    ----------
    controller : LinearController
        Joint PD, LQR/LQI/LQG (sample period ``controller.dt``).
    plant : CoupledModel or control.StateSpace
        The linear plant: a :class:`~flexctrl.models.linearize.CoupledModel`, or any continuous,
        strictly proper python-control system whose inputs are the n torques and whose output
        names include ``controller.sensors``.
    delay : int
        Whole samples of computation delay (DESIGN 4.1), >= 0.

    Returns
    -------
    LoopAnalysis
        See its attributes; every margin NaN if the loop is unstable.
    """
    Ad, Bd, Cs, plant_poles = _sampled_plant(controller, plant, delay)
    n, dt = controller.n_joints, controller.dt
    L, S, A_cl = _loop_systems(controller, Ad, Bd, Cs)
    z = np.linalg.eigvals(A_cl)
    rho = float(np.max(np.abs(z))) if z.size else 0.0
    s = _continuous_poles(z, dt)
    osc = s[np.isfinite(s) & (np.abs(s.imag) > 1e-6)]
    joint_loops = tuple(loop_at_input(controller, Ad, Bd, Cs, i) for i in range(n))
    w = frequency_grid(np.concatenate([s, _continuous_poles(np.linalg.eigvals(L.A), dt)]), dt)
    stable = bool(rho < 1.0)
    margins = _margins(joint_loops, S, w, dt, n) if stable else _nan_margins(n)
    wn = np.abs(plant_poles[plant_poles.imag > 1e-6])
    return LoopAnalysis(controller_name=controller.name, dt=float(dt), delay=int(delay), n_inputs=n, stable=stable,
                        spectral_radius=rho, spectral_abscissa=float(np.max(s.real)) if s.size else -math.inf,
                        least_damping=float(np.min(-osc.real / np.abs(osc))) if osc.size else math.inf,
                        poles=s, plant_mode_hz=np.sort(wn) / (2 * math.pi), omega=w, loop=L, sensitivity=S,
                        joint_loops=joint_loops, **margins)
