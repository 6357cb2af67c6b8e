"""Controllers and closed-loop simulation (issue 4): PD, LQR/LQI/LQG, shaping, simulate."""

from __future__ import annotations

import shutil

import control
import numpy as np
import scipy.linalg
import pytest

from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.errors import ParameterError
from flexctrl.controllers.pd import joint_pd
from flexctrl.controllers.shaping import input_shaper
from flexctrl.models.arm import arm_dynamics
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness.closed_loop import closed_loop, closed_loop_modes
from flexctrl.simulation import Maneuver, metrics, simulate
from arms import two_link_arm

DT = 0.002


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def design(arm):
    return coupled_model(arm, [0.0, 0.0], n_modes=2)


@pytest.fixture(scope="module")
def truth(arm):
    return arm_dynamics(arm, n_modes=3)


def _pd():
    # kd2 stays small: sampled derivative feedback on joint 2 destabilises a light, stiff relative
    # mode of the 3-mode truth plant (its stator is a point mass) once kd2 * dt / J_eff > ~2.
    return joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)


def _lqi(design):
    d = lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3},
                   1.0, dt=DT, integral=True, integral_weight=100.0)
    return lqg(d, sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])


def test_lqr_gain_satisfies_the_riccati_optimality_conditions(design):
    # Independent of any Riccati solver: the cost matrix of the loop the gain closes is the solution
    # of a Lyapunov equation, and an optimal gain must equal (R + B'PB)^-1 B'PA for that P.
    Q = np.diag(np.linspace(1.0, 12.0, 12))
    R = np.diag([0.5, 2.0])
    d = lqr_design(design, Q, [0.5, 2.0], dt=DT)
    sysd = control.c2d(design.ss, DT, method="zoh")
    A, B = np.asarray(sysd.A), np.asarray(sysd.B)
    Acl = A - B @ d.K
    assert np.all(np.abs(np.linalg.eigvals(Acl)) < 1)
    P = scipy.linalg.solve_discrete_lyapunov(Acl.T, Q + d.K.T @ R @ d.K)
    K_opt = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(d.K, K_opt, rtol=1e-7, atol=1e-9 * np.abs(K_opt).max())


def _rows(model, names):
    labels = list(model.ss.output_labels)
    return [labels.index(n) for n in names]


def _zoh(A, B, dt):
    """ZOH discretisation by the block exponential (independent of control.c2d)."""
    n, m = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


