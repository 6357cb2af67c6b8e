"""Controllers and reference generators for flexible-link arms.

Every controller is an immutable description plus an explicit running state
(:mod:`flexctrl.controllers.base`): :func:`joint_pd` (collocated baseline), :func:`lqr_design` /
:func:`lqg` (LQR, LQI and LQG through python-control). Input shaping
(:mod:`flexctrl.controllers.shaping`): :func:`input_shaper` designs ZV, ZVD, ZVDD, EI, two-/three-hump
EI and specified-insensitivity shapers for one or several modes, :class:`InputShaper` is the
immutable impulse sequence, :class:`ShaperState` its running state and :func:`convolve` combines
shapers; sensitivity plots live in :mod:`flexctrl.controllers.shaping_plots`. Model predictive
control: :func:`linear_mpc` (:mod:`flexctrl.controllers.mpc`, QPs through :mod:`flexctrl.controllers.qp`)
and :func:`nonlinear_mpc` (:mod:`flexctrl.controllers.nmpc`), both CasADi.
"""

from .base import Controller, ControllerStep, LinearController
from .lqr import LQRDesign, lqg, lqr_design
from .mpc import LinearMPC, MPCSolution, MPCState, linear_mpc
from .nmpc import NMPCState, NonlinearMPC, extended_kalman_filter, nonlinear_mpc
from .pd import joint_pd
from .shaping import KINDS, InputShaper, ShaperState, convolve, input_shaper

__all__ = [
    "Controller", "ControllerStep", "LinearController", "LQRDesign", "lqg", "lqr_design", "joint_pd",
    "KINDS", "InputShaper", "ShaperState", "convolve", "input_shaper",
    "LinearMPC", "MPCSolution", "MPCState", "linear_mpc", "NonlinearMPC", "NMPCState", "extended_kalman_filter",
    "nonlinear_mpc",
]
