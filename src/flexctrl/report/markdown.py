"""A :class:`~.compute.Report` as markdown: one function per section, each returning its lines.

:data:`SECTIONS` lists the sections in report order; :func:`render` joins them. A new section is a
function ``(report) -> list[str]`` (empty when it has nothing to say) added to :data:`SECTIONS`.
Figures are referenced by the names :mod:`.names` gives them (the same :mod:`.files` writes).
Joints and links are 1-based everywhere a person reads them.
"""

from __future__ import annotations

import math

import numpy as np

from . import names
from .encode import fmt
from .loops import UnstableNominal

__all__ = ["render", "SECTIONS", "table", "DELAY_CONVENTION"]

DELAY_CONVENTION = ("Convention (every interval and margin): y[k] sampled and u[k] applied under a zero-order hold, "
                    "with d samples of computation delay between them (the delay column; 0 is the idealisation of "
                    "an instantaneous controller, 1 what a real-time loop usually has).")

METRIC_HEADER = ["settling [s]", "overshoot [%]", "steady-state error [rad]", "ee error [m]",
                 "residual vib. peak [mm]", "peak torque [N m]", "time at limit [s]", "failed steps"]
METRIC_NOTE = ("Each cell is the worst joint (or link): settling within 2 % of the move held over the last "
               "max(0.5 s, 10 % of the run) (\"not settled\" otherwise); overshoot in percent of the move; "
               "steady-state error |theta(t_final) - goal|; ee error from the goal's end effector in static "
               "equilibrium; residual vibration peak of the tip deflections about their final value after "
               "the (shaped) reference stops; applied torques. Definitions: docs/metrics.md.")


def table(header, rows) -> str:
    """A markdown table; non-string cells through :func:`~.encode.fmt`."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _delay(d: int) -> str:
    return f"{d} sample{'s' if d != 1 else ''}"


def _worst(values) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


# ---------------------------------------------------------------------------------------------
def header(r) -> list:
    """Title, the divergence notice (first, when any run diverged) and the design file."""
    md = [f"# {r.design.name}", ""]
    if r.diverged:
        what = "; ".join(f"{x.spec.name} (stopped at t = {x.result.diverged_at:g} s: {x.result.divergence})"
                         for x in r.diverged)
        md += [f"**Diverged:** {what}. Their metrics read \"diverged\" (`null` with `\"status\": \"diverged\"` in "
               "summary.json).", ""]
    return md + [f"Design file: `{r.source_label}` (resolved copy: `design.resolved.json`).", ""]


def findings(r) -> list:
    """Best controller per criterion with its trade-off, fragile-design warnings, mode-count convergence."""
    f = r.findings
    if f is None:
        return []
    md = ["## Findings", ""]
    if f.best:
        md += ["Best per criterion (worst joint or link of each run; loop criteria at the nominal on the linear "
               "truth plant, each loop with its own computation delay):", ""]
        md += [f"- {b.text}" for b in f.best] + [""]
    md += ["Warnings:" if f.warnings else "Warnings: none (every loop has disk margin >= 0.3, gain margins >= "
           "6 dB, phase margins >= 30 deg and, where computed, interval ends beyond 50 % of the nominal and a robust "
           "stability margin k* >= 1).", ""]
    md += [f"- {w}" for w in f.warnings] + ([""] if f.warnings else [])
    if f.studies:
        md += ["Robust design and uncertainty:", ""] + [f"- {t}" for t in f.studies] + [""]
    if f.convergence:
        md += ["Mode-count convergence of the stability intervals:", ""] + [f"- {c}" for c in f.convergence] + [""]
    return md


def seed(r) -> list:
    """The seed's dimensionless study (Figures 2-11)."""
    if not r.seed_figures:
        return []
    md = ["## The seed's dimensionless study", ""]
    for data in r.seed_figures:
        n = data.number
        md += [f"### Figure {n}: alpha_{data.link}{data.mode} against K" +
               ("" if all(data.admissible) else " (dashed curve: inadmissible tip body, uncertified)"), "",
               f"![Figure {n}]({names.seed(n)})", ""]
    return md


def links(r) -> list:
    """Each link's dimensionless groups, wave numbers and clamped-shaft frequencies."""
    if not r.links:
        return []
    d = r.design
    rows = [[str(s["link"]), str(j + 1), f"{a:.10f}", f"{f:.5g}"]
            for s in r.links for j, (a, f) in enumerate(zip(s["alpha"], s["frequency_hz"]))]
    return ["## Links and their modes", "",
            "Each link's modes are computed with its shaft held still and its distal structure lumped into a tip "
            f"body (first moment {'included' if d.lumping.include_first_moment else 'dropped'}, "
            f"configuration {[float(v) for v in d.configuration]} rad). Certified wave numbers (eq. 21) and "
            "clamped-shaft natural frequencies:", "",
            table(["link", "K", "Lambda", "Gamma", "mu"],
                  [[str(s["link"]), s["K"], s["Lambda"], s["Gamma"], s["mu"]] for s in r.links]), "",
            table(["link", "mode", "alpha", "f [Hz]"], rows), ""]


