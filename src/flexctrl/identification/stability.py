"""Is a controller stable over the identified joint-stiffness interval? (the robustness tie-in)"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError
from ..robustness.interval import StabilityInterval, stability_interval
from ..robustness.uncertainty import _parse
from .results import Identification

__all__ = ["IdentifiedStability", "stable_over"]


@dataclass(frozen=True, kw_only=True)
class IdentifiedStability:
    """A controller's stability interval against the identified 95 % interval, joint by joint.

    Attributes
    ----------
    joint : int
        1-based joint.
    identified : tuple of float
        The identified 95 % interval [N m/rad].
    stability : StabilityInterval or None
        The controller's stability interval in this joint's stiffness (others at the design values);
        None when the nominal loop is unstable.
    stable : bool
        Whether the identified interval lies inside the stability interval.
    statement : str
        The verdict in words.
    """

    joint: int
    identified: tuple[float, float]
    stability: StabilityInterval | None
    stable: bool
    statement: str


def stable_over(identification, controller, arm, *, n_modes_truth, configuration=None,
                rtol: float = 1e-4, lumping=None, delay: int = 0) -> tuple[IdentifiedStability, ...]:
    """For every identified joint stiffness: is ``controller`` stable over its 95 % interval?

    Uses :func:`flexctrl.robustness.interval.stability_interval` (truth plants with
    ``n_modes_truth`` modes, the loop sampled at the controller's period), one joint at a time with
    the other joints at their design values in ``arm`` (the arm the controller was designed on).

    Parameters
    ----------
    identification : Identification or mapping
        An :class:`Identification`, or ``{joint (1-based): (low, high)}`` identified intervals
        [N m/rad] (e.g. from an output-error fit of a record).
    controller : LinearController
    arm : Arm
        The design arm.
    n_modes_truth : int or sequence of int
    configuration : array_like, optional
        Linearisation point (default: the controller's design point).
    rtol : float
        Relative width of the stability interval's end brackets.
    lumping : LumpingPolicy, optional
    delay : int
        Samples of computation delay of the loop (as :func:`~flexctrl.robustness.interval.stability_interval`).

    Returns
    -------
    tuple of IdentifiedStability
        One per identified ``joint_stiffness<j>``.
    """
    out = []
    for j, (lo, hi) in _joint_intervals(identification, arm):
        if not (math.isfinite(lo) and math.isfinite(hi)):
            out.append(IdentifiedStability(joint=j + 1, identified=(lo, hi), stability=None, stable=False,
                                           statement=f"joint {j + 1}: the identified interval is not finite; "
                                                     "stability over it cannot be stated"))
            continue
        s0 = arm.links[j].joint_stiffness
        search = (min(1e-3, 0.5 * lo / s0), max(1e3, 2.0 * hi / s0))
        try:
            si = stability_interval(controller, arm, joint=j, n_modes_truth=n_modes_truth,
                                    configuration=configuration, search_range=search, rtol=rtol, lumping=lumping,
                                    delay=delay)
        except ParameterError as exc:
            if "unstable at the nominal" not in str(exc):
                raise
            out.append(IdentifiedStability(joint=j + 1, identified=(lo, hi), stability=None, stable=False,
                                           statement=f"joint {j + 1}: the loop is unstable at the design stiffness "
                                                     f"{s0:g} N m/rad"))
            continue
        below = si.lower is None or si.lower < lo
        above = si.upper is None or si.upper > hi
        rng = (f"[{si.lower:.4g}" if si.lower is not None else "[<" + f"{si.search_range[0]:.3g}") + ", " + \
              (f"{si.upper:.4g}]" if si.upper is not None else ">" + f"{si.search_range[1]:.3g}]")
        verdict = "stable over" if (below and above) else "NOT stable over all of"
        out.append(IdentifiedStability(
            joint=j + 1, identified=(lo, hi), stability=si, stable=below and above,
            statement=f"joint {j + 1}: {verdict} the identified 95 % interval [{lo:.4g}, {hi:.4g}] N m/rad "
                      f"(stable for {rng} N m/rad, others at design)"))
    return tuple(out)


def _joint_intervals(identification, arm) -> list[tuple[int, tuple[float, float]]]:
    """[(0-based joint, (low, high))] of the identified joint stiffnesses."""
    if isinstance(identification, Identification):
        out = []
        for k, name in enumerate(identification.names):
            kind, j = _parse(name, arm)
            if kind == "joint_stiffness":
                out.append((j, tuple(float(v) for v in identification.interval[k])))
        return out
    if isinstance(identification, dict):
        out = []
        for joint, rng in identification.items():
            if isinstance(joint, bool) or not isinstance(joint, int) or not 1 <= joint <= arm.n_links:
                raise ParameterError(f"identified intervals are keyed by 1-based joint 1..{arm.n_links}, got {joint!r}")
            lo, hi = (float(v) for v in rng)
            out.append((joint - 1, (lo, hi)))
        return out
    raise ParameterError("identification must be an Identification or {joint (1-based): (low, high)}, "
                         f"got {type(identification).__name__}")
