"""The markdown of the ``[robust]`` and ``[uncertainty]`` sections (one function per section, in :data:`.markdown.SECTIONS`).

:func:`robust` shows the tuned structure, its parameters against the nominal design's, the worst
case before and after and where it occurs, the constraints, the certificate (the exact stability
interval per tuned joint and whether it contains the requested range, said plainly) and the
optimiser's history; :func:`uncertainty` each loop's Monte Carlo summary, worst case and robust
stability margin. Joints and links 1-based.
"""

from __future__ import annotations

import math

from . import names
from .encode import fmt

__all__ = ["robust", "uncertainty"]


def _table(header, rows) -> str:
    from .markdown import table  # the one table writer (markdown imports this module)

    return table(header, rows)


def _iv(iv) -> str:
    if iv is None:
        return "unstable at the nominal"
    lo = f"none above {iv.search_range[0]:.4g}" if iv.lower is None else f"{iv.lower:.7g}"
    hi = f"none below {iv.search_range[1]:.4g}" if iv.upper is None else f"{iv.upper:.7g}"
    return f"[{lo}, {hi}]"


def _where(fig) -> str:
    return ", ".join(f"sigma_{j + 1} = {s:.5g} N m/rad" for j, s in fig.worst_stiffness.items())


def _constraint_rows(rep) -> list:
    t, rs = rep.tuning, rep.spec
    rows = []
    if rs.min_disk_margin is not None:
        rows.append([f"least disk margin at the nominal (constraint >= {rs.min_disk_margin:g})",
                     t.nominal.min_disk_margin, t.tuned.min_disk_margin])
    if rs.max_settling_time is not None:
        rows.append([f"settling time of the manoeuvre [s], linear nominal truth plant (constraint <= "
                     f"{rs.max_settling_time:g})", t.nominal.settling_time, t.tuned.settling_time])
    rows.append(["constraints met", "yes" if t.nominal.feasible else "no", "yes" if t.tuned.feasible else "**no**"])
    return rows


def robust(r) -> list:
    """The tuned controller: structure, parameters, worst case before/after, constraints, certificate, history."""
    rep = r.robust
    if rep is None:
        return []
    t, rs = rep.tuning, rep.spec
    what = "least damping ratio zeta = -Re s / |s| over all closed-loop poles" if t.objective == "damping" else \
        "least decay rate -max Re s [1/s]"
    ranges = "; ".join(f"joint {j + 1}: [{lo:.5g}, {hi:.5g}] N m/rad ({rs.range[0]:g}..{rs.range[1]:g} x nominal "
                       f"{rep.nominal_stiffness[j]:g})" for j, (lo, hi) in t.ranges.items())
    params = [[name, rep.initial[name], t.parameters[name], *rep.bounds[name]] for name in t.parameters]
    unit = "" if t.objective == "damping" else " [1/s]"
    figures = [[f"worst case over the range{unit}", t.nominal.worst_case, t.tuned.worst_case],
               ["where it occurs (other joints nominal)", _where(t.nominal), _where(t.tuned)],
               [f"at the nominal stiffness{unit}", t.nominal.nominal_value, t.tuned.nominal_value]]
    figures += _constraint_rows(rep)
    cert = [[str(c.joint + 1), f"[{c.requested[0]:.5g}, {c.requested[1]:.5g}]", _iv(c.interval), _iv(iv0),
             "**yes**" if c.contains else "**NO**"] for c, iv0 in zip(t.certificate, t.nominal_intervals)]
    verdict = ("**Certified**: the tuned controller's exact stability interval contains the requested range on every "
               "tuned joint." if t.certified else
               "**Not certified**: on at least one tuned joint the tuned controller's stability interval does not "
               "contain the requested range; the interval shown is the widest range this structure achieved here.")
    return ["## Robust design", "",
            f"{rep.tuned_spec.name}: the {rep.entry.type} entry {rep.entry.name!r} retuned with the structure {rep.structure} for "
            f"the best worst-case {what} (continuous equivalent s = ln z / dt) over truth plants spanning {ranges}; "
            f"{list(r.design.truth_modes)} truth modes per link, no computation delay. Nelder-Mead in log10 of the "
            f"parameters from the entry's values and {rs.n_starts - 1} seeded Latin-hypercube starts (seed "
            f"{rs.seed}), {rs.max_evaluations} evaluations each, worst case on a {rs.n_grid}-point log grid refined "
            f"at its minimum; {t.n_evaluations} candidates in {rep.seconds:.1f} s (executor {rs.executor}). Figures "
            "re-measured on a grid four times finer. The tuned controller runs above as "
            f"{rep.tuned_spec.name!r} (unshaped) and is analysed below like every loop.", "",
            _table(["parameter", f"nominal ({rep.entry.name})", "tuned", "lower bound", "upper bound"], params), "",
            _table(["", f"nominal design ({rep.entry.name})", f"tuned ({rep.tuned_spec.name})"], figures), "",
            "Certificate: the exact stability interval of sigma_j (ends to 1e-6 relative; 'none' = no end inside the "
            "searched range), other joints nominal:", "",
            _table(["joint", "requested [N m/rad]", "tuned [N m/rad]", "nominal design [N m/rad]",
                    "contains the requested range"], cert), "",
            verdict, "", *[f"- {line}" for line in t.summary().splitlines()], "",
            f"![{rep.tuned_spec.name}: optimiser history]({names.ROBUST_HISTORY})", ""]


