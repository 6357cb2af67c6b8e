"""The report's **Findings**: best controller per criterion, fragile designs, mode-count convergence.

Pure functions over plain data (no simulation, no model): the report fills :class:`RunFigures`
(one per ``[[controllers]]`` entry) and :class:`LoopFigures` (one per linear feedback loop it
analyses) and :func:`findings` turns them into sentences.

Criteria (best = smallest unless said): settling time (worst joint; a run that does not settle
has none), residual vibration peak (worst link), end-effector error, peak torque (worst joint),
stability interval width (largest, in decades log10(upper / lower) of joint stiffness; an end
not found inside the searched range counts as that range's end, shown as "at least"), disk
margin (largest). Diverged runs take part in no time-domain criterion. Loop criteria (interval,
disk margin) belong to a loop: entries that share one (a shaped variant and its unshaped
controller) tie, and the finding names all of them.

Trade-off: for the best entry b on criterion c, the other criterion c' on which b is furthest
from that criterion's best (ratio value_b / best for smaller-is-better, best / value_b for
larger-is-better); within :data:`TRADE_OFF_TOLERANCE` of the best everywhere reads "no trade-off".

Warnings (DESIGN 4.1 thresholds): disk margin below :data:`DISK_MARGIN_MIN`, a gain margin (either
side, any joint) below :data:`GAIN_MARGIN_MIN_DB`, a phase margin below :data:`PHASE_MARGIN_MIN_DEG`,
a stability-interval end within :data:`INTERVAL_END_FRACTION` of the nominal stiffness
(lower >= (1 - f) sigma_0 or upper <= (1 + f) sigma_0), a loop unstable at the nominal, a diverged
or unsettled run.

Robust design and uncertainty (with ``[robust]`` / ``[uncertainty]`` sections): the tuned
controller's certified stability interval on each tuned joint against the nominal design's and the
requested range (:class:`RobustFigures`), and each loop's robust stability margin k*
(:class:`MarginFigures`); a margin k* < 1 (not robustly stable over the stated ranges), or a loop
without a margin, is a warning.

Convergence: an interval end that moves by more than :data:`CONVERGENCE_TOLERANCE` (relative)
between the truth mode count and about twice it, or is found at one count and not the other,
holds only at the truth model's mode count; so does a best-interval finding whose winner changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RunFigures", "LoopFigures", "RobustFigures", "MarginFigures", "Best", "Findings", "findings",
           "robust_notes", "margin_findings", "DISK_MARGIN_MIN", "GAIN_MARGIN_MIN_DB",
           "PHASE_MARGIN_MIN_DEG", "INTERVAL_END_FRACTION", "CONVERGENCE_TOLERANCE", "TRADE_OFF_TOLERANCE"]

#: disk margin alpha below which a loop is fragile [-]
DISK_MARGIN_MIN = 0.3
#: gain margin (either side) below which a loop is fragile [dB]
GAIN_MARGIN_MIN_DB = 6.0
#: phase margin below which a loop is fragile [deg]
PHASE_MARGIN_MIN_DEG = 30.0
#: an interval end closer than this fraction of the nominal stiffness is a warning
INTERVAL_END_FRACTION = 0.5
#: relative move of an interval end between mode counts above which it is not converged
CONVERGENCE_TOLERANCE = 0.05
#: ratio to the best within which an entry counts as no worse on a criterion
TRADE_OFF_TOLERANCE = 1.1
#: the interval of a loop that is unstable at the nominal
UNSTABLE = "unstable"


@dataclass(frozen=True, kw_only=True)
class RunFigures:
    """One closed-loop run's figures (worst joint / link) [s, m, m, N m]; NaN: not available."""

    name: str
    loop: str | None = None
    diverged: bool = False
    settled: bool = True
    settling_time: float = math.nan
    residual_vibration: float = math.nan
    ee_error: float = math.nan
    peak_torque: float = math.nan


