"""The report's closed-loop runs: every ``[[controllers]]`` entry on the truth plant, shapers designed.

Each entry is designed on the design model (:func:`~flexctrl.design.builders.build_controller`)
and simulated on the truth plant along the manoeuvre; its metrics are
:func:`flexctrl.performance.metrics`. A shaped entry first needs its unshaped loop's run (reused when
an unshaped entry with the same feedback law comes earlier, simulated otherwise): the shaper's
targets are chosen from that run's residual vibration (:mod:`flexctrl.report.shapers`) unless the
entry lists them (``shaper_modes``). Feedback laws are keyed so that entries differing only in
their shaper share one loop, analysed once.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..controllers.shaping import input_shaper
from ..design.builders import build_controller, explicit_shaper_modes
from ..errors import ParameterError
from ..performance import Metrics, metrics
from ..robustness.closed_loop import closed_loop_modes
from ..simulation import SimulationResult, simulate
from . import shapers as sh
from .encode import jsonable, slug

__all__ = ["ControllerRun", "run_controllers", "LINEAR_TYPES", "LOOP_TYPES"]

#: controller types whose feedback is a linear law (shapers are designed from its closed-loop modes)
LINEAR_TYPES = ("pd", "lqg", "lqi")
#: types the report analyses as a linear loop (the MPC through its unconstrained law)
LOOP_TYPES = LINEAR_TYPES + ("mpc",)


@dataclass(frozen=True, kw_only=True, eq=False)
class ControllerRun:
    """One entry's run.

    Attributes
    ----------
    spec : ControllerSpec
    controller : object
        The designed controller.
    result : SimulationResult
        The run on the truth plant (shaped reference, if any).
    metrics : Metrics
    loop : str or None
        Label of the feedback loop it uses (None: no linear loop, e.g. an NMPC).
    loop_key : str or None
        The feedback law's identity (type, dt, delay, law options).
    shaper : ShaperReport or None
    slug : str
        File-name stem.
    """

    spec: object
    controller: object
    result: SimulationResult
    metrics: Metrics
    loop: str | None
    loop_key: str | None
    shaper: sh.ShaperReport | None
    slug: str


def loop_key(spec) -> str | None:
    """The identity of an entry's feedback law (a shaper filters the reference and is not part of it)."""
    if spec.type not in LOOP_TYPES:
        return None
    law = {k: v for k, v in spec.options.items() if not k.startswith("shaper")}
    return json.dumps([spec.type, spec.dt, spec.delay, jsonable(law)], sort_keys=True)


def _simulate(design, truth, ctl, spec, shaper=None):
    t_final = design.t_final + (shaper.duration if shaper else 0.0)
    res = simulate(ctl, truth, t_final=t_final, reference=design.maneuver, shaper=shaper,
                   torque_limit=design.torque_limit, delay=spec.delay)
    return res, metrics(res, design.maneuver)


def _worst(values) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return max(finite) if finite else float("nan")


def _shaper(spec, ctl, design_model, unshaped: tuple[SimulationResult, Metrics]):
    """The shaper of a shaped entry and the table of the modes it chose from."""
    o = spec.options
    wn, zeta = closed_loop_modes(ctl, design_model, delay=spec.delay)
    damped_hz = wn * np.sqrt(np.clip(1.0 - zeta ** 2, 0.0, None)) / (2 * np.pi)
    res0, m0 = unshaped
    t, r = sh.residual_signal(res0, m0.t_ref_end)
    shares, _ = sh.mode_energy_shares(t, r, damped_hz) if wn.size else (np.zeros(0), 0.0)
    light = zeta < o["shaper_max_damping"]
    choice = o.get("shaper_modes", "residual")
    if choice == "residual":
        if not np.any(light):
            raise ParameterError(f"controllers: {spec.name}: no closed-loop mode is lighter than "
                                 f"shaper_max_damping={o['shaper_max_damping']}")
        idx = sh.select_residual_modes(shares, light)
    else:
        idx = explicit_shaper_modes(choice, wn, zeta, where=f"controllers: {spec.name}: shaper_modes")
    shaper = input_shaper(o["shaper"], omega=list(wn[idx]), zeta=list(zeta[idx]))
    targeted = np.zeros(wn.size, bool)
    targeted[idx] = True
    modes = sh.ShaperModes(number=tuple(range(1, wn.size + 1)), omega=tuple(map(float, wn)),
                           zeta=tuple(map(float, zeta)), damped_hz=tuple(map(float, damped_hz)),
                           share=tuple(map(float, shares)), light=tuple(map(bool, light)),
                           targeted=tuple(map(bool, targeted)))
    return shaper, modes, "residual" if choice == "residual" else "explicit"


def run_controllers(design, design_model, truth, *, say=lambda *a: None) -> tuple:
    """Design and run every entry in file order; returns a tuple of :class:`ControllerRun`.

    Raises
    ------
    ParameterError
        A shaper on a controller without a linear loop, or shaper modes that do not exist.
    """
    n = design.arm.n_links
    runs, unshaped_of, label_of = [], {}, {}
    for spec in design.controllers:
        say(f"controller {spec.name} ...")
        ctl = build_controller(spec, design_model, n, design.torque_limit)
        key = loop_key(spec)
        if key is not None and key not in label_of:
            label_of[key] = f"{spec.name} (unconstrained)" if spec.type == "mpc" else spec.name
        shaped = spec.options.get("shaper", "none") != "none"
        report = None
        if shaped and spec.type not in LINEAR_TYPES:
            raise ParameterError(f"controllers: {spec.name}: shapers are designed from a linear controller's "
                                 "closed-loop modes; remove 'shaper' from this entry")
        if shaped:
            if key not in unshaped_of:
                say(f"  {spec.name}: unshaped run (to find the modes that carry its residual vibration) ...")
                unshaped_of[key] = _simulate(design, truth, ctl, spec)
            shaper, modes, selection = _shaper(spec, ctl, design_model, unshaped_of[key])
            res, m = _simulate(design, truth, ctl, spec, shaper)
            m0 = unshaped_of[key][1]
            up, ur = _worst(m0.residual_vibration_peak), _worst(m0.residual_vibration_rms)
            sp, sr = _worst(m.residual_vibration_peak), _worst(m.residual_vibration_rms)
            report = sh.ShaperReport(kind=shaper.kind, selection=selection,
                                     max_damping=float(spec.options["shaper_max_damping"]), modes=modes,
                                     duration=float(shaper.duration), n_impulses=int(len(shaper.times)),
                                     times=tuple(map(float, shaper.times)),
                                     amplitudes=tuple(map(float, shaper.amplitudes)),
                                     unshaped_peak=up, unshaped_rms=ur, shaped_peak=sp, shaped_rms=sr,
                                     flags=sh.shaper_flags(modes, unshaped_peak=up, shaped_peak=sp))
        else:
            res, m = _simulate(design, truth, ctl, spec)
            if key is not None:
                unshaped_of.setdefault(key, (res, m))
        runs.append(ControllerRun(spec=spec, controller=ctl, result=res, metrics=m,
                                  loop=label_of.get(key), loop_key=key, shaper=report, slug=slug(spec.name)))
    return tuple(runs)
