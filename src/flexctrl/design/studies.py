"""The design file's ``[robust]`` and ``[uncertainty]`` sections: validated specs and their cross-key rules.

:func:`robust_spec` and :func:`uncertainty_spec` take a section already checked key by key against
the schema (:mod:`.schema`, defaults filled in) and check what needs the arm and the controllers:
the tuned controller exists and is of a tunable type (pd, lqi, lqg) without computation delay
(:func:`~flexctrl.robustness.tuning.robust_tune` tunes the undelayed loop), joint numbers exist,
stiffness ranges contain the nominal; uncertain parameters are named as
:data:`flexctrl.robustness.uncertainty.PARAMETER_KINDS` (1-based link numbers), exist on the arm,
and their ranges contain the nominal value and keep it physical (positive where it must be,
damping ratios in [0, 1), a payload offset signed). Each problem is reported with its key path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError
from .schema import Problem

__all__ = ["RobustSpec", "UncertaintySpec", "robust_spec", "uncertainty_spec", "TUNABLE_TYPES"]

#: controller types [robust] can tune, and the structure each one maps to
TUNABLE_TYPES = {"pd": "PDStructure (kp, kd per joint)",
                 "lqi": "LQRStructure with integral states (Q weights, integral weights)",
                 "lqg": "LQGStructure (Q weights, Kalman process and measurement noise levels)"}


@dataclass(frozen=True, kw_only=True)
class RobustSpec:
    """The ``[robust]`` section, validated.

    Attributes
    ----------
    controller : str
        Name of the ``[[controllers]]`` entry tuned (its gains or weights are the first start).
    joints : tuple of int
        0-based joints whose stiffness is uncertain (1-based in files).
    range : tuple of float
        Stiffness factors (low, high) of each joint's nominal, low < 1 < high.
    objective : str
        "damping" or "decay".
    min_disk_margin, max_settling_time : float or None
        Constraints at the nominal truth plant (settling time [s] on the design's manoeuvre).
    n_starts, max_evaluations, n_grid, seed : int
        Options of :func:`~flexctrl.robustness.tuning.robust_tune`.
    span : float or None
        Bound factor of the structure's parameters (None: the structure's default).
    executor : str
        "serial", "process" or "dask".
    workers : int
    """

    controller: str
    joints: tuple
    range: tuple
    objective: str
    min_disk_margin: float | None
    max_settling_time: float | None
    n_starts: int
    max_evaluations: int
    n_grid: int
    seed: int
    span: float | None
    executor: str
    workers: int


@dataclass(frozen=True, kw_only=True)
class UncertaintySpec:
    """The ``[uncertainty]`` section, validated.

    Attributes
    ----------
    ranges : dict of str to (float, float)
        ``{parameter name: (low, high)}`` in SI units (each contains the nominal).
    distributions : dict of str to dict
        ``{name: {"kind": "lognormal", "log_std": s}}`` (``median`` optional) or ``{"kind": "uniform"}``.
    samples, seed : int
        Monte Carlo samples per loop and the seed of every draw.
    worst_case, margin, simulate : bool
        Which analyses run (``simulate``: the manoeuvre at every Monte Carlo sample too).
    k_max, margin_rtol : float
        Of the robust stability margin.
    starts, search_samples, max_evaluations : int
        Of each worst-case search (``n_starts``, ``n_samples``, ``max_evaluations``).
    executor : str
    workers : int
    """

    ranges: dict
    distributions: dict
    samples: int
    seed: int
    worst_case: bool
    margin: bool
    k_max: float
    margin_rtol: float
    starts: int
    search_samples: int
    max_evaluations: int
    executor: str
    workers: int
    simulate: bool

    def uncertainty(self):
        """The :class:`~flexctrl.robustness.uncertainty.Uncertainty` this section describes."""
        from ..robustness.sweeps import LogNormal
        from ..robustness.uncertainty import Uncertainty

        dists = {name: LogNormal(log_std=d["log_std"], median=d.get("median"))
                 for name, d in self.distributions.items() if d["kind"] == "lognormal"}
        return Uncertainty(dict(self.ranges), dists)


def robust_spec(r: dict, arm, controllers, problems: list) -> RobustSpec:
    """:class:`RobustSpec` of a schema-checked ``[robust]`` table; problems appended with key paths."""
    n = arm.n_links
    by_name = {c.name: c for c in controllers}
    name = r["controller"]
    spec = by_name.get(name)
    if spec is None:
        import difflib

        near = difflib.get_close_matches(name, list(by_name), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        problems.append(Problem("robust.controller", f"no [[controllers]] entry is named {name!r}; the entries are "
                                                     f"{list(by_name)}{hint}"))
    elif spec.type not in TUNABLE_TYPES:
        problems.append(Problem("robust.controller", f"{name!r} is of type {spec.type!r}; [robust] tunes types "
                                                     f"{', '.join(map(repr, TUNABLE_TYPES))} only"))
    elif spec.delay != 0:
        problems.append(Problem("robust.controller", f"{name!r} has delay = {spec.delay} samples; robust tuning "
                                                     "works on the undelayed loop: name an entry with delay = 0"))
    elif spec.options.get("anti_windup") is False:
        problems.append(Problem("robust.controller", f"{name!r} has anti_windup = false; the tuning structures build "
                                                     "the LQI with anti-windup: name an entry with anti_windup = true"))
    joints = r["joints"] if isinstance(r["joints"], list) else [r["joints"]]
    if len(set(joints)) != len(joints):
        problems.append(Problem("robust.joints", f"expected distinct joint numbers, got {joints}"))
    for i, j in enumerate(joints):
        if not 1 <= j <= n:
            problems.append(Problem(f"robust.joints[{i}]" if isinstance(r["joints"], list) else "robust.joints",
                                    f"expected a joint number in 1..{n}, got {j}"))
        elif not (0 < arm.links[j - 1].joint_stiffness < math.inf):
            problems.append(Problem("robust.joints", f"joint {j}'s nominal joint_stiffness must be finite and > 0 to "
                                                     "tune for its range"))
    rng = r["range"]
    if len(rng) != 2 or not (0 < rng[0] < 1 < rng[1] < math.inf):
        problems.append(Problem("robust.range", f"expected [low, high] factors with 0 < low < 1 < high (the range "
                                                f"must contain the nominal stiffness), got {rng}"))
    return RobustSpec(controller=name, joints=tuple(int(j) - 1 for j in joints), range=tuple(float(v) for v in rng),
                      objective=r["objective"], min_disk_margin=r.get("min_disk_margin"),
                      max_settling_time=r.get("max_settling_time"), n_starts=r["n_starts"],
                      max_evaluations=r["max_evaluations"], n_grid=r["n_grid"], seed=r["seed"], span=r.get("span"),
                      executor=r["executor"], workers=r["workers"])


def _parameter_problem(name: str, lo: float, hi: float, arm) -> str | None:
    """Why ``name = [lo, hi]`` is not a usable uncertain parameter of ``arm`` (None: it is)."""
    from ..robustness.uncertainty import PARAMETER_KINDS, parameter_value

    try:  # names, link numbers and the payload's existence, as the Python API checks them
        v = parameter_value(arm, name)
    except ParameterError as exc:
        return str(exc)
    kind = name.rstrip("0123456789")
    unit = PARAMETER_KINDS[kind][2]
    if not math.isfinite(v):
        return f"its nominal value is {v:g} {unit}: an infinite parameter (a rigid joint) cannot be uncertain"
    if not lo <= v <= hi:
        return (f"[{lo:g}, {hi:g}] {unit} excludes the nominal {v:g} {unit} (the design's value); choose a range "
                f"containing it, e.g. [{v / 2 if v > 0 else v - 1:g}, {v * 2 if v > 0 else v + 1:g}]")
    if kind == "damping_ratio" and not (0.0 <= lo and hi < 1.0):
        return f"a damping ratio lies in [0, 1), got [{lo:g}, {hi:g}]"
    if kind in ("payload_mass", "payload_inertia") and lo < 0:
        return f"expected low >= 0 {unit}, got [{lo:g}, {hi:g}]"
    if kind not in ("payload_mass", "payload_inertia", "payload_offset", "damping_ratio") and not lo > 0:
        return f"expected low > 0 {unit} (a physical {kind.replace('_', ' ')}), got [{lo:g}, {hi:g}]"
    return None


def _nominal(arm, name: str) -> float:
    from ..robustness.uncertainty import parameter_value

    try:
        return parameter_value(arm, name)
    except ParameterError:
        return math.nan


def _distribution_problems(dists: dict, ranges: dict, arm, problems: list) -> dict:
    out = {}
    for name, d in dists.items():
        p = f"uncertainty.distributions.{name}"
        if name not in ranges:
            problems.append(Problem(p, f"{name!r} has no range in uncertainty.parameters; add it there"))
            continue
        kind = d.get("kind")
        allowed = {"lognormal": {"kind", "log_std", "median"}, "uniform": {"kind"}}
        if kind not in allowed:
            problems.append(Problem(f"{p}.kind", f"expected \"lognormal\" or \"uniform\", got {kind!r}"))
            continue
        extra = sorted(set(d) - allowed[kind])
        if extra:
            problems.append(Problem(f"{p}.{extra[0]}", f"unknown key for kind {kind!r}; its keys are "
                                                       f"{sorted(allowed[kind])}"))
            continue
        if kind == "lognormal":
            bad = False
            if name in ranges and "median" not in d and not _nominal(arm, name) > 0:
                problems.append(Problem(f"{p}.kind", f"a log-normal draw around the nominal needs a nominal > 0; "
                                                     f"{name} is {_nominal(arm, name):g}: use \"uniform\" or give a "
                                                     "median > 0"))
                continue
            for key, required in (("log_std", True), ("median", False)):
                x = d.get(key)
                if x is None:
                    if required:
                        problems.append(Problem(f"{p}.{key}", "missing (the standard deviation of ln(value), e.g. "
                                                              "0.3)"))
                        bad = True
                    continue
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x > 0):
                    problems.append(Problem(f"{p}.{key}", f"expected a finite number > 0, got {x!r}"))
                    bad = True
            if bad:
                continue
        out[name] = dict(d)
    return out


def uncertainty_spec(u: dict, arm, problems: list) -> UncertaintySpec:
    """:class:`UncertaintySpec` of a schema-checked ``[uncertainty]`` table; problems appended with key paths."""
    ranges = {}
    for name, (lo, hi) in u["parameters"].items():
        why = _parameter_problem(name, float(lo), float(hi), arm)
        if why:
            problems.append(Problem(f"uncertainty.parameters.{name}", why))
        else:
            ranges[name] = (float(lo), float(hi))
    dists = _distribution_problems(u.get("distributions", {}), u["parameters"], arm, problems)
    return UncertaintySpec(ranges=ranges, distributions=dists, samples=u["samples"], seed=u["seed"],
                           worst_case=u["worst_case"], margin=u["margin"], k_max=float(u["k_max"]),
                           margin_rtol=float(u["margin_rtol"]), starts=u["starts"], search_samples=u["search_samples"],
                           max_evaluations=u["max_evaluations"], executor=u["executor"], workers=u["workers"],
                           simulate=u["simulate"])
