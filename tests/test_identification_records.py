"""Identification from records: FRF estimate, modal peaks, output-error fit, and the CLI."""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
from arms import two_link_arm

from flexctrl.cli import main
from flexctrl.errors import ParameterError
from flexctrl.identification.frf import frequency_response_estimate, modal_peaks
from flexctrl.identification.output_error import output_error_fit
from flexctrl.robustness.truth import with_joint_stiffness
from flexctrl.identification.unknowns import arm_with
from flexctrl.robustness.truth import TruthPlants

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
MODES = ((6.0, 0.02), (23.0, 0.01))  # (f [Hz], zeta)


def _two_mode_record(seed, fs=200.0, T=300.0, noise=0.05):
    """White torque through a known two-mode system (ZOH-sampled), output noise; an independent model."""
    sys_c = sum(control.tf([(2 * np.pi * f) ** 2], [1, 2 * z * 2 * np.pi * f, (2 * np.pi * f) ** 2]) for f, z in MODES)
    sys_d = control.c2d(control.ss(sys_c), 1 / fs)
    rng = np.random.default_rng(seed)
    n = int(T * fs)
    t = np.arange(n) / fs
    u = rng.standard_normal(n)
    y = control.forced_response(sys_d, T=t, U=u).outputs
    return t, u, y + noise * np.std(y) * rng.standard_normal(n), sys_d


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_modal_peaks_recover_a_known_transfer_function_within_the_stated_uncertainty(seed):
    t, u, y, _ = _two_mode_record(seed)
    frf = frequency_response_estimate(t, u, y, resolution_hz=0.05)
    peaks = modal_peaks(frf, n_peaks=2)
    f_true = np.array([m[0] for m in MODES])
    z_true = np.array([m[1] for m in MODES])
    # the discrete system's poles are exp(lambda dt) of the continuous ones: same f and zeta
    assert np.all(np.abs(peaks.frequency_hz - f_true) < 3 * peaks.frequency_std_hz)
    assert np.all(np.abs(peaks.damping_ratio - z_true) < 3 * peaks.damping_std)
    assert np.all(peaks.damping_std < 0.1 * z_true)  # and the uncertainty is informative


def test_h1_estimate_matches_the_exact_frequency_response_within_its_std():
    t, u, y, sys_d = _two_mode_record(7, T=200.0)
    frf = frequency_response_estimate(t, u, y, resolution_hz=0.2)
    z = np.exp(2j * np.pi * frf.frequency_hz / 200.0)
    exact = np.array([complex(sys_d(zk)) for zk in z])
    err = np.abs(frf.response[:, 0] - exact) / (np.sqrt(2) * frf.std[:, 0])
    good = frf.coherence[:, 0] > 0.5
    assert np.mean(err[good] < 3.0) > 0.95


def test_record_too_short_for_the_resolution():
    t = np.arange(100) / 100.0
    with pytest.raises(ParameterError, match="too short for the requested resolution"):
        frequency_response_estimate(t, np.ones(100), np.ones(100), resolution_hz=0.1)


def test_output_error_fit_recovers_stiffness_and_damping_from_a_truth_record():
    design = two_link_arm(damping_ratio=0.01)
    names = ("joint_stiffness1", "joint_stiffness2", "damping_ratio1", "damping_ratio2")
    truth = arm_with(design, names, [160.0, 120.0, 0.02, 0.015])
    fs, n = 500.0, 1500
    plants = TruthPlants(truth, (0.0, 0.0), n_modes=2)  # the fit's model order: no model error
    Ad, Bd, C = plants.discrete({0: 160.0, 1: 120.0}, 1 / fs)
    rows = [plants.output_names.index(s) for s in ("theta1", "theta2")]
    rng = np.random.default_rng(3)
    u = rng.standard_normal((n, 2)) * [0.05, 0.02]
    x, y = np.zeros(Ad.shape[0]), np.empty((n, 2))
    for k in range(n):
        y[k] = C[rows] @ x
        x = Ad @ x + Bd @ u[k]
    y += 1e-5 * rng.standard_normal(y.shape)
    fit = output_error_fit(design, np.arange(n) / fs, u, y, outputs=("theta1", "theta2"), n_modes=2)
    truth_v = np.array([160.0, 120.0, 0.02, 0.015])
    assert np.all((fit.interval[:, 0] <= truth_v) & (truth_v <= fit.interval[:, 1])), (fit.estimate, fit.interval)
    assert fit.estimate[:2] == pytest.approx([160.0, 120.0], rel=2e-3)
    assert fit.noise_std == pytest.approx([1e-5, 1e-5], rel=0.1)  # residuals are the noise: the model fits


