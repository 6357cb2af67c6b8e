"""Figures from result objects. Every function returns a matplotlib Figure and never shows it."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .modal.shapes import ModeShapes
from .seed import SeedFigure

__all__ = ["plot_seed_figure", "plot_mode_shapes"]

_SYMBOL = {"Lambda": r"\Lambda", "Gamma": r"\Gamma", "mu": r"\mu"}


def plot_seed_figure(fig_data: SeedFigure) -> Figure:
    """Wave number against joint stiffness K (log axis), one curve per value of the varied group."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    sym = _SYMBOL[fig_data.varied]
    for v, a, ok in zip(fig_data.values, fig_data.alpha, fig_data.admissible):
        label = rf"${sym} = {v:g}$" + ("" if ok else " (inadmissible)")
        ax.semilogx(fig_data.K, a, ls="-" if ok else "--", label=label)
    fixed = ", ".join(rf"${_SYMBOL[k]} = {v:g}$" for k, v in fig_data.fixed.items())
    ax.set_xlabel(r"joint stiffness $K = \sigma l / EI$")
    ax.set_ylabel(rf"$\alpha_{{{fig_data.link}{fig_data.mode}}}$")
    title = f"Seed Figure {fig_data.number}: link {fig_data.link}, wave number {fig_data.mode} ({fixed})"
    if fig_data.assumed:
        title += "\n" + fig_data.assumed
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return fig


def plot_mode_shapes(modes: ModeShapes, *, n_points: int = 401, length: float | None = None) -> Figure:
    """Eq. 30-normalised mode shapes Phi_j(x / l) along the link (against x in metres if ``length`` [m] given)."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    X = np.linspace(0.0, 1.0, n_points)
    for j, (a, phi) in enumerate(zip(modes.alpha, modes.evaluate(X))):
        ax.plot(X * (length or 1.0), phi, label=rf"mode {j + 1}, $\alpha = {a:.4f}$")
    ax.set_xlabel("X = x / l" if length is None else "x [m]")
    ax.set_ylabel(r"$\Phi_j$ (eq. 30 normalised)")
    ax.set_title(f"K = {modes.K:g}, Lambda = {modes.Lambda:g}, Gamma = {modes.Gamma:g}, mu = {modes.mu:g}", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return fig
