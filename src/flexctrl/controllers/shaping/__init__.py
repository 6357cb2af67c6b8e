"""Input shapers (see :mod:`flexctrl.controllers.shaping.core`)."""

from .core import KINDS, InputShaper, ShaperState, _ei_singhose_fit, convolve, input_shaper

__all__ = ["KINDS", "InputShaper", "ShaperState", "input_shaper", "convolve"]
