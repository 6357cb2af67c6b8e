"""The report's loop analyses and robustness study: margins, intervals (two mode counts), root loci, sweeps.

Every linear feedback loop the report analyses (PD, LQG/LQI, an MPC's unconstrained law; each law
once, however many entries share it) gets :func:`~flexctrl.robustness.loop_analysis.loop_analysis`
on the linear truth plant at the design's configuration, with its entry's computation delay. With
a ``[robustness]`` section each loop also gets its exact stability interval at the truth mode count
and at about twice it (:func:`doubled_modes`), the stiffness root locus over the study's range,
and the sweep or Monte Carlo study (rows in resumable ``robustness_<loop>.jsonl`` files).
Controllers without a linear loop (NMPC) are listed with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..design.limits import DEFAULT_LIMITS
from ..robustness.interval import spectral_radius, stability_interval
from ..robustness.loop_analysis import LoopAnalysis, loop_analysis
from ..robustness.root_locus import RootLocus, stiffness_root_locus
from ..robustness.truth import TruthPlants
from .encode import slug

__all__ = ["LoopEntry", "RobustnessReport", "UnstableNominal", "analyse_loops", "doubled_modes", "robustness_study",
           "ROOT_LOCUS_POINTS", "SEARCH_RANGE"]

#: stiffness samples of each root locus
ROOT_LOCUS_POINTS = 41
#: stability intervals are searched over this factor range of the nominal stiffness
SEARCH_RANGE = (1e-3, 1e3)
#: why a controller type has no linear loop to analyse
NO_LOOP_REASON = {"nmpc": "a nonlinear MPC has no linear feedback law: no margins, intervals or root locus; only "
                          "its closed-loop run speaks for it"}


@dataclass(frozen=True, kw_only=True, eq=False)
class LoopEntry:
    """One analysed feedback loop: its label, the controller closing it, who shares it, its analysis."""

    label: str
    controller: object
    delay: int
    entries: tuple
    mpc: bool
    analysis: LoopAnalysis


@dataclass(frozen=True, kw_only=True)
class UnstableNominal:
    """A loop with no stability interval: unstable at the nominal stiffness on this truth plant.

    ``spectral_radius`` max |z| of the sampled closed loop [-]; ``delay`` [samples];
    ``n_modes`` truth modes per link; ``search_range`` (for the table's layout) [N m/rad].
    """

    spectral_radius: float
    delay: int
    n_modes: tuple
    search_range: tuple
    lower = None
    upper = None


@dataclass(frozen=True, kw_only=True, eq=False)
class RobustnessReport:
    """The ``[robustness]`` section's results.

    Attributes
    ----------
    spec : RobustnessSpec
        ``spec.joint`` 0-based (shown 1-based).
    nominal : float
        Nominal stiffness of the studied joint [N m/rad].
    modes, doubled : tuple of int
        Truth modes per link, and the larger count the intervals were repeated at.
    intervals, intervals_doubled : dict of {str: StabilityInterval or UnstableNominal}
        Per loop label (empty with ``interval = false``).
    loci : dict of {str: RootLocus}
    studies : dict of {str: SweepResult}
    excluded : tuple of (str, str)
        (entry name, reason) of controllers the study leaves out.
    """

    spec: object
    nominal: float
    modes: tuple
    doubled: tuple
    intervals: dict
    intervals_doubled: dict
    loci: dict
    studies: dict
    excluded: tuple


def analyse_loops(runs, truth_linear) -> tuple:
    """One :class:`LoopEntry` per distinct feedback loop of ``runs`` (file order)."""
    out, seen = [], {}
    for r in runs:
        if r.loop is None:
            continue
        if r.loop in seen:
            seen[r.loop].append(r.spec.name)
            continue
        seen[r.loop] = [r.spec.name]
        mpc = r.spec.type == "mpc"
        ctl = r.controller.unconstrained_controller() if mpc else r.controller
        out.append((r.loop, ctl, r.spec.delay, mpc))
    return tuple(LoopEntry(label=label, controller=ctl, delay=d, entries=tuple(seen[label]), mpc=mpc,
                           analysis=loop_analysis(ctl, truth_linear, delay=d)) for label, ctl, d, mpc in out)


def doubled_modes(n_links: int, modes, *, states: int = DEFAULT_LIMITS.states) -> tuple:
    """About twice ``modes`` per link, capped so the linear truth model keeps 2 (n + sum m) <= ``states``.

    The cap lowers the largest counts first, one mode at a time, and never goes below ``modes``.
    """
    m = [2 * int(k) for k in modes]
    base = [int(k) for k in modes]
    while 2 * (n_links + sum(m)) > states and m != base:
        i = max((j for j in range(len(m)) if m[j] > base[j]), key=lambda j: m[j])
        m[i] -= 1
    return tuple(m)


def _study_range(rb, s0):
    """Stiffness range [N m/rad] of a study: the sweep's, or +/- 3 standard deviations of a Monte Carlo."""
    if rb.kind == "sweep":
        return rb.range[0] * s0, rb.range[1] * s0
    if rb.distribution == "lognormal":
        return s0 * math.exp(-3 * rb.spread), s0 * math.exp(3 * rb.spread)
    return s0 / (1 + rb.spread), s0 * (1 + rb.spread)


def _executor(rb):
    """The executor a design's robustness section names, and a function that shuts it down."""
    if rb.executor == "serial":
        return None, lambda: None
    if rb.executor == "process":
        from ..robustness.sweeps import process_pool

        pool = process_pool(rb.workers)
        return pool, lambda: pool.shutdown()
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=rb.workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client.get_executor(), close


def _studies(design, loops, out: Path, say) -> dict:
    """Sweep or Monte Carlo of each loop; rows go to a resumable results file as they finish."""
    from ..robustness.sweeps import LogNormal, Uniform, monte_carlo, sweep_1d

    rb, arm = design.robustness, design.arm
    s0 = arm.links[rb.joint].joint_stiffness
    out.mkdir(parents=True, exist_ok=True)  # the results files grow sample by sample (resume)
    executor, close = _executor(rb)
    results = {}
    try:
        for lp in loops:
            common = dict(n_modes_truth=design.truth_modes, configuration=design.configuration,
                          lumping=design.lumping, margins=False, executor=executor,
                          results=out / f"robustness_{slug(lp.label)}.jsonl", quiet=not rb.progress, delay=lp.delay)
            if rb.simulate:
                common.update(maneuver=design.maneuver, t_final=design.t_final, torque_limit=design.torque_limit)
            say(f"  {rb.kind} of {lp.label} ...")
            if rb.kind == "sweep":
                res = sweep_1d(lp.controller, arm, joint=rb.joint, stiffness_range=(rb.range[0] * s0, rb.range[1] * s0),
                               n_points=max(rb.samples, 2), interval=False, **common)
            else:
                dist = LogNormal(log_std=rb.spread) if rb.distribution == "lognormal" else \
                    Uniform(low=s0 / (1 + rb.spread), high=s0 * (1 + rb.spread))
                res = monte_carlo(lp.controller, arm, {rb.joint: dist}, n_samples=rb.samples, seed=rb.seed, **common)
            res.to_csv(out / f"robustness_{slug(lp.label)}.csv")
            results[lp.label] = res
    finally:
        close()
    return results


def _intervals(design, loops, plants) -> dict:
    rb = design.robustness
    s0 = design.arm.links[rb.joint].joint_stiffness
    out = {}
    for lp in loops:
        rho = spectral_radius(lp.controller, plants, {rb.joint: s0}, delay=lp.delay)
        if not rho < 1.0:  # no interval: the loop is unstable at the nominal on this truth plant
            out[lp.label] = UnstableNominal(spectral_radius=float(rho), delay=lp.delay, n_modes=tuple(plants.n_modes),
                                            search_range=(SEARCH_RANGE[0] * s0, SEARCH_RANGE[1] * s0))
            continue
        out[lp.label] = stability_interval(lp.controller, design.arm, joint=rb.joint, n_modes_truth=plants.n_modes,
                                           search_range=SEARCH_RANGE, plants=plants, delay=lp.delay)
    return out


def _loci(design, loops, plants) -> dict:
    rb = design.robustness
    s0 = design.arm.links[rb.joint].joint_stiffness
    rng = _study_range(rb, s0)
    out: dict[str, RootLocus] = {}
    for lp in loops:
        out[lp.label] = stiffness_root_locus(lp.controller, design.arm, joint=rb.joint, stiffness_range=rng,
                                             n_points=ROOT_LOCUS_POINTS, n_modes_truth=design.truth_modes,
                                             configuration=design.configuration, lumping=design.lumping,
                                             delay=lp.delay, plants=plants)
    return out


def robustness_study(design, runs, loops, out: Path, *, say=lambda *a: None) -> RobustnessReport:
    """Intervals (truth and doubled mode counts), root loci and the study of every loop."""
    rb, arm = design.robustness, design.arm
    plants = TruthPlants(arm, design.configuration, n_modes=design.truth_modes, lumping=design.lumping)
    m2 = doubled_modes(arm.n_links, design.truth_modes)
    intervals, doubled = {}, {}
    if rb.interval:
        say("  stability intervals ...")
        intervals = _intervals(design, loops, plants)
        say(f"  stability intervals at {list(m2)} modes per link ...")
        plants2 = TruthPlants(arm, design.configuration, n_modes=m2, lumping=design.lumping)
        doubled = _intervals(design, loops, plants2)
    say("  root loci ...")
    loci = _loci(design, loops, plants)
    studies = _studies(design, loops, out, say)
    excluded = tuple((r.spec.name, NO_LOOP_REASON.get(r.spec.type, "no linear feedback loop"))
                     for r in runs if r.loop is None)
    return RobustnessReport(spec=rb, nominal=float(arm.links[rb.joint].joint_stiffness),
                            modes=tuple(design.truth_modes), doubled=m2, intervals=intervals,
                            intervals_doubled=doubled, loci=loci, studies=studies, excluded=excluded)


def gain_margin_distances(a: LoopAnalysis) -> tuple:
    """Per joint, the smaller of |lower| and upper gain margin [dB] (inf: no crossing); empty if unstable."""
    if not a.stable:
        return ()
    lo = np.abs(np.asarray(a.gain_margin_lower_db, float))
    hi = np.asarray(a.gain_margin_upper_db, float)
    return tuple(float(v) for v in np.fmin(lo, hi))
