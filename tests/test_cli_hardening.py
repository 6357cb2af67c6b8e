"""Fail fast, never hang, never mix (issue 12): full validation, limits, output folder, exit codes, checksums."""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import flexctrl.report
from flexctrl.cli import main
from flexctrl.design import DesignError, load_design
from flexctrl.errors import ParameterError

DESIGNS = Path(__file__).resolve().parents[1] / "src" / "flexctrl" / "designs"
RIG = (DESIGNS / "single_link_rig.toml").read_text()
RIG_NO_STUDY = RIG.split("[robustness]")[0]


@pytest.fixture
def no_compute(monkeypatch):
    """run_design's computing part replaced by a tripwire (a refused run must never get there)."""
    def tripwire(*a, **k):
        raise AssertionError("computed")

    monkeypatch.setattr(flexctrl.report, "_run_design", tripwire)


def _one_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# every case the issue lists, with the key the one line must name
ISSUE_CASES = [
    ("single_link_rig", ["controllers[0].dt=100.0"], "controllers[0].dt"),  # hangs
    ("single_link_rig", ["arm.links[0].flexural_rigidity=1e12"], "flexural_rigidity"),
    ("single_link_rig", ["arm.links[0].linear_density=1e-12"], "arm.links[0]"),
    ("single_link_rig", ["arm.links[0].length=1e-6"], "arm.links[0]"),
    ("single_link_rig", ["models.truth_modes=60"], "models.truth_modes"),
    ("single_link_rig", ["models.truth_modes=10000"], "models.truth_modes"),
    ("single_link_rig", ["arm.links[0].flexural_rigidity=1e308"], "arm.links[0].flexural_rigidity"),  # check passed
    ("single_link_rig", ["arm.payload.offset=1e200"], "arm.payload.offset"),
    ("single_link_rig", ["arm.links[0].hub_inertia=1e-15"], "arm.links[0].hub_inertia"),
    ("two_link", ["controllers[1].shaper_max_damping=1e-9"], "controllers[1].shaper_max_damping"),
    ("single_link_rig", ["arm.links[0].length=1e308"], "arm.links[0].length"),
    ("single_link_rig", ["maneuver.t_final=1e308"], "maneuver.t_final"),
    ("single_link_rig", ["controllers[0].dt=1e-12"], "controllers[0].dt"),
    ("single_link_rig", ["robustness.samples=1000000000000"], "robustness.samples"),
    ("single_link_rig", ["robustness.samples=18446744073709551616"], "robustness.samples"),
    ("monte_carlo", ["robustness.spread=1e308", "robustness.samples=2"], "robustness.spread"),
    ("two_link", ["robustness.range=[1e-300,1e300]"], "robustness.range"),
    ("two_link", ["maneuver.goal=[1e308, 0.0]"], "maneuver.goal[0]"),
    ("single_link_rig", ["name.x.y=1"], "name.x.y"),
    ("single_link_rig", ["=1"], "--set: empty key path"),
    ("robust_two_link", ["robust.max_evaluations=1000000000"], "robust.max_evaluations"),
    ("robust_two_link", ["uncertainty.samples=1000000000"], "uncertainty.samples"),
    ("robust_two_link", ["robust.controller='MPC'"], "robust.controller"),
    ("robust_two_link", ["uncertainty.parameters={ payload_mass = [0.3, 0.5] }"], "uncertainty.parameters.payload_mass"),
]


@pytest.mark.parametrize("design,sets,key", ISSUE_CASES)
def test_issue_cases_are_refused_by_check_and_run_with_the_key(design, sets, key, tmp_path, capsys, no_compute):
    argv = [a for s in sets for a in ("--set", s)]
    assert main(["check", design, *argv]) == 2
    assert key in _one_error(capsys)
    out = tmp_path / "D"
    assert main(["run", design, "--out", str(out), "--quiet", *argv]) == 2
    assert key in _one_error(capsys)
    assert not out.exists()


def test_zero_joint_stiffness_without_a_study_fails_the_riccati_design_with_the_key(tmp_path, capsys):
    bad = tmp_path / "rig.toml"
    bad.write_text(RIG_NO_STUDY.replace("joint_stiffness = 50.0", "joint_stiffness = 0.0"))
    assert main(["check", str(bad)]) == 2
    line = _one_error(capsys)
    assert "controllers[1]" in line and "arm.links[0].joint_stiffness = 0" in line
    assert "controllers[0]" not in line  # the PD is designed without a Riccati equation


