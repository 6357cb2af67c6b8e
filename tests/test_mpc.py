"""Linear and nonlinear MPC (controllers/mpc.py, controllers/nmpc.py).

References independent of the code under test:

* the LQR of ``control.dlqr`` on the ZOH model of ``control.c2d`` (with no constraint active the
  MPC's first move must equal it), and the steady-state maps of ``lqr_design``;
* the actuator limits themselves (checked on every commanded torque of closed-loop runs, and by
  ``u_command`` never beyond the limit);
* finite differences of the RK4 map (for the NMPC's analytic sensitivities);
* IPOPT on the multiple-shooting NLP (the real-time iteration, iterated, must reach its optimum).

Closed-loop runs use the two-link test arm; the robustness runs design on 2 modes per link and
run on the nonlinear arm with 3 modes per link, reading only hub angles and joint deflections.
"""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from flexctrl.controllers.lqr import lqr_design
from flexctrl.controllers.base import Status
from flexctrl.controllers.mpc import QP_SOLVERS, LinearMPC, MPCSolution, MPCState, linear_mpc
from flexctrl.controllers.nmpc import extended_kalman_filter, nonlinear_mpc
from flexctrl.controllers.qp import LeastDistanceQP, QPSolver
from flexctrl.errors import ParameterError
from flexctrl.models.arm import arm_dynamics
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm
from flexctrl.simulation import Maneuver, metrics, simulate
from arms import two_link_arm

DT = 0.01
N = 50
LIMIT = 2.0  # N m: active during the test move
Q_OUT = {"theta1": 1e4, "theta2": 1e4, "theta1_dot": 1.0, "theta2_dot": 1.0,
         "tip_deflection1": 1e5, "tip_deflection2": 1e5}
R = 1e-2
MOVE = Maneuver(start=(0.0, 0.0), goal=(0.5, -0.3), duration=0.3)


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def model(arm):
    return coupled_model(arm, (0.0, 0.0), n_modes=2)


@pytest.fixture(scope="module")
def truth(arm):
    return arm_dynamics(arm, n_modes=3)


@pytest.fixture(scope="module")
def design_dynamics(arm):
    return arm_dynamics(arm, n_modes=2)


@pytest.fixture(scope="module")
def mpc_limited(model):
    return linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT)


@pytest.fixture(scope="module")
def nmpc(design_dynamics):
    return nonlinear_mpc(design_dynamics, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT)


def _q_matrix(model):
    C = np.asarray(model.ss.C)
    names = list(model.ss.output_labels)
    Qm = sum(w * np.outer(C[names.index(k)], C[names.index(k)]) for k, w in Q_OUT.items())
    return 0.5 * (Qm + Qm.T)


# --------------------------------------------------------------------------------------------
# Linear MPC: unconstrained = LQR
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shortcut", [True, False])
def test_unconstrained_first_move_is_the_dlqr_move(model, shortcut):
    """No constraint active, P = DARE: u_0 = u0 + u_s - K (x - x_s) with K from control.dlqr."""
    Qm = _q_matrix(model)
    sysd = control.c2d(model.ss, DT, method="zoh")
    K, _, _ = control.dlqr(np.asarray(sysd.A), np.asarray(sysd.B), Qm, R * np.eye(2))
    des = lqr_design(model, Qm, R, dt=DT)
    # torque limits present but far away: the solver path sees bounds, none active
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=1e3, shortcut=shortcut)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.normal(size=model.ss.nstates) * np.r_[np.full(6, 1e-2), np.full(6, 1e-1)]
        r = rng.normal(size=2) * 0.1
        sol = ctrl.solve(x, r)
        xs, us = des.Nx @ r, des.Nu @ r
        u_lqr = np.asarray(model.u0) + us - np.asarray(K) @ (x - xs)
        assert sol.status == "ok"
        assert sol.solver == ("unconstrained" if shortcut else "daqp")
        np.testing.assert_allclose(sol.u, u_lqr, rtol=1e-6, atol=1e-9 * np.abs(u_lqr).max())


