"""The sweep engine: one :class:`SweepRequest` in, a :class:`~flexctrl.robustness.SweepResult` out.

Data flow of :func:`run`: validate the request against the truth plants of this process ->
:class:`~.spec.SweepSpec` (what tasks carry) and the identity (SHA-256 of every argument that
changes a row) -> optional exact stability interval -> the results file (rows already there are
kept; only missing samples are computed) -> chunks of samples through
:func:`~.parallel.run_tasks` (serial or on an executor) -> every row appended to the file as it
arrives -> the table sorted by sample index.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import warnings
from dataclasses import dataclass
from importlib import metadata

import numpy as np

from ...errors import ParameterError
from ...jsonio import compact_dumps
from ...maneuver import Maneuver
from ...params import Arm
from ..closed_loop import check_delay
from ..interval import stability_interval
from ..results import ResultsFile, SweepResult
from ..truth import sample_column
from .checks import check_count, nominal_value
from .parallel import blas_threads, run_tasks
from .progress import Progress
from .shapers import shaper_specs
from .spec import SweepSpec, describe, identity_hash, plants_description
from .worker import evaluate_chunk, plants_for

__all__ = ["SweepRequest", "RunOptions", "run", "flexctrl_version"]

_RESTART = ("delete it, or start afresh with another results file (flexctrl run: another --out, or --force)")


def flexctrl_version() -> str:
    """The installed flexctrl's version (part of a sweep's identity), from the package metadata."""
    try:
        return metadata.version("flexctrl")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree not installed
        return "0+unknown"


@dataclass(frozen=True, kw_only=True)
class SweepRequest:
    """What one sweep computes (the public functions build it from their validated arguments).

    Attributes
    ----------
    kind, label : str
        ``SweepResult.kind``, and the progress bar's label (the public function's name).
    controller : LinearController or None
        Picklable (:func:`~.spec.picklable_controller`); None for a shaper sweep without one.
    arm : Arm
    joints : tuple
        Sample keys: 0-based joint indices, or parameter names (``kind="uncertainty"``).
    stiffness : numpy.ndarray, shape (n_samples, len(joints))
        The samples.
    n_modes_truth, configuration, lumping, margins, maneuver, t_final, torque_limit, shapers,
    shaper_modes, delay
        As in :func:`~flexctrl.robustness.sweeps.sweep_1d`.
    seed : int or None
        The Monte Carlo seed every row carries.
    sample_desc : dict
        How the samples were made (part of the identity).
    interval_range : (float, float) or None
        Stiffness factors of the stability-interval search (1-D sweeps), or None for none.
    interval_rtol : float
    grid_shape : (int, int) or None
    """

    kind: str
    label: str
    controller: object
    arm: Arm
    joints: tuple
    stiffness: np.ndarray
    n_modes_truth: object
    configuration: object = None
    lumping: object = None
    margins: bool = False
    maneuver: Maneuver | None = None
    t_final: float | None = None
    torque_limit: object = None
    shapers: dict | None = None
    shaper_modes: str = "closed_loop"
    seed: int | None = None
    sample_desc: dict = dataclasses.field(default_factory=dict)
    delay: int = 0
    interval_range: tuple | None = None
    interval_rtol: float = 1e-6
    grid_shape: tuple | None = None


@dataclass(frozen=True, kw_only=True)
class RunOptions:
    """How a sweep runs (none of it changes a row): executor, results file, progress, chunking.

    ``after_row(n)`` is called after the n-th row this call wrote (a test hook to interrupt a sweep).
    """

    executor: object = None
    results: object = None
    quiet: bool = False
    chunk_size: int | None = None
    after_row: object = None


def _check_request(req: SweepRequest, opts: RunOptions) -> None:
    executor = opts.executor
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ParameterError(f"executor must have the concurrent.futures submit() interface (a ProcessPoolExecutor, "
                             f"a Dask client.get_executor()), or be None for serial, got {type(executor).__name__}")
    if opts.chunk_size is not None:
        check_count("chunk_size", opts.chunk_size)
    check_delay(req.delay)
    if req.delay and req.controller is None:
        raise ParameterError("delay is a property of the feedback loop: it needs a controller; drop it")
    if req.maneuver is not None and not isinstance(req.maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a flexctrl.simulation.Maneuver or None, got "
                             f"{type(req.maneuver).__name__}")
    if req.maneuver is not None and req.controller is None:
        raise ParameterError("a manoeuvre needs a controller")
    t_final = req.t_final
    if t_final is not None and not (math.isfinite(float(t_final)) and float(t_final) > 0):
        raise ParameterError(f"t_final must be a positive duration in seconds or None, got {t_final!r}")


def _configuration(req: SweepRequest) -> tuple:
    """Joint angles [rad] of the linearisation: the request's, else the controller's design point, else zeros."""
    cfg = req.controller.r0 if (req.configuration is None and req.controller is not None) else req.configuration
    if cfg is None:
        cfg = np.zeros(req.arm.n_links)
    return tuple(float(v) for v in np.ravel(np.asarray(cfg, float)))


def _base_spec(req: SweepRequest) -> tuple[SweepSpec, dict]:
    cfg = _configuration(req)
    plants_desc = plants_description(req.arm, req.n_modes_truth, cfg, req.lumping)
    spec = SweepSpec(plants_key=identity_hash(plants_desc), arm=req.arm, n_modes_truth=req.n_modes_truth,
                     configuration=cfg, lumping=req.lumping, controller=req.controller, joints=tuple(req.joints),
                     margins=bool(req.margins), maneuver=req.maneuver,
                     t_final=None if req.t_final is None else float(req.t_final), torque_limit=req.torque_limit,
                     shapers=(), shaper_modes=req.shaper_modes, seed=req.seed, parent_pid=os.getpid(),
                     delay=check_delay(req.delay))
    return spec, plants_desc


def _check_plants(req: SweepRequest, plants) -> None:
    controller = req.controller
    if controller is None:
        return
    missing = [s for s in controller.sensors if s not in plants.output_names]
    if missing:
        raise ParameterError(f"the truth plant has no output(s) {missing} the controller reads; its outputs "
                             f"are {list(plants.output_names)}")
    if controller.n_joints != req.arm.n_links:
        raise ParameterError(f"the controller drives {controller.n_joints} joints, the arm has {req.arm.n_links}")


def _description(req: SweepRequest, spec: SweepSpec, plants_desc: dict) -> dict:
    """Every argument that changes a row (the identity hashes it; the results header holds it)."""
    return {"flexctrl": flexctrl_version(), "format": 1, "kind": req.kind, "plants": plants_desc,
            "controller": describe(req.controller), "joints": list(req.joints), "margins": bool(req.margins),
            "maneuver": describe(req.maneuver), "t_final": describe(spec.t_final),
            "torque_limit": describe(req.torque_limit), "shapers": describe(spec.shapers),
            "shaper_modes": req.shaper_modes if spec.shapers else None, "samples": req.sample_desc,
            "stiffness_sha256": hashlib.sha256(req.stiffness.tobytes()).hexdigest(), "delay": spec.delay}


def _interval(req: SweepRequest, spec: SweepSpec, plants):
    """The exact stability interval of a 1-D sweep (None if not asked; a warning if there is none)."""
    if req.interval_range is None or req.controller is None:
        return None
    lo_f, hi_f = req.interval_range
    search = (min(lo_f, 1 - 1e-9), max(hi_f, 1 + 1e-9))  # it needs lo < 1 < hi strictly
    try:
        return stability_interval(req.controller, req.arm, joint=req.joints[0], n_modes_truth=req.n_modes_truth,
                                  configuration=spec.configuration, search_range=search, rtol=req.interval_rtol,
                                  lumping=req.lumping, plants=plants, delay=spec.delay)
    except ParameterError as exc:
        warnings.warn(f"no stability interval: {exc}", UserWarning, stacklevel=4)
        return None


def _resumed_rows(store: ResultsFile, req: SweepRequest) -> dict:
    """The rows already in the results file, by sample index, checked against this sweep's samples."""
    n, done = req.stiffness.shape[0], {}
    for row in store.rows:
        k = row["index"]
        if not (isinstance(k, int) and 0 <= k < n) or k in done:
            raise ParameterError(f"results: {store.path!r} holds an invalid or repeated sample index {k!r}; "
                                 f"the file is corrupt: {_RESTART}")
        for c, j in enumerate(req.joints):
            if row.get(sample_column(j)) != float(req.stiffness[k, c]):
                raise ParameterError(f"results: row {k} of {store.path!r} has another stiffness than this "
                                     f"sweep's sample; the file is corrupt: {_RESTART}")
        done[k] = row
    return done


