"""Robustness against the uncertain joint stiffness (DESIGN section 4).

Data flow: :mod:`.truth` (truth plants at any stiffness: new roots, new modes) ->
:mod:`.closed_loop` (the sampled linear loop) -> :mod:`.interval` (stability and its interval) and
:mod:`.evaluate` (one sample: stability, damping, margins, manoeuvre metrics).
"""

from .closed_loop import closed_loop, closed_loop_matrix, closed_loop_modes
from .evaluate import evaluate_sample, loop_at_input
from .interval import StabilityInterval, spectral_radius, stability_interval
from .truth import TruthPlants, with_joint_stiffness

__all__ = [
    "closed_loop", "closed_loop_matrix", "closed_loop_modes", "evaluate_sample", "loop_at_input",
    "StabilityInterval", "spectral_radius", "stability_interval", "TruthPlants", "with_joint_stiffness",
]
