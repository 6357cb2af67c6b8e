"""Figures of robustness sweeps. Every function takes result objects, returns a matplotlib Figure, never shows it.

* :func:`plot_metrics` - metrics against joint stiffness (1-D sweep), nominal and stability boundary marked;
* :func:`plot_stability_map` - a 2-D sweep's map with its stability boundary (spectral radius = 1);
* :func:`plot_monte_carlo` - histograms of Monte Carlo metrics with percentiles and the fraction stable;
* :func:`plot_controller_comparison` - one metric of several controllers' 1-D sweeps on one figure;
* :func:`plot_shaper_residual` - each input shaper's residual vibration against joint stiffness, the
  shaper's insensitivity seen through the frequency equation (with the true modal frequencies).
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from ..errors import ParameterError
from .results import SweepResult

__all__ = ["plot_metrics", "plot_stability_map", "plot_monte_carlo", "plot_controller_comparison",
           "plot_shaper_residual", "stiffness_axis", "COMPARABLE"]

_LABELS = {
    "spectral_radius": "spectral radius [-]",
    "spectral_abscissa": "spectral abscissa max Re s [1/s]",
    "least_damping": "least damping ratio [-]",
    "ee_error": "end-effector error [m]",
}


def _label(name: str) -> str:
    if name in _LABELS:
        return _LABELS[name]
    import re

    m = re.fullmatch(r"sigma(\d+)", name)
    if m:
        return f"joint {m.group(1)} stiffness sigma_{m.group(1)} [N m/rad]"
    words = {"settling_time": ("settling time, joint", "[s]"), "overshoot": ("overshoot, joint", "[%]"),
             "residual_vibration_peak": ("residual vibration peak, link", "[m]"),
             "residual_vibration_rms": ("residual vibration RMS, link", "[m]"),
             "peak_torque": ("peak torque, joint", "[N m]"), "gain_margin_db": ("gain margin, joint", "[dB]"),
             "phase_margin_deg": ("phase margin, joint", "[deg]"), "disk_margin": ("disk margin", "[-]")}
    for prefix, (text, unit) in words.items():
        if name.startswith(prefix):
            rest = name[len(prefix):]
            return f"{text} {rest} {unit}" if rest.isdigit() else f"{text.split(',')[0]} {unit}"
    return name


_KIND_NAMES = {"1d": "1-D", "2d": "2-D", "monte_carlo": "Monte Carlo", "shaper": "shaper"}


def _check(result, kinds, fn):
    if not isinstance(result, SweepResult):
        raise ParameterError(f"{fn} takes a SweepResult, got {type(result).__name__}")
    if result.kind not in kinds:
        wanted = " or ".join(_KIND_NAMES[k] for k in kinds)
        raise ParameterError(f"{fn} needs a {wanted} sweep, got a {result.kind!r} sweep")


def _unstable_spans(x, stable):
    """Contiguous spans [x_a, x_b] of unstable samples, extended half-way (geometrically) to neighbours."""
    spans = []
    n = len(x)
    k = 0
    while k < n:
        if stable[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and not stable[j + 1]:
            j += 1
        a = x[k] if k == 0 else math.sqrt(x[k - 1] * x[k])
        b = x[j] if j == n - 1 else math.sqrt(x[j] * x[j + 1])
        spans.append((a, b))
        k = j + 1
    return spans


def _mark(ax, result: SweepResult, *, legend: bool):
    s0 = result.nominal[0]
    ax.axvline(s0, color="k", ls="--", lw=1.0, label=f"nominal {s0:g} N m/rad" if legend else None)
    iv = result.interval
    if iv is not None:
        first = True
        for end in (iv.lower, iv.upper):
            if end is not None:
                ax.axvline(end, color="C3", lw=1.2, label=("stability boundary" if first and legend else None))
                first = False
    if "stable" in result.column_names:
        x = result.stiffness[:, 0]
        first = True
        for a, b in _unstable_spans(x, result.stable):
            ax.axvspan(a, b, color="C3", alpha=0.12, lw=0, label=("unstable samples" if first and legend else None))
            first = False


def plot_metrics(result: SweepResult, metrics=None, *, title: str | None = None) -> Figure:
    """Metrics against joint stiffness (log axis) of a 1-D sweep, one panel each.

    The nominal stiffness is a dashed line, the exact stability boundaries (``result.interval``)
    red lines, and unstable samples are shaded.

    Parameters
    ----------
    result : SweepResult
        A ``"1d"`` (or ``"shaper"``) sweep.
    metrics : sequence of str, optional
        Columns to plot; default the eigen-analysis columns and whatever margins and manoeuvre
        columns the sweep has.
    """
    _check(result, ("1d", "shaper"), "plot_metrics")
    names = result.column_names
    if metrics is None:
        metrics = [m for m in ("spectral_radius", "least_damping", "spectral_abscissa") if m in names]
        metrics += [m for m in names if m.startswith(("disk_margin", "settling_time", "peak_torque"))]
        metrics += [m for m in names if m.startswith("residual_vibration_peak")]
        metrics += [m for m in ("ee_error",) if m in names]
    metrics = list(metrics)
    for m in metrics:
        if m not in names:
            raise ParameterError(f"no column {m!r} in this sweep; columns are {list(names)}")
    if not metrics:
        raise ParameterError("nothing to plot: pass metrics=[...] naming columns of the sweep")
    fig = Figure(figsize=(6.4, 1.9 * len(metrics) + 0.8), layout="constrained")
    axes = fig.subplots(len(metrics), 1, sharex=True, squeeze=False)[:, 0]
    x = result.stiffness[:, 0]
    for k, (ax, m) in enumerate(zip(axes, metrics)):
        ax.semilogx(x, result.column(m), ".-", ms=3, lw=1)
        if m == "spectral_radius":
            ax.axhline(1.0, color="0.5", lw=0.8)
        _mark(ax, result, legend=(k == 0))
        ax.set_ylabel(_label(m), fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    for ax in axes:
        stiffness_axis(ax, result.joints[0], label=ax is axes[-1])
    fig.suptitle(title or f"{result.controller_name}: robustness against joint {result.joints[0] + 1} stiffness",
                 fontsize=10)
    return fig


def plot_stability_map(result: SweepResult, metric: str = "spectral_radius", *, title: str | None = None) -> Figure:
    """A 2-D sweep's map of ``metric`` over both stiffnesses (log axes) with the stability boundary.

    The boundary is the contour spectral radius = 1 (interpolated between grid points); the
    nominal design point is marked.
    """
    _check(result, ("2d",), "plot_stability_map")
    if metric not in result.column_names:
        raise ParameterError(f"no column {metric!r} in this sweep; columns are {list(result.column_names)}")
    na, nb = result.grid_shape
    sa = result.stiffness[::nb, 0]
    sb = result.stiffness[:nb, 1]
    Z = result.grid(metric)
    fig = Figure(figsize=(6.0, 4.8), layout="constrained")
    ax = fig.add_subplot()
    pc = ax.pcolormesh(sb, sa, Z, shading="nearest", cmap="viridis")
    fig.colorbar(pc, ax=ax, label=_label(metric))
    rho = result.grid("spectral_radius")
    if np.nanmin(rho) < 1.0 < np.nanmax(rho):
        ax.contour(sb, sa, rho, levels=[1.0], colors="r", linewidths=1.5)
        ax.plot([], [], "r-", lw=1.5, label="stability boundary (spectral radius 1)")
    ax.plot([result.nominal[1]], [result.nominal[0]], "w*", ms=12, mec="k", label="nominal")
    unst = ~result.stable.reshape(result.grid_shape)
    if unst.any():
        B, A = np.meshgrid(sb, sa)
        ax.plot(B[unst], A[unst], "x", color="r", ms=3, alpha=0.6, label="unstable samples")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"joint {result.joints[1] + 1} stiffness [N m/rad]")
    ax.set_ylabel(f"joint {result.joints[0] + 1} stiffness [N m/rad]")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or f"{result.controller_name}: stability map ({metric})", fontsize=10)
    return fig


def plot_monte_carlo(result: SweepResult, metrics=None, *, percentiles=(5.0, 50.0, 95.0), bins: int = 30,
                     title: str | None = None) -> Figure:
    """Histograms of Monte Carlo metrics (stable samples) with percentile lines.

    The first panel is the stiffness samples (stable and unstable stacked); the title gives the
    fraction stable with its 95 % (Wilson) interval.
    """
    _check(result, ("monte_carlo",), "plot_monte_carlo")
    names = result.column_names
    if metrics is None:
        metrics = [m for m in ("least_damping", "spectral_abscissa") if m in names]
        metrics += [m for m in names if m.startswith(("disk_margin", "settling_time", "peak_torque"))]
        metrics += [m for m in names if m.startswith("residual_vibration_peak")]
        metrics += [m for m in ("ee_error",) if m in names]
    for m in metrics:
        if m not in names:
            raise ParameterError(f"no column {m!r} in this sweep; columns are {list(names)}")
    panels = [f"sigma{j + 1}" for j in result.joints] + list(metrics)
    ncol = 2 if len(panels) > 3 and len(panels) % 2 == 0 else 1  # no empty panel in the grid
    nrow = int(math.ceil(len(panels) / ncol))
    fig = Figure(figsize=(max(4.0 * ncol, 6.4), 2.6 * nrow + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False).ravel())
    st = result.stable
    summ = result.summary(percentiles)
    for ax, name in zip(axes, panels):
        v = result.column(name)
        if name.startswith("sigma"):
            edges = np.geomspace(np.min(v), np.max(v), bins + 1) if np.min(v) < np.max(v) else bins
            ax.hist([v[st], v[~st]], bins=edges, stacked=True, color=["C0", "C3"], label=["stable", "unstable"])
            j = int(name[5:]) - 1
            stiffness_axis(ax, j, label=False)
            ax.axvline(result.nominal[result.joints.index(j)], color="k", ls="--", lw=1, label="nominal")
        else:
            w = v[st & np.isfinite(v)]
            if w.size:
                ax.hist(w, bins=bins, color="C0")
            else:
                ax.text(0.5, 0.5, "no stable sample with a value", transform=ax.transAxes, ha="center")
            from matplotlib.ticker import MaxNLocator

            ax.xaxis.set_major_locator(MaxNLocator(4))  # few ticks, so long labels do not collide
            ax.ticklabel_format(axis="x", useOffset=False, style="sci", scilimits=(-3, 4))
        entry = summ["metrics"].get(name, {})
        for p, ls in zip(percentiles, (":", "-", ":", "--", "--")):
            key = f"p{float(p):g}"
            if key in entry:
                ax.axvline(entry[key], color="C1", ls=ls, lw=1.2, label=f"{float(p):g}th pct")
        ax.set_xlabel(_label(name), fontsize=8)
        ax.set_ylabel("samples", fontsize=8)
        ax.legend(fontsize=6)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fs = summ.get("fraction_stable", math.nan)
    lo, hi = summ.get("fraction_stable_ci95", (math.nan, math.nan))
    fig.suptitle(title or f"{result.controller_name}: Monte Carlo, {result.n_samples} samples, stable "
                 f"{100 * fs:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)", fontsize=10)
    return fig


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">")
#: metrics that do not depend on the sample time (comparable across controllers of different dt)
COMPARABLE = ("least_damping", "spectral_abscissa")
_TITLES = {"least_damping": "least damping ratio", "spectral_abscissa": "spectral abscissa (slowest decay rate)"}


def stiffness_axis(ax, joint: int, *, label: bool = True) -> None:
    """Log stiffness axis with plain 1-2-5 tick labels (no colliding "3x10^2 4x10^2" minor labels)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    if label:
        ax.set_xlabel(f"joint {joint + 1} stiffness sigma_{joint + 1} [N m/rad]")


