"""Parameters and results of robust tuning (:func:`flexctrl.robustness.tuning.robust_tune`).

:class:`TuningConstraints` (what must hold at the nominal truth plant), and the result
:class:`RobustTuning` with its parts: :class:`TuningIteration` (the search history),
:class:`DesignFigures` (worst cases of a design) and :class:`JointCertificate` (the stability
interval certifying a tuned joint's range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..controllers.base import LinearController
from ..errors import ParameterError
from ..maneuver import Maneuver
from .interval import StabilityInterval

__all__ = ["TuningConstraints", "TuningIteration", "DesignFigures", "JointCertificate", "RobustTuning"]


@dataclass(frozen=True, kw_only=True)
class TuningConstraints:
    """Constraints at the nominal truth plant.

    Attributes
    ----------
    min_disk_margin : float, optional
        Least symmetric disk margin alpha over the actuator loops (each broken in turn), in (0, 2).
    max_settling_time : float, optional
        Largest joint settling time [s] of ``maneuver`` (needs ``maneuver``).
    maneuver : Maneuver, optional
        The manoeuvre simulated on the linear nominal truth plant.
    t_final : float, optional
        Simulation length [s] (default 3 x duration + 1 s).
    torque_limit : float or sequence of float, optional
        Actuator saturation in that simulation [N m].
    band : float
        Settling band, fraction of the move (``settling_band`` of :func:`flexctrl.performance.metrics`).
    """

    min_disk_margin: float | None = None
    max_settling_time: float | None = None
    maneuver: Maneuver | None = None
    t_final: float | None = None
    torque_limit: object = None
    band: float = 0.02

    def __post_init__(self):
        if self.min_disk_margin is not None and not 0 < self.min_disk_margin < 2:
            raise ParameterError(f"min_disk_margin must be in (0, 2) (alpha of the symmetric disk), got "
                                 f"{self.min_disk_margin!r}")
        if self.max_settling_time is not None:
            if not (math.isfinite(self.max_settling_time) and self.max_settling_time > 0):
                raise ParameterError(f"max_settling_time must be > 0 s, got {self.max_settling_time!r}")
            if not isinstance(self.maneuver, Maneuver):
                raise ParameterError("max_settling_time needs maneuver=Maneuver(start=..., goal=..., duration=...)")
        if self.maneuver is not None and not isinstance(self.maneuver, Maneuver):
            raise ParameterError(f"maneuver must be a Maneuver, got {type(self.maneuver).__name__}")
        if self.t_final is not None and not (math.isfinite(self.t_final) and self.t_final > 0):
            raise ParameterError(f"t_final must be > 0 s, got {self.t_final!r}")
        if not 0 < self.band < 1:
            raise ParameterError(f"band must be in (0, 1), got {self.band!r}")


@dataclass(frozen=True, kw_only=True)
class TuningIteration:
    """One Nelder-Mead iteration of one start: its best vertex."""

    start: int
    iteration: int
    parameters: dict
    objective: float
    worst_case: float
    feasible: bool


@dataclass(frozen=True, kw_only=True)
class DesignFigures:
    """What one parameter set achieves (the tuned or the nominal design).

    Attributes
    ----------
    parameters : dict
        ``{name: value}``.
    worst_case : float
        Worst case over the ranges of the objective's figure (damping ratio [-] or decay rate [1/s]).
    worst_stiffness : dict
        ``{joint (0-based): sigma [N m/rad]}`` where it occurs (the other joints nominal).
    nominal_value : float
        The same figure at the nominal stiffnesses.
    min_disk_margin : float
        Least disk margin of the actuator loops at the nominal (NaN if unstable there).
    settling_time : float
        Largest joint settling time [s] of the constraint's manoeuvre (NaN if none given or unstable).
    feasible : bool
        Whether the constraints hold.
    """

    parameters: dict
    worst_case: float
    worst_stiffness: dict
    nominal_value: float
    min_disk_margin: float
    settling_time: float
    feasible: bool


@dataclass(frozen=True, kw_only=True)
class JointCertificate:
    """The tuned controller's exact stability interval on one joint against the requested range.

    ``contains``: the interval (lower, upper) [N m/rad] contains ``requested`` (an end of None is
    unbounded within the search). ``interval`` is None when the loop is unstable at the nominal.
    """

    joint: int
    requested: tuple
    interval: StabilityInterval | None
    contains: bool


@dataclass(frozen=True, kw_only=True, eq=False)
class RobustTuning:
    """Result of :func:`robust_tune`.

    Attributes
    ----------
    controller : LinearController
        The tuned controller.
    parameters : dict
        Its parameters ``{name: value}``.
    objective : str
        "damping" or "decay".
    tuned, nominal : DesignFigures
        The tuned and the nominal design's figures (verified on the fine grid).
    certificate : tuple of JointCertificate
        One per tuned joint; ``certified`` is True when every one contains its range.
    nominal_intervals : tuple of (StabilityInterval or None)
        The nominal design's intervals on the same truth plants.
    history : tuple of TuningIteration
        Every start's iterations, in start order.
    n_evaluations : int
        Candidates evaluated by all starts.
    ranges : dict
        ``{joint: (lo, hi)}`` [N m/rad] requested.
    """

    controller: LinearController
    parameters: dict
    objective: str
    tuned: DesignFigures
    nominal: DesignFigures
    certificate: tuple
    nominal_intervals: tuple
    history: tuple = field(repr=False)
    n_evaluations: int
    ranges: dict

    @property
    def certified(self) -> bool:
        """Every tuned joint's interval contains its requested range."""
        return all(c.contains for c in self.certificate)

    def summary(self) -> str:
        """A plain-language account: worst cases before and after, and the certificate per joint."""
        unit = "" if self.objective == "damping" else " 1/s"
        label = "least damping ratio" if self.objective == "damping" else "least decay rate"

        def where(f):
            return ", ".join(f"joint {j + 1} at {s:.4g} N m/rad" for j, s in f.worst_stiffness.items())

        lines = [f"Robust tuning of {self.controller.name} ({self.n_evaluations} candidates evaluated): worst-case "
                 f"{label} {self.tuned.worst_case:.4g}{unit} ({where(self.tuned)}), nominal design "
                 f"{self.nominal.worst_case:.4g}{unit} ({where(self.nominal)}); at the nominal stiffness "
                 f"{self.tuned.nominal_value:.4g}{unit} tuned, {self.nominal.nominal_value:.4g}{unit} nominal design."]
        if not self.tuned.feasible:
            lines.append("The constraints are NOT met by the tuned controller (no feasible candidate was found).")
        for c, iv0 in zip(self.certificate, self.nominal_intervals):
            lo, hi = c.requested
            if c.interval is None:
                lines.append(f"Joint {c.joint + 1}: the tuned loop is unstable at the nominal stiffness; nothing is "
                             f"certified.")
                continue
            got = _fmt_interval(c.interval)
            before = "unstable at the nominal" if iv0 is None else _fmt_interval(iv0)
            if c.contains:
                lines.append(f"Joint {c.joint + 1}: certified stable on {got} N m/rad, which contains the requested "
                             f"[{lo:.4g}, {hi:.4g}] (nominal design: {before}).")
            else:
                lines.append(f"Joint {c.joint + 1}: NOT certified over the requested [{lo:.4g}, {hi:.4g}] N m/rad: "
                             f"this structure, as tuned, is stable only on {got} (the widest range achieved here; "
                             f"nominal design: {before}).")
        return "\n".join(lines)


def _fmt_interval(iv: StabilityInterval) -> str:
    lo = f"{iv.lower:.4g}" if iv.lower is not None else f"<{iv.search_range[0]:.4g} (no end found)"
    hi = f"{iv.upper:.4g}" if iv.upper is not None else f">{iv.search_range[1]:.4g} (no end found)"
    return f"[{lo}, {hi}]"
