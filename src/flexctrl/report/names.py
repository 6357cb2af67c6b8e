"""File names of the report's figures and tables, in one place (the markdown links what the files write)."""

from __future__ import annotations

from .encode import slug

__all__ = ["COMPARISON", "ROBUSTNESS_COMPARISON", "ROBUST_HISTORY", "seed", "has_study_figure", "response", "timeseries", "singular_values", "loop_gains",
           "root_locus", "study", "has_comparison"]

COMPARISON = "comparison.png"
ROBUSTNESS_COMPARISON = "robustness_comparison.png"
ROBUST_HISTORY = "robust_history.png"


def seed(n: int) -> str:
    """The seed's Figure n."""
    return f"seed_figure_{int(n):02d}.png"


def response(name: str) -> str:
    """One run's response figure."""
    return f"response_{slug(name)}.png"


def timeseries(name: str) -> str:
    """One run's time series (CSV)."""
    return f"timeseries_{slug(name)}.csv"


def singular_values(label: str) -> str:
    """Singular values of L, S, T of one loop."""
    return f"loop_singular_values_{slug(label)}.png"


def loop_gains(label: str) -> str:
    """Bode diagrams of one loop's joint loop gains."""
    return f"loop_gains_{slug(label)}.png"


def root_locus(label: str) -> str:
    """One loop's stiffness root locus."""
    return f"root_locus_{slug(label)}.png"


def study(label: str) -> str:
    """One loop's sweep or Monte Carlo figure."""
    return f"robustness_{slug(label)}.png"


def has_study_figure(result) -> bool:
    """Whether a study's results have a sample to plot (a sample whose computation failed has none)."""
    return bool(result.n_samples) and not bool(result.failed.all())


def has_comparison(report) -> bool:
    """Whether the report has a robustness comparison figure (a sweep of two or more loops)."""
    rb = report.robustness
    return rb is not None and rb.spec.kind == "sweep" and len(rb.studies) > 1