def plot_controller_comparison(results: dict, metric=None, *, intervals: dict | None = None,
                               title: str | None = None) -> Figure:
    """Several controllers' 1-D sweeps (same joint) compared on sample-time-independent measures.

    Top panel: each controller's stable samples (filled markers) and unstable samples (red
    crosses) on its own lane, its exact stable interval (``result.interval``) as a bar. Below, one
    panel per metric of :data:`COMPARABLE` (default both: the least damping ratio and the spectral
    abscissa of the continuous-equivalent poles s = ln z / dt): stable samples joined by a line,
    unstable ones as red-edged crosses, each controller with its own marker, so overlapping
    curves stay distinguishable. The spectral radius is refused: it depends on the sample time,
    and controllers of different dt cannot be compared on it.

    Parameters
    ----------
    results : dict of {str: SweepResult}
        Label -> 1-D sweep, all over the same joint.
    metric : str or sequence of str, optional
        Columns of :data:`COMPARABLE` to plot (one panel each); default both.
    intervals : dict of {str: StabilityInterval}, optional
        Exact intervals to draw as bars, by label (default: each sweep's own ``interval``). An
        entry without ``lower``/``upper`` attributes (a loop unstable at the nominal) draws none.
    """
    metrics = list(COMPARABLE) if metric is None else ([metric] if isinstance(metric, str) else list(metric))
    bad = [m for m in metrics if m not in COMPARABLE]
    if bad:
        raise ParameterError(f"metric {bad[0]!r} cannot compare controllers: only sample-time-independent measures "
                             f"{list(COMPARABLE)} can (the spectral radius of loops sampled at different dt is not "
                             "comparable)")
    if not isinstance(results, dict) or not results:
        raise ParameterError("results must be a non-empty dict {label: SweepResult of a 1-D sweep}")
    joints = set()
    for label, r in results.items():
        _check(r, ("1d",), "plot_controller_comparison")
        for m in metrics:
            if m not in r.column_names:
                raise ParameterError(f"sweep {label!r} has no column {m!r}")
        joints.add(r.joints[0])
    if len(joints) != 1:
        raise ParameterError(f"all sweeps must be over the same joint, got joints {sorted(joints)}")
    j = next(iter(joints))
    fig = Figure(figsize=(7.2, 2.0 + 2.6 * len(metrics)), layout="constrained")
    axes = fig.subplots(1 + len(metrics), 1, sharex=True, height_ratios=[0.5 + 0.35 * len(results)] +
                        [3] * len(metrics))
    top = axes[0]
    unstable_label = "unstable sample"
    for k, (label, r) in enumerate(results.items()):
        col, mk = f"C{k % 10}", _MARKERS[k % len(_MARKERS)]
        x, st = r.stiffness[:, 0], r.stable
        iv = (intervals or {}).get(label, r.interval)
        if iv is not None and hasattr(iv, "search_range") and hasattr(iv, "nominal"):
            lo = iv.lower if iv.lower is not None else x[0]
            hi = iv.upper if iv.upper is not None else x[-1]
            top.plot([lo, hi], [k, k], "-", color=col, lw=7, alpha=0.35, solid_capstyle="butt")
        top.plot(x[st], np.full(int(st.sum()), k), mk, color=col, ms=4, ls="none")
        if (~st).any():
            top.plot(x[~st], np.full(int((~st).sum()), k), "x", color="C3", ms=6, mew=1.5, ls="none",
                     label=unstable_label)
            unstable_label = None
        for ax, m in zip(axes[1:], metrics):
            v = r.column(m)
            ax.plot(x, np.where(st, v, np.nan), "-", color=col, lw=1.3, marker=mk, ms=4, mfc="none", label=label)
            if (~st).any():
                ax.plot(x[~st], v[~st], "x", color=col, ms=7, mew=1.8, ls="none")
    s0 = next(iter(results.values())).nominal[0]
    for ax in axes:
        ax.axvline(s0, color="k", ls="--", lw=1)
        ax.grid(True, which="major", alpha=0.3)
        stiffness_axis(ax, j, label=ax is axes[-1])
    top.set_yticks(range(len(results)), list(results), fontsize=8)
    top.set_ylim(-0.7, len(results) - 0.3)
    handles, labels = top.get_legend_handles_labels()
    if handles:
        top.legend(handles, labels, fontsize=7, loc="upper right")
    top.set_title("samples: stable (markers), unstable (red x); bar: exact stable interval; dashed: nominal",
                  fontsize=8)
    for ax, m in zip(axes[1:], metrics):
        ax.set_ylabel(_label(m), fontsize=9)
        if m == "spectral_abscissa":  # symmetric log: a fast unstable sample must not flatten the rest
            ax.axhline(0.0, color="C3", lw=0.9, ls=":")
            ax.set_yscale("symlog", linthresh=1.0)
    axes[1].legend(fontsize=7, loc="best", title="stable: line; unstable: x", title_fontsize=7)
    fig.suptitle(title or f"Controllers compared against joint {j + 1} stiffness\n" +
                 " and ".join(_TITLES[m].split(" (")[0] for m in metrics) + " (continuous equivalent, s = ln z / dt)",
                 fontsize=10)
    return fig


