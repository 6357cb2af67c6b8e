"""The coupled nonlinear arm (DESIGN §2.3), split along its data flow.

:mod:`.layout` (parameter vector, signal names) -> :mod:`.kinematics` (the one planar chain:
frame angles, joint and payload positions and velocities, for numpy floats and CasADi SX alike)
-> :mod:`.energies` (T and V) -> :mod:`.lagrange` (Lagrange's equations, their linearisation)
-> :mod:`.dynamics` (:class:`ArmSymbolic`, :class:`ArmDynamics`, :func:`arm_dynamics`).

Names are imported on first use (``flexctrl._lazy``), so :mod:`.kinematics` and :mod:`.layout`,
which need only numpy, can be imported (by the design loader, by the lumping) without CasADi.
"""

from typing import TYPE_CHECKING

from ..._lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "dynamics": ("ArmDynamics", "ArmSymbolic", "arm_dynamics", "arm_symbolic", "clear_arm_symbolic_cache", "global_parameters",
                 "link_parameters", "normalise_n_modes", "resolve_compile"),
    "kinematics": ("ChainPose", "RigidChain", "RigidMass", "planar_chain", "rigid_chain"),
})

if TYPE_CHECKING:
    from .dynamics import (ArmDynamics, ArmSymbolic, arm_dynamics, arm_symbolic, clear_arm_symbolic_cache,
                           global_parameters, link_parameters, normalise_n_modes, resolve_compile)
    from .kinematics import ChainPose, RigidChain, RigidMass, planar_chain, rigid_chain
