"""The identification report: ``flexctrl identify DATA`` (report.md, figures, JSON, updated design).

Everything is computed first; files are written only when every step succeeded (bad data raises
:class:`~flexctrl.errors.ParameterError` before anything is written).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..io import atomic_write, png_bytes
from .data import FrequencyData, Record, load_identification_data
from .fit import identify_stiffness

__all__ = ["run_identify", "updated_design_text", "plot_fit", "plot_frf"]


def updated_design_text(text: str, estimates: dict, intervals: dict) -> str:
    """Design-file text with ``joint_stiffness`` of each identified joint replaced, its interval as a comment.

    ``estimates`` and ``intervals`` are keyed by 1-based joint number.
    """
    lines = text.splitlines()
    block = 0
    for k, line in enumerate(lines):
        if line.strip().startswith("[[arm.links]]"):
            block += 1
        elif block in estimates and re.match(r"\s*joint_stiffness\s*=", line):
            lo, hi = intervals[block]
            lines[k] = (f"joint_stiffness = {estimates[block]:.6g}   # N m/rad, identified (flexctrl identify): "
                        f"95 % interval [{lo:.6g}, {hi:.6g}]")
    missing = [j for j in estimates if j > block]
    if missing:
        raise ParameterError(f"the design file has no [[arm.links]] block for joint(s) {missing}")
    return "\n".join(lines) + "\n"


def plot_fit(ident):
    """Measured (with 95 % bars) against fitted frequencies, and normalised residuals."""
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    f = np.array([m.frequency_hz for m in ident.measured])
    s = np.array([m.std_hz for m in ident.measured])
    k = np.arange(1, f.size + 1)
    a.errorbar(k, f, yerr=1.96 * s, fmt="o", label="measured (95 %)")
    a.plot(k, ident.predicted_hz, "x", ms=10, label="fitted model")
    a.set_xticks(k, [m.mode.describe().replace(", mode", "\nmode") for m in ident.measured], fontsize=6)
    a.set_ylabel("natural frequency [Hz]")
    a.set_yscale("log")
    a.legend()
    b.bar(k, ident.normalised_residuals)
    b.axhline(1.96, color="k", ls=":")
    b.axhline(-1.96, color="k", ls=":")
    b.set_xticks(k)
    b.set_xlabel("measurement")
    b.set_ylabel("(measured - fitted) / std")
    fig.tight_layout()
    return fig


def plot_frf(frf, model_response=None, peaks=None):
    """|H| of each output with the fitted model overlaid (and the fitted peak frequencies)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(frf.response.shape[1], 1, figsize=(8, 3 * frf.response.shape[1]), squeeze=False)
    for c, ax in enumerate(axes[:, 0]):
        ax.loglog(frf.frequency_hz[1:], np.abs(frf.response[1:, c]), label="H1 estimate")
        if model_response is not None:
            ax.loglog(frf.frequency_hz[1:], np.abs(model_response[1:, c]), "--", label="fitted model")
        if peaks is not None and c == 0:
            for fp in peaks.frequency_hz:
                ax.axvline(fp, color="grey", lw=0.5)
        ax.set_ylabel(f"|{frf.output_names[c]} / tau1|")
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("frequency [Hz]")
    fig.tight_layout()
    return fig


def _design(design_arg, data_design):
    from ..design.loader import load_design, resolve_design_path

    path = resolve_design_path(design_arg or data_design)
    design = load_design(path)
    if design.arm is None:
        raise ParameterError(f"{path}: the design has no [arm]")
    return design, Path(path).read_text()


def _model_frf(arm, frequency_hz, outputs, n_modes):
    from ..models.linearize import coupled_model

    cm = coupled_model(arm, [0.0] * arm.n_links, n_modes=n_modes)
    rows = [cm.ss.output_labels.index(o) for o in outputs]
    A, B, C = cm.ss.A, cm.ss.B[:, :1], cm.ss.C[rows]
    s = 2j * math.pi * np.asarray(frequency_hz)
    n = A.shape[0]
    out = np.full((s.size, len(rows)), np.nan + 0j)
    for k, si in enumerate(s):
        if si != 0:  # the rigid-body modes put poles at s = 0
            out[k] = (C @ np.linalg.solve(si * np.eye(n) - A, B)).ravel()
    return out