def plot_shaper_residual(result: SweepResult, *, vtol: float = 0.05, title: str | None = None) -> Figure:
    """Residual vibration of each input shaper against joint stiffness, with the true frequencies.

    Top: V(sigma) in percent (the worst of each shaper's modes; dotted per mode), the tolerance
    ``vtol`` and the band of stiffness over which each shaper keeps V <= vtol. Bottom: the true
    frequency of every tracked mode against stiffness, with the shaper's design frequency: how
    far the frequency equation moves a mode is what the shaper must be insensitive to.
    """
    _check(result, ("1d", "shaper"), "plot_shaper_residual")
    shapers = result.arguments.get("shapers") or []
    design = {d["name"]: d for d in shapers if isinstance(d, dict) and "name" in d}
    names = [f"shaper_{n}" for n in design if f"shaper_{n}" in result.column_names]
    if not names:
        raise ParameterError("the sweep has no shaper columns; run it with shapers={name: InputShaper}")
    x = result.stiffness[:, 0]
    fig = Figure(figsize=(6.6, 6.0), layout="constrained")
    ax, axw = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    for k, col_name in enumerate(names):
        name = col_name[len("shaper_"):]
        col = f"C{k}"
        V = result.column(col_name)
        ax.semilogx(x, 100 * V, "-", color=col, lw=1.6, label=name)
        n_modes = sum(1 for c in result.column_names if c.startswith(f"{col_name}_V"))
        if n_modes > 1:
            for m in range(1, n_modes + 1):
                ax.semilogx(x, 100 * result.column(f"{col_name}_V{m}"), ":", color=col, lw=0.9)
        ok = V <= vtol
        if ok.any():
            ax.fill_between(x, 0, 100 * vtol, where=ok, color=col, alpha=0.10, step="mid")
        for m in range(1, n_modes + 1):
            axw.semilogx(x, result.column(f"{col_name}_omega{m}"), "-", color=col, lw=1.2,
                         label=f"{name}: true mode {m}" if m == 1 else None)
            d = design.get(name)
            if d is not None and m - 1 < len(d.get("omega", [])):
                axw.axhline(d["omega"][m - 1], color=col, ls=":", lw=0.9)
    ax.axhline(100 * vtol, color="0.4", ls="--", lw=1, label=f"V = {100 * vtol:g} %")
    for a in (ax, axw):
        a.axvline(result.nominal[0], color="k", ls="--", lw=1)
        a.grid(True, which="both", alpha=0.3)
    if result.interval is not None:
        for end in (result.interval.lower, result.interval.upper):
            if end is not None:
                ax.axvline(end, color="C3", lw=1.2)
    ax.set_ylabel("residual vibration V [%]")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)
    axw.set_ylabel("true modal frequency [rad/s]\n(dotted: design)", fontsize=8)
    axw.set_xlabel(f"joint {result.joints[0] + 1} stiffness [N m/rad] (dashed: nominal)")
    src = result.arguments.get("shaper_modes") or ""
    fig.suptitle(title or f"input shapers against joint stiffness ({src.replace('_', '-')} modes)", fontsize=10)
    return fig
