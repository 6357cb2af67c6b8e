"""The project's set-up contract: README quick start, .ci/run, and the flexctrl command."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from flexctrl.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _quick_start():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"## Quick start\s*\n\s*```sh\n(.*?)```", text, re.S)
    assert m, "README needs a fenced sh block right under '## Quick start'"
    return [line for line in m.group(1).splitlines() if line.strip()]


def test_readme_has_exactly_two_commands_and_ci_runs_the_second():
    lines = _quick_start()
    assert len(lines) == 2
    assert "flexctrl" in lines[0] and "pytest" in lines[1]
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert lines[1] in ci, ".ci/run must run the README's test command verbatim"


@pytest.mark.parametrize("sub", [[], ["modes"], ["seed-figures"]])
def test_help_on_every_sub_command(sub):
    out = subprocess.run([sys.executable, "-m", "flexctrl.cli", *sub, "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "usage: flexctrl" in out.stdout


def test_modes_command_writes_table_and_plot(tmp_path, capsys):
    assert main(["modes", "--out", str(tmp_path), "--n-modes", "4"]) == 0
    text = capsys.readouterr().out
    assert "alpha" in text and "omega [rad/s]" in text
    assert (tmp_path / "modes.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = [r for r in (tmp_path / "modes.txt").read_text().splitlines() if re.match(r"\s+\d+\s", r)]
    assert len(rows) == 4


def test_seed_figures_command(tmp_path):
    assert main(["seed-figures", "--out", str(tmp_path), "--figures", "2", "10", "--n-K", "30", "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed_figure_02.png", "seed_figure_10.png"]


def test_bad_input_exits_2_without_output(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[link]\nlength = -1.0\nflexural_rigidity = 1.0\nlinear_density = 1.0\n"
                   "joint_stiffness = 1.0\nhub_inertia = 1.0\n")
    out = tmp_path / "out"
    assert main(["modes", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "length" in err and "Traceback" not in err
    assert not out.exists()
    assert main(["seed-figures", "--figures", "12", "--out", str(out)]) == 2
    assert not out.exists()


# the public names the issues make a contract of, with the object each must be
CONTRACT_NAMES = {
    "wave_numbers": "flexctrl.modal.roots", "mode_shapes": "flexctrl.modal.shapes",
    "link_model": "flexctrl.models.link", "coupled_model": "flexctrl.models.linearize",
    "arm_dynamics": "flexctrl.models.arm", "Arm": "flexctrl.params", "Link": "flexctrl.params",
    "Payload": "flexctrl.params", "input_shaper": "flexctrl.controllers.shaping",
    "simulate": "flexctrl.simulation", "closed_loop": "flexctrl.robustness.closed_loop",
    "stability_interval": "flexctrl.robustness.interval", "linear_mpc": "flexctrl.controllers.mpc",
    "nonlinear_mpc": "flexctrl.controllers.nmpc", "run_design": "flexctrl.report",
    "metrics": "flexctrl.performance", "loop_analysis": "flexctrl.robustness.loop_analysis",
    "robust_tune": "flexctrl.robustness.tuning", "worst_case": "flexctrl.robustness.uncertain_analysis",
    "robust_stability_margin": "flexctrl.robustness.uncertain_analysis", "Uncertainty": "flexctrl.robustness.uncertainty",
    "identify_stiffness": "flexctrl.identification.fit", "frequency_response_estimate": "flexctrl.identification.frf",
    "modal_peaks": "flexctrl.identification.frf",
}


def test_metrics_stays_the_function_after_the_simulation_module_loads():
    """A submodule named like a top-level function would replace it on first import (issue 10's contract)."""
    code = "import flexctrl, flexctrl.simulation; assert callable(flexctrl.metrics), flexctrl.metrics"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", sorted(CONTRACT_NAMES))
def test_contract_names_at_the_top_level(name):
    import importlib

    import flexctrl

    obj = getattr(flexctrl, name)
    assert obj is getattr(importlib.import_module(CONTRACT_NAMES[name]), name)
    assert callable(obj) and name in flexctrl.__all__ and name in dir(flexctrl)


def test_every_lazy_name_resolves_and_unknown_names_fail():
    import flexctrl

    for name in flexctrl.__all__:
        assert getattr(flexctrl, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'simulat'; did you mean 'simulate'"):
        flexctrl.simulat  # noqa: B018


def test_import_flexctrl_loads_no_numerical_back_end():
    """`import flexctrl` (and so the CLI's start) must not pull in numba, CasADi or python-control."""
    code = ("import sys, flexctrl, flexctrl.cli; "
            "print(sorted(m for m in ('numba', 'casadi', 'control', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("package", ["flexctrl", "flexctrl.models"])
def test_static_imports_list_every_lazy_name(package):
    """The TYPE_CHECKING imports (for IDEs and the API docs) must name exactly the lazy exports."""
    import ast
    import importlib

    mod = importlib.import_module(package)
    tree = ast.parse(Path(mod.__file__).read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    static = {a.name for n in block.body if isinstance(n, ast.ImportFrom) for a in n.names}
    lazy = set(mod.__all__) - {"InadmissibleTipBodyError", "InadmissibleTipBodyWarning", "NotCertifiedWarning",
                                "ParameterError", "SolverError"}
    assert static == lazy