@pytest.mark.parametrize("integral", [False, True])
def test_continuous_lqr_satisfies_the_riccati_conditions_and_runs_sampled(design, integral):
    """method="continuous": the gain is the continuous LQ(I) optimum; sampled, it tracks like the continuous loop.

    Independent of any Riccati solver: the augmentation z' = r - theta and Q = sum w c_y' c_y are
    built here from the model's named outputs; for the closed loop A - B K the cost matrix P solves
    a Lyapunov equation, and the optimal gain must equal R^-1 B' P. The sampled run (simulate on the
    linear design model, exact ZOH) must follow the continuous closed loop, built here with the
    steady-state maps solved here, to O(dt), and end on the reference.
    """
    weights = {"theta1": 100.0, "theta2": 100.0, "tip_deflection1": 10.0}
    d = lqr_design(design, weights, 1.0, dt=DT, integral=integral, integral_weight=100.0, method="continuous")
    A, B = np.asarray(design.ss.A), np.asarray(design.ss.B)
    C = np.asarray(design.ss.C)
    n_x, n = B.shape
    Ct = C[_rows(design, ["theta1", "theta2"])]
    Q = sum(w * np.outer(C[r], C[r]) for w, r in zip(weights.values(), _rows(design, list(weights))))
    R = np.eye(n)
    if integral:  # z = integral of (r - theta), weighted by integral_weight
        A = np.block([[A, np.zeros((n_x, n))], [-Ct, np.zeros((n, n))]])
        B = np.vstack([B, np.zeros((n, n))])
        Q = scipy.linalg.block_diag(Q, 100.0 * np.eye(n))
    Acl = A - B @ d.K
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    P = scipy.linalg.solve_continuous_lyapunov(Acl.T, -(Q + d.K.T @ R @ d.K))
    K_opt = np.linalg.solve(R, B.T @ P)
    np.testing.assert_allclose(d.K, K_opt, rtol=1e-7, atol=1e-9 * np.abs(K_opt).max())

    # the sampled loop it runs as: ZOH plant, z+ = z + dt (r - theta) (forward Euler)
    Ad, Bd = _zoh(np.asarray(design.ss.A), np.asarray(design.ss.B), DT)
    if integral:
        Ad = np.block([[Ad, np.zeros((n_x, n))], [-DT * Ct, np.eye(n)]])
        Bd = np.vstack([Bd, np.zeros((n, n))])
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(np.linalg.eigvals(Ad - Bd @ d.K)), atol=1e-9)
    assert np.max(np.abs(d.poles)) < 1

    # steady state at the target: A x_s + B u_s = 0, theta(x_s) = r (solved here)
    S = np.block([[np.asarray(design.ss.A), np.asarray(design.ss.B)], [Ct, np.zeros((n, n))]])
    N = np.linalg.solve(S, np.vstack([np.zeros((n_x, n)), np.eye(n)]))
    Nx, Nu = N[:n_x], N[n_x:]
    Kx = d.K[:, :n_x]
    Br = np.vstack([np.asarray(design.ss.B) @ (Nu + Kx @ Nx)] + ([np.eye(n)] if integral else []))
    Cth = np.hstack([Ct, np.zeros((n, A.shape[0] - n_x))])
    c = lqg(d, sensors=["theta1", "theta2"])
    man = Maneuver(start=(0.0, 0.0), goal=(0.3, -0.2), duration=0.5)
    tau = 1.0 / np.min(-np.log(np.abs(d.poles)) / DT)  # slowest time constant of the sampled loop [s]
    res = simulate(c, design, t_final=man.duration + 12.0 * tau, reference=man)
    cont = control.forced_response(control.ss(Acl, Br, Cth, 0), T=res.t, U=res.reference.T)
    theta = np.column_stack([res.output("theta1"), res.output("theta2")])
    assert np.max(np.abs(theta - cont.outputs.T)) < 0.01 * 0.3  # emulation error O(dt) against the move
    np.testing.assert_allclose(theta[-1], man.goal, atol=1e-4)  # at most e^-12 of the move is left


def test_output_weights_build_Q_from_named_outputs(design):
    d = lqr_design(design, {"theta1": 1.0, "theta2": 1.0, "tip_deflection2": 3.0}, 1.0, dt=DT)
    C = np.asarray(design.ss.C)
    rows = [list(design.ss.output_labels).index(n) for n in ("theta1", "theta2", "tip_deflection2")]
    expected = sum(w * np.outer(C[r], C[r]) for w, r in zip((1.0, 1.0, 3.0), rows))
    np.testing.assert_allclose(d.Q, expected)
    with pytest.raises(ValueError, match="joint angles"):
        lqr_design(design, {"tip_deflection2": 3.0}, 1.0, dt=DT)


@pytest.mark.parametrize("integral", [False, True])
def test_lqg_separation_principle(design, integral):
    d = lqr_design(design, {"theta1": 100.0, "theta2": 100.0}, 1.0, dt=DT, integral=integral)
    c = lqg(d, sensors=["theta1", "theta2", "tip_deflection1"])
    poles = np.sort_complex(closed_loop(c, design).poles())
    expected = np.sort_complex(np.concatenate([np.linalg.eigvals(d.Ad - d.Bd @ d.K), c.info["observer_poles"]]))
    np.testing.assert_allclose(poles, expected, atol=1e-9)
    assert np.max(np.abs(poles)) < 1


