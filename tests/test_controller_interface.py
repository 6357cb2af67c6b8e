"""One controller interface (issue 13): Status enum, one MPC solution type, per-state workspaces shared
descriptions can run in threads with, xc0 as a matrix, a read-only QP_SOLVERS, and Riccati failures
whose error type and message are true.

References are computed here independently of the code under test: a serial run for the threaded
one, least squares (numpy.linalg.lstsq) for the initial observer state, the DARE residual for the
gain, and left eigenvectors (not the PBH rank test the code uses) for controllability.
"""

from __future__ import annotations

import json
import pickle
import sys
import threading

import control
import numpy as np
import pytest

from flexctrl.controllers.base import ControllerStep, LinearController, Status
from flexctrl.controllers.kalman import noise_covariance
from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.controllers.mpc import QP_SOLVERS, MPCSolution, linear_mpc
from flexctrl.controllers.mpc.estimators import EKFState
from flexctrl.controllers.nmpc import extended_kalman_filter, nonlinear_mpc
from flexctrl.controllers.riccati import diagnose
from flexctrl.errors import ParameterError, SolverError
from flexctrl.models.arm import arm_dynamics
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm
from arms import two_link_arm

DT = 0.01
LIMIT = 2.0
Q_OUT = {"theta1": 1e4, "theta2": 1e4, "theta1_dot": 1.0, "theta2_dot": 1.0,
         "tip_deflection1": 1e5, "tip_deflection2": 1e5}


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def model(arm):
    return coupled_model(arm, (0.0, 0.0), n_modes=2)


@pytest.fixture(scope="module")
def dyn(arm):
    return arm_dynamics(arm, n_modes=2)


# --------------------------------------------------------------------------------------------
# Status and the one solution type
# --------------------------------------------------------------------------------------------


def test_status_is_a_str_enum_that_compares_and_prints_as_its_value():
    assert Status.OK == "ok" and str(Status.OK) == "ok" and f"{Status.INFEASIBLE}" == "infeasible"
    assert json.dumps([Status.OK, Status.SOLVER_FAILED]) == '["ok", "solver_failed"]'
    assert sum(s != "ok" for s in (Status.OK, Status.SOFTENED, Status.INFEASIBLE)) == 2
    assert {s.value for s in Status} == {"ok", "softened", "infeasible", "solver_failed"}


def test_both_mpcs_return_mpc_solution_with_status_and_reason(model, dyn):
    lin = linear_mpc(model, dt=DT, horizon=10, Q=Q_OUT, R=1e-2, torque_limit=LIMIT, torque_rate_limit=10.0)
    non = nonlinear_mpc(dyn, dt=DT, horizon=10, Q=Q_OUT, R=1e-2, torque_limit=LIMIT, torque_rate_limit=10.0,
                        full_state=True)
    x_lin, x_non = np.zeros(model.ss.nstates), np.zeros(dyn.n_x)
    good = [lin.solve(x_lin, [0.1, 0.0], u_prev=np.zeros(2)), non.solve(x_non, [0.1, 0.0], u_prev=np.zeros(2))]
    # previous torque 5 N m: the 2 N m box is out of reach at 0.1 N m per sample
    bad = [lin.solve(x_lin, [0.1, 0.0], u_prev=np.array([5.0, 0.0])),
           non.solve(x_non, [0.1, 0.0], u_prev=np.array([5.0, 0.0]))]
    for sol in good:
        assert isinstance(sol, MPCSolution) and sol.status is Status.OK and sol.ok and sol.reason == ""
        assert sol.plan.shape == (10, 2)
    for sol in bad:
        assert isinstance(sol, MPCSolution) and sol.status is Status.INFEASIBLE and not sol.ok
        assert sol.reason.startswith("infeasible") and sol.reason.endswith("fallback: LQR within the actuator limits")
        assert sol.plan is None and sol.solver == "lqr"
        assert sol.u[0] == pytest.approx(LIMIT)  # where rate and torque boxes contradict, the torque box wins
    assert good[1].states.shape == (11, dyn.n_x) and good[0].states is None


