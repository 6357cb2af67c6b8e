"""What a sweep ships to its workers, and how a sweep is identified.

A task carries only picklable descriptions: a :class:`SweepSpec` (arm, controller matrices,
settings) and the samples' stiffnesses. :func:`picklable_controller` makes the controller
picklable (an LQG's initial-state closure replaced by the linear map it computes).
:func:`describe` gives any argument a canonical JSON description, and :func:`identity_hash` the
SHA-256 of one: the key of the workers' truth-plant cache and the identity of a results file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import pickle
from dataclasses import dataclass

import numpy as np

from ...controllers.base import LinearController
from ...errors import ParameterError
from ...jsonio import canonical_dumps, to_jsonable
from ...maneuver import Maneuver
from ...params import Arm

__all__ = ["SweepSpec", "ShaperSpec", "picklable_controller", "describe", "identity_hash", "plants_description"]


def picklable_controller(controller: LinearController) -> LinearController:
    """``controller``, checked to pickle (sweeps ship it to worker processes).

    Its initial-state map ``xc0`` is data (None or a matrix, :class:`LinearController`), so a linear
    controller pickles as it is; anything that does not is refused with the reason.
    """
    try:
        pickle.dumps(controller)
    except Exception as exc:  # noqa: BLE001
        raise ParameterError(
            f"the controller {controller.name!r} cannot be pickled ({exc}); sweeps ship it to worker processes"
        ) from None
    return controller


@dataclass(frozen=True)
class ShaperSpec:
    """A shaper as a worker needs it: its impulses, its design modes, and which true modes they follow."""

    name: str
    kind: str
    times: tuple
    amplitudes: tuple
    omega: tuple
    zeta: tuple
    modes: tuple  # index into the ascending list of true modes, one per design mode


@dataclass(frozen=True)
class SweepSpec:
    """One sweep's evaluation settings, as every task carries them (picklable).

    ``plants_key`` is the hash of (arm, modes, configuration, lumping) that keys the workers'
    truth-plant cache; ``parent_pid`` tells a worker process from the calling one.
    """

    plants_key: str
    arm: Arm
    n_modes_truth: object
    configuration: tuple
    lumping: object
    controller: LinearController | None
    joints: tuple
    margins: bool
    maneuver: Maneuver | None
    t_final: float | None
    torque_limit: object
    shapers: tuple
    shaper_modes: str
    seed: int | None
    parent_pid: int
    delay: int = 0


_CONTROLLER_MATRICES = ("Ac", "Bc", "Cc", "Dc", "y0", "r0", "u0")


def _description_of(obj):
    """The sweeps' own forms for :func:`flexctrl.jsonio.to_jsonable` (controllers, dataclasses, arrays)."""
    if isinstance(obj, LinearController):
        return {"__type__": "LinearController", "name": obj.name, "dt": obj.dt,
                "sensors": list(obj.sensors), "n_joints": obj.n_joints,
                **{k: getattr(obj, k) for k in _CONTROLLER_MATRICES}, "xc0": obj.xc0,
                # saturation behaviour (simulated rows): only when set, so older identities still match
                **{k: getattr(obj, k) for k in ("torque_limit", "Baw") if getattr(obj, k) is not None}}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__type__": type(obj).__name__, **{f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}}
    if isinstance(obj, np.ndarray):
        return {"shape": list(obj.shape), "data": obj.ravel().tolist()}
    return NotImplemented


def describe(obj):
    """A canonical JSON-able description of a sweep argument (for the identity hash and the results header).

    Controllers by their matrices, dataclasses by their fields (with ``__type__``), arrays by shape
    and flattened data, numbers as :func:`flexctrl.jsonio.to_jsonable` writes them.
    """
    try:
        return to_jsonable(obj, default=_description_of)
    except TypeError as exc:
        raise ParameterError(f"cannot describe this argument in a sweep's identity: {exc}") from None


def identity_hash(desc) -> str:
    """SHA-256 (hex) of a description's canonical JSON."""
    return hashlib.sha256(canonical_dumps(desc).encode()).hexdigest()


def plants_description(arm: Arm, n_modes_truth, configuration: tuple, lumping) -> dict:
    """What the truth plants of a sweep are built from (its hash keys the workers' cache)."""
    return describe({"arm": arm, "n_modes_truth": n_modes_truth, "configuration": configuration, "lumping": lumping})