def test_shaper_without_light_modes_is_refused(capsys):
    assert main(["check", "single_link_rig", "--set", "controllers[1].shaper='zvd'",
                 "--set", "controllers[1].shaper_max_damping=1e-9"]) == 2
    assert "controllers[1].shaper_max_damping: no closed-loop mode" in _one_error(capsys)


def test_work_estimate_agrees_with_the_models_and_the_simulation_rule():
    """States from the built models, omega_max from the nonlinear plant's own modal frequencies."""
    from flexctrl.design.limits import estimate_work
    from flexctrl.models.arm import arm_dynamics
    from flexctrl.models.linearize import coupled_model

    d = load_design(DESIGNS / "two_link.toml", overrides=["controllers[0].dt=0.01", "maneuver.t_final=3.0"])
    est, problems = estimate_work(d)
    assert problems == []
    truth = arm_dynamics(d.arm, n_modes=d.truth_modes, lumping=d.lumping)
    w = max(float(np.max(f)) for f in truth.modal_frequencies)
    assert est.max_frequency == pytest.approx(w, rel=1e-9)
    assert est.truth_states == coupled_model(d.arm, d.configuration, n_modes=d.truth_modes, lumping=d.lumping).ss.nstates
    assert est.design_states == coupled_model(d.arm, d.configuration, n_modes=d.design_modes,
                                              lumping=d.lumping).ss.nstates
    pd = est.controllers[0]
    assert pd.substeps_per_sample == math.ceil(0.01 * w / 0.25)
    assert pd.time_steps == pytest.approx(300.0)
    assert pd.substeps == pytest.approx(300.0 * pd.substeps_per_sample)
    n_x, n_y, n = est.truth_states, 12, 2
    assert pd.memory_bytes == pytest.approx(301 * 8 * (1 + n_x + n_y + 3 * n))  # t, x, y, u, u_command, r


def test_allow_large_raises_the_limits_on_purpose_but_not_without_end(capsys):
    big = ["--set", "robustness.samples=200000"]
    assert main(["check", "monte_carlo", *big]) == 2
    line = _one_error(capsys)
    assert "robustness.samples" in line and "the limit is 100,000" in line and "--allow-large" in line
    assert main(["check", "monte_carlo", *big, "--allow-large", "--quiet"]) == 0
    assert main(["check", "monte_carlo", "--allow-large", "--set", "robustness.samples=1000000000000"]) == 2
    assert "robustness.samples" in _one_error(capsys)


def test_limits_are_documented_in_the_howto():
    from flexctrl.design.limits import DEFAULT_LIMITS, LARGE_LIMITS

    howto = (Path(__file__).resolve().parents[1] / "docs" / "howto" / "cli.md").read_text()
    for name in DEFAULT_LIMITS.__dataclass_fields__:
        assert f"`{name}`" in howto, name
    assert "--allow-large" in howto and "--force" in howto and "--dry-run" in howto
    assert all(getattr(LARGE_LIMITS, k) > getattr(DEFAULT_LIMITS, k) for k in DEFAULT_LIMITS.__dataclass_fields__)


# --------------------------------------------------------------------------------------------
# output folder
# --------------------------------------------------------------------------------------------

def test_unwritable_out_is_refused_before_computing(tmp_path, capsys, no_compute):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["run", "single_link_rig", "--out", str(f), "--quiet"]) == 2
    assert "exists and is not a folder" in _one_error(capsys)
    assert main(["run", "single_link_rig", "--out", str(f / "sub"), "--quiet"]) == 2
    assert "cannot be created" in _one_error(capsys)
    assert f.read_text() == "x" and not (f.parent / "sub").exists()


class _Design:  # what OutputFolder reads of a design
    def __init__(self, name, data):
        self.name, self.source, self.data = name, f"{name}.toml", data


def test_output_folder_lock_refuses_a_second_run_and_survives_a_killed_one(tmp_path):
    from flexctrl.output import LOCK_NAME, OutputFolder

    d = _Design("a", {"x": 1})
    out = tmp_path / "D"
    with OutputFolder(out, d):
        with pytest.raises(ParameterError, match="locked by a flexctrl run in progress"):
            with OutputFolder(out, d):
                pass
    assert not (out / LOCK_NAME).exists()  # released and removed
    # a lock file left by a killed process (nobody holds it) does not block
    (out / LOCK_NAME).write_text("99999\n")
    with OutputFolder(out, d):
        pass


