"""Robustness against the uncertain joint stiffness (DESIGN section 4).

Data flow: :mod:`.truth` (truth plants at any stiffness: new roots, new modes) ->
:mod:`.closed_loop` (the sampled linear loop) -> :mod:`.interval` (stability and its interval) and
:mod:`.evaluate` (one sample: stability, damping, margins, manoeuvre metrics) -> :mod:`.sweeps` (1-D, 2-D, Monte Carlo
and shaper sweeps on any executor, resumable) -> :mod:`.results` (results file, :class:`SweepResult`)
-> :mod:`.plots` (figures from results).
"""

from .closed_loop import closed_loop, closed_loop_matrix, closed_loop_modes
from .evaluate import evaluate_sample, loop_at_input, loop_margins
from .interval import StabilityInterval, spectral_radius, stability_interval
from .results import ResultsFile, SweepResult, read_results
from .sweeps import LogNormal, Uniform, blas_threads, monte_carlo, process_pool, shaper_sweep, sweep_1d, sweep_2d
from .truth import TruthPlants, with_joint_stiffness

__all__ = [
    "closed_loop", "closed_loop_matrix", "closed_loop_modes", "evaluate_sample", "loop_at_input", "loop_margins",
    "StabilityInterval", "spectral_radius", "stability_interval", "TruthPlants", "with_joint_stiffness",
    "SweepResult", "ResultsFile", "read_results",
    "LogNormal", "Uniform", "sweep_1d", "sweep_2d", "monte_carlo", "shaper_sweep", "process_pool", "blas_threads",
]
