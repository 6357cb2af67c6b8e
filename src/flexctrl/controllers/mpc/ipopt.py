"""The nonlinear MPC's reference method: the multiple-shooting NLP solved by IPOPT to convergence.

:func:`build_ipopt` builds the NLP once (RK4 in CasADi SX, mapped over the horizon); it is a
description. :class:`IpoptWorkspace` is one running state's scratch: its own CasADi
``FunctionBuffer`` of the solver (own memory, own statistics, so threads do not read each other's
return status) bound to numpy vectors.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .integration import _sx_rk4

__all__ = ["IpoptNLP", "IpoptWorkspace", "build_ipopt"]

_IPOPT_DEFAULTS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                   "ipopt.acceptable_tol": 1e-8, "ipopt.max_iter": 200, "ipopt.warm_start_init_point": "yes",
                   "ipopt.mu_init": 1e-3, "error_on_fail": False}


@dataclass(frozen=True, eq=False)
class IpoptNLP:
    """The compiled NLP and its constant bounds (variables [X column by column; U])."""

    solver: ca.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray

    def with_torque_bounds(self, limit, horizon: int) -> "IpoptNLP":
        """A copy whose torque bounds (the last horizon n_u variables) are +/- ``limit``."""
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        k = horizon * len(limit)
        lbx[-k:] = -np.tile(limit, horizon)
        ubx[-k:] = np.tile(limit, horizon)
        return IpoptNLP(self.solver, lbx, ubx, self.lbg, self.ubg)

    def workspace(self) -> "IpoptWorkspace":
        return IpoptWorkspace(self.solver)


class IpoptWorkspace:
    """One running state's buffers of the IPOPT solver (module docstring)."""

    def __init__(self, solver: ca.Function):
        self.buf, self._eval = solver.buffer()
        self.inp = {nm: np.zeros(solver.nnz_in(i)) for i, nm in enumerate(solver.name_in())}
        self.out = {nm: np.zeros(solver.nnz_out(i)) for i, nm in enumerate(solver.name_out())}
        for i, nm in enumerate(solver.name_in()):
            self.buf.set_arg(i, memoryview(self.inp[nm]))
        for i, nm in enumerate(solver.name_out()):
            self.buf.set_res(i, memoryview(self.out[nm]))

    def solve(self, nlp: IpoptNLP, w0, p, lam_g0=None):
        """(ok, why, x, lam_g, lam_x) from the initial guess ``w0`` and parameters ``p``."""
        inp = self.inp
        inp["x0"][:], inp["p"][:] = w0, p
        inp["lbx"][:], inp["ubx"][:], inp["lbg"][:], inp["ubg"][:] = nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg
        inp["lam_x0"][:] = 0.0
        inp["lam_g0"][:] = 0.0 if lam_g0 is None else lam_g0
        try:
            self._eval()
        except RuntimeError as exc:
            return False, str(exc).splitlines()[-1][:200], None, None, None
        st = self.buf.stats()
        if not st.get("success", False):
            return False, f"ipopt: {st.get('return_status', '?')}", None, None, None
        return True, "ok", self.out["x"].copy(), self.out["lam_g"].copy(), self.out["lam_x"].copy()


def build_ipopt(dynamics, *, N, dt, substeps, Q, R, P, torque_limit, rate, options) -> IpoptNLP:
    """The multiple-shooting NLP: parameters p = [x_hat; x_s; u_s; u_prev]."""
    nx, nu = dynamics.n_x, dynamics.n_links
    F = _sx_rk4(dynamics, dt, substeps)
    # MX on top of the mapped SX stage map: CasADi then differentiates one stage, not N copies
    # (building the NLP drops from ~45 s to seconds for N = 50)
    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", nu, N)
    p = ca.MX.sym("p", 2 * nx + 2 * nu)
    x_hat, xs, us, u_prev = p[:nx], p[nx:2 * nx], p[2 * nx:2 * nx + nu], p[2 * nx + nu:]
    Xn = F.map(N)(X[:, :N], U)
    g = [X[:, 0] - x_hat, ca.vec(Xn - X[:, 1:])]
    J = 0
    Qd, Rd, Pd = ca.DM(Q), ca.DM(R), ca.DM(P)
    for k in range(N):
        e = X[:, k] - xs
        v = U[:, k] - us
        J += ca.bilin(Qd, e, e) + ca.bilin(Rd, v, v)
    e = X[:, N] - xs
    J += ca.bilin(Pd, e, e)
    lbg = [np.zeros(nx), np.zeros(N * nx)]
    ubg = [np.zeros(nx), np.zeros(N * nx)]
    if rate is not None:
        dlt = rate * dt
        g.append(U[:, 0] - u_prev)
        lbg.append(-dlt)
        ubg.append(dlt)
        if N > 1:
            g.append(ca.vec(U[:, 1:] - U[:, :-1]))
            lbg.append(-np.tile(dlt, N - 1))
            ubg.append(np.tile(dlt, N - 1))
    # variables ordered [X (column by column); U]: matches NMPCState.X.reshape(-1), U.reshape(-1)
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    opts = dict(_IPOPT_DEFAULTS)
    if options:
        opts.update(options)
    solver = ca.nlpsol("nmpc_ipopt", "ipopt", {"x": w, "p": p, "f": J, "g": ca.vertcat(*g)}, opts)
    lbx = np.full(w.shape[0], -np.inf)
    ubx = np.full(w.shape[0], np.inf)
    nlp = IpoptNLP(solver, lbx, ubx, np.concatenate(lbg), np.concatenate(ubg))
    return nlp if torque_limit is None else nlp.with_torque_bounds(torque_limit, N)
