"""Design files and the main job (issue 6): validation reports every problem, run writes a report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flexctrl.cli import main
from flexctrl.design import DesignError, load_design

DESIGNS = Path(__file__).resolve().parents[1] / "src" / "flexctrl" / "designs"
BASE = (DESIGNS / "two_link.toml").read_text()


def _problems(text, overrides=()):
    with pytest.raises(DesignError) as err:
        load_design(None, text=text, overrides=overrides)
    return {p.path: p.message for p in err.value.problems}


def test_bundled_designs_are_valid():
    names = sorted(p.stem for p in DESIGNS.glob("*.toml"))
    assert names == ["monte_carlo", "robust_two_link", "seed_study", "single_link_rig", "two_link", "vertical_gravity"]
    for p in DESIGNS.glob("*.toml"):
        load_design(p)


def test_every_problem_is_reported_at_once_with_key_paths():
    bad = BASE.replace("length = 0.5", "length = -0.5").replace("hub_inertia = 0.005", "hub_inertai = 0.005") \
        .replace('truth = "nonlinear"', 'truth = "nonlinaer"').replace("duration = 1.0", "duration = nan")
    probs = _problems(bad)
    assert "expected > 0" in probs["arm.links[0].length"]
    assert "did you mean 'hub_inertia'" in probs["arm.links[1].hub_inertai"]
    assert "missing required key" in probs["arm.links[1].hub_inertia"]
    assert "did you mean 'nonlinear'" in probs["models.truth"]
    assert "nan" in probs["maneuver.duration"]


@pytest.mark.parametrize("edit,path,words", [
    (("schema_version = 1", "schema_version = 7"), "schema_version", "version 1"),
    (("gravity = 0.0", "gravity = 'down'"), "arm.gravity", "number"),
    (("design_modes = 2", "design_modes = [2, 2, 2]"), "models.design_modes", "one per link"),
    (("truth_modes = 3", "truth_modes = 1"), "models.truth_modes", ">= design_modes"),
    (("goal = [0.6, -0.4]", "goal = [0.6]"), "maneuver.goal", "2 joint angles"),
    (("range = [0.25, 4.0]", "range = [2.0, 4.0]"), "robustness.range", "contain the nominal"),
    (("joint = 1", "joint = 5"), "robustness.joint", "1..2"),
    (("samples = 21", "samples = 0"), "robustness.samples", ">= 1"),
    (('sensors = ["theta1", "theta2", "joint_deflection1", "joint_deflection2"]\nprocess_noise = 1e-3\nshaper = "zv"',
      'sensors = ["theta1", "strain7"]\nprocess_noise = 1e-3\nshaper = "zv"'), "controllers[3].sensors", "not an output"),
    (("kp = [5.05, 3.0]", "kp = [5.05, 3.0, 3.0]"), "controllers[0].kp", "one per joint"),
    (("torque_limit = [3.0, 1.0]", "torque_limit = [3.0, -1.0]"), "maneuver.torque_limit[1]", "> 0"),
])
def test_malformed_designs(edit, path, words):
    text = BASE.replace(*edit)
    assert text != BASE
    probs = _problems(text)
    assert path in probs and words in probs[path], probs


def test_missing_sections_and_infeasible_limits():
    probs = _problems("schema_version = 1\n[maneuver]\nstart=[0.0]\ngoal=[1.0]\nduration=1.0\nt_final=2.0\n")
    assert "arm" in probs
    grav = (DESIGNS / "vertical_gravity.toml").read_text().replace("torque_limit = [10.0, 4.0]",
                                                                   "torque_limit = [0.5, 4.0]")
    from flexctrl.design.validation import validate_design

    with pytest.raises(DesignError) as err:  # the full validation (check and run) holds the gravity estimate
        validate_design(load_design(None, text=grav), feasibility=False)
    assert "infeasible" in {p.path: p.message for p in err.value.problems}["maneuver.torque_limit"]


def test_overrides():
    d = load_design(DESIGNS / "two_link.toml", overrides=["maneuver.duration=2.0", "controllers[0].dt=0.001"])
    assert d.maneuver.duration == 2.0 and d.controllers[0].dt == 0.001
    assert "unknown key" in _problems(BASE, overrides=["bogus.key=1"])["bogus"]


def test_invalid_design_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("length = 0.5", "length = -0.5"))
    out = tmp_path / "out"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "arm.links[0].length" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert main(["check", str(bad)]) == 2
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert not out.exists()


def test_check_and_designs_commands(capsys):
    assert main(["check", "two_link"]) == 0
    assert "valid" in capsys.readouterr().out
    assert main(["designs"]) == 0
    assert "two_link" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["seed_study", "single_link_rig"])
def test_run_bundled_design_writes_a_report(name, tmp_path):
    out = tmp_path / name
    proc = subprocess.run([sys.executable, "-m", "flexctrl.cli", "run", name, "--out", str(out), "--quiet",
                           "--set", "seed_figures.samples=40"] if name == "seed_study" else
                          [sys.executable, "-m", "flexctrl.cli", "run", name, "--out", str(out), "--quiet"],
                          capture_output=True, text=True, env={**__import__("os").environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    report = (out / "report.md").read_text()
    summary = json.loads((out / "summary.json").read_text())
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({png.name})" in report
    assert json.loads((out / "design.resolved.json").read_text())["schema_version"] == 1
    if name == "single_link_rig":
        assert [c["name"] for c in summary["controllers"]] == ["PD", "LQG (hub angle + base strain)"]
        assert summary["robustness"]["intervals"][0]["controller"] == "PD"
        assert (out / "timeseries_pd.csv").read_text().startswith("t,theta1,")
    else:
        assert len(summary["seed_figures"]) == 10



@pytest.mark.slow
def test_two_link_report_analyses_each_feedback_loop_once_and_the_mpc_small_signal(tmp_path):
    """Shaped entries share their controller's loop (a shaper is feedforward); the MPC enters as its
    unconstrained law. Checked on the bundled two-link design, shortened."""
    from flexctrl.report import run_design

    d = load_design(DESIGNS / "two_link.toml", overrides=["maneuver.t_final=1.5", "robustness.samples=3"])
    summary = run_design(d, tmp_path, quiet=True)
    rob = summary["robustness"]
    assert [i["controller"] for i in rob["intervals"]] == ["PD", "LQI", "MPC (unconstrained)"]
    assert [s["controller"] for s in rob["studies"]] == ["PD", "LQI", "MPC (unconstrained)"]
    mpc = rob["intervals"][2]
    assert mpc["lower"] is not None and 0 < mpc["lower"] < 200.0  # the joint-1 stiffness it was designed at
    report = (tmp_path / "report.md").read_text()
    assert "PD + ZVD shares the feedback loop of PD; LQI + ZV shares the feedback loop of LQI" in report
    assert [c["name"] for c in summary["controllers"]] == ["PD", "PD + ZVD", "LQI", "LQI + ZV", "MPC"]

@pytest.mark.slow
def test_killed_run_resumes_its_robustness_study(tmp_path):
    """SIGKILL during the Monte Carlo, run again with the same --out: same table, nothing computed twice."""
    import os
    import signal
    import time

    args = ["monte_carlo", "--quiet", "--set", "robustness.samples=30", "--set", "robustness.simulate=true",
            "--set", "robustness.interval=false"]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "flexctrl.cli", "run"]
    killed = tmp_path / "killed"
    rows = killed / "robustness_lqi.jsonl"
    proc = subprocess.Popen(cmd + args + ["--out", str(killed)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if rows.exists() and len(rows.read_bytes().splitlines()) >= 6:  # header + some samples
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(rows.read_bytes().splitlines())
    assert not (killed / "report.md").exists()
    assert subprocess.run(cmd + args + ["--out", str(killed)], env=env).returncode == 0
    clean = tmp_path / "clean"
    assert subprocess.run(cmd + args + ["--out", str(clean)], env=env).returncode == 0
    assert (killed / "robustness_lqi.csv").read_text() == (clean / "robustness_lqi.csv").read_text()
    study = json.loads((killed / "summary.json").read_text())["robustness"]["studies"][0]
    assert study["n_resumed"] >= n_before - 2 and study["n_resumed"] + study["n_computed"] == 30
    strip = lambda p: [ln for ln in p.read_text().splitlines() if not ln.startswith("_Generated")]  # noqa: E731
    assert strip(killed / "report.md") == strip(clean / "report.md")
