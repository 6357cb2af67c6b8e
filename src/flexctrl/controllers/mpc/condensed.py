"""The linear MPC's condensed QP: the matrices built once, the vectors filled per step.

With the prediction E = [e_1; ..; e_N] = Phi e_0 + Gamma V (+ G_d D with a previewed reference,
:mod:`flexctrl.controllers.mpc.linear`), the MPC objective is 1/2 V' H_v V + (G_v e_0 + G_vd D)' V
(+ slack terms) and every constraint is a row of V and the slacks. :class:`CondensedQP` holds these
matrices and a *prototype* solver (:mod:`flexctrl.controllers.qp`) whose constant vector parts are
filled; a controller's ``start()`` takes its own copy of it (:meth:`CondensedQP.workspace`), and
every method that fills or reads solver vectors takes that workspace as its first argument, so the
description is never written after construction.
"""

from __future__ import annotations

import numpy as np

from ..qp import qp_solver

__all__ = ["CondensedQP"]


def prediction_matrices(A, B, N):
    """(powers A^0..A^N, Phi (N n_x, n_x), Gamma (N n_x, N n_u)): E = Phi e_0 + Gamma V."""
    n_x, n_u = B.shape
    powers = [np.eye(n_x)]
    for _ in range(N):
        powers.append(A @ powers[-1])
    Phi = np.vstack(powers[1:])
    AB = [p @ B for p in powers[:N]]
    Gam = np.zeros((N * n_x, N * n_u))
    for k in range(N):
        for j in range(k + 1):
            Gam[k * n_x:(k + 1) * n_x, j * n_u:(j + 1) * n_u] = AB[k - j]
    return powers, Phi, Gam


def offset_matrix(powers, N, n_x):
    """G_d (N n_x, N n_x), block lower-triangular in powers of A: E += G_d D for offsets d_k."""
    Gd = np.zeros((N * n_x, N * n_x))
    for k in range(N):
        for j in range(k + 1):
            Gd[k * n_x:(k + 1) * n_x, j * n_x:(j + 1) * n_x] = powers[k - j]
    return Gd


def rate_rows(N, n_u, nz):
    """Rows v_k - v_{k-1}, k = 1..N-1 (the first move's rate limit is a bound)."""
    D = np.zeros(((N - 1) * n_u, nz))
    for k in range(1, N):
        D[(k - 1) * n_u:k * n_u, k * n_u:(k + 1) * n_u] = np.eye(n_u)
        D[(k - 1) * n_u:k * n_u, (k - 1) * n_u:k * n_u] = -np.eye(n_u)
    return D


def default_penalties(Hv, Gam, Cs, N, torque_limit, rho1, rho2):
    """rho1, rho2 with NaN entries replaced by the scaled defaults documented in ``linear_mpc``."""
    hbar = 0.5 * float(np.mean(np.diag(Hv)))
    gbar = np.array([np.max(np.abs(np.kron(np.eye(N), c[None, :]) @ Gam)) for c in Cs])
    gbar = np.where(gbar > 0, gbar, 1.0)
    ubar = float(np.max(torque_limit)) if torque_limit is not None else 1.0
    rho1 = np.where(np.isnan(rho1), 100.0 * N * hbar * ubar / gbar, rho1)
    rho2 = np.where(np.isnan(rho2), 1e4 * hbar / gbar**2, rho2)
    return rho1, rho2