def test_simulate_linear_equals_closed_loop_response(design):
    """simulate() on the linear plant and control.forced_response of closed_loop() agree."""
    c = _lqi(design)
    man = Maneuver(start=(0.0, 0.0), goal=(0.3, -0.2), duration=0.5)
    res = simulate(c, design, t_final=1.0, reference=man)
    cl = closed_loop(c, design)
    resp = control.forced_response(cl, T=res.t, U=res.reference.T)
    y = resp.outputs[list(cl.output_labels).index("tip_deflection2")]
    np.testing.assert_allclose(res.output("tip_deflection2"), y, atol=1e-12)


def _slowest_time_constant(controller, arm, configuration) -> float:
    """1 / min |Re s| [s] of the sampled loop's poles on the 3-mode linearisation at ``configuration``."""
    z = closed_loop(controller, coupled_model(arm, configuration, n_modes=3)).poles().astype(complex)
    assert np.max(np.abs(z)) < 1
    return 1.0 / np.min(-np.log(np.abs(z)) / DT)


# Zero steady-state error, checked tightly: a run of the move plus 12 slowest time constants (of the
# loop linearised at the goal) leaves e^-10 ~ 5e-5 of any error at the end of the move when the
# last two begin, so the joints must hold a band of 1e-4 rad over those two time constants. An offset (no integral action where it is
# needed) cannot pass; the old 2 % band at 4.5 s accepted 0.012 rad for the LQI.
ZERO_ERROR_BAND = 1e-4  # rad


def _assert_zero_error(res, man, tau):
    m = metrics(res, man, settling_band=ZERO_ERROR_BAND / max(abs(g - s) for g, s in zip(man.goal, man.start)),
                hold=2.0 * tau)
    assert m.failed_steps == 0 and not m.diverged
    assert all(m.settled), (m.steady_state_error, m.settling_time)
    assert max(m.steady_state_error) < ZERO_ERROR_BAND


@pytest.mark.slow
@pytest.mark.parametrize("which", ["pd", "lqi"])
def test_rest_to_rest_on_nonlinear_truth_settles(which, arm, design, truth):
    c = _pd() if which == "pd" else _lqi(design)
    man = Maneuver(start=(0.0, 0.0), goal=(0.6, -0.4), duration=1.0)
    tau = _slowest_time_constant(c, arm, man.goal)
    res = simulate(c, truth, t_final=man.duration + 12.0 * tau, reference=man)
    _assert_zero_error(res, man, tau)
    # and the move settles into the usual 2 % band well before the tight one
    assert max(metrics(res, man).settling_time) < man.duration + 5.0 * tau


@pytest.mark.slow
def test_lqi_has_zero_error_on_a_softer_truth(arm, design):
    """Joint stiffnesses at 0.7x the design's on the nonlinear 3-mode truth: the LQI still ends on the goal."""
    from flexctrl.robustness.uncertainty import with_parameters

    soft = with_parameters(arm, {f"joint_stiffness{j + 1}": 0.7 * link.joint_stiffness
                                 for j, link in enumerate(arm.links)})
    assert soft.links[0].joint_stiffness == pytest.approx(140.0) and soft.links[1].joint_stiffness == pytest.approx(70.0)
    c = _lqi(design)
    man = Maneuver(start=(0.0, 0.0), goal=(0.6, -0.4), duration=1.0)
    tau = _slowest_time_constant(c, soft, man.goal)
    res = simulate(c, arm_dynamics(soft, n_modes=3), t_final=man.duration + 12.0 * tau, reference=man)
    _assert_zero_error(res, man, tau)


