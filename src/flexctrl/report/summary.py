"""A :class:`~.compute.Report` as the plain dictionary written to ``summary.json``.

Every number the report shows, in SI units (frequencies in Hz where the key says ``_hz``); joints
and links are 1-based (``joint``, ``link``); NaN is ``null`` and infinities ``"inf"``/``"-inf"``.
One function per part, joined by :func:`summary`.
"""

from __future__ import annotations

import math
from dataclasses import asdict

from .encode import jsonable, slug
from .loops import UnstableNominal

__all__ = ["summary"]


def _seed(r) -> list:
    return [dict(figure=d.number, link=d.link, mode=d.mode, varied=d.varied, values=list(d.values),
                 admissible=list(d.admissible), alpha_at_K1=d.alpha[:, 0].tolist(), alpha_at_K1e4=d.alpha[:, -1].tolist())
            for d in r.seed_figures]


def _models(r) -> dict:
    import numpy as np

    return dict(design_frequencies_hz=(r.design_model.natural_frequencies / (2 * np.pi)).tolist(),
                truth_frequencies_hz=(r.truth_linear.natural_frequencies / (2 * np.pi)).tolist(),
                holding_torque=np.asarray(r.design_model.u0).tolist())


def _shaper(s) -> dict | None:
    if s is None:
        return None
    return dict(kind=s.kind, selection=s.selection, targets=list(s.targets), duration=s.duration,
                n_impulses=s.n_impulses, times=list(s.times), amplitudes=list(s.amplitudes),
                modes=[dict(number=n, frequency_hz=w / (2 * math.pi), zeta=z, damped_hz=f, share=sh, light=lt,
                            targeted=t)
                       for n, w, z, f, sh, lt, t in zip(*(getattr(s.modes, k) for k in (
                           "number", "omega", "zeta", "damped_hz", "share", "light", "targeted")))],
                residual_vibration=dict(unshaped_peak=s.unshaped_peak, unshaped_rms=s.unshaped_rms,
                                        shaped_peak=s.shaped_peak, shaped_rms=s.shaped_rms),
                flags=list(s.flags))


def _controllers(r) -> list:
    return [dict(name=x.spec.name, type=x.spec.type, dt=x.spec.dt, delay=x.spec.delay, loop=x.loop,
                 shaper=_shaper(x.shaper), metrics=x.metrics.as_dict(), slug=x.slug) for x in r.runs]


def _margins(lp) -> dict:
    a = lp.analysis
    base = dict(controller=lp.label, entries=list(lp.entries), dt=a.dt, delay=a.delay, stable=a.stable,
                status="ok" if a.stable else "unstable", least_damping=a.least_damping,
                spectral_abscissa=a.spectral_abscissa)
    if not a.stable:
        return base
    joints = [dict(joint=i + 1, gain_margin_lower_db=a.gain_margin_lower_db[i],
                   phase_crossover_lower_hz=a.phase_crossover_lower_hz[i],
                   gain_margin_upper_db=a.gain_margin_upper_db[i], phase_crossover_upper_hz=a.phase_crossover_upper_hz[i],
                   phase_margin_deg=a.phase_margin_deg[i], gain_crossover_hz=a.gain_crossover_hz[i],
                   disk_margin=a.loop_disk_margin[i], disk_gain_margin_db=a.loop_disk_gain_margin_db[i],
                   disk_phase_margin_deg=a.loop_disk_phase_margin_deg[i]) for i in range(a.n_inputs)]
    return dict(base, joints=joints, disk_margin=dict(alpha=a.disk_margin, gain_db=a.disk_gain_margin_db,
                                                      phase_deg=a.disk_phase_margin_deg, frequency_hz=a.disk_margin_hz),
                sensitivity_peak=a.sensitivity_peak, sensitivity_peak_hz=a.sensitivity_peak_hz,
                complementary_sensitivity_peak=a.complementary_sensitivity_peak,
                complementary_sensitivity_peak_hz=a.complementary_sensitivity_peak_hz)


def _interval(label, si) -> dict:
    if isinstance(si, UnstableNominal):
        return dict(controller=label, status="unstable", lower=None, upper=None, spectral_radius=si.spectral_radius,
                    delay=si.delay, n_modes=list(si.n_modes))
    d = dict(si.as_dict(), status="ok")
    d["joint"] = int(d["joint"]) + 1  # people read joints 1-based
    return dict(controller=label, **d)


def _robustness(r) -> dict:
    rb = r.robustness
    studies = []
    for label, res in rb.studies.items():
        studies.append(dict(controller=label, kind=rb.spec.kind, n_samples=res.n_samples, n_computed=res.n_computed,
                            n_resumed=res.n_resumed, delay=next(lp.delay for lp in r.loops if lp.label == label),
                            summary=res.summary()))
    loci = [dict(controller=label, stiffness_range=[loc.stiffness[0], loc.stiffness[-1]], n_points=loc.stiffness.size,
                 boundaries=list(loc.boundaries), fraction_stable=float(loc.stable.mean()), delay=loc.delay)
            for label, loc in rb.loci.items()]
    return dict(joint=rb.spec.joint + 1, nominal=rb.nominal, truth_modes=list(rb.modes),
                intervals=[_interval(k, v) for k, v in rb.intervals.items()],
                doubled_modes=list(rb.doubled) if rb.intervals else None,
                intervals_doubled_modes=[_interval(k, v) for k, v in rb.intervals_doubled.items()],
                root_loci=loci, studies=studies,
                excluded=[dict(controller=n, reason=why) for n, why in rb.excluded])