def test_a_step_carries_the_status_and_reason_of_its_solve(model):
    ctrl = linear_mpc(model, dt=DT, horizon=10, Q=Q_OUT, R=1e-2, torque_limit=LIMIT, torque_rate_limit=10.0,
                      initial_torque=[5.0, 0.0])
    st = ctrl.start(np.zeros(len(ctrl.sensors)), [0.0, 0.0])
    out = ctrl.step(st, np.zeros(len(ctrl.sensors)), [0.0, 0.0])
    assert isinstance(out, ControllerStep) and out.status is Status.INFEASIBLE
    assert "joint 1 cannot reach the torque limit" in out.reason and out.u[0] == pytest.approx(LIMIT)


def test_torque_limit_is_optional_in_both_mpcs(model, dyn):
    lin = linear_mpc(model, dt=DT, horizon=10, Q=Q_OUT, R=1e-2)
    non = nonlinear_mpc(dyn, dt=DT, horizon=10, Q=Q_OUT, R=1e-2, full_state=True)
    assert lin.torque_limit is None and non.torque_limit is None
    x = np.zeros(dyn.n_x)
    x[:2] = [-0.5, 0.3]  # far from the target: the unlimited first move is large ...
    u_free = non.solve(x, [0.0, 0.0]).u
    assert np.max(np.abs(u_free)) > 2 * LIMIT
    u_lim = non.with_torque_limit(LIMIT).solve(x, [0.0, 0.0]).u  # ... and the limit, once given, holds
    assert np.max(np.abs(u_lim)) == pytest.approx(LIMIT)
    xl = np.r_[-0.5, 0.3, np.zeros(10)]
    assert np.max(np.abs(lin.solve(xl, [0.0, 0.0]).u)) > 2 * LIMIT


# --------------------------------------------------------------------------------------------
# Workspaces: one description, many states, several threads
# --------------------------------------------------------------------------------------------


def _linear_run(ctrl, model, goal, steps=40):
    sysd = control.c2d(model.ss, DT)
    Ad, Bd, C = np.asarray(sysd.A), np.asarray(sysd.B), np.asarray(model.ss.C)
    rows = [list(model.ss.output_labels).index(s) for s in ctrl.sensors]
    x, y0 = np.zeros(model.ss.nstates), np.asarray(model.y0)
    st = ctrl.start((y0 + C @ x)[rows], [0.0, 0.0])
    us = []
    for _ in range(steps):
        out = ctrl.step(st, (y0 + C @ x)[rows], goal)
        st = out.state
        us.append(out.u)
        x = Ad @ x + Bd @ (out.u - model.u0)
    return np.array(us)


def _nonlinear_run(ctrl, goal, steps=15):
    plant = ctrl.workspace().rk4_1  # its own integrator buffers: the plant is the design model
    names = list(ctrl.dynamics.output_names)
    rows = [names.index(s) for s in ctrl.sensors]
    x = np.zeros(ctrl.dynamics.n_x)
    st = ctrl.start(np.asarray(ctrl.dynamics.outputs(x)).ravel()[rows], [0.0, 0.0])
    us = []
    for _ in range(steps):
        out = ctrl.step(st, np.asarray(ctrl.dynamics.outputs(x)).ravel()[rows], goal)
        st = out.state
        us.append(out.u)
        x = plant(x[None, :], out.u[None, :])[0][0]
    return np.array(us)


def _in_two_threads(run, goals):
    results, errors = [None, None], []
    barrier = threading.Barrier(2)

    def work(i):
        try:
            barrier.wait()
            results[i] = run(goals[i])
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: interleave inside the steps
    try:
        threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(old)
    assert not errors, errors
    return results


