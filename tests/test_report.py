"""The report package (issues 10, 11, 13): findings on constructed data, margins tables, shaper
targets and flags, the package split, and a short end-to-end run of the bundled two-link design."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flexctrl.report import findings as fd
from flexctrl.report import markdown, shapers

SRC = str(Path(__file__).resolve().parents[1] / "src")


# ------------------------------------------------------------------------------------------------
# findings on a constructed study whose answer is known
# ------------------------------------------------------------------------------------------------

def _study():
    runs = [fd.RunFigures(name="A", loop="A", settling_time=1.0, residual_vibration=5e-3, ee_error=1e-3,
                          peak_torque=4.0),
            fd.RunFigures(name="A + ZV", loop="A", settling_time=1.5, residual_vibration=1e-4, ee_error=2e-3,
                          peak_torque=2.0),
            fd.RunFigures(name="B", loop="B", settling_time=3.0, residual_vibration=2e-3, ee_error=1e-4,
                          peak_torque=1.0),
            fd.RunFigures(name="C", loop=None, diverged=True)]
    loops = [fd.LoopFigures(name="A", entries=("A", "A + ZV"), disk_margin=0.2, gain_margins_db=(12.0, 4.0),
                            phase_margins_deg=(50.0, 25.0), nominal=100.0, interval=(60.0, 400.0),
                            search_range=(0.1, 1e5), interval_doubled=(61.0, 200.0)),
             fd.LoopFigures(name="B", entries=("B",), disk_margin=0.7, gain_margins_db=(10.0, 9.0),
                            phase_margins_deg=(60.0, 45.0), nominal=100.0, interval=(10.0, None),
                            search_range=(0.1, 1e5), interval_doubled=(10.2, None))]
    return runs, loops


def test_findings_pick_the_known_best_per_criterion():
    runs, loops = _study()
    f = fd.findings(runs, loops, modes=(3, 3), doubled_modes=(6, 6))
    best = {b.criterion: b.names for b in f.best}
    # by construction: A settles first, its shaped variant vibrates least, B has the smallest
    # end-effector error and torque, B's interval (10..1e5, 4 decades) beats A's (60..400) and B's
    # disk margin 0.7 beats 0.2; the diverged C takes part in nothing
    assert best == {"settling_time": ("A",), "residual_vibration": ("A + ZV",), "ee_error": ("B",),
                    "peak_torque": ("B",), "interval": ("B",), "disk_margin": ("B",)}
    text = {b.criterion: b.text for b in f.best}
    # A's worst other criterion is its residual vibration, 50 x that of A + ZV (its ee error is 10 x,
    # torque 4 x, interval 4.9 x narrower, disk margin 3.5 x smaller): that is its trade-off
    assert "A (smallest, 1 s); trade-off: its residual vibration peak is 5 mm against 0.1 mm for A + ZV" \
        in text["settling_time"]
    # B is best everywhere except settling (3 s against 1 s) and residual vibration (2 mm against 0.1 mm)
    assert "residual vibration peak is 2 mm against 0.1 mm for A + ZV" in text["ee_error"]
    assert "at least" in text["interval"]  # B's upper end is beyond the searched range


def test_findings_warn_on_fragile_loops_and_diverged_runs():
    runs, loops = _study()
    w = fd.findings(runs, loops).warnings
    joined = "\n".join(w)
    assert "C: the closed-loop run **diverged**" in joined
    assert "A (also A + ZV): disk margin 0.2 < 0.3" in joined
    assert "joint 2 gain margin 4 dB" in joined and "joint 1 gain margin" not in joined
    assert "joint 2 phase margin 25 deg" in joined
    assert "lower end 60 N m/rad is within 50 %" in joined  # 60 >= 0.5 x 100
    assert "upper end 400" not in joined  # 400 > 1.5 x 100
    assert not any(line.startswith("B") for line in w)  # B is robust on every count


def test_convergence_flags_the_interval_end_that_moves():
    runs, loops = _study()
    conv = fd.findings(runs, loops, modes=(3, 3), doubled_modes=(6, 6)).convergence
    # A's upper end moves 400 -> 200 (-50 %), its lower end 60 -> 61 (+1.7 %); B moves 2 % only
    assert any(c.startswith("A: upper end 400 -> 200") and "lower end" not in c for c in conv)
    assert any("of B move by at most 5 %" in c for c in conv)
    unstable = [loops[0], fd.LoopFigures(**{**loops[1].__dict__, "interval_doubled": fd.UNSTABLE})]
    conv = fd.findings(runs, unstable, modes=(3, 3), doubled_modes=(6, 6)).convergence
    assert any("B: **unstable at the nominal with [6, 6] modes" in c for c in conv)
    assert any("widest stability interval, B's" in c for c in conv)


def test_no_trade_off_when_best_everywhere():
    runs = [fd.RunFigures(name="X", settling_time=1.0, residual_vibration=1e-3, ee_error=1e-3, peak_torque=1.0),
            fd.RunFigures(name="Y", settling_time=2.0, residual_vibration=2e-3, ee_error=2e-3, peak_torque=2.0)]
    f = fd.findings(runs, [])
    assert all(b.names == ("X",) and "no trade-off" in b.text for b in f.best)
    assert len(f.best) == 4  # no loop criteria without loops


# ------------------------------------------------------------------------------------------------
# margins table: an unstable loop shows "unstable", never a number
# ------------------------------------------------------------------------------------------------

def _analysis(stable: bool):
    nan2 = np.full(2, math.nan)
    return SimpleNamespace(n_inputs=2, stable=stable, dt=0.01, delay=1, spectral_abscissa=0.5 if not stable else -1.0,
                           gain_margin_lower_db=nan2 if not stable else np.array([-math.inf, -8.0]),
                           phase_crossover_lower_hz=nan2 if not stable else np.array([math.nan, 0.3]),
                           gain_margin_upper_db=nan2 if not stable else np.array([12.0, math.inf]),
                           phase_crossover_upper_hz=nan2 if not stable else np.array([5.0, math.nan]),
                           phase_margin_deg=nan2 if not stable else np.array([45.0, 60.0]),
                           gain_crossover_hz=nan2 if not stable else np.array([1.0, 2.0]),
                           loop_disk_margin=nan2 if not stable else np.array([0.6, 0.5]),
                           loop_disk_gain_margin_db=nan2 if not stable else np.array([5.6, 4.6]),
                           loop_disk_phase_margin_deg=nan2 if not stable else np.array([33.4, 28.1]),
                           disk_margin=math.nan if not stable else 0.45, disk_gain_margin_db=4.1,
                           disk_phase_margin_deg=25.4, disk_margin_hz=3.0, sensitivity_peak=2.0,
                           sensitivity_peak_hz=3.0, complementary_sensitivity_peak=1.5,
                           complementary_sensitivity_peak_hz=2.5, least_damping=0.05)


def _margins_md(analysis):
    lp = SimpleNamespace(label="K", analysis=analysis, delay=1, entries=("K",), mpc=False)
    report = SimpleNamespace(loops=(lp,), design=SimpleNamespace(truth_modes=(3, 3)))
    return "\n".join(markdown.margins(report))


def test_margins_table_marks_unstable_loops():
    text = _margins_md(_analysis(False))
    rows = [ln for ln in text.splitlines() if ln.startswith("| 1 |") or ln.startswith("| 2 |")]
    assert len(rows) == 2 and all(r.count("unstable") == 4 for r in rows)
    assert "**Unstable**" in text and "dB" not in "".join(rows) and "Multivariable" not in text
    assert "delay 1 sample" in text and "computation delay" in text


def test_margins_table_of_a_stable_loop():
    text = _margins_md(_analysis(True))
    row1 = next(ln for ln in text.splitlines() if ln.startswith("| 1 |"))
    row2 = next(ln for ln in text.splitlines() if ln.startswith("| 2 |"))
    assert "none" in row1.split("|")[2] and "+12 dB at 5 Hz" in row1 and "45 deg at 1 Hz" in row1
    assert "-8 dB at 0.3 Hz" in row2 and row2.split("|")[3].strip() == "none"
    assert "Multivariable disk margin 0.45" in text and "Ms = 2 at 3 Hz" in text


# ------------------------------------------------------------------------------------------------
# shaper targets from the residual vibration, and the flag
# ------------------------------------------------------------------------------------------------

def _lorentz_fraction(f0, T, a, b):
    """Fraction of the energy of exp(-t/T) sin(2 pi f0 t) between a and b Hz: its spectrum near f0 is
    the Lorentzian 1 / ((1/T)^2 + (2 pi (f - f0))^2), whose integral is an arctangent (closed form)."""
    return (math.atan(2 * math.pi * T * (b - f0)) - math.atan(2 * math.pi * T * (a - f0))) / math.pi


def test_energy_shares_find_the_mode_that_carries_the_residual():
    T = 2.0
    t = np.arange(0.0, 16.0, 1e-3)
    # 2 Hz with 10x the amplitude of 15 Hz, same decay: energies 100 : 1 (a^2 T / 4 each)
    x = 10.0 * np.exp(-t / T) * np.sin(2 * math.pi * 2.0 * t) + np.exp(-t / T) * np.sin(2 * math.pi * 15.0 * t)
    shares, mean_square = shapers.mode_energy_shares(t, x, np.array([2.0, 6.0, 15.0]))
    # the documented bands: nearest in log frequency, at most a factor 1.5 from the mode
    bands = [(2.0 / 1.5, 3.0), (4.0, 9.0), (10.0, 22.5)]
    expected = [(100 * _lorentz_fraction(2.0, T, a, b) + _lorentz_fraction(15.0, T, a, b)) / 101 for a, b in bands]
    np.testing.assert_allclose(shares, expected, atol=0.01)
    assert shares[0] > 0.9 and shares[2] < 0.02
    assert mean_square * t[-1] == pytest.approx(101 * T / 4, rel=0.02)  # Parseval: energy = mean square x time
    light = np.array([True, True, True])
    assert shapers.select_residual_modes(shares, light).tolist() == [0]
    # the heavy mode is excluded from the candidates: the largest light one is taken
    assert shapers.select_residual_modes(shares, np.array([False, True, True])).tolist() == [2]
    assert shapers.select_residual_modes(np.full(3, np.nan), light).tolist() == [0, 1, 2]


def _modes(targeted, share):
    n = len(share)
    return shapers.ShaperModes(number=tuple(range(1, n + 1)), omega=(1.0,) * n, zeta=(0.05,) * n,
                               damped_hz=(0.16,) * n, share=tuple(share), light=(True,) * n, targeted=tuple(targeted))


def test_shaper_flag_on_targets_that_do_not_vibrate():
    ok = _modes([True, False], [0.9, 0.05])
    assert shapers.shaper_flags(ok, unshaped_peak=1e-2, shaped_peak=1e-3) == ()
    wrong = _modes([False, True], [0.9, 0.05])
    flags = shapers.shaper_flags(wrong, unshaped_peak=1e-2, shaped_peak=9.5e-3)
    assert any("hold only 5 %" in f for f in flags)
    assert any("leaves out mode(s) [1]" in f for f in flags)
    assert any("does not reduce" in f for f in flags)
    # energy outside every mode's band (drift, modes the design model lacks) is not held against the targets
    dominant = _modes([True, False], [0.38, 0.01])
    assert shapers.shaper_flags(dominant, unshaped_peak=1e-2, shaped_peak=1e-3) == ()


def test_shaper_section_lists_targets_and_flags():
    s = shapers.ShaperReport(kind="zv", selection="explicit", max_damping=0.3,
                             modes=_modes([False, True], [0.9, 0.05]), duration=0.25, n_impulses=2,
                             times=(0.0, 0.25), amplitudes=(0.5, 0.5), unshaped_peak=1e-2, unshaped_rms=3e-3,
                             shaped_peak=9.5e-3, shaped_rms=2.9e-3,
                             flags=shapers.shaper_flags(_modes([False, True], [0.9, 0.05]), unshaped_peak=1e-2,
                                                        shaped_peak=9.5e-3))
    run = SimpleNamespace(spec=SimpleNamespace(name="P + ZV"), shaper=s)
    text = "\n".join(markdown.shapers(SimpleNamespace(runs=(run,))))
    assert "### P + ZV: ZV shaper on modes [2]" in text
    assert "2 impulses over 0.25 s" in text and "`shaper_modes = [2]`" in text
    assert "| unshaped loop | 10 | 3 |" in text and "| P + ZV | 9.5 | 2.9 |" in text
    assert "**Flagged:**" in text


# ------------------------------------------------------------------------------------------------
# the package split keeps its import paths
# ------------------------------------------------------------------------------------------------

def test_package_keeps_its_public_names():
    import flexctrl
    import flexctrl.design.builders
    import flexctrl.report

    assert flexctrl.report.build_controller is flexctrl.design.builders.build_controller
    assert flexctrl.run_design is flexctrl.report.run_design
    from flexctrl.report import build_controller, run_design  # noqa: F401


def test_report_modules_stay_small():
    root = Path(SRC) / "flexctrl" / "report"
    for p in root.glob("*.py"):
        assert len(p.read_text().splitlines()) <= 500, p.name


def test_doubled_modes_respect_the_state_limit():
    from flexctrl.report.loops import doubled_modes

    assert doubled_modes(2, (3, 3)) == (6, 6)
    # 2 (n + sum m) <= 40 with n = 2: sum m <= 18, from (12, 12) the larger counts come down first
    m = doubled_modes(2, (6, 6), states=40)
    assert sum(m) == 18 and all(k >= 6 for k in m)
    assert doubled_modes(1, (5,), states=10) == (5,)


# ------------------------------------------------------------------------------------------------
# end to end: the bundled two-link design, shortened
# ------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_two_link_report_end_to_end(tmp_path):
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "flexctrl.cli", "run", "two_link", "--out", str(out), "--quiet",
           "--set", "maneuver.t_final=2.5", "--set", "robustness.samples=3"]
    env = {**__import__("os").environ, "PYTHONPATH": SRC, "MPLBACKEND": "Agg"}
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    text = (out / "report.md").read_text()
    heads = [ln for ln in text.splitlines() if ln.startswith("## ")]
    assert heads[0] == "## Findings"
    assert heads.index("## Input shapers") < heads.index("## Loop margins") < \
        heads.index("## Robustness against the joint stiffness")
    assert "Design file: `two_link (bundled)`" in text
    for png in out.glob("*.png"):
        assert f"]({png.name})" in text
    s = json.loads((out / "summary.json").read_text())
    assert [m["controller"] for m in s["margins"]] == ["PD", "LQI", "MPC (unconstrained)"]
    assert all(i["joint"] == 1 for i in s["robustness"]["intervals"])
    assert s["robustness"]["doubled_modes"] == [6, 6]
    for c in s["controllers"]:
        if c["shaper"] is not None:  # the bundled shapers reduce their loop's residual vibration
            rv = c["shaper"]["residual_vibration"]
            assert rv["shaped_peak"] < 0.5 * rv["unshaped_peak"], c["name"]
            assert c["shaper"]["flags"] == []


# ------------------------------------------------------------------------------------------------
# shaper_modes in design files: bad input names its key path
# ------------------------------------------------------------------------------------------------

def test_shaper_modes_key_is_checked_with_its_path():
    from flexctrl.design.feasibility import check_feasibility
    from flexctrl.design.loader import DesignError, load_design

    two = Path(SRC) / "flexctrl" / "designs" / "two_link.toml"
    for value, words in (("[0]", "expected >= 1"), ('"loudest"', "expected one of"),
                         ("[1, 1]", "distinct"), ("2.5", "expected one of")):
        with pytest.raises(DesignError) as e:
            load_design(two, overrides=[f"controllers[1].shaper_modes={value}"])
        assert any(p.path.startswith("controllers[1].shaper_modes") and words in p.message for p in e.value.problems)
    with pytest.raises(DesignError) as e:
        load_design(two, overrides=["controllers[0].shaper_modes=[1]"])  # PD has no shaper
    assert any(p.path == "controllers[0].shaper_modes" and "only with a shaper" in p.message for p in e.value.problems)
    d = load_design(two, overrides=["controllers[1].shaper_modes=[2, 99]"])
    problems = check_feasibility(d)
    assert any(p.path == "controllers[1].shaper_modes" and "[99] do not exist" in p.message for p in problems)
    assert not check_feasibility(load_design(two, overrides=["controllers[1].shaper_modes=[1, 2]"]))