def test_lqi_rejects_a_constant_torque_disturbance(arm, design):
    """A constant torque d added to the plant input (loop written here, 3-mode linear truth, exact ZOH).

    The LQI must end with theta = r exactly; the same design without integral action keeps an offset
    (which shows the disturbance is large enough for the check to mean something).
    """
    plant = coupled_model(arm, [0.0, 0.0], n_modes=3)
    Ad, Bd = _zoh(np.asarray(plant.ss.A), np.asarray(plant.ss.B), DT)
    C, y0 = np.asarray(plant.ss.C), np.asarray(plant.y0)
    d = np.array([0.4, -0.25])  # N m, constant, unknown to the controller
    r = np.array([0.2, -0.1])
    weights = {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3}
    sensors = ["theta1", "theta2", "joint_deflection1", "joint_deflection2"]
    final = {}
    for integral in (True, False):
        c = lqg(lqr_design(design, weights, 1.0, dt=DT, integral=integral, integral_weight=100.0), sensors=sensors)
        tau = _slowest_time_constant(c, arm, [0.0, 0.0])
        rows = _rows(plant, sensors)
        x = np.zeros(Ad.shape[0])
        st = c.start(y0[rows], r)
        for _ in range(int(round(10.0 * tau / DT))):
            y = y0 + C @ x
            out = c.step(st, y[rows], r)
            st = out.state
            x = Ad @ x + Bd @ (out.u + d)
        final[integral] = (y0 + C @ x)[_rows(plant, ["theta1", "theta2"])]
    np.testing.assert_allclose(final[True], r, rtol=0, atol=ZERO_ERROR_BAND)
    assert np.max(np.abs(final[False] - r)) > 10 * ZERO_ERROR_BAND


def _dare_filter(A, C, W, V):
    """A-priori covariance of the steady-state Kalman filter: P = A P A' - A P C'(C P C' + V)^-1 C P A' + W."""
    P = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)
    S = C @ P @ C.T + V
    residual = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(S, C @ P @ A.T) + W - P
    assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(P))  # the equation as written here holds
    return P


def test_lqg_kalman_gain_solves_the_filter_riccati_equation(design):
    """The LQG observer (predictor form, x_hat+ = A x_hat + B u + L (y - C x_hat)) has the Kalman gain.

    L is read from the controller's own matrices (its observer rows), the noise model is the one
    the docstring states (torque noise through B_d, state_noise on every state, sensor noise), and
    the reference solves the filter Riccati equation written here; independently of any Riccati
    solver, L must also be optimal for the error covariance its own loop produces (a Lyapunov
    equation): L = A P_L C' (C P_L C' + V)^-1.
    """
    sensors = ["theta1", "theta2", "joint_deflection1", "joint_deflection2"]
    c = lqg(lqr_design(design, {"theta1": 400.0, "theta2": 400.0}, 1.0, dt=DT), sensors=sensors,
            process_noise=[1e-2, 4e-3], measurement_noise=[1e-6, 1e-6, 1e-5, 1e-5], state_noise=1e-10)
    A, B = _zoh(np.asarray(design.ss.A), np.asarray(design.ss.B), DT)
    Cs = np.asarray(design.ss.C)[_rows(design, sensors)]
    n_x = A.shape[0]
    W = B @ np.diag([1e-2, 4e-3]) @ B.T + 1e-10 * np.eye(n_x)
    V = np.diag([1e-6, 1e-6, 1e-5, 1e-5])
    L = c.Bc[:n_x, :len(sensors)]  # no integral states: the controller state is the estimate
    P = _dare_filter(A, Cs, W, V)
    L_ref = A @ P @ Cs.T @ np.linalg.inv(Cs @ P @ Cs.T + V)
    np.testing.assert_allclose(L, L_ref, rtol=0, atol=1e-6 * np.abs(L_ref).max())
    F = A - L @ Cs
    assert np.max(np.abs(np.linalg.eigvals(F))) < 1
    P_L = scipy.linalg.solve_discrete_lyapunov(F, W + L @ V @ L.T)
    np.testing.assert_allclose(L, A @ P_L @ Cs.T @ np.linalg.inv(Cs @ P_L @ Cs.T + V), rtol=0,
                               atol=1e-6 * np.abs(L).max())