def test_a_shared_linear_mpc_in_two_threads_gives_the_serial_results(model):
    """Torque-limited moves (the QP solver runs, so its buffers are in use) in opposite directions."""
    ctrl = linear_mpc(model, dt=DT, horizon=20, Q=Q_OUT, R=1e-2, torque_limit=LIMIT, torque_rate_limit=50.0,
                      soft_limits={"joint_deflection1": 0.01}, shortcut=False)
    goals = ([0.5, -0.3], [-0.4, 0.2])
    serial = [_linear_run(ctrl, model, g) for g in goals]
    assert np.max(np.abs(serial[0])) == pytest.approx(LIMIT)  # premise: constraints active
    threaded = _in_two_threads(lambda g: _linear_run(ctrl, model, g), goals)
    for a, b in zip(serial, threaded):
        np.testing.assert_array_equal(a, b)


def test_a_shared_nonlinear_mpc_with_its_ekf_in_two_threads_gives_the_serial_results(dyn):
    ctrl = nonlinear_mpc(dyn, dt=DT, horizon=15, Q=Q_OUT, R=1e-2, torque_limit=LIMIT)
    goals = ([0.5, -0.3], [-0.4, 0.2])
    serial = [_nonlinear_run(ctrl, g) for g in goals]
    threaded = _in_two_threads(lambda g: _nonlinear_run(ctrl, g), goals)
    for a, b in zip(serial, threaded):
        np.testing.assert_array_equal(a, b)


def test_start_gives_every_state_its_own_workspace(model, dyn):
    lin = linear_mpc(model, dt=DT, horizon=10, Q=Q_OUT, R=1e-2, torque_limit=LIMIT)
    y = np.zeros(len(lin.sensors))
    a, b = lin.start(y, [0, 0]), lin.start(y, [0, 0])
    assert a.workspace is not b.workspace and a.workspace.qp is not b.workspace.qp
    assert lin.step(a, y, [0.3, 0.0]).state.workspace is a.workspace
    ekf = extended_kalman_filter(dyn, dt=DT)
    s1, s2 = ekf.start(None, np.zeros(dyn.n_x)), ekf.start(None, np.zeros(dyn.n_x))
    assert isinstance(s1, EKFState) and s1.workspace is not s2.workspace


# --------------------------------------------------------------------------------------------
# LinearController.xc0 as a matrix
# --------------------------------------------------------------------------------------------


def test_lqg_xc0_is_a_matrix_giving_the_least_squares_observer_start(model):
    sensors = ("theta1", "theta2", "joint_deflection1", "tip_deflection2")
    d = lqr_design(model, {"theta1": 100.0, "theta2": 100.0}, 1.0, dt=DT, integral=True)
    c = lqg(d, sensors=sensors)
    n_x, n_c = model.ss.nstates, c.Ac.shape[0]
    assert isinstance(c.xc0, np.ndarray) and c.xc0.shape == (n_c, len(sensors) + 2)
    rng = np.random.default_rng(4)
    y, r = c.y0 + rng.normal(size=len(sensors)) * 1e-2, c.r0 + np.array([0.1, -0.2])
    rows = [list(model.ss.output_labels).index(s) for s in sensors]
    x_ls = np.linalg.lstsq(np.asarray(model.ss.C)[rows], y - c.y0, rcond=None)[0]  # min-norm least squares
    xc = c.start(y, r).xc
    np.testing.assert_allclose(xc[:n_x], x_ls, atol=1e-12 * max(1.0, np.abs(x_ls).max()))
    np.testing.assert_array_equal(xc[n_x:], 0.0)  # integrators start empty
    clone = pickle.loads(pickle.dumps(c))  # data, not a closure
    np.testing.assert_array_equal(clone.start(y, r).xc, xc)


def test_mpc_unconstrained_controller_starts_where_the_mpc_does(model):
    mpc = linear_mpc(model, dt=DT, horizon=10, Q=Q_OUT, R=1e-2)
    lin = mpc.unconstrained_controller()
    y = mpc.y0 + np.linspace(-1e-2, 1e-2, len(mpc.sensors))
    np.testing.assert_allclose(lin.start(y, [0.1, 0.2]).xc, mpc.start(y, [0.1, 0.2]).x_hat, atol=1e-15)


