"""Controllers and closed-loop simulation (issue 4): PD, LQR/LQI/LQG, shaping, simulate."""

from __future__ import annotations

import shutil

import control
import numpy as np
import scipy.linalg
import pytest

from flexctrl.controllers.lqr import lqg, lqr_design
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


@pytest.mark.parametrize("integral", [False, True])
def test_continuous_lqr_equals_python_control_and_runs_sampled(design, integral):
    Q = {"theta1": 100.0, "theta2": 100.0, "tip_deflection1": 10.0}
    d = lqr_design(design, Q, 1.0, dt=DT, integral=integral, method="continuous")
    A, B = np.asarray(design.ss.A), np.asarray(design.ss.B)
    n_x, n = A.shape[0], B.shape[1]
    if integral:
        Ct = np.asarray(design.ss.C)[[0, 5]]
        A = np.block([[A, np.zeros((n_x, n))], [-Ct, np.zeros((n, n))]])
        B = np.vstack([B, np.zeros((n, n))])
    K, _, _ = control.lqr(A, B, d.Q, d.R)
    np.testing.assert_allclose(d.K, K, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(d.poles)) < 1  # stable when sampled at 500 Hz
    c = lqg(d, sensors=["theta1", "theta2"])
    assert np.max(np.abs(closed_loop(c, design).poles())) < 1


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


@pytest.mark.slow
@pytest.mark.parametrize("which", ["pd", "lqi"])
def test_rest_to_rest_on_nonlinear_truth_settles(which, design, truth):
    c = _pd() if which == "pd" else _lqi(design)
    man = Maneuver(start=(0.0, 0.0), goal=(0.6, -0.4), duration=1.0)
    # the PD baseline is slow (its kd2 is capped, see _pd); the LQI's integrator brings joint 1 into the
    # 2 % band at ~3.6 s, and settling must hold over the last 0.5 s
    t_final = 8.0 if which == "pd" else 4.5
    res = simulate(c, truth, t_final=t_final, reference=man)
    m = metrics(res, man)
    assert all(m.settled) and max(m.settling_time) < t_final
    np.testing.assert_allclose([res.output("theta1")[-1], res.output("theta2")[-1]], man.goal, atol=0.02 * 0.6)
    assert m.failed_steps == 0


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
