"""The work a design implies, and the documented limits a design must stay within.

A design can be valid key by key and still ask for more than a run can deliver: a sample period of
100 s on a nonlinear truth plant whose fastest mode is at 400 rad/s needs 160,000 RK4 substeps per
sample; sixty truth modes per link take a minute to build symbolically; ``robustness.samples =
10**12`` never finishes. :func:`estimate_work` computes, from mode counts and the certified wave
numbers alone (no model is built), what a run will cost:

* states of the design and truth models, 2 (n + sum m_i) for n links with m_i modes each;
* RK4 substeps per sample on the nonlinear truth plant, ceil(dt omega_max / 0.25), with omega_max
  = alpha^2 / tau the truth model's highest constrained-mode frequency [rad/s] (the step
  ``flexctrl.simulate`` takes, h <= 0.25 / omega_max);
* samples per closed-loop run, t_final / dt, and the total RK4 substeps;
* memory of the time series the report keeps (every run's t, x, y, u, u_command, r in float64)
  and of its CSV text;
* robustness samples (times the samples of a run when ``robustness.simulate`` is on);
* ``[robust]``: eigen-analyses of the tuning, candidates x grid points, with candidates = n_starts x
  max_evaluations and per candidate and tuned joint n_grid + 1 grid plants plus
  :data:`REFINE_EVALUATIONS` of the refinement at the worst point; with ``max_settling_time`` every
  candidate also simulates the manoeuvre (candidates x samples of a run);
* ``[uncertainty]``: truth-plant evaluations per linear loop, the Monte Carlo samples plus the
  worst-case search (search_samples + 1 + the box's 2^n vertices for n <= 6 parameters + starts x
  max_evaluations) and, with ``margin``, that search once per bisection step (at most
  :func:`margin_steps`), times the loops (every pd, lqg, lqi and mpc entry, and the robust one).

:func:`check_limits` compares the estimate with :data:`DEFAULT_LIMITS`, or :data:`LARGE_LIMITS`
when the user raises them on purpose (``flexctrl run --allow-large``), and returns one
:class:`~flexctrl.design.schema.Problem` per exceeded limit, naming the key to change.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import FlexctrlError
from .schema import Problem

__all__ = ["Limits", "DEFAULT_LIMITS", "LARGE_LIMITS", "ControllerWork", "WorkEstimate", "estimate_work",
           "check_limits", "SUBSTEP_FACTOR", "REFINE_EVALUATIONS", "margin_steps"]

#: RK4 substep rule of the nonlinear truth plant: h <= SUBSTEP_FACTOR / omega_max [rad]
SUBSTEP_FACTOR = 0.25

#: bytes per CSV number (``repr`` of a float64 and a comma)
_CSV_BYTES_PER_VALUE = 24


@dataclass(frozen=True, kw_only=True)
class Limits:
    """Upper bounds on the work of one design (see docs/howto/cli.md, "Limits").

    Parameters
    ----------
    states : int
        States of the linear truth model, 2 (n + sum m_i).
    nonlinear_states : int
        States of a symbolic nonlinear model (the nonlinear truth plant, an NMPC's model): its
        CasADi build grows like the fourth power of the mode count (60 modes: ~35 s).
    substeps_per_sample : int
        RK4 substeps per sample period on the nonlinear truth plant.
    substeps : float
        RK4 substeps of one closed-loop run (samples x substeps per sample).
    time_steps : float
        Samples of one closed-loop run, t_final / dt.
    memory_bytes : float
        Time series of all closed-loop runs held for the report, plus the largest CSV [bytes].
    robustness_samples : int
        Samples of the robustness study.
    robustness_time_steps : float
        With ``robustness.simulate``: robustness samples x samples of a run.
    horizon : int
        MPC/NMPC prediction horizon [steps].
    seed_figure_samples : int
        ``seed_figures.samples``.
    workers : int
        ``robustness.workers``, ``robust.workers``, ``uncertainty.workers``.
    robust_evaluations : float
        Eigen-analyses of the ``[robust]`` tuning (candidates x grid points).
    robust_time_steps : float
        With ``robust.max_settling_time``: candidates x samples of a run.
    uncertainty_evaluations : float
        Truth-plant evaluations of the ``[uncertainty]`` analyses, all loops.
    uncertainty_time_steps : float
        With ``uncertainty.simulate``: Monte Carlo samples x samples of a run, all loops.
    """

    states: int
    nonlinear_states: int
    substeps_per_sample: int
    substeps: float
    time_steps: float
    memory_bytes: float
    robustness_samples: int
    robustness_time_steps: float
    horizon: int
    seed_figure_samples: int
    workers: int
    robust_evaluations: float
    robust_time_steps: float
    uncertainty_evaluations: float
    uncertainty_time_steps: float


#: The limits of a plain ``flexctrl run`` / ``check``: about ten minutes of work on one core.
DEFAULT_LIMITS = Limits(states=400, nonlinear_states=64, substeps_per_sample=1_000, substeps=1e7, time_steps=1e6,
                        memory_bytes=2.0**31, robustness_samples=100_000, robustness_time_steps=1e8, horizon=500,
                        seed_figure_samples=100_000, workers=64, robust_evaluations=2e6, robust_time_steps=1e8,
                        uncertainty_evaluations=5e5, uncertainty_time_steps=1e8)

#: The limits with ``--allow-large``: hours of work and tens of GiB, not more.
LARGE_LIMITS = Limits(states=4_000, nonlinear_states=256, substeps_per_sample=100_000, substeps=1e9,
                      time_steps=1e8, memory_bytes=2.0**35, robustness_samples=10_000_000,
                      robustness_time_steps=1e10, horizon=5_000, seed_figure_samples=10_000_000, workers=1024,
                      robust_evaluations=2e8, robust_time_steps=1e10, uncertainty_evaluations=5e7,
                      uncertainty_time_steps=1e10)


@dataclass(frozen=True, kw_only=True)
class ControllerWork:
    """The closed-loop run of one ``[[controllers]]`` entry.

    Attributes
    ----------
    path : str
        Its key path, ``controllers[i]``.
    name : str
    dt : float
        Sample period [s].
    time_steps : float
        Samples of the run, t_final / dt (``inf`` if that overflows).
    substeps_per_sample : float
        RK4 substeps per sample on the nonlinear truth plant (0 on a linear truth plant).
    substeps : float
        RK4 substeps of the run.
    memory_bytes : float
        Its time series in memory (float64) [bytes].
    csv_bytes : float
        Its ``timeseries_<name>.csv`` [bytes, approximate].
    """

    path: str
    name: str
    dt: float
    time_steps: float
    substeps_per_sample: float
    substeps: float
    memory_bytes: float
    csv_bytes: float


@dataclass(frozen=True, kw_only=True)
class WorkEstimate:
    """What a design will cost to run (see module docstring).

    Attributes
    ----------
    design_states, truth_states : int or None
        States of the design and truth models (None without an arm).
    max_frequency : float or None
        omega_max [rad/s]: the truth model's highest constrained-mode frequency (None when not
        computed: no arm, or a mode count past its limit).
    fastest_mode : tuple of int or None
        (link, mode) of omega_max, both 1-based.
    controllers : tuple of ControllerWork
    robustness_samples : int
    robustness_time_steps : float
        Simulated samples of the robustness study (0 unless ``robustness.simulate``).
    memory_bytes : float
        All runs' time series plus the largest CSV [bytes].
    robust_evaluations, robust_time_steps : float
        Eigen-analyses and simulated samples of the ``[robust]`` tuning (0 without one).
    uncertainty_evaluations, uncertainty_time_steps : float
        Truth-plant evaluations and simulated samples of the ``[uncertainty]`` analyses (0 without).
    """

    design_states: int | None
    truth_states: int | None
    max_frequency: float | None
    fastest_mode: tuple | None
    controllers: tuple
    robustness_samples: int
    robustness_time_steps: float
    memory_bytes: float
    robust_evaluations: float = 0.0
    robust_time_steps: float = 0.0
    uncertainty_evaluations: float = 0.0
    uncertainty_time_steps: float = 0.0

    def as_dict(self) -> dict:
        """The estimate as plain data (JSON-ready, ``inf`` kept as a float)."""
        return asdict(self)

    def lines(self) -> list[str]:
        """A human-readable summary, one line per model, run and study."""
        out = []
        if self.truth_states is not None:
            w = "" if self.max_frequency is None else (
                f", fastest truth mode {_num(self.max_frequency)} rad/s (link {self.fastest_mode[0]} mode "
                f"{self.fastest_mode[1]})")
            out.append(f"models: design {self.design_states} states, truth {self.truth_states} states{w}")
        for c in self.controllers:
            sub = f", {_num(c.substeps_per_sample)} RK4 substeps per sample ({_num(c.substeps)} in all)" \
                if c.substeps_per_sample else ""
            out.append(f"run {c.name!r}: {_num(c.time_steps)} samples of {c.dt:g} s{sub}, time series "
                       f"{_bytes(c.memory_bytes)}")
        if self.robustness_samples:
            sim = f", {_num(self.robustness_time_steps)} simulated samples" if self.robustness_time_steps else ""
            out.append(f"robustness: {self.robustness_samples} samples{sim}")
        if self.robust_evaluations:
            sim = f", {_num(self.robust_time_steps)} simulated samples" if self.robust_time_steps else ""
            out.append(f"robust: {_num(self.robust_evaluations)} eigen-analyses at most{sim}")
        if self.uncertainty_evaluations:
            sim = f", {_num(self.uncertainty_time_steps)} simulated samples" if self.uncertainty_time_steps else ""
            out.append(f"uncertainty: {_num(self.uncertainty_evaluations)} truth-plant evaluations at most{sim}")
        if self.controllers:
            out.append(f"memory: about {_bytes(self.memory_bytes)}")
        return out


def _num(v: float) -> str:
    if not math.isfinite(v):
        return "more than 1e308"
    if v == int(v) and abs(v) < 1e7:
        return f"{int(v):,}"
    return f"{v:.3g}"


def _bytes(v: float) -> str:
    if not math.isfinite(v):
        return "more than 1e308 bytes"
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if v >= size:
            return f"{v / size:.3g} {unit}"
    return f"{int(v)} bytes"


def _states(n_links: int, modes) -> int:
    return 2 * (n_links + sum(int(m) for m in modes))


def _max_frequency(design, problems: list):
    """omega_max [rad/s] of the truth model and its (link, mode), 1-based, from the certified roots."""
    from ..modal.roots import wave_numbers
    from ..models.lumping import lumped_tip_bodies
    from ..params import dimensionless_groups, wave_number_to_rad_per_s

    best, where = -math.inf, None
    tips = lumped_tip_bodies(design.arm, design.lumping)
    for i, (link, tip, m) in enumerate(zip(design.arm.links, tips, design.truth_modes)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)
                g = dimensionless_groups(link, tip)
                w = wave_number_to_rad_per_s(wave_numbers(*g.as_tuple(), n_modes=int(m)), link)
            if not np.all(np.isfinite(w)):
                raise ArithmeticError(f"omega = {w.tolist()} rad/s")
        except (FlexctrlError, ValueError, ArithmeticError, RuntimeWarning) as exc:
            msg = " ".join(str(exc).split())
            problems.append(Problem(f"arm.links[{i}]", f"the modes of link {i + 1} cannot be computed ({msg}); check "
                                                       "its parameters and the payload"))
            continue
        k = int(np.argmax(w))
        if w[k] > best:
            best, where = float(w[k]), (i + 1, k + 1)
    return (best, where) if where is not None else (None, None)


def estimate_work(design, *, limits: Limits = DEFAULT_LIMITS) -> tuple[WorkEstimate, list[Problem]]:
    """The work ``design`` implies, computed without building a model.

    Parameters
    ----------
    design : flexctrl.design.Design
        A design that passed :func:`~flexctrl.design.load_design`.
    limits : Limits
        Mode counts past ``limits.states`` are not solved for (their frequencies are not needed
        to refuse them).

    Returns
    -------
    estimate : WorkEstimate
    problems : list of Problem
        The truth model's wave numbers could not be computed (extreme link parameters).
    """
    problems: list[Problem] = []
    arm = design.arm
    ds = ts = w_max = where = None
    runs = []
    if arm is not None:
        n = arm.n_links
        ds, ts = _states(n, design.design_modes), _states(n, design.truth_modes)
        if ts <= limits.states:
            w_max, where = _max_frequency(design, problems)
        n_y = 5 * n + 2
        for i, spec in enumerate(design.controllers):
            with np.errstate(over="ignore"):
                steps = float(np.float64(design.t_final) / np.float64(spec.dt)) if design.t_final else 0.0
                sub = 0.0
                if design.truth == "nonlinear" and w_max is not None:
                    sub = max(1.0, math.ceil(min(spec.dt * w_max / SUBSTEP_FACTOR, 1e300)))
                mem = (steps + 1) * 8.0 * (1 + ts + n_y + 3 * n)
                csv = (steps + 1) * _CSV_BYTES_PER_VALUE * (1 + n_y + 2 * n)
                runs.append(ControllerWork(path=f"controllers[{i}]", name=spec.name, dt=spec.dt, time_steps=steps,
                                           substeps_per_sample=sub, substeps=steps * sub, memory_bytes=mem,
                                           csv_bytes=csv))
    rb = design.robustness
    r_samples = int(rb.samples) if rb is not None else 0
    r_steps = float(r_samples) * max((c.time_steps for c in runs), default=0.0) if rb is not None and rb.simulate \
        else 0.0
    memory = sum(c.memory_bytes for c in runs) + max((c.csv_bytes for c in runs), default=0.0)
    run_steps = max((c.time_steps for c in runs), default=0.0)
    return WorkEstimate(design_states=ds, truth_states=ts, max_frequency=w_max, fastest_mode=where,
                        controllers=tuple(runs), robustness_samples=r_samples, robustness_time_steps=r_steps,
                        memory_bytes=memory, **_study_work(design, run_steps)), problems


#: evaluations of the bounded Brent refinement at a candidate's worst grid point (per tuned joint)
REFINE_EVALUATIONS = 25


def margin_steps(k_max: float, rtol: float) -> int:
    """Bisection steps of a robust stability margin at most: 1 + ceil(log2(k_max / rtol)), capped at 60.

    (Each step halves the bracket, which starts at [0, k_max] and ends below rtol x k*; the
    bracket usually closes in two or three steps, since a destabilising set moves its upper end
    to the boundary itself.)
    """
    return int(min(60, 1 + math.ceil(math.log2(max(k_max / rtol, 2.0)))))


def _study_work(design, run_steps: float) -> dict:
    """Evaluations and simulated samples of the [robust] and [uncertainty] sections (module docstring)."""
    out = dict(robust_evaluations=0.0, robust_time_steps=0.0, uncertainty_evaluations=0.0,
               uncertainty_time_steps=0.0)
    rs, us = design.robust, design.uncertainty
    if rs is not None:
        candidates = float(rs.n_starts) * float(rs.max_evaluations)
        out["robust_evaluations"] = candidates * len(rs.joints) * (rs.n_grid + 1 + REFINE_EVALUATIONS)
        spec = next((c for c in design.controllers if c.name == rs.controller), None)
        if rs.max_settling_time is not None and spec is not None and design.t_final:
            out["robust_time_steps"] = candidates * design.t_final / spec.dt  # the tuned entry's samples per run
    if us is not None:
        loops = sum(1 for c in design.controllers if c.type in ("pd", "lqg", "lqi", "mpc")) + (rs is not None)
        n = len(us.ranges)
        search = float(us.search_samples) + 1 + (2 ** n if n <= 6 else 0) + float(us.starts) * float(us.max_evaluations)
        steps = (1 if us.worst_case else 0) + (1 + margin_steps(us.k_max, us.margin_rtol) if us.margin else 0)
        out["uncertainty_evaluations"] = loops * (float(us.samples) + steps * search)
        if us.simulate:
            out["uncertainty_time_steps"] = loops * float(us.samples) * run_steps
    return out


def _over(limit: float, large: float, allow_large: bool) -> str:
    tail = "" if allow_large else f" (--allow-large raises it to {_num(large)})"
    return f"the limit is {_num(limit)}{tail}"


def check_limits(design, estimate: WorkEstimate, *, allow_large: bool = False) -> list[Problem]:
    """One :class:`Problem` per limit ``estimate`` exceeds, naming the key(s) to change.

    Parameters
    ----------
    design : flexctrl.design.Design
    estimate : WorkEstimate
        From :func:`estimate_work`.
    allow_large : bool
        Compare with :data:`LARGE_LIMITS` instead of :data:`DEFAULT_LIMITS`.
    """
    lim = LARGE_LIMITS if allow_large else DEFAULT_LIMITS
    big = LARGE_LIMITS

    def over(name):
        return _over(getattr(lim, name), getattr(big, name), allow_large)

    out: list[Problem] = []
    if estimate.truth_states is not None:
        if estimate.truth_states > lim.states:
            out.append(Problem("models.truth_modes", f"{list(design.truth_modes)} modes per link make a truth model "
                                                     f"of {estimate.truth_states} states; {over('states')}"))
        nonlinear = [("models.truth_modes", design.truth_modes, estimate.truth_states)] if design.truth == "nonlinear" \
            else []
        if any(c.type == "nmpc" for c in design.controllers):
            nonlinear.append(("models.design_modes", design.design_modes, estimate.design_states))
        for key, modes, states in nonlinear:
            if states > lim.nonlinear_states and not (key == "models.truth_modes" and states > lim.states):
                out.append(Problem(key, f"{list(modes)} modes per link make a symbolic nonlinear model of {states} "
                                        f"states (its build grows like the 4th power of the mode count); "
                                        f"{over('nonlinear_states')}"))
    w = estimate.max_frequency
    hint = ""
    if w is not None:
        link_i, mode = estimate.fastest_mode
        link = design.arm.links[link_i - 1]
        hint = (f"the fastest truth mode, link {link_i} mode {mode}, is at {_num(w)} rad/s, set by models.truth_modes "
                f"and arm.links[{link_i - 1}] (length = {link.length:g} m, flexural_rigidity = "
                f"{link.flexural_rigidity:g} N m^2, linear_density = {link.linear_density:g} kg/m)")
    groups: dict = {}  # one problem per limit and dt, naming every controller it concerns
    for spec, c in zip(design.controllers, estimate.controllers):
        t_final = f"maneuver.t_final = {design.t_final:g} s"
        if c.time_steps > lim.time_steps:
            msg = (f"{t_final} at dt = {c.dt:g} s is {_num(c.time_steps)} samples per run; {over('time_steps')}: a "
                   "longer dt or a shorter maneuver.t_final")
        elif c.memory_bytes + c.csv_bytes > lim.memory_bytes:
            msg = (f"{t_final} at dt = {c.dt:g} s keeps {_bytes(c.memory_bytes)} of time series and writes "
                   f"{_bytes(c.csv_bytes)} of CSV; the memory limit is {_bytes(lim.memory_bytes)}"
                   + ("" if allow_large else f" (--allow-large: {_bytes(big.memory_bytes)})"))
        else:
            msg = None
        if msg:
            groups.setdefault(msg, []).append(f"{c.path}.dt")
        if c.substeps_per_sample > lim.substeps_per_sample:
            msg = (f"dt = {c.dt:g} s needs {_num(c.substeps_per_sample)} RK4 substeps per sample on the nonlinear truth "
                   f"plant (h <= {SUBSTEP_FACTOR} / omega_max; {hint}); {over('substeps_per_sample')}: a shorter dt, "
                   "fewer models.truth_modes or models.truth = 'linear'")
            groups.setdefault(msg, []).append(f"{c.path}.dt")
        elif c.substeps > lim.substeps and c.time_steps <= lim.time_steps:
            msg = (f"{_num(c.time_steps)} samples x {_num(c.substeps_per_sample)} RK4 substeps = {_num(c.substeps)} "
                   f"substeps per run ({hint}; {t_final}); {over('substeps')}")
            groups.setdefault(msg, []).append(f"{c.path}.dt")
        horizon = spec.options.get("horizon")
        if spec.type in ("mpc", "nmpc") and horizon is not None and horizon > lim.horizon:
            out.append(Problem(f"{c.path}.horizon", f"{horizon} steps; {over('horizon')}"))
    out += [Problem(", ".join(paths), msg) for msg, paths in groups.items()]
    if sum(c.memory_bytes for c in estimate.controllers) > lim.memory_bytes and \
            not any(p.path.endswith(".dt") for p in out):
        out.append(Problem("maneuver.t_final", f"the {len(estimate.controllers)} runs keep "
                                               f"{_bytes(estimate.memory_bytes)} of time series; the memory limit is "
                                               f"{_bytes(lim.memory_bytes)}"))
    rb = design.robustness
    if rb is not None:
        if rb.samples > lim.robustness_samples:
            out.append(Problem("robustness.samples", f"{_num(rb.samples)} samples; {over('robustness_samples')}"))
        elif estimate.robustness_time_steps > lim.robustness_time_steps:
            out.append(Problem("robustness.samples", f"{rb.samples} samples x {_num(max(c.time_steps for c in estimate.controllers))} "
                                                     f"simulated samples each (robustness.simulate = true) = "
                                                     f"{_num(estimate.robustness_time_steps)}; "
                                                     f"{over('robustness_time_steps')}"))
        if rb.executor != "serial" and rb.workers > lim.workers:
            out.append(Problem("robustness.workers", f"{rb.workers} workers; {over('workers')}"))
    out += _study_limits(design, estimate, lim, over)
    if design.seed_figures and int(design.seed_figures.get("samples", 0)) > lim.seed_figure_samples:
        out.append(Problem("seed_figures.samples", f"{_num(design.seed_figures['samples'])} samples per curve; "
                                                   f"{over('seed_figure_samples')}"))
    return out


def _study_limits(design, estimate: WorkEstimate, lim: Limits, over) -> list[Problem]:
    """The [robust] and [uncertainty] sections' work against the limits, naming the keys to lower."""
    out: list[Problem] = []
    rs, us = design.robust, design.uncertainty
    if rs is not None:
        if estimate.robust_evaluations > lim.robust_evaluations:
            out.append(Problem("robust.max_evaluations, robust.n_starts, robust.n_grid",
                               f"{rs.n_starts} starts x {rs.max_evaluations} candidates x {len(rs.joints)} joint(s) x "
                               f"({rs.n_grid} + 1 grid points + {REFINE_EVALUATIONS} refinement steps) = "
                               f"{_num(estimate.robust_evaluations)} eigen-analyses; {over('robust_evaluations')}"))
        if estimate.robust_time_steps > lim.robust_time_steps:
            out.append(Problem("robust.max_evaluations, robust.max_settling_time",
                               f"every candidate simulates the manoeuvre for the settling-time constraint: "
                               f"{_num(estimate.robust_time_steps)} simulated samples; {over('robust_time_steps')}"))
        if rs.executor != "serial" and rs.workers > lim.workers:
            out.append(Problem("robust.workers", f"{rs.workers} workers; {over('workers')}"))
    if us is not None:
        if estimate.uncertainty_evaluations > lim.uncertainty_evaluations:
            out.append(Problem("uncertainty.samples, uncertainty.search_samples, uncertainty.max_evaluations",
                               f"{_num(estimate.uncertainty_evaluations)} truth-plant evaluations (Monte Carlo, worst "
                               f"case and margin of every linear loop); {over('uncertainty_evaluations')}"))
        if estimate.uncertainty_time_steps > lim.uncertainty_time_steps:
            out.append(Problem("uncertainty.samples", f"{us.samples} samples per loop x the manoeuvre's samples "
                                                      f"(uncertainty.simulate = true) = "
                                                      f"{_num(estimate.uncertainty_time_steps)}; "
                                                      f"{over('uncertainty_time_steps')}"))
        if us.executor != "serial" and us.workers > lim.workers:
            out.append(Problem("uncertainty.workers", f"{us.workers} workers; {over('workers')}"))
    return out
