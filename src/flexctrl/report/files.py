"""A :class:`~.compute.Report`'s files: figures, CSV tables, ``summary.json``, ``report.md``.

:func:`report_files` returns every file as ``{name: bytes}`` (one function per kind of figure);
:func:`write_report` writes them, each to a temporary name and renamed
(:func:`flexctrl.io.atomic_write`), report.md last, so a crash never leaves a half-written report.
"""

from __future__ import annotations

import csv
import io as _io
import json
from pathlib import Path

import numpy as np

from ..io import atomic_write, png_bytes
from . import names
from .encode import jsonable
from .markdown import render
from .summary import summary

__all__ = ["report_files", "write_report"]


def csv_bytes(header, rows) -> bytes:
    """CSV text of a header and rows."""
    buf = _io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue().encode()


def _seed_files(r) -> dict:
    from ..plotting import plot_seed_figure

    return {names.seed(d.number): png_bytes(plot_seed_figure(d)) for d in r.seed_figures}


def _run_files(r) -> dict:
    from ..plotting import plot_comparison, plot_response

    files = {}
    n = r.design.arm.n_links
    for x in r.runs:
        res = x.result
        files[names.response(x.spec.name)] = png_bytes(plot_response(res, title=x.spec.name))
        header = ["t"] + list(res.output_names) + [f"tau{i + 1}" for i in range(n)] + [f"r{i + 1}" for i in range(n)]
        u = np.vstack([res.u, res.u[-1:]])
        files[names.timeseries(x.spec.name)] = csv_bytes(header, np.column_stack([res.t, res.y, u, res.reference]).tolist())
    if r.runs:
        files[names.COMPARISON] = png_bytes(plot_comparison({x.spec.name: x.result for x in r.runs},
                                                            title=f"{r.design.name}: the runs compared"))
    return files


def _loop_files(r) -> dict:
    from ..robustness.loop_plots import plot_loop_gains, plot_singular_values

    files = {}
    for lp in r.loops:
        files[names.singular_values(lp.label)] = png_bytes(plot_singular_values(lp.analysis))
        files[names.loop_gains(lp.label)] = png_bytes(plot_loop_gains(lp.analysis))
    return files


def _robustness_files(r) -> dict:
    from ..robustness import plots as rplots
    from ..robustness.loop_plots import plot_root_locus

    rb = r.robustness
    if rb is None:
        return {}
    files = {names.root_locus(label): png_bytes(plot_root_locus(loc)) for label, loc in rb.loci.items()}
    for label, res in rb.studies.items():
        if not names.has_study_figure(res):
            continue
        fig = rplots.plot_metrics(res, title=label) if rb.spec.kind == "sweep" else \
            rplots.plot_monte_carlo(res, title=label)
        files[names.study(label)] = png_bytes(fig)
    if names.has_comparison(r):
        files[names.ROBUSTNESS_COMPARISON] = png_bytes(rplots.plot_controller_comparison(rb.studies, intervals=rb.intervals))
    return files


def _robust_files(r) -> dict:
    from .robust import plot_tuning_history

    return {} if r.robust is None else {names.ROBUST_HISTORY: png_bytes(plot_tuning_history(r.robust))}


def report_files(r) -> dict:
    """Every file of the report except the robustness rows: ``{file name: bytes}``."""
    files: dict[str, bytes] = {}
    files.update(_seed_files(r))
    if r.runs:
        files.update(_run_files(r))
        files.update(_loop_files(r))
        files.update(_robustness_files(r))
        files.update(_robust_files(r))
    files["design.resolved.json"] = json.dumps(jsonable(r.design.data), indent=2).encode()
    files["summary.json"] = json.dumps(summary(r), indent=2).encode()
    files["report.md"] = render(r).encode()
    return files


def write_report(r, out) -> dict:
    """Write the report into folder ``out`` (report.md last); returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = report_files(r)
    md = files.pop("report.md")
    for name, data in files.items():
        atomic_write(out / name, data)
    atomic_write(out / "report.md", md)
    return json.loads(files["summary.json"])
