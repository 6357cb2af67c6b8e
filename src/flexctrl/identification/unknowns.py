"""The unknowns of an identification: names, values in an arm, and the fit's coordinates.

Names follow :mod:`flexctrl.robustness.uncertainty` (``joint_stiffness<j>``, ``flexural_rigidity<j>``
with j 1-based, ``payload_mass``, ``payload_inertia``, ``payload_offset``). A per-link kind given
without its number (``"joint_stiffness"``) stands for that kind at every joint in ``joints``.

The fit works in log coordinates for the strictly positive quantities (stiffness, rigidity, mass,
inertia: a step never leaves the admissible set, and a relative uncertainty is what the data
determine) and in the quantity itself, bounded below by 0, for the payload offset (which may be 0).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..params import Arm
from ..robustness.uncertainty import _parse, parameter_value, with_parameters

__all__ = ["IDENTIFIABLE_KINDS", "resolve_unknowns", "arm_with", "values_of", "is_log"]

#: kinds identify_stiffness can estimate
IDENTIFIABLE_KINDS = ("joint_stiffness", "flexural_rigidity", "payload_mass", "payload_inertia", "payload_offset")


def resolve_unknowns(arm: Arm, unknowns, joints) -> tuple[str, ...]:
    """Full parameter names of ``unknowns`` (kinds without a number expanded over ``joints``).

    Raises
    ------
    ParameterError
        Unknown kind, a kind the frequencies cannot identify, a joint out of range, a duplicate,
        a payload quantity on an arm without payload, or an infinite (rigid) joint stiffness.
    """
    if isinstance(unknowns, str):
        unknowns = (unknowns,)
    if joints is None:
        joints = tuple(range(1, arm.n_links + 1))
    elif isinstance(joints, (int, np.integer)) and not isinstance(joints, bool):
        joints = (int(joints),)
    joints = tuple(joints)
    for j in joints:
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 1 <= j <= arm.n_links:
            raise ParameterError(f"joints must be 1-based joint numbers in 1..{arm.n_links}, got {j!r}")
    names: list[str] = []
    for u in unknowns:
        if not isinstance(u, str):
            raise ParameterError(f"unknowns must be parameter names, got {u!r}")
        if u in ("joint_stiffness", "flexural_rigidity"):
            expanded = [f"{u}{j}" for j in joints]
        else:
            expanded = [u]
        for name in expanded:
            kind, _ = _parse(name, arm)
            if kind not in IDENTIFIABLE_KINDS:
                raise ParameterError(f"unknown {name!r} cannot be identified from natural frequencies; "
                                     f"choose among {list(IDENTIFIABLE_KINDS)}")
            if name in names:
                raise ParameterError(f"unknown {name!r} is listed twice")
            if kind == "joint_stiffness" and not math.isfinite(parameter_value(arm, name)):
                raise ParameterError(f"{name} is rigid (inf) in the arm; give a finite starting value to identify it")
            names.append(name)
    if not names:
        raise ParameterError("unknowns is empty: name at least one parameter, e.g. unknowns=('joint_stiffness',)")
    return tuple(names)


def is_log(name: str) -> bool:
    """Whether the fit uses log(value) for this unknown (all but the payload offset)."""
    return not name.startswith("payload_offset")


def values_of(arm: Arm, names) -> np.ndarray:
    """The unknowns' values in ``arm``, shape (n,)."""
    return np.array([parameter_value(arm, n) for n in names])


def arm_with(arm: Arm, names, values) -> Arm:
    """``arm`` with the unknowns set to ``values`` (ParameterError if a value is inadmissible)."""
    return with_parameters(arm, dict(zip(names, (float(v) for v in values))))
