"""One real-time iteration of the nonlinear MPC: a Gauss-Newton SQP step, condensed, solved as a dense QP.

Linearising the multiple-shooting problem at (X, U) with the exact RK4 Jacobians (Phi_k, Gam_k) and
shooting defects c_k = F(X_k, U_k) - X_{k+1}, the state corrections are dX_k = S_k dU + d_k
(forward recursion, dX_0 = 0: X_0 is the estimate); the cost's gradient and Gauss-Newton Hessian
in dU follow from a backward recursion (O(N^2) in all). The QP in dU, with the torque box and the
rate rows, is solved in the running state's QP workspace (:mod:`flexctrl.controllers.qp`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rti_step", "rate_rows"]


def rate_rows(N: int, n: int, with_rate: bool) -> np.ndarray:
    """Rows dU_k - dU_{k-1}, k = 1..N-1 (none without a rate limit)."""
    m = (N - 1) * n if with_rate else 0
    D = np.zeros((m, N * n))
    for k in range(1, N if with_rate else 1):
        D[(k - 1) * n:k * n, k * n:(k + 1) * n] = np.eye(n)
        D[(k - 1) * n:k * n, (k - 1) * n:k * n] = -np.eye(n)
    return D


def _condense(Phi, Gam, c, X, xs, Q, R, P, U, us):
    """Hessian H and gradient g of the cost in dU, and the maps (S, d) of dX = S dU + d."""
    N, nx, nu = Gam.shape[0], X.shape[1], U.shape[1]
    S = np.zeros((N + 1, nx, N * nu))
    d = np.zeros((N + 1, nx))
    for k in range(N):
        S[k + 1, :, :k * nu] = Phi[k] @ S[k, :, :k * nu]
        S[k + 1, :, k * nu:(k + 1) * nu] = Gam[k]
        d[k + 1] = Phi[k] @ d[k] + c[k]
    eps = X + d - xs                              # predicted error at dU = 0
    # backward: T_k = W_k S_k + Phi_k' T_{k+1}, lam_k = W_k eps_k + Phi_k' lam_{k+1}
    T = P @ S[N]
    lam = P @ eps[N]
    Hrows = np.empty((N, nu, N * nu))
    grows = np.empty((N, nu))
    for k in range(N - 1, -1, -1):
        Hrows[k] = Gam[k].T @ T
        grows[k] = Gam[k].T @ lam
        if k > 0:
            T = Q @ S[k] + Phi[k].T @ T
            lam = Q @ eps[k] + Phi[k].T @ lam
    H = 2.0 * Hrows.reshape(N * nu, N * nu)
    H += np.kron(np.eye(N), 2.0 * R)
    H = 0.5 * (H + H.T)
    g = 2.0 * grows.reshape(-1) + 2.0 * ((U - us) @ R.T).reshape(-1)
    return H, g, S, d


def _set_bounds(qp, U, u_prev, torque_limit, rate_per_sample):
    """Torque box on U + dU, rate box on the first move and rate rows on the rest."""
    N, nu = U.shape
    Uf = U.reshape(-1)
    if torque_limit is not None:
        lim = np.tile(torque_limit, N)
        qp.lbx[:] = -lim - Uf
        qp.ubx[:] = lim - Uf
    else:
        qp.lbx[:] = -np.inf
        qp.ubx[:] = np.inf
    if rate_per_sample is not None:
        dlt = rate_per_sample
        qp.lbx[:nu] = np.maximum(qp.lbx[:nu], u_prev - dlt - U[0])
        qp.ubx[:nu] = np.minimum(qp.ubx[:nu], u_prev + dlt - U[0])
        if N > 1:
            dU = (U[1:] - U[:-1]).reshape(-1)
            qp.lba[:] = -np.tile(dlt, N - 1) - dU
            qp.uba[:] = np.tile(dlt, N - 1) - dU


def rti_step(rk4, qp, X, U, xs, us, u_prev, *, Q, R, P, torque_limit, rate_per_sample):
    """One Gauss-Newton SQP step from (X (N + 1, n_x), U (N, n_u)) in the workspaces ``rk4``, ``qp``.

    Returns (ok, why, X_new, U_new); on failure X, U unchanged.
    """
    N, nu = U.shape
    F, Phi, Gam = rk4(X[:-1], U)
    H, g, S, d = _condense(Phi, Gam, F - X[1:], X, xs, Q, R, P, U, us)
    scale = 1.0 / float(np.max(np.diag(H)))
    qp.set_hessian(H * scale)
    qp.g[:] = g * scale
    _set_bounds(qp, U, u_prev, torque_limit, rate_per_sample)
    qp.x0[:] = 0.0
    ok, why, _ = qp.solve()
    if not ok:
        return False, why, X, U
    dU = qp.x.copy()
    Xn = X + d + S @ dU
    Xn[0] = X[0]
    Un = U + dU.reshape(N, nu)
    if torque_limit is not None:
        Un = np.clip(Un, -torque_limit, torque_limit)  # solver tolerance only
    return True, "ok", Xn, Un