@pytest.mark.parametrize("solver", ["qpoases", "qrqp", "osqp"])
def test_other_qp_solvers_agree_unconstrained(model, solver):
    if not ca.has_conic(solver):
        pytest.skip(f"{solver} not in this CasADi build")
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=1e3, shortcut=False, solver=solver)
    x = np.r_[0.01, -0.02, np.zeros(10)]
    sol = ctrl.solve(x, [0.0, 0.0])
    u_lqr = -ctrl.K @ x
    assert sol.ok and sol.solver == solver
    np.testing.assert_allclose(sol.u, u_lqr, rtol=1e-6, atol=1e-9)


def test_constrained_shortcut_and_solver_agree(model, mpc_limited):
    """With bounds active the shortcut must hand over to the solver (same plan either way)."""
    off = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, shortcut=False)
    x = np.r_[-0.5, 0.3, np.zeros(10)]
    a, b = mpc_limited.solve(x, [0.0, 0.0]), off.solve(x, [0.0, 0.0])
    assert a.ok and b.ok and a.solver == "daqp"
    assert np.max(np.abs(a.plan)) == pytest.approx(LIMIT)
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-9)


def test_least_distance_form_is_the_same_qp(model):
    """DAQP's least-distance form (qp.LeastDistanceQP) returns the QP's own solution and multipliers.

    Checked on a QP with every row type (torque box, rate rows, soft-limit rows with slacks), from a
    state that activates them, against qpOASES on the QP as it is and against the KKT conditions
    written in the original variables (CasADi's convention: H z + g + lam_x + A' lam_a = 0).
    """
    if not ca.has_conic("qpoases"):
        pytest.skip("qpoases not in this CasADi build")
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, torque_rate_limit=100.0,
                      soft_limits={"joint_deflection1": 0.006}, shortcut=False)
    cond = ctrl._condensed
    qp = cond.workspace()
    assert isinstance(qp, LeastDistanceQP)
    x, r = np.r_[-0.5, 0.3, np.zeros(10)], np.zeros(2)
    xs, us = ctrl.steady_state(r)
    cond.fill(qp, x - xs, xs, us, np.zeros(2))
    ref = QPSolver("ref_as_is", "qpoases", cond.H, cond.Acon, options={"terminationTolerance": 1e-14})
    for name in ("g", "lba", "uba", "lbx", "ubx"):
        getattr(ref, name)[:] = getattr(qp, name)
    assert qp.solve()[0] and ref.solve()[0]
    z, lx, la = qp.x, qp.lam_x, qp.lam_a
    active = int(np.sum(lx != 0) + np.sum(la != 0))
    assert active >= 5 and np.any(la != 0) and np.any(lx[:cond.nv] != 0)   # rows and bounds both active
    np.testing.assert_allclose(z, ref.x, atol=1e-9 * max(1.0, np.abs(ref.x).max()))
    np.testing.assert_allclose(lx, ref.lam_x, atol=1e-7 * np.abs(ref.lam_x).max())
    np.testing.assert_allclose(la, ref.lam_a, atol=1e-7 * max(np.abs(ref.lam_a).max(), 1e-300))
    stationarity = cond.H @ z + qp.g + lx + cond.Acon.T @ la
    assert np.max(np.abs(stationarity)) < 1e-9 * np.abs(qp.g).max()
    slack = 1e-9 * max(1.0, np.abs(z).max())
    assert np.all(z >= qp.lbx - slack) and np.all(z <= qp.ubx + slack)
    Az = cond.Acon @ z
    assert np.all(Az >= qp.lba - slack) and np.all(Az <= qp.uba + slack)



@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_dense=st.integers(1, 12), n_slack=st.integers(0, 3),
       m=st.integers(0, 8))
