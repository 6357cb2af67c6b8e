"""Steady-state maps of a reference: the one computation LQR/LQI and the linear MPC share.

A reference r of the tracked outputs (joint angles by default) maps to the steady state
(x_s, u_s) = (N_x, N_u) (r - r0) of the continuous design model x' = A x + B u (deviation
variables), the solution of

    [A   B] [N_x]   [0]
    [C_t 0] [N_u] = [I],

i.e. the arm at rest at the target (A x_s + B u_s = 0), deflected as gravity requires, with the
tracked outputs C_t x_s at the reference. The same (x_s, u_s) is a fixed point of the ZOH model
(A_d x_s + B_d u_s = x_s), which is what the discrete designs rely on.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ..errors import ParameterError
from .base import sensor_rows

__all__ = ["SteadyStateMaps", "steady_state_maps"]


@dataclass(frozen=True, kw_only=True, eq=False)
class SteadyStateMaps:
    """(N_x, N_u): x_s = N_x (r - r0) [model state units], u_s = N_u (r - r0) [N m].

    Attributes
    ----------
    Nx : numpy.ndarray, shape (n_x, n_t)
        State map.
    Nu : numpy.ndarray, shape (n_u, n_t)
        Torque map.
    tracking : tuple of str
        The tracked outputs (n_t of them) whose values r sets.
    """

    Nx: np.ndarray
    Nu: np.ndarray
    tracking: tuple[str, ...]


def steady_state_maps(ss: control.StateSpace, tracking) -> SteadyStateMaps:
    """The steady-state maps of ``ss`` for references of the named outputs ``tracking`` (module docstring).

    Parameters
    ----------
    ss : control.StateSpace
        Continuous design model (deviation variables) with named outputs.
    tracking : sequence of str
        Outputs the reference sets (one per torque for a square system), e.g. ``theta1, theta2``.

    Returns
    -------
    SteadyStateMaps

    Raises
    ------
    ParameterError
        If a name is not an output, or the steady-state equations have no exact solution (e.g.
        the end effector of a stretched arm, where the kinematics are singular).
    """
    track = tuple(tracking)
    rows = sensor_rows(ss, track)
    A, B = np.asarray(ss.A), np.asarray(ss.B)
    n_x, n_u, n_t = A.shape[0], B.shape[1], len(track)
    Ct = np.asarray(ss.C)[rows]
    kkt = np.block([[A, B], [Ct, np.zeros((n_t, n_u))]])
    rhs = np.vstack([np.zeros((n_x, n_t)), np.eye(n_t)])
    sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    if not np.allclose(kkt @ sol, rhs, atol=1e-8 * max(1.0, np.abs(kkt).max())):
        raise ParameterError(f"tracking: the outputs {list(track)} cannot be held at an arbitrary steady state by "
                             "the torques (the steady-state equations are singular, e.g. the end effector of a "
                             "stretched arm); choose another design configuration or other tracked outputs")
    return SteadyStateMaps(Nx=sol[:n_x], Nu=sol[n_x:], tracking=track)
