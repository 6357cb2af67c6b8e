"""Validation of a sweep's arguments at the API boundary (ParameterError naming the argument and the fix)."""

from __future__ import annotations

import math

import numpy as np

from ...controllers.base import LinearController
from ...errors import ParameterError
from ...params import Arm
from ..uncertainty import parameter_value
from .spec import picklable_controller

__all__ = ["check_controller", "check_arm", "check_joint", "check_range", "check_count", "check_seed",
           "nominal_value"]


def check_controller(controller, *, allow_none=False):
    """A linear controller, made picklable (None if allowed)."""
    if controller is None and allow_none:
        return None
    if not isinstance(controller, LinearController):
        raise ParameterError(
            f"controller must be a linear flexctrl controller (joint_pd, lqg, ...), got {type(controller).__name__}"
        )
    return picklable_controller(controller)


def check_arm(arm):
    """``arm`` is a flexctrl Arm."""
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be a flexctrl.Arm, got {type(arm).__name__}")


def check_joint(arm, joint, name="joint"):
    """A 0-based joint index whose nominal stiffness is finite and > 0."""
    n = arm.n_links
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < n:
        raise ParameterError(f"{name} must be a 0-based joint index in [0, {n - 1}] (the arm has {n} joints), "
                             f"got {joint!r}")
    s0 = arm.links[joint].joint_stiffness
    if not (0 < s0 < math.inf):
        raise ParameterError(f"the nominal joint_stiffness of joint {joint + 1} (index {joint}) must be finite and > 0 N m/rad to "
                             f"sweep it, got {s0!r}")
    return int(joint)


def check_range(arm, joint, rng, name="stiffness_range"):
    """(low, high) [N m/rad], finite, > 0, low < high, containing the joint's nominal stiffness."""
    s0 = arm.links[joint].joint_stiffness
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be (low, high) in N m/rad, got {rng!r}") from None
    if not (lo > 0 and hi > 0 and math.isfinite(lo) and math.isfinite(hi)):
        raise ParameterError(
            f"{name} must be finite stiffnesses > 0 N m/rad (samples are log-spaced), got {rng!r}; e.g. "
            f"({s0 / 10:g}, {s0 * 10:g}) for a decade either side of the nominal"
        )
    if not lo < hi:
        raise ParameterError(f"{name} needs low < high, got {rng!r}")
    if not lo <= s0 <= hi:
        raise ParameterError(
            f"{name} {rng!r} N m/rad excludes the nominal stiffness {s0:g} N m/rad of joint {joint + 1} (index {joint}; the design "
            f"point); widen it, e.g. ({min(lo, s0 / 2):g}, {max(hi, s0 * 2):g})"
        )
    return lo, hi


def nominal_value(arm, key) -> float:
    """Nominal value of a sample key: a joint index's stiffness, or a named parameter's value."""
    return parameter_value(arm, key) if isinstance(key, str) else arm.links[key].joint_stiffness


def check_count(name, n, minimum=1):
    """An integer >= ``minimum``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {n!r}")
    return int(n)


def check_seed(seed, why: str = "a Monte Carlo must be reproducible") -> int:
    """``seed`` as an int >= 0."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0 ({why}), got {seed!r}")
    return int(seed)
