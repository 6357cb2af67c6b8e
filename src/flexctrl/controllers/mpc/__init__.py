"""Model predictive control of the flexible arm, split along the data flow.

* :mod:`~flexctrl.controllers.mpc.checks` - argument checks both MPCs share;
* :mod:`~flexctrl.controllers.mpc.estimators` - the linear MPC's Kalman filter, the EKF;
* :mod:`~flexctrl.controllers.mpc.condensed` - the linear MPC's condensed QP (matrices once, vectors per step);
* :mod:`~flexctrl.controllers.mpc.linear` - :class:`LinearMPC` and its running state;
* :mod:`~flexctrl.controllers.mpc.linear_design` - :func:`linear_mpc`, the builder, and its option records;
* :mod:`~flexctrl.controllers.mpc.integration` - the NMPC's RK4 with sensitivities and its JIT policy;
* :mod:`~flexctrl.controllers.mpc.nonlinear` - :class:`~flexctrl.controllers.mpc.nonlinear.NonlinearMPC` (RTI / IPOPT);
* :mod:`~flexctrl.controllers.mpc.nonlinear_design` - :func:`~flexctrl.controllers.mpc.nonlinear_design.nonlinear_mpc`;
* :mod:`~flexctrl.controllers.mpc.solution` - :class:`MPCSolution`, the one result type of both.

The QP solver plumbing is :mod:`flexctrl.controllers.qp`. The import path of the former single
module is kept: ``from flexctrl.controllers.mpc import linear_mpc, LinearMPC, MPCSolution, MPCState``.
"""

from ..base import Status
from ..qp import QP_SOLVERS
from .linear import LinearMPC, MPCState, MPCWorkspace
from .linear_design import OutputLimitOptions, QPOptions, linear_mpc
from .solution import MPCSolution

__all__ = ["LinearMPC", "MPCState", "MPCWorkspace", "MPCSolution", "Status", "linear_mpc", "QP_SOLVERS",
           "OutputLimitOptions", "QPOptions"]
