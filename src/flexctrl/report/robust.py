"""The report's ``[robust]`` section: the tuned controller, its certificate, and its run beside the others.

:func:`robust_design` builds the tuning structure of the named ``[[controllers]]`` entry
(:func:`~flexctrl.design.builders.robust_structure`: its gains or weights are the first start),
calls :func:`~flexctrl.robustness.tuning.robust_tune` over each tuned joint's range (the factors of
``robust.range`` times its nominal stiffness) with the section's constraints at the nominal truth
plant, on the truth mode count, the design's configuration and lumping, and returns a
:class:`RobustReport`. :func:`robust_run` then runs the tuned controller on the truth plant like
every entry, as ``"<controller> (robust)"`` (unshaped: a shaper is not part of the feedback law),
so it joins the comparison, the loop analyses and the robustness study.
:func:`plot_tuning_history` draws the optimiser's history (one figure, compute first, plot
separately).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..design.builders import robust_structure, tuned_options, tuning_constraints
from ..robustness.tuning import RobustTuning, robust_tune
from .encode import slug
from .runs import ControllerRun, _simulate, loop_key

__all__ = ["RobustReport", "robust_design", "robust_run", "robust_name", "plot_tuning_history"]


def robust_name(controller: str) -> str:
    """The label of the tuned controller in the report: ``"<controller> (robust)"``."""
    return f"{controller} (robust)"


@dataclass(frozen=True, kw_only=True, eq=False)
class RobustReport:
    """The ``[robust]`` section's results.

    Attributes
    ----------
    spec : RobustSpec
        The section (joints 0-based).
    entry : ControllerSpec
        The ``[[controllers]]`` entry tuned (its values: the nominal design, the first start).
    tuned_spec : ControllerSpec
        The tuned controller as an entry (name ``"<controller> (robust)"``, tuned values in its options).
    structure : str
        The structure's class name (PDStructure, LQRStructure, LQGStructure).
    tuning : RobustTuning
        The result of :func:`~flexctrl.robustness.tuning.robust_tune`.
    nominal_stiffness : dict
        ``{joint (0-based): sigma_0 [N m/rad]}`` of the tuned joints.
    initial, bounds : dict
        ``{parameter: value}`` of the nominal design and ``{parameter: (lower, upper)}`` searched.
    seconds : float
        Wall-clock time of the tuning [s].
    """

    spec: object
    entry: object
    tuned_spec: object
    structure: str
    tuning: RobustTuning
    nominal_stiffness: dict
    initial: dict
    bounds: dict
    seconds: float


def robust_design(design, *, say=lambda *a: None) -> RobustReport:
    """Tune the ``[robust]`` section's controller (module docstring) on the section's executor."""
    from .loops import _executor

    rs, arm = design.robust, design.arm
    entry = next(c for c in design.controllers if c.name == rs.controller)
    structure = robust_structure(rs, entry, design)
    s0 = {j: float(arm.links[j].joint_stiffness) for j in rs.joints}
    ranges = {j: (rs.range[0] * s, rs.range[1] * s) for j, s in s0.items()}
    say(f"robust tuning of {entry.name} ({type(structure).__name__}, {rs.n_starts} starts x "
        f"{rs.max_evaluations} evaluations, executor {rs.executor}) ...")
    executor, close = _executor(rs)
    t0 = time.perf_counter()
    try:
        res = robust_tune(structure, arm, joints=rs.joints, stiffness_range=ranges, n_modes_truth=design.truth_modes,
                          objective=rs.objective, constraints=tuning_constraints(rs, design), seed=rs.seed,
                          executor=executor, n_starts=rs.n_starts, n_grid=rs.n_grid,
                          max_evaluations=rs.max_evaluations, configuration=design.configuration,
                          lumping=design.lumping)
    finally:
        close()
    seconds = time.perf_counter() - t0
    tuned = dataclasses.replace(entry, name=robust_name(entry.name), options=tuned_options(entry, res.parameters))
    return RobustReport(spec=rs, entry=entry, tuned_spec=tuned, structure=type(structure).__name__, tuning=res,
                        nominal_stiffness=s0, initial=dict(zip(structure.names, map(float, structure.initial))),
                        bounds={n: (float(a), float(b)) for n, a, b in zip(structure.names, structure.lower,
                                                                          structure.upper)},
                        seconds=seconds)


def robust_run(design, truth, rep: RobustReport) -> ControllerRun:
    """The tuned controller's closed-loop run on the truth plant (the entries' runs: same manoeuvre, metrics)."""
    spec = rep.tuned_spec
    res, m = _simulate(design, truth, rep.tuning.controller, spec)
    return ControllerRun(spec=spec, controller=rep.tuning.controller, result=res, metrics=m, loop=spec.name,
                         loop_key=loop_key(spec), shaper=None, slug=slug(spec.name))


def plot_tuning_history(rep: RobustReport):
    """The optimiser's history: the worst-case figure of each start's best vertex per iteration.

    Feasible iterations (constraints met) are filled markers, infeasible ones open; the dashed line
    is the nominal design's worst case, the dotted line the tuned one's (verified on the fine grid).
    Returns a matplotlib Figure.
    """
    from matplotlib.figure import Figure

    t = rep.tuning
    label = "worst-case least damping ratio [-]" if t.objective == "damping" else "worst-case least decay rate [1/s]"
    fig = Figure(figsize=(6.4, 3.6), constrained_layout=True)
    ax = fig.add_subplot()
    starts = sorted({h.start for h in t.history})
    for k in starts:
        hs = [h for h in t.history if h.start == k]
        it = np.array([h.iteration for h in hs])
        w = np.array([h.worst_case for h in hs])
        ok = np.array([h.feasible for h in hs])
        (line,) = ax.plot(it, w, lw=1.0, label=f"start {k + 1}" + (" (nominal design)" if k == 0 else ""))
        ax.plot(it[ok], w[ok], "o", ms=3, color=line.get_color())
        ax.plot(it[~ok], w[~ok], "o", ms=3, mfc="none", color=line.get_color())
    ax.axhline(t.nominal.worst_case, ls="--", color="k", lw=0.8, label="nominal design")
    ax.axhline(t.tuned.worst_case, ls=":", color="k", lw=0.8, label="tuned (fine grid)")
    ax.set_xlabel("Nelder-Mead iteration (best vertex)")
    ax.set_ylabel(label)
    ax.set_title(f"{rep.tuned_spec.name}: optimiser history (open: constraints violated)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return fig