def test_least_distance_form_solves_random_qps(seed, n_dense, n_slack, m):
    """Random strictly convex QPs with boxes and rows, feasible by construction around a known point.

    Reference: the KKT conditions in the original variables, which fix the unique minimiser
    (stationarity H z + g + lam_x + A' lam_a = 0, feasibility, multiplier signs and complementarity:
    CasADi's convention, lam > 0 at an upper bound, < 0 at a lower one); and DAQP on the QP as it is.
    """
    rng = np.random.default_rng(seed)
    n = n_dense + n_slack
    F = rng.standard_normal((n_dense, n_dense))
    H = np.zeros((n, n))
    H[:n_dense, :n_dense] = F @ F.T + 0.1 * np.eye(n_dense)
    H[n_dense:, n_dense:] = np.diag(rng.uniform(0.5, 2.0, n_slack))
    A = rng.standard_normal((m, n))
    z_feas = rng.uniform(-1, 1, n)
    g = 3.0 * rng.standard_normal(n)  # pushes the unconstrained optimum out of the box
    lbx, ubx = z_feas - rng.uniform(0.05, 1.0, n), z_feas + rng.uniform(0.05, 1.0, n)
    lba, uba = A @ z_feas - rng.uniform(0.05, 1.0, m), A @ z_feas + rng.uniform(0.05, 1.0, m)
    ldp = LeastDistanceQP(f"ldp_{seed}_{n}_{m}", "daqp", H, A, n_dense)
    plain = QPSolver(f"plain_{seed}_{n}_{m}", "daqp", H, A)
    for q in (ldp, plain):
        q.g[:], q.lbx[:], q.ubx[:], q.lba[:], q.uba[:] = g, lbx, ubx, lba, uba
        assert q.solve()[0]
    z, lx, la = ldp.x, ldp.lam_x, ldp.lam_a
    tol = 1e-9 * max(1.0, np.abs(g).max(), np.abs(z).max())
    assert np.max(np.abs(H @ z + g + lx + A.T @ la)) <= tol
    Az = A @ z
    assert np.all(z >= lbx - tol) and np.all(z <= ubx + tol) and np.all(Az >= lba - tol) and np.all(Az <= uba + tol)
    for lam, v, lo, hi in ((lx, z, lbx, ubx), (la, Az, lba, uba)):
        assert np.all((lam <= tol) | (np.abs(v - hi) <= tol)) and np.all((lam >= -tol) | (np.abs(v - lo) <= tol))
    np.testing.assert_allclose(z, plain.x, atol=1e-9 * max(1.0, np.abs(z).max()))

def test_least_distance_form_rejects_a_coupled_slack_hessian():
    H = np.eye(3)
    H[0, 2] = H[2, 0] = 0.1
    with pytest.raises(ValueError, match="blkdiag"):
        LeastDistanceQP("bad", "daqp", H, np.zeros((0, 3)), 2)


# --------------------------------------------------------------------------------------------
# Linear MPC: limits in closed loop
# --------------------------------------------------------------------------------------------


def test_torque_limits_hold_in_closed_loop(model, mpc_limited):
    res = simulate(mpc_limited, model, t_final=2.0, reference=MOVE, torque_limit=LIMIT)
    m = metrics(res, MOVE, hold=0.4)  # settled by 1.6 s of the 2 s run
    assert np.max(np.abs(res.u_command)) <= LIMIT
    assert np.max(np.abs(res.u_command)) == pytest.approx(LIMIT)  # the limit is active
    assert m.failed_steps == 0
    assert all(m.settled) and max(m.settling_time) <= 1.6


def test_rate_limit_holds_in_closed_loop(model):
    rate = 40.0  # N m/s: 0.4 N m per sample
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, torque_rate_limit=rate)
    res = simulate(ctrl, model, t_final=1.5, reference=MOVE, torque_limit=LIMIT)
    du = np.diff(np.vstack([np.zeros(2), res.u_command]), axis=0)  # starts from the holding torque 0
    assert np.max(np.abs(du)) <= rate * DT * (1 + 1e-9)
    assert np.max(np.abs(du)) == pytest.approx(rate * DT)
    assert metrics(res, MOVE).failed_steps == 0


def test_impossible_rate_limit_is_reported_with_the_lqr_fallback(model):
    """Previous torque 5 N m, limit 2 N m, 0.1 N m per sample: infeasible for ~30 samples."""
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, torque_rate_limit=10.0,
                      initial_torque=[5.0, 0.0])
    res = simulate(ctrl, model, t_final=1.0, reference=MOVE, torque_limit=LIMIT)
    bad = [s for s in res.status if s != "ok"]
    assert len(bad) > 0 and all(s == Status.INFEASIBLE for s in bad)
    assert res.status[-1] == "ok"  # the plan resumes once the torque is back inside the box
    assert np.max(np.abs(res.u_command)) <= LIMIT  # the torque box wins over the rate box
    m = metrics(res, MOVE)
    assert m.failed_steps == len(bad)


