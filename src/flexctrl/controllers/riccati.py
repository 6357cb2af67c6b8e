"""Riccati-based gains (LQR, Kalman) through python-control, with one policy for its two back ends.

Why a module: python-control solves Riccati equations with slycot when slycot is installed and with
scipy otherwise, so the same call can give different answers on two machines. Neither back end
dominates: slycot's ``sg02ad`` refuses some well-posed problems ("after reordering, roundoff changed
values of some complex eigenvalues"; seen on the two-link LQI with Bryson weights, which scipy solves),
and scipy's ``solve_discrete_are`` fails on some lightly damped problems slycot solves. The policy:
scipy first (the back end every result of this project was validated with), then slycot where it is
installed, and a :class:`~flexctrl.errors.SolverError` naming both attempts if neither succeeds.
"""

from __future__ import annotations

import control
import numpy as np

from ..errors import SolverError

__all__ = ["dlqr", "lqr", "dlqe"]


def _methods() -> tuple[str, ...]:
    return ("scipy", "slycot") if control.slycot_check() else ("scipy",)


def _solve(fn, what: str, *args):
    errors = []
    for method in _methods():
        try:
            return fn(*args, method=method)
        except Exception as exc:  # noqa: BLE001 - each back end raises its own types (LinAlgError, Slycot*)
            errors.append(f"{method}: {' '.join(str(exc).split())[:200]}")
    raise SolverError(f"{what}: no stabilising Riccati solution ({'; '.join(errors)})")


def dlqr(A, B, Q, R):
    """``control.dlqr(A, B, Q, R)`` -> (K, S, closed-loop poles), by the module's back-end policy."""
    K, S, E = _solve(control.dlqr, "discrete LQR (control.dlqr)", A, B, Q, R)
    return np.asarray(K), np.asarray(S), np.asarray(E)


def lqr(A, B, Q, R):
    """``control.lqr(A, B, Q, R)`` -> (K, S, closed-loop poles), by the module's back-end policy."""
    K, S, E = _solve(control.lqr, "continuous LQR (control.lqr)", A, B, Q, R)
    return np.asarray(K), np.asarray(S), np.asarray(E)


def dlqe(A, G, C, QN, RN):
    """``control.dlqe(A, G, C, QN, RN)`` -> (L, P, observer poles), by the module's back-end policy."""
    L, P, E = _solve(control.dlqe, "discrete Kalman filter (control.dlqe)", A, G, C, QN, RN)
    return np.asarray(L), np.asarray(P), np.asarray(E)