def _figures(f) -> dict:
    return dict(parameters=f.parameters, worst_case=f.worst_case,
                worst_stiffness=[dict(joint=j + 1, stiffness=v) for j, v in f.worst_stiffness.items()],
                nominal_value=f.nominal_value, min_disk_margin=f.min_disk_margin, settling_time=f.settling_time,
                feasible=f.feasible)


def _cert_interval(iv) -> dict:
    if iv is None:
        return dict(status="unstable", lower=None, upper=None)
    d = dict(iv.as_dict(), status="ok")
    d["joint"] = int(d["joint"]) + 1
    return d


def _robust(r) -> dict:
    rep = r.robust
    t, rs = rep.tuning, rep.spec
    return dict(controller=rep.tuned_spec.name, entry=rep.entry.name, type=rep.entry.type, structure=rep.structure,
                objective=t.objective, joints=[j + 1 for j in rs.joints], range_factors=list(rs.range),
                constraints=dict(min_disk_margin=rs.min_disk_margin, max_settling_time=rs.max_settling_time),
                n_starts=rs.n_starts, max_evaluations=rs.max_evaluations, n_grid=rs.n_grid, seed=rs.seed,
                n_evaluations=t.n_evaluations, seconds=rep.seconds, initial=rep.initial,
                bounds={k: list(v) for k, v in rep.bounds.items()}, parameters=t.parameters,
                tuned=_figures(t.tuned), nominal=_figures(t.nominal), certified=t.certified,
                certificate=[dict(joint=c.joint + 1, requested=list(c.requested), contains=c.contains,
                                  interval=_cert_interval(c.interval), nominal_interval=_cert_interval(iv0))
                             for c, iv0 in zip(t.certificate, t.nominal_intervals)],
                history=[dict(start=h.start + 1, iteration=h.iteration, objective=h.objective, worst_case=h.worst_case,
                              feasible=h.feasible) for h in t.history],
                summary=t.summary())


def _worst_case(w) -> dict | None:
    if w is None:
        return None
    return dict(parameters=w.parameters, least_damping=w.least_damping, stable=w.stable,
                spectral_radius=w.spectral_radius, scale=w.scale, lower=list(w.lower), upper=list(w.upper),
                on_boundary=list(w.on_boundary), monte_carlo_least_damping=w.monte_carlo_least_damping,
                n_samples=w.n_samples, n_starts=w.n_starts, n_evaluations=w.n_evaluations, n_failed=w.n_failed)


def _margin(m) -> dict | None:
    if m is None:
        return None
    return dict(margin=m.margin, margin_upper=m.margin_upper, parameters=m.parameters,
                covers_stated_ranges=m.covers_stated_ranges, statement=m.statement, k_max=m.k_max, rtol=m.rtol,
                worst_case=_worst_case(m.worst_case), n_evaluations=m.n_evaluations)


def _uncertainty(r) -> dict:
    u = r.uncertainty
    s = u.spec
    return dict(parameters=[dict(name=n, unit=u.units[n], nominal=u.nominal[n], low=s.ranges[n][0],
                                 high=s.ranges[n][1], distribution=s.distributions.get(n, {"kind": "uniform"}))
                            for n in u.names],
                samples=s.samples, seed=s.seed,
                loops=[dict(controller=lu.label, status=lu.status, results_file=f"uncertainty_{slug(lu.label)}.jsonl",
                            n_computed=lu.monte_carlo.n_computed, n_resumed=lu.monte_carlo.n_resumed,
                            monte_carlo=lu.monte_carlo.summary(), worst_case=_worst_case(lu.worst_case),
                            margin=_margin(lu.margin)) for lu in u.loops],
                excluded=[dict(controller=n, reason=why) for n, why in u.excluded])


def summary(r) -> dict:
    """The JSON-ready summary of a report (module docstring)."""
    s: dict = {"name": r.design.name, "source": r.design.source, "source_label": r.source_label}
    if r.seed_figures:
        s["seed_figures"] = _seed(r)
    if r.links:
        s["links"] = list(r.links)
    if r.design_model is not None:
        s["models"] = _models(r)
    if r.runs:
        s["controllers"] = _controllers(r)
        s["diverged_controllers"] = [x.spec.name for x in r.runs if x.metrics.diverged]
        s["margins"] = [_margins(lp) for lp in r.loops]
    if r.findings is not None:
        s["findings"] = dict(best=[asdict(b) for b in r.findings.best], warnings=list(r.findings.warnings),
                             convergence=list(r.findings.convergence), studies=list(r.findings.studies))
    if r.robustness is not None:
        s["robustness"] = _robustness(r)
    if r.robust is not None:
        s["robust"] = _robust(r)
    if r.uncertainty is not None:
        s["uncertainty"] = _uncertainty(r)
    s["run_seconds"] = r.run_seconds
    return jsonable(s)
