"""The main job: run a validated design and write its report.

The package follows the data flow: :mod:`.compute` computes every number and result object first
(a frozen :class:`~flexctrl.report.compute.Report`; the runs in :mod:`.runs`, shapers in
:mod:`.shapers`, loop analyses and robustness in :mod:`.loops`, conclusions in :mod:`.findings`),
then :mod:`.markdown` turns it into report.md (one function per section), :mod:`.summary` into
summary.json, and :mod:`.files` draws the figures and writes everything atomically. A new report
section is a compute step, a markdown function added to :data:`.markdown.SECTIONS`, and, if it
has figures, a function in :mod:`.files`.

:func:`run_design` writes DIR/report.md (figures embedded), DIR/summary.json (every number of the
report), DIR/*.png, DIR/*.csv and DIR/design.resolved.json. Each report file is written to a
temporary name and renamed, so a crash never leaves a half-written report; only the robustness
and uncertainty results files (``robustness_<controller>.jsonl``, ``uncertainty_<controller>.jsonl``)
grow sample by sample, which is what lets an interrupted run resume. With a ``[robust]`` section the
tuned controller joins the runs (:mod:`.robust`); ``[uncertainty]`` adds :mod:`.uncertainty`.
"""

from __future__ import annotations

from pathlib import Path

from ..design.builders import build_controller

__all__ = ["run_design", "build_controller"]


def run_design(design, out, *, quiet: bool = True, log=print, allow_large: bool = False, force: bool = False,
               source_label: str | None = None) -> dict:
    """Validate ``design`` fully, then run it and write its report into folder ``out``.

    Nothing is computed or written before the design has passed
    :func:`~flexctrl.design.validation.validate_design` (scales, the work estimate against the
    documented limits, models, controllers and shapers designed) and ``out`` has passed
    :func:`~flexctrl.output.check_output_folder`. The run then holds ``out``'s lock and marks the
    folder with the design's identity (:class:`~flexctrl.output.OutputFolder`).

    Parameters
    ----------
    design : Design
        From :func:`~flexctrl.design.load_design`.
    out : str or os.PathLike
        Output folder (created if needed).
    quiet : bool
        No progress lines through ``log``.
    log : callable
        Where progress lines go.
    allow_large : bool
        Check against the raised limits (``--allow-large``, :data:`~flexctrl.design.limits.LARGE_LIMITS`).
    force : bool
        Replace another design's results in ``out`` (``--force``) instead of refusing.
    source_label : str, optional
        How the report names the design file (default ``design.source``); the command line
        passes the path the user typed, or "NAME (bundled)" for a bundled design.

    Returns
    -------
    dict
        The summary (also written to ``out/summary.json``).

    Raises
    ------
    DesignError
        The design fails validation (nothing computed, nothing written).
    ParameterError
        ``out`` is not writable, is locked by another run, or holds another design's results.
    """
    from ..design.validation import validate_design
    from ..output import OutputFolder

    estimate = validate_design(design, allow_large=allow_large)
    if not quiet:
        for line in estimate.lines():
            log(f"work: {line}")
    with OutputFolder(out, design, force=force):
        return _run_design(design, Path(out), quiet=quiet, log=log, source_label=source_label)


def _run_design(design, out: Path, *, quiet: bool = True, log=print, source_label: str | None = None) -> dict:
    """Compute the report of a validated design, then write it into ``out`` (see :func:`run_design`)."""
    from .compute import compute_report
    from .files import write_report

    say = (lambda *a: None) if quiet else log
    report = compute_report(design, out, say=say, source_label=source_label)
    return write_report(report, out)