def test_lock_held_by_another_process_is_refused_by_the_cli(tmp_path, capsys, no_compute):
    import subprocess
    import sys

    out = tmp_path / "D"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time\n"
        f"fd = os.open({str(out / '.flexctrl.lock')!r}, os.O_RDWR | os.O_CREAT)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, str(os.getpid()).encode()); print('ok', flush=True)\n"
        "time.sleep(60)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ok"
        assert main(["run", "single_link_rig", "--out", str(out), "--quiet"]) == 2
        assert f"locked by a flexctrl run in progress (process {holder.pid})" in _one_error(capsys)
        assert main(["run", "single_link_rig", "--out", str(out), "--dry-run"]) == 2
        assert "locked" in _one_error(capsys)
    finally:
        holder.kill()
        holder.wait()
    # the holder was killed: its lock went with it
    fd = os.open(out / ".flexctrl.lock", os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.close(fd)


def test_another_designs_folder_is_refused_unless_force(tmp_path):
    from flexctrl.output import MARKER_NAME, OutputFolder

    out = tmp_path / "D"
    with OutputFolder(out, _Design("first", {"x": 1})):
        (out / "report.md").write_text("first")
        (out / "robustness_pd.jsonl").write_text("{}\n")
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["complete"] and marker["files"] == ["report.md", "robustness_pd.jsonl"]
    (out / "notes.txt").write_text("mine")  # not flexctrl's: kept
    with OutputFolder(out, _Design("first", {"x": 1})):  # the same design: resumes
        assert (out / "robustness_pd.jsonl").exists()
    with pytest.raises(ParameterError, match="holds the results of another design.*--force"):
        with OutputFolder(out, _Design("second", {"x": 2})):
            pass
    with OutputFolder(out, _Design("second", {"x": 2}), force=True):
        assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["notes.txt"]  # never mixed
        (out / "report.md").write_text("second")
    assert json.loads((out / MARKER_NAME).read_text())["name"] == "second"


def test_results_without_a_marker_are_an_unidentified_design(tmp_path):
    from flexctrl.output import OutputFolder

    out = tmp_path / "D"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    with pytest.raises(ParameterError, match="unidentified design"):
        with OutputFolder(out, _Design("a", {})):
            pass


def test_identity_ignores_where_samples_run_only():
    from flexctrl.output import design_identity

    a = load_design(DESIGNS / "monte_carlo.toml")
    b = load_design(DESIGNS / "monte_carlo.toml", overrides=["robustness.executor='process'", "robustness.workers=3"])
    c = load_design(DESIGNS / "monte_carlo.toml", overrides=["robustness.samples=99"])
    assert design_identity(a) == design_identity(b) != design_identity(c)


def test_a_run_refused_mid_way_leaves_nothing(tmp_path, monkeypatch, capsys):
    def refuse(design, out, **k):
        (out / "robustness_pd.jsonl").write_text("{}\n")
        raise ParameterError("refused inside the run")

    monkeypatch.setattr(flexctrl.report, "_run_design", refuse)
    out = tmp_path / "new" / "D"
    assert main(["run", "single_link_rig", "--out", str(out), "--quiet"]) == 2
    assert "refused inside the run" in _one_error(capsys)
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "notes.txt").write_text("mine")
    assert main(["run", "single_link_rig", "--out", str(kept), "--quiet"]) == 2
    assert [p.name for p in kept.iterdir()] == ["notes.txt"]