def _chunk_size(opts: RunOptions, n_todo: int) -> int:
    if opts.chunk_size is not None:
        return int(opts.chunk_size)
    # serial: fsync every 32 rows (~30 ms of work); parallel: >= ~256 tasks for balance, at most
    # 64 samples per task (task overhead is ~1 sample)
    return 32 if opts.executor is None else int(min(64, max(1, n_todo // 256)))


def _compute(spec: SweepSpec, req: SweepRequest, opts: RunOptions, store, done: dict) -> None:
    """Evaluate the samples not in ``done`` and add their rows to it (and to the results file)."""
    n, stiffness = req.stiffness.shape[0], req.stiffness
    todo = np.array([k for k in range(n) if k not in done], dtype=int)
    size = _chunk_size(opts, todo.size)
    progress = Progress(n, len(done), quiet=opts.quiet, label=req.label)
    written = [0]

    def accept(rows):
        for r in rows:  # row by row: an interruption between two rows leaves exactly the rows before it
            if store is not None:
                store.append([r])
            done[r["index"]] = json.loads(compact_dumps(r))  # the table is what the file holds, exactly
            progress.update(1)
            written[0] += 1
            if opts.after_row is not None:
                opts.after_row(written[0])
        if store is not None:
            store.sync()

    tasks = ((spec, [int(k) for k in ch], [tuple(float(v) for v in stiffness[k]) for k in ch])
             for ch in (todo[i:i + size] for i in range(0, todo.size, size)))
    try:
        run_tasks(evaluate_chunk, tasks, opts.executor, accept)
    finally:
        progress.close()


def run(req: SweepRequest, opts: RunOptions = RunOptions()) -> SweepResult:
    """Run a sweep (module docstring); the public sweep functions validate their arguments and call this."""
    _check_request(req, opts)
    spec, plants_desc = _base_spec(req)
    with blas_threads(1):
        plants = plants_for(spec)  # this process's own: validation, shaper mode matching, the interval
        _check_plants(req, plants)
        spec = dataclasses.replace(spec, shapers=shaper_specs(req.shapers, req.shaper_modes, req.controller,
                                                              plants, spec))
        desc = _description(req, spec, plants_desc)
        identity = identity_hash(desc)
        interval = _interval(req, spec, plants)
        store, done = None, {}
        if opts.results is not None:
            store = ResultsFile(opts.results, identity, {"kind": req.kind, "arguments": desc})
            try:
                done = _resumed_rows(store, req)
            except BaseException:
                store.close()
                raise
        n_resumed = len(done)
        try:
            _compute(spec, req, opts, store, done)
        finally:
            if store is not None:
                store.close()
    n = req.stiffness.shape[0]
    return SweepResult(kind=req.kind, rows=tuple(done[k] for k in range(n)), joints=tuple(req.joints),
                       nominal=tuple(nominal_value(req.arm, j) for j in req.joints), stiffness=req.stiffness,
                       identity=identity, arguments=desc, grid_shape=req.grid_shape, interval=interval,
                       controller_name=req.controller.name if req.controller is not None else "",
                       path=None if opts.results is None else os.fspath(opts.results), n_computed=n - n_resumed,
                       n_resumed=n_resumed)