def test_infeasible_hard_output_limit_falls_back_to_soft(model):
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT,
                      hard_limits={"joint_deflection1": 0.01})
    c = np.asarray(model.ss.C)[list(model.ss.output_labels).index("joint_deflection1")]
    x = np.zeros(12)
    x[8:10] = 30.0 * np.sign(c[2:4])  # link 1 bending fast: its joint deflection grows whatever the torque
    free = c @ ctrl.Ad @ x
    reach = np.sum(np.abs(c @ ctrl.Bd)) * LIMIT
    assert abs(free) - reach > 0.01  # premise: no admissible torque keeps the first predicted sample inside
    sol = ctrl.solve(x, [0.0, 0.0])
    assert not sol.ok and sol.status == Status.SOFTENED
    assert sol.reason.startswith("QP failed") and sol.reason.endswith("fallback: soft output limits")
    assert np.all(np.isfinite(sol.u)) and np.max(np.abs(sol.u)) <= LIMIT
    assert sol.slack > 1.0  # the plan violates the (now soft) limit, and says by how much


def test_shifted_fallback_uses_the_previous_plan(model):
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, torque_rate_limit=1e3,
                      fallback="shifted")
    x = np.r_[-0.2, 0.1, np.zeros(10)]
    good = ctrl.solve(x, [0.0, 0.0], u_prev=np.zeros(2))
    st = MPCState(x_hat=x, u_prev=good.u, plan=good.plan, plan_age=0)
    # previous torque far outside the box and a tiny rate: infeasible; falls back to plan[1]
    tight = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, torque_rate_limit=1e-3,
                       fallback="shifted")
    bad = tight.solve(x, [0.0, 0.0], u_prev=np.array([10.0, 0.0]), warm_start=st)
    assert bad.status == Status.INFEASIBLE and bad.reason.endswith("previous plan shifted")
    assert np.max(np.abs(bad.u)) <= LIMIT


def test_soft_deflection_limit_reduces_the_peak(model, mpc_limited):
    lim = 0.006
    soft = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT,
                      soft_limits={"joint_deflection1": lim})
    free = simulate(mpc_limited, model, t_final=1.5, reference=MOVE, torque_limit=LIMIT)
    held = simulate(soft, model, t_final=1.5, reference=MOVE, torque_limit=LIMIT)
    p_free = np.max(np.abs(free.output("joint_deflection1")))
    p_soft = np.max(np.abs(held.output("joint_deflection1")))
    assert p_free > 1.5 * lim
    assert p_soft < 0.7 * p_free and p_soft <= 1.05 * lim
    assert metrics(held, MOVE).failed_steps == 0


@pytest.mark.parametrize("slack", ["horizon", "stage"])
def test_soft_penalty_is_exact_when_the_hard_problem_is_feasible(model, slack):
    kw = dict(dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT)
    soft = linear_mpc(model, soft_limits={"joint_deflection1": 0.006}, slack=slack, **kw)
    hard = linear_mpc(model, hard_limits={"joint_deflection1": 0.006}, **kw)
    x = np.r_[-0.3, 0.2, np.zeros(10)]
    a, b = soft.solve(x, [0.0, 0.0]), hard.solve(x, [0.0, 0.0])
    assert a.ok and b.ok
    assert a.slack < 1e-6  # the L1 term drives the slack to zero, not just small
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-6)


def test_end_effector_tracking(arm, model):
    with pytest.raises(ParameterError, match="stretched"):  # (0, 0) is a kinematic singularity
        linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, tracking="end_effector")
    model = coupled_model(arm, (0.3, 0.9), n_modes=2)
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, tracking="end_effector")
    assert ctrl.tracking == ("ee_x", "ee_y")
    ee0 = np.array([model.y0[list(model.ss.output_labels).index(k)] for k in ("ee_x", "ee_y")])
    target = ee0 + np.array([-0.02, 0.15])  # [m]
    ref = Maneuver(start=tuple(ee0), goal=tuple(target), duration=0.3)
    x0 = np.zeros(model.ss.nstates)
    res = simulate(ctrl, model, t_final=2.0, reference=ref, x0=x0, torque_limit=LIMIT)
    np.testing.assert_allclose([res.output("ee_x")[-1], res.output("ee_y")[-1]], target, atol=2e-3)
    assert all(s == "ok" for s in res.status)


