"""The main job: run a validated design and write its report.

:func:`run_design` computes everything first (modal tables, models, controllers, closed-loop runs
on the truth plant, robustness), then writes DIR/report.md (figures embedded), DIR/summary.json
(every number of the report), DIR/*.png, DIR/*.csv and DIR/design.resolved.json. Each report file
is written to a temporary name and renamed, so a crash never leaves a half-written report; only the
robustness results file (``robustness_samples.jsonl``) grows sample by sample, which is what lets an
interrupted run resume.
"""

from __future__ import annotations

import csv
import io as _io
import json
import math
import time
from pathlib import Path

import numpy as np

from .controllers.lqr import lqg, lqr_design
from .controllers.pd import joint_pd
from .controllers.shaping import input_shaper
from .design.loader import ControllerSpec, Design
from .errors import ParameterError
from .io import atomic_write
from .io import png_bytes as _png
from .models.arm import arm_dynamics
from .models.linearize import coupled_model
from .models.lumping import lumped_tip_bodies
from .modal.roots import wave_numbers
from .params import dimensionless_groups, wave_number_to_hz
from .robustness.closed_loop import closed_loop_modes
from .robustness.interval import stability_interval
from .robustness.truth import TruthPlants
from .simulation import metrics, simulate

__all__ = ["run_design", "build_controller"]


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(w) for k, w in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(w) for w in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, complex):
        return [v.real, v.imag]
    return v


def build_controller(spec: ControllerSpec, design_model, n_joints: int, torque_limit=None):
    """The flexctrl controller a ``[[controllers]]`` entry describes, designed on ``design_model``."""
    o = spec.options
    if spec.type == "pd":
        return joint_pd(o["kp"], o["kd"], dt=spec.dt, n_joints=n_joints,
                        configuration=design_model.configuration, holding_torque=design_model.u0)
    if spec.type in ("lqg", "lqi"):
        d = lqr_design(design_model, o["Q"], o["R"], dt=spec.dt, integral=spec.type == "lqi",
                       integral_weight=o.get("integral_weight", 1.0))
        return lqg(d, sensors=o["sensors"], process_noise=o["process_noise"], measurement_noise=o["measurement_noise"],
                   anti_windup=bool(o.get("anti_windup", True)) if spec.type == "lqi" else True)
    if spec.type == "mpc":
        from .controllers.mpc import linear_mpc

        return linear_mpc(design_model, dt=spec.dt, horizon=o["horizon"], Q=o["Q"], R=o["R"],
                          torque_limit=list(torque_limit), sensors=o.get("sensors"),
                          preview=bool(o.get("preview", True)))
    if spec.type == "nmpc":
        from .controllers.nmpc import nonlinear_mpc

        dyn = arm_dynamics(design_model.dynamics.arm, n_modes=design_model.dynamics.n_modes,
                           lumping=design_model.dynamics.lumping)
        return nonlinear_mpc(dyn, dt=spec.dt, horizon=o["horizon"], Q=o["Q"], R=o["R"],
                             torque_limit=list(torque_limit), configuration=design_model.configuration,
                             sensors=o.get("sensors"))
    raise ParameterError(f"unknown controller type {spec.type!r}")


def _fmt(v, digits=4):
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "unbounded"
        return f"{v:.{digits}g}"
    return str(v)


_METRIC_HEADER = ["settling [s]", "overshoot [%]", "steady-state error [rad]", "ee error [m]",
                  "residual vib. peak [mm]", "peak torque [N m]", "time at limit [s]", "failed steps"]
_METRIC_NOTE = ("Each cell is the worst joint (or link): settling within 2 % of the move held over the last "
                "max(0.5 s, 10 % of the run) (\"not settled\" otherwise); overshoot in percent of the move; "
                "steady-state error |theta(t_final) - goal|; ee error from the goal's end effector in static "
                "equilibrium; residual vibration peak of the tip deflections about their final value after "
                "the (shaped) reference stops; applied torques. Definitions: docs/metrics.md.")


def _metric_cells(m) -> list:
    """The controller-comparison cells of one run's :class:`~flexctrl.performance.Metrics` (worst joint)."""
    if m.diverged:
        return ["diverged"] * len(_METRIC_HEADER)

    def worst(values):
        finite = [v for v in values if math.isfinite(v)]
        return max(finite) if finite else math.nan

    settling = worst(m.settling_time) if all(m.settled) else "not settled"
    return [settling, worst(m.overshoot), worst(m.steady_state_error), m.ee_error,
            1e3 * worst(m.residual_vibration_peak), worst(m.peak_torque), worst(m.time_at_limit),
            str(m.failed_steps)]


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) if not isinstance(c, str) else c for c in r) + " |" for r in rows]
    return "\n".join(out)