def test_linear_controller_rejects_a_callable_or_misshapen_xc0():
    kw = dict(name="c", dt=DT, sensors=("theta1",), n_joints=1, Ac=np.zeros((2, 2)), Bc=np.zeros((2, 2)),
              Cc=np.zeros((1, 2)), Dc=np.zeros((1, 2)), y0=np.zeros(1), r0=np.zeros(1), u0=np.zeros(1))
    with pytest.raises(ParameterError, match="xc0"):
        LinearController(xc0=lambda yd, rd: np.zeros(2), **kw)
    with pytest.raises(ParameterError, match=r"\(2, 2\)"):
        LinearController(xc0=np.zeros((2, 1)), **kw)


# --------------------------------------------------------------------------------------------
# QP_SOLVERS, noise covariances, steady-state maps
# --------------------------------------------------------------------------------------------


def test_qp_solvers_is_read_only_and_solver_options_do_not_leak(model):
    before = {k: dict(v) for k, v in QP_SOLVERS.items()}
    with pytest.raises(TypeError):
        QP_SOLVERS["mine"] = {}
    with pytest.raises(TypeError):
        QP_SOLVERS["daqp"]["daqp"]["primal_tol"] = 1.0
    assert {"daqp", "qpoases", "osqp"} <= set(QP_SOLVERS)
    linear_mpc(model, dt=DT, horizon=5, Q=Q_OUT, R=1e-2, solver="qpoases", solver_options={"printLevel": "low"})
    assert {k: dict(v) for k, v in QP_SOLVERS.items()} == before


def test_one_covariance_parser_for_lqg_the_mpc_filter_and_the_ekf(model, dyn):
    np.testing.assert_array_equal(noise_covariance("q", 2.0, 3), 2.0 * np.eye(3))
    np.testing.assert_array_equal(noise_covariance("q", [1.0, 2.0], 2), np.diag([1.0, 2.0]))
    bad = [[1.0, 2.0], [2.0, 1.0]]  # symmetric, eigenvalues 3 and -1
    d = lqr_design(model, {"theta1": 100.0, "theta2": 100.0}, 1.0, dt=DT)
    with pytest.raises(ParameterError, match="measurement_noise"):
        lqg(d, sensors=("theta1", "theta2"), measurement_noise=bad)
    with pytest.raises(ParameterError, match="measurement_noise"):
        linear_mpc(model, dt=DT, horizon=5, Q=Q_OUT, R=1e-2, sensors=("theta1", "theta2"),
                   observer={"measurement_noise": bad})
    with pytest.raises(ParameterError, match="measurement_noise"):
        extended_kalman_filter(dyn, dt=DT, sensors=("theta1", "theta2"), measurement_noise=bad)


def test_lqr_and_mpc_share_the_steady_state_maps(model):
    d = lqr_design(model, {"theta1": 100.0, "theta2": 100.0}, 1.0, dt=DT)
    mpc = linear_mpc(model, dt=DT, horizon=5, Q=Q_OUT, R=1e-2)
    np.testing.assert_array_equal(d.Nx, mpc.Nx)
    np.testing.assert_array_equal(d.Nu, mpc.Nu)
    A, B, C = (np.asarray(m) for m in (model.ss.A, model.ss.B, model.ss.C))
    rows = [list(model.ss.output_labels).index(f"theta{i}") for i in (1, 2)]
    np.testing.assert_allclose(A @ d.Nx + B @ d.Nu, 0.0, atol=1e-9 * np.abs(A).max())  # at rest
    np.testing.assert_allclose(C[rows] @ d.Nx, np.eye(2), atol=1e-12)                  # at the target


# --------------------------------------------------------------------------------------------
# Riccati failures: one rule, true messages
# --------------------------------------------------------------------------------------------


