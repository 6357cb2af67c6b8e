"""Sensitivity plots of input shapers, kept importable here (they live in :mod:`flexctrl.controllers.shaping.plots`).

``from flexctrl.controllers.shaping_plots import plot_sensitivity`` keeps working; new code imports
from :mod:`flexctrl.controllers.shaping.plots`, where :func:`~flexctrl.controllers.shaping.plots.plot_sensitivity`
is documented.
"""

from .shaping.plots import plot_sensitivity

__all__ = ["plot_sensitivity"]
