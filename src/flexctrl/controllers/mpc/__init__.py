"""Model predictive control of the flexible arm: linear MPC (condensed QP) and nonlinear MPC (RTI / IPOPT).

Import path kept from the single module ``flexctrl.controllers.mpc``: the names below are
re-exported from the package's modules.
"""

from .linear import QP_SOLVERS, LinearMPC, MPCSolution, MPCState, linear_mpc

__all__ = ["LinearMPC", "MPCState", "MPCSolution", "linear_mpc", "QP_SOLVERS"]
