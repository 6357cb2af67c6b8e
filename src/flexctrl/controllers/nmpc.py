"""Nonlinear model predictive control (import path kept; the code lives in :mod:`flexctrl.controllers.mpc`)."""

from .mpc.nonlinear import (EKFState, ExtendedKalmanFilter, NMPCState, NonlinearMPC, StateEstimator,
                            extended_kalman_filter, nonlinear_mpc)
from .mpc.nonlinear import _RK4, _sx_rk4, _stage_function  # noqa: F401 - used by tests of the integrator

__all__ = ["NonlinearMPC", "NMPCState", "ExtendedKalmanFilter", "EKFState", "StateEstimator",
           "nonlinear_mpc", "extended_kalman_filter"]
