"""Riccati-based gains (LQR, Kalman) through python-control, with one policy for its two back ends.

Why a module: python-control solves Riccati equations with slycot when slycot is installed and with
scipy otherwise, so the same call can give different answers on two machines. Neither back end
dominates: slycot's ``sg02ad`` refuses some well-posed problems ("after reordering, roundoff changed
values of some complex eigenvalues"; seen on the two-link LQI with Bryson weights, which scipy solves),
and scipy's ``solve_discrete_are`` fails on some lightly damped problems slycot solves. The policy:
scipy first (the back end every result of this project was validated with), then slycot where it is
installed. If neither succeeds the problem is diagnosed (PBH rank tests, :func:`diagnose`) so
that the error is true: when the data have no stabilising solution for a structural reason the
user can fix (a mode on or outside the stability boundary that the inputs cannot move, or a
mode on the boundary, e.g. an undamped flexible mode, that the weight Q does not see) it is a
:class:`~flexctrl.errors.ParameterError` naming those modes; otherwise a
:class:`~flexctrl.errors.SolverError` naming both attempts.
"""

from __future__ import annotations

import control
import numpy as np

from ..errors import ParameterError, SolverError

__all__ = ["dlqr", "lqr", "dlqe", "diagnose"]

# relative PBH rank tolerance, and how close to the stability boundary counts as on it
_RANK_TOL = 1e-9
_BOUNDARY_TOL = 1e-9


def _methods() -> tuple[str, ...]:
    return ("scipy", "slycot") if control.slycot_check() else ("scipy",)


def _pbh_deficient(A, side, lam, *, stacked: str) -> bool:
    """True if [A - lam I, side] (``stacked="columns"``) or [A - lam I; side] ("rows") loses rank."""
    n = A.shape[0]
    Z = A - lam * np.eye(n)
    T = np.hstack([Z, side]) if stacked == "columns" else np.vstack([Z, side])
    sv = np.linalg.svd(T, compute_uv=False)
    return bool(sv[n - 1] <= _RANK_TOL * max(1.0, sv[0]))


def diagnose(A, B, Q, *, discrete: bool, unmoved: str = "cannot be moved by the inputs (uncontrollable)",
             unseen_by: str = "are not seen by the weight Q (unobservable through Q)",
             advice: str | None = None) -> str:
    """Why (A, B, Q) has no stabilising LQR solution, or "" if no structural reason is found.

    A stabilising solution exists iff every mode on or outside the stability boundary (|z| >= 1,
    or Re s >= 0) is controllable from B, and no mode *on* the boundary (|z| = 1, Re s = 0) is
    unobservable through Q (PBH tests; Q positive semidefinite, R positive definite). ``unmoved``,
    ``unseen_by`` and ``advice`` word the message (the Kalman filter's dual problem uses its own;
    by default the advice names the joint angles for rigid-body modes and the deflections or rates
    for undamped flexible ones).
    """
    A, B, Q = (np.asarray(v, float) for v in (A, B, Q))
    w = np.linalg.eigvals(A)
    ev, U = np.linalg.eigh(0.5 * (Q + Q.T))
    Qsqrt = (U * np.sqrt(np.clip(ev, 0.0, None))).T
    margin = np.abs(w) - 1.0 if discrete else w.real
    scale = 1.0 if discrete else max(1.0, float(np.abs(w).max()))
    unstab, unseen = [], []
    for lam, m in zip(w, margin):
        if m >= -_BOUNDARY_TOL * scale and _pbh_deficient(A, B, lam, stacked="columns"):
            unstab.append(lam)
        elif abs(m) <= _BOUNDARY_TOL * scale and _pbh_deficient(A, Qsqrt, lam, stacked="rows"):
            unseen.append(lam)
    where = "|z| >= 1" if discrete else "Re s >= 0"
    parts = []
    if unstab:
        parts.append(f"{len(unstab)} mode(s) with {where} {unmoved}: {_fmt(unstab)}")
    if unseen and advice is None:
        rigid = [abs(e - 1.0) < 1e-6 if discrete else abs(e) < 1e-6 for e in unseen]
        advice = ("weight the joint angles (the rigid-body modes, at " + ("z = 1" if discrete else "s = 0") + ") "
                  if any(rigid) else "") + \
            ("weight outputs that move in the undamped flexible modes (tip or joint deflections, or the rates), "
             "or give the model damping" if not all(rigid) else "")
    if unseen:
        parts.append(f"{len(unseen)} mode(s) on the stability boundary ({'|z| = 1' if discrete else 'Re s = 0'}: "
                     f"rigid-body or undamped) {unseen_by}: {_fmt(unseen)}; {advice.strip()}")
    return "; ".join(parts)


