"""Generate the identification example data from a truth simulation (run once; the outputs are committed).

Truth: the bundled two-link design arm (designs/two_link.toml) with joint stiffnesses 160 and
120 N m/rad instead of the design's 200 and 100, and modal damping 1.5 % instead of 1 %.

* ``two_link_frequencies.toml``: the first four free-rotor natural frequencies of the coupled arm at
  (0, 0) rad and the first two clamped-shaft frequencies of link 2, from a 10-mode-per-link truth
  model, with seeded Gaussian noise of 0.5 % (the stated std);
* ``two_link_record.csv``: 10 s at 500 Hz of random torques (white, 0.05 N m rms on joint 1,
  0.02 on joint 2, held over each sample) and the hub angles of the linear truth plant (4 modes per
  link, zero-order hold), with 2e-5 rad of encoder noise.

Usage: ``python examples/data/make_identification_data.py [OUTDIR]`` (default: this folder).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import scipy.linalg

from flexctrl.design.loader import load_design
from flexctrl.identification.link import link_frequency
from flexctrl.identification.unknowns import arm_with
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness.truth import TruthPlants

TRUTH = {"joint_stiffness1": 160.0, "joint_stiffness2": 120.0, "damping_ratio1": 0.015, "damping_ratio2": 0.015}


def main(out: Path) -> None:
    from importlib import resources

    design = load_design(Path(str(resources.files("flexctrl").joinpath("designs", "two_link.toml"))))
    truth = arm_with(design.arm, tuple(TRUTH), tuple(TRUTH.values()))
    rng = np.random.default_rng(20260615)
    # frequencies
    cm = coupled_model(truth, (0.0, 0.0), n_modes=10)
    lam = scipy.linalg.eigh(cm.K, cm.M, eigvals_only=True)[2:6]
    rows = [(f"{np.sqrt(v) / (2 * np.pi):.5f}", "coupled", k + 1) for k, v in enumerate(lam)]
    rows += [(f"{link_frequency(truth, 2, m)[0]:.5f}", "link2", m) for m in (1, 2)]
    lines = ["# Measured natural frequencies of the two-link arm (synthetic: a truth simulation with 0.5 % noise,",
             "# examples/data/make_identification_data.py). Read by `flexctrl identify` and examples/06.",
             "[model]", "design = \"two_link\"", "unknowns = [\"joint_stiffness1\", \"joint_stiffness2\"]", ""]
    for f, kind, mode in rows:
        f_noisy = float(f) * (1 + 0.005 * rng.standard_normal())
        lines += ["[[frequency]]", f"hz = {f_noisy:.5f}", f"std_hz = {0.005 * float(f):.5f}"]
        if kind == "coupled":
            lines += [f"mode = {mode}", "configuration = [0.0, 0.0]", "rotors = \"free\"", ""]
        else:
            lines += [f"mode = {mode}", "link = 2", ""]
    (out / "two_link_frequencies.toml").write_text("\n".join(lines))
    # record
    fs, T = 500.0, 10.0
    n = int(T * fs)
    plants = TruthPlants(truth, (0.0, 0.0), n_modes=4)
    Ad, Bd, C = plants.discrete({0: TRUTH["joint_stiffness1"], 1: TRUTH["joint_stiffness2"]}, 1 / fs)
    rows_y = [plants.output_names.index(s) for s in ("theta1", "theta2")]
    u = rng.standard_normal((n, 2)) * [0.05, 0.02]
    x = np.zeros(Ad.shape[0])
    y = np.empty((n, 2))
    for k in range(n):
        y[k] = C[rows_y] @ x
        x = Ad @ x + Bd @ u[k]
    y += 2e-5 * rng.standard_normal(y.shape)
    t = np.arange(n) / fs
    table = np.column_stack([t, u, y])
    header = "t,tau1,tau2,theta1,theta2"
    np.savetxt(out / "two_link_record.csv", table, delimiter=",", header=header, comments="",
               fmt=["%.4f", "%.6e", "%.6e", "%.6e", "%.6e"])


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent)
