"""A :class:`~.compute.Report` as the plain dictionary written to ``summary.json``.

Every number the report shows, in SI units (frequencies in Hz where the key says ``_hz``); joints
and links are 1-based (``joint``, ``link``); NaN is ``null`` and infinities ``"inf"``/``"-inf"``.
One function per part, joined by :func:`summary`.
"""

from __future__ import annotations

import math
from dataclasses import asdict

from .encode import jsonable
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
                             convergence=list(r.findings.convergence))
    if r.robustness is not None:
        s["robustness"] = _robustness(r)
    s["run_seconds"] = r.run_seconds
    return jsonable(s)
