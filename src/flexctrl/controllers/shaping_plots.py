"""Plots for input shapers: kept importable here; they live in :mod:`flexctrl.controllers.shaping.plots`."""

from .shaping.plots import plot_sensitivity

__all__ = ["plot_sensitivity"]
