"""Everything a report shows, computed before a line of it is written: the :class:`Report` object.

:func:`compute_report` runs the stages in the data flow's order - the seed's dimensionless study,
each link's modes, the design and truth models, the controllers' runs on the truth plant
(:mod:`.runs`) and the ``[robust]`` tuned controller's (:mod:`.robust`), the loop analyses and
robustness study (:mod:`.loops`), the ``[uncertainty]`` analyses (:mod:`.uncertainty`), the findings
(:mod:`.findings`) - and returns a frozen :class:`Report`. The markdown (:mod:`.markdown`) and the
files (:mod:`.files`) are pure functions of it. The only files written during the computation are
the robustness and uncertainty studies' sample-by-sample results (what lets an interrupted run
resume).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..models.arm import arm_dynamics
from ..models.linearize import coupled_model
from ..models.lumping import lumped_tip_bodies
from ..modal.roots import wave_numbers
from ..params import dimensionless_groups, wave_number_to_hz
from . import findings as fd
from .loops import UnstableNominal, analyse_loops, gain_margin_distances, robustness_study
from .runs import run_controllers

__all__ = ["Report", "compute_report"]


@dataclass(frozen=True, kw_only=True, eq=False)
class Report:
    """Every number and result object of one report.

    Attributes
    ----------
    design : Design
    source_label : str
        How the design file is named in the report (the path the user gave, or "NAME (bundled)").
    seed_figures : tuple of SeedFigure
    links : tuple of dict
        Per link (1-based ``link``): groups K, Lambda, Gamma, mu, wave numbers ``alpha`` and
        clamped-shaft ``frequency_hz``.
    design_model, truth_linear : CoupledModel or None
        The linearised design model and the linear truth model (truth mode count).
    runs : tuple of ControllerRun
    loops : tuple of LoopEntry
    robustness : RobustnessReport or None
    robust : RobustReport or None
        The ``[robust]`` tuning (its controller is also among ``runs`` and ``loops``).
    uncertainty : UncertaintyReport or None
        The ``[uncertainty]`` analyses of every undelayed linear loop.
    findings : Findings or None
    run_seconds : float
        Time the computation took [s].
    """

    design: object
    source_label: str
    seed_figures: tuple = ()
    links: tuple = ()
    design_model: object = None
    truth_linear: object = None
    runs: tuple = ()
    loops: tuple = ()
    robustness: object = None
    robust: object = None
    uncertainty: object = None
    findings: fd.Findings | None = None
    run_seconds: float = 0.0

    @property
    def diverged(self) -> tuple:
        """Runs that diverged."""
        return tuple(r for r in self.runs if r.result.diverged)


def _seed_figures(design) -> tuple:
    from ..seed import seed_figure

    figures = design.seed_figures["figures"]
    figures = figures if isinstance(figures, list) else [figures]
    return tuple(seed_figure(int(n), n_K=int(design.seed_figures["samples"])) for n in figures)


def _links(design) -> tuple:
    arm = design.arm
    out = []
    for i, (link, tip, m) in enumerate(zip(arm.links, lumped_tip_bodies(arm, design.lumping), design.truth_modes)):
        g = dimensionless_groups(link, tip)
        alpha = wave_numbers(*g.as_tuple(), n_modes=m)
        out.append(dict(link=i + 1, K=g.K, Lambda=g.Lambda, Gamma=g.Gamma, mu=g.mu, alpha=alpha.tolist(),
                        frequency_hz=wave_number_to_hz(alpha, link).tolist()))
    return tuple(out)


def _worst(values) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


def run_figures(runs) -> tuple:
    """The :class:`~.findings.RunFigures` of the runs (worst joint / link)."""
    out = []
    for r in runs:
        m = r.metrics
        out.append(fd.RunFigures(name=r.spec.name, loop=r.loop, diverged=m.diverged, settled=all(m.settled),
                                 settling_time=_worst(m.settling_time),
                                 residual_vibration=_worst(m.residual_vibration_peak), ee_error=m.ee_error,
                                 peak_torque=_worst(m.peak_torque)))
    return tuple(out)


def _ends(si):
    return fd.UNSTABLE if isinstance(si, UnstableNominal) else (si.lower, si.upper)


def loop_figures(loops, robustness) -> tuple:
    """The :class:`~.findings.LoopFigures` of the analysed loops (intervals when the study computed them)."""
    out = []
    for lp in loops:
        a = lp.analysis
        iv = iv2 = None
        nominal = search = None
        if robustness is not None and lp.label in robustness.intervals:
            si, si2 = robustness.intervals[lp.label], robustness.intervals_doubled[lp.label]
            iv, iv2 = (_ends(si), _ends(si2))
            nominal, search = robustness.nominal, tuple(si.search_range)
        out.append(fd.LoopFigures(name=lp.label, entries=lp.entries, stable=a.stable, delay=lp.delay,
                                  disk_margin=float(a.disk_margin) if a.stable else None,
                                  gain_margins_db=gain_margin_distances(a),
                                  phase_margins_deg=tuple(map(float, a.phase_margin_deg)) if a.stable else (),
                                  nominal=nominal, interval=iv, search_range=search, interval_doubled=iv2))
    return tuple(out)


def _iv_ends(iv):
    return fd.UNSTABLE if iv is None else (iv.lower, iv.upper)


def robust_figures(rep) -> fd.RobustFigures:
    """The :class:`~.findings.RobustFigures` of a :class:`~.robust.RobustReport`."""
    t = rep.tuning
    search = tuple(tuple(c.interval.search_range) if c.interval is not None else (
        tuple(iv.search_range) if iv is not None else (math.nan, math.nan))
        for c, iv in zip(t.certificate, t.nominal_intervals))
    return fd.RobustFigures(name=rep.tuned_spec.name, nominal_name=rep.entry.name, objective=t.objective,
                            joints=tuple(c.joint + 1 for c in t.certificate),
                            requested=tuple(tuple(c.requested) for c in t.certificate),
                            tuned=tuple(_iv_ends(c.interval) for c in t.certificate),
                            nominal=tuple(_iv_ends(iv) for iv in t.nominal_intervals), search_ranges=search,
                            certified=t.certified, feasible=t.tuned.feasible, worst_case=t.tuned.worst_case,
                            nominal_worst_case=t.nominal.worst_case)


def margin_figures(unc) -> tuple:
    """The :class:`~.findings.MarginFigures` of the loops whose margin was asked for."""
    if unc is None or not unc.spec.margin:
        return ()
    return tuple(fd.MarginFigures(name=lu.label, margin=None, status=lu.status) if lu.margin is None else
                 fd.MarginFigures(name=lu.label, margin=lu.margin.margin, margin_upper=lu.margin.margin_upper,
                                  covers=lu.margin.covers_stated_ranges) for lu in unc.loops)


def _controllers(design, dm, tl, out: Path, say) -> dict:
    """Runs (with the robust controller's), loop analyses, robustness and uncertainty studies, findings."""
    from .robust import robust_design, robust_run
    from .uncertainty import uncertainty_study

    truth = arm_dynamics(design.arm, n_modes=design.truth_modes, lumping=design.lumping) \
        if design.truth == "nonlinear" else tl
    runs = run_controllers(design, dm, truth, say=say)
    robust = None
    if design.robust is not None:
        robust = robust_design(design, say=say)
        say(f"controller {robust.tuned_spec.name} ...")
        runs = runs + (robust_run(design, truth, robust),)
    say("loop analysis ...")
    loops = analyse_loops(runs, tl)
    rob = None
    if design.robustness is not None:
        say("robustness ...")
        rob = robustness_study(design, runs, loops, Path(out), say=say)
    unc = None
    if design.uncertainty is not None:
        say("uncertainty ...")
        unc = uncertainty_study(design, loops, Path(out), say=say)
    f = fd.findings(run_figures(runs), loop_figures(loops, rob), modes=rob.modes if rob else None,
                    doubled_modes=rob.doubled if (rob and rob.intervals) else None,
                    robust=robust_figures(robust) if robust is not None else None, margins=margin_figures(unc))
    return dict(runs=runs, loops=loops, robustness=rob, robust=robust, uncertainty=unc, findings=f)


def compute_report(design, out: Path, *, say=lambda *a: None, source_label: str | None = None) -> Report:
    """Compute every part of ``design``'s report (``out``: where the resumable study rows go)."""
    t0 = time.perf_counter()
    parts: dict = dict(design=design, source_label=source_label or design.source)
    if design.seed_figures:
        say("seed figures ...")
        parts["seed_figures"] = _seed_figures(design)
    if design.arm is not None:
        say("modal analysis ...")
        parts["links"] = _links(design)
        say("models ...")
        kw = dict(n_modes=design.design_modes, lumping=design.lumping)
        dm = coupled_model(design.arm, design.configuration, **kw)
        tl = coupled_model(design.arm, design.configuration, n_modes=design.truth_modes, lumping=design.lumping)
        parts.update(design_model=dm, truth_linear=tl)
        if design.controllers:
            parts.update(_controllers(design, dm, tl, out, say))
    return Report(run_seconds=time.perf_counter() - t0, **parts)


def frequencies_hz(model) -> np.ndarray:
    """Undamped natural frequencies of a linearised model [Hz]."""
    return model.natural_frequencies / (2 * np.pi)
