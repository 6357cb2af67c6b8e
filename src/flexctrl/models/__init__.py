"""Models: per-link (:mod:`.link`), coupled nonlinear (:mod:`.arm`) and linearised (:mod:`.linearize`).

Data flow: :mod:`.lumping` (the tip body each link's mode problem sees) -> :mod:`.link` and
:mod:`.arm` (CasADi energies -> nonlinear dynamics) -> :mod:`.linearize` (named StateSpace).
"""

from .arm import ArmDynamics, ArmSymbolic, arm_dynamics, arm_symbolic
from .link import LinkModel, link_model
from .linearize import CoupledModel, coupled_model, static_equilibrium
from .lumping import LumpingPolicy, lumped_tip_bodies

__all__ = [
    "ArmDynamics", "ArmSymbolic", "arm_dynamics", "arm_symbolic", "LinkModel", "link_model", "CoupledModel",
    "coupled_model", "static_equilibrium", "LumpingPolicy", "lumped_tip_bodies",
]