def test_state_is_explicit_and_runs_are_reproducible(model, mpc_limited):
    y0 = np.zeros(len(mpc_limited.sensors))
    s0 = mpc_limited.start(y0, [0.0, 0.0])
    y = y0 + 1e-3
    a = mpc_limited.step(s0, y, [0.4, -0.2])
    b = mpc_limited.step(s0, y, [0.4, -0.2])  # same state in, same answer out
    np.testing.assert_array_equal(a.u, b.u)
    assert a.state is not s0 and isinstance(a.state, MPCState)
    np.testing.assert_array_equal(s0.x_hat, mpc_limited.start(y0, [0.0, 0.0]).x_hat)
    with pytest.raises(Exception):
        s0.x_hat = None  # frozen


def test_linear_mpc_settles_the_nonlinear_three_mode_arm(model, truth, mpc_limited):
    res = simulate(mpc_limited, truth, t_final=2.0, reference=MOVE, torque_limit=LIMIT)
    m = metrics(res, MOVE, hold=0.4)  # settled by 1.6 s of the 2 s run
    assert np.max(np.abs(res.u_command)) <= LIMIT * (1 + 1e-9) and m.failed_steps == 0
    assert all(m.settled) and max(m.settling_time) <= 1.6
    assert max(m.residual_vibration_rms) < 0.02



def test_unconstrained_controller_is_the_mpc_while_no_limit_is_active(model, mpc_limited):
    """The linear form of the unconstrained law gives the MPC's own torques, sample by sample.

    It is the feedback law with the reference held over the horizon: an MPC with preview plans for
    the coming reference as well, which adds a feed-forward the loop's stability does not depend on.
    """
    small = Maneuver(start=(0.0, 0.0), goal=(0.02, -0.01), duration=0.5)   # far inside |tau| <= 2 N m
    lin = mpc_limited.unconstrained_controller()
    held = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=LIMIT, preview=False)
    a = simulate(held, model, t_final=1.0, reference=small)
    b = simulate(lin, model, t_final=1.0, reference=small)
    assert np.max(np.abs(a.u)) < 0.5 * LIMIT and all(s == "ok" for s in a.status)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9 * np.max(np.abs(a.u)))
    # and it is a LinearController the robustness tools accept: its closed loop on the design model
    # has the MPC's poles (LQR on the first move, Kalman filter): stable
    from flexctrl.robustness import closed_loop
    assert np.max(np.abs(closed_loop(lin, model).poles())) < 1.0
    bent = coupled_model(model.dynamics.arm, (0.3, 0.9), n_modes=2)   # (0, 0) is singular for the end effector
    with pytest.raises(ParameterError, match="joint angles"):
        linear_mpc(bent, dt=DT, horizon=N, Q=Q_OUT, R=R, tracking="end_effector").unconstrained_controller()

def test_gravity_holding_torque_and_absolute_limits(arm):
    """Under gravity the torques are absolute: at rest on target the MPC holds u0; limits apply to u0 + v."""
    g_arm = Arm(links=arm.links, payload=arm.payload, gravity=9.81)
    cfg = (0.4, -0.6)
    model = coupled_model(g_arm, cfg, n_modes=2)
    u0 = np.asarray(model.u0)
    assert np.min(np.abs(u0)) > 0.1  # a real holding torque
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=10.0, shortcut=False)
    sol = ctrl.solve(np.zeros(12), cfg)
    assert sol.ok
    np.testing.assert_allclose(sol.u, u0, rtol=1e-9, atol=1e-9)
    weak = 0.5 * np.max(np.abs(u0))  # a limit below the holding torque of one joint: saturate, say nothing wrong
    ctrl = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=R, torque_limit=weak)
    sol = ctrl.solve(np.zeros(12), cfg)
    assert sol.ok and np.max(np.abs(sol.plan)) == pytest.approx(weak)


# --------------------------------------------------------------------------------------------
# Nonlinear MPC
# --------------------------------------------------------------------------------------------