@dataclass(frozen=True, kw_only=True)
class LoopFigures:
    """One feedback loop's margins and stability interval (plain numbers; None: not computed).

    ``gain_margins_db`` and ``phase_margins_deg`` are per joint (1-based in the text); a gain
    margin here is the distance to instability in dB on either side (|lower| and upper), inf when
    none. ``interval`` and ``interval_doubled`` are (lower, upper) [N m/rad], an end None when no
    end lies inside ``search_range``; the string "unstable" when the loop is unstable at the nominal
    on that truth plant; None when not computed.
    """

    name: str
    entries: tuple = ()
    stable: bool = True
    delay: int = 0
    disk_margin: float | None = None
    gain_margins_db: tuple = ()
    phase_margins_deg: tuple = ()
    nominal: float | None = None
    interval: tuple | None = None
    search_range: tuple | None = None
    interval_doubled: tuple | None = None


@dataclass(frozen=True, kw_only=True)
class Best:
    """The best entries on one criterion and the sentence that says it."""

    criterion: str
    names: tuple
    value: float
    text: str


@dataclass(frozen=True, kw_only=True)
class RobustFigures:
    """The ``[robust]`` tuning's certificate as plain numbers.

    ``joints`` 1-based; per joint: ``requested`` (lo, hi), ``tuned`` and ``nominal`` intervals
    (lo, hi) [N m/rad] (an end None: none inside ``search_ranges``; the string "unstable" when the
    loop is unstable at the nominal). ``worst_case`` and ``nominal_worst_case``: the objective's
    worst case over the ranges (least damping ratio [-] or decay rate [1/s]).
    """

    name: str
    nominal_name: str
    objective: str
    joints: tuple
    requested: tuple
    tuned: tuple
    nominal: tuple
    search_ranges: tuple
    certified: bool
    feasible: bool
    worst_case: float
    nominal_worst_case: float


@dataclass(frozen=True, kw_only=True)
class MarginFigures:
    """One loop's robust stability margin k* [-] (None with ``status`` saying why there is none)."""

    name: str
    margin: float | None
    margin_upper: float | None = None
    covers: bool | None = None
    status: str = "ok"


@dataclass(frozen=True, kw_only=True)
class Findings:
    """What the report says first: ``best`` per criterion, ``warnings``, ``convergence``, ``studies``
    (the robust design's certificate and the robust stability margins, in sentences)."""

    best: tuple
    warnings: tuple
    convergence: tuple
    studies: tuple = ()


# criterion -> (label, unit, larger is better, format)
_CRITERIA = {
    "settling_time": ("settling time", "s", False, "{:.3g} s"),
    "residual_vibration": ("residual vibration peak", "mm", False, "{:.3g} mm"),
    "ee_error": ("end-effector error", "mm", False, "{:.3g} mm"),
    "peak_torque": ("peak torque", "N m", False, "{:.3g} N m"),
    "interval": ("stability interval", "decades", True, "{:.3g} decades"),
    "disk_margin": ("disk margin", "-", True, "{:.3g}"),
}
_SCALE = {"residual_vibration": 1e3, "ee_error": 1e3}


def _interval_width(lf: LoopFigures | None, doubled: bool = False) -> float:
    if lf is None:
        return math.nan
    iv = lf.interval_doubled if doubled else lf.interval
    if iv is None or iv == UNSTABLE or lf.search_range is None or not lf.stable:
        return math.nan
    lo = iv[0] if iv[0] is not None else lf.search_range[0]
    hi = iv[1] if iv[1] is not None else lf.search_range[1]
    return math.log10(hi / lo)


def _table(runs, loops: dict) -> dict:
    """criterion -> {entry name: value} (NaN / absent: not comparable)."""
    out = {c: {} for c in _CRITERIA}
    for r in runs:
        lf = loops.get(r.loop)
        if not r.diverged:
            out["settling_time"][r.name] = r.settling_time if r.settled else math.inf
            for c in ("residual_vibration", "ee_error", "peak_torque"):
                out[c][r.name] = _SCALE.get(c, 1.0) * getattr(r, c)
        if lf is not None:
            out["interval"][r.name] = _interval_width(lf)
            dm = lf.disk_margin if (lf.stable and lf.disk_margin is not None) else math.nan
            out["disk_margin"][r.name] = dm
    return {c: {k: v for k, v in d.items() if not math.isnan(v)} for c, d in out.items()}


