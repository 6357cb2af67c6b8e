"""Metrics (flexctrl.performance) and the run conventions of simulate: divergence, delay, preview, limits.

Reference values are closed forms of analytic signals fed through hand-built results, loops written
out by hand in the test, or physical arguments (an integrating loop at rest sits in the static
equilibrium of its goal), never numbers printed by the code under test.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import flexctrl.simulation as simulation
from flexctrl.controllers.base import ControllerStep
from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.controllers.pd import joint_pd
from flexctrl.controllers.shaping import input_shaper
from flexctrl.errors import ParameterError
from flexctrl.performance import MOVE_FLOOR, metrics
from flexctrl.models.arm import arm_dynamics
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm, Link
from flexctrl.simulation import Maneuver, SimulationResult, simulate
from arms import two_link_arm

DT = 0.002


def _result(t, theta, *, reference=None, tips=None, u=None, torque_limit=None, static_output=None, ee=None):
    """A SimulationResult built by hand: outputs theta<i>, tip_deflection<j> (and ee_x, ee_y)."""
    t = np.asarray(t, float)
    theta = np.atleast_2d(np.asarray(theta, float).T).T
    n = theta.shape[1]
    tips = np.zeros_like(theta) if tips is None else np.atleast_2d(np.asarray(tips, float).T).T
    cols, names = [], []
    for i in range(n):
        cols += [theta[:, i], tips[:, i]]
        names += [f"theta{i + 1}", f"tip_deflection{i + 1}"]
    if ee is not None:
        cols += [ee[:, 0], ee[:, 1]]
        names += ["ee_x", "ee_y"]
    y = np.column_stack(cols)
    u = np.zeros((t.size - 1, n)) if u is None else np.asarray(u, float).reshape(t.size - 1, n)
    r = theta[-1] * np.ones_like(theta) if reference is None else np.atleast_2d(np.asarray(reference, float).T).T
    return SimulationResult(t=t, x=y.copy(), y=y, u=u, u_command=u.copy(), reference=r,
                            status=("ok",) * (t.size - 1), output_names=tuple(names), dt=float(t[1] - t[0]),
                            torque_limit=None if torque_limit is None else np.asarray(torque_limit, float),
                            static_output=static_output)


# ------------------------------------------------------------------------------------------------
# Analytic signals
# ------------------------------------------------------------------------------------------------


def test_second_order_step_overshoot_and_settling_in_closed_form():
    """theta(t) = g (1 - e^{-a t} (cos wd t + a/wd sin wd t)): overshoot 100 exp(-pi zeta / sqrt(1 - zeta^2))
    at t = pi / wd; extrema of the error at t_k = k pi / wd with |e| = g e^{-a t_k}, so the last band
    crossing lies after the last extremum outside the band (found by root search on the formula)."""
    dt, g, zeta, wd = 1e-3, 0.5, 0.2, math.pi / 0.25  # peak at t = 0.25 s, on the grid
    a = zeta * wd / math.sqrt(1 - zeta**2)
    t = dt * np.arange(5001)

    def err(tt):
        return g * np.exp(-a * tt) * (np.cos(wd * tt) + a / wd * np.sin(wd * tt))

    res = _result(t, g - err(t))
    m = metrics(res, Maneuver(start=(0.0,), goal=(g,), duration=0.0))
    assert m.overshoot[0] == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-9)
    band = 0.02 * g
    k = max(kk for kk in range(1, 100) if g * math.exp(-a * kk * math.pi / wd) > band)  # last extremum outside
    t_k = k * math.pi / wd
    t_zero = (k * math.pi + math.pi / 2 + math.atan(a / wd)) / wd  # next zero of e
    t_cross = scipy.optimize.brentq(lambda tt: abs(err(tt)) - band, t_k, t_zero, xtol=1e-14)
    assert m.settled == (True,)
    assert m.settling_time[0] == pytest.approx(dt * math.ceil(t_cross / dt), abs=1e-12)
    assert m.steady_state_error[0] == pytest.approx(abs(err(5.0)), abs=1e-15)
    # a 5 % band settles earlier, at its own closed-form crossing
    m5 = metrics(res, Maneuver(start=(0.0,), goal=(g,), duration=0.0), settling_band=0.05)
    k5 = max(kk for kk in range(1, 100) if g * math.exp(-a * kk * math.pi / wd) > 0.05 * g)
    t5 = scipy.optimize.brentq(lambda tt: abs(err(tt)) - 0.05 * g, k5 * math.pi / wd,
                               (k5 * math.pi + math.pi / 2 + math.atan(a / wd)) / wd, xtol=1e-14)
    assert m5.settling_time[0] == pytest.approx(dt * math.ceil(t5 / dt), abs=1e-12)


def test_ramp_last_band_crossing_hold_window_and_zero_move_floor():
    """A ramp to the goal over T enters the 2 % band at T (1 - 0.02); a zero move settles within
    settling_band x MOVE_FLOOR; a joint that enters the band inside the hold window is not settled."""
    dt, T, m1 = 1e-3, 1.0037, 0.8
    t = dt * np.arange(3001)
    th1 = m1 * np.minimum(t / T, 1.0)
    th2 = np.where(t < 0.3, 1.5 * 0.02 * MOVE_FLOOR, 0.0)  # a zero move disturbed by 1.5 bands until 0.3 s
    res = _result(t, np.column_stack([th1, th2]))
    man = Maneuver(start=(0.0, 0.0), goal=(m1, 0.0), duration=T)
    m = metrics(res, man)
    assert m.settling_time[0] == pytest.approx(dt * math.ceil(T * 0.98 / dt), abs=1e-12)
    assert m.settling_time[1] == pytest.approx(0.3, abs=1e-12)
    assert m.overshoot[0] == 0.0 and math.isnan(m.overshoot[1])  # no percentage of a zero move
    assert m.hold == pytest.approx(0.5)  # max(0.5 s, 10 % of 3 s)
    # hold 2.1 s: joint 1 entered at ~0.984 s > 3 - 2.1, so it is not settled; joint 2 (0.3 s) is
    m_long = metrics(res, man, hold=2.1)
    assert m_long.settled == (False, True) and math.isnan(m_long.settling_time[0])
    # within the floor the disturbance never counts: a 1 % move that stays inside 2 % of 0.01 rad
    th_small = np.full_like(t, 1e-3 + 0.9 * 0.02 * MOVE_FLOOR)
    m_small = metrics(_result(t, th_small), Maneuver(start=(0.0,), goal=(1e-3,), duration=0.0))
    assert m_small.settling_time == (0.0,) and m_small.settled == (True,)


def test_static_tip_offset_is_no_vibration_and_a_residual_sine_is_measured_exactly():
    """Link 1 sags by a constant: zero residual vibration. Link 2 oscillates with amplitude A over M
    whole periods of P samples after the reference stops: peak A, RMS A sqrt(MP / (2 (MP + 1)))."""
    dt, t_r, M, P, A = 1e-3, 1.0, 5, 200, 3e-3
    t = dt * np.arange(int(round((t_r + M * P * dt) / dt)) + 1)
    ref = np.column_stack([np.minimum(t / t_r, 1.0) * 0.5, np.zeros_like(t)])
    w2 = -0.005 + np.where(t >= t_r, A * np.sin(2 * np.pi * (t - t_r) / (P * dt)), 0.02 * np.sin(40 * t))
    tips = np.column_stack([np.full_like(t, -0.0168), w2])
    res = _result(t, ref, reference=ref, tips=tips)
    m = metrics(res, Maneuver(start=(0.0, 0.0), goal=(0.5, 0.0), duration=t_r))
    assert m.t_ref_end == pytest.approx(t_r, abs=1e-12)
    assert m.residual_vibration_peak[0] == 0.0 and m.residual_vibration_rms[0] == 0.0
    assert m.residual_vibration_peak[1] == pytest.approx(A, rel=1e-12)
    assert m.residual_vibration_rms[1] == pytest.approx(A * math.sqrt(M * P / (2 * (M * P + 1))), rel=1e-9)


def test_torque_figures_and_end_effector_error_on_a_hand_built_run():
    t = 0.01 * np.arange(11)
    u = np.column_stack([np.r_[np.full(5, 3.0), np.full(5, -1.0)], np.full(10, 0.5)])
    ee = np.zeros((11, 2))
    ee[-1] = [0.3 + 3e-3, -0.2 + 4e-3]  # 3-4-5: 5 mm from the goal's static end effector
    goal_y = np.array([0.0, 0.0, 0.0, 0.0, 0.3, -0.2])  # outputs theta1, tip1, theta2, tip2, ee_x, ee_y
    res = _result(t, np.zeros((11, 2)), u=u, torque_limit=[3.0, 1.0], ee=ee, static_output=lambda th: goal_y)
    m = metrics(res, Maneuver(start=(0.0, 0.0), goal=(0.0, 0.0), duration=0.0))
    assert m.peak_torque == (3.0, 0.5)
    assert m.rms_torque == pytest.approx((math.sqrt(5.0), 0.5), rel=1e-14)
    assert m.time_at_limit == pytest.approx((0.05, 0.0), abs=1e-15)
    assert m.ee_error == pytest.approx(5e-3, rel=1e-12)
    d = m.as_dict()
    json.dumps(d)
    # the default hold (0.5 s) is longer than this 0.1 s run: nothing can be shown settled
    assert d["status"] == "ok" and d["overshoot"] == [None, None] and d["settled"] == [False, False]
    assert d["settling_time"] == [None, None]
    assert metrics(res, Maneuver(start=(0.0, 0.0), goal=(0.0, 0.0), duration=0.0), hold=0.05).settling_time == (0.0, 0.0)


def test_end_effector_error_is_against_the_goal_in_static_equilibrium():
    """An integrating loop at rest on a gravity plant holds the goal angles, so its end effector IS the
    goal's statically sagged one: ee_error -> 0, while the rigid goal (no sag, forward kinematics
    written here) is centimetres away."""
    arm = two_link_arm(damping_ratio=0.01, gravity=9.81)
    cfg = (-0.9, 0.5)
    plant = coupled_model(arm, cfg, n_modes=2)
    Q = {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1000.0, "tip_deflection2": 1000.0}
    lqi = lqg(lqr_design(plant, Q, 1.0, dt=DT, integral=True, integral_weight=100.0),
              sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])
    man = Maneuver(start=cfg, goal=(-0.8, 0.4), duration=0.5)
    res = simulate(lqi, plant, t_final=10.0, reference=man)
    m = metrics(res, man)
    g1, g2 = man.goal
    rigid = (0.5 * math.cos(g1) + 0.4 * math.cos(g1 + g2), 0.5 * math.sin(g1) + 0.4 * math.sin(g1 + g2))
    to_rigid = math.hypot(res.output("ee_x")[-1] - rigid[0], res.output("ee_y")[-1] - rigid[1])
    print(f"ee error {m.ee_error:.3e} m; distance to the rigid goal {to_rigid:.3e} m")
    # the integrator is still converging slowly at 10 s (~4e-5 m left): the bound is far below the sag
    assert m.ee_error < 1e-4 and to_rigid > 0.1
    assert max(m.steady_state_error) < 1e-4 and all(m.settled)


# ------------------------------------------------------------------------------------------------
# Real runs: t_final invariance, divergence
# ------------------------------------------------------------------------------------------------


def test_settling_time_of_a_settled_run_does_not_follow_t_final():
    arm = two_link_arm(damping_ratio=0.01)
    plant = coupled_model(arm, [0.0, 0.0], n_modes=2)
    pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)
    man = Maneuver(start=(0.0, 0.0), goal=(0.6, -0.4), duration=1.0)
    a, b = (metrics(simulate(pd, plant, t_final=tf, reference=man), man) for tf in (8.0, 11.0))
    assert all(a.settled) and all(b.settled)
    assert a.settling_time == b.settling_time
    assert 1.0 < max(a.settling_time) < 8.0


def _one_link(length=0.5):
    return Arm(links=(Link(length=length, flexural_rigidity=5.0, linear_density=1.0, joint_stiffness=50.0,
                           hub_inertia=0.01, damping_ratio=0.01),))


def test_a_diverging_run_stops_and_has_no_metrics():
    dyn = arm_dynamics(_one_link(), n_modes=2)
    pd = joint_pd(1e12, 1.0, dt=DT, n_joints=1)
    man = Maneuver(start=(0.0,), goal=(0.5,), duration=0.2)
    res = simulate(pd, dyn, t_final=1.0, reference=man)
    assert res.diverged and res.diverged_at is not None and 0.0 < res.diverged_at < 1.0
    assert res.t[-1] == pytest.approx(res.diverged_at) and res.t.size < 501
    assert res.u.shape == (res.t.size - 1, 1) and res.y.shape[0] == res.t.size and len(res.status) == res.u.shape[0]
    m = metrics(res, man)
    assert m.diverged and m.diverged_at == res.diverged_at
    assert all(math.isnan(v) for v in m.settling_time) and m.settled == (False,)
    d = m.as_dict()
    assert d["status"] == "diverged" and d["settling_time"] is None and d["peak_torque"] is None
    assert d["diverged_at"] == res.diverged_at
    json.dumps(d)


def test_divergence_on_a_physical_bound_before_the_state_is_infinite():
    """A linear plant under a PD whose sampled loop is unstable grows geometrically: the run stops at the
    first sample whose tip deflection exceeds the link length or whose joint rate exceeds the bound,
    the sample before it being inside both (checked on the arrays here)."""
    plant = coupled_model(_one_link(length=0.5), [0.0], n_modes=2)
    pd = joint_pd(400.0, 0.0, dt=0.01, n_joints=1)
    res = simulate(pd, plant, t_final=50.0, reference=Maneuver(start=(0.0,), goal=(0.1,), duration=0.0))
    assert res.diverged and np.all(np.isfinite(res.y))
    tip, rate = res.output("tip_deflection1"), res.output("theta1_dot")

    def out(k):
        return abs(tip[k]) > 0.5 or abs(rate[k]) > simulation.JOINT_RATE_BOUND

    assert out(-1) and not any(out(k) for k in range(res.t.size - 1))
    assert ("tip deflection" in res.divergence) == (abs(tip[-1]) > 0.5)


@pytest.mark.slow
def test_cli_run_with_a_diverging_controller_reports_it_first_and_exits_0(tmp_path):
    out = tmp_path / "rig"
    cmd = [sys.executable, "-m", "flexctrl.cli", "run", "single_link_rig", "--out", str(out), "--quiet",
           "--set", "controllers[0].kp=1e12", "--set", "maneuver.duration=0.2", "--set", "maneuver.t_final=0.5",
           "--set", "robustness.interval=false"]
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**__import__("os").environ, "PYTHONPATH": src, "MPLBACKEND": "Agg"}
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in (out / "report.md").read_text().splitlines() if ln.strip()]
    assert lines[0].startswith("# ") and lines[1].startswith("**Diverged:** PD")
    row = next(ln for ln in lines if ln.startswith("| PD |"))
    assert row.count("diverged") == 8
    s = json.loads((out / "summary.json").read_text())
    pd = next(c for c in s["controllers"] if c["name"] == "PD")
    assert pd["metrics"]["status"] == "diverged" and pd["metrics"]["settling_time"] is None
    assert s["diverged_controllers"] == ["PD"]
    lqg_ = next(c for c in s["controllers"] if c["name"] != "PD")
    assert lqg_["metrics"]["status"] == "ok"


# ------------------------------------------------------------------------------------------------
# Delay, preview, saturation plumbing
# ------------------------------------------------------------------------------------------------


def test_one_sample_delay_equals_a_hand_written_loop():
    """x+ = Ad x + Bd (u_applied - u0), u_applied[k] = u_cmd[k - 1] (u_cmd[0] at k = 0), the ZOH pair
    from the matrix exponential of [[A, B], [0, 0]] and the PD law written out here."""
    plant = coupled_model(two_link_arm(damping_ratio=0.01), [0.0, 0.0], n_modes=2)
    pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)
    man = Maneuver(start=(0.0, 0.0), goal=(0.3, -0.2), duration=0.3)
    res = simulate(pd, plant, t_final=0.6, reference=man, delay=1)
    A, B, C = (np.asarray(v) for v in (plant.ss.A, plant.ss.B, plant.ss.C))
    nx, nu = B.shape
    F = scipy.linalg.expm(np.block([[A, B], [np.zeros((nu, nx + nu))]]) * DT)
    Ad, Bd = F[:nx, :nx], F[:nx, nx:]
    rows = [list(plant.ss.output_labels).index(s) for s in pd.sensors]
    x, xc = np.zeros(nx), np.zeros(pd.Ac.shape[0])
    u_prev = None
    xs = [x]
    for k in range(300):
        e = np.concatenate([(C @ x)[rows] + plant.y0[rows] - pd.y0, man(k * DT) - pd.r0])
        u_cmd = pd.u0 + pd.Cc @ xc + pd.Dc @ e
        xc = pd.Ac @ xc + pd.Bc @ e
        u_app = u_cmd if u_prev is None else u_prev
        u_prev = u_cmd
        x = Ad @ x + Bd @ (u_app - plant.u0)
        xs.append(x)
    np.testing.assert_allclose(res.x, np.array(xs), rtol=0, atol=1e-9 * np.max(np.abs(xs)))
    np.testing.assert_array_equal(res.u[1:], res.u_command[:-1])
    np.testing.assert_array_equal(res.u[0], res.u_command[0])
    assert res.delay == 1
    undelayed = simulate(pd, plant, t_final=0.6, reference=man)
    assert np.max(np.abs(undelayed.x - res.x)) > 1e-6  # the delay does change the run


@dataclass(frozen=True)
class _Step(ControllerStep):
    u_unsaturated: np.ndarray | None = None


@dataclass(frozen=True)
class _Recorder:
    """A dummy controller that records the references simulate hands it and commands a constant torque;
    ``with_torque_limit`` returns a copy that clips its own output and reports the unclipped one."""

    preview_steps: int
    log: list
    torque: float = 0.5
    limit: object = None
    dt: float = 0.01
    sensors: tuple = ("theta1",)
    n_joints: int = 1

    def start(self, y0, r0):
        self.log.append(("start", np.array(r0, float)))
        return None

    def step(self, state, y, r):
        self.log.append(("step", np.array(r, float)))
        u = np.array([self.torque])
        if self.limit is None:
            return ControllerStep(u=u, state=state)
        return _Step(u=np.clip(u, -self.limit, self.limit), state=state, u_unsaturated=u)

    def with_torque_limit(self, limit):
        return replace(self, limit=np.asarray(limit))


def _windows(log):
    return [r for kind, r in log if kind == "step"]


def test_preview_window_shape_and_values_beyond_t_final_and_shaped():
    plant = coupled_model(_one_link(), [0.0], n_modes=1)
    man = Maneuver(start=(0.0,), goal=(0.4,), duration=0.3)
    log = []
    res = simulate(_Recorder(preview_steps=3, log=log), plant, t_final=0.5, reference=man)
    R = _windows(log)
    assert len(R) == 50 and all(w.shape == (4, 1) for w in R)
    for k in (0, 10, 49):  # the last windows reach past t_final = 0.5 s
        np.testing.assert_allclose(R[k][:, 0], [man((k + j) * 0.01)[0] for j in range(4)], rtol=0, atol=1e-15)
    assert log[0][0] == "start" and log[0][1] == pytest.approx(man(0.0))
    assert res.reference.shape == (51, 1)
    # with a ZV shaper whose delay is 10 samples: y(t) = A1 r(t) + A2 r(t - 0.1), r = start before 0
    zv = input_shaper("zv", omega=[math.pi / 0.1], zeta=[0.0])
    assert zv.times[1] == pytest.approx(0.1)
    log = []
    simulate(_Recorder(preview_steps=2, log=log), plant, t_final=0.5, reference=man, shaper=zv)
    a1, a2 = zv.amplitudes
    for k in (0, 20, 49):
        ref = [a1 * man((k + j) * 0.01)[0] + a2 * man((k + j) * 0.01 - 0.1)[0] for j in range(3)]
        np.testing.assert_allclose(_windows(log)[k][:, 0], ref, rtol=0, atol=1e-12)


def test_no_preview_passes_the_single_sample():
    plant = coupled_model(_one_link(), [0.0], n_modes=1)
    log = []
    simulate(_Recorder(preview_steps=0, log=log), plant, t_final=0.1,
             reference=Maneuver(start=(0.0,), goal=(0.4,), duration=0.3))
    assert all(r.shape == (1,) for r in _windows(log))


def test_a_controller_that_takes_the_limit_is_given_it_and_its_unsaturated_command_is_recorded():
    plant = coupled_model(_one_link(), [0.0], n_modes=1)
    man = Maneuver(start=(0.0,), goal=(0.0,), duration=0.0)
    res = simulate(_Recorder(preview_steps=0, log=[], torque=5.0), plant, t_final=0.2, reference=man,
                   torque_limit=2.0)
    assert np.all(res.u == 2.0) and np.all(res.u_command == 5.0)
    m = metrics(res, man)
    assert m.time_at_limit[0] == pytest.approx(0.2) and m.peak_torque == (2.0,)


# ------------------------------------------------------------------------------------------------
# RK4 blocks, size limits, bad input
# ------------------------------------------------------------------------------------------------


def test_rk4_substeps_in_repeated_blocks_equal_the_unrolled_step(monkeypatch):
    dyn = arm_dynamics(two_link_arm(damping_ratio=0.01), n_modes=3)
    blocks, per = simulation.rk4_substeps(DT, dyn)
    need = blocks * per
    pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)
    kw = dict(t_final=0.1, reference=Maneuver(start=(0.0, 0.0), goal=(0.4, -0.3), duration=0.1), compile=False)
    one = simulate(pd, dyn, **kw)
    monkeypatch.setattr(simulation, "MAX_UNROLLED_SUBSTEPS", 1)
    assert simulation.rk4_substeps(DT, dyn) == (need, 1)
    many = simulate(pd, dyn, **kw)
    np.testing.assert_allclose(many.x, one.x, rtol=0, atol=1e-12 * np.abs(one.x).max())


def test_runs_too_large_are_refused_up_front():
    stiff = arm_dynamics(two_link_arm(scale=1e4), n_modes=3)
    pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)
    man = Maneuver(start=(0.0, 0.0), goal=(0.4, -0.3), duration=0.1)
    with pytest.raises(ParameterError, match=r"dt=0\.002 s with the fastest mode omega_max=.*rad/s.*limit 20000000"):
        simulate(pd, stiff, t_final=2000.0, reference=man)
    lin = coupled_model(two_link_arm(), [0.0, 0.0], n_modes=2)
    with pytest.raises(ParameterError, match="GiB"):
        simulate(pd, lin, t_final=1e6, reference=man)
    with pytest.raises(ParameterError, match="at least one sample period"):
        simulate(pd, lin, t_final=1e-4, reference=man)


def test_bad_input_names_the_argument():
    res = _result(0.01 * np.arange(11), np.zeros((11, 2)))
    man = Maneuver(start=(0.0, 0.0), goal=(0.1, 0.1), duration=0.0)
    for band in (0.0, 1.0, -0.1, 2.0, float("nan"), "2%"):
        with pytest.raises(ParameterError, match="settling_band"):
            metrics(res, man, settling_band=band)
    for hold in (-0.1, float("inf")):
        with pytest.raises(ParameterError, match="hold"):
            metrics(res, man, hold=hold)
    with pytest.raises(ParameterError, match="maneuver moves 1 joint"):
        metrics(res, Maneuver(start=(0.0,), goal=(0.1,), duration=0.0))
    lin = coupled_model(two_link_arm(), [0.0, 0.0], n_modes=1)
    pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)
    for d in (-1, 1.5, True):
        with pytest.raises(ParameterError, match="delay"):
            simulate(pd, lin, t_final=0.1, reference=man, delay=d)
    with pytest.raises(ParameterError, match="preview_steps"):
        simulate(_Recorder(preview_steps=-1, log=[], n_joints=2), lin, t_final=0.1, reference=man)