def test_rk4_sensitivities_match_finite_differences(nmpc, design_dynamics):
    from flexctrl.controllers.mpc.integration import _sx_rk4

    F = _sx_rk4(design_dynamics, DT, nmpc.substeps)
    rng = np.random.default_rng(3)
    x = np.r_[0.3, -0.4, rng.normal(size=4) * 1e-3, rng.normal(size=2), rng.normal(size=4) * 1e-2]
    u = np.array([0.7, -0.3])
    xf, Phi, Gam = nmpc.workspace().rk4_1(x[None, :], u[None, :])
    np.testing.assert_allclose(xf[0], np.asarray(F(x, u)).ravel(), rtol=1e-12, atol=1e-13)
    xs, us = ca.SX.sym("x", x.size), ca.SX.sym("u", 2)
    J = ca.Function("J", [xs, us], [ca.jacobian(F(xs, us), xs), ca.jacobian(F(xs, us), us)])
    Jx, Ju = (np.asarray(v) for v in J(x, u))
    np.testing.assert_allclose(Phi[0], Jx, rtol=1e-9, atol=1e-9 * np.abs(Jx).max())
    np.testing.assert_allclose(Gam[0], Ju, rtol=1e-9, atol=1e-9 * np.abs(Ju).max())
    h = 1e-6  # and AD itself against a central difference in one direction
    d = rng.normal(size=x.size)
    fd = (np.asarray(F(x + h * d, u)) - np.asarray(F(x - h * d, u))).ravel() / (2 * h)
    np.testing.assert_allclose(Phi[0] @ d, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_rti_iterated_reaches_the_ipopt_optimum(design_dynamics):
    kw = dict(dt=DT, horizon=10, Q=Q_OUT, R=R, torque_limit=LIMIT, full_state=True)
    rti = nonlinear_mpc(design_dynamics, **kw)
    ipopt = nonlinear_mpc(design_dynamics, real_time_iteration=False, **kw)
    x = np.zeros(design_dynamics.n_x)
    r = np.array([0.3, -0.2])
    a = rti.solve(x, r, sqp_iterations=25)
    b = ipopt.solve(x, r)
    assert a.status == "ok" and b.status == "ok"
    assert np.max(np.abs(b.plan)) == pytest.approx(LIMIT)  # the torque limit is active in the optimum
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-5)
    np.testing.assert_allclose(a.states, b.states, atol=1e-6)


def test_nmpc_settles_the_three_mode_arm_within_the_torque_limit(nmpc, truth):
    res = simulate(nmpc, truth, t_final=2.0, reference=MOVE, torque_limit=LIMIT)
    m = metrics(res, MOVE, hold=0.4)  # settled by 1.6 s of the 2 s run
    assert np.max(np.abs(res.u_command)) <= LIMIT
    assert m.failed_steps == 0
    assert all(m.settled) and max(m.settling_time) <= 1.6
    assert max(m.residual_vibration_rms) < 0.02
    assert nmpc.sensors == ("theta1", "theta2", "joint_deflection1", "joint_deflection2")


def test_nmpc_rate_limit_and_infeasible_start(design_dynamics):
    ctrl = nonlinear_mpc(design_dynamics, dt=DT, horizon=20, Q=Q_OUT, R=R, torque_limit=LIMIT,
                         torque_rate_limit=20.0, full_state=True)
    x = np.zeros(design_dynamics.n_x)
    sol = ctrl.solve(x, [0.4, -0.2], u_prev=np.zeros(2))
    assert sol.status == "ok" and np.max(np.abs(sol.u)) == pytest.approx(0.2)
    bad = ctrl.solve(x, [0.4, -0.2], u_prev=np.array([4.0, 0.0]))
    assert bad.status == Status.INFEASIBLE and "fallback" in bad.reason and np.max(np.abs(bad.u)) <= LIMIT
    assert isinstance(bad, MPCSolution) and bad.plan is None


def test_nmpc_gravity_target_is_the_static_equilibrium(arm):
    g_dyn = arm_dynamics(Arm(links=arm.links, payload=arm.payload, gravity=9.81), n_modes=2)
    ctrl = nonlinear_mpc(g_dyn, dt=DT, horizon=10, Q=Q_OUT, R=R, torque_limit=10.0, full_state=True,
                         configuration=(0.4, -0.6))
    r = np.array([0.4, -0.6])
    xs, us = ctrl.target(r)
    model = coupled_model(g_dyn.arm, r, n_modes=2)
    np.testing.assert_allclose(xs, model.x0, atol=1e-12)
    np.testing.assert_allclose(us, model.u0, atol=1e-12)
    sol = ctrl.solve(xs, r)  # at rest on target: hold it
    assert sol.status == "ok"
    np.testing.assert_allclose(sol.u, us, atol=1e-8)


