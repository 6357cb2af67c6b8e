"""Controllers and reference generators for flexible-link arms.

Every controller is an immutable description plus an explicit running state
(:mod:`flexctrl.controllers.base`): :func:`joint_pd` (collocated baseline), :func:`lqr_design` /
:func:`lqg` (LQR, LQI and LQG through python-control). Input shaping
(:mod:`flexctrl.controllers.shaping`): :func:`input_shaper` designs ZV, ZVD, ZVDD, EI, two-/three-hump
EI and specified-insensitivity shapers for one or several modes, :class:`InputShaper` is the
immutable impulse sequence, :class:`ShaperState` its running state and :func:`convolve` combines
shapers; sensitivity plots live in :mod:`flexctrl.controllers.shaping_plots`.
"""

from .base import Controller, ControllerStep, LinearController
from .lqr import LQRDesign, lqg, lqr_design
from .pd import joint_pd
from .shaping import KINDS, InputShaper, ShaperState, convolve, input_shaper

__all__ = [
    "Controller", "ControllerStep", "LinearController", "LQRDesign", "lqg", "lqr_design", "joint_pd",
    "KINDS", "InputShaper", "ShaperState", "convolve", "input_shaper",
]