def models(r) -> list:
    """Design and truth models and their undamped frequencies."""
    if r.design_model is None:
        return []
    d = r.design
    fd = r.design_model.natural_frequencies / (2 * np.pi)
    ft = r.truth_linear.natural_frequencies / (2 * np.pi)
    k = min(len(fd), 8)
    return ["## Coupled models", "",
            f"Design model: {list(d.design_modes)} modes per link ({r.design_model.ss.nstates} states); truth plant: "
            f"{list(d.truth_modes)} modes per link ({r.truth_linear.ss.nstates} states), {d.truth}. Undamped "
            "frequencies of the linearised arm at the operating point (0 Hz: the rigid-body motion of each joint):",
            "", table(["#", "design [Hz]", "truth [Hz]"], [[str(j + 1), fd[j], ft[j]] for j in range(k)]), ""]


def _metric_cells(m) -> list:
    if m.diverged:
        return ["diverged"] * len(METRIC_HEADER)
    settling = _worst(m.settling_time) if all(m.settled) else "not settled"
    return [settling, _worst(m.overshoot), _worst(m.steady_state_error), m.ee_error,
            1e3 * _worst(m.residual_vibration_peak), _worst(m.peak_torque), _worst(m.time_at_limit),
            str(m.failed_steps)]


def controllers(r) -> list:
    """The comparison table of the runs on the truth plant, and their figures."""
    if not r.runs:
        return []
    d, man = r.design, r.design.maneuver
    rows = [[x.spec.name, x.spec.type + (f" + {x.shaper.kind}" if x.shaper else "")] + _metric_cells(x.metrics)
            for x in r.runs]
    md = ["## Controllers compared", "",
          f"Manoeuvre {[float(v) for v in man.start]} -> {[float(v) for v in man.goal]} rad (joints 1..{len(man.goal)}) "
          f"in {man.duration:g} s (quintic), simulated for {d.t_final:g} s (plus the shaper's delay) on the "
          f"{d.truth} truth plant" + (f", torque limit {list(d.torque_limit)} N m" if d.torque_limit else "") + ".",
          "", table(["controller", "type"] + METRIC_HEADER, rows), "", METRIC_NOTE, "",
          f"![comparison]({names.COMPARISON})", ""]
    for x in r.runs:
        md += [f"![{x.spec.name}]({names.response(x.spec.name)})", ""]
    return md


def _shaper_rows(s) -> list:
    m = s.modes
    keep = [k for k in range(len(m.number)) if m.light[k] or m.targeted[k] or (m.share[k] >= 0.05)]
    return [[str(m.number[k]), m.omega[k] / (2 * math.pi), m.zeta[k], m.damped_hz[k],
             "n/a" if math.isnan(m.share[k]) else f"{100 * m.share[k]:.1f}",
             "yes" if m.light[k] else "no", "**yes**" if m.targeted[k] else "no"] for k in keep]


def shapers(r) -> list:
    """Per shaped controller: the modes it targets and why, its size, and its effect on the residual vibration."""
    shaped = [x for x in r.runs if x.shaper is not None]
    if not shaped:
        return []
    md = ["## Input shapers", "",
          "Closed-loop modes of each shaped controller's loop on the design model, numbered in ascending natural "
          "frequency (the numbers `shaper_modes` takes); share = fraction of the unshaped run's residual vibration "
          "energy (tip deflections about their final values after the reference stops, on the truth plant) in "
          "the mode's frequency band. Modes lighter than `shaper_max_damping`, targeted modes and modes with at "
          "least 5 % of the energy are listed.", ""]
    for x in shaped:
        s = x.shaper
        how = ("chosen from the unshaped run's residual vibration (`shaper_modes = \"residual\"`: the light modes "
               "holding at least 10 % of its energy)" if s.selection == "residual" else
               f"listed in the design file (`shaper_modes = {list(s.targets)}`)")
        md += [f"### {x.spec.name}: {s.kind.upper()} shaper on modes {list(s.targets)}", "",
               f"Targets {how}; {s.n_impulses} impulses over {s.duration:.4g} s (the delay it adds to the "
               f"reference); damping limit {s.max_damping:g}.", "",
               table(["mode", "f_n [Hz]", "zeta", "f_d [Hz]", "share [%]", "light", "targeted"], _shaper_rows(s)), "",
               table(["run", "residual vib. peak [mm]", "residual vib. RMS [mm]"],
                     [["unshaped loop", 1e3 * s.unshaped_peak, 1e3 * s.unshaped_rms],
                      [x.spec.name, 1e3 * s.shaped_peak, 1e3 * s.shaped_rms]]), ""]
        if s.flags:
            md += [f"**Flagged:** {'; '.join(s.flags)}.", ""]
    return md