def _fmt(eigs) -> str:
    vals = sorted(set(complex(round(e.real, 6), round(abs(e.imag), 6)) for e in eigs), key=abs)
    return ", ".join(f"{v.real:.6g}{'+/-' + format(v.imag, '.6g') + 'j' if v.imag else ''}" for v in vals[:6]) + \
        (", ..." if len(vals) > 6 else "")


def _stabilising(poles, discrete: bool) -> bool:
    p = np.asarray(poles, complex)
    return bool(np.all(np.abs(p) < 1.0)) if discrete else bool(np.all(p.real < 0.0))


def _solve(fn, what: str, *args, check=None, discrete: bool = True):
    errors = []
    for method in _methods():
        try:
            out = fn(*args, method=method)
        except Exception as exc:  # noqa: BLE001 - each back end raises its own types (LinAlgError, Slycot*)
            errors.append(f"{method}: {' '.join(str(exc).split())[:200]}")
            continue
        # a back end may return a solution that leaves a mode on the stability boundary (a rigid mode
        # the weight does not see, with modal damping elsewhere): that is not a stabilising solution
        if _stabilising(out[2], discrete):
            return out
        errors.append(f"{method}: the solution it returned is not stabilising")
    reason = check() if check is not None else ""
    if reason:
        raise ParameterError(f"{what}: no stabilising Riccati solution exists for these data: {reason}")
    raise SolverError(f"{what}: no stabilising Riccati solution ({'; '.join(errors)})")


def dlqr(A, B, Q, R):
    """``control.dlqr(A, B, Q, R)`` -> (K, S, closed-loop poles), by the module's back-end policy.

    Raises ParameterError when no stabilising solution exists (:func:`diagnose`), SolverError when
    both back ends fail on data that have one."""
    K, S, E = _solve(control.dlqr, "discrete LQR (control.dlqr)", A, B, Q, R,
                     check=lambda: diagnose(A, B, Q, discrete=True))
    return np.asarray(K), np.asarray(S), np.asarray(E)


def lqr(A, B, Q, R):
    """``control.lqr(A, B, Q, R)`` -> (K, S, closed-loop poles), by the module's back-end policy."""
    K, S, E = _solve(control.lqr, "continuous LQR (control.lqr)", A, B, Q, R,
                     check=lambda: diagnose(A, B, Q, discrete=False), discrete=False)
    return np.asarray(K), np.asarray(S), np.asarray(E)


def dlqe(A, G, C, QN, RN):
    """``control.dlqe(A, G, C, QN, RN)`` -> (L, P, observer poles), by the module's back-end policy."""
    def dual():  # the filter's Riccati equation is the LQR one of (A', C', G QN G')
        return diagnose(np.asarray(A).T, np.asarray(C).T, np.asarray(G) @ np.asarray(QN) @ np.asarray(G).T,
                        discrete=True, unmoved="are not seen by the sensors (undetectable: add sensors that see them)",
                        unseen_by="are not excited by the noise model",
                        advice="give those modes process or state noise (state_noise > 0)")
    L, P, E = _solve(control.dlqe, "discrete Kalman filter (control.dlqe)", A, G, C, QN, RN, check=dual)
    return np.asarray(L), np.asarray(P), np.asarray(E)
