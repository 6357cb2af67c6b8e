"""The worker side of a sweep: the rows of a chunk of samples.

A task is (:class:`~flexctrl.robustness.sweeps.spec.SweepSpec`, sample indices, their
stiffnesses). Each process builds the sweep's :class:`~flexctrl.robustness.TruthPlants` once and
keeps them in a small LRU cache keyed by the spec's ``plants_key`` (:func:`plants_for`;
:func:`clear_caches` empties it). Eigen-only chunks (no margins, no manoeuvre, no delay) are
evaluated as one stack (:func:`~flexctrl.robustness.evaluate._eigen_rows`, the same numbers).

Failed samples
    A sample whose computation fails numerically (a LAPACK routine refusing a matrix that
    overflowed, a truth plant that cannot be built at that parameter set, ...) becomes a row
    with ``status = "failed"`` and ``reason`` (the error's type and message) next to its index,
    seed and stiffnesses, and no metric columns; the sweep goes on. Rows that succeeded carry no
    ``status`` column (their files are as before). Bad input (:class:`~flexctrl.errors.ParameterError`)
    is not a sample failure and still raises.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import ParameterError, SolverError
from ...params import Arm
from ..evaluate import _eigen_part, _eigen_rows, _other_parts
from ..truth import TruthPlants, sample_column, sample_items
from .parallel import limit_worker_threads
from .shapers import clear_shaper_cache, shaper_columns, true_modes
from .spec import SweepSpec, identity_hash, plants_description

__all__ = ["PlantsKey", "plants_for", "clear_caches", "evaluate_chunk", "failed_row", "is_failed", "FAILED", "SAMPLE_ERRORS"]

#: the ``status`` of a row whose computation failed
FAILED = "failed"
#: numerical failures that make a sample's row a failed row (ParameterError, bad input, is excluded)
SAMPLE_ERRORS = (np.linalg.LinAlgError, SolverError, ArithmeticError, ValueError)

@dataclass(frozen=True)
class PlantsKey:
    """What :func:`plants_for` needs: the truth plants' arguments and the hash of their description."""

    plants_key: str
    arm: Arm
    n_modes_truth: Any
    configuration: tuple
    lumping: Any

    @classmethod
    def of(cls, arm: Arm, n_modes_truth, configuration, lumping) -> "PlantsKey":
        """The key of truth plants of ``arm`` (``configuration``: joint angles [rad])."""
        cfg = tuple(float(v) for v in np.ravel(np.asarray(configuration, float)))
        return cls(identity_hash(plants_description(arm, n_modes_truth, cfg, lumping)), arm, n_modes_truth, cfg,
                   lumping)


_PLANTS: OrderedDict = OrderedDict()
_PLANTS_LOCK = threading.Lock()
_PLANTS_MAX = 4  # truth plants of a few sweeps at once (a tuning run, a report's controllers)


def plants_for(spec) -> TruthPlants:
    """The truth plants of ``spec`` (a :class:`PlantsKey`, or anything with its fields, such as a
    :class:`~.spec.SweepSpec`), built once per process; the least recently used of more than four
    are dropped."""
    with _PLANTS_LOCK:  # built under the lock: threads of one process share one build (~1 s)
        plants = _PLANTS.get(spec.plants_key)
        if plants is None:
            plants = TruthPlants(spec.arm, spec.configuration, n_modes=spec.n_modes_truth, lumping=spec.lumping)
            _PLANTS[spec.plants_key] = plants
            while len(_PLANTS) > _PLANTS_MAX:
                _PLANTS.popitem(last=False)
        _PLANTS.move_to_end(spec.plants_key)
        return plants


def clear_caches() -> None:
    """Forget the truth plants and shaper objects the sweeps built in this process (frees their memory)."""
    with _PLANTS_LOCK:
        _PLANTS.clear()
    clear_shaper_cache()


def _head(spec: SweepSpec, index: int) -> dict:
    row = {"index": int(index)}
    if spec.seed is not None:
        row["seed"] = spec.seed
    return row


def failed_row(spec: SweepSpec, index: int, stiffness: dict, exc: BaseException) -> dict:
    """The row of a sample whose computation raised ``exc``: index, seed, stiffnesses, status, reason."""
    row = _head(spec, index)
    row.update({sample_column(k): float(v) for k, v in sample_items(stiffness)})
    if spec.controller is not None:
        row["delay"] = int(spec.delay)
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())
    row.update(status=FAILED, reason=reason[:500])
    return row


def _evaluate_one(spec: SweepSpec, plants: TruthPlants, index: int, values) -> dict:
    stiffness = {j: float(v) for j, v in zip(spec.joints, values)}
    try:
        return _compute_one(spec, plants, index, stiffness)
    except ParameterError:
        raise
    except SAMPLE_ERRORS as exc:
        return failed_row(spec, index, stiffness, exc)


def _compute_one(spec: SweepSpec, plants: TruthPlants, index: int, stiffness: dict) -> dict:
    row = _head(spec, index)
    if spec.controller is not None:
        r, z, Ad, Bd, Cs = _eigen_part(spec.controller, plants, stiffness, spec.delay)
        r = _other_parts(spec.controller, plants, stiffness, r, Ad, Bd, Cs, margins=spec.margins,
                         maneuver=spec.maneuver, t_final=spec.t_final, torque_limit=spec.torque_limit,
                         delay=spec.delay)
        row.update(r)
    else:
        z = None
        row.update({sample_column(j): v for j, v in sample_items(stiffness)})
    if spec.shapers:
        modes = true_modes(spec, plants, stiffness, z, row.get("stable", True))
        row.update(shaper_columns(spec, modes))
    return row


def evaluate_chunk(spec: SweepSpec, indices, values) -> list:
    """One task: rows of the samples ``indices`` (stiffness rows ``values``), in order."""
    if os.getpid() != spec.parent_pid:
        limit_worker_threads()
    plants = plants_for(spec)
    if spec.controller is not None and not spec.margins and spec.maneuver is None and not spec.delay:
        try:  # the eigen-only rows of a chunk in one batch (same numbers)
            return _evaluate_batch(spec, plants, indices, values)
        except ParameterError:
            raise
        except SAMPLE_ERRORS:
            pass  # a sample of the chunk fails: evaluate one by one, so only that one is a failed row
    return [_evaluate_one(spec, plants, i, v) for i, v in zip(indices, values)]


def _evaluate_batch(spec: SweepSpec, plants: TruthPlants, indices, values) -> list:
    """:func:`_evaluate_one` of every sample of a chunk without margins or manoeuvre, batched."""
    samples = [{j: float(v) for j, v in zip(spec.joints, vals)} for vals in values]
    eig_rows, z = _eigen_rows(spec.controller, plants, samples)
    out = []
    for index, sample, r, zk in zip(indices, samples, eig_rows, z):
        row = _head(spec, index)
        row.update(r)
        if spec.shapers:
            row.update(shaper_columns(spec, true_modes(spec, plants, sample, zk, r["stable"])))
        out.append(row)
    return out


def is_failed(row: dict) -> bool:
    """Whether a row is the row of a failed sample."""
    return row.get("status") == FAILED

