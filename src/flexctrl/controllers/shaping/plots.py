r"""Plots for input shapers (kept apart from the designs and analysis: compute first,
plot separately).

Only :func:`plot_sensitivity` lives here. It never calls :func:`matplotlib.pyplot.show`; it
returns the :class:`matplotlib.figure.Figure` so callers decide whether to save or show it.

References
----------
.. [1] N. C. Singer and W. P. Seering, "Preshaping command inputs to reduce system vibration",
   ASME J. Dyn. Sys., Meas., Control 112(1):76-82, 1990 (sensitivity curves).
.. [2] W. Singhose, "Command shaping for flexible systems: a review of the first 50 years",
   Int. J. Precision Engineering and Manufacturing 10(4):153-168, 2009.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np

from flexctrl.errors import ParameterError

from .core import InputShaper
from .validation import _increasing_pair

__all__ = ["plot_sensitivity"]


def _as_items(shapers: Any) -> list[tuple[str, InputShaper]]:
    if isinstance(shapers, InputShaper):
        return [(shapers.kind, shapers)]
    if isinstance(shapers, Mapping):
        items = [(str(k), v) for k, v in shapers.items()]
    else:
        try:
            seq = list(shapers)
        except TypeError:
            raise ParameterError(
                f"shapers must be an InputShaper, a sequence of them or a mapping label -> "
                f"shaper, got {type(shapers).__name__}"
            ) from None
        items = [(getattr(s, "kind", "?"), s) for s in seq]
    if not items:
        raise ParameterError("shapers is empty; pass at least one InputShaper")
    for label, s in items:
        if not isinstance(s, InputShaper):
            raise ParameterError(
                f"shapers[{label!r}] must be an InputShaper, got {type(s).__name__}; build it "
                f"with input_shaper(...)"
            )
    return items


def _design_mode(shaper: InputShaper) -> tuple[float, float]:
    omega = shaper.design.get("omega")
    zeta = shaper.design.get("zeta", 0.0)
    if omega is None:
        raise ParameterError(
            f"the {shaper.kind!r} shaper has no design frequency (design['omega']); pass "
            f"normalize=False and an omega_range in rad/s"
        )
    w = float(np.atleast_1d(omega)[0])
    z = float(np.atleast_1d(zeta)[0])
    return w, z


def plot_sensitivity(shapers: InputShaper | Iterable[InputShaper] | Mapping[str, InputShaper],
                     *, omega_range: tuple[float, float], normalize: bool = True,
                     ax: Any = None, vtol: float | None = None, n_points: int = 1000) -> Any:
    r"""Plot residual vibration :math:`V(\omega)` [%] against frequency for one or more shapers.

    Parameters
    ----------
    shapers : InputShaper, sequence of InputShaper or mapping {label: InputShaper}
        Shapers to compare; labels default to ``shaper.kind``.
    omega_range : (float, float)
        Frequency range of the x axis: in units of the design frequency
        (:math:`\omega/\omega_m`, dimensionless) if ``normalize`` is True, in rad/s otherwise.
    normalize : bool, optional
        If True (default) each curve is drawn against :math:`\omega/\omega_m` with
        :math:`\omega_m` its shaper's (first) design frequency, so shapers designed for
        different frequencies can be compared.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure is created if None.
    vtol : float, optional
        If given, draw the tolerance :math:`V_{tol}` (fraction) as a horizontal line.
    n_points : int, optional
        Number of frequency samples per curve (default 1000).

    Returns
    -------
    matplotlib.figure.Figure
        The figure holding the axes (``plt.show()`` is never called).

    Notes
    -----
    Each curve uses its shaper's design damping ratio (the first one for multi-mode shapers);
    :math:`V` is computed by :meth:`InputShaper.residual_vibration`.
    """
    items = _as_items(shapers)
    lo, hi = _increasing_pair("omega_range", omega_range,
                              "units of omega/omega_design" if normalize else "rad/s", "(0, 2)")
    n = int(n_points)
    if n < 2:
        raise ParameterError(f"n_points must be >= 2, got {n_points!r}")
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.4, 4.0), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    x = np.linspace(lo, hi, n)
    for label, shaper in items:
        if normalize:
            w_m, z_m = _design_mode(shaper)
            omega = x * w_m
        else:
            omega = x
            z_m = float(np.atleast_1d(shaper.design.get("zeta", 0.0))[0])
        v = shaper.residual_vibration(omega, z_m)
        ax.plot(x, 100.0 * np.asarray(v), label=label)
    if vtol is not None:
        ax.axhline(100.0 * float(vtol), color="0.4", linestyle="--", linewidth=1.0,
                   label=f"V_tol = {100.0 * float(vtol):g} %")
    ax.set_xlabel(r"$\omega/\omega_m$" if normalize else r"$\omega$ [rad/s]")
    ax.set_ylabel("residual vibration V [%]")
    ax.set_xlim(lo, hi)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend()
    return fig
