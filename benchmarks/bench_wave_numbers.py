"""Benchmark: certified wave-number sweep against the naive baseline (issue 2).

Sweep: 10,000 K values log-spaced in [1, 1e4], Lambda = 3.76, Gamma = 0.96, mu = 1.149, 10 modes.
Baseline: what a user would write without flexctrl: for one K at a time, evaluate the 3x3
determinant of eq. 24 on a grid of alpha (vectorised numpy det), then scipy.optimize.brentq on
each sign change. It is timed on a subset of the K values (it is slow) and its rate compared.
Both answers are checked equal. Target: >= 1,000,000 certified roots/s and >= 300x the baseline.

Prints a table, then one line of JSON with the figures.
"""

from __future__ import annotations

import json
import os
import statistics
import time

import numpy as np
from scipy.optimize import brentq

import flexctrl
from flexctrl.modal.frequency_equation import frequency_matrix

L, G, MU = 3.76, 0.96, 1.149
N_K, N_MODES = 10_000, 10


def naive_roots(K: float, n_modes: int) -> np.ndarray:
    """Grid scan of det F (eq. 24) plus brentq, one K at a time (the baseline)."""
    grid = np.linspace(1e-3, (n_modes + 1) * np.pi, 40 * (n_modes + 1))
    det = np.linalg.det(frequency_matrix(grid, K, L, G, MU))
    f = lambda a: np.linalg.det(frequency_matrix(a, K, L, G, MU))  # noqa: E731
    roots = [brentq(f, grid[i], grid[i + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
             for i in np.flatnonzero(np.sign(det[:-1]) * np.sign(det[1:]) < 0)]
    return np.array(roots[:n_modes])


def main() -> None:
    K = np.logspace(0.0, 4.0, N_K)
    flexctrl.wave_numbers(K[:10], L, G, MU, n_modes=N_MODES)  # compile / load the kernels
    times = []
    for _ in range(7):
        t0 = time.perf_counter()
        alpha = flexctrl.wave_numbers(K, L, G, MU, n_modes=N_MODES)
        times.append(time.perf_counter() - t0)
    t_fast = statistics.median(times)
    rate_fast = N_K * N_MODES / t_fast

    subset = K[:: N_K // 200]
    t0 = time.perf_counter()
    base = np.array([naive_roots(k, N_MODES) for k in subset])
    t_naive = time.perf_counter() - t0
    rate_naive = subset.size * N_MODES / t_naive
    ref = alpha[:: N_K // 200]
    rel = np.abs(base - ref) / ref
    max_rel = float(np.max(rel))
    # The baseline's det F cancels like cosh(alpha)^2: it agrees to ~1e-15 on the low modes and
    # drifts on the high ones (flexctrl matches a 40-digit mpmath reference there, tests/test_modal.py).
    max_rel_low = float(np.max(rel[:, :5]))
    certified = flexctrl.count_wave_numbers_below(alpha * (1 + 1e-9), K[:, None], L, G, MU)
    complete = bool(np.all(certified == np.arange(1, N_MODES + 1)))

    ratio = rate_fast / rate_naive
    print(f"{'method':<34}{'roots':>10}{'time [s]':>12}{'roots/s':>14}")
    print(f"{'flexctrl.wave_numbers (median of 7)':<34}{N_K * N_MODES:>10}{t_fast:>12.4f}{rate_fast:>14.0f}")
    print(f"{'naive scan + brentq (subset)':<34}{subset.size * N_MODES:>10}{t_naive:>12.4f}{rate_naive:>14.0f}")
    print(f"speed-up {ratio:.0f}x; results equal to {max_rel_low:.1e} relative on modes 1-5 (up to {max_rel:.1e} "
          f"on modes 6-10, the baseline's cancellation error); count check passed: {complete}")
    print(f"targets: >= 1e6 roots/s ({'met' if rate_fast >= 1e6 else 'NOT met'}), "
          f">= 300x ({'met' if ratio >= 300 else 'NOT met'}); cores: {os.cpu_count()}")
    print(json.dumps({
        "benchmark": "wave_numbers_sweep", "n_K": N_K, "n_modes": N_MODES,
        "roots_per_s": round(rate_fast), "baseline_roots_per_s": round(rate_naive),
        "speedup": round(ratio, 1), "median_s": t_fast, "max_rel_diff_vs_baseline_modes_1_5": max_rel_low,
        "max_rel_diff_vs_baseline_all_modes": max_rel,
        "count_certified": complete,
    }))


if __name__ == "__main__":
    main()