def _csv_bytes(header, rows) -> bytes:
    buf = _io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue().encode()


def _executor(rb):
    """The executor a design's robustness section names, and a function that shuts it down."""
    if rb.executor == "serial":
        return None, lambda: None
    if rb.executor == "process":
        from .robustness.sweeps import process_pool

        pool = process_pool(rb.workers)
        return pool, lambda: pool.shutdown()
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=rb.workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client.get_executor(), close


def _robustness_studies(design: Design, controllers: dict, out: Path, files: dict, md: list, say,
                        delay_of: dict) -> list:
    """Sweep or Monte Carlo of each controller; rows go to a resumable results file as they finish."""
    from .robustness import plots as rplots
    from .robustness.sweeps import LogNormal, Uniform, monte_carlo, sweep_1d

    rb = design.robustness
    arm = design.arm
    s0 = arm.links[rb.joint].joint_stiffness
    out.mkdir(parents=True, exist_ok=True)  # the results files grow sample by sample (resume)
    executor, close = _executor(rb)
    results, studies = {}, []
    try:
        for name, ctl in controllers.items():
            slug = "".join(ch if ch.isalnum() else "_" for ch in name.lower())
            common = dict(n_modes_truth=design.truth_modes, configuration=design.configuration,
                          lumping=design.lumping, margins=False, executor=executor,
                          results=out / f"robustness_{slug}.jsonl", quiet=not rb.progress, delay=delay_of[name])
            if rb.simulate:
                common.update(maneuver=design.maneuver, t_final=design.t_final, torque_limit=design.torque_limit)
            say(f"  {rb.kind} of {name} ...")
            if rb.kind == "sweep":
                res = sweep_1d(ctl, arm, joint=rb.joint, stiffness_range=(rb.range[0] * s0, rb.range[1] * s0),
                               n_points=max(rb.samples, 2), interval=False, **common)
            else:
                dist = LogNormal(log_std=rb.spread) if rb.distribution == "lognormal" else \
                    Uniform(low=s0 / (1 + rb.spread), high=s0 * (1 + rb.spread))
                res = monte_carlo(ctl, arm, {rb.joint: dist}, n_samples=rb.samples, seed=rb.seed, **common)
            results[name] = res
            csv_path = out / f"robustness_{slug}.csv"
            res.to_csv(csv_path)
            summ = res.summary()
            studies.append(dict(controller=name, kind=rb.kind, n_samples=res.n_samples,
                                n_computed=res.n_computed, n_resumed=res.n_resumed, delay=delay_of[name],
                                summary=_jsonable(summ)))
            if rb.kind == "sweep":
                files[f"robustness_{slug}.png"] = _png(rplots.plot_metrics(res, title=name))
            else:
                files[f"robustness_{slug}.png"] = _png(rplots.plot_monte_carlo(res, title=name))
    finally:
        close()
    what = "sweep" if rb.kind == "sweep" else "Monte Carlo"
    md += [f"### {what} over joint {rb.joint + 1}'s stiffness", "",
           (f"{rb.samples} stiffnesses log-spaced over {rb.range[0]:g}..{rb.range[1]:g} x nominal"
            if rb.kind == "sweep" else
            f"{rb.samples} samples, {rb.distribution} (spread {rb.spread:g}), seed {rb.seed}") +
           f", executor {rb.executor}; rows in `robustness_<controller>.jsonl` (resumable) and `.csv`.", "",
           _table(["controller", "samples", "fraction stable", "least damping p5", "least damping p50"],
                  [[s["controller"], str(s["n_samples"]), s["summary"].get("fraction_stable"),
                    s["summary"].get("metrics", {}).get("least_damping", {}).get("p5"),
                    s["summary"].get("metrics", {}).get("least_damping", {}).get("p50")] for s in studies]), ""]
    if len(results) > 1:
        files["robustness_comparison.png"] = _png(rplots.plot_controller_comparison(results, "spectral_radius"))
        md += ["![robustness comparison](robustness_comparison.png)", ""]
    for name in results:
        slug = "".join(ch if ch.isalnum() else "_" for ch in name.lower())
        md += [f"![{name}](robustness_{slug}.png)", ""]
    return studies