def _zoh(A, B, dt):
    """ZOH discretisation by the block exponential (independent of control.c2d)."""
    n, m = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


def _kalman_reference(A, C, W, V):
    """Steady-state filter of the Riccati equation P = A P A' - A P C'(C P C' + V)^-1 C P A' + W, written here.

    Returns the a-priori covariance P, the current-estimator gain M = P C'(C P C' + V)^-1 and the
    a-posteriori covariance P - M C P.
    """
    P = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)
    S = C @ P @ C.T + V
    residual = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(S, C @ P @ A.T) + W - P
    assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(P))
    M = P @ C.T @ np.linalg.inv(S)
    return P, M, P - M @ C @ P


def test_ekf_tracks_the_design_model(design_dynamics):
    """From a wrong start, with torque and sensor noise, the EKF converges to the Kalman filter's accuracy.

    Truth: the same nonlinear model integrated by CVODES (not the filter's RK4), driven by the known
    torque plus white torque noise of the filter's process covariance, measured with white sensor
    noise of its measurement covariance (fixed seed). Reference: the steady-state Kalman filter of the
    model linearised at rest (CasADi Jacobians, ZOH by expm), solved here: its slowest error pole rho
    implies n samples to forget 99 % of the start, and its a-posteriori covariance the error left. An
    open-loop predictor (no correction), run on the same data, must fail the same check.
    """
    dyn, n_x = design_dynamics, design_dynamics.n_x
    QN, RN = 1e-2, 1e-6
    e0 = np.array([0.1, -0.08, 2e-3, -1e-3, 2e-3, 5e-4, 0.5, -0.5, 0.05, 0.05, 0.05, 0.05])  # start error
    ekf = extended_kalman_filter(dyn, dt=DT, process_noise=QN, measurement_noise=RN,
                                 initial_covariance=np.diag(4.0 * e0 ** 2))
    rows = [list(dyn.output_names).index(s) for s in ekf.sensors]
    x, u = ca.SX.sym("x", n_x), ca.SX.sym("u", 2)
    f = dyn.forward_dynamics(x, u)
    truth = ca.integrator("truth", "cvodes", {"x": x, "p": u, "ode": f}, 0.0, DT, {"abstol": 1e-12, "reltol": 1e-10})
    jac = ca.Function("linearisation", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(dyn.outputs(x), x)])
    Ac, Bc, H = (np.asarray(v) for v in jac(np.zeros(n_x), np.zeros(2)))
    A, B = _zoh(Ac, Bc, DT)
    H = H[rows]
    _, M, P_post = _kalman_reference(A, H, QN * B @ B.T + ekf.state_noise * np.eye(n_x), RN * np.eye(len(rows)))
    rho = np.max(np.abs(np.linalg.eigvals((np.eye(n_x) - M @ H) @ A)))
    n_conv = int(np.ceil(np.log(1e-2) / np.log(rho)))
    sigma = np.sqrt(np.diag(P_post))
    assert np.all(np.abs(e0[:2]) > 50 * sigma[:2])  # the start is far outside the filter's accuracy

    def run(correct: bool):
        rng = np.random.default_rng(7)
        xt = np.zeros(n_x)
        st = ekf.start(None, xt + e0)
        err, nees = [], []
        for k in range(n_conv + 150):
            y = np.asarray(dyn.outputs(xt)).ravel()[rows] + rng.normal(0.0, np.sqrt(RN), len(rows))
            xh, st = ekf.correct(st, y) if correct else (st.x, st)
            err.append(xh - xt)
            nees.append(err[-1] @ np.linalg.solve(st.P, err[-1]))
            uk = np.array([0.3 * np.sin(15 * k * DT), -0.1])
            st = ekf.predict(st, uk)
            xt = np.asarray(truth(x0=xt, p=uk + rng.normal(0.0, np.sqrt(QN), 2))["xf"]).ravel()
        err = np.array(err[n_conv:])
        return np.sqrt(np.mean(err ** 2, axis=0)) / sigma, float(np.mean(nees[n_conv:])), xt

    ratio, nees, xt = run(True)
    assert abs(xt[1]) > 1.0  # the arm did move far (large angles: the nonlinear model matters)
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio  # the optimal filter's error, not less, not more
    assert 0.5 * n_x < nees < 2.0 * n_x  # its own covariance is consistent with its error
    open_loop, _, _ = run(False)
    assert np.max(open_loop) > 100.0


