"""Saturation: controllers see the torque actually applied; the LQI's integrators have anti-windup.

* The bundled two-link LQI with a 0.3 s move and torque limit [3, 1] N m on the linear 3-mode
  truth plant: joint 1's overshoot (in percent of its move, computed here) with back-calculation is
  far below the overshoot without it; joint 2's overshoot is what saturated *state* feedback gives
  (an LQG without integrator overshoots as much), and anti-windup does not make it worse.
* After a saturated step, the observer part of the LQG state equals a Kalman prediction written
  here with the clipped torque (matrices from ``control.c2d``, gain from the design's ``info``).
* ``with_torque_limit`` keeps the tighter of two limits, rejects bad limits, and leaves the LTI
  form alone; the MPCs plan within the tighter limit and predict with the torque they return.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest

import flexctrl
from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.controllers.mpc import linear_mpc
from flexctrl.controllers.pd import joint_pd
from flexctrl.design.loader import load_design
from flexctrl.errors import ParameterError
from flexctrl.models.linearize import coupled_model
from flexctrl.report import build_controller
from flexctrl.robustness.closed_loop import closed_loop
from flexctrl.simulation import simulate
from arms import two_link_arm

TWO_LINK = Path(flexctrl.__file__).parent / "designs" / "two_link.toml"
LIMIT = np.array([3.0, 1.0])


def _overshoot_percent(res, maneuver):
    """max over time of (theta_i - goal_i) in the direction of the move, in percent of |move_i|."""
    out = []
    for i, (a, b) in enumerate(zip(maneuver.start, maneuver.goal)):
        th = res.output(f"theta{i + 1}")
        m = b - a
        out.append(100.0 * max(0.0, float(np.max(np.sign(m) * (th - b)))) / abs(m))
    return np.array(out)


@pytest.fixture(scope="module")
def fast_move():
    """The bundled two-link design with a 0.3 s move, its design model and a 3-mode linear truth."""
    runs = {}
    for aw in (True, False):
        d = load_design(TWO_LINK, overrides=["maneuver.duration=0.3", f"controllers[2].anti_windup={str(aw).lower()}"])
        spec = next(c for c in d.controllers if c.name == "LQI")
        assert spec.type == "lqi" and spec.options["anti_windup"] is aw
        dm = coupled_model(d.arm, d.configuration, n_modes=d.design_modes, lumping=d.lumping)
        runs[aw] = (d, spec, dm, build_controller(spec, dm, d.arm.n_links, d.torque_limit))
    truth = coupled_model(d.arm, d.configuration, n_modes=3, lumping=d.lumping)
    return runs, truth


def test_anti_windup_reduces_the_overshoot_of_the_two_link_lqi(fast_move):
    runs, truth = fast_move
    over, hits = {}, {}
    for aw, (d, spec, dm, ctl) in runs.items():
        res = simulate(ctl.with_torque_limit(LIMIT), truth, t_final=3.0, reference=d.maneuver, torque_limit=LIMIT)
        over[aw] = _overshoot_percent(res, d.maneuver)
        hits[aw] = int(np.sum(np.any(np.isclose(np.abs(res.u), LIMIT), axis=1)))
    d, spec, dm, _ = runs[True]
    o = spec.options
    lqg_ctl = lqg(lqr_design(dm, o["Q"], o["R"], dt=spec.dt), sensors=o["sensors"],
                  process_noise=o["process_noise"], measurement_noise=o["measurement_noise"])
    res = simulate(lqg_ctl.with_torque_limit(LIMIT), truth, t_final=3.0, reference=d.maneuver, torque_limit=LIMIT)
    over_lqg = _overshoot_percent(res, d.maneuver)
    print(f"\novershoot [% of move] joint 1, joint 2: anti-windup {over[True].round(2)}, without "
          f"{over[False].round(2)}, LQG without integrator {over_lqg.round(2)}; samples at the limit "
          f"{hits[True]} / {hits[False]}")
    assert hits[True] > 20 and hits[False] > 20  # the limit really is active in both runs
    assert over[False][0] > 5.0  # the wound-up integrator overshoots joint 1
    assert over[True][0] < 0.75 * over[False][0]  # at least 25 % lower with back-calculation
    assert over[True][1] <= over[False][1]
    # joint 2's remaining overshoot is saturated state feedback, not windup: no integrator, same overshoot
    assert over[True][1] <= 1.05 * over_lqg[1]


def test_the_unsaturated_loop_does_not_depend_on_anti_windup(fast_move):
    runs, truth = fast_move
    A1 = closed_loop(runs[True][3], truth).A
    A0 = closed_loop(runs[False][3], truth).A
    np.testing.assert_array_equal(A1, A0)
    assert runs[True][3].info["anti_windup"] and not runs[False][3].info["anti_windup"]


@pytest.mark.parametrize("integral", [False, True])
def test_observer_is_updated_with_the_clipped_torque(integral):
    arm = two_link_arm(damping_ratio=0.01)
    model = coupled_model(arm, (0.0, 0.0), n_modes=2)
    sensors = ("theta1", "theta2", "joint_deflection1")
    des = lqr_design(model, {"theta1": 100.0, "theta2": 100.0}, 1.0, dt=0.002, integral=integral,
                     integral_weight=10.0)
    ctl = lqg(des, sensors=sensors).with_torque_limit([0.5, 0.2])
    n_x = model.ss.nstates
    rng = np.random.default_rng(3)
    x_hat = 1e-3 * rng.standard_normal(n_x)
    z = 1e-2 * rng.standard_normal(2) if integral else np.zeros(0)
    state = type(ctl.start(np.zeros(3), np.zeros(2)))(np.concatenate([x_hat, z]))
    y = np.array([0.01, -0.02, 0.001])
    r = np.array([0.8, -0.5])  # a large step: both torques saturate
    out = ctl.step(state, y, r)
    # the Kalman prediction, written here: x+ = Ad x + Bd (u_applied - u0) + L (y - y0 - C x)
    d = control.c2d(model.ss, 0.002, method="zoh")
    Ad, Bd = np.asarray(d.A), np.asarray(d.B)
    names = list(model.ss.output_labels)
    C = np.asarray(model.ss.C)[[names.index(s) for s in sensors]]
    L = np.asarray(ctl.info["L"])
    y0 = np.asarray(model.y0)[[names.index(s) for s in sensors]]
    assert np.all(np.abs(out.u_unsaturated) > [0.5, 0.2])  # saturated indeed
    np.testing.assert_allclose(out.u, np.sign(out.u_unsaturated) * [0.5, 0.2])
    expected = Ad @ x_hat + Bd @ (out.u - model.u0) + L @ (y - y0 - C @ x_hat)
    np.testing.assert_allclose(out.state.xc[:n_x], expected, rtol=1e-12, atol=1e-15)


def test_back_calculation_law_on_the_integrators():
    """z+ = z + dt (r - theta) - (dt / T_t) K_z^-1 (u - u_cmd), written out here."""
    arm = two_link_arm(damping_ratio=0.01)
    model = coupled_model(arm, (0.0, 0.0), n_modes=2)
    sensors = ("theta1", "theta2")
    des = lqr_design(model, {"theta1": 100.0, "theta2": 100.0}, 1.0, dt=0.002, integral=True, integral_weight=10.0)
    ctl = lqg(des, sensors=sensors, tracking_time=0.01).with_torque_limit(0.3)
    assert ctl.info["tracking_time"] == 0.01
    n_x = model.ss.nstates
    st = ctl.start(np.zeros(2), np.zeros(2))
    y, r = np.array([0.01, -0.01]), np.array([0.5, 0.4])
    out = ctl.step(st, y, r)
    Kz = np.asarray(ctl.info["K"])[:, n_x:]
    z_expected = 0.002 * (r - y) - (0.002 / 0.01) * np.linalg.solve(Kz, out.u - out.u_unsaturated)
    np.testing.assert_allclose(out.state.xc[n_x:], z_expected, rtol=1e-10, atol=1e-14)


def test_with_torque_limit_keeps_the_tighter_limit_and_rejects_bad_ones():
    pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=0.002, n_joints=2)
    a = pd.with_torque_limit([3.0, 1.0]).with_torque_limit([2.0, 5.0])
    np.testing.assert_array_equal(a.torque_limit, [2.0, 1.0])
    out = a.step(a.start(np.zeros(4), np.zeros(2)), np.zeros(4), np.array([1.0, -10.0]))
    np.testing.assert_array_equal(out.u, [2.0, -1.0])
    np.testing.assert_array_equal(out.u_unsaturated, [8.0, -10.0])
    assert pd.torque_limit is None  # a copy; the description is unchanged
    for bad in (0.0, -1.0, [1.0], [1.0, np.nan], "x"):
        with pytest.raises(ParameterError, match="limit"):
            pd.with_torque_limit(bad)


def test_linear_mpc_with_a_tighter_limit_plans_within_it_and_predicts_with_it():
    arm = two_link_arm(damping_ratio=0.01)
    model = coupled_model(arm, (0.0, 0.0), n_modes=2)
    mpc = linear_mpc(model, dt=0.01, horizon=20, Q={"theta1": 1e4, "theta2": 1e4}, R=1e-2, torque_limit=[2.0, 0.5])
    lim = mpc.with_torque_limit([1.0, 3.0])
    np.testing.assert_array_equal(lim.torque_limit, [1.0, 0.5])  # its own 0.5 is tighter: kept
    assert mpc.with_torque_limit([5.0, 5.0]) is mpc
    st = lim.start(np.zeros(len(lim.sensors)), np.zeros(2))
    out = lim.step(st, np.zeros(len(lim.sensors)), np.array([0.5, -0.3]))
    assert np.all(np.abs(out.u) <= np.array([1.0, 0.5]) + 1e-12) and abs(out.u[0]) > 0.99  # the new limit is active
    assert abs(out.u[1]) > 0.49
    kf = lim.estimator
    x_post = kf.correct(st.x_hat, np.zeros(len(lim.sensors)))
    np.testing.assert_allclose(out.state.x_hat, kf.A @ x_post + kf.B @ (out.u - lim.u0), atol=1e-14)
    # the original is untouched
    out0 = mpc.step(mpc.start(np.zeros(len(mpc.sensors)), np.zeros(2)), np.zeros(len(mpc.sensors)),
                    np.array([0.5, -0.3]))
    assert abs(out0.u[0]) > 1.0


def test_nonlinear_mpc_with_a_tighter_limit_plans_and_predicts_within_it():
    from flexctrl.controllers.nmpc import nonlinear_mpc
    from flexctrl.models.arm import arm_dynamics

    dyn = arm_dynamics(two_link_arm(damping_ratio=0.01), n_modes=1)
    nmpc = nonlinear_mpc(dyn, dt=0.01, horizon=10, Q={"theta1": 1e4, "theta2": 1e4}, R=1e-2, torque_limit=2.0,
                         compile=False)
    lim = nmpc.with_torque_limit([0.5, 3.0])
    np.testing.assert_array_equal(lim.torque_limit, [0.5, 2.0])
    y0 = np.zeros(len(lim.sensors))
    st = lim.start(y0, np.zeros(2))
    out = lim.step(st, y0, np.array([0.5, -0.3]))
    assert abs(out.u[0]) == pytest.approx(0.5) and abs(out.u[1]) <= 2.0
    # its estimator predicted with the torque it returned
    _, est = lim.estimator.correct(st.estimator, y0)
    np.testing.assert_allclose(lim.estimator.predict(est, out.u).x, out.state.estimator.x, atol=1e-12)