def _ratio(c: str, value: float, best: float) -> float:
    """How far ``value`` is from ``best`` on criterion c (1 = as good; larger = worse)."""
    larger = _CRITERIA[c][2]
    if value == best:
        return 1.0
    if larger:
        return math.inf if value <= 0 else best / value
    if best <= 0:
        return math.inf if value > 0 else 1.0
    return value / best


def _fmt(c: str, v: float) -> str:
    if math.isinf(v):
        return "not settled" if c == "settling_time" else "unbounded"
    return _CRITERIA[c][3].format(v)


def _names(names) -> str:
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _trade_off(names, c: str, table: dict) -> str:
    """The trade-off sentence of the entries ``names`` (tied best on c; each criterion at the group's best)."""
    worst, worst_c, worst_v = 1.0, None, None
    for c2, vals in table.items():
        mine = [vals[k] for k in names if k in vals]
        if c2 == c or not mine or len(vals) < 2:
            continue
        pick = max if _CRITERIA[c2][2] else min
        v, best = pick(mine), pick(vals.values())
        r = _ratio(c2, v, best)
        if r > worst:
            worst, worst_c, worst_v = r, c2, v
    who = "its" if len(names) == 1 else "their"
    if worst_c is None or worst <= TRADE_OFF_TOLERANCE:
        return (f"no trade-off: {'it is' if len(names) == 1 else 'they are'} within 10 % of the best on every other "
                "criterion.")
    vals = table[worst_c]
    best = (max if _CRITERIA[worst_c][2] else min)(vals.values())
    leaders = [k for k, v in vals.items() if v == best]
    return (f"trade-off: {who} {_CRITERIA[worst_c][0]} is {_fmt(worst_c, worst_v)} against "
            f"{_fmt(worst_c, best)} for {_names(leaders)}.")


def best_per_criterion(runs, loops) -> tuple:
    """One :class:`Best` per criterion with at least two comparable entries (see module docstring)."""
    loops = {lf.name: lf for lf in loops}
    table = _table(runs, loops)
    out = []
    for c, vals in table.items():
        finite = {k: v for k, v in vals.items() if not (c == "settling_time" and math.isinf(v))}
        if len(vals) < 2 or not finite:
            continue
        best = (max if _CRITERIA[c][2] else min)(finite.values())
        names = tuple(k for k, v in finite.items() if v == best)
        label = _CRITERIA[c][0]
        shown = _fmt(c, best)
        if c == "interval":
            lf = loops[next(r.loop for r in runs if r.name == names[0])]
            lo, hi = lf.interval
            shown = (f"from {'below ' + format(lf.search_range[0], 'g') if lo is None else format(lo, '.4g')} to "
                     f"{'above ' + format(lf.search_range[1], 'g') if hi is None else format(hi, '.4g')} N m/rad, "
                     f"{'at least ' if lo is None or hi is None else ''}{best:.3g} decades")
        verb = "largest" if _CRITERIA[c][2] else "smallest"
        text = f"**{label[0].upper() + label[1:]}**: {_names(names)} ({verb}, {shown}); " + \
            _trade_off(names, c, table)
        out.append(Best(criterion=c, names=names, value=float(best), text=text))
    return tuple(out)


def _loop_warnings(lf: LoopFigures) -> list:
    who = lf.name + (f" (also {_names(lf.entries[1:])})" if len(lf.entries) > 1 else "")
    delay = f"delay {lf.delay} sample{'s' if lf.delay != 1 else ''}"
    if not lf.stable:
        return [f"{who}: the loop is **unstable** on the truth plant at the nominal ({delay}): no margins."]
    out = []
    if lf.disk_margin is not None and lf.disk_margin < DISK_MARGIN_MIN:
        out.append(f"{who}: disk margin {lf.disk_margin:.3g} < {DISK_MARGIN_MIN:g} ({delay}).")
    for i, gm in enumerate(lf.gain_margins_db):
        if gm < GAIN_MARGIN_MIN_DB:
            out.append(f"{who}: joint {i + 1} gain margin {gm:.3g} dB < {GAIN_MARGIN_MIN_DB:g} dB ({delay}).")
    for i, pm in enumerate(lf.phase_margins_deg):
        if pm < PHASE_MARGIN_MIN_DEG:
            out.append(f"{who}: joint {i + 1} phase margin {pm:.3g} deg < {PHASE_MARGIN_MIN_DEG:g} deg ({delay}).")
    if lf.interval is not None and lf.interval != UNSTABLE and lf.nominal:
        lo, hi = lf.interval
        f = INTERVAL_END_FRACTION
        if lo is not None and lo >= (1 - f) * lf.nominal:
            out.append(f"{who}: the stability interval's lower end {lo:.4g} N m/rad is within {100 * f:g} % of the "
                       f"nominal {lf.nominal:g} N m/rad ({delay}).")
        if hi is not None and hi <= (1 + f) * lf.nominal:
            out.append(f"{who}: the stability interval's upper end {hi:.4g} N m/rad is within {100 * f:g} % of the "
                       f"nominal {lf.nominal:g} N m/rad ({delay}).")
    return out