def run_design(design: Design, out: Path, *, quiet: bool = True, log=print, allow_large: bool = False,
               force: bool = False) -> dict:
    """Validate ``design`` fully, then run it and write its report into folder ``out``.

    Nothing is computed or written before the design has passed
    :func:`~flexctrl.design.validation.validate_design` (scales, the work estimate against the
    documented limits, models, controllers and shapers designed) and ``out`` has passed
    :func:`~flexctrl.output.check_output_folder`. The run then holds ``out``'s lock and marks the
    folder with the design's identity (:class:`~flexctrl.output.OutputFolder`).

    Parameters
    ----------
    design : Design
        From :func:`~flexctrl.design.load_design`.
    out : str or os.PathLike
        Output folder (created if needed).
    quiet : bool
        No progress lines through ``log``.
    log : callable
        Where progress lines go.
    allow_large : bool
        Check against the raised limits (``--allow-large``, :data:`~flexctrl.design.limits.LARGE_LIMITS`).
    force : bool
        Replace another design's results in ``out`` (``--force``) instead of refusing.

    Returns
    -------
    dict
        The summary (also written to ``out/summary.json``).

    Raises
    ------
    DesignError
        The design fails validation (nothing computed, nothing written).
    ParameterError
        ``out`` is not writable, is locked by another run, or holds another design's results.
    """
    from .design.validation import validate_design
    from .output import OutputFolder

    estimate = validate_design(design, allow_large=allow_large)
    if not quiet:
        for line in estimate.lines():
            log(f"work: {line}")
    with OutputFolder(out, design, force=force):
        return _run_design(design, Path(out), quiet=quiet, log=log)


