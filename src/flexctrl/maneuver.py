"""Reference manoeuvres for the joints: rest-to-rest moves (what :func:`flexctrl.simulate` tracks).

Kept apart from :mod:`flexctrl.simulation` (which re-exports :class:`Maneuver`) because design files
describe manoeuvres, and reading one must not load the simulation's numerical back ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

__all__ = ["Maneuver"]


@dataclass(frozen=True, kw_only=True)
class Maneuver:
    """A rest-to-rest joint move: start -> goal [rad] over ``duration`` [s], smooth (quintic).

    The quintic s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5 (tau = t / duration) starts and ends with zero
    velocity and acceleration; ``duration = 0`` is a step (start at t <= 0, goal after).
    """

    start: tuple[float, ...]
    goal: tuple[float, ...]
    duration: float

    def __post_init__(self) -> None:
        s, g = np.ravel(self.start).astype(float), np.ravel(self.goal).astype(float)
        if s.shape != g.shape or s.size == 0 or not (np.all(np.isfinite(s)) and np.all(np.isfinite(g))):
            raise ParameterError(f"Maneuver.start and .goal must be finite and of one size, got {self.start!r}, {self.goal!r}")
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise ParameterError(f"Maneuver.duration must be >= 0 seconds, got {self.duration!r}")
        object.__setattr__(self, "start", tuple(s))
        object.__setattr__(self, "goal", tuple(g))

    def __call__(self, t: float) -> np.ndarray:
        """Reference joint angles [rad] at time t [s]."""
        s, g = np.array(self.start), np.array(self.goal)
        if self.duration == 0.0:
            return g.copy() if t > 0 else s.copy()
        tau = min(max(t / self.duration, 0.0), 1.0)
        return s + (g - s) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
