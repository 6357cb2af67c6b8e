"""Lagrange's equations of the arm from T and V, and their linearisation (CasADi SX).

With ``T`` quadratic in ``qdot``, ``M(q)`` its Hessian in ``qdot`` (the mass matrix), ``D`` the
modal damping and ``B`` the torque input (identity on the joint angles):

    M(q) qddot = B tau - D qdot - (d/dq (M(q) qdot)) qdot + dT/dq - dV/dq,

solved for qddot by an unpivoted LDL^T of M written out symbolically (:func:`ldl`): casadi's
generic symbolic ``solve`` builds a QR graph about four times larger; for a symmetric positive
definite matrix LDL^T needs no pivoting to be backward stable, and a small graph is what makes
every evaluation (simulation, Jacobians, NMPC) cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["EquationsOfMotion", "equations_of_motion", "linearization", "ldl", "ldl_solve"]


@dataclass(frozen=True, eq=False)
class EquationsOfMotion:
    """The SX expressions of Lagrange's equations of one structure (module docstring)."""

    mass: ca.SX  # M(q), exactly symmetric
    mass_raw: ca.SX  # the Hessian of T as AD gives it (the solves read its lower part)
    factors: tuple  # LDL^T of mass_raw
    rhs: ca.SX  # B tau - D qdot - coriolis + dT/dq - dV/dq
    qdd: ca.SX  # M^-1 rhs


def equations_of_motion(T, V, damping, q, qd, u) -> EquationsOfMotion:
    """M(q) qddot = rhs from T, V and the damping coefficients, solved by an unpivoted LDL^T."""
    n, nq = u.shape[0], q.shape[0]
    # T was written with the velocities propagated by hand (cheaper graphs than jtimes);
    # it is quadratic in qdot, so its Hessian in qdot is M(q) exactly.
    mass_raw = ca.hessian(T, qd)[0]
    factors = ldl(mass_raw)
    coriolis = ca.jtimes(ca.gradient(T, qd), q, qd)
    rhs = ca.vertcat(u, ca.SX.zeros(nq - n)) - damping * qd - coriolis + ca.gradient(T, q) - ca.gradient(V, q)
    return EquationsOfMotion(mass=0.5 * (mass_raw + mass_raw.T), mass_raw=mass_raw, factors=factors,
                              rhs=rhs, qdd=ldl_solve(factors, rhs))


def linearization(eom: EquationsOfMotion, q, qd, u) -> tuple[ca.SX, ca.SX]:
    """(A, B): Jacobians of xdot = [qdot; qddot] in x = [q; qdot] and in u.

    Without differentiating through the symbolic factorisation (that graph grows like n_q^4):
    d qdd = M^-1 (d rhs - (dM) qdd), with qdd frozen in the product, i.e. the chain rule written
    out once.
    """
    n, nq = u.shape[0], q.shape[0]
    a = ca.SX.sym("a", nq)
    dMa_dq = ca.substitute(ca.jacobian(eom.mass_raw @ a, q), a, eom.qdd)
    J_rhs = ca.jacobian(eom.rhs, ca.vertcat(q, qd, u)) - ca.horzcat(dMa_dq, ca.SX.zeros(nq, nq + n))
    J_qdd = ldl_solve(eom.factors, J_rhs)
    A = ca.vertcat(ca.horzcat(ca.SX.zeros(nq, nq), ca.SX.eye(nq)), J_qdd[:, : 2 * nq])
    B = ca.vertcat(ca.SX.zeros(nq, n), J_qdd[:, 2 * nq:])
    return A, B


def ldl(mass: ca.SX):
    """Unpivoted LDL^T factors ``(L, d)`` of a symmetric positive definite SX matrix (reads its lower part)."""
    n = mass.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        acc = mass[j, j]
        for k in range(j):
            acc -= L[j][k] * L[j][k] * d[k]
        d[j] = acc
        for i in range(j + 1, n):
            acc = mass[i, j]
            for k in range(j):
                acc -= L[i][k] * L[j][k] * d[k]
            L[i][j] = acc / d[j]
    return L, d


def ldl_solve(factors, rhs: ca.SX) -> ca.SX:
    """mass^-1 rhs from the factors of :func:`ldl` (rhs of shape (n, k))."""
    L, d = factors
    n = len(d)
    cols = []
    for c in range(rhs.shape[1]):
        z = [None] * n
        for i in range(n):  # L z = b
            acc = rhs[i, c]
            for k in range(i):
                acc -= L[i][k] * z[k]
            z[i] = acc
        y = [z[i] / d[i] for i in range(n)]
        for i in reversed(range(n)):  # L^T x = y
            acc = y[i]
            for k in range(i + 1, n):
                acc -= L[k][i] * y[k]
            y[i] = acc
        cols.append(ca.vertcat(*y))
    return ca.horzcat(*cols)