# ---------------------------------------------------------------------------------------------
def _pct(res, key):
    ld = res.summary().get("metrics", {}).get("least_damping", {})
    return ld.get(key)


def _value(v: float, unit: str) -> str:
    return f"{v:.5g}" + (f" {unit}" if unit and unit != "-" else "")


def uncertainty(r) -> list:
    """Per loop: the Monte Carlo summary, the worst case in the stated box, the robust stability margin."""
    u = r.uncertainty
    if u is None:
        return []
    s = u.spec
    par = [[n, u.units[n], u.nominal[n], s.ranges[n][0], s.ranges[n][1],
            (f"lognormal, log_std {s.distributions[n]['log_std']:g}" if n in s.distributions and
             s.distributions[n]["kind"] == "lognormal" else "uniform on the range")] for n in u.names]
    md = ["## Uncertainty", "",
          f"Each loop designed once at the nominal and closed on truth plants built for the sampled arm "
          f"({list(r.design.truth_modes)} modes per link; new tip bodies, roots and modes at every sample"
          + (", static equilibrium re-solved under gravity" if r.design.arm.gravity > 0 else "") + "). "
          "zeta_min = least -Re s / |s| over *all* closed-loop poles (s = ln z / dt; a real pole counts +1 stable, "
          "-1 unstable): > 0 exactly when the loop is stable. The box of scale k is [p0 - k (p0 - low), p0 + k "
          "(high - p0)] per parameter (k = 1: the stated ranges).", "",
          _table(["parameter", "unit", "nominal", "low", "high", "Monte Carlo draws"], par), ""]
    rows = []
    for lu in u.loops:
        sm = lu.monte_carlo.summary()
        ci = sm.get("fraction_stable_ci95") or (math.nan, math.nan)
        rows.append([lu.label, str(lu.monte_carlo.n_samples), sm.get("fraction_stable"),
                     f"[{fmt(ci[0])}, {fmt(ci[1])}]", _pct(lu.monte_carlo, "p5"), _pct(lu.monte_carlo, "p50"),
                     _pct(lu.monte_carlo, "p95")])
    md += [f"### Monte Carlo ({s.samples} samples, seed {s.seed}, executor {s.executor})", "",
           "Rows in `uncertainty_<loop>.jsonl` (resumable) and `.csv`. Fraction stable with its 95 % Wilson "
           "interval; least damping ratio percentiles over the stable samples' oscillatory poles.", "",
           _table(["loop", "samples", "fraction stable", "95 % interval", "least damping p5", "p50", "p95"], rows), ""]
    if s.worst_case:
        md += _worst_case_md(u)
    if s.margin:
        md += _margin_md(u)
    for label, why in u.excluded:
        md += [f"Left out of the uncertainty analyses: {label} ({why}).", ""]
    return md


def _worst_case_md(u) -> list:
    rows = []
    for lu in u.loops:
        w = lu.worst_case
        if w is None:
            rows.append([lu.label, "n/a", lu.status] + ["-"] * (len(u.names) + 1))
            continue
        faces = [n for n, b in zip(u.names, w.on_boundary) if b]
        rows.append([lu.label, w.least_damping, "yes" if w.stable else "**no**",
                     *[_value(w.parameters[n], u.units[n]) for n in u.names],
                     ("yes: " + ", ".join(faces)) if faces else "no (interior)"])
    return ["### Worst case in the stated box", "",
            f"Least zeta_min found by bounded local optimisation (Powell, {u.spec.starts} start(s)) from the worst of "
            f"{u.spec.search_samples} uniform draws, the box's vertices and the nominal; never above the sampled worst.",
            "", _table(["loop", "zeta_min", "stable", *u.names, "on the box boundary"], rows), ""]


def _margin_md(u) -> list:
    rows, lines = [], []
    for lu in u.loops:
        m = lu.margin
        if m is None:
            rows.append([lu.label, "n/a", "-", "no", lu.status])
            lines.append(f"- {lu.label}: {lu.status}")
            continue
        where = "none found up to k_max" if m.parameters is None else \
            ", ".join(f"{n} = {_value(m.parameters[n], u.units[n])}" for n in u.names)
        rows.append([lu.label, m.margin, m.margin_upper, "**yes** (k* >= 1)" if m.covers_stated_ranges else
                     "**no** (k* < 1)", where])
        lines.append(f"- {lu.label}: {m.statement}.")
    return ["### Robust stability margin", "",
            f"k* = the largest box scale for which the loop is stable on the whole box (bisection on k up to k_max = "
            f"{u.spec.k_max:g}, the worst case inside each box; bracket to {u.spec.margin_rtol:g} relative); what "
            "MATLAB's robstab reports for real parametric uncertainty. The destabilising set lies on the boundary of "
            "the box of scale k*.", "",
            _table(["loop", "k*", "upper end of the bracket", "robustly stable over the stated ranges",
                    "destabilising parameter set"], rows), "", *lines, ""]
