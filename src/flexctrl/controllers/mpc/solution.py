"""The one result type of an MPC solve, shared by :class:`~flexctrl.controllers.mpc.linear.LinearMPC`
and :class:`~flexctrl.controllers.mpc.nonlinear.NonlinearMPC`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base import Status

__all__ = ["MPCSolution", "Status"]


@dataclass(frozen=True, kw_only=True)
class MPCSolution:
    """Result of one MPC problem (``LinearMPC.solve``, ``NonlinearMPC.solve``, and every ``step``).

    Attributes
    ----------
    u : numpy.ndarray, shape (n_joints,)
        Torque to apply now [N m] (the first move, or the fallback).
    plan : numpy.ndarray or None, shape (N, n_joints)
        Optimal torque sequence [N m] (None when a fallback produced ``u``).
    status : Status
        ``Status.OK`` when the problem was solved as posed; otherwise why not (a ``str`` enum).
    reason : str
        What failed and which fallback produced ``u`` ("" when ``status`` is OK).
    slack : float
        Largest predicted soft-limit violation relative to its limit [-] (0 when all are met; the
        nonlinear MPC has no soft limits).
    iterations : int
        Solver iterations (0 for the exact unconstrained shortcut, -1 if the solver does not say).
    solver : str
        What produced the plan: the QP plugin, "unconstrained", "ipopt", or the fallback
        ("shifted", "lqr").
    states : numpy.ndarray or None, shape (N + 1, n_x)
        Predicted (shooting) states of the plan (nonlinear MPC, absolute [model units]); None for
        the linear MPC and for fallbacks.
    z, lam_x, lam_a : numpy.ndarray or None
        Raw solver primal and dual solution for warm starts (linear MPC: the condensed QP;
        nonlinear MPC with IPOPT: ``lam_x`` of the NLP variables).
    lam_g : numpy.ndarray or None
        IPOPT constraint multipliers (nonlinear MPC with IPOPT).
    """

    u: np.ndarray
    plan: np.ndarray | None
    status: Status
    reason: str = ""
    slack: float = 0.0
    iterations: int = 0
    solver: str = ""
    states: np.ndarray | None = field(default=None, repr=False)
    z: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    lam_a: np.ndarray | None = field(default=None, repr=False)
    lam_g: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """True when the MPC problem itself was solved."""
        return self.status == Status.OK
