"""flexctrl: control design for planar flexible-link arms with elastic joints.

The pipeline runs one way: :mod:`flexctrl.params` (SI parameters and the seed's dimensionless
groups) -> :mod:`flexctrl.modal` (frequency equation, certified wave numbers, eq. 30 modes) ->
:mod:`flexctrl.models` (per-link, coupled nonlinear, linearised) -> :mod:`flexctrl.controllers`
-> :mod:`flexctrl.simulation` -> :mod:`flexctrl.robustness` -> :mod:`flexctrl.report`.

The names most users need are available here, e.g. ``flexctrl.wave_numbers``,
``flexctrl.coupled_model``, ``flexctrl.input_shaper``, ``flexctrl.simulate``,
``flexctrl.closed_loop``, ``flexctrl.stability_interval``. They are imported on first use
(PEP 562), so ``import flexctrl`` and the command line stay quick: the numerical back ends
(numba, CasADi, python-control) load only when something needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import attach
from .errors import (
    InadmissibleTipBodyError,
    InadmissibleTipBodyWarning,
    NotCertifiedWarning,
    ParameterError,
    SolverError,
)

__version__ = "0.1.0"

__getattr__, __dir__, _lazy_names = attach(__name__, {
    "params": ("Arm", "DimensionlessGroups", "Link", "Payload", "TipBody", "dimensionless_groups",
               "rad_per_s_to_wave_number", "time_scale", "wave_number_to_hz", "wave_number_to_rad_per_s"),
    "modal": ("ModeShapes", "characteristic_function", "count_wave_numbers_below", "eq25",
              "frequency_determinant", "frequency_matrix", "mode_shapes", "wave_numbers"),
    "models": ("ArmDynamics", "CoupledModel", "LinkModel", "LumpingPolicy", "arm_dynamics", "coupled_model",
               "link_model", "lumped_tip_bodies", "static_equilibrium"),
    "controllers": ("ControllerStep", "LinearController", "LQRDesign", "joint_pd", "lqr_design", "lqg",
                    "InputShaper", "ShaperState", "convolve", "input_shaper", "LinearMPC", "linear_mpc",
                    "NonlinearMPC", "nonlinear_mpc"),
    "simulation": ("Maneuver", "SimulationResult", "Metrics", "simulate", "metrics"),
    "robustness": ("closed_loop", "stability_interval", "StabilityInterval", "TruthPlants", "evaluate_sample",
                   "sweep_1d", "sweep_2d", "monte_carlo", "shaper_sweep", "SweepResult", "read_results",
                   "Uniform", "LogNormal"),
    "performance": ("MOVE_FLOOR",),
    "robustness.loop_analysis": ("loop_analysis", "LoopAnalysis", "LoopFrequencyResponse"),
    "robustness.root_locus": ("stiffness_root_locus", "RootLocus"),
    "robustness.uncertainty": ("Uncertainty",),
    "robustness.uncertain_analysis": ("uncertainty_monte_carlo", "worst_case", "robust_stability_margin",
                                      "WorstCase", "RobustMargin"),
    "robustness.tuning": ("robust_tune", "RobustTuning", "TuningConstraints"),
    "robustness.structures": ("PDStructure", "LQRStructure", "LQGStructure"),
    "controllers.hinf": ("hinf_design", "HinfDesign"),
    "controllers.shaping": ("ShaperStep", "clear_shaper_caches"),
    "identification.frequencies": ("MeasuredFrequency", "ClampedLinkMode", "CoupledArmMode"),
    "identification.fit": ("identify_stiffness",),
    "identification.results": ("Identification",),
    "identification.frf": ("frequency_response_estimate", "modal_peaks"),
    "identification.output_error": ("output_error_fit",),
    "identification.stability": ("stable_over",),
    "design": ("Design", "load_design"),
    "design.validation": ("validate_design",),
    "report": ("run_design",),
})
__all__ = [
    "InadmissibleTipBodyError", "InadmissibleTipBodyWarning", "NotCertifiedWarning", "ParameterError",
    "SolverError", *_lazy_names,
]

if TYPE_CHECKING:  # static analysers and IDEs see the names eagerly
    from .controllers import (ControllerStep, InputShaper, LinearController, LinearMPC, LQRDesign, NonlinearMPC,
                              ShaperState, convolve, input_shaper, joint_pd, linear_mpc, lqg, lqr_design,
                              nonlinear_mpc)
    from .design import Design, load_design
    from .modal import (ModeShapes, characteristic_function, count_wave_numbers_below, eq25, frequency_determinant,
                        frequency_matrix, mode_shapes, wave_numbers)
    from .models import (ArmDynamics, CoupledModel, LinkModel, LumpingPolicy, arm_dynamics, coupled_model, link_model,
                         lumped_tip_bodies, static_equilibrium)
    from .params import (Arm, DimensionlessGroups, Link, Payload, TipBody, dimensionless_groups,
                         rad_per_s_to_wave_number, time_scale, wave_number_to_hz, wave_number_to_rad_per_s)
    from .report import run_design
    from .robustness import (LogNormal, StabilityInterval, SweepResult, TruthPlants, Uniform, closed_loop,
                             evaluate_sample, monte_carlo, read_results, shaper_sweep, stability_interval, sweep_1d,
                             sweep_2d)
    from .simulation import Maneuver, Metrics, SimulationResult, metrics, simulate
    from .performance import MOVE_FLOOR
    from .robustness.loop_analysis import LoopAnalysis, LoopFrequencyResponse, loop_analysis
    from .robustness.root_locus import RootLocus, stiffness_root_locus
    from .robustness.uncertainty import Uncertainty
    from .robustness.uncertain_analysis import (RobustMargin, WorstCase, robust_stability_margin,
                                                uncertainty_monte_carlo, worst_case)
    from .robustness.tuning import RobustTuning, TuningConstraints, robust_tune
    from .robustness.structures import LQGStructure, LQRStructure, PDStructure
    from .controllers.hinf import HinfDesign, hinf_design
    from .controllers.shaping import ShaperStep, clear_shaper_caches
    from .design.validation import validate_design
    from .identification.fit import identify_stiffness
    from .identification.frequencies import ClampedLinkMode, CoupledArmMode, MeasuredFrequency
    from .identification.frf import frequency_response_estimate, modal_peaks
    from .identification.output_error import output_error_fit
    from .identification.results import Identification
    from .identification.stability import stable_over