def fragility_warnings(runs, loops) -> tuple:
    """Warnings for fragile loops and for runs that diverge or do not settle (module docstring)."""
    out = []
    for r in runs:
        if r.diverged:
            out.append(f"{r.name}: the closed-loop run **diverged**.")
        elif not r.settled:
            out.append(f"{r.name}: does not settle within its run (2 % band held over the hold window).")
    for lf in loops:
        out += _loop_warnings(lf)
    return tuple(out)


def _end_moves(a, b) -> tuple[bool, str]:
    """(converged, description) of one interval end at the truth count (a) and about twice it (b)."""
    if a is None and b is None:
        return True, "none found at either count"
    if a is None or b is None:
        return False, f"{'none' if a is None else format(a, '.4g')} -> {'none' if b is None else format(b, '.4g')}"
    rel = abs(b - a) / abs(a)
    return rel <= CONVERGENCE_TOLERANCE, f"{a:.4g} -> {b:.4g} N m/rad ({100 * (b - a) / a:+.1f} %)"


def convergence_notes(runs, loops, *, modes, doubled_modes) -> tuple:
    """Which interval conclusions hold only at the truth model's mode count (module docstring)."""
    have = [lf for lf in loops if lf.interval is not None and lf.interval_doubled is not None]
    if not have:
        return ()
    m1, m2 = list(modes), list(doubled_modes)
    out, ok = [], []
    for lf in have:
        if UNSTABLE in (lf.interval, lf.interval_doubled):
            if lf.interval != lf.interval_doubled:
                where = m2 if lf.interval_doubled == UNSTABLE else m1
                other = m1 if where == m2 else m2
                out.append(f"{lf.name}: **unstable at the nominal with {where} modes per link** (stable with {other}): "
                           f"its stability, margins and interval hold only for the truth model's {m1} modes.")
            continue
        moved = []
        for which, a, b in (("lower", lf.interval[0], lf.interval_doubled[0]),
                            ("upper", lf.interval[1], lf.interval_doubled[1])):
            conv, text = _end_moves(a, b)
            if not conv:
                moved.append(f"{which} end {text}")
        if moved:
            out.append(f"{lf.name}: {'; '.join(moved)} from {m1} to {m2} modes per link - its interval holds only "
                       f"for the truth model's {m1} modes.")
        else:
            ok.append(lf.name)
    if ok:
        out.insert(0, f"Interval ends of {_names(ok)} move by at most {100 * CONVERGENCE_TOLERANCE:g} % from {m1} to "
                      f"{m2} modes per link (converged).")
    loops_d = {lf.name: lf for lf in loops}
    w1 = {r.name: _interval_width(loops_d.get(r.loop)) for r in runs}
    w2 = {r.name: _interval_width(loops_d.get(r.loop), doubled=True) for r in runs}
    w1 = {k: v for k, v in w1.items() if not math.isnan(v)}
    w2 = {k: v for k, v in w2.items() if not math.isnan(v)}
    if len(w1) >= 2 and w2:
        b1 = {k for k, v in w1.items() if v == max(w1.values())}
        b2 = {k for k, v in w2.items() if v == max(w2.values())}
        if not b1 & set(w2):
            out.append(f"The widest stability interval, {_names(sorted(b1))}'s at {m1} modes, has no interval at {m2} "
                       "(unstable at the nominal): that finding holds only for the truth model's mode count.")
        elif b1 != b2:
            out.append(f"The widest stability interval is {_names(sorted(b1))}'s at {m1} modes but "
                       f"{_names(sorted(b2))}'s at {m2}: that finding holds only for the truth model's mode count.")
    return tuple(out)


