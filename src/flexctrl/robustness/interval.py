"""Stability of a sampled linear controller on truth plants, and its stability interval in stiffness.

For a joint stiffness sigma, the truth plant (new roots, new modes, more modes than the design)
is discretised at the controller's period and closed with the controller through its sensors; the
loop is stable when the spectral radius rho(sigma) of the closed-loop matrix is below 1.

:func:`stability_interval` brackets each end of the interval of stable stiffnesses around the
nominal (geometric steps by ``growth``), then bisects in log(sigma) until the bracket is narrower
than ``rtol`` relative. An end that is not found inside the searched range is reported as
unbounded (``None``) with the range searched: that is all a finite search can honestly say.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..controllers.base import LinearController
from ..errors import ParameterError, SolverError
from .closed_loop import check_delay, closed_loop_poles
from .truth import TruthPlants, plants_for_controller

__all__ = ["StabilityInterval", "spectral_radius", "stability_interval"]


def spectral_radius(controller: LinearController, plants: TruthPlants, stiffness: dict, *, delay: int = 0) -> float:
    """Spectral radius of the sampled closed loop on the truth plant with ``stiffness`` {joint: sigma}
    and ``delay`` samples of computation delay."""
    Ad, Bd, C = plants.discrete_similar(stiffness, controller.dt)  # similar: same eigenvalues
    rows = [plants.output_names.index(s) for s in controller.sensors]
    return float(np.max(np.abs(closed_loop_poles(controller, Ad, Bd, C[rows], delay=check_delay(delay)))))


@dataclass(frozen=True, kw_only=True)
class StabilityInterval:
    """The interval of joint stiffness [N m/rad] over which the closed loop stays stable.

    Attributes
    ----------
    joint : int
        0-based joint index.
    nominal : float
        Design stiffness sigma_0 [N m/rad].
    lower, upper : float or None
        Ends of the stable interval containing the nominal; None where no end exists in the
        searched range (``search_range``).
    lower_evidence, upper_evidence : tuple of (float, float) or None
        (stable stiffness just inside, unstable stiffness just outside) of each end, with
        their relative distance <= rtol.
    search_range : tuple of float
        [sigma_min, sigma_max] searched.
    rtol : float
        Relative width of the final brackets.
    nominal_spectral_radius : float
        rho(sigma_0) of the closed loop at the nominal stiffness.
    delay : int
        Samples of computation delay in the analysed loop (y[k] sampled, u[k] applied ``delay``
        periods later).
    """

    joint: int
    nominal: float
    lower: float | None
    upper: float | None
    lower_evidence: tuple | None
    upper_evidence: tuple | None
    search_range: tuple
    rtol: float
    nominal_spectral_radius: float
    delay: int = 0

    @property
    def bounded(self) -> tuple[bool, bool]:
        """(lower end found, upper end found)."""
        return (self.lower is not None, self.upper is not None)

    def as_dict(self) -> dict:
        """Plain dictionary (JSON)."""
        return dict(self.__dict__)


def _bisect(f, stable_s: float, unstable_s: float, rtol: float):
    """Shrink [stable, unstable] (either order) in log space until relative width <= rtol."""
    a, b = stable_s, unstable_s
    while abs(math.log(b / a)) > math.log1p(rtol):
        mid = math.sqrt(a * b)
        if f(mid):
            a = mid
        else:
            b = mid
    return a, b


def _check_arguments(controller, arm, joint, search_range, growth, rtol) -> tuple[float, float]:
    """Validate :func:`stability_interval`'s arguments; the search range's factors (lo, hi)."""
    if not isinstance(controller, LinearController):
        raise ParameterError(f"controller must be a linear controller, got {type(controller).__name__}")
    n = arm.n_links
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < n:
        raise ParameterError(f"joint must be an index in [0, {n - 1}], got {joint!r}")
    s0 = arm.links[joint].joint_stiffness
    if not (0 < s0 < math.inf):
        raise ParameterError(f"the nominal joint_stiffness of joint {joint} must be finite and > 0, got {s0!r}")
    lo_f, hi_f = (float(v) for v in search_range)
    if not (0 < lo_f < 1 < hi_f < math.inf):
        raise ParameterError(
            f"search_range must be stiffness factors (lo, hi) with 0 < lo < 1 < hi (it must contain the nominal), "
            f"got {search_range!r}"
        )
    if not growth > 1:
        raise ParameterError(f"growth must be > 1, got {growth!r}")
    if not 0 < rtol < 1:
        raise ParameterError(f"rtol must be in (0, 1), got {rtol!r}")
    return lo_f, hi_f


def _end(stable, s0: float, step: float, limit: float, rtol: float):
    """One end of the interval: steps of factor ``step`` from s0 towards ``limit`` until the loop is
    unstable, then bisection; (end, (stable side, unstable side)), or (None, None) if none before ``limit``."""
    inside, s = s0, s0
    while True:
        s = s * step
        if (step < 1 and s < limit) or (step > 1 and s > limit):
            s = limit
        if not stable(s):
            break
        inside = s
        if s == limit:
            return None, None
    a, b = _bisect(stable, inside, s, rtol)
    return math.sqrt(a * b), (a, b)


def stability_interval(controller: LinearController, arm, *, joint: int, n_modes_truth, configuration=None,
                       search_range=(1e-3, 1e3), growth: float = 2.0, rtol: float = 1e-6,
                       lumping=None, plants: TruthPlants | None = None, delay: int = 0) -> StabilityInterval:
    """Stability interval in joint ``joint``'s stiffness of ``controller`` on truth plants of ``arm``.

    Parameters
    ----------
    controller : LinearController
        Designed once at the nominal stiffness (joint PD, LQR/LQI/LQG).
    arm : Arm
        Nominal arm (its ``links[joint].joint_stiffness`` is the nominal sigma_0).
    joint : int
        0-based joint index.
    n_modes_truth : int or sequence of int
        Modes per link of the truth plants.
    configuration : array_like, optional
        Joint angles [rad] of the linearisation (default: the controller's design point).
    search_range : (float, float)
        Stiffness factors (relative to sigma_0) searched, e.g. (1e-3, 1e3) for sigma_0/1000 to
        1000 sigma_0; must contain 1.
    growth : float
        Geometric step of the bracketing phase, > 1.
    rtol : float
        Relative width of each end's final bracket.
    plants : TruthPlants, optional
        Reuse a factory (e.g. inside a sweep).
    delay : int
        Whole samples of computation delay between sampling y[k] and applying u[k] (>= 0; 0 is
        the idealisation of an instantaneous controller).

    Returns
    -------
    StabilityInterval

    Raises
    ------
    ParameterError
        Bad joint, range not containing the nominal, or an unstable nominal loop.
    SolverError
        The loop's poles cannot be computed at a stiffness searched (its matrix overflows, e.g.
        gains of 1e308).
    """
    delay = check_delay(delay)
    lo_f, hi_f = _check_arguments(controller, arm, joint, search_range, growth, rtol)
    s0 = arm.links[joint].joint_stiffness
    plants = plants_for_controller(controller, arm, n_modes_truth=n_modes_truth, configuration=configuration,
                                   lumping=lumping, plants=plants)

    def rho(sigma):
        try:
            return spectral_radius(controller, plants, {joint: sigma}, delay=delay)
        except np.linalg.LinAlgError as exc:  # an overflowed loop matrix: a failed computation, not "unstable"
            raise SolverError(f"stability_interval: the closed loop's poles cannot be computed at joint "
                              f"{joint + 1} stiffness {sigma:g} N m/rad ({exc})") from None

    def stable(sigma):
        return rho(sigma) < 1.0

    rho0 = rho(s0)
    if not rho0 < 1.0:
        raise ParameterError(
            f"the closed loop is unstable at the nominal stiffness {s0:g} N m/rad (spectral radius {rho0:.6g}"
            f"{f', with a computation delay of {delay} samples' if delay else ''}); "
            "redesign the controller or check the truth model"
        )
    (lower, lower_ev), (upper, upper_ev) = (_end(stable, s0, 1.0 / growth, lo_f * s0, rtol),
                                            _end(stable, s0, growth, hi_f * s0, rtol))
    return StabilityInterval(joint=int(joint), nominal=s0, lower=lower, upper=upper, lower_evidence=lower_ev,
                             upper_evidence=upper_ev, search_range=(lo_f * s0, hi_f * s0), rtol=rtol,
                             nominal_spectral_radius=rho0, delay=delay)
