"""Robustness sweeps over joint stiffness: 1-D, 2-D maps, Monte Carlo; any executor; resumable.

The protocol (DESIGN section 4): a controller designed once at the nominal stiffness is evaluated
on truth plants (more modes than the design model, new roots and modes at every stiffness). Each
sample is one row of :func:`~flexctrl.robustness.evaluate_sample` (stability, spectral radius and
abscissa, least damping, stability-gated margins, and with a manoeuvre its settling time, residual
vibration, peak torque and tracking error), plus, for input shapers, the shaper's residual
vibration at the true modes of that sample (its insensitivity seen through the frequency equation).

Samples
    :func:`sweep_1d` (one joint, log-spaced), :func:`sweep_2d` (two joints, a log-spaced grid),
    :func:`monte_carlo` (independent :class:`LogNormal` or :class:`Uniform` stiffnesses, drawn
    up front from ``numpy.random.default_rng(seed)``, so reproducible whatever the executor),
    :func:`shaper_sweep` (residual vibration of shapers only, with or without a controller).

Executors
    ``executor=None`` runs in this process. Anything with the :mod:`concurrent.futures`
    ``submit`` interface runs the samples in tasks (chunks of ``chunk_size`` samples): a
    :class:`~concurrent.futures.ProcessPoolExecutor` (:func:`process_pool` makes one with
    single-threaded BLAS workers), or a Dask ``client.get_executor()``, so a large Monte Carlo
    runs on a cluster unchanged. A task carries only picklable descriptions (arm, controller
    matrices, settings); each worker builds its :class:`~flexctrl.robustness.TruthPlants` once
    and keeps them in a small LRU cache keyed by a hash of (arm, modes, configuration, lumping)
    (:func:`clear_caches` empties it). BLAS runs single-threaded while a sweep computes: the
    matrices are 30-50 wide, where threads cost more than they give (and workers already use
    every core).

Failed samples
    A sample whose computation fails numerically is a row with ``status = "failed"`` and its
    ``reason``; the sweep goes on, and :meth:`SweepResult.summary` counts such rows apart
    (:mod:`.worker`).

Results
    With ``results=path`` every row is appended to a JSON-lines file as its sample finishes and
    the file is fsync-ed after every completed task; restarting the same call resumes it (no
    sample lost or computed twice, identical final table); other arguments are refused. See
    :mod:`flexctrl.robustness.results`.

Progress
    A one-line progress bar on stderr when it is a terminal, unless ``quiet=True`` or the
    environment variable ``CI`` is set.

The package, along the data flow: :mod:`.api` (the four public sweeps: validation, samples) ->
:mod:`.engine` (:class:`~.engine.SweepRequest` -> identity, resume, tasks -> :class:`SweepResult`),
with :mod:`.checks` (argument validation), :mod:`.distributions` (Monte Carlo stiffness laws),
:mod:`.spec` (the picklable task spec and the identity hash), :mod:`.parallel` (BLAS threads,
process pool, the task loop), :mod:`.worker` (the rows of a chunk of samples, failed samples),
:mod:`.shapers` (residual vibration columns) and :mod:`.progress` (the progress bar).
"""

from .api import monte_carlo, shaper_sweep, sweep_1d, sweep_2d
from .distributions import LogNormal, Uniform
from .parallel import blas_threads, process_pool
from .progress import Progress as _Progress  # noqa: F401 - the name tests and older callers import
from .spec import picklable_controller as _picklable_controller  # noqa: F401 - likewise
from .worker import clear_caches

__all__ = ["LogNormal", "Uniform", "sweep_1d", "sweep_2d", "monte_carlo", "shaper_sweep", "process_pool",
           "blas_threads", "clear_caches"]