def test_linear_mpc_terminal_cost_and_filter_solve_their_riccati_equations(model, mpc_limited):
    """P (terminal weight, default) solves the control DARE; the filter gain M the filter DARE.

    Written here: the ZOH model (expm), Q from the named output weights, the equations themselves.
    M is read from the MPC's own small-signal law (:meth:`LinearMPC.unconstrained_controller`,
    whose observer columns are A M + B Dc_y); the noise model is the documented default (torque
    noise 1e-2 through B, 1e-10 on every state, sensor noise 1e-4).
    """
    mpc = mpc_limited
    A, B = _zoh(np.asarray(model.ss.A), np.asarray(model.ss.B), DT)
    Q, Rm = _q_matrix(model), R * np.eye(2)
    P = mpc.P
    BPB = Rm + B.T @ P @ B
    residual = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(BPB, B.T @ P @ A) + Q - P
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(P))
    np.testing.assert_allclose(mpc.K, np.linalg.solve(BPB, B.T @ P @ A), rtol=0, atol=1e-8 * np.abs(mpc.K).max())
    assert np.max(np.abs(np.linalg.eigvals(A - B @ mpc.K))) < 1  # the stabilising solution

    n_x = A.shape[0]
    C = np.asarray(model.ss.C)[[list(model.ss.output_labels).index(s) for s in mpc.sensors]]
    ny = C.shape[0]
    lin = mpc.unconstrained_controller()
    M = np.linalg.solve(A, lin.Bc[:, :ny] - B @ lin.Dc[:, :ny])
    _, M_ref, _ = _kalman_reference(A, C, 1e-2 * B @ B.T + 1e-10 * np.eye(n_x), 1e-4 * np.eye(ny))
    np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-6 * np.abs(M_ref).max())


# --------------------------------------------------------------------------------------------
# Argument checking
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, word", [
    (dict(dt=0.0), "dt"),
    (dict(horizon=0), "horizon"),
    (dict(torque_limit=-1.0), "torque_limit"),
    (dict(torque_rate_limit=[1.0, 2.0, 3.0]), "torque_rate_limit"),
    (dict(soft_limits={"joint_deflection1": -0.1}), "soft_limits"),
    (dict(soft_limits={"nope": 0.1}), "nope"),
    (dict(sensors=("theta1", "bogus")), "bogus"),
    (dict(solver="gurobi_please"), "solver"),
    (dict(fallback="pray"), "fallback"),
    (dict(slack="sometimes"), "slack"),
    (dict(soft_limits={"joint_deflection1": 0.1}, soft_penalty=(1.0, 0.0)), "soft_penalty"),
    (dict(tracking=("theta1",)), "tracking"),
    (dict(R=[1.0, -1.0]), "R"),
])
def test_linear_mpc_rejects_bad_arguments(model, kwargs, word):
    base = dict(dt=DT, horizon=5, Q=Q_OUT, R=R)
    base.update(kwargs)
    with pytest.raises(ParameterError, match=word):
        linear_mpc(model, **base)


def test_bad_model_and_measurement(model, mpc_limited, design_dynamics):
    with pytest.raises(ParameterError, match="CoupledModel"):
        linear_mpc(design_dynamics, dt=DT, horizon=5, Q=1.0, R=1.0)
    with pytest.raises(ParameterError, match="ArmDynamics"):
        nonlinear_mpc(model, dt=DT, horizon=5, Q=1.0, R=1.0, torque_limit=None)
    with pytest.raises(ParameterError, match="measurement"):
        mpc_limited.step(mpc_limited.start(np.zeros(4), [0, 0]), np.zeros(3), [0, 0])
    with pytest.raises(ParameterError, match="reference"):
        mpc_limited.solve(np.zeros(12), [0, 0, 0])
    assert isinstance(mpc_limited, LinearMPC) and "daqp" in QP_SOLVERS
