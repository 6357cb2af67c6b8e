"""Where a sweep's tasks run: BLAS thread limits, the process pool, and the task loop.

BLAS runs single-threaded while a sweep computes: the matrices are 30-50 wide, where thread
hand-offs cost more than the arithmetic (here ~40 % slower with 2 threads), and worker processes
already use every core. The limits go through ``threadpoolctl`` (every BLAS and OpenMP runtime it
knows, not only OpenBLAS); its controller is built once per process (~20 ms of library discovery)
so that entering :func:`blas_threads` costs ~20 us.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import threading
from contextlib import contextmanager

import numpy as np

from ...errors import ParameterError

__all__ = ["blas_threads", "process_pool", "limit_worker_threads", "executor_slots", "run_tasks"]

_CONTROLLER = [None]
_BLAS_LOCK = threading.Lock()
_BLAS_STATE = {"depth": 0, "limiter": None}


def _threadpools():
    """The process's ``threadpoolctl.ThreadpoolController`` (built on first use, when numpy and
    scipy's BLAS are loaded: flexctrl.robustness imports both)."""
    if _CONTROLLER[0] is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER[0] = ThreadpoolController()
    return _CONTROLLER[0]


@contextmanager
def blas_threads(n: int = 1):
    """Limit the BLAS thread pools of this process to ``n`` threads inside the block.

    Nested and concurrent uses (threads of one process) are counted: the limit is set when the
    first block is entered and the previous setting restored when the last one ends. Without a
    BLAS library that ``threadpoolctl`` recognises this does nothing.

    Parameters
    ----------
    n : int
        Threads, >= 1.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"blas_threads needs a thread count n >= 1, got {n!r}")
    with _BLAS_LOCK:
        if _BLAS_STATE["depth"] == 0:
            _BLAS_STATE["limiter"] = _threadpools().limit(limits=int(n), user_api="blas")
        _BLAS_STATE["depth"] += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_STATE["depth"] -= 1
            if _BLAS_STATE["depth"] == 0:
                _BLAS_STATE["limiter"].restore_original_limits()
                _BLAS_STATE["limiter"] = None


_WORKER_READY = [False]


def limit_worker_threads() -> None:
    """In a worker process: single-threaded BLAS, OpenMP and numba for good (the sweep owns the worker)."""
    if _WORKER_READY[0]:
        return
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    _threadpools().limit(limits=1)  # not restored: the worker runs sweep tasks only
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # noqa: BLE001 - numba's threading layer may be unavailable; not essential
        pass
    _WORKER_READY[0] = True


def process_pool(max_workers: int) -> cf.ProcessPoolExecutor:
    """A process pool for sweeps: ``spawn`` start method, single-threaded BLAS/numba workers.

    ``spawn`` (not ``fork``): forking a process that runs threads (a Dask client, BLAS pools)
    can deadlock the children. Each worker builds its truth plants on its first task (~1 s).
    """
    if isinstance(max_workers, bool) or not isinstance(max_workers, (int, np.integer)) or max_workers < 1:
        raise ParameterError(f"max_workers must be an integer >= 1, got {max_workers!r}")
    return cf.ProcessPoolExecutor(int(max_workers), mp_context=multiprocessing.get_context("spawn"),
                                  initializer=limit_worker_threads)


def executor_slots(executor) -> int:
    """Workers (threads) behind an executor, if it says: a process pool, or a Dask client's executor."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int):
        return n
    client = getattr(executor, "_client", None)
    try:
        return int(sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - unknown executor kinds: a fixed window
        return 0


def run_tasks(fn, tasks, executor, on_result) -> None:
    """``on_result(fn(*task))`` for every task, in this process (``executor=None``) or on ``executor``.

    On an executor at most ``max(64, 4 x workers)`` tasks are in flight (every worker busy, memory
    bounded); results are handed over in completion order. A task that raises cancels the
    pending ones and re-raises.
    """
    if executor is None:
        for task in tasks:
            on_result(fn(*task))
        return
    pending = set()
    it = iter(tasks)
    window = max(64, 4 * executor_slots(executor))
    exhausted = False
    while True:
        while not exhausted and len(pending) < window:
            task = next(it, None)
            if task is None:
                exhausted = True
                break
            pending.add(executor.submit(fn, *task))
        if not pending:
            break
        finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
        for fut in finished:
            try:
                result = fut.result()
            except BaseException:
                for p in pending:
                    p.cancel()
                raise
            on_result(result)
