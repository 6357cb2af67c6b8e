"""Discretisation of the linear models: the one zero-order-hold convention, and computation delay.

:func:`delay_augmented` and :func:`check_delay` (whole samples between sampling y[k] and applying
u[k], DESIGN 4.1) live here, below simulation and robustness, which both use them.

:func:`zoh` samples a continuous StateSpace ``x' = A x + B u, y = C x + D u`` with a zero-order
hold on its inputs (u constant over each period [k dt, (k + 1) dt)) and the output sampled at
t = k dt:

    x[k+1] = Ad x[k] + Bd u[k],   Ad = expm(A dt),   Bd = int_0^dt expm(A s) ds B,
    y[k] = C x[k] + D u[k]

(python-control's ``c2d(ss, dt, method="zoh")``, the matrix exponential of the augmented matrix
[[A, B], [0, 0]] dt). Signal names are kept; the result has ``dt`` set.

Cached because it pays: one ``c2d`` of the two-link, three-mode model (16 states) costs 2-16 ms on
the shared two-core machine, a cache hit ~0.2 ms (building the named StateSpace), and robust tuning
and sweeps sample the same plant at the same period for every candidate controller. The cache is
keyed on the exact matrix bytes and dt, bounded (:data:`ZOH_CACHE_SIZE` entries, least recently
used dropped), thread-safe, and cleared by :func:`clear_zoh_cache`; every call returns a new
StateSpace (python-control systems are mutable), built from the cached read-only (Ad, Bd).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict

import control
import numpy as np

from ..errors import ParameterError

__all__ = ["zoh", "clear_zoh_cache", "ZOH_CACHE_SIZE", "delay_augmented", "check_delay"]

#: entries of the (Ad, Bd) cache of :func:`zoh`
ZOH_CACHE_SIZE = 64

_CACHE: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


def clear_zoh_cache() -> None:
    """Empty the cache of :func:`zoh`."""
    with _LOCK:
        _CACHE.clear()


def _key(A: np.ndarray, B: np.ndarray, dt: float) -> tuple:
    return (A.shape, B.shape, dt, np.ascontiguousarray(A, float).tobytes(), np.ascontiguousarray(B, float).tobytes())


def zoh(ss: control.StateSpace, dt: float) -> control.StateSpace:
    """Zero-order-hold discretisation of ``ss`` at period ``dt`` (module docstring).

    Parameters
    ----------
    ss : control.StateSpace
        Continuous-time system (``ss.dt`` 0 or None), n states, m inputs, p outputs.
    dt : float
        Sample period [s], > 0.

    Returns
    -------
    control.StateSpace
        Discrete system (Ad (n, n), Bd (n, m), C, D unchanged) with ``dt`` set and the signal
        names of ``ss``.

    Raises
    ------
    ParameterError
        If ``ss`` is not a continuous StateSpace or ``dt`` is not a positive finite period.
    """
    if not isinstance(ss, control.StateSpace):
        raise ParameterError(f"ss must be a control.StateSpace, got {type(ss).__name__}")
    if ss.dt not in (0, None):
        raise ParameterError(f"ss must be continuous-time (dt 0 or None), got dt={ss.dt!r}; it is sampled already")
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)) or not (
            math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive, finite sample period [s], got {dt!r}")
    dt = float(dt)
    A, B = np.asarray(ss.A, float), np.asarray(ss.B, float)
    key = _key(A, B, dt)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
    if hit is None:
        sampled = control.c2d(ss, dt, method="zoh")
        Ad, Bd = np.array(sampled.A, float), np.array(sampled.B, float)
        Ad.setflags(write=False)
        Bd.setflags(write=False)
        hit = (Ad, Bd)
        with _LOCK:
            _CACHE[key] = hit
            while len(_CACHE) > ZOH_CACHE_SIZE:
                _CACHE.popitem(last=False)
    Ad, Bd = hit
    return control.ss(Ad.copy(), Bd.copy(), np.array(ss.C, float), np.array(ss.D, float), dt,
                      states=list(ss.state_labels), inputs=list(ss.input_labels), outputs=list(ss.output_labels),
                      name=f"{ss.name}$sampled")


def delay_augmented(Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, delay: int):
    """The sampled plant with ``delay`` whole samples of computation delay at its input.

    Convention (DESIGN 4.1): the controller samples y[k] and computes u[k]; the plant receives it
    ``delay`` periods later, u_applied[k] = u[k - delay]. The delay is a chain of ``delay`` input
    buffers b_1 ... b_d (n_u each) appended to the plant state:

        b_1+ = u,  b_i+ = b_(i-1),  x+ = Ad x + Bd b_d,  y = C x,

    so every function of a sampled plant (closed loop, loops broken at an input, margins) applies
    unchanged to ``(Ad_aug, Bd_aug, C_aug)``. ``delay = 0`` returns the arguments unchanged.

    Parameters
    ----------
    Ad, Bd, C : numpy.ndarray, shapes (n, n), (n, m), (p, n)
        ZOH-discretised plant.
    delay : int
        Whole samples of delay, >= 0.

    Returns
    -------
    Ad_aug, Bd_aug, C_aug : numpy.ndarray, shapes (n + d m, n + d m), (n + d m, m), (p, n + d m)
        States ordered [x; b_1; ...; b_d].
    """
    d = check_delay(delay)
    if d == 0:
        return Ad, Bd, C
    n, m = Bd.shape
    N = n + d * m
    A = np.zeros((N, N))
    A[:n, :n] = Ad
    A[:n, n + (d - 1) * m:] = Bd
    for i in range(1, d):
        A[n + i * m:n + (i + 1) * m, n + (i - 1) * m:n + i * m] = np.eye(m)
    B = np.zeros((N, m))
    B[n:n + m] = np.eye(m)
    Cg = np.hstack([C, np.zeros((C.shape[0], d * m))])
    return A, B, Cg


def check_delay(delay) -> int:
    """``delay`` as an int >= 0 (ParameterError naming it otherwise)."""
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ParameterError(f"delay must be a whole number of samples >= 0 (0: no computation delay, "
                             f"1: u[k] applied one period after y[k] is sampled), got {delay!r}")
    return int(delay)
