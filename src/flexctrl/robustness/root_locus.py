"""The stiffness root locus: closed-loop poles as one joint's stiffness moves over a range.

For each stiffness sigma of joint j the truth plant (:class:`~flexctrl.robustness.truth.TruthPlants`:
new frequency-equation roots and mode shapes, ``n_modes_truth`` modes per link) is discretised
with a zero-order hold at the controller's period, given ``delay`` input buffers
(:func:`~flexctrl.robustness.closed_loop.delay_augmented`) and closed with the controller through
its sensors (:func:`~flexctrl.robustness.closed_loop.closed_loop_matrix`, the matrix of
:func:`~flexctrl.robustness.closed_loop.closed_loop`). Its eigenvalues z are mapped to the
continuous-equivalent plane s = ln z / dt, where a comparison across sample times means
something: Re s is the decay rate [1/s], Im s the damped frequency [rad/s], and the loop is
stable iff every Re s < 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..controllers.base import LinearController
from ..errors import ParameterError
from .closed_loop import check_delay, closed_loop_matrix, delay_augmented
from .truth import TruthPlants, plants_for_controller

__all__ = ["RootLocus", "stiffness_root_locus"]


@dataclass(frozen=True, kw_only=True, eq=False)
class RootLocus:
    """Closed-loop poles s = ln z / dt along a sweep of one joint's stiffness.

    Attributes
    ----------
    controller_name : str
    joint : int
        0-based joint index (label it ``joint + 1`` for people).
    dt : float
        Sample period [s].
    delay : int
        Computation delay [samples].
    n_modes_truth : tuple of int
        Truth-plant modes per link.
    stiffness : numpy.ndarray, shape (n_points,)
        Sampled stiffnesses sigma_j [N m/rad], geometric, ascending.
    poles : numpy.ndarray, shape (n_points, n_cl), complex
        Continuous-equivalent closed-loop poles [1/s] at each stiffness (-inf for z = 0, the
        delay buffers of a deadbeat loop).
    stable : numpy.ndarray of bool, shape (n_points,)
        Spectral radius < 1 at each stiffness.
    spectral_abscissa : numpy.ndarray, shape (n_points,)
        max Re s at each stiffness [1/s].
    nominal_stiffness : float
        The arm's sigma_j [N m/rad].
    nominal_poles : numpy.ndarray, shape (n_cl,), complex
        Poles at the nominal stiffness [1/s].
    boundaries : tuple of float
        Every stiffness in the range where stability changes [N m/rad], ascending, each bisected
        in log sigma to relative width ``rtol`` between the samples that bracket it.
    boundary_poles : numpy.ndarray, shape (n_boundaries, n_cl), complex
        Poles at each boundary [1/s] (the crossing pair sits on Re s = 0 there).
    interval_lower, interval_upper : float or None
        The boundaries next to the nominal below and above it (the ends of the stability
        interval inside the range; :func:`~flexctrl.robustness.interval.stability_interval` finds
        the same for delay 0); None where the range holds none, the range does not contain the
        nominal, or the nominal loop is unstable.
    rtol : float
        Relative width of the boundary brackets.
    """

    controller_name: str
    joint: int
    dt: float
    delay: int
    n_modes_truth: tuple
    stiffness: np.ndarray
    poles: np.ndarray
    stable: np.ndarray
    spectral_abscissa: np.ndarray
    nominal_stiffness: float
    nominal_poles: np.ndarray
    boundaries: tuple
    boundary_poles: np.ndarray
    interval_lower: float | None
    interval_upper: float | None
    rtol: float


def _to_s(z: np.ndarray, dt: float) -> np.ndarray:
    out = np.full(z.shape, complex(-math.inf, 0.0))
    nz = z != 0
    out[nz] = np.log(z[nz]) / dt
    return out


def _poles_at(controller, plants, rows, joint, sigma, delay):
    Ad, Bd, C = plants.discrete_similar({joint: float(sigma)}, controller.dt)  # similar: same eigenvalues
    Ad, Bd, C = delay_augmented(Ad, Bd, C, delay)
    z = np.linalg.eigvals(closed_loop_matrix(controller, Ad, Bd, C[rows]))
    return z


def _check(controller, arm, joint, stiffness_range, n_points, rtol):
    if not isinstance(controller, LinearController):
        raise ParameterError(f"controller must be a linear controller (joint PD, LQR/LQI/LQG), "
                             f"got {type(controller).__name__}")
    n = arm.n_links
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < n:
        raise ParameterError(f"joint must be a 0-based index in [0, {n - 1}], got {joint!r}")
    try:
        lo, hi = (float(v) for v in stiffness_range)
    except (TypeError, ValueError):
        raise ParameterError(f"stiffness_range must be (sigma_min, sigma_max) in N m/rad, "
                             f"got {stiffness_range!r}") from None
    if not (0 < lo < hi < math.inf):
        raise ParameterError(f"stiffness_range must be (sigma_min, sigma_max) in N m/rad with "
                             f"0 < sigma_min < sigma_max < inf, got {stiffness_range!r}")
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise ParameterError(f"n_points must be an integer >= 2, got {n_points!r}")
    if not 0 < rtol < 1:
        raise ParameterError(f"rtol must be in (0, 1), got {rtol!r}")
    return lo, hi


def stiffness_root_locus(controller: LinearController, arm, *, joint: int, stiffness_range, n_points: int,
                         n_modes_truth, configuration=None, lumping=None, delay: int = 0,
                         rtol: float = 1e-6, plants: TruthPlants | None = None) -> RootLocus:
    """Closed-loop poles of ``controller`` on truth plants of ``arm`` as joint ``joint``'s stiffness moves.

    Parameters
    ----------
    controller : LinearController
        Designed once at the nominal stiffness.
    arm : Arm
        Nominal arm (``arm.links[joint].joint_stiffness`` is the nominal).
    joint : int
        0-based joint index.
    stiffness_range : (float, float)
        (sigma_min, sigma_max) [N m/rad], sampled at ``n_points`` geometric points.
    n_points : int
        Number of stiffness samples, >= 2.
    n_modes_truth : int or sequence of int
        Truth-plant modes per link.
    configuration : array_like, optional
        Joint angles of the linearisation [rad] (default: the controller's design point r0).
    lumping : LumpingPolicy, optional
        As in :func:`flexctrl.coupled_model`.
    delay : int
        Whole samples of computation delay (DESIGN 4.1).
    rtol : float
        Relative width of each stability boundary's final bracket.
    plants : TruthPlants, optional
        Reuse a factory (must be built for ``arm``, the configuration and ``n_modes_truth``).

    Returns
    -------
    RootLocus
    """
    lo, hi = _check(controller, arm, joint, stiffness_range, n_points, rtol)
    d = check_delay(delay)
    plants = plants_for_controller(controller, arm, n_modes_truth=n_modes_truth, configuration=configuration,
                                   lumping=lumping, plants=plants)
    rows = [plants.output_names.index(s) for s in controller.sensors]
    dt = controller.dt

    def poles(sigma):
        return _poles_at(controller, plants, rows, joint, sigma, d)

    def is_stable(sigma):
        return bool(np.max(np.abs(poles(sigma))) < 1.0)

    sigmas = np.geomspace(lo, hi, int(n_points))
    zs = np.array([poles(s) for s in sigmas])
    stable = np.max(np.abs(zs), axis=1) < 1.0
    s_poles = _to_s(zs, dt)
    bounds = []
    for k in np.flatnonzero(stable[:-1] != stable[1:]):
        a, b = (sigmas[k], sigmas[k + 1]) if stable[k] else (sigmas[k + 1], sigmas[k])  # a stable, b not
        while abs(math.log(b / a)) > math.log1p(rtol):
            mid = math.sqrt(a * b)
            a, b = (mid, b) if is_stable(mid) else (a, mid)
        bounds.append(math.sqrt(a * b))
    s0 = float(arm.links[joint].joint_stiffness)
    nominal = _to_s(poles(s0), dt)
    lower = upper = None
    if lo < s0 < hi and np.max(nominal.real) < 0:  # the sampled range must contain the nominal
        lower = max((b for b in bounds if b < s0), default=None)
        upper = min((b for b in bounds if b > s0), default=None)
    n_cl = zs.shape[1]
    bpoles = np.array([_to_s(poles(b), dt) for b in bounds]).reshape(len(bounds), n_cl)
    return RootLocus(controller_name=controller.name, joint=int(joint), dt=float(dt), delay=d,
                     n_modes_truth=tuple(int(m) for m in plants.n_modes), stiffness=sigmas, poles=s_poles,
                     stable=stable, spectral_abscissa=np.max(s_poles.real, axis=1), nominal_stiffness=s0,
                     nominal_poles=nominal, boundaries=tuple(bounds), boundary_poles=bpoles,
                     interval_lower=lower, interval_upper=upper, rtol=float(rtol))
