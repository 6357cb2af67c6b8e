"""Figures of loop analyses and stiffness root loci. Each function takes a result object
(:class:`~flexctrl.robustness.loop_analysis.LoopAnalysis`,
:class:`~flexctrl.robustness.root_locus.RootLocus`) and returns a matplotlib Figure; none shows it.

* :func:`plot_singular_values` - singular values of L, S and T at the plant input against
  frequency, the plant's flexible-mode frequencies marked;
* :func:`plot_loop_gains` - each joint's loop gain L_i (others closed) as a Bode diagram, with its
  gain and phase margins annotated;
* :func:`plot_root_locus` - closed-loop poles in the continuous-equivalent plane s = ln z / dt as
  one joint's stiffness moves, coloured by stiffness, nominal poles and stability boundary marked.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from ..errors import ParameterError
from .loop_analysis import LoopAnalysis
from .root_locus import RootLocus

__all__ = ["plot_loop_gains", "plot_root_locus", "plot_singular_values"]


def _db(x):
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(x))


def _check(obj, cls, fn):
    if not isinstance(obj, cls):
        raise ParameterError(f"{fn} takes a {cls.__name__}, got {type(obj).__name__}")


def _status(a: LoopAnalysis) -> str:
    delay = f", delay {a.delay} sample{'s' if a.delay != 1 else ''}"
    return f"{a.controller_name}, dt = {a.dt:g} s{delay}" + ("" if a.stable else " - UNSTABLE loop, no margins")


def plot_singular_values(analysis: LoopAnalysis, *, omega=None, title: str | None = None) -> Figure:
    """Largest and smallest singular values of L, S and T at the plant input [dB] against frequency [Hz].

    Vertical dotted lines mark the plant's flexible-mode natural frequencies; the peaks Ms and Mt
    are marked and quoted when the loop is stable. ``omega`` [rad/s] defaults to the analysis's
    mode-refined grid.
    """
    _check(analysis, LoopAnalysis, "plot_singular_values")
    fr = analysis.frequency_response(omega)
    f = fr.frequency_hz
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax = fig.add_subplot()
    colours = {"L": "C0", "S": "C3", "T": "C2"}
    names = {"L": "loop gain L", "S": "sensitivity S", "T": "complementary sensitivity T"}
    keep = f > 0  # a log axis has no room for 0 Hz
    for k in ("L", "S", "T"):
        sv = fr.singular_values(k)
        ax.semilogx(f[keep], _db(sv[keep, 0]), color=colours[k], label=f"{names[k]}: largest singular value")
        if sv.shape[1] > 1:
            ax.semilogx(f[keep], _db(sv[keep, -1]), color=colours[k], ls="--", lw=0.9,
                        label=f"{names[k]}: smallest singular value")
    for j, fm in enumerate(analysis.plant_mode_hz):
        if f[keep][0] <= fm <= f[-1]:
            ax.axvline(fm, color="0.5", ls=":", lw=0.9, label="plant flexible mode" if j == 0 else None)
    if analysis.stable:
        for peak, fp, k, sym in ((analysis.sensitivity_peak, analysis.sensitivity_peak_hz, "S", "Ms"),
                                 (analysis.complementary_sensitivity_peak, analysis.complementary_sensitivity_peak_hz,
                                  "T", "Mt")):
            ax.plot([fp], [_db(peak)], "o", color=colours[k], mfc="none", ms=8,
                    label=f"{sym} = {peak:.3g} ({_db(peak):.1f} dB) at {fp:.3g} Hz")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("singular value [dB]")
    ax.grid(True, which="both", alpha=0.3)
    lo = np.nanmin(_db(fr.singular_values("S")[keep, 0]))
    ax.set_ylim(max(lo - 10.0, -80.0), None)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or f"Singular values at the plant input\n{_status(analysis)}")
    return fig


def _annotate_margins(ax_mag, ax_ph, a: LoopAnalysis, i: int):
    if not a.stable:
        ax_mag.text(0.5, 0.5, "unstable loop: no margins", transform=ax_mag.transAxes, ha="center", color="C3")
        return
    lines = []
    for gm, fc, which in ((a.gain_margin_upper_db[i], a.phase_crossover_upper_hz[i], "increase"),
                          (a.gain_margin_lower_db[i], a.phase_crossover_lower_hz[i], "decrease")):
        if math.isfinite(gm):
            ax_mag.plot([fc, fc], [0.0, -gm], color="C3", lw=2)
            lines.append(f"gain margin ({which}) {gm:+.1f} dB at {fc:.3g} Hz")
        else:
            lines.append(f"gain margin ({which}): none")
    pm, fc = a.phase_margin_deg[i], a.gain_crossover_hz[i]
    if math.isfinite(pm):
        ax_ph.plot([fc, fc], [-180.0, -180.0 + pm], color="C3", lw=2)
        lines.append(f"phase margin {pm:.1f} deg at {fc:.3g} Hz")
    else:
        lines.append("phase margin: no gain crossover")
    lines.append(f"disk margin {a.loop_disk_margin[i]:.3f} ({a.loop_disk_gain_margin_db[i]:.1f} dB, "
                 f"{a.loop_disk_phase_margin_deg[i]:.1f} deg)")
    ax_mag.text(0.02, 0.03, "\n".join(lines), transform=ax_mag.transAxes, fontsize=7, va="bottom",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"})


def plot_loop_gains(analysis: LoopAnalysis, *, omega=None, title: str | None = None) -> Figure:
    """Bode diagram of each joint's loop gain L_i (loop broken at actuator i, the others closed).

    One column per joint (1-based in the labels): magnitude [dB] over phase [deg], against
    frequency [Hz]; the gain margins (red bars from |L_i| to 0 dB at the phase crossovers), the
    phase margin (red bar from -180 deg at the gain crossover) and the loop's disk margin are
    annotated. Phase is unwrapped and shifted so that -180 deg is the critical line.
    """
    _check(analysis, LoopAnalysis, "plot_loop_gains")
    w = analysis.omega if omega is None else np.asarray(omega, float)
    w = w[w > 0]
    H = analysis.joint_loop_response(w)
    f = w / (2 * math.pi)
    n = analysis.n_inputs
    fig = Figure(figsize=(5.2 * n, 6.5), layout="constrained")
    axes = fig.subplots(2, n, sharex="col", squeeze=False)
    for i in range(n):
        ax_m, ax_p = axes[0, i], axes[1, i]
        ax_m.semilogx(f, _db(H[:, i]), color="C0")
        ax_m.axhline(0.0, color="0.4", lw=0.8)
        phase = np.degrees(np.unwrap(np.angle(H[:, i])))
        # shift by whole turns so that the phase at the gain crossover of the phase margin (else
        # the sample nearest |L| = 1) sits in (-360, 0], where the margin bar is drawn
        fc = analysis.gain_crossover_hz[i] if analysis.stable else math.nan
        k = int(np.argmin(np.abs(f - fc))) if math.isfinite(fc) else int(np.argmin(np.abs(np.abs(H[:, i]) - 1.0)))
        phase -= 360.0 * math.ceil(phase[k] / 360.0)
        ax_p.semilogx(f, phase, color="C0")
        ax_p.axhline(-180.0, color="0.4", lw=0.8)
        for fm in analysis.plant_mode_hz:
            if f[0] <= fm <= f[-1]:
                ax_m.axvline(fm, color="0.6", ls=":", lw=0.8)
        _annotate_margins(ax_m, ax_p, analysis, i)
        ax_m.set_title(f"joint {i + 1}: loop broken at actuator {i + 1}")
        ax_m.set_ylabel("loop gain magnitude |L| [dB]")
        ax_p.set_ylabel("loop gain phase [deg]")
        ax_p.set_xlabel("frequency [Hz]")
        for ax in (ax_m, ax_p):
            ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(title or f"Loop gain at each actuator (other loops closed)\n{_status(analysis)}")
    return fig


def plot_root_locus(locus: RootLocus, *, title: str | None = None, max_decay: float | None = None) -> Figure:
    """Closed-loop poles in the continuous-equivalent plane s = ln z / dt, coloured by stiffness.

    Real part Re s [1/s] across, imaginary part Im s / 2 pi [Hz] up (upper half plane: each
    complex pair once). Black crosses: the nominal poles; red diamonds: the poles at each
    stability boundary (the crossing pair on Re s = 0, the dashed stability limit). Poles decaying
    faster than ``max_decay`` [1/s] (default: 3 times the slowest nominal oscillatory decay, at
    least 10 / s and at most pi / dt) are left off so the slow, lightly damped ones stay readable;
    the title says how many.
    """
    _check(locus, RootLocus, "plot_root_locus")
    j = locus.joint + 1
    P = locus.poles
    sig = np.broadcast_to(locus.stiffness[:, None], P.shape)
    keep = np.isfinite(P) & (P.imag >= 0)
    if max_decay is None:
        nom = locus.nominal_poles[np.isfinite(locus.nominal_poles) & (locus.nominal_poles.imag > 1e-6)]
        slow = float(np.max(-nom.real)) if nom.size else 10.0
        max_decay = min(max(3.0 * slow, 10.0), math.pi / locus.dt)
    view = keep & (P.real >= -max_decay)
    fig = Figure(figsize=(8, 6), layout="constrained")
    ax = fig.add_subplot()
    sc = ax.scatter(P.real[view], P.imag[view] / (2 * math.pi), c=sig[view], s=6, cmap="viridis",
                    norm=LogNorm(vmin=locus.stiffness[0], vmax=locus.stiffness[-1]))
    cb = fig.colorbar(sc, ax=ax)
    cb.set_label(f"joint {j} stiffness sigma_{j} [N m/rad]")
    nom = locus.nominal_poles
    nv = np.isfinite(nom) & (nom.imag >= 0) & (nom.real >= -max_decay)
    ax.plot(nom.real[nv], nom.imag[nv] / (2 * math.pi), "kx", ms=7,
            label=f"nominal poles (sigma_{j} = {locus.nominal_stiffness:g} N m/rad)")
    for b, bp in zip(locus.boundaries, locus.boundary_poles):
        crossing = bp[np.isfinite(bp) & (bp.imag >= 0)]
        crossing = crossing[np.argmax(crossing.real)]
        ax.plot([crossing.real], [crossing.imag / (2 * math.pi)], "D", color="C3", ms=7,
                label=f"stability boundary sigma_{j} = {b:.4g} N m/rad")
    ax.axvline(0.0, color="C3", ls="--", lw=1.0, label="stability limit Re s = 0")
    ax.set_xlabel("real part Re s [1/s] (decay rate, s = ln z / dt)")
    ax.set_ylabel("imaginary part Im s / 2 pi [Hz] (damped frequency)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    hidden = int(np.count_nonzero(keep & ~view))
    note = f"; {hidden} faster poles (Re s < -{max_decay:.3g} 1/s) not shown" if hidden else ""
    delay = f", delay {locus.delay}" if locus.delay else ""
    ax.set_title(title or f"Closed-loop poles as joint {j} stiffness varies - {locus.controller_name}\n"
                          f"dt = {locus.dt:g} s{delay}, truth modes {list(locus.n_modes_truth)}{note}", fontsize=10)
    return fig
