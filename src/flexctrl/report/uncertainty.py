"""The report's ``[uncertainty]`` section: Monte Carlo, worst case and robust stability margin of every linear loop.

For each loop the report analyses (the nominal designs, an MPC's unconstrained law, the
``[robust]`` controller), :func:`uncertainty_study` runs, on the design's truth mode count,
configuration and lumping:

- :func:`~flexctrl.robustness.uncertain_analysis.uncertainty_monte_carlo` (``samples`` draws, seeded,
  on the section's executor; rows in the resumable ``uncertainty_<loop>.jsonl``, the table in
  ``uncertainty_<loop>.csv``);
- :func:`~flexctrl.robustness.uncertain_analysis.worst_case` in the stated box (``worst_case = true``);
- :func:`~flexctrl.robustness.uncertain_analysis.robust_stability_margin` (``margin = true``).

The analyses model no computation delay, so loops with ``delay > 0`` are left out (listed with the
reason), as is a loop unstable at the nominal for the worst case and the margin (it has neither).
A failed analysis is reported as failed with its reason, never as a number.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import ParameterError, SolverError
from ..robustness.uncertain_analysis import (RobustMargin, WorstCase, robust_stability_margin,
                                             uncertainty_monte_carlo, worst_case)
from .encode import slug

__all__ = ["LoopUncertainty", "UncertaintyReport", "uncertainty_study", "results_name"]


def results_name(label: str, ext: str = "jsonl") -> str:
    """The Monte Carlo rows of one loop: ``uncertainty_<loop>.jsonl`` (or ``.csv``)."""
    return f"uncertainty_{slug(label)}.{ext}"


@dataclass(frozen=True, kw_only=True, eq=False)
class LoopUncertainty:
    """One loop's uncertainty analyses.

    Attributes
    ----------
    label : str
        The loop (as in the margins section).
    monte_carlo : SweepResult
        ``kind="uncertainty"``; one column per parameter.
    worst_case : WorstCase or None
        In the stated box (None: not asked, or no result; see ``status``).
    margin : RobustMargin or None
        The robust stability margin k* (None: not asked, or no result).
    status : str
        "ok", or why the worst case / margin has no value (e.g. unstable at the nominal).
    """

    label: str
    monte_carlo: object
    worst_case: WorstCase | None
    margin: RobustMargin | None
    status: str


@dataclass(frozen=True, kw_only=True, eq=False)
class UncertaintyReport:
    """The ``[uncertainty]`` section's results: ``loops`` per analysed loop, ``excluded`` (label, reason)."""

    spec: object
    names: tuple
    nominal: dict
    units: dict
    loops: tuple
    excluded: tuple


def _analyses(design, ctl, unc, executor, say, label):
    """(worst case, margin, status) of one loop; an unstable nominal or a failed search is a status."""
    us = design.uncertainty
    kw = dict(n_modes_truth=design.truth_modes, configuration=design.configuration, lumping=design.lumping,
              n_samples=us.search_samples, n_starts=us.starts, seed=us.seed, max_evaluations=us.max_evaluations,
              executor=executor)
    wc = km = None
    status = "ok"
    try:
        if us.worst_case:
            say(f"  worst case of {label} ...")
            wc = worst_case(ctl, design.arm, unc, **kw)
        if us.margin:
            say(f"  robust stability margin of {label} ...")
            km = robust_stability_margin(ctl, design.arm, unc, k_max=us.k_max, rtol=us.margin_rtol, **kw)
    except ParameterError as exc:  # the margin refuses a loop unstable at the nominal
        status = f"no margin: {' '.join(str(exc).split())}"
    except SolverError as exc:
        status = f"failed: {' '.join(str(exc).split())}"
    return wc, km, status


def uncertainty_study(design, loops, out: Path, *, say=lambda *a: None) -> UncertaintyReport:
    """The Monte Carlo, worst case and margin of every undelayed linear loop (module docstring)."""
    from ..robustness.uncertainty import PARAMETER_KINDS, parameter_value
    from .loops import _executor

    us, arm = design.uncertainty, design.arm
    unc = us.uncertainty()
    out.mkdir(parents=True, exist_ok=True)  # the results files grow sample by sample (resume)
    executor, close = _executor(us)
    done, excluded = [], []
    try:
        for lp in loops:
            if lp.delay != 0:
                excluded.append((lp.label, f"computation delay {lp.delay} samples: the uncertainty analyses model "
                                           "the undelayed loop"))
                continue
            say(f"  uncertainty Monte Carlo of {lp.label} ...")
            sim = dict(maneuver=design.maneuver, t_final=design.t_final, torque_limit=design.torque_limit) \
                if us.simulate else {}
            mc = uncertainty_monte_carlo(lp.controller, arm, unc, n_samples=us.samples, seed=us.seed,
                                         n_modes_truth=design.truth_modes, configuration=design.configuration,
                                         lumping=design.lumping, executor=executor,
                                         results=out / results_name(lp.label), quiet=True, **sim)
            mc.to_csv(out / results_name(lp.label, "csv"))
            wc, km, status = _analyses(design, lp.controller, unc, executor, say, lp.label)
            done.append(LoopUncertainty(label=lp.label, monte_carlo=mc, worst_case=wc, margin=km, status=status))
    finally:
        close()
    names = unc.names
    return UncertaintyReport(spec=us, names=names, nominal={n: parameter_value(arm, n) for n in names},
                             units={n: PARAMETER_KINDS[n.rstrip("0123456789")][2] for n in names},
                             loops=tuple(done), excluded=tuple(excluded))