def _cli(args):
    return main([str(a) for a in args])


def test_cli_identify_frequencies_writes_report_and_design(tmp_path):
    out = tmp_path / "out"
    assert _cli(["identify", DATA / "two_link_frequencies.toml", "--out", out, "--quiet"]) == 0
    assert {p.name for p in out.iterdir()} == {"report.md", "fit.png", "identification.json", "design.toml"}
    text = (out / "design.toml").read_text()
    assert "identified (flexctrl identify): 95 % interval" in text
    from flexctrl.design.loader import load_design
    arm = load_design(out / "design.toml").arm
    assert 140.0 < arm.links[0].joint_stiffness < 180.0  # the truth that generated the data is 160


@pytest.mark.parametrize("name, content, reason", [
    ("few.toml", '[model]\nunknowns = ["joint_stiffness1", "joint_stiffness2"]\n[[frequency]]\nhz = 3.8\n'
                 'std_hz = 0.02\nmode = 1\nlink = 2\n', "too few frequencies"),
    ("nan.toml", "[[frequency]]\nhz = nan\nstd_hz = 0.02\nmode = 1\nlink = 2\n", "finite"),
    ("short.csv", "t,tau1,tau2,theta1,theta2\n" + "".join(f"{k / 500},0.1,0.0,0.0,0.0\n" for k in range(50)),
     "too short"),
    ("cols.csv", "t,torque,theta1\n" + "".join(f"{k / 500},0.1,0.0\n" for k in range(50)), "missing columns"),
])
def test_cli_bad_data_exits_2_and_writes_nothing(tmp_path, capsys, name, content, reason):
    data = tmp_path / name
    data.write_text(content)
    out = tmp_path / "out"
    assert _cli(["identify", data, "--out", out]) == 2
    assert reason in capsys.readouterr().err
    assert not out.exists()


def test_identify_says_whether_each_design_controller_is_stable_over_the_identified_interval(tmp_path):
    """The verdicts of the report agree with the spectral radius of each loop at the interval's ends,
    computed here from the truth plants and the closed-loop matrix (no stability_interval)."""
    import json as _json

    from flexctrl.design import load_design
    from flexctrl.identification.report import run_identify
    from flexctrl.identification.stability import stable_over
    from flexctrl.models.linearize import coupled_model
    from flexctrl.report import build_controller
    from flexctrl.robustness.closed_loop import closed_loop

    data = Path(__file__).resolve().parents[1] / "examples" / "data" / "two_link_frequencies.toml"
    summary = run_identify(data, tmp_path / "out", design="two_link")
    verdicts = summary["controllers_over_identified_interval"]
    assert {v["controller"] for v in verdicts} == {"PD", "LQI", "MPC"}  # shaped entries share a loop
    report = (tmp_path / "out" / "report.md").read_text()
    assert "the feedback loop of PD" in report
    d = load_design(Path(__file__).resolve().parents[1] / "designs" / "two_link.toml")
    model = coupled_model(d.arm, d.configuration, n_modes=d.design_modes, lumping=d.lumping)
    spec = next(s for s in d.controllers if s.name == "LQI")
    lqi = build_controller(spec, model, 2, d.torque_limit)
    v = next(v for v in verdicts if v["controller"] == "LQI" and v["joint"] == 1)
    for sigma in v["identified"]:
        arm = with_joint_stiffness(d.arm, {0: sigma})
        truth = coupled_model(arm, d.configuration, n_modes=d.truth_modes, lumping=d.lumping)
        assert max(abs(closed_loop(lqi, truth).poles())) < 1  # boundary near 112 N m/rad, below the interval
    assert v["stable"] is True
    _json.dumps(verdicts)
    # the mapping form gives the same verdict, and an interval reaching below the boundary is not stable
    same = stable_over({1: tuple(v["identified"])}, lqi, d.arm, n_modes_truth=d.truth_modes,
                       configuration=d.configuration)
    assert same[0].stable
    soft = coupled_model(with_joint_stiffness(d.arm, {0: 60.0}), d.configuration, n_modes=d.truth_modes,
                         lumping=d.lumping)
    assert max(abs(closed_loop(lqi, soft).poles())) > 1  # so an interval reaching 60 N m/rad is not stable
    low = stable_over({1: (60.0, 170.0)}, lqi, d.arm, n_modes_truth=d.truth_modes, configuration=d.configuration)
    assert not low[0].stable and "NOT stable" in low[0].statement
