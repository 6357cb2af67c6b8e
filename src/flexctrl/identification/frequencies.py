"""What was measured: natural frequencies [Hz] with standard deviations, each tagged with its problem.

Two kinds of measured mode:

* :class:`ClampedLinkMode`: link ``link`` (1-based) with its actuator's gearhead shaft clamped (held
  still), its distal structure as the rigid tip body of the lumping policy - the modal core's
  problem, whose frequencies are the certified roots of eq. 25, f = alpha^2 / (2 pi tau);
* :class:`CoupledArmMode`: the whole arm at joint angles ``configuration``, with the rotors free
  (zero motor torque: a tap test with the drives off) or locked (hub angles held: brakes, or a
  position loop much stiffer than the joints), linearised as in :func:`flexctrl.coupled_model`.

Mode numbers are 1-based and count ascending frequencies of that problem; for a free-rotor arm
without gravity the ``n_links`` rigid-body modes (0 Hz) are not counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["ClampedLinkMode", "CoupledArmMode", "MeasuredFrequency", "check_measured"]


def _positive_int(owner: str, name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ParameterError(f"{owner}.{name} must be an integer >= 1 (1-based), got {value!r}")
    return int(value)


@dataclass(frozen=True, kw_only=True)
class ClampedLinkMode:
    """Mode ``mode`` of link ``link`` with its shaft clamped (both 1-based).

    Parameters
    ----------
    link : int
        1-based link number.
    mode : int
        1-based mode number (ascending frequency) of that link's eq. 25 problem.
    """

    link: int
    mode: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "link", _positive_int("ClampedLinkMode", "link", self.link))
        object.__setattr__(self, "mode", _positive_int("ClampedLinkMode", "mode", self.mode))

    def describe(self) -> str:
        """Short label, e.g. ``link 1 clamped, mode 2``."""
        return f"link {self.link} clamped, mode {self.mode}"


@dataclass(frozen=True, kw_only=True)
class CoupledArmMode:
    """Mode ``mode`` (1-based) of the coupled arm at ``configuration``, rotors free or locked.

    Parameters
    ----------
    mode : int
        1-based mode number among the flexible modes (rigid-body modes of a free arm without
        gravity are not counted).
    configuration : tuple of float
        Joint angles [rad], one per link.
    rotors : {"free", "locked"}
        Free: zero motor torque; locked: hub angles held still.
    """

    mode: int
    configuration: tuple[float, ...]
    rotors: str = "free"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", _positive_int("CoupledArmMode", "mode", self.mode))
        try:
            cfg = tuple(float(v) for v in np.ravel(self.configuration))
        except (TypeError, ValueError):
            raise ParameterError(f"CoupledArmMode.configuration must be joint angles [rad], "
                                 f"got {self.configuration!r}") from None
        if not cfg or not all(math.isfinite(v) for v in cfg):
            raise ParameterError(f"CoupledArmMode.configuration must be finite joint angles [rad], got {cfg!r}")
        object.__setattr__(self, "configuration", cfg)
        if self.rotors not in ("free", "locked"):
            raise ParameterError(f"CoupledArmMode.rotors must be 'free' or 'locked', got {self.rotors!r}")

    def describe(self) -> str:
        """Short label, e.g. ``arm (rotors free) at (0, 0), mode 1``."""
        cfg = ", ".join(f"{v:g}" for v in self.configuration)
        return f"arm (rotors {self.rotors}) at ({cfg}) rad, mode {self.mode}"


@dataclass(frozen=True, kw_only=True)
class MeasuredFrequency:
    """One measured natural frequency.

    Parameters
    ----------
    frequency_hz : float
        f [Hz], > 0.
    std_hz : float
        Standard deviation of the measurement [Hz], > 0 (the fit weights by 1/std^2 and the
        intervals take it as known).
    mode : ClampedLinkMode or CoupledArmMode
        Which problem and mode it is.
    """

    frequency_hz: float
    std_hz: float
    mode: ClampedLinkMode | CoupledArmMode

    def __post_init__(self) -> None:
        for name in ("frequency_hz", "std_hz"):
            v = getattr(self, name)
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"MeasuredFrequency.{name} must be a number [Hz], got {v!r}") from None
            if not (math.isfinite(x) and x > 0):
                raise ParameterError(f"MeasuredFrequency.{name} must be finite and > 0 Hz, got {v!r}")
            object.__setattr__(self, name, x)
        if not isinstance(self.mode, (ClampedLinkMode, CoupledArmMode)):
            raise ParameterError(f"MeasuredFrequency.mode must be a ClampedLinkMode or CoupledArmMode, "
                                 f"got {type(self.mode).__name__}")


def check_measured(measured, arm) -> tuple[MeasuredFrequency, ...]:
    """Validate a sequence of :class:`MeasuredFrequency` against ``arm`` (link numbers, configurations)."""
    if isinstance(measured, MeasuredFrequency):
        measured = (measured,)
    try:
        items = tuple(measured)
    except TypeError:
        raise ParameterError(f"measured must be a sequence of MeasuredFrequency, got {type(measured).__name__}") from None
    if not items:
        raise ParameterError("measured is empty: give at least one MeasuredFrequency")
    for k, m in enumerate(items):
        if not isinstance(m, MeasuredFrequency):
            raise ParameterError(f"measured[{k}] must be a MeasuredFrequency, got {type(m).__name__}")
        if isinstance(m.mode, ClampedLinkMode) and m.mode.link > arm.n_links:
            raise ParameterError(f"measured[{k}]: link {m.mode.link} does not exist; the arm has links 1..{arm.n_links}")
        if isinstance(m.mode, CoupledArmMode):
            if len(m.mode.configuration) != arm.n_links:
                raise ParameterError(f"measured[{k}]: configuration {m.mode.configuration} needs {arm.n_links} "
                                     "joint angles [rad]")
            if arm.gravity > 0:
                raise ParameterError(
                    f"measured[{k}]: coupled-arm frequencies under gravity ({arm.gravity:g} m/s^2) are not "
                    "supported (the static sag, and with it the gravity stiffness, moves with every unknown); "
                    "measure the arm in a horizontal plane (gravity = 0) or use clamped-link modes")
    return items
