"""Nonlinear model predictive control: the import path of the former module, kept.

The code lives in the package :mod:`flexctrl.controllers.mpc`: the controller in
:mod:`~flexctrl.controllers.mpc.nonlinear`, its builder in :mod:`~flexctrl.controllers.mpc.nonlinear_design`,
the extended Kalman filter in :mod:`~flexctrl.controllers.mpc.estimators`, the RK4 in
:mod:`~flexctrl.controllers.mpc.integration`.
"""

from .mpc.estimators import EKFState, ExtendedKalmanFilter, StateEstimator, extended_kalman_filter
from .mpc.nonlinear import NMPCState, NMPCWorkspace, NonlinearMPC
from .mpc.nonlinear_design import nonlinear_mpc
from .mpc.integration import clear_stage_cache
from .mpc.solution import MPCSolution

__all__ = ["NonlinearMPC", "NMPCState", "NMPCWorkspace", "ExtendedKalmanFilter", "EKFState", "StateEstimator",
           "MPCSolution", "nonlinear_mpc", "extended_kalman_filter", "clear_stage_cache"]