def _margin_rows(a) -> list:
    rows = []
    for i in range(a.n_inputs):
        if not a.stable:
            rows.append([str(i + 1)] + ["unstable"] * 4)
            continue

        def gm(v, f):
            return "none" if not math.isfinite(v) else f"{v:+.3g} dB at {f:.3g} Hz"

        pm = "none (no crossover)" if not math.isfinite(a.phase_margin_deg[i]) else \
            f"{a.phase_margin_deg[i]:.3g} deg at {a.gain_crossover_hz[i]:.3g} Hz"
        rows.append([str(i + 1), gm(a.gain_margin_lower_db[i], a.phase_crossover_lower_hz[i]),
                     gm(a.gain_margin_upper_db[i], a.phase_crossover_upper_hz[i]), pm,
                     f"{a.loop_disk_margin[i]:.3g} (+/-{a.loop_disk_gain_margin_db[i]:.3g} dB, "
                     f"+/-{a.loop_disk_phase_margin_deg[i]:.3g} deg)"])
    return rows


def _loop_summary(a) -> str:
    if not a.stable:
        return ("**Unstable** on the truth plant at the nominal: no margins (continuous-equivalent spectral abscissa "
                f"{a.spectral_abscissa:.4g} 1/s).")
    return (f"Multivariable disk margin {a.disk_margin:.3g} (every actuator's gain within +/-{a.disk_gain_margin_db:.3g} "
            f"dB and phase within +/-{a.disk_phase_margin_deg:.3g} deg at once) at {a.disk_margin_hz:.3g} Hz; "
            f"Ms = {a.sensitivity_peak:.3g} at {a.sensitivity_peak_hz:.3g} Hz, Mt = "
            f"{a.complementary_sensitivity_peak:.3g} at {a.complementary_sensitivity_peak_hz:.3g} Hz; least damping "
            f"ratio {a.least_damping:.3g}, spectral abscissa {a.spectral_abscissa:.4g} 1/s (continuous equivalent "
            "s = ln z / dt).")


def margins(r) -> list:
    """A margins table per analysed loop at the plant input, with its figures."""
    if not r.loops:
        return []
    md = ["## Loop margins", "",
          "Each feedback loop closed on the linear truth plant at the design's configuration "
          f"({list(r.design.truth_modes)} modes per link), at the plant input (the actuator torques): gain and "
          "phase margins with the loop broken at one actuator and the others closed (lower: the gain reduction, "
          "upper: the gain increase that destabilises), the per-loop and multivariable disk margins, the peaks of "
          "the sensitivity S (Ms) and complementary sensitivity T (Mt). " + DELAY_CONVENTION, ""]
    for lp in r.loops:
        a = lp.analysis
        shared = f"; also the loop of {', '.join(lp.entries[1:])}" if len(lp.entries) > 1 else ""
        md += [f"### {lp.label}", "", f"dt = {a.dt:g} s, delay {_delay(lp.delay)}{shared}.", "",
               table(["joint", "gain margin, lower", "gain margin, upper", "phase margin", "disk margin of the loop"],
                     _margin_rows(a)), "", _loop_summary(a), "",
               f"![{lp.label}: singular values]({names.singular_values(lp.label)})", "",
               f"![{lp.label}: loop gains]({names.loop_gains(lp.label)})", ""]
    return md


def _end(v, bound, side) -> str:
    return f"{v:.7g}" if v is not None else f"none {side} {bound:g}"


def _interval_rows(rb, intervals) -> list:
    rows = []
    for label, si in intervals.items():
        if isinstance(si, UnstableNominal):
            rows.append([label, str(si.delay), "unstable at the nominal", f"{rb.nominal:g}",
                         f"(spectral radius {si.spectral_radius:.4g})"])
            continue
        lo, hi = si.search_range
        rows.append([label, str(si.delay), _end(si.lower, lo, "above"), f"{rb.nominal:g}", _end(si.upper, hi, "below")])
    return rows


