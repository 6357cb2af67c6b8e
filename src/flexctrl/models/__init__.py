"""Models: per-link (:mod:`.link`), coupled nonlinear (:mod:`.arm`) and linearised (:mod:`.linearize`).

Data flow: :mod:`.lumping` (the tip body each link's mode problem sees) -> :mod:`.link` and
:mod:`.arm` (layout, kinematics, CasADi energies -> nonlinear dynamics) -> :mod:`.linearize`
(named StateSpace) -> :mod:`.discretize` (the one zero-order hold).
Names are imported on first use (``flexctrl._lazy``), so reading a design file, which needs only
:class:`LumpingPolicy`, does not load CasADi.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "arm": ("ArmDynamics", "ArmSymbolic", "arm_dynamics", "arm_symbolic"),
    "link": ("LinkModel", "link_model"),
    "linearize": ("CoupledModel", "coupled_model", "static_equilibrium"),
    "lumping": ("LumpingPolicy", "lumped_tip_bodies"),
})

if TYPE_CHECKING:
    from .arm import ArmDynamics, ArmSymbolic, arm_dynamics, arm_symbolic
    from .link import LinkModel, link_model
    from .linearize import CoupledModel, coupled_model, static_equilibrium
    from .lumping import LumpingPolicy, lumped_tip_bodies