def _record_report(rec: Record, design, resolution_hz, n_modes):
    from .frf import frequency_response_estimate, modal_peaks
    from .output_error import output_error_fit

    frf = frequency_response_estimate(rec.t, rec.u[:, 0], rec.y, resolution_hz=resolution_hz,
                                      output_names=rec.outputs)
    peaks = modal_peaks(frf, n_peaks=4, f_min=2 * resolution_hz)
    fit = output_error_fit(design.arm, rec.t, rec.u, rec.y, outputs=rec.outputs, n_modes=n_modes)
    model = _model_frf(fit.arm, frf.frequency_hz, rec.outputs, n_modes)
    md = ["## Record", "", f"{rec.t.size} samples, {rec.t[-1] - rec.t[0]:.3g} s, outputs {', '.join(rec.outputs)}; "
          f"FRF from tau1 (H1, resolution {frf.resolution_hz:.3g} Hz, {frf.n_averages:.1f} averages).", "",
          "### Modal peaks (pole-pair fits of the FRF)", "", "| f [Hz] | std [Hz] | damping ratio | std |",
          "| --- | --- | --- | --- |"]
    # a peak counts only when resolved: positive damping known to better than itself, and a
    # half-power bandwidth 2 zeta f of at least two FRF bins (otherwise leakage and noise dominate)
    ok = ((peaks.damping_ratio > 0) & (peaks.damping_std < peaks.damping_ratio)
          & (2 * peaks.damping_ratio * peaks.frequency_hz >= 2 * frf.resolution_hz))
    md += [f"| {f:.5g} | {sf:.2g} | {z:.4g} | {sz:.2g} |" for f, sf, z, sz, good in
           zip(peaks.frequency_hz, peaks.frequency_std_hz, peaks.damping_ratio, peaks.damping_std, ok) if good]
    if not np.all(ok):
        md += ["", f"{int(np.sum(~ok))} candidate peak(s) not resolved at {frf.resolution_hz:.3g} Hz (damping not "
               "positive and determined, or half-power bandwidth under two bins): the output-error fit below does "
               "not need them."]
    md += ["", "### Output-error fit", "", "| unknown | estimate | std error | 95 % interval |",
           "| --- | --- | --- | --- |"]
    md += [f"| {n} | {v:.6g} | {e:.3g} | [{lo:.6g}, {hi:.6g}] |" for n, v, e, (lo, hi) in
           zip(fit.names, fit.estimate, fit.standard_error, fit.interval)]
    md += ["", "Residual noise per output: " + ", ".join(f"{o} {s:.3g}" for o, s in zip(fit.outputs, fit.noise_std)),
           "", "![FRF with the fitted model](frf.png)", ""]
    stiff = {int(n[len("joint_stiffness"):]): (v, tuple(iv)) for n, v, iv in zip(fit.names, fit.estimate, fit.interval)
             if n.startswith("joint_stiffness")}
    figs = {"frf.png": plot_frf(frf, model, peaks)}
    summary = dict(kind="record", unknowns={n: dict(estimate=float(v), standard_error=float(e),
                                                    interval=[float(x) for x in iv])
                                            for n, v, e, iv in zip(fit.names, fit.estimate, fit.standard_error,
                                                                   fit.interval)},
                   peaks_hz=[float(f) for f in peaks.frequency_hz[ok]], damping=[float(z) for z in peaks.damping_ratio[ok]])
    return md, stiff, figs, summary


def _stability_section(dsg, intervals: dict) -> tuple[list[str], list[dict]]:
    """Whether each linear feedback loop of the design is stable over the identified 95 % intervals."""
    from ..design.builders import build_controller
    from ..models.linearize import coupled_model
    from .stability import stable_over

    model = coupled_model(dsg.arm, dsg.configuration, n_modes=dsg.design_modes, lumping=dsg.lumping)
    md = ["## The design's controllers over the identified interval", "",
          "Each feedback loop of the design file, designed at its nominal stiffness, closed on truth plants "
          f"({list(dsg.truth_modes)} modes per link) across the identified 95 % interval of each joint (others "
          "at their design values; the exact stability interval, `flexctrl.stable_over`):", ""]
    verdicts, loops = [], {}
    for spec in dsg.controllers:
        if spec.type == "nmpc":
            md.append(f"- {spec.name}: not analysed (a nonlinear MPC has no linear loop)")
            continue
        # a shaper filters the reference and leaves the feedback loop (and its stability) unchanged
        law = json.dumps([spec.type, spec.dt, spec.delay, {k: v for k, v in spec.options.items()
                                                           if not k.startswith("shaper")}], sort_keys=True, default=str)
        if law in loops:
            md.append(f"- {spec.name}: the feedback loop of {loops[law]} (its shaper filters the reference only)")
            continue
        loops[law] = spec.name
        ctl = build_controller(spec, model, dsg.arm.n_links, dsg.torque_limit)
        ctl = ctl.unconstrained_controller() if spec.type == "mpc" else ctl
        for v in stable_over(intervals, ctl, dsg.arm, n_modes_truth=dsg.truth_modes,
                             configuration=dsg.configuration, lumping=dsg.lumping, delay=spec.delay):
            md.append(f"- {spec.name}: {v.statement}")
            verdicts.append(dict(controller=spec.name, joint=v.joint, identified=list(v.identified),
                                 stable=v.stable, statement=v.statement))
    return md + [""], verdicts


