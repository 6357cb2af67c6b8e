"""Benchmark: robust tuning of the bundled two-link design's LQI (robustness/tuning.py).

The design: ``designs/two_link.toml`` (loaded with :func:`flexctrl.design.load_design`, the LQI built
with :func:`flexctrl.report.build_controller`; truth plants with the design's truth mode count,
3 per link). The nominal LQI is unstable below ~118.7 N m/rad on joint 1; the design's sweep range
is 0.25..4 x nominal (50..800 N m/rad).

1. The nominal LQI: its stability interval on joint 1 and its worst-case least damping over the range.
2. :func:`robust_tune` of the same structure (Q weights on the four outputs, two integral weights; R,
   sensors and Kalman noise fixed) over joint 1's 50..800 N m/rad, with a minimum disk margin of
   0.4 and a settling time of at most 4 s on the design's manoeuvre (nominal LQI: 0.50 and 3.55 s),
   4 starts on a 2-process pool (the machine's 2 cores), wall-clock time.
3. The tuned controller's stability interval on joint 1, on the same truth plants.

Targets: tuned interval contains [50, 800] N m/rad; worst-case damping of the tuned loop over the
range above the nominal LQI's damping at its own nominal stiffness; tuning under 300 s on 2 cores.
Prints a table, then one line of JSON.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from flexctrl.design.loader import load_design
from flexctrl.models.linearize import coupled_model
from flexctrl.report import build_controller
from flexctrl.robustness.interval import stability_interval
from flexctrl.robustness.structures import LQRStructure
from flexctrl.robustness.sweeps import process_pool
from flexctrl.robustness.truth import TruthPlants
from flexctrl.robustness.tuning import TuningConstraints, robust_tune

DESIGN = Path(__file__).resolve().parents[1] / "src" / "flexctrl" / "designs" / "two_link.toml"


def main():
    d = load_design(DESIGN)
    spec = next(c for c in d.controllers if c.name == "LQI")
    o = spec.options
    model = coupled_model(d.arm, d.configuration, n_modes=d.design_modes, lumping=d.lumping)
    nominal = build_controller(spec, model, d.arm.n_links)
    plants = TruthPlants(d.arm, d.configuration, n_modes=d.truth_modes, lumping=d.lumping)
    s0 = d.arm.links[0].joint_stiffness
    lo, hi = (f * s0 for f in d.robustness.range)
    iv0 = stability_interval(nominal, d.arm, joint=0, n_modes_truth=d.truth_modes, plants=plants)
    structure = LQRStructure(arm=d.arm, configuration=d.configuration, n_modes=d.design_modes, lumping=d.lumping,
                             dt=spec.dt, sensors=o["sensors"], Q=o["Q"], R=o["R"], integral=True,
                             integral_weight=o["integral_weight"], process_noise=o["process_noise"],
                             measurement_noise=o["measurement_noise"])
    cons = TuningConstraints(min_disk_margin=0.4, max_settling_time=4.0, maneuver=d.maneuver, t_final=d.t_final,
                             torque_limit=d.torque_limit)
    pool = process_pool(2)
    try:
        t = time.perf_counter()
        res = robust_tune(structure, d.arm, joints=0, stiffness_range=(lo, hi), n_modes_truth=d.truth_modes,
                          constraints=cons, seed=0, executor=pool, n_starts=4, max_evaluations=200,
                          lumping=d.lumping)
        elapsed = time.perf_counter() - t
    finally:
        pool.shutdown()
    iv1 = stability_interval(res.controller, d.arm, joint=0, n_modes_truth=d.truth_modes, plants=plants)
    certified = (iv1.lower is None or iv1.lower < lo) and (iv1.upper is None or iv1.upper > hi)
    damping_target = res.nominal.nominal_value
    rows = [("stability interval joint 1 [N m/rad]", _iv(iv0), _iv(iv1)),
            ("worst-case least damping over range", f"{res.nominal.worst_case:.5f}", f"{res.tuned.worst_case:.5f}"),
            ("  at sigma1 [N m/rad]", f"{res.nominal.worst_stiffness[0]:.4g}", f"{res.tuned.worst_stiffness[0]:.4g}"),
            ("least damping at nominal", f"{res.nominal.nominal_value:.5f}", f"{res.tuned.nominal_value:.5f}"),
            ("min disk margin at nominal", f"{res.nominal.min_disk_margin:.3f}", f"{res.tuned.min_disk_margin:.3f}"),
            ("settling time [s]", f"{res.nominal.settling_time:.3f}", f"{res.tuned.settling_time:.3f}")]
    print(f"{'':40s} {'nominal LQI':>24s} {'tuned LQI':>24s}")
    for r in rows:
        print(f"{r[0]:40s} {r[1]:>24s} {r[2]:>24s}")
    print(f"tuning: {elapsed:.1f} s wall clock, 2 worker processes, {res.n_evaluations} candidates")
    print(res.summary())
    targets = {"certified_0.25_4x": bool(certified),
               "worst_damping_above_nominal_lqi_at_nominal": bool(res.tuned.worst_case > damping_target),
               "tuning_under_300_s": bool(elapsed < 300.0)}
    print(json.dumps({"benchmark": "robust_tune_two_link_lqi", "tuning_s": round(elapsed, 2), "workers": 2,
                      "candidates": res.n_evaluations, "range": [lo, hi],
                      "interval_before": [iv0.lower, iv0.upper], "interval_after": [iv1.lower, iv1.upper],
                      "worst_damping_before": res.nominal.worst_case, "worst_damping_after": res.tuned.worst_case,
                      "worst_sigma_after": res.tuned.worst_stiffness[0],
                      "nominal_lqi_damping_at_nominal": damping_target,
                      "disk_margin_after": res.tuned.min_disk_margin, "settling_time_after": res.tuned.settling_time,
                      "parameters": res.parameters, "targets": targets, "all_met": all(targets.values())}))


def _iv(iv):
    def end(v):
        return "-" if v is None else f"{v:.2f}"

    return f"[{end(iv.lower)}, {end(iv.upper)}]"


if __name__ == "__main__":
    main()
