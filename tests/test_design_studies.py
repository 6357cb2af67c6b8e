"""Design files' [robust] and [uncertainty] sections (issue 14): validation at key paths, the run, the findings."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexctrl.cli import main
from flexctrl.design.loader import DesignError, load_design

DESIGNS = Path(__file__).resolve().parents[1] / "src" / "flexctrl" / "designs"
TWO_LINK = (DESIGNS / "two_link.toml").read_text()
ROBUST = DESIGNS / "robust_two_link.toml"


def _problems(extra: str, base: str = TWO_LINK) -> dict:
    """{key path: message} of a two-link design with ``extra`` sections appended."""
    with pytest.raises(DesignError) as exc:
        load_design(None, text=base + "\n" + extra)
    return {p.path: p.message for p in exc.value.problems}


@pytest.mark.parametrize("section,key,needle", [
    ('[robust]\ncontroller = "LQX"', "robust.controller", "did you mean 'LQI'"),
    ('[robust]\ncontroller = "MPC"', "robust.controller", "type 'mpc'"),
    ('[robust]\ncontroller = "LQI"\nrange = [2.0, 4.0]', "robust.range", "contain the nominal"),
    ('[robust]\ncontroller = "LQI"\nrange = [0.5]', "robust.range", "0 < low < 1 < high"),
    ('[robust]\ncontroller = "LQI"\njoints = [1, 3]', "robust.joints[1]", "1..2"),
    ('[robust]\ncontroller = "LQI"\nmin_disk_margin = 2.5', "robust.min_disk_margin", "< 2"),
    ('[robust]\ncontroller = "LQI"\nobjective = "dampin"', "robust.objective", "did you mean 'damping'"),
    ('[robust]\ncontroller = "LQI"\nspan = 1.0', "robust.span", "> 1"),
    ('[robust]\ncontroller = "LQI"\nn_grid = 2', "robust.n_grid", ">= 3"),
    ('[uncertainty]\nparameters = { joint_stiffness1 = [300.0, 400.0] }', "uncertainty.parameters.joint_stiffness1",
     "excludes the nominal 200"),
    ('[uncertainty]\nparameters = { bogus = [1.0, 2.0] }', "uncertainty.parameters.bogus", "joint_stiffness<j>"),
    ('[uncertainty]\nparameters = { joint_stiffness3 = [1.0, 400.0] }', "uncertainty.parameters.joint_stiffness3",
     "links 1..2"),
    ('[uncertainty]\nparameters = { payload_mass = [0.5, 0.1] }', "uncertainty.parameters.payload_mass",
     "low < high"),
    ('[uncertainty]\nparameters = { damping_ratio1 = [0.0, 1.5] }', "uncertainty.parameters.damping_ratio1",
     "[0, 1)"),
    ('[uncertainty]\nparameters = { hub_inertia1 = [0.0, 0.1] }', "uncertainty.parameters.hub_inertia1", "low > 0"),
    ('[uncertainty]\nparameters = { payload_mass = [0.1, 0.3] }\ndistributions = { payload_mass = { kind = '
     '"lognormal" } }', "uncertainty.distributions.payload_mass.log_std", "missing"),
    ('[uncertainty]\nparameters = { payload_mass = [0.1, 0.3] }\ndistributions = { payload_mass = { kind = '
     '"normal" } }', "uncertainty.distributions.payload_mass.kind", "lognormal"),
    ('[uncertainty]\nparameters = { payload_mass = [0.1, 0.3] }\ndistributions = { hub_inertia1 = { kind = '
     '"uniform" } }', "uncertainty.distributions.hub_inertia1", "no range"),
    ('[uncertainty]\nparameters = { payload_mass = [0.1, 0.3] }\nk_max = 0.0', "uncertainty.k_max", "> 0"),
    ('[uncertainty]\nparameters = []', "uncertainty.parameters", "table"),
])
def test_bad_values_are_refused_at_their_key_path(section, key, needle):
    problems = _problems(section)
    assert key in problems, problems
    assert needle in problems[key], problems[key]


def test_every_problem_of_both_sections_is_reported_at_once_and_a_signed_offset_is_accepted():
    problems = _problems('[robust]\ncontroller = "LQX"\nrange = [2.0, 4.0]\n[uncertainty]\nparameters = '
                         '{ joint_stiffness1 = [300.0, 400.0], payload_offset = [-0.05, 0.05] }')
    assert {"robust.controller", "robust.range", "uncertainty.parameters.joint_stiffness1"} <= set(problems)
    assert not any("payload_offset" in k for k in problems)  # an inboard centre of mass is admissible
    d = load_design(None, text=TWO_LINK + '\n[uncertainty]\nparameters = { payload_offset = [-0.05, 0.05] }')
    assert d.uncertainty.ranges == {"payload_offset": (-0.05, 0.05)}


def test_a_delayed_controller_cannot_be_tuned():
    base = TWO_LINK.replace('name = "LQI"\ntype = "lqi"\ndt = 0.002\n', 'name = "LQI"\ntype = "lqi"\ndt = 0.002\n'
                                                                         'delay = 1\n')
    assert "delay = 1" in base
    problems = _problems('[robust]\ncontroller = "LQI"', base=base)
    assert "undelayed" in problems["robust.controller"]


def test_bundled_design_loads_with_the_benchmarks_constraints_and_is_listed(capsys):
    d = load_design(ROBUST)
    r, u = d.robust, d.uncertainty
    assert (r.controller, r.joints, r.range, r.min_disk_margin, r.max_settling_time) == ("LQI", (0,), (0.25, 4.0),
                                                                                         0.4, 4.0)
    assert set(u.ranges) == {"joint_stiffness1", "joint_stiffness2", "payload_mass"}
    assert main(["designs"]) == 0
    assert "robust_two_link" in capsys.readouterr().out


@pytest.mark.parametrize("sets,key", [
    (["robust.max_evaluations=100000000"], "robust.max_evaluations"),
    (["uncertainty.samples=100000000"], "uncertainty.samples"),
    (["robust.workers=100000"], "robust.workers"),
    (["uncertainty.parameters={ joint_stiffness1 = [1e-300, 1e300] }"], "uncertainty.parameters.joint_stiffness1"),
])
def test_check_refuses_work_past_the_limits_with_the_key(sets, key, capsys, tmp_path):
    argv = [a for s in sets for a in ("--set", s)]
    assert main(["check", "robust_two_link", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    assert main(["check", "robust_two_link"]) == 0
    out = capsys.readouterr().out
    assert "robust:" in out and "eigen-analyses" in out and "uncertainty:" in out


def test_tuned_options_describe_the_tuned_controller():
    """The "<controller> (robust)" entry's options rebuild the structure's controller (same closed loop)."""
    import dataclasses

    from flexctrl.design.builders import build_controller, robust_structure, tuned_options
    from flexctrl.models.linearize import coupled_model
    from flexctrl.robustness.closed_loop import closed_loop

    d = load_design(ROBUST)
    dm = coupled_model(d.arm, d.configuration, n_modes=d.design_modes, lumping=d.lumping)
    lqg = dataclasses.replace(next(c for c in d.controllers if c.name == "LQI"), name="LQG", type="lqg")
    for name in ("LQI", "PD", "LQG"):
        entry = lqg if name == "LQG" else next(c for c in d.controllers if c.name == name)
        st = robust_structure(dataclasses.replace(d.robust, controller=name), entry, d)
        params = st.initial * np.linspace(0.5, 2.0, st.initial.size)  # distinct values per parameter
        spec = dataclasses.replace(entry, options=tuned_options(entry, dict(zip(st.names, params))))
        a = np.sort_complex(closed_loop(st.build(params), dm).poles())
        b = np.sort_complex(closed_loop(build_controller(spec, dm, 2), dm).poles())
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_findings_warn_on_a_margin_below_one_and_state_the_certificate():
    from flexctrl.report import findings as fd

    f = fd.findings([], [], margins=[fd.MarginFigures(name="A", margin=0.42, margin_upper=0.43, covers=False),
                                     fd.MarginFigures(name="B", margin=2.5, margin_upper=2.6, covers=True),
                                     fd.MarginFigures(name="C", margin=None, status="no margin: unstable")],
                    robust=fd.RobustFigures(name="L (robust)", nominal_name="L", objective="damping", joints=(1,),
                                            requested=((50.0, 800.0),), tuned=((4.4, None),),
                                            nominal=((118.7, None),), search_ranges=((0.2, 2e5),), certified=True,
                                            feasible=True, worst_case=0.01, nominal_worst_case=-0.07))
    warn = " ".join(f.warnings)
    assert "A: robust stability margin k* = 0.42 < 1" in warn and "not robustly stable" in warn
    assert "B:" not in warn and "C: no robust stability margin" in warn
    notes = " ".join(f.studies)
    assert "B: robust stability margin k* = 2.5 >= 1" in notes
    assert "**certified** stable over the requested [50, 800]" in notes
    assert "[118.7, above 2e+05] N m/rad and does not cover it" in notes


def test_the_identity_of_a_results_folder_ignores_where_the_studies_run():
    from flexctrl.output import design_identity

    a = load_design(ROBUST)
    b = load_design(ROBUST, overrides=["robust.executor='serial'", "uncertainty.workers=1"])
    c = load_design(ROBUST, overrides=["uncertainty.samples=7"])
    assert design_identity(a) == design_identity(b) != design_identity(c)


SHORT = ["models.truth='linear'", "robust.n_starts=1", "robust.max_evaluations=16", "robust.executor='serial'",
         "uncertainty.samples=6", "uncertainty.search_samples=6", "uncertainty.starts=1",
         "uncertainty.max_evaluations=15", "uncertainty.margin_rtol=1e-3", "uncertainty.executor='serial'",
         "robustness.samples=3"]


@pytest.mark.slow
def test_shortened_run_agrees_with_the_python_api(tmp_path, capsys):
    """The run's tuned controller, certificate, worst case and margin equal direct API calls on the same inputs."""
    from flexctrl.robustness.structures import LQRStructure
    from flexctrl.robustness.tuning import TuningConstraints, robust_tune
    from flexctrl.robustness.uncertain_analysis import robust_stability_margin, worst_case
    from flexctrl.robustness.uncertainty import Uncertainty

    out = tmp_path / "out"
    argv = ["run", "robust_two_link", "--out", str(out), "--quiet"] + [a for s in SHORT for a in ("--set", s)]
    assert main(argv) == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    md = (out / "report.md").read_text()
    name = "LQI (robust)"
    assert name in [c["name"] for c in s["controllers"]] and name in [m["controller"] for m in s["margins"]]
    assert name in [iv["controller"] for iv in s["robustness"]["intervals"]]
    assert f"| {name} | lqi |" in md and "## Robust design" in md and "## Uncertainty" in md

    # the same tuning, written out by hand from the design file's values
    d = load_design(ROBUST, overrides=SHORT)
    o = next(c for c in d.controllers if c.name == "LQI").options
    st = LQRStructure(arm=d.arm, configuration=d.configuration, n_modes=d.design_modes, lumping=d.lumping, dt=0.002,
                      sensors=o["sensors"], Q=o["Q"], R=o["R"], integral=True, integral_weight=o["integral_weight"],
                      process_noise=o["process_noise"], measurement_noise=o["measurement_noise"])
    cons = TuningConstraints(min_disk_margin=0.4, max_settling_time=4.0, maneuver=d.maneuver, t_final=d.t_final,
                             torque_limit=d.torque_limit)
    res = robust_tune(st, d.arm, joints=0, stiffness_range=(50.0, 800.0), n_modes_truth=d.truth_modes,
                      constraints=cons, seed=0, n_starts=1, max_evaluations=16, configuration=d.configuration,
                      lumping=d.lumping)
    rob = s["robust"]
    assert rob["parameters"] == pytest.approx(res.parameters, rel=1e-12)
    assert rob["tuned"]["worst_case"] == pytest.approx(res.tuned.worst_case, rel=1e-9)
    iv = res.certificate[0].interval
    got = rob["certificate"][0]
    assert got["contains"] == res.certificate[0].contains
    assert got["interval"]["lower"] == pytest.approx(iv.lower, rel=1e-9)
    assert f"{iv.lower:.7g}" in md and ("**yes**" if res.certificate[0].contains else "**NO**") in md

    unc = Uncertainty({"joint_stiffness1": (50.0, 800.0), "joint_stiffness2": (50.0, 200.0),
                       "payload_mass": (0.0, 0.5)})
    kw = dict(n_modes_truth=d.truth_modes, configuration=d.configuration, lumping=d.lumping, n_samples=6, n_starts=1,
              seed=0, max_evaluations=15)
    wc = worst_case(res.controller, d.arm, unc, **kw)
    km = robust_stability_margin(res.controller, d.arm, unc, k_max=4.0, rtol=1e-3, **kw)
    loop = next(lp for lp in s["uncertainty"]["loops"] if lp["controller"] == name)
    assert loop["worst_case"]["least_damping"] == pytest.approx(wc.least_damping, rel=1e-9)
    assert loop["worst_case"]["parameters"] == pytest.approx(wc.parameters, rel=1e-9)
    assert loop["margin"]["margin"] == pytest.approx(km.margin, rel=1e-9)
    assert loop["margin"]["covers_stated_ranges"] == km.covers_stated_ranges
    assert f"| {name} | {km.margin:.4g} |" in md
    if not km.covers_stated_ranges:  # the findings warn about it
        assert any(w.startswith(f"{name}: robust stability margin k*") for w in s["findings"]["warnings"])
    rows = [json.loads(line) for line in (out / f"uncertainty_lqi__robust_.jsonl").read_text().splitlines()]
    assert sum(1 for r in rows if "payload_mass" in r) == 6  # the Monte Carlo's rows, resumable
    assert (out / "robust_history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