def run_identify(data_path, out, *, design=None, resolution_hz: float = 0.5, quiet: bool = True) -> dict:
    """Identify from ``data_path`` and write the report to folder ``out``; returns the JSON summary.

    Parameters
    ----------
    data_path : path
        Frequency table (TOML/CSV) or record (CSV), see :mod:`.data`.
    out : path
        Output folder: ``report.md``, ``identification.json``, figures, ``design.toml``.
    design : str or path, optional
        Design file (or bundled design name) with the known parameters; default: the data file's
        ``[model] design``, else the bundled two-link design.
    resolution_hz : float
        FRF resolution for a record [Hz].
    """
    data = load_identification_data(data_path)
    dsg, text = _design(design, data.design if isinstance(data, FrequencyData) else None)
    md = [f"# Identification from {Path(str(data_path)).name}", "",
          f"Known parameters: {dsg.source}.", ""]
    figs = {}
    if isinstance(data, Record):
        part, stiff, figs, summary = _record_report(data, dsg, resolution_hz, 3)
        md += part
    else:
        ident = identify_stiffness(dsg.arm, data.measured, unknowns=data.unknowns or ("joint_stiffness",),
                                   n_modes=data.n_modes or 6)
        md += ["## Estimates", "", "| unknown | estimate | std error | 95 % interval | unit | interval |",
               "| --- | --- | --- | --- | --- | --- |"]
        md += [f"| {n} | {v:.6g} | {e:.3g} | [{lo:.6g}, {hi:.6g}] | {u} | {m} |" for n, v, e, (lo, hi), u, m in
               zip(ident.names, ident.estimate, ident.standard_error, ident.interval, ident.units,
                   ident.interval_method)]
        md += ["", "## Fit and residuals", "", "| measurement | measured [Hz] | std [Hz] | fitted [Hz] | residual / std |",
               "| --- | --- | --- | --- | --- |"]
        md += [f"| {m.mode.describe()} | {m.frequency_hz:.6g} | {m.std_hz:.3g} | {p:.6g} | {r:+.2f} |"
               for m, p, r in zip(ident.measured, ident.predicted_hz, ident.normalised_residuals)]
        chi = (f"chi-square {ident.chi_square:.4g} on {ident.dof} degrees of freedom, p = {ident.p_value:.3g}"
               if ident.dof > 0 else "exactly determined (no consistency check)")
        md += ["", chi + ".", "", *[f"- {w}" for w in ident.identifiability + ident.notes], "",
               "![fit](fit.png)", ""]
        figs = {"fit.png": plot_fit(ident)}
        stiff = {int(n[len("joint_stiffness"):]): (v, tuple(iv)) for n, v, iv in
                 zip(ident.names, ident.estimate, ident.interval) if n.startswith("joint_stiffness")}
        summary = dict(kind="frequencies", **ident.as_dict())
    new_design = updated_design_text(text, {j: v for j, (v, _) in stiff.items()},
                                     {j: iv for j, (_, iv) in stiff.items()}) if stiff else None
    if stiff and dsg.controllers:
        part, verdicts = _stability_section(dsg, {j: iv for j, (_, iv) in stiff.items()})
        md += part
        summary["controllers_over_identified_interval"] = verdicts
    pngs = {name: png_bytes(fig, dpi=110) for name, fig in figs.items()}
    out = Path(out)
    for name, data_png in pngs.items():
        atomic_write(out / name, data_png)
    if new_design is not None:
        md += ["The updated design file `design.toml` carries the estimated joint stiffness(es), the interval "
               "as a comment.", ""]
        atomic_write(out / "design.toml", new_design)
    atomic_write(out / "report.md", "\n".join(md))
    atomic_write(out / "identification.json", json.dumps(summary, indent=2, default=float))
    return summary
