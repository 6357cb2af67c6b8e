"""Reproduce the seed paper's Figures 2-11 through the Python API.

Each figure plots the first or second dimensionless wave number of link 1 or link 2 against the
dimensionless joint stiffness K = sigma l / EI (eq. 9), K from 1 to 1e4, for two or three values of
one tip-body group (Lambda, Gamma or mu; eqs. 10-12). See docs/theory.md for the discussion of the
curves against the seed's text.

Usage::

    python examples/01_seed_figures.py [OUT_DIR]      # default: ./seed-figures

Writes OUT_DIR/seed_figure_02.png ... seed_figure_11.png and prints one line per figure. Runs
headless (matplotlib's Agg backend); the CLI equivalent is ``flexctrl seed-figures --out OUT_DIR``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display needed

from flexctrl.plotting import plot_seed_figure  # noqa: E402
from flexctrl.seed import SEED_FIGURES, seed_figure  # noqa: E402


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path("seed-figures")
    out.mkdir(parents=True, exist_ok=True)
    for number in SEED_FIGURES:  # 2, 3, ..., 11
        data = seed_figure(number)  # compute first: a SeedFigure result object
        fig = plot_seed_figure(data)  # then plot: a matplotlib Figure (never shown)
        path = out / f"seed_figure_{number:02d}.png"
        fig.savefig(path, dpi=120)
        # One line per figure: which wave number, which group varies, its range over K = 1..1e4.
        curves = ", ".join(
            f"{data.varied}={v:g}: {a[0]:.4f}->{a[-1]:.4f}" + ("" if ok else " (inadmissible)")
            for v, a, ok in zip(data.values, data.alpha, data.admissible)
        )
        note = " [varied values assumed]" if data.assumed else ""
        print(f"Figure {number:2d}: alpha_{data.link}{data.mode} over K=1..1e4 [{curves}]{note} -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