def test_dry_run_validates_prints_the_estimate_and_writes_nothing(tmp_path, capsys, no_compute):
    out = tmp_path / "D"
    assert main(["run", "single_link_rig", "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "RK4 substeps per sample" in text and "would be created" in text and "nothing computed or written" in text
    assert not out.exists()
    assert main(["run", "single_link_rig", "--out", str(out), "--dry-run", "--set", "controllers[0].dt=100.0"]) == 2
    assert "controllers[0].dt" in _one_error(capsys)


def test_help_documents_the_new_flags(capsys):
    assert main(["run", "--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--allow-large", "--force", "--dry-run"):
        assert flag in text
    assert main(["check", "--help"]) == 0
    assert "--allow-large" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# exit codes, one-line errors and warnings
# --------------------------------------------------------------------------------------------

def test_runtime_failure_is_exit_1_with_one_line(tmp_path, monkeypatch, capsys):
    def boom(*a, **k):
        raise np.linalg.LinAlgError("singular\nmatrix")

    monkeypatch.setattr(flexctrl.report, "_run_design", boom)
    assert main(["run", "single_link_rig", "--out", str(tmp_path / "D"), "--quiet"]) == 1
    assert _one_error(capsys) == "flexctrl: runtime failure: LinAlgError: singular matrix"


def test_warnings_are_one_line_each(tmp_path, monkeypatch, capsys):
    def warn(design, out, **k):
        warnings.warn("overflow encountered\nin exp", RuntimeWarning)
        warnings.warn("second", UserWarning)
        return {"run_seconds": 0.0}

    monkeypatch.setattr(flexctrl.report, "_run_design", warn)
    assert main(["run", "single_link_rig", "--out", str(tmp_path / "D"), "--quiet"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("flexctrl: warning: RuntimeWarning: overflow encountered in exp (")
    assert lines[1].startswith("flexctrl: warning: UserWarning: second (") and len(lines) == 2


def test_bad_arguments_are_one_line_exit_2(capsys):
    assert main(["run", "--no-such-flag"]) == 2
    assert "unrecognized arguments" in _one_error(capsys)


# --------------------------------------------------------------------------------------------
# small fixes
# --------------------------------------------------------------------------------------------

def test_deeply_nested_toml_and_non_utf8_files(tmp_path, capsys):
    deep = tmp_path / "deep.toml"
    deep.write_text("schema_version = 1\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    assert main(["check", str(deep)]) == 2
    assert "deep.toml: <file>: not a design" in _one_error(capsys)
    latin = tmp_path / "latin.toml"
    latin.write_bytes(RIG.replace("rig:", "r\u00e9ig:").encode("latin-1"))
    assert main(["check", str(latin)]) == 2
    line = _one_error(capsys)
    assert "latin.toml" in line and "not UTF-8" in line and "0xe9" in line


def test_load_design_refuses_bytes_and_nothing(tmp_path):
    with pytest.raises(ParameterError, match="text must be a str.*decode"):
        load_design(None, text=RIG.encode())
    with pytest.raises(ParameterError, match="needs a path"):
        load_design(None)
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"name = '\xff'\n")
    with pytest.raises(DesignError, match="(?s)bad.toml: 1 problem.*not UTF-8 text \\(byte 0xff at offset 8\\)"):
        load_design(bad)


# --------------------------------------------------------------------------------------------
# results rows carry checksums
# --------------------------------------------------------------------------------------------

def _write_results(path, rows):
    from flexctrl.robustness.results import ResultsFile

    with ResultsFile(path, "id", {"kind": "1d", "arguments": {}}) as f:
        f.append(rows)


def test_results_rows_carry_checksums_and_a_changed_row_is_refused_with_its_line(tmp_path):
    from flexctrl.robustness.results import FORMAT_VERSION, ResultsFile, read_results

    path = tmp_path / "r.jsonl"
    rows = [{"index": k, "sigma1": 100.0 + k, "least_damping": 0.01 * k, "stable": True} for k in range(3)]
    _write_results(path, rows)
    lines = path.read_text().splitlines()
    assert json.loads(lines[0])["flexctrl_sweep"] == FORMAT_VERSION == 2
    stored = json.loads(lines[2])
    body = {k: v for k, v in stored.items() if k != "row_sha256"}
    assert stored["row_sha256"] == hashlib.sha256(
        json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    head, back = read_results(path)
    assert back == rows  # read back exactly, checksum removed
    with ResultsFile(path, "id", {"kind": "1d", "arguments": {}}) as again:
        assert again.rows == rows
    lines[2] = lines[2].replace('"least_damping":0.01', '"least_damping":0.5')  # the tampered metric
    path.write_text("\n".join(lines) + "\n")
    for opener in (lambda: ResultsFile(path, "id", {"kind": "1d", "arguments": {}}), lambda: read_results(path)):
        with pytest.raises(ParameterError, match=r"line 3 of .*sample index 1\) does not match its checksum.*--out"):
            opener()


def test_format_1_results_files_are_refused_clearly(tmp_path):
    from flexctrl.robustness.results import ResultsFile

    path = tmp_path / "old.jsonl"
    path.write_text('{"flexctrl_sweep":1,"identity":"id","kind":"1d"}\n{"index":0,"stable":true}\n')
    with pytest.raises(ParameterError, match="results format 1, this flexctrl reads format 2.*another --out"):
        ResultsFile(path, "id", {"kind": "1d", "arguments": {}})


def test_results_refusal_tells_cli_users_what_they_can_do(tmp_path):
    from flexctrl.robustness.results import ResultsFile

    path = tmp_path / "r.jsonl"
    _write_results(path, [{"index": 0}])
    with pytest.raises(ParameterError) as err:
        ResultsFile(path, "another", {"kind": "1d", "arguments": {}})
    assert "pass a new results path" not in str(err.value)
    assert "another --out, or --force" in str(err.value)