def _run_design(design: Design, out: Path, *, quiet: bool = True, log=print) -> dict:
    """Compute everything of a validated design and write the report into ``out`` (see run_design)."""
    from . import plotting  # matplotlib only when a report is written
    from .seed import seed_figure

    say = (lambda *a: None) if quiet else log
    out = Path(out)
    t_start = time.perf_counter()
    files: dict[str, bytes] = {}
    md = [f"# {design.name}", "", f"Design file: `{design.source}` (resolved copy: `design.resolved.json`).", ""]
    summary: dict = {"name": design.name, "source": design.source}

    if design.seed_figures:
        say("seed figures ...")
        figs = []
        md += ["## The seed's dimensionless study", ""]
        figures = design.seed_figures["figures"]
        figures = figures if isinstance(figures, list) else [figures]
        for n in figures:
            data = seed_figure(int(n), n_K=int(design.seed_figures["samples"]))
            name = f"seed_figure_{int(n):02d}.png"
            files[name] = _png(plotting.plot_seed_figure(data))
            figs.append(dict(figure=int(n), link=data.link, mode=data.mode, varied=data.varied,
                             values=list(data.values), admissible=list(data.admissible),
                             alpha_at_K1=data.alpha[:, 0].tolist(), alpha_at_K1e4=data.alpha[:, -1].tolist()))
            md += [f"### Figure {n}: alpha_{data.link}{data.mode} against K" +
                   ("" if all(data.admissible) else " (dashed curve: inadmissible tip body, uncertified)"), "",
                   f"![Figure {n}]({name})", ""]
        summary["seed_figures"] = figs

    if design.arm is not None:
        arm = design.arm
        n = arm.n_links
        say("modal analysis ...")
        tips = lumped_tip_bodies(arm, design.lumping)
        modal_rows, modal_summary = [], []
        for i, (link, tip, m) in enumerate(zip(arm.links, tips, design.truth_modes)):
            g = dimensionless_groups(link, tip)
            alpha = wave_numbers(*g.as_tuple(), n_modes=m)
            f = wave_number_to_hz(alpha, link)
            modal_summary.append(dict(link=i + 1, K=g.K, Lambda=g.Lambda, Gamma=g.Gamma, mu=g.mu,
                                      alpha=alpha.tolist(), frequency_hz=f.tolist()))
            for j in range(m):
                modal_rows.append([str(i + 1), str(j + 1), f"{alpha[j]:.10f}", f"{f[j]:.5g}"])
        md += ["## Links and their modes", "",
               "Each link's modes are computed with its shaft held still and its distal structure lumped into a tip "
               f"body (first moment {'included' if design.lumping.include_first_moment else 'dropped'}, "
               f"configuration {[float(v) for v in design.configuration]} rad). Certified wave numbers (eq. 21) and clamped-shaft "
               "natural frequencies:", "",
               _table(["link", "K", "Lambda", "Gamma", "mu"],
                      [[str(s["link"]), s["K"], s["Lambda"], s["Gamma"], s["mu"]] for s in modal_summary]), "",
               _table(["link", "mode", "alpha", "f [Hz]"], modal_rows), ""]
        summary["links"] = modal_summary

        say("models ...")
        design_model = coupled_model(arm, design.configuration, n_modes=design.design_modes, lumping=design.lumping)
        truth_lin = coupled_model(arm, design.configuration, n_modes=design.truth_modes, lumping=design.lumping)
        f_design = design_model.natural_frequencies / (2 * np.pi)
        f_truth = truth_lin.natural_frequencies / (2 * np.pi)
        k = min(len(f_design), 8)
        md += ["## Coupled models", "",
               f"Design model: {list(design.design_modes)} modes per link ({design_model.ss.nstates} states); "
               f"truth plant: {list(design.truth_modes)} modes per link ({truth_lin.ss.nstates} states), "
               f"{design.truth}. Undamped frequencies of the linearised arm at the operating point:", "",
               _table(["#", "design [Hz]", "truth [Hz]"], [[str(j + 1), f_design[j], f_truth[j]] for j in range(k)]),
               ""]
        summary["models"] = dict(design_frequencies_hz=f_design.tolist(), truth_frequencies_hz=f_truth.tolist(),
                                 holding_torque=np.asarray(design_model.u0).tolist())
        if design.controllers:
            truth = arm_dynamics(arm, n_modes=design.truth_modes, lumping=design.lumping) \
                if design.truth == "nonlinear" else truth_lin
            man = design.maneuver
            results, rows, ctrl_summary, diverged = {}, [], [], []
            controllers = {}   # the feedback loops the robustness study analyses, each once
            delay_of = {}      # loop label -> samples of computation delay of that loop
            loop_of, shared = {}, {}  # feedback-law key -> its label; label -> entries sharing it
            for spec in design.controllers:
                say(f"controller {spec.name} ...")
                ctl = build_controller(spec, design_model, n, design.torque_limit)
                if spec.type in ("pd", "lqg", "lqi", "mpc"):
                    # a shaper filters the reference: it leaves the loop (and its robustness) unchanged
                    law = {k: v for k, v in spec.options.items() if not k.startswith("shaper")}
                    key = json.dumps([spec.type, spec.dt, spec.delay, _jsonable(law)], sort_keys=True)
                    if key in loop_of:
                        shared[loop_of[key]].append(spec.name)
                    else:
                        # an MPC enters as its small-signal loop: the law while no limit is active
                        label = f"{spec.name} (unconstrained)" if spec.type == "mpc" else spec.name
                        loop_of[key], shared[label] = label, []
                        controllers[label] = ctl.unconstrained_controller() if spec.type == "mpc" else ctl
                        delay_of[label] = spec.delay
                shaper = None
                linear = spec.type in ("pd", "lqg", "lqi")
                if spec.options.get("shaper", "none") != "none" and not linear:
                    raise ParameterError(f"controllers: {spec.name}: shapers are designed from a linear "
                                         "controller's closed-loop modes; remove 'shaper' from this MPC entry")
                if spec.options.get("shaper", "none") != "none":
                    wn, zeta = closed_loop_modes(ctl, design_model, delay=spec.delay)
                    sel = zeta < spec.options["shaper_max_damping"]
                    if not np.any(sel):
                        raise ParameterError(f"controllers: {spec.name}: no closed-loop mode is lighter than "
                                             f"shaper_max_damping={spec.options['shaper_max_damping']}")
                    shaper = input_shaper(spec.options["shaper"], omega=list(wn[sel]), zeta=list(zeta[sel]))
                t_final = design.t_final + (shaper.duration if shaper else 0.0)
                res = simulate(ctl, truth, t_final=t_final, reference=man, shaper=shaper,
                               torque_limit=design.torque_limit, delay=spec.delay)
                m = metrics(res, man)
                results[spec.name] = res
                slug = "".join(ch if ch.isalnum() else "_" for ch in spec.name.lower())
                files[f"response_{slug}.png"] = _png(plotting.plot_response(res, title=spec.name))
                header = ["t"] + list(res.output_names) + [f"tau{i + 1}" for i in range(n)] + \
                         [f"r{i + 1}" for i in range(n)]
                u = np.vstack([res.u, res.u[-1:]])
                files[f"timeseries_{slug}.csv"] = _csv_bytes(
                    header, np.column_stack([res.t, res.y, u, res.reference]).tolist())
                rows.append([spec.name, spec.type + (f" + {shaper.kind}" if shaper else "")] + _metric_cells(m))
                if res.diverged:
                    diverged.append(f"{spec.name} (stopped at t = {res.diverged_at:g} s: {res.divergence})")
                ctrl_summary.append(dict(name=spec.name, type=spec.type, dt=spec.dt,
                                         shaper=None if shaper is None else dict(
                                             kind=shaper.kind, times=list(shaper.times),
                                             amplitudes=list(shaper.amplitudes)),
                                         metrics=m.as_dict(), slug=slug))
            md += ["## Controllers compared", "",
                   f"Manoeuvre {[float(v) for v in man.start]} -> {[float(v) for v in man.goal]} rad in {man.duration:g} s (quintic), "
                   f"simulated for {design.t_final:g} s (plus the shaper's delay) on the {design.truth} truth plant"
                   + (f", torque limit {list(design.torque_limit)} N m" if design.torque_limit else "") + ".", "",
                   _table(["controller", "type"] + _METRIC_HEADER, rows), "", _METRIC_NOTE, ""]
            if diverged:  # a diverged controller is a finding: said first, right under the title
                md[1:1] = ["", f"**Diverged:** {'; '.join(diverged)}. Their metrics read \"diverged\" "
                           "(`null` with `\"status\": \"diverged\"` in summary.json)."]
            files["comparison.png"] = _png(plotting.plot_comparison(results, output=f"tip_deflection{n}"))
            md += ["![comparison](comparison.png)", ""]
            for c in ctrl_summary:
                md += [f"![{c['name']}](response_{c['slug']}.png)", ""]
            summary["controllers"] = ctrl_summary
            summary["diverged_controllers"] = [c["name"] for c in ctrl_summary if c["metrics"]["status"] == "diverged"]

            if design.robustness is not None:
                rb = design.robustness
                say("robustness ...")
                plants = TruthPlants(arm, design.configuration, n_modes=design.truth_modes, lumping=design.lumping)
                s0 = arm.links[rb.joint].joint_stiffness
                rob_rows, rob_summary = [], []
                if rb.interval:
                    for name, ctl in controllers.items():
                        si = stability_interval(ctl, arm, joint=rb.joint, n_modes_truth=design.truth_modes,
                                                search_range=(1e-3, 1e3), plants=plants, delay=delay_of[name])
                        lo = f"{si.lower:.7g}" if si.lower is not None else f"none above {si.search_range[0]:g}"
                        hi = f"{si.upper:.7g}" if si.upper is not None else f"none below {si.search_range[1]:g}"
                        rob_rows.append([name, str(si.delay), lo, f"{s0:g}", hi])
                        rob_summary.append(dict(controller=name, **_jsonable(si.as_dict())))
                    md += ["## Robustness against the joint stiffness", "",
                           f"Joint {rb.joint + 1}, nominal {s0:g} N m/rad; each controller designed once at the "
                           f"nominal and closed through its sensors on truth plants ({list(design.truth_modes)} modes "
                           "per link, new roots and modes at every stiffness). Stable interval (ends to 1e-6 "
                           "relative; 'none' = no end inside the searched 1e-3..1e3 x nominal):", "",
                           _table(["controller", "delay [samples]", "lower [N m/rad]", "nominal", "upper [N m/rad]"],
                                  rob_rows), "",
                           "Convention: y[k] sampled and u[k] applied under a zero-order hold, with d samples of "
                           "computation delay between them per controller (the delay column; 0 is the idealisation "
                           "of an instantaneous controller, 1 what a real-time loop usually has).", ""]
                    same = [f"{', '.join(v)} {'shares' if len(v) == 1 else 'share'} the feedback loop of {k}"
                            for k, v in shared.items() if v]
                    if same:
                        md += ["; ".join(same) + " (an input shaper filters the reference and leaves the loop "
                               "unchanged), so each loop is analysed once.", ""]
                    if any(spec.type == "mpc" for spec in design.controllers):
                        md += ["An MPC enters as its control law while no limit is active (\"unconstrained\": "
                               "Kalman filter and first-move gain, `LinearMPC.unconstrained_controller`), i.e. its "
                               "small-signal robustness; with a limit active the loop is nonlinear and only the "
                               "simulations above speak for it.", ""]
                summary["robustness"] = dict(joint=rb.joint + 1, nominal=s0, intervals=rob_summary,
                                             studies=_robustness_studies(design, controllers, out, files, md, say,
                                                                         delay_of))

    summary["run_seconds"] = time.perf_counter() - t_start
    md += ["", f"_Generated by flexctrl in {summary['run_seconds']:.1f} s._", ""]
    out.mkdir(parents=True, exist_ok=True)
    files["design.resolved.json"] = json.dumps(_jsonable(design.data), indent=2).encode()
    files["summary.json"] = json.dumps(_jsonable(summary), indent=2).encode()
    for name, data in files.items():
        atomic_write(out / name, data)
    atomic_write(out / "report.md", "\n".join(md))
    return summary
