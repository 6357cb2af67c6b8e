r"""Running a shaper on-line: an immutable state and a pure step, like the controllers'.

A controller is a description whose ``start`` returns a running state and whose ``step(state, ...)``
returns its output with the next state (:mod:`flexctrl.controllers.base`). The shaper is a
pre-filter of the same shape: :meth:`InputShaper.start(r0) <flexctrl.controllers.shaping.core.InputShaper.start>`
returns a :class:`ShaperState` and :meth:`InputShaper.step(state, t, r)
<flexctrl.controllers.shaping.core.InputShaper.step>` returns a :class:`ShaperStep` holding the
shaped reference and the next state; nothing is modified, so one state can be stepped along
several branches and one shaper shared by many runs (and threads).

The state holds the samples :math:`(t_k, r_k)` needed to evaluate
:math:`y(t) = \sum_i A_i r(t - t_i)`: the last sample at or before :math:`t - t_N` and every
later one (:math:`r` is linear between samples and ``r0`` before the first one). Each step copies
that buffer (:math:`t_N/\Delta t + 2` samples), the price of immutability.

Example
-------
>>> import math
>>> from flexctrl.controllers.shaping import input_shaper
>>> zv = input_shaper("zv", omega=math.pi, zeta=0.0)  # impulses 0.5 at t = 0 s and t = 1 s
>>> state = zv.start(0.0)
>>> out = []
>>> for k in range(4):
...     step = zv.step(state, 0.5 * k, 1.0)
...     out.append(round(step.r, 6))
...     state = step.state
>>> out
[0.5, 0.5, 1.0, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexctrl.errors import ParameterError

from .validation import _real

__all__ = ["ShaperState", "ShaperStep"]


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True, eq=False)
class ShaperState:
    """Immutable running state of an input shaper (create it with ``InputShaper.start``).

    Attributes
    ----------
    times : numpy.ndarray, shape (k,)
        Buffered sample times [s], strictly ascending (read-only; empty before the first step).
    values : numpy.ndarray, shape (k, ...)
        Buffered reference samples, time along axis 0 (read-only).
    r0 : numpy.ndarray or None
        Reference value before the first sample; None until the first step when ``start`` was
        given none (the first sample's value is used then).
    """

    times: np.ndarray
    values: np.ndarray
    r0: np.ndarray | None

    @property
    def time(self) -> float | None:
        """Time [s] of the last sample fed, or None before the first."""
        return float(self.times[-1]) if self.times.size else None


@dataclass(frozen=True, kw_only=True, eq=False)
class ShaperStep:
    """One shaper step.

    Attributes
    ----------
    r : float or numpy.ndarray
        The shaped reference :math:`y(t) = \\sum_i A_i r(t - t_i)` at the step's time (a float
        for scalar samples, else the samples' shape); what the controller is given as its
        reference.
    state : ShaperState
        The next running state.
    """

    r: float | np.ndarray
    state: ShaperState


def _start(r0: Any) -> ShaperState:
    """The initial state: no samples yet, ``r0`` checked finite (None: the first sample)."""
    if r0 is None:
        init = None
    else:
        init = np.array(r0, dtype=float)
        if not np.all(np.isfinite(init)):
            raise ParameterError(f"r0 must be finite, got {r0!r}")
        init = _read_only(init)
    return ShaperState(times=_read_only(np.zeros(0)), values=_read_only(np.zeros(0)), r0=init)


def _value_at(times: np.ndarray, values: np.ndarray, r0: np.ndarray, tau: float) -> np.ndarray:
    """r(tau): ``r0`` before the first buffered sample, linear between samples, the last after."""
    if tau < times[0]:
        return r0
    k = int(np.searchsorted(times, tau, side="right")) - 1
    if k >= times.size - 1:
        return values[-1]
    t0, t1 = times[k], times[k + 1]
    w = (tau - t0) / (t1 - t0)
    return values[k] * (1.0 - w) + values[k + 1] * w


def _step(shaper_times: np.ndarray, amplitudes: np.ndarray, state: ShaperState, t: Any,
          r: Any) -> ShaperStep:
    """Shape sample ``r`` at time ``t`` with the impulses (``shaper_times``, ``amplitudes``)."""
    if not isinstance(state, ShaperState):
        raise ParameterError(
            f"state must be the ShaperState returned by shaper.start() or by the previous step's "
            f".state, got {type(state).__name__}"
        )
    tk = _real("t", t)
    rk = np.array(r, dtype=float)
    if not np.all(np.isfinite(rk)):
        raise ParameterError(f"r must be finite, got {r!r}")
    if state.times.size:
        if tk <= state.times[-1]:
            raise ParameterError(
                f"t must increase from step to step: got t={tk!r} after t={state.times[-1]!r}; "
                f"feed samples in time order (or start a new state with shaper.start())"
            )
        if rk.shape != state.values.shape[1:]:
            raise ParameterError(
                f"r must have the shape of the earlier samples {state.values.shape[1:]}, got "
                f"{rk.shape}; feed one value per channel at every step"
            )
        times = np.append(state.times, tk)
        values = np.concatenate([state.values, rk[None]])
        r0 = state.r0
    else:
        times, values = np.array([tk]), rk[None].copy()
        r0 = _read_only(rk.copy()) if state.r0 is None else state.r0
    y = sum(a * _value_at(times, values, r0, tk - ti) for ti, a in zip(shaper_times, amplitudes))
    # keep the last sample at or before t - t_N and everything after it: every later tau >= it
    k = int(np.searchsorted(times, tk - shaper_times[-1], side="right")) - 1
    if k > 0:
        times, values = times[k:].copy(), values[k:].copy()
    y = np.asarray(y, dtype=float)
    nxt = ShaperState(times=_read_only(times), values=_read_only(values), r0=r0)
    return ShaperStep(r=float(y) if y.ndim == 0 else y, state=nxt)