def test_unweighted_rigid_modes_are_a_parameter_error_naming_the_method_and_the_fix(model, dyn):
    Q_tip = {"tip_deflection2": 1.0}  # the rigid rotations (z = 1) go unseen
    discrete = r"discrete LQR design.*\|z\| = 1.*weight the joint angles \(the rigid-body modes, at z = 1\)"
    continuous = r"continuous LQR design.*Re s = 0.*weight the joint angles \(the rigid-body modes, at s = 0\)"
    with pytest.raises(ParameterError, match=discrete):
        lqr_design(model, Q_tip, 1.0, dt=DT)
    with pytest.raises(ParameterError, match=continuous) as exc:
        lqr_design(model, Q_tip, 1.0, dt=DT, method="continuous")
    assert "discrete" not in str(exc.value)
    with pytest.raises(ParameterError, match="joint angles"):
        linear_mpc(model, dt=DT, horizon=5, Q=Q_tip, R=1e-2)
    with pytest.raises(ParameterError, match="joint angles"):
        nonlinear_mpc(dyn, dt=DT, horizon=5, Q=Q_tip, R=1e-2, full_state=True)


def test_undamped_three_link_arm_lqr_on_the_joint_angles(arm):
    """The issue's case: three copies of link 2, 3 modes each, zeta = 0, Q on the three joint angles.

    With the scipy-then-slycot policy the design succeeds: the gain satisfies the DARE, and its slowest
    closed-loop pole sits just inside the unit circle. That pole is an undamped flexible mode the three
    torques can barely move (identical links): ``diagnose`` names it, and its left eigenvector is (to
    rounding) orthogonal to every torque's input column.
    """
    link = two_link_arm().links[1]
    three = Arm(links=(link, link, link), payload=arm.payload)
    m3 = coupled_model(three, (0.0, 0.0, 0.0), n_modes=3)
    d = lqr_design(m3, {"theta1": 100.0, "theta2": 100.0, "theta3": 100.0}, 1e-2, dt=DT)
    A, B, Q, R, K = d.Ad, d.Bd, d.Q, d.R, d.gain
    S = control.dare(A, B, Q, R)[0]
    res = A.T @ S @ A - S - A.T @ S @ B @ np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A) + Q
    assert np.abs(res).max() < 1e-9 * np.abs(S).max()
    np.testing.assert_allclose(K, np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A), rtol=1e-6,
                               atol=1e-8 * np.abs(K).max())
    rho = np.max(np.abs(d.poles))
    assert 1.0 - 1e-4 < rho < 1.0
    why = diagnose(A, B, Q, discrete=True)
    assert "uncontrollable" in why
    w, W = np.linalg.eig(A.T)  # left eigenvectors of A
    on_circle = np.abs(np.abs(w) - 1.0) < 1e-9
    reach = np.abs(W.conj().T @ B).max(axis=1) / (np.linalg.norm(W, axis=0) * np.abs(B).max())
    flexible = on_circle & (np.abs(w.imag) > 0)
    ranked = np.sort(reach[flexible])
    weakest = int(np.argmin(np.where(flexible, reach, np.inf)))
    assert ranked[0] < 1e-3 * ranked[2]  # one pair is reached ~1000x more weakly than any other mode
    assert f"{w[weakest].real:.6g}" in why and f"{abs(w[weakest].imag):.6g}" in why


def test_an_uncontrollable_marginal_mode_is_a_parameter_error_not_a_solver_error():
    A = np.diag([1.0, 0.5])
    B = np.array([[0.0], [1.0]])  # the mode at z = 1 cannot be moved
    from flexctrl.controllers import riccati
    with pytest.raises(ParameterError, match="uncontrollable") as exc:
        riccati.dlqr(A, B, np.eye(2), np.eye(1))
    assert not isinstance(exc.value, SolverError)


def test_the_nmpc_stage_cache_is_bounded_and_clearable():
    from flexctrl.controllers.mpc.integration import STAGE_FUNCTIONS_CACHED, _stage_function
    from flexctrl.controllers.nmpc import clear_stage_cache

    _stage_function((1,), False)
    assert _stage_function.cache_info().maxsize == STAGE_FUNCTIONS_CACHED and _stage_function.cache_info().currsize >= 1
    clear_stage_cache()
    assert _stage_function.cache_info().currsize == 0
