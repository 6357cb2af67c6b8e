"""Exception types of flexctrl.

Every error raised at an API boundary says which argument was wrong, what value it had, what
was expected and how to fix it. The types derive from Python's own so that ``except ValueError``
keeps working for callers who do not know flexctrl.
"""

from __future__ import annotations

__all__ = [
    "FlexctrlError",
    "ParameterError",
    "InadmissibleTipBodyError",
    "NotCertifiedWarning",
    "InadmissibleTipBodyWarning",
    "SolverError",
]


class FlexctrlError(Exception):
    """Base class of every flexctrl exception."""


class ParameterError(FlexctrlError, ValueError):
    """An argument is outside its admissible range (names the argument, value and fix)."""


class InadmissibleTipBodyError(ParameterError):
    """The tip body's mass matrix [[Lambda, mu], [mu, Gamma]] is not positive semidefinite."""


class SolverError(FlexctrlError, RuntimeError):
    """A numerical solver failed; the message carries its status."""


class NotCertifiedWarning(UserWarning):
    """Roots were computed without a Wittrick-Williams certificate (inadmissible tip body)."""


class InadmissibleTipBodyWarning(UserWarning):
    """The user opted in to computing roots for a non-physical tip body."""
