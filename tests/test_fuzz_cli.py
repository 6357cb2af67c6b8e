"""Fuzz the command line (issue 12): malformed and extreme variants of the bundled designs and of --set.

Every variant must end in exit 2 with exactly one stderr line that names the key (or, for a file that
is not a design at all, ``<file>``), no traceback, and nothing created. The variants are generated
from a fixed seed, so a failure reproduces; they run in-process through ``flexctrl.cli.main`` (``check``,
``run --dry-run`` and ``run`` with the computing part replaced by a tripwire), a handful through a
subprocess.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from flexctrl.cli import main

DESIGNS = Path(__file__).resolve().parents[1] / "src" / "flexctrl" / "designs"
NONLINEAR = ("two_link", "single_link_rig", "vertical_gravity")  # truth = "nonlinear"
ARM_DESIGNS = ("two_link", "single_link_rig", "vertical_gravity", "monte_carlo")

# values each key must refuse (TOML syntax), whatever design it is in
_LINK = {
    "length": ["0.0", "-1.0", "nan", "inf", "1e308", "1e300", "1e-6", "'long'", "true"],
    "flexural_rigidity": ["0.0", "-1.0", "nan", "inf", "1e308", "1e200"],
    "linear_density": ["0.0", "-1.0", "nan", "1e-12", "1e308"],
    "joint_stiffness": ["-1.0", "nan", "-inf", "'stiff'"],
    "hub_inertia": ["0.0", "-1.0", "1e-15", "1e308", "nan"],
    "hub_mass": ["-1.0", "nan", "1e308"],
    "damping_ratio": ["-0.1", "1.0", "2.0", "nan"],
}
_COMMON = {
    "arm.payload.mass": ["-1.0", "1e308", "nan"],
    "arm.payload.inertia": ["-1.0", "1e308"],
    "arm.payload.offset": ["-1e200", "1e200", "nan"],  # signed offsets are admissible: only extremes
    "models.truth_modes": ["0", "10000", "-1", "1.5", "'many'"],
    "models.design_modes": ["0", "10000"],
    "models.truth": ["'exact'", "1"],
    "controllers[0].dt": ["0.0", "-1.0", "100.0", "1e-12", "nan", "inf"],
    "controllers[0].type": ["'pid'"],
    "maneuver.t_final": ["0.0", "1e308", "-1.0", "nan"],
    "maneuver.duration": ["-1.0", "nan", "1e308"],
    "maneuver.goal": ["[1e308, 0.0]", "'up'", "[nan, 0.0]"],
    "maneuver.start": ["[1e308, 1e308]"],
    "robustness.samples": ["0", "1000000000000", "18446744073709551616", "-1", "1.5"],
    "robustness.joint": ["0", "99"],
    "arm.gravity": ["-9.81", "1e308", "nan"],
}
_SWEEP = {"robustness.range": ["[1e-300, 1e300]", "[2.0, 4.0]", "[0.5]", "[0.0, 2.0]"]}
_MONTE_CARLO = {"robustness.spread": ["1e308", "0.0", "-1.0", "100.0"]}
_NONLINEAR_ONLY = {"models.truth_modes": ["60"], "arm.links[0].flexural_rigidity": ["1e12"]}
_SEED = {"seed_figures.samples": ["1", "1000000000000"], "seed_figures.figures": ["1", "12"]}
_SYNTAX = [("bogus", "bogus=1"), ("arm.links[0].lenght", "arm.links[0].lenght=1.0"), ("name.x.y", "name.x.y=1"),
           ("--set", "=1"), ("--set", "noequals"), ("controllers[9].dt", "controllers[9].dt=1.0"),
           ("arm.links[5].length", "arm.links[5].length=1.0"), ("--set", "a..b=1")]


# [robust] and [uncertainty] values each must refuse (in the bundled robust_two_link design)
_STUDIES = {
    "robust.controller": ["'LQX'", "1", "'nobody'"],
    "robust.joints": ["0", "[3]", "[1, 1]", "'one'"],
    "robust.range": ["[2.0, 4.0]", "[0.5]", "[0.0, 2.0]", "[1e-300, 1e300]"],
    "robust.objective": ["'dampin'"],
    "robust.min_disk_margin": ["0.0", "2.0", "nan"],
    "robust.max_settling_time": ["0.0", "-1.0"],
    "robust.n_starts": ["0"],
    "robust.max_evaluations": ["5", "1000000000"],
    "robust.n_grid": ["2"],
    "robust.span": ["1.0", "0.5"],
    "robust.workers": ["0", "100000"],
    "uncertainty.parameters": ["{}", "{ bogus = [1.0, 2.0] }", "{ joint_stiffness1 = [300.0, 400.0] }",
                               "{ joint_stiffness3 = [1.0, 2.0] }", "{ payload_mass = [0.5, 0.1] }",
                               "{ damping_ratio1 = [0.0, 1.5] }", "{ joint_stiffness1 = [1e-300, 1e300] }"],
    "uncertainty.distributions": ["{ joint_stiffness1 = { kind = 'normal' } }",
                                  "{ joint_stiffness1 = { kind = 'lognormal' } }",
                                  "{ joint_stiffness1 = { kind = 'lognormal', log_std = 100.0 } }",
                                  "{ hub_inertia1 = { kind = 'uniform' } }"],
    "uncertainty.samples": ["0", "1000000000"],
    "uncertainty.k_max": ["0.0", "inf"],
    "uncertainty.margin_rtol": ["0.5"],
    "uncertainty.workers": ["100000"],
}


def _set_variants():
    out = []
    for name in ("two_link", "single_link_rig", "vertical_gravity", "monte_carlo", "seed_study"):
        text = (DESIGNS / f"{name}.toml").read_text()
        table = {}
        if name in ARM_DESIGNS:
            for key, values in _LINK.items():
                table[f"arm.links[0].{key}"] = values
            table.update({k: v for k, v in _COMMON.items()
                          if not k.startswith("arm.payload") or "[arm.payload]" in text})
            if "[robustness]" in text:
                table.update(_MONTE_CARLO if "monte_carlo" in text else _SWEEP)
            else:
                table = {k: v for k, v in table.items() if not k.startswith("robustness")}
            if name != "vertical_gravity":
                table["arm.gravity"] = ["-9.81", "nan"]
            if name == "single_link_rig":
                table["maneuver.goal"] = ["[1e308]", "'up'"]
                table["maneuver.start"] = ["[1e308]"]
            if name in NONLINEAR:
                for k, v in _NONLINEAR_ONLY.items():
                    table[k] = table.get(k, []) + v
        else:
            table.update(_SEED)
        for key, values in table.items():
            for v in values:
                out.append((name, key, [f"{key}={v}"]))
        for key, item in _SYNTAX:
            out.append((name, key, [item]))
    return out


def _file_variants(tmp: Path):
    """(path, key) of design files that are not designs at all."""
    base = (DESIGNS / "single_link_rig.toml").read_text()
    cases = {
        "binary.toml": (b"\xff\xfe" + base.encode("utf-16-le"), "not UTF-8"),
        "latin1.toml": (base.replace("laboratory", "Labor f\u00fcr").encode("latin-1"), "not UTF-8"),
        "deep.toml": (("schema_version = 1\nx = " + "[" * 5000 + "]" * 5000 + "\n").encode(), "<file>"),
        "syntax.toml": ((base + "\n= 1\n").encode(), "not valid TOML"),
        "duplicate.toml": (base.replace("length = 1.0", "length = 1.0\nlength = 2.0").encode(), "not valid TOML"),
        "empty.toml": (b"", "schema_version"),
        "nosections.toml": (b"schema_version = 1\n[maneuver]\nstart=[0.0]\ngoal=[1.0]\nduration=1.0\nt_final=2.0\n",
                            "arm"),
        "huge_array.toml": (base.replace("start = [0.0]", "start = [" + ", ".join(["0.0"] * 100_000) + "]").encode(),
                            "maneuver.start"),
    }
    out = []
    for name, (data, key) in cases.items():
        p = tmp / name
        p.write_bytes(data)
        out.append((str(p), key))
    folder = tmp / "a_folder.toml"
    folder.mkdir()
    out.append((str(folder), "<file>"))
    return out


def _assert_refused(rc, err, key, where):
    lines = err.strip().splitlines()
    assert rc == 2, (where, rc, err)
    assert len(lines) == 1, (where, err)
    assert "Traceback" not in err and lines[0].startswith("flexctrl: error: "), (where, err)
    assert any(k in lines[0] for k in _key_and_parents(key)), (where, key, lines[0])


def _key_and_parents(key: str) -> list[str]:
    """``a.b[1].c`` -> [``a.b[1].c``, ``a.b[1]``, ``a.b``]: the key or the table or list it is in."""
    out = [key]
    while True:
        cut = max(key.rfind("."), key.rfind("["))
        if cut <= 0 or key.startswith("--"):
            return out
        key = key[:cut]
        if "." in key or "[" in key:
            out.append(key)
        else:
            return out


def test_at_least_100_generated_variants_are_refused_with_their_key(tmp_path, monkeypatch, capsys):
    """Seeded sample of the --set variants, run through check, run --dry-run and run."""
    import flexctrl.report

    def tripwire(*a, **k):
        raise AssertionError("run_design computed a design that should have been refused")

    monkeypatch.setattr(flexctrl.report, "_run_design", tripwire)
    monkeypatch.chdir(tmp_path)
    variants = _set_variants()
    rng = random.Random(12)
    sample = rng.sample(variants, 120)
    assert len(sample) >= 100
    for k, (design, key, sets) in enumerate(sample):
        command = ("check", "dry", "run")[k % 3]
        argv = ["check", design] if command == "check" else \
            ["run", design, "--out", str(tmp_path / "out"), "--quiet"] + (["--dry-run"] if command == "dry" else [])
        for s in sets:
            argv += ["--set", s]
        rc = main(argv)
        captured = capsys.readouterr()
        _assert_refused(rc, captured.err, key, argv)
        assert captured.out == ""
        assert list(tmp_path.iterdir()) == [], (argv, list(tmp_path.iterdir()))


def test_study_section_variants_are_refused_with_their_key(tmp_path, monkeypatch, capsys):
    """Every [robust] / [uncertainty] variant, through check, run --dry-run and run (computing replaced)."""
    import flexctrl.report

    def tripwire(*a, **k):
        raise AssertionError("run_design computed a design that should have been refused")

    monkeypatch.setattr(flexctrl.report, "_run_design", tripwire)
    monkeypatch.chdir(tmp_path)
    k = 0
    for key, values in _STUDIES.items():
        for v in values:
            command = ("check", "dry", "run")[k % 3]
            k += 1
            argv = ["check", "robust_two_link"] if command == "check" else \
                ["run", "robust_two_link", "--out", str(tmp_path / "out"), "--quiet"] + \
                (["--dry-run"] if command == "dry" else [])
            rc = main(argv + ["--set", f"{key}={v}"])
            captured = capsys.readouterr()
            _assert_refused(rc, captured.err, key, argv + [v])
            assert captured.out == ""
            assert list(tmp_path.iterdir()) == [], (argv, list(tmp_path.iterdir()))
    assert k >= 40


def test_files_that_are_not_designs_are_refused(tmp_path, capsys):
    files = tmp_path / "files"
    files.mkdir()
    out = tmp_path / "out"
    for path, key in _file_variants(files):
        for argv in (["check", path], ["run", path, "--out", str(out), "--quiet"]):
            rc = main(argv)
            err = capsys.readouterr().err
            _assert_refused(rc, err, key, argv)
            if key in ("<file>", "not UTF-8", "not valid TOML"):
                assert Path(path).name in err, err  # the message names the file
            assert not out.exists()


@pytest.mark.parametrize("argv,key", [
    (["run", "single_link_rig", "--set", "controllers[0].dt=100.0"], "controllers[0].dt"),
    (["run", "monte_carlo", "--set", "robustness.spread=1e308", "--set", "robustness.samples=2"],
     "robustness.spread"),
])
def test_a_few_through_a_subprocess(argv, key, tmp_path):
    out = tmp_path / "D"
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    proc = subprocess.run([sys.executable, "-m", "flexctrl.cli", *argv, "--out", str(out)], capture_output=True,
                          text=True, env=env, timeout=120)
    _assert_refused(proc.returncode, proc.stderr, key, argv)
    assert not out.exists()
