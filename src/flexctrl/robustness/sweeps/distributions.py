"""Stiffness distributions of a Monte Carlo sweep (:func:`~flexctrl.robustness.sweeps.monte_carlo`).

Each distribution draws ``n`` joint stiffnesses [N m/rad] from a :class:`numpy.random.Generator`
(``_draw``) and checks itself against the joint's nominal stiffness (``_check``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError

__all__ = ["LogNormal", "Uniform"]


def _positive(name, value, *, allow_none=False):
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True, kw_only=True)
class LogNormal:
    """Log-normal joint stiffness: sigma = median * exp(log_std * N(0, 1)) [N m/rad].

    Parameters
    ----------
    log_std : float
        Standard deviation of ln(sigma), > 0 (0.3 is a spread of about +/-35 % at one sigma).
    median : float, optional
        Median stiffness [N m/rad], > 0; default the joint's nominal stiffness.
    """

    log_std: float
    median: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "log_std", _positive("LogNormal.log_std", self.log_std))
        object.__setattr__(self, "median", _positive("LogNormal.median [N m/rad]", self.median, allow_none=True))

    def _draw(self, rng: np.random.Generator, n: int, nominal: float) -> np.ndarray:
        med = nominal if self.median is None else self.median
        return med * np.exp(self.log_std * rng.standard_normal(n))

    def _check(self, joint: int, nominal: float) -> None:
        pass


@dataclass(frozen=True, kw_only=True)
class Uniform:
    """Uniform joint stiffness on ``[low, high]`` (``N m/rad``); the range must contain the nominal."""

    low: float
    high: float

    def __post_init__(self) -> None:
        lo = _positive("Uniform.low [N m/rad]", self.low)
        hi = _positive("Uniform.high [N m/rad]", self.high)
        if not lo < hi:
            raise ParameterError(f"Uniform needs low < high [N m/rad], got low={self.low!r}, high={self.high!r}")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def _draw(self, rng: np.random.Generator, n: int, nominal: float) -> np.ndarray:
        return rng.uniform(self.low, self.high, n)

    def _check(self, joint: int, nominal: float) -> None:
        if not self.low <= nominal <= self.high:
            raise ParameterError(
                f"Uniform(low={self.low:g}, high={self.high:g}) N m/rad for joint {joint + 1} (index {joint}) excludes its "
                f"nominal "
                f"stiffness {nominal:g} N m/rad (the controller's design point); choose a range containing it, "
                f"e.g. Uniform(low={nominal / 2:g}, high={nominal * 2:g})"
            )
