"""Benchmark: identification (src/flexctrl/identification).

1. Frequencies -> two joint stiffnesses, time per fit (median of 7, after one warm-up):
   * ``clamped``: the first two clamped-shaft modes of each link (4 frequencies);
   * ``coupled``: the first four free-rotor modes of the coupled arm at (0, 0) plus two clamped
     modes of link 2 (6 frequencies, 6 modes per link in the coupled model).
   Each with the full result (covariance, linearised intervals, the profile-likelihood check at
   their ends, identifiability). Baseline, in the same run: the same weighted least squares with
   scipy's finite-difference Jacobian ('2-point') instead of the exact one, estimate only (no
   intervals); and the exact-Jacobian estimate alone for a like-for-like figure. Target: < 50 ms
   per fit.
2. Output-error fit of a 10 s record at 500 Hz (examples/data/two_link_record.csv: two torques,
   two hub angles) for both stiffnesses and both damping ratios, 3 modes per link, on one core.
   Target: < 30 s.

Prints a table, then one line of JSON with the figures.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from importlib import resources
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402

from flexctrl.design.loader import load_design  # noqa: E402
from flexctrl.identification.data import load_identification_data  # noqa: E402
from flexctrl.identification.fit import _Problem, _to_p, _to_x, identify_stiffness  # noqa: E402
from flexctrl.identification.frequencies import ClampedLinkMode, MeasuredFrequency  # noqa: E402
from flexctrl.identification.link import link_frequency  # noqa: E402
from flexctrl.identification.model import FrequencyModel  # noqa: E402
from flexctrl.identification.output_error import output_error_fit  # noqa: E402
from flexctrl.identification.unknowns import arm_with  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
NAMES = ("joint_stiffness1", "joint_stiffness2")


def _median(fn, n=7):
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _baseline(arm, measured, jac="2-point"):
    """Same WLS, estimate only; finite-difference Jacobian (or ``jac="exact"``)."""
    model = FrequencyModel(arm, measured, NAMES, n_modes=6)
    f = np.array([m.frequency_hz for m in measured])
    s = np.array([m.std_hz for m in measured])
    prob = _Problem(model, f, s)
    x0 = _to_x(NAMES, [arm.links[0].joint_stiffness, arm.links[1].joint_stiffness])
    model.recentre(_to_p(NAMES, x0))
    x = x0
    for _ in range(8):
        res = scipy.optimize.least_squares(prob.residual, x, jac=prob.jacobian if jac == "exact" else jac, method="trf", x_scale="jac",
                                           ftol=1e-14, xtol=1e-14, gtol=1e-14)
        moved = np.max(np.abs(res.x - x))
        x = res.x
        if not model.has_coupled or moved < 1e-10:
            break
        model.recentre(_to_p(NAMES, x))
    return _to_p(NAMES, x)


def main() -> None:
    arm = load_design(Path(str(resources.files("flexctrl").joinpath("designs", "two_link.toml")))).arm
    truth = arm_with(arm, NAMES, [160.0, 120.0])
    clamped = [MeasuredFrequency(frequency_hz=link_frequency(truth, j, m)[0] * (1 + 0.003 * (-1) ** (j + m)),
                                 std_hz=0.005 * link_frequency(truth, j, m)[0], mode=ClampedLinkMode(link=j, mode=m))
               for j in (1, 2) for m in (1, 2)]
    coupled = list(load_identification_data(DATA / "two_link_frequencies.toml").measured)
    rows, figures = [], {}
    for label, meas in (("clamped", clamped), ("coupled", coupled)):
        t_exact = _median(lambda: identify_stiffness(arm, meas, n_modes=6))
        t_fd = _median(lambda: _baseline(arm, meas))
        t_only = _median(lambda: _baseline(arm, meas, jac="exact"))
        est = identify_stiffness(arm, meas, n_modes=6).estimate
        base = _baseline(arm, meas)
        rows.append((label, len(meas), t_exact, t_only, t_fd, float(np.max(np.abs(est - base) / est))))
        figures[f"fit_{label}_estimate_only_ms"] = round(1e3 * t_only, 2)
        figures[f"fit_{label}_ms"] = round(1e3 * t_exact, 2)
        figures[f"fit_{label}_fd_baseline_ms"] = round(1e3 * t_fd, 2)
    rec = np.loadtxt(DATA / "two_link_record.csv", delimiter=",", skiprows=1)
    t0 = time.perf_counter()
    fit = output_error_fit(arm, rec[:, 0], rec[:, 1:3], rec[:, 3:5], outputs=("theta1", "theta2"), n_modes=3)
    t_oe = time.perf_counter() - t0
    figures["output_error_10s_record_s"] = round(t_oe, 2)
    print(f"{'case':<8} {'freqs':>5} {'full result [ms]':>17} {'estimate only [ms]':>19} "
          f"{'baseline: FD Jacobian, estimate only [ms]':>42} {'rel. diff':>10}")
    for label, n, a, c, b, d in rows:
        print(f"{label:<8} {n:>5} {1e3 * a:>17.1f} {1e3 * c:>19.1f} {1e3 * b:>42.1f} {d:>10.1e}")
    print(f"output-error fit, 10 s record at 500 Hz, 4 unknowns, 3 modes/link: {t_oe:.1f} s "
          f"(estimates {', '.join(f'{v:.5g}' for v in fit.estimate)}; truth 160, 120, 0.015, 0.015)")
    print(json.dumps({"benchmark": "bench_identify", "baseline": "same WLS with finite-difference Jacobian",
                      **figures}))


if __name__ == "__main__":
    sys.exit(main())