class CondensedQP:
    """Condensed QP data of one constraint configuration (module docstring).

    Attributes read by others: ``N, n_x, n_u, nv`` (torque variables), ``nz`` (with slacks), ``m``
    (rows), ``H`` (scaled Hessian), ``scale``, ``Acon``, ``Kfull`` (unconstrained minimiser
    V* = -Kfull e_0), ``torque_limit``, ``rho1, rho2``, ``prototype`` (the solver, never solved).
    """

    def __init__(self, *, A, B, Q, R, P, N, u_abs_offset, torque_limit, rate, soft, hard, slack,
                 rho1, rho2, solver, solver_options, name, preview=False):
        n_x, n_u = B.shape
        self.N, self.n_x, self.n_u, self.nv = N, n_x, n_u, N * n_u
        self.u_abs_offset = u_abs_offset            # u0 (absolute torque = u0 + u_s + v)
        self.torque_limit = torque_limit
        self.rate = rate                            # max change per sample [N m] or None
        self.preview = bool(preview)
        Hv, Gam, Phi = self._objective(A, B, Q, R, P)
        self.soft_names, Cs, self.soft_lim, self.soft_y0 = soft
        self.hard_names, Ch, self.hard_lim, self.hard_y0 = hard
        self.ns, self.nh = Cs.shape[0], Ch.shape[0]
        if self.ns:  # NaN entries take the scaled defaults
            rho1, rho2 = default_penalties(Hv, Gam, Cs, N, torque_limit, rho1, rho2)
        self.rho1, self.rho2 = np.asarray(rho1, float), np.asarray(rho2, float)
        H = self._hessian(Hv, slack)
        self.Acon = self._constraints(Gam, Phi, Cs, Ch)
        self.m = self.Acon.shape[0]
        self.H = H * self.scale                     # the QP's (scaled) Hessian, kept for benchmarks
        self.prototype = qp_solver(name, solver, self.H, self.Acon, self.nv, options=solver_options)
        self._fill_constant_parts(self.prototype)

    # -- construction -------------------------------------------------------------------------
    def _objective(self, A, B, Q, R, P):
        """Hv, Gv (and Gvd, Kd with preview), the exact unconstrained gains, the objective scale."""
        N, n_x = self.N, self.n_x
        powers, Phi, Gam = prediction_matrices(A, B, N)
        Qbar_blocks = [Q] * (N - 1) + [P]
        QG = np.vstack([Qb @ Gam[k * n_x:(k + 1) * n_x] for k, Qb in enumerate(Qbar_blocks)])
        QP_ = np.vstack([Qb @ Phi[k * n_x:(k + 1) * n_x] for k, Qb in enumerate(Qbar_blocks)])
        Hv = 2.0 * (Gam.T @ QG + np.kron(np.eye(N), R))
        Hv = 0.5 * (Hv + Hv.T)
        self.Gv = 2.0 * Gam.T @ QP_
        self.Phi, self.Gam = Phi, Gam
        # exact unconstrained minimiser: V* = -Kfull e_0 (the scaling cancels)
        self.Kfull = np.linalg.solve(Hv, self.Gv)
        self._Gd = None
        if self.preview:
            # a moving target: e_{k+1} = A e_k + B v_k + d_k, d_k = x_s,k - x_s,k+1, so
            # E = Phi e_0 + Gam V + Gd D with Gd block lower-triangular in powers of A
            self._Gd = offset_matrix(powers, N, n_x)
            QGd = np.vstack([Qb @ self._Gd[k * n_x:(k + 1) * n_x] for k, Qb in enumerate(Qbar_blocks)])
            self.Gvd = 2.0 * Gam.T @ QGd        # gradient per unit of D
            self.Kd = np.linalg.solve(Hv, self.Gvd)  # V* = -(Kfull e_0 + Kd D)
        # scale the objective to O(1): solver tolerances are absolute
        self.scale = 1.0 / float(np.max(np.diag(Hv)))
        return Hv, Gam, Phi

    def _hessian(self, Hv, slack):
        """Full Hessian over (V, slacks) and the slack layout (one per output, or per output and stage)."""
        N, nv, ns = self.N, self.nv, self.ns
        if ns:
            n_sl = ns if slack == "horizon" else N * ns
            self._Es = np.kron(np.ones((N, 1)), np.eye(ns)) if slack == "horizon" else np.eye(N * ns)
        else:
            n_sl, self._Es = 0, np.zeros((0, 0))
        self.n_slack = n_sl
        self.nz = nv + n_sl
        H = np.zeros((self.nz, self.nz))
        H[:nv, :nv] = Hv
        if n_sl:
            H[nv:, nv:] = np.diag(2.0 * np.tile(self.rho2, n_sl // ns))
            self.g_slack = np.tile(self.rho1, n_sl // ns)
        else:
            self.g_slack = np.zeros(0)
        return H

    def _constraints(self, Gam, Phi, Cs, Ch):
        """Constraint rows: rate rows, soft rows (two-sided through the slacks), hard rows."""
        N, nz, n_sl = self.N, self.nz, self.n_slack
        rows = []
        self.n_rate = (N - 1) * self.n_u if (self.rate is not None and N > 1) else 0
        if self.n_rate:
            rows.append(rate_rows(N, self.n_u, nz))
        if self.ns:
            Cbar_s = np.kron(np.eye(N), Cs)
            Gs = Cbar_s @ Gam
            rows.append(np.hstack([Gs, self._Es]))     # y + s >= -lim
            rows.append(np.hstack([Gs, -self._Es]))    # y - s <= lim
            self.Psi_s, self.Cs = Cbar_s @ Phi, Cs
            if self.preview:
                self.Psi_sd = Cbar_s @ self._Gd
        if self.nh:
            Cbar_h = np.kron(np.eye(N), Ch)
            rows.append(np.hstack([Cbar_h @ Gam, np.zeros((N * self.nh, n_sl))]))
            self.Psi_h, self.Ch = Cbar_h @ Phi, Ch
            if self.preview:
                self.Psi_hd = Cbar_h @ self._Gd
        del self._Gd, self._Es
        return np.vstack(rows) if rows else np.zeros((0, nz))

    def _fill_constant_parts(self, qp):
        """The vector entries that never change: slack gradient and bounds, rate rows, one-sided soft rows."""
        N, nv, ns, inf = self.N, self.nv, self.ns, np.inf
        qp.g[nv:] = self.g_slack * self.scale
        qp.lbx[nv:] = 0.0
        qp.ubx[nv:] = inf
        if self.n_rate:
            self._rate_rows = np.tile(self.rate, N - 1)
            qp.lba[:self.n_rate] = -self._rate_rows
            qp.uba[:self.n_rate] = self._rate_rows
        o = self.n_rate
        if ns:
            qp.uba[o:o + N * ns] = inf
            qp.lba[o + N * ns:o + 2 * N * ns] = -inf
        self._o_soft = o
        self._o_hard = o + 2 * N * ns

    def workspace(self):
        """A solver workspace of this QP for one running state (a copy of the prototype)."""
        return self.prototype.copy()

    # -- per-step data ---------------------------------------------------------------------
    # (written with broadcasting into views of the workspace's buffers: np.tile and temporaries
    # cost more than the arithmetic at these sizes)
    def first_move_bounds(self, us, u_prev):
        """Bounds of v_0: torque box intersected with the rate box around u_prev."""
        base = self.u_abs_offset + us
        if self.torque_limit is not None:
            lo, hi = -self.torque_limit - base, self.torque_limit - base
            if self.rate is not None:
                d = u_prev - base
                lo, hi = np.maximum(lo, d - self.rate), np.minimum(hi, d + self.rate)
            return lo, hi
        if self.rate is not None:
            d = u_prev - base
            return d - self.rate, d + self.rate
        return np.full(self.n_u, -np.inf), np.full(self.n_u, np.inf)

    def fill(self, qp, e0, xs, us, u_prev, first=None, window=None):
        """Fill the workspace ``qp`` for initial error e0, steady state (xs, us), last torque u_prev.

        ``window``: None (the target is constant over the horizon) or (XS, US, D) of a previewed
        reference: stage targets XS (N + 1, n_x) and US (N, n_u), D = (x_s,k - x_s,k+1) stacked.
        """
        N, nu, nv = self.N, self.n_u, self.nv
        XS, US, D = (None, None, None) if window is None else window
        g = self.Gv @ e0
        if D is not None:
            g += self.Gvd @ D
        np.multiply(g, self.scale, out=qp.g[:nv])
        lbx, ubx = qp.lbx[:nv].reshape(N, nu), qp.ubx[:nv].reshape(N, nu)
        if self.torque_limit is None:
            lbx[:] = -np.inf
            ubx[:] = np.inf
        else:
            base = self.u_abs_offset + (us if US is None else US)
            lbx[:] = -self.torque_limit - base
            ubx[:] = self.torque_limit - base
        lbx[0], ubx[0] = self.first_move_bounds(us, u_prev) if first is None else first
        if self.n_rate:  # u_k - u_k-1 = v_k - v_k-1 + (u_s,k - u_s,k-1)
            dus = 0.0 if US is None else (US[1:] - US[:-1]).ravel()
            np.subtract(-self._rate_rows, dus, out=qp.lba[:self.n_rate])
            np.subtract(self._rate_rows, dus, out=qp.uba[:self.n_rate])
        if self.ns:
            self._fill_output_rows(qp.lba, qp.uba, self._o_soft, self.ns, self.Psi_s, self.Cs, self.soft_y0,
                                   self.soft_lim, e0, xs, XS, D, self.Psi_sd if D is not None else None, soft=True)
        if self.nh:
            self._fill_output_rows(qp.lba, qp.uba, self._o_hard, self.nh, self.Psi_h, self.Ch, self.hard_y0,
                                   self.hard_lim, e0, xs, XS, D, self.Psi_hd if D is not None else None, soft=False)

    def _fill_output_rows(self, lba, uba, o, k, Psi, C, y0, lim, e0, xs, XS, D, Psi_d, *, soft):
        """Bounds of the output rows: predicted outputs (free response + target) within +/- lim."""
        N = self.N
        off = (Psi @ e0).reshape(N, k)
        if D is None:
            off = off + (C @ xs + y0)
        else:
            off = off + (Psi_d @ D).reshape(N, k) + (XS[1:] @ C.T + y0)
        # soft rows come as two blocks (lower, then upper); hard rows are two-sided in one block
        lo_block, up_block = (slice(o, o + N * k), slice(o + N * k, o + 2 * N * k)) if soft else \
            (slice(o, o + N * k), slice(o, o + N * k))
        np.subtract(-lim, off, out=lba[lo_block].reshape(N, k))
        np.subtract(lim, off, out=uba[up_block].reshape(N, k))

    def unconstrained(self, qp, e0, D=None):
        """The exact unconstrained minimiser z* = (-(Kfull e0 + Kd D), 0) and whether it is feasible in ``qp``."""
        nv = self.nv
        z = np.zeros(self.nz)
        v = z[:nv]
        np.negative(self.Kfull @ e0 if D is None else self.Kfull @ e0 + self.Kd @ D, out=v)
        # the slacks (zero) always satisfy their bounds; only v and the rows need checking
        if not ((v >= qp.lbx[:nv]).all() and (v <= qp.ubx[:nv]).all()):
            return z, False
        if self.m:
            Az = self.Acon[:, :nv] @ v
            if not ((Az >= qp.lba).all() and (Az <= qp.uba).all()):
                return z, False
        return z, True

    def slack_ratio(self, z) -> float:
        """Largest predicted soft violation relative to its limit."""
        if not self.ns:
            return 0.0
        s = z[self.nv:].reshape(-1, self.ns)
        return float(np.max(s / self.soft_lim[None, :]))

    def shifted_guess(self, z, lam_x, lam_a):
        """Previous solution shifted by one sample (last move repeated), for the solver's x0/lam0."""
        nu, nv = self.n_u, self.nv
        zz = z.copy()
        zz[:nv - nu] = z[nu:nv]
        lx = lam_x.copy()
        lx[:nv - nu] = lam_x[nu:nv]
        return zz, lx, lam_a
