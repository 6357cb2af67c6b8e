"""Benchmark: linear and nonlinear MPC of the two-link flexible arm (the package controllers/mpc/).

Problem: the two-link test arm, 2 modes per link (12 states, 2 torques), dt = 0.01 s, horizon
N = 50, Q on hub angles/rates and tip deflections, R = 1e-2, |tau_i| <= 2 N m (active during the
move). Closed loop: a 0.5 / -0.3 rad rest-to-rest move in 0.3 s, 150 samples.

1. Linear MPC, full controller step (Kalman filter on hub angles and joint deflections, QP with
   the exact unconstrained shortcut, warm start) on the linear design model. Median time per
   step over the run, and over the samples where a constraint was active (the QP solver ran).
   Also with ``shortcut=False`` (the solver at every sample). Target: <= 0.5 ms median.
2. QP solvers CasADi ships, on the QPs of that run (torque limits only; and torque limits + a
   soft joint-deflection limit + a rate limit): time per QP and the error of the first move and
   of the whole solution against a reference (the active set of the qpOASES solution, its
   equality-constrained KKT system solved exactly in numpy, then checked for primal feasibility
   and dual signs).
3. python-control ``control.optimal.solve_ocp`` on the same discretised problem (same horizon,
   weights, terminal cost, torque limits) at two states of the run: time per solve and the
   difference of its first move to ours, against the tolerance its cost gap implies (strong
   convexity: |U - U*| <= sqrt(2 dJ / lambda_min)). Target: MPC >= 1000x faster.
4. Nonlinear MPC (real-time iteration) on the nonlinear 2-mode arm (CVODES plant), full
   controller step with its extended Kalman filter; and IPOPT (converged) for a few samples.
   Target: <= 10 ms median per step.

Prints a table, then one line of JSON with the figures.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import statistics
import time
from pathlib import Path
import warnings

import casadi as ca
import control
import control.optimal as opt
import numpy as np

from flexctrl.controllers.mpc import linear_mpc
from flexctrl.controllers.qp import LeastDistanceQP, QPSolver
from flexctrl.controllers.nmpc import nonlinear_mpc
from flexctrl.models.arm import arm_dynamics
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm
from flexctrl.simulation import Maneuver

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from arms import two_link_arm  # noqa: E402 - the arm the tests verify is the arm measured here

DT, N, LIMIT, R = 0.01, 50, 2.0, 1e-2
Q_OUT = {"theta1": 1e4, "theta2": 1e4, "theta1_dot": 1.0, "theta2_dot": 1.0,
         "tip_deflection1": 1e5, "tip_deflection2": 1e5}
MOVE = Maneuver(start=(0.0, 0.0), goal=(0.5, -0.3), duration=0.3)
STEPS = 150
PC_MAXITER = 100  # SLSQP iterations for python-control (~1 s each here: finite-difference gradients)


def make_arm() -> Arm:
    return two_link_arm(damping_ratio=0.01)


def ms(v) -> float:
    return round(1e3 * float(v), 4)


# --------------------------------------------------------------------------------------------
# 1. linear MPC closed loop
# --------------------------------------------------------------------------------------------


def linear_closed_loop(ctrl, model, record=False):
    """Run the move on the linear design model; time ctrl.step only."""
    sysd = control.c2d(model.ss, DT)
    Ad, Bd, C = np.asarray(sysd.A), np.asarray(sysd.B), np.asarray(model.ss.C)
    rows = [list(model.ss.output_labels).index(s) for s in ctrl.sensors]
    x = np.zeros(model.ss.nstates)
    y0 = np.asarray(model.y0)
    st = ctrl.start((y0 + C @ x)[rows], MOVE(0.0))
    times, solvers, statuses, qps = [], [], [], []
    for k in range(STEPS):
        y = (y0 + C @ x)[rows]
        r = MOVE(k * DT)
        if record:  # the QP this step will solve (state estimate after the correction)
            xh = ctrl.estimator.correct(st.x_hat, y)
            qps.append((xh, r, st.u_prev.copy()))
        t0 = time.perf_counter()
        out = ctrl.step(st, y, r)
        times.append(time.perf_counter() - t0)
        statuses.append(out.status)
        solvers.append("solver" if out.state.z is not None and np.any(out.state.lam_x) else "shortcut")
        st = out.state
        x = Ad @ x + Bd @ (out.u - model.u0)
    return np.array(times), solvers, statuses, qps


# --------------------------------------------------------------------------------------------
# 2. QP solver comparison
# --------------------------------------------------------------------------------------------


def polished(H, A, g, lba, uba, lbx, ubx, z, lam_x, lam_a):
    """Exact solution on the active set of (z, lam): the KKT system solved in numpy, then checked.

    Returns (z, primal violation, dual sign violation); z is None when a check fails.
    Stationarity H z + g + E' mu = 0 with the active rows E: mu >= 0 on upper, <= 0 on lower bounds.
    """
    n = H.shape[0]
    rows, val, side = [], [], []

    def classify(values, lo, hi, normals):
        # active = within a relative 1e-7 of a finite bound (the multipliers only confirm it below)
        for i, v in enumerate(values):
            tol = 1e-7 * max(1.0, abs(v))
            if np.isfinite(hi[i]) and v >= hi[i] - tol:
                rows.append(normals(i)); val.append(hi[i]); side.append(1.0)
            elif np.isfinite(lo[i]) and v <= lo[i] + tol:
                rows.append(normals(i)); val.append(lo[i]); side.append(-1.0)

    classify(z, lbx, ubx, lambda i: np.eye(n)[i])
    if A.size:
        classify(A @ z, lba, uba, lambda i: A[i])
    E = np.array(rows).reshape(-1, n)
    m = E.shape[0]
    K = np.block([[H, E.T], [E, np.zeros((m, m))]])
    # symmetric equilibration: the slack weights make diag(H) span ~12 decades
    d = 1.0 / np.sqrt(np.maximum(np.abs(np.diag(H)), 1e-300))
    e = 1.0 / np.maximum(np.linalg.norm(E * d[None, :], axis=1), 1e-300) if m else np.zeros(0)
    D = np.concatenate([d, e])
    rhs = np.concatenate([-g, np.array(val, float)])
    sol = D * np.linalg.solve(D[:, None] * K * D[None, :], D * rhs)
    zz, mu = sol[:n], sol[n:]
    viol = max(np.max(lbx - zz), np.max(zz - ubx),
               np.max(lba - A @ zz) if A.size else -np.inf, np.max(A @ zz - uba) if A.size else -np.inf)
    dual = float(np.max(-np.array(side) * mu)) if m else 0.0
    ok = viol <= 1e-9 * max(1.0, np.max(np.abs(zz))) and dual <= 1e-9 * max(1.0, np.max(np.abs(g)))
    return (zz if ok else None), float(viol), dual


def qp_comparison(cond, qps, us_of, solvers):
    """Replay the recorded QPs of `cond` with every solver; reference = polished qpOASES answer."""
    H, A = cond.H, cond.Acon
    data = []
    q = cond.workspace()  # the condensed QP's own buffers (controllers/mpc/condensed.py)
    for xh, r, u_prev in qps:
        xs, us = us_of(r)
        cond.fill(q, xh - xs, xs, us, u_prev)
        data.append(tuple(np.array(v) for v in (q.g, q.lba, q.uba, q.lbx, q.ubx)))
    ref_solver = QPSolver("ref", "qpoases", H, A, options={"terminationTolerance": 1e-14})
    refs, worst_viol, n_active = [], 0.0, []
    for g, lba, uba, lbx, ubx in data:
        for name, v in zip(("g", "lba", "uba", "lbx", "ubx"), (g, lba, uba, lbx, ubx)):
            getattr(ref_solver, name)[:] = v
        ok, why, _ = ref_solver.solve()
        z, lx, la = ref_solver.x.copy(), ref_solver.lam_x.copy(), ref_solver.lam_a.copy()
        zz, viol, dual = polished(H, A, g, lba, uba, lbx, ubx, z, lx, la)
        worst_viol = max(worst_viol, viol)
        if zz is None:
            raise RuntimeError(f"reference check failed (primal {viol:.1e}, dual {dual:.1e})")
        refs.append(zz)
        n_active.append(int(np.sum(np.abs(lx) > 0) + np.sum(np.abs(la) > 0)))
    rows = []
    # daqp twice: as flexctrl calls it (least-distance form, qp.LeastDistanceQP) and on the QP as it is
    variants = [(n, "ldp" if n == "daqp" else "as is") for n in solvers]
    if "daqp" in solvers:
        variants.insert(solvers.index("daqp") + 1, ("daqp", "as is"))
    for name, form in variants:
        label = {"ldp": f"{name} (least-distance)", "as is": name if name != "daqp" else "daqp (QP as is)"}[form]
        if not ca.has_conic(name):
            rows.append(dict(solver=label, available=False))
            continue
        try:
            s = (LeastDistanceQP(f"cmp_{name}_ldp", name, H, A, cond.nv) if form == "ldp"
                 else QPSolver(f"cmp_{name}", name, H, A))
        except Exception as exc:  # noqa: BLE001 - report, do not stop the benchmark
            rows.append(dict(solver=label, available=True, error=str(exc).splitlines()[0][:80]))
            continue
        times, err_u, err_z, fails = [], 0.0, 0.0, 0
        with quiet_stdout():  # OSQP prints "Polishing not needed" from C whatever its verbosity
            for (g, lba, uba, lbx, ubx), zref in zip(data, refs):
                err_u, err_z, fails = _replay_one(s, cond, g, lba, uba, lbx, ubx, zref, times, err_u, err_z, fails)
        rows.append(dict(solver=label, available=True, median_ms=ms(np.median(times)), max_ms=ms(np.max(times)),
                         err_first_move=err_u, err_plan=err_z, failures=fails))
    return rows, worst_viol, n_active, refs


def _replay_one(s, cond, g, lba, uba, lbx, ubx, zref, times, err_u, err_z, fails):
    """Solve one recorded QP with solver wrapper `s`; update the timing list and error maxima."""
    for nm, v in zip(("g", "lba", "uba", "lbx", "ubx"), (g, lba, uba, lbx, ubx)):
        getattr(s, nm)[:] = v
    s.x0[:] = 0.0
    t0 = time.perf_counter()
    ok, _, _ = s.solve()
    times.append(time.perf_counter() - t0)
    if not ok:
        return err_u, err_z, fails + 1
    err_u = max(err_u, float(np.max(np.abs(s.x[:cond.n_u] - zref[:cond.n_u]))))
    err_z = max(err_z, float(np.max(np.abs(s.x[:cond.nv] - zref[:cond.nv]))))
    return err_u, err_z, fails


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level writes to stdout (file descriptor 1) inside the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)


def hpipm_sparse(ctrl, qps, refs_u):
    """HPIPM (structure-exploiting IPM) on the sparse multiple-shooting form of the torque-limited QP.

    HPIPM cannot take the dense condensed QP (its CasADi interface needs the OCP structure), so it
    gets variables [e_0, v_0, e_1, v_1, ..., e_N] and the dynamics as equality rows. Returns
    (median ms, max ms, max first-move error vs the reference, failures).
    """
    A, B, Q, Rm, P = ctrl.Ad, ctrl.Bd, ctrl.Q, ctrl.R, ctrl.P
    nx, nu = B.shape
    blk = nx + nu
    nz = N * blk + nx
    H = np.zeros((nz, nz))
    G = np.zeros((N * nx, nz))
    for k in range(N):
        o = k * blk
        H[o:o + nx, o:o + nx] = 2 * Q
        H[o + nx:o + blk, o + nx:o + blk] = 2 * Rm
        G[k * nx:(k + 1) * nx, o:o + nx] = A
        G[k * nx:(k + 1) * nx, o + nx:o + blk] = B
        G[k * nx:(k + 1) * nx, o + blk:o + blk + nx] = -np.eye(nx)
    H[N * blk:, N * blk:] = 2 * P
    scale = 1.0 / np.max(np.diag(H))
    tol = 1e-8  # 1e-10 is never reached within 100 iterations (measured); 1e-8 is
    opts = {"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [0] * (N + 1),
            "hpipm": {"iter_max": 100, "res_g_max": tol, "res_b_max": tol, "res_d_max": tol, "res_m_max": tol},
            "error_on_fail": False}
    Hs, Gs = ca.sparsify(ca.DM(H * scale)), ca.sparsify(ca.DM(G))
    S = ca.conic("hpipm_sparse", "hpipm", {"h": Hs.sparsity(), "a": Gs.sparsity()}, opts)
    times, err, fails = [], 0.0, 0
    for (xh, r, _), uref in zip(qps, refs_u):
        xs, us = ctrl.steady_state(r)
        lbx = np.full(nz, -np.inf)
        ubx = np.full(nz, np.inf)
        lbx[:nx] = ubx[:nx] = xh - xs
        for k in range(N):
            o = k * blk + nx
            lbx[o:o + nu] = -ctrl.torque_limit - ctrl.u0 - us
            ubx[o:o + nu] = ctrl.torque_limit - ctrl.u0 - us
        t0 = time.perf_counter()
        sol = S(h=Hs, a=Gs, g=np.zeros(nz), lba=np.zeros(N * nx), uba=np.zeros(N * nx), lbx=lbx, ubx=ubx)
        times.append(time.perf_counter() - t0)
        if not S.stats()["success"]:
            fails += 1
        z = np.asarray(sol["x"]).ravel()
        err = max(err, float(np.max(np.abs(z[nx:nx + nu] - uref))))
    return ms(np.median(times)), ms(np.max(times)), err, fails


# --------------------------------------------------------------------------------------------
# 3. python-control
# --------------------------------------------------------------------------------------------


def ocp_cost(ctrl, x, r, U):
    """The MPC objective of torque sequence U (N, n) from deviation state x, as python-control sums it."""
    xs, us = ctrl.steady_state(r)
    J, e = 0.0, x - xs
    for u in U:
        v = u - ctrl.u0 - us
        J += e @ ctrl.Q @ e + v @ ctrl.R @ v
        e = ctrl.Ad @ e + ctrl.Bd @ v
    return J + e @ ctrl.P @ e


def python_control_first_move(ctrl, x, r, maxiter):
    """control.optimal.solve_ocp on the same discretised problem: (plan (N, n) [N m], seconds, success)."""
    xs, us = ctrl.steady_state(r)
    nx = ctrl.Ad.shape[0]
    sys_ = control.ss(ctrl.Ad, ctrl.Bd, np.eye(nx), np.zeros((nx, 2)), DT)
    cost = opt.quadratic_cost(sys_, ctrl.Q, ctrl.R, x0=xs, u0=us)
    term = opt.quadratic_cost(sys_, ctrl.P, np.zeros((2, 2)), x0=xs, u0=us)
    cons = [opt.input_range_constraint(sys_, -ctrl.torque_limit - ctrl.u0, ctrl.torque_limit - ctrl.u0)]
    timepts = DT * np.arange(N + 1)  # N moves; the (N+1)-th input only meets the terminal cost (weight 0)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = opt.solve_ocp(sys_, timepts, x, cost, cons, terminal_cost=term, print_summary=False,
                            initial_guess=np.tile(us, (N + 1, 1)).T, minimize_method="SLSQP",
                            minimize_options={"ftol": 1e-12, "maxiter": maxiter})
    el = time.perf_counter() - t0
    return np.asarray(res.inputs)[:, :N].T + ctrl.u0, el, bool(res.success)


# --------------------------------------------------------------------------------------------
# 4. nonlinear MPC
# --------------------------------------------------------------------------------------------


def nonlinear_closed_loop(ctrl, dyn, steps):
    x = ca.SX.sym("x", dyn.n_x)
    u = ca.SX.sym("u", dyn.n_links)
    plant = ca.integrator("plant", "cvodes", {"x": x, "p": u, "ode": dyn.forward_dynamics(x, u)}, 0.0, DT,
                          {"abstol": 1e-10, "reltol": 1e-9})
    names = list(dyn.output_names)
    rows = None if ctrl.full_state else [names.index(s) for s in ctrl.sensors]
    xk = np.zeros(dyn.n_x)

    def meas(xv):
        return xv.copy() if rows is None else np.asarray(dyn.outputs(xv)).ravel()[rows]

    st = ctrl.start(meas(xk), MOVE(0.0))
    times, statuses = [], []
    for k in range(steps):
        t0 = time.perf_counter()
        out = ctrl.step(st, meas(xk), MOVE(k * DT))
        times.append(time.perf_counter() - t0)
        statuses.append(out.status)
        st = out.state
        xk = np.asarray(plant(x0=xk, p=out.u)["xf"]).ravel()
    return np.array(times), statuses, xk


_T0 = time.perf_counter()


def log(msg: str) -> None:
    """Progress on stderr (the table and the JSON line go to stdout)."""
    print(f"[{time.perf_counter() - _T0:7.1f} s] {msg}", file=sys.stderr, flush=True)


def main() -> None:
    log("linear MPC closed loop")
    arm = make_arm()
    model = coupled_model(arm, (0.0, 0.0), n_modes=2)
    t0 = time.perf_counter()
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT)
    t_build = time.perf_counter() - t0
    linear_closed_loop(ctrl, model)  # warm-up (first calls allocate)
    times, used, statuses, qps = linear_closed_loop(ctrl, model, record=True)
    solved = np.array([s == "solver" for s in used])
    ctrl_ns = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, shortcut=False)
    times_ns, _, statuses_ns, _ = linear_closed_loop(ctrl_ns, model)
    lin = dict(
        build_s=round(t_build, 3), median_ms=ms(np.median(times)), p90_ms=ms(np.percentile(times, 90)),
        max_ms=ms(np.max(times)), constrained_steps=int(solved.sum()),
        median_constrained_ms=ms(np.median(times[solved])) if solved.any() else None,
        median_unconstrained_ms=ms(np.median(times[~solved])) if (~solved).any() else None,
        no_shortcut_median_ms=ms(np.median(times_ns)), no_shortcut_p90_ms=ms(np.percentile(times_ns, 90)),
        all_ok=all(s == "ok" for s in statuses + statuses_ns),
    )

    log("QP solver comparison")
    # 2. QP solvers (torque limits only; then with soft deflection + rate limits)
    candidates = ["daqp", "qpoases", "osqp", "proxqp", "piqp", "highs", "qrqp", "ipqp"]
    qp_rows, viol_a, act_a, refs_a = qp_comparison(ctrl._condensed, qps, ctrl.steady_state, candidates)
    hp_med, hp_max, hp_err, hp_fail = hpipm_sparse(ctrl, qps, [z[:2] for z in refs_a])
    qp_rows.append(dict(solver="hpipm (sparse OCP form)", available=True, median_ms=hp_med, max_ms=hp_max,
                        err_first_move=hp_err, err_plan=float("nan"), failures=hp_fail))
    ctrl_b = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, torque_rate_limit=100.0,
                        soft_limits={"joint_deflection1": 0.006})
    _, _, _, qps_b = linear_closed_loop(ctrl_b, model, record=True)
    # HiGHS did not return within 400 s on this set (measured): left out rather than hang the run
    qp_rows_b, viol_b, act_b, _ = qp_comparison(ctrl_b._condensed, qps_b, ctrl_b.steady_state,
                                                [c for c in candidates if c != "highs"])
    qp_rows_b.append(dict(solver="highs", available=True, error="not run: did not return within 400 s (hangs)"))

    log(f"python-control solve_ocp at 2 states (up to {PC_MAXITER} SLSQP iterations each)")
    # 3. python-control at two states of the run (moving, unconstrained; torque-limited). Tolerance:
    # the objective is strongly convex (lambda_min of its Hessian), so a feasible plan whose cost
    # exceeds the optimum by dJ lies within sqrt(2 dJ / lambda_min) of it: that bound is the
    # tolerance for python-control's first move (SLSQP stops on its iteration limit).
    cond = ctrl._condensed
    Hv = cond.H[:cond.nv, :cond.nv] / cond.scale
    lam_min = float(np.linalg.eigvalsh(0.5 * Hv)[0])  # J = v' (Hv / 2) v + ...
    pc = []
    # a running state for its solver workspace (a stateless solve builds a fresh one, ~0.8 ms)
    ws_state = ctrl.start(np.zeros(len(ctrl.sensors)), MOVE(0.0))
    for k in (10, 25):
        xh, r, u_prev = qps[k]
        ours = ctrl.solve(xh, r, u_prev=u_prev, warm_start=ws_state)
        t_ours = min(timeit_once(lambda: ctrl.solve(xh, r, u_prev=u_prev, warm_start=ws_state)) for _ in range(20))
        plan_pc, t_pc, ok = python_control_first_move(ctrl, xh, r, PC_MAXITER)
        gap = ocp_cost(ctrl, xh, r, plan_pc) - ocp_cost(ctrl, xh, r, ours.plan)
        bound = float(np.sqrt(2.0 * max(gap, 0.0) / lam_min))
        diff = float(np.max(np.abs(plan_pc[0] - ours.u)))
        pc.append(dict(step=k, python_control_s=round(t_pc, 2), ours_solve_ms=ms(t_ours),
                       speedup_same_state=round(t_pc / t_ours), first_move_diff=diff,
                       cost_gap=float(gap), tolerance_from_gap=bound, within_tolerance=bool(diff <= bound + 1e-9),
                       python_control_converged=ok, limit_active=bool(np.max(np.abs(ours.plan)) >= LIMIT - 1e-9)))
    t_pc_med = statistics.median(p["python_control_s"] for p in pc)
    speedup = t_pc_med / (lin["median_ms"] * 1e-3)

    log("nonlinear MPC (RTI) closed loop")
    # 4. nonlinear MPC
    dyn = arm_dynamics(arm, n_modes=2)
    t0 = time.perf_counter()
    nm = nonlinear_mpc(dyn, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT)
    t_nbuild = time.perf_counter() - t0
    nonlinear_closed_loop(nm, dyn, 5)  # warm-up
    nt, nst, xf = nonlinear_closed_loop(nm, dyn, STEPS)
    t0 = time.perf_counter()
    nm_ip = nonlinear_mpc(dyn, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, real_time_iteration=False,
                          full_state=True)
    t_ibuild = time.perf_counter() - t0
    log("nonlinear MPC (IPOPT), 3 samples")
    it, ist, _ = nonlinear_closed_loop(nm_ip, dyn, 3)
    nl = dict(build_s=round(t_nbuild, 2), median_ms=ms(np.median(nt)), p90_ms=ms(np.percentile(nt, 90)),
              max_ms=ms(np.max(nt)), all_ok=all(s == "ok" for s in nst),
              final_theta=[round(float(v), 4) for v in xf[:2]],
              ipopt_build_s=round(t_ibuild, 2), ipopt_median_ms=ms(np.median(it)),
              ipopt_all_ok=all(s == "ok" for s in ist))

    # ---- report ----
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"linear MPC, two-link arm, 12 states, 2 torques, N = {N}, dt = {DT} s, |tau| <= {LIMIT} N m "
          f"(load average {load:.2f} on {os.cpu_count()} CPUs)")
    print(f"{'closed-loop step (observer + QP)':<46}{'median ms':>11}{'p90 ms':>9}{'max ms':>9}")
    print(f"{'  all 150 samples':<46}{lin['median_ms']:>11.3f}{lin['p90_ms']:>9.3f}{lin['max_ms']:>9.3f}")
    print(f"{'  samples with an active constraint (' + str(lin['constrained_steps']) + ')':<46}"
          f"{lin['median_constrained_ms'] or float('nan'):>11.3f}")
    print(f"{'  samples without (exact shortcut)':<46}{lin['median_unconstrained_ms'] or float('nan'):>11.3f}")
    print(f"{'  shortcut=False (QP solver every sample)':<46}{lin['no_shortcut_median_ms']:>11.3f}"
          f"{lin['no_shortcut_p90_ms']:>9.3f}")
    for title, rows_, viol, act in (("torque limits", qp_rows, viol_a, act_a),
                                    ("torque + rate limits + soft deflection limit", qp_rows_b, viol_b, act_b)):
        print(f"\nQP solvers on the {len(act)} QPs of the run, {title} (reference: polished active set, "
              f"primal violation {viol:.1e}; active constraints up to {max(act)})")
        print(f"{'solver':<24}{'median ms':>11}{'max ms':>9}{'|du0| max':>12}{'|dU| max':>11}{'fails':>7}")
        for r_ in rows_:
            if not r_.get("available", True) or "error" in r_:
                print(f"{r_['solver']:<24}  {r_.get('error', 'not available')}")
                continue
            print(f"{r_['solver']:<24}{r_['median_ms']:>11.3f}{r_['max_ms']:>9.3f}{r_['err_first_move']:>12.1e}"
                  f"{r_['err_plan']:>11.1e}{r_['failures']:>7d}")
    print(f"\npython-control control.optimal.solve_ocp (SLSQP, ftol 1e-12, at most {PC_MAXITER} iterations), "
          "same problem")
    print(f"{'sample':<8}{'python-control s':>17}{'ours (solve) ms':>16}{'|du0| N m':>12}{'tol from gap':>14}"
          f"{'cost gap':>11}{'limit active':>14}")
    for p in pc:
        print(f"{p['step']:<8}{p['python_control_s']:>17.2f}{p['ours_solve_ms']:>16.3f}{p['first_move_diff']:>12.1e}"
              f"{p['tolerance_from_gap']:>14.1e}{p['cost_gap']:>11.1e}{str(p['limit_active']):>14}")
    print(f"speed-up (python-control median solve / our median closed-loop step): {speedup:,.0f}x; "
          f"same state, solve vs solve: " + ", ".join(f"{p['speedup_same_state']:,}x" for p in pc))
    print(f"\nnonlinear MPC (RTI, EKF on hub angles + joint deflections), nonlinear 2-mode arm: median "
          f"{nl['median_ms']:.2f} ms, p90 {nl['p90_ms']:.2f} ms, max {nl['max_ms']:.2f} ms, build {nl['build_s']} s, "
          f"all ok {nl['all_ok']}, final theta {nl['final_theta']}")
    print(f"nonlinear MPC (IPOPT, converged, full state): median {nl['ipopt_median_ms']:.0f} ms over 3 samples "
          f"(build {nl['ipopt_build_s']} s)")
    tgt = dict(linear_median_le_0p5ms=lin["median_ms"] <= 0.5,
               linear_constrained_median_le_0p5ms=(lin["median_constrained_ms"] or 0) <= 0.5,
               speedup_ge_1000=speedup >= 1000, nmpc_median_le_10ms=nl["median_ms"] <= 10.0,
               python_control_agrees=all(p["within_tolerance"] for p in pc))
    print("targets: " + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in tgt.items()))
    print(json.dumps({
        "benchmark": "mpc_two_link", "n_states": 12, "horizon": N, "dt": DT, "torque_limit": LIMIT,
        "load_average": round(load, 2), "linear_mpc": lin,
        "qp_solvers_torque_limits": qp_rows, "qp_solvers_with_soft_and_rate": qp_rows_b,
        "python_control": pc, "speedup_vs_python_control": round(speedup, 0), "nonlinear_mpc": nl,
        "targets": tgt, "default_qp_solver": "daqp",
    }))


def timeit_once(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