@pytest.mark.slow
def test_shaped_reference_leaves_less_vibration(design, truth):
    """ZVD on the PD loop's lightly damped closed-loop modes (rigid and flexible) cuts residual vibration."""
    c = _pd()
    wn, zeta = closed_loop_modes(c, design)
    light = zeta < 0.3
    assert np.any(wn[light] > 20.0)  # flexible modes are among them, not only the PD's rigid-body mode
    shaper = input_shaper("zvd", omega=list(wn[light]), zeta=list(zeta[light]))
    step = Maneuver(start=(0.0, 0.0), goal=(0.3, -0.2), duration=0.0)
    runs = {tag: simulate(c, truth, t_final=shaper.duration + 3.0, reference=step, **kw)
            for tag, kw in (("plain", {}), ("shaped", {"shaper": shaper}))}
    m = {tag: metrics(r, step) for tag, r in runs.items()}  # residual vibration after the shaped reference ends
    assert max(m["shaped"].residual_vibration_rms) < 0.5 * max(m["plain"].residual_vibration_rms)
    assert max(m["shaped"].overshoot) < 0.5 * max(m["plain"].overshoot)



@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="needs a C compiler")
def test_nonlinear_plant_rk4_compiled_interpreted_and_cvodes_agree(truth):
    """The RK4 plant step, compiled to C or interpreted, is the same arithmetic; both track CVODES."""
    c = _pd()
    man = Maneuver(start=(0.0, 0.0), goal=(0.4, -0.3), duration=0.2)
    kw = dict(t_final=0.3, reference=man)
    interp = simulate(c, truth, compile=False, **kw)
    comp = simulate(c, truth, compile=True, **kw)
    ref = simulate(c, truth, integrator="cvodes", **kw)
    np.testing.assert_allclose(comp.x, interp.x, rtol=0, atol=1e-12 * np.abs(interp.x).max())
    np.testing.assert_allclose(comp.y, interp.y, rtol=0, atol=1e-12 * np.abs(interp.y).max())
    nq = truth.n_q
    assert np.max(np.abs(comp.x[:, :nq] - ref.x[:, :nq])) < 1e-6
    with pytest.raises(ValueError, match="compile"):
        simulate(c, truth, compile="yes", **kw)
    with pytest.raises(ValueError, match="compile=True applies"):
        simulate(c, truth, compile=True, integrator="cvodes", **kw)

def test_torque_limit_is_applied_and_counted(design):
    c = _pd()
    step = Maneuver(start=(0.0, 0.0), goal=(1.0, 0.0), duration=0.0)
    res = simulate(c, design, t_final=0.2, reference=step, torque_limit=2.0)
    assert np.max(np.abs(res.u)) <= 2.0
    assert np.any(np.abs(res.u_command) > 2.0)  # the command went beyond the limit ...
    assert metrics(res, step).time_at_limit[0] > 0.0  # ... and the actuator sat at it


def test_bad_input(design):
    with pytest.raises(ValueError, match="kp"):
        joint_pd([-1.0, 1.0], 1.0, dt=DT, n_joints=2)
    with pytest.raises(ValueError, match="dt"):
        joint_pd(1.0, 1.0, dt=0.0, n_joints=2)
    with pytest.raises(ValueError, match="sensor"):
        lqg(lqr_design(design, 1.0, 1.0, dt=DT), sensors=["strain9"])
    with pytest.raises(ValueError, match="Q"):
        lqr_design(design, np.eye(3), 1.0, dt=DT)
    with pytest.raises(ValueError, match="t_final"):
        simulate(_pd(), design, t_final=-1.0, reference=lambda t: np.zeros(2))
    with pytest.raises(ValueError, match="duration"):
        Maneuver(start=(0.0,), goal=(1.0,), duration=-1.0)


def test_lqr_design_on_a_link_model_says_how_to_make_the_one_link_arm():
    from flexctrl.models.link import link_model

    lm = link_model(two_link_arm(), 1, n_modes=2)
    with pytest.raises(ParameterError, match=r"link model of link 2.*coupled_model\(flexctrl.Arm\(links=\(arm.links\[1\],\)"):
        lqr_design(lm, {"theta2": 1.0}, 1.0, dt=DT)