def _robust_notes(r) -> list:
    md = []
    same = [f"{', '.join(lp.entries[1:])} {'shares' if len(lp.entries) == 2 else 'share'} the feedback loop of "
            f"{lp.label}" for lp in r.loops if len(lp.entries) > 1]
    if same:
        md += ["; ".join(same) + " (an input shaper filters the reference and leaves the loop unchanged), so each "
               "loop is analysed once.", ""]
    if any(lp.mpc for lp in r.loops):
        md += ["An MPC enters as its control law while no limit is active (\"unconstrained\": Kalman filter and "
               "first-move gain, `LinearMPC.unconstrained_controller`), i.e. its small-signal robustness; with a "
               "limit active the loop is nonlinear and only the simulations above speak for it.", ""]
    for name, why in r.robustness.excluded:
        md += [f"Left out of the study: {name} ({why}).", ""]
    return md


def robustness(r) -> list:
    """Stability intervals at two mode counts, root loci, the sweep or Monte Carlo study."""
    rb = r.robustness
    if rb is None:
        return []
    j = rb.spec.joint + 1
    md = ["## Robustness against the joint stiffness", "",
          f"Joint {j}, nominal sigma_{j} = {rb.nominal:g} N m/rad; each controller designed once at the nominal and "
          f"closed through its sensors on linear truth plants ({list(rb.modes)} modes per link, new roots and modes "
          "at every stiffness).", ""]
    if rb.intervals:
        md += ["Stable interval of sigma_{} (ends to 1e-6 relative; 'none' = no end inside the searched 1e-3..1e3 x "
               "nominal), at the truth model's {} modes per link and at {}:".format(j, list(rb.modes), list(rb.doubled)),
               "", table(["controller", "delay [samples]", "lower [N m/rad]", "nominal", "upper [N m/rad]"],
                         _interval_rows(rb, rb.intervals)), "",
               f"At {list(rb.doubled)} modes per link:", "",
               table(["controller", "delay [samples]", "lower [N m/rad]", "nominal", "upper [N m/rad]"],
                     _interval_rows(rb, rb.intervals_doubled)), "", DELAY_CONVENTION, ""]
    else:
        md += ["Stability intervals not computed (`robustness.interval = false`); the study below samples the "
               "stiffness instead. " + DELAY_CONVENTION, ""]
    md += _robust_notes(r)
    md += [f"### Stiffness root loci over {rb.loci and _range_text(next(iter(rb.loci.values())))}", "",
           "Closed-loop poles in the continuous-equivalent plane s = ln z / dt as sigma_{} moves, coloured by "
           "stiffness; crosses: the nominal poles; diamonds: the poles at a stability boundary.".format(j), ""]
    for label in rb.loci:
        md += [f"![{label}: root locus]({names.root_locus(label)})", ""]
    return md + _study(r)


def _range_text(locus) -> str:
    return f"{locus.stiffness[0]:.4g}..{locus.stiffness[-1]:.4g} N m/rad"


def _study(r) -> list:
    rb = r.robustness
    s = rb.spec
    what = "Sweep" if s.kind == "sweep" else "Monte Carlo"
    rows = []
    for label, res in rb.studies.items():
        summ = res.summary()
        ld = summ.get("metrics", {}).get("least_damping", {})
        rows.append([label, str(res.n_samples), summ.get("fraction_stable"), ld.get("p5"), ld.get("p50")])
    md = [f"### {what} over joint {s.joint + 1}'s stiffness", "",
          (f"{s.samples} stiffnesses log-spaced over {s.range[0]:g}..{s.range[1]:g} x nominal" if s.kind == "sweep" else
           f"{s.samples} samples, {s.distribution} (spread {s.spread:g}), seed {s.seed}") +
          f", executor {s.executor}; rows in `robustness_<controller>.jsonl` (resumable) and `.csv`. The least "
          "damping ratio is that of the continuous-equivalent closed-loop poles (comparable across sample times).", "",
          table(["controller", "samples", "fraction stable", "least damping p5", "least damping p50"], rows), ""]
    if names.has_comparison(r):
        md += [f"![robustness comparison]({names.ROBUSTNESS_COMPARISON})", ""]
    for label, res in rb.studies.items():
        if names.has_study_figure(res):
            md += [f"![{label}]({names.study(label)})", ""]
        else:
            md += [f"{label}: every sample's computation failed ({int(res.failed.sum())} of {res.n_samples}; the "
                   "reasons are in its results file), so there is nothing to plot.", ""]
    return md


def footer(r) -> list:
    """How long the run took."""
    return ["", f"_Generated by flexctrl in {r.run_seconds:.1f} s._", ""]


from .markdown_studies import robust as robust_design, uncertainty  # noqa: E402 - they use table() above

#: the report's sections in order; each ``(report) -> list of lines``
SECTIONS = (header, findings, seed, links, models, controllers, shapers, margins, robustness, robust_design,
            uncertainty, footer)


def render(report) -> str:
    """The whole report.md text."""
    lines: list[str] = []
    for section in SECTIONS:
        lines += section(report)
    return "\n".join(lines)