def _iv_text(iv, search) -> str:
    if iv == UNSTABLE:
        return "unstable at the nominal"
    lo, hi = iv
    a = f"below {search[0]:.4g}" if lo is None else f"{lo:.4g}"
    b = f"above {search[1]:.4g}" if hi is None else f"{hi:.4g}"
    return f"[{a}, {b}] N m/rad"


def _covers(iv, requested) -> bool:
    if iv == UNSTABLE:
        return False
    lo, hi = iv
    return (lo is None or lo < requested[0]) and (hi is None or hi > requested[1])


def robust_notes(rf: RobustFigures) -> tuple:
    """Sentences: the tuned controller's certified range per joint against the nominal design's."""
    unit = "" if rf.objective == "damping" else " 1/s"
    what = "least damping ratio" if rf.objective == "damping" else "least decay rate"
    out = []
    for j, req, tu, no, sr in zip(rf.joints, rf.requested, rf.tuned, rf.nominal, rf.search_ranges):
        req_t = f"[{req[0]:.4g}, {req[1]:.4g}] N m/rad"
        verdict = (f"**certified** stable over the requested {req_t}" if _covers(tu, req) else
                   f"**not certified** over the requested {req_t} (the widest range it achieves is shown)")
        before = "covers it too" if _covers(no, req) else "does not cover it"
        out.append(f"{rf.name} on joint {j}: stable on {_iv_text(tu, sr)}, {verdict}; the nominal design "
                   f"{rf.nominal_name} is stable on {_iv_text(no, sr)} and {before}.")
    out.append(f"{rf.name}: worst-case {what} over the range {rf.worst_case:.4g}{unit} (nominal design "
               f"{rf.nominal_worst_case:.4g}{unit})" + ("" if rf.feasible else "; its constraints are **not met**")
               + ".")
    return tuple(out)


def margin_findings(margins) -> tuple[tuple, tuple]:
    """(notes, warnings) of the loops' robust stability margins: k* >= 1 a note, k* < 1 or none a warning."""
    notes, warns = [], []
    for m in margins:
        if m.margin is None:
            warns.append(f"{m.name}: no robust stability margin ({m.status}).")
        elif m.covers:
            bound = " (no loss of stability found up to k_max)" if m.margin_upper is None or \
                math.isinf(m.margin_upper) else ""
            notes.append(f"{m.name}: robust stability margin k* = {m.margin:.4g} >= 1{bound}: robustly stable over "
                         "the stated parameter ranges.")
        else:
            warns.append(f"{m.name}: robust stability margin k* = {m.margin:.4g} < 1: **not robustly stable** over "
                         "the stated parameter ranges (stable only in the box scaled by k*).")
    return tuple(notes), tuple(warns)


def findings(runs, loops, *, modes=None, doubled_modes=None, robust: RobustFigures | None = None,
             margins=()) -> Findings:
    """All findings of a report.

    Parameters
    ----------
    runs : sequence of RunFigures
        One per controller entry, in report order.
    loops : sequence of LoopFigures
        One per analysed feedback loop (``RunFigures.loop`` names one of them).
    modes, doubled_modes : sequence of int, optional
        Truth modes per link and the larger count the intervals were repeated at.
    robust : RobustFigures, optional
        The ``[robust]`` tuning's certificate.
    margins : sequence of MarginFigures
        The loops' robust stability margins (``[uncertainty]``).
    """
    runs, loops = tuple(runs), tuple(loops)
    conv = convergence_notes(runs, loops, modes=modes, doubled_modes=doubled_modes) if doubled_modes else ()
    notes, warns = margin_findings(margins)
    studies = (robust_notes(robust) if robust is not None else ()) + notes
    return Findings(best=best_per_criterion(runs, loops), warnings=fragility_warnings(runs, loops) + warns,
                    convergence=conv, studies=studies)
