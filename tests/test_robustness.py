"""Robustness sweeps (issue 5): stability intervals, sweeps, executors, resumable results, plots.

References are independent of the code under test where it matters:

* a stability boundary derived here from the physics (one link, one mode, joint PD sampled at dt):
  hub inertia, modal mass, coupling h and modal stiffness from ``flexctrl.wave_numbers`` and an
  eq. 23 mode shape solved and normalised in this file, ZOH by ``scipy.linalg.expm``, the crossing
  of |z| = 1 by ``scipy.optimize.brentq``;
* python-control: ``closed_loop(controller, plant).poles()`` on full ``TruthPlants.plant`` models,
  ``control.c2d`` for the discretisation;
* ``mode_shapes`` and the CasADi linearisation for the fast truth-plant path.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import flexctrl
from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.controllers.pd import joint_pd
from flexctrl.controllers.shaping import input_shaper
from flexctrl.modal.shapes import modal_integrals, mode_shapes
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness import (
    LogNormal,
    SweepResult,
    TruthPlants,
    Uniform,
    closed_loop,
    monte_carlo,
    read_results,
    shaper_sweep,
    stability_interval,
    sweep_1d,
    sweep_2d,
    with_joint_stiffness,
)
from flexctrl.robustness import plots
from flexctrl.robustness.sweeps import _picklable_controller, _Progress
from reference import one_mode_link
from arms import two_link_arm

DT = 0.002
N_TRUTH = 3


def make_arm():
    return two_link_arm(damping_ratio=0.01)


def make_lqi(arm):
    design = coupled_model(arm, [0.0, 0.0], n_modes=2)
    d = lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3},
                   1.0, dt=DT, integral=True, integral_weight=100.0)
    return lqg(d, sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])


@pytest.fixture(scope="module")
def arm():
    return make_arm()


@pytest.fixture(scope="module")
def lqi(arm):
    return make_lqi(arm)


@pytest.fixture(scope="module")
def pd():
    return joint_pd([8.0, 1.0], [2.5, 0.1], dt=DT, n_joints=2)


@pytest.fixture(scope="module")
def plants(arm):
    return TruthPlants(arm, [0.0, 0.0], n_modes=N_TRUTH)


def _same_rows(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            x, y = ra[k], rb[k]
            if isinstance(x, float) and math.isnan(x):
                assert isinstance(y, float) and math.isnan(y), k
            else:
                assert x == y, (k, x, y)


# ------------------------------------------------------------------------------------------
# A stability boundary derived from the physics (one link, one mode, sampled joint PD)
# ------------------------------------------------------------------------------------------

L, EI, RHO, JH, ZETA = one_mode_link.L, one_mode_link.EI, one_mode_link.RHO, one_mode_link.JH, one_mode_link.ZETA
KP, KD, DT1 = one_mode_link.KP, one_mode_link.KD, one_mode_link.DT  # kd dt / J_h = 2.1 > 2


_rho_physics = one_mode_link.spectral_radius


def test_stability_boundary_matches_physics_derivation():
    link = flexctrl.Link(length=L, flexural_rigidity=EI, linear_density=RHO, joint_stiffness=500.0,
                         hub_inertia=JH, damping_ratio=ZETA)
    arm1 = flexctrl.Arm(links=[link])
    c = joint_pd(KP, KD, dt=DT1, n_joints=1)
    iv = stability_interval(c, arm1, joint=0, n_modes_truth=1, search_range=(1e-2, 1e2), rtol=1e-9)
    assert iv.lower is not None and iv.upper is None
    # the boundary, independently: a sign change of rho - 1 on a coarse grid, then brentq
    grid = np.geomspace(5.0, 500.0, 30)
    f = [_rho_physics(s) - 1.0 for s in grid]
    k = max(i for i in range(len(grid) - 1) if f[i] > 0 >= f[i + 1])
    root = scipy.optimize.brentq(lambda s: _rho_physics(s) - 1.0, grid[k], grid[k + 1], xtol=1e-12, rtol=1e-13)
    assert iv.lower == pytest.approx(root, rel=1e-6)
    # and the model is the same one at an arbitrary stiffness
    P = TruthPlants(arm1, [0.0], n_modes=1)
    from flexctrl.robustness import spectral_radius

    for s in (50.0, 300.0, 2000.0):
        assert spectral_radius(c, P, {0: s}) == pytest.approx(_rho_physics(s), rel=1e-9)


# ------------------------------------------------------------------------------------------
# The fast truth-plant path against the reference path
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("K", [1e-3, 0.3, 1.0, 7.0, 250.0, 1e6])
@pytest.mark.parametrize("tip", [(0.0, 0.0, 0.0), (2.04, 0.46, 0.592), (0.4, 0.01, 0.05)])
def test_modal_integrals_equal_mode_shapes(K, tip):
    ms = mode_shapes(K, *tip, n_modes=8)
    mi = modal_integrals(K, *tip, n_modes=8)
    for name in ("alpha", "int_phi", "int_x_phi", "phi_tip", "dphi_tip", "dphi_base", "ddphi_base"):
        np.testing.assert_allclose(getattr(mi, name), getattr(ms, name), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mi.int_phi_phi, 0.5 * (ms.int_phi_phi + ms.int_phi_phi.T), atol=1e-12)


@pytest.mark.parametrize("stiffness", [{0: 150.0}, {1: 3.0}, {0: 1e4, 1: 0.5}, {0: 0.05}])
def test_fast_truth_plant_equals_linearisation_and_c2d(arm, plants, stiffness):
    ref = coupled_model(with_joint_stiffness(arm, stiffness), [0.0, 0.0], n_modes=N_TRUTH)
    A, B, C = plants.matrices(stiffness)
    for X, Y in ((A, ref.ss.A), (B, ref.ss.B), (C, ref.ss.C)):
        assert np.max(np.abs(X - Y)) <= 1e-10 * np.max(np.abs(Y))
    Ad, Bd, _ = plants.discrete(stiffness, DT)
    d = control.c2d(ref.ss, DT, method="zoh")
    assert np.max(np.abs(Ad - d.A)) <= 1e-10 * np.max(np.abs(d.A))
    assert np.max(np.abs(Bd - d.B)) <= 1e-10 * np.max(np.abs(d.B))
    # the similar model the eigen-analysis uses: same Markov parameters C Ad^k Bd
    Az, Bz, Cz = plants.discrete_similar(stiffness, DT)
    Cd = np.asarray(d.C)
    for _ in range(4):
        np.testing.assert_allclose(Cz @ Bz, Cd @ np.asarray(d.B), rtol=1e-9, atol=1e-12 * np.max(np.abs(Cd @ d.B)))
        Bz, d = Az @ Bz, control.ss(d.A, np.asarray(d.A) @ np.asarray(d.B), Cd, 0, DT)


@pytest.mark.parametrize("stiffness", [{0: 150.0}, {1: 20.0}, {0: 1e4, 1: 5.0}])
def test_fast_truth_plant_under_gravity_equals_the_full_rebuild(arm, stiffness):
    """With gravity each sample re-solves the static sag (a softer joint sags more, and the gravity
    stiffness changes with it); reference: coupled_model of the arm rebuilt at that stiffness."""
    g_arm = dataclasses.replace(arm, gravity=9.81)
    cfg = [-1.2, 0.5]  # hanging below the horizontal, not straight down: a real sag and holding torque
    plants = TruthPlants(g_arm, cfg, n_modes=N_TRUTH)
    ref = coupled_model(with_joint_stiffness(g_arm, stiffness), cfg, n_modes=N_TRUTH)
    nominal = coupled_model(g_arm, cfg, n_modes=N_TRUTH)
    n = g_arm.n_links
    assert np.max(np.abs(ref.x0[n:ref.M.shape[0]] - nominal.x0[n:nominal.M.shape[0]])) > 1e-9  # the sag moved
    A, B, C = plants.matrices(stiffness)
    for X, Y in ((A, ref.ss.A), (B, ref.ss.B), (C, ref.ss.C)):
        assert np.max(np.abs(X - Y)) <= 1e-9 * np.max(np.abs(Y))
    M, D, K, _, _ = plants.second_order(stiffness)
    np.testing.assert_allclose(K, ref.K, rtol=0, atol=1e-9 * np.max(np.abs(ref.K)))
    np.testing.assert_allclose(M, ref.M, rtol=0, atol=1e-12 * np.max(np.abs(ref.M)))
    Ad, Bd, _ = plants.discrete(stiffness, DT)
    d = control.c2d(ref.ss, DT, method="zoh")
    assert np.max(np.abs(Ad - d.A)) <= 1e-9 * np.max(np.abs(d.A))
    assert np.max(np.abs(Bd - d.B)) <= 1e-9 * np.max(np.abs(d.B))


# ------------------------------------------------------------------------------------------
# Sweeps: boundaries and stability flags against python-control
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sweep_lqi(arm, lqi):
    return sweep_1d(lqi, arm, joint=0, stiffness_range=(20.0, 2000.0), n_points=40, n_modes_truth=N_TRUTH,
                    margins=False, quiet=True, interval_rtol=1e-7)


def _rho_python_control(controller, plants, stiffness):
    return float(np.max(np.abs(closed_loop(controller, plants.plant(stiffness)).poles())))


def test_reported_boundary_has_stable_inside_and_unstable_outside(sweep_lqi, lqi, plants):
    iv = sweep_lqi.interval
    assert iv is not None and iv.lower is not None  # the LQI loses stability on a soft joint 1
    ends = [(iv.lower, iv.lower_evidence)] + ([(iv.upper, iv.upper_evidence)] if iv.upper is not None else [])
    for end, (inside, outside) in ends:
        assert abs(math.log(outside / inside)) <= math.log1p(1e-7) * 1.0001
        assert _rho_python_control(lqi, plants, {0: inside}) < 1.0
        assert _rho_python_control(lqi, plants, {0: outside}) >= 1.0
        assert min(inside, outside) <= end <= max(inside, outside)
    # the sweep's samples agree with the interval
    s, st = sweep_lqi.stiffness[:, 0], sweep_lqi.stable
    assert np.all(st[s > iv.lower * 1.001]) and not np.any(st[s < iv.lower * 0.999])


def test_sweep_flags_agree_with_closed_loop_poles(sweep_lqi, lqi, plants):
    for k in range(0, sweep_lqi.n_samples, 7):
        row = sweep_lqi.rows[k]
        rho = _rho_python_control(lqi, plants, {0: row["sigma1"]})
        assert row["stable"] == (rho < 1.0)
        assert row["spectral_radius"] == pytest.approx(rho, rel=1e-8)


@pytest.mark.parametrize("delay", [0, 1])
def test_closed_loop_matrix_is_python_controls_interconnection(plants, lqi, pd, delay):
    """The sweeps' loop matrix is python-control's interconnection of the plant and controller systems.

    Reference built here with ``control.feedback`` (positive feedback: the controller's y -> u map
    returns the torque), the computation delay as a separate one-sample buffer system in series
    with the plant; the sweeps' eigen path (``evaluate_sample``, on the plant in its own similar
    coordinates) must give the spectral radius of that interconnection.
    """
    from flexctrl.robustness import closed_loop_matrix
    from flexctrl.robustness.evaluate import evaluate_sample

    Ad, Bd, C = plants.discrete({0: 120.0}, DT)
    n_u = Bd.shape[1]
    for c in (lqi, pd):
        Cs = C[[plants.output_names.index(s) for s in c.sensors]]
        ny = Cs.shape[0]
        plant = control.ss(Ad, Bd, Cs, np.zeros((ny, n_u)), DT)
        if delay:  # u_applied[k] = u[k - 1]: a buffer b+ = u, u_applied = b
            plant = plant * control.ss(np.zeros((n_u, n_u)), np.eye(n_u), np.eye(n_u), np.zeros((n_u, n_u)), DT)
        law = control.ss(c.Ac, c.Bc[:, :ny], c.Cc, c.Dc[:, :ny], DT)  # y -> u at a fixed reference
        ref = control.feedback(plant, law, sign=1)
        A = closed_loop_matrix(c, Ad, Bd, Cs, delay=delay)
        z_ref = np.sort_complex(np.linalg.eigvals(np.asarray(ref.A)))
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), z_ref, rtol=0, atol=1e-9)
        if not delay:  # same state order [x; xc]: the matrices themselves agree
            np.testing.assert_allclose(A, np.asarray(ref.A), rtol=0, atol=1e-13 * np.max(np.abs(A)))
        row = evaluate_sample(c, plants, {0: 120.0}, margins=False, delay=delay)
        assert row["spectral_radius"] == pytest.approx(np.max(np.abs(z_ref)), rel=1e-9)
        assert row["stable"] == bool(np.max(np.abs(z_ref)) < 1.0)


def test_sweep_margins_and_manoeuvre_columns(arm, lqi, plants):
    from flexctrl.robustness.evaluate import _margins
    from flexctrl.simulation import Maneuver

    man = Maneuver(start=(0.0, 0.0), goal=(0.2, -0.1), duration=0.3)
    r = sweep_1d(lqi, arm, joint=0, stiffness_range=(60.0, 300.0), n_points=3, n_modes_truth=N_TRUTH, margins=True,
                 maneuver=man, t_final=5.0, quiet=True, interval=False)
    unstable, stable = r.rows[0], r.rows[2]
    assert not unstable["stable"] and stable["stable"]
    assert math.isnan(unstable["disk_margin1"]) and math.isnan(unstable["settling_time1"])
    Ad, Bd, C = plants.discrete({0: stable["sigma1"]}, DT)  # margins from the x-coordinate model
    rows = [plants.output_names.index(s) for s in lqi.sensors]
    ref = _margins(lqi, Ad, Bd, C[rows])
    for k, v in ref.items():
        assert stable[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
    # independently: the critical gain factors at actuator 1 from closed-loop eigenvalues, and the
    # disk margin as python-control computes it on the same frequencies
    from flexctrl.robustness.evaluate import _frequency_grid, loop_at_input

    L = loop_at_input(lqi, Ad, Bd, C[rows], 0)
    A, B, Cl = np.asarray(L.A), np.asarray(L.B), np.asarray(L.C)

    def rho(k):
        return float(np.max(np.abs(np.linalg.eigvals(A - k * B @ Cl)))) - 1.0

    ks = np.geomspace(0.02, 50.0, 300)
    rk = [rho(k) for k in ks]
    crit = [scipy.optimize.brentq(rho, ks[j], ks[j + 1], xtol=1e-14)
            for j in range(len(ks) - 1) if (rk[j] < 0) != (rk[j + 1] < 0)]
    nearest = min(crit, key=lambda k: abs(math.log(k)))
    assert stable["gain_margin_db1"] == pytest.approx(20 * math.log10(nearest), abs=1e-6)
    dm = control.disk_margins(L, _frequency_grid(A, DT))
    assert stable["disk_margin1"] == pytest.approx(float(np.min(dm[0] if isinstance(dm, tuple) else dm)), rel=1e-9)
    for k in ("settling_time1", "settling_time2", "overshoot1", "peak_torque1", "residual_vibration_peak2", "ee_error"):
        assert math.isfinite(stable[k]), k
    assert stable["settling_time1"] < 5.0


def test_2d_map_agrees_with_closed_loop_poles(arm, lqi, plants):
    r = sweep_2d(lqi, arm, joints=(0, 1), stiffness_ranges=((50.0, 400.0), (20.0, 300.0)), n_points=(4, 3),
                 n_modes_truth=N_TRUTH, quiet=True)
    assert r.grid_shape == (4, 3) and r.grid("spectral_radius").shape == (4, 3)
    assert np.all(r.stiffness[:3, 0] == 50.0) and r.stiffness[2, 1] == pytest.approx(300.0)
    for row in r.rows:
        rho = _rho_python_control(lqi, plants, {0: row["sigma1"], 1: row["sigma2"]})
        assert row["stable"] == (rho < 1.0)


def test_monte_carlo_reproducible_and_distributed(arm, pd):
    kw = dict(n_samples=40, n_modes_truth=N_TRUTH, margins=False, quiet=True)
    dist = {0: LogNormal(log_std=0.4), 1: Uniform(low=60.0, high=150.0)}
    a = monte_carlo(pd, arm, dist, seed=7, **kw)
    b = monte_carlo(pd, arm, dist, seed=7, **kw)
    c = monte_carlo(pd, arm, dist, seed=8, **kw)
    _same_rows(a.rows, b.rows)
    assert np.array_equal(a.stiffness, b.stiffness) and not np.array_equal(a.stiffness, c.stiffness)
    assert all(r["seed"] == 7 for r in a.rows)
    # the draws are the documented ones: default_rng(seed), joints ascending
    rng = np.random.default_rng(7)
    np.testing.assert_array_equal(a.stiffness[:, 0], 200.0 * np.exp(0.4 * rng.standard_normal(40)))
    np.testing.assert_array_equal(a.stiffness[:, 1], rng.uniform(60.0, 150.0, 40))
    s = a.summary()
    assert 0.0 <= s["fraction_stable"] <= 1.0 and s["n_samples"] == 40
    lo, hi = s["fraction_stable_ci95"]
    assert lo <= s["fraction_stable"] <= hi


# ------------------------------------------------------------------------------------------
# Executors: Dask and a process pool give the serial table
# ------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_dask_local_cluster_equals_serial(arm, lqi):
    distributed = pytest.importorskip("distributed")
    kw = dict(n_samples=24, seed=3, n_modes_truth=N_TRUTH, margins=False, quiet=True)
    dist = {0: LogNormal(log_std=0.6)}
    serial = monte_carlo(lqi, arm, dist, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        par = monte_carlo(lqi, arm, dist, executor=client.get_executor(), chunk_size=4, **kw)
    _same_rows(serial.rows, par.rows)
    assert par.identity == serial.identity


@pytest.mark.slow
def test_process_pool_equals_serial(arm, lqi):
    from flexctrl.robustness import process_pool

    kw = dict(joint=1, stiffness_range=(10.0, 1000.0), n_points=16, n_modes_truth=N_TRUTH, margins=False,
              quiet=True, interval=False)
    serial = sweep_1d(lqi, arm, **kw)
    with process_pool(2) as ex:
        par = sweep_1d(lqi, arm, executor=ex, chunk_size=3, **kw)
    _same_rows(serial.rows, par.rows)


def test_thread_pool_equals_serial(arm, pd):
    from concurrent.futures import ThreadPoolExecutor

    kw = dict(n_samples=12, seed=5, n_modes_truth=N_TRUTH, margins=False, quiet=True)
    serial = monte_carlo(pd, arm, {0: Uniform(low=50.0, high=400.0)}, **kw)
    with ThreadPoolExecutor(2) as ex:
        par = monte_carlo(pd, arm, {0: Uniform(low=50.0, high=400.0)}, executor=ex, chunk_size=2, **kw)
    _same_rows(serial.rows, par.rows)


# ------------------------------------------------------------------------------------------
# Resumable results: kill -9 mid-sweep, torn last line, other arguments refused
# ------------------------------------------------------------------------------------------

_CHILD = textwrap.dedent("""
    import pickle, time
    from flexctrl.robustness import sweep_1d
    with open({job!r}, "rb") as f:
        arm, controller = pickle.load(f)
    sweep_1d(controller, arm, joint=0, stiffness_range=(20.0, 2000.0), n_points={n}, n_modes_truth={m},
             margins=False, interval=False, quiet=True, chunk_size=1, results={path!r},
             _after_row=lambda k: time.sleep(0.01))
""")


def _rows_in(path):
    with open(path, "rb") as f:
        return f.read().count(b"\n") - 1


@pytest.mark.slow
def test_killed_sweep_resumes_without_loss_or_repeat(tmp_path, arm, lqi):
    n = 150
    path = tmp_path / "sweep.jsonl"
    kw = dict(joint=0, stiffness_range=(20.0, 2000.0), n_points=n, n_modes_truth=N_TRUTH, margins=False,
              interval=False, quiet=True)
    # the child gets this very controller: a redesign in another process can differ in its last
    # digits (LQG designs do under another BLAS thread count) and would rightly be another sweep
    job = tmp_path / "job.pkl"
    with open(job, "wb") as f:
        pickle.dump((arm, _picklable_controller(lqi)), f)
    script = _CHILD.format(job=str(job), n=n, m=N_TRUTH, path=str(path))
    env = dict(os.environ, CI="1")
    proc = subprocess.Popen([sys.executable, "-c", script], env=env)
    try:
        t0 = time.monotonic()
        while not (path.exists() and _rows_in(path) >= 20):
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() - t0 < 60
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    before = _rows_in(path)
    assert 20 <= before < n
    # a torn last line, as a write cut short by the kill would leave it
    with open(path, "ab") as f:
        f.write(b'{"index": 149, "sigma1": 20')
    resumed = sweep_1d(lqi, arm, results=path, **kw)
    assert resumed.n_resumed == before and resumed.n_computed == n - before
    head, rows = read_results(path)
    assert [r["index"] for r in rows] == list(range(n))  # every sample once
    assert head["identity"] == resumed.identity
    with open(path, "rb") as f:
        assert f.read().endswith(b"\n")
    fresh = sweep_1d(lqi, arm, **kw)
    _same_rows(fresh.rows, resumed.rows)
    _same_rows(fresh.rows, rows)
    # resuming a finished sweep computes nothing
    again = sweep_1d(lqi, arm, results=path, **kw)
    assert again.n_computed == 0 and again.n_resumed == n
    # other arguments are refused with the fix
    with pytest.raises(ValueError, match="different arguments"):
        sweep_1d(lqi, arm, results=path, **{**kw, "n_points": n + 1})


def test_crash_in_the_middle_resumes(tmp_path, arm, pd):
    path = tmp_path / "mc.jsonl"
    kw = dict(n_samples=30, seed=11, n_modes_truth=N_TRUTH, margins=False, quiet=True, results=path, chunk_size=4)
    dist = {1: LogNormal(log_std=0.5)}

    def boom(k):
        if k == 13:
            raise KeyboardInterrupt  # what an interrupted run raises

    with pytest.raises(KeyboardInterrupt):
        monte_carlo(pd, arm, dist, _after_row=boom, **kw)
    assert _rows_in(path) == 13
    done = monte_carlo(pd, arm, dist, **kw)
    assert done.n_resumed == 13 and done.n_computed == 17
    ref = monte_carlo(pd, arm, dist, **{**kw, "results": None})
    _same_rows(ref.rows, done.rows)


def test_results_file_rejects_foreign_and_corrupt_files(tmp_path, arm, pd):
    kw = dict(joint=1, stiffness_range=(50.0, 200.0), n_points=3, n_modes_truth=N_TRUTH, margins=False,
              interval=False, quiet=True)
    foreign = tmp_path / "foreign.jsonl"
    foreign.write_text("time,value\n1,2\n")
    with pytest.raises(ValueError, match="not a flexctrl sweep results file"):
        sweep_1d(pd, arm, results=foreign, **kw)
    path = tmp_path / "r.jsonl"
    sweep_1d(pd, arm, results=path, **kw)
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], "garbage", *lines[1:]]) + "\n")
    with pytest.raises(ValueError, match="corrupt"):
        sweep_1d(pd, arm, results=path, **kw)


# ------------------------------------------------------------------------------------------
# Shaper residual vibration against stiffness
# ------------------------------------------------------------------------------------------


def test_shaper_residual_vibration_follows_the_frequency_equation(arm):
    link, nominal = arm.links[0], arm.links[0].joint_stiffness
    tip = flexctrl.lumped_tip_bodies(arm)[0]
    g = flexctrl.dimensionless_groups(link, tip)

    def omega1(sigma):  # first constrained mode of link 1 from the frequency equation
        a = flexctrl.wave_numbers(sigma * link.length / link.flexural_rigidity, g.Lambda, g.Gamma, g.mu, n_modes=1)
        return float(a[0]) ** 2 / link.time_scale

    zv = input_shaper("zv", omega=omega1(nominal), zeta=link.damping_ratio)
    zvd = input_shaper("zvd", omega=omega1(nominal), zeta=link.damping_ratio)
    r = shaper_sweep({"zv": zv, "zvd": zvd}, arm, joint=0, stiffness_range=(50.0, 800.0), n_points=9,
                     n_modes_truth=N_TRUTH, shaper_modes="link", quiet=True)
    assert r.kind == "shaper" and "stable" not in r.column_names
    for row in r.rows:
        w = omega1(row["sigma1"])
        assert row["shaper_zv_omega1"] == pytest.approx(w, rel=1e-12)
        assert row["shaper_zv"] == pytest.approx(zv.residual_vibration(w, link.damping_ratio), rel=1e-12)
        assert row["shaper_zvd"] <= row["shaper_zv"] + 1e-12  # ZVD is the more insensitive
    k0 = int(np.argmin(np.abs(np.log(r.stiffness[:, 0] / nominal))))
    assert r.stiffness[k0, 0] == pytest.approx(nominal) and r.rows[k0]["shaper_zv"] < 1e-9
    V = r.column("shaper_zv")
    assert V[0] > 0.05 and V[-1] > 0.05  # far from the nominal the ZV shaper no longer cancels
    fig = plots.plot_shaper_residual(r)
    assert fig.axes



def test_link_mode_identity_survives_a_crossing_of_two_links_modes(arm):
    """A softer joint 2 pulls link 2's first mode below link 1's: the shaper designed for link 1's first
    mode must keep following link 1's (which does not depend on joint 2), not the lowest mode."""
    tips = flexctrl.lumped_tip_bodies(arm)

    def omega(j, sigma):  # first constrained mode of link j at joint stiffness sigma (frequency equation)
        link = arm.links[j]
        g = flexctrl.dimensionless_groups(link, tips[j])
        a = flexctrl.wave_numbers(sigma * link.length / link.flexural_rigidity, g.Lambda, g.Gamma, g.mu, n_modes=1)
        return float(a[0]) ** 2 / link.time_scale

    w1 = omega(0, arm.links[0].joint_stiffness)
    lo, hi = 1.0, 150.0
    assert omega(1, lo) < w1 < omega(1, arm.links[1].joint_stiffness)  # the modes do cross inside the range
    zv = input_shaper("zv", omega=w1, zeta=arm.links[0].damping_ratio)
    r = shaper_sweep({"zv": zv}, arm, joint=1, stiffness_range=(lo, hi), n_points=12, n_modes_truth=N_TRUTH,
                     shaper_modes="link", quiet=True)
    np.testing.assert_allclose(r.column("shaper_zv_omega1"), w1, rtol=1e-12)
    assert np.max(r.column("shaper_zv")) < 1e-9

def test_closed_loop_shaper_columns_in_a_sweep(arm, pd, plants):
    from flexctrl.robustness import closed_loop_modes

    wn, zeta = closed_loop_modes(pd, plants.plant({}))
    k = int(np.argmax(wn > 20.0))  # a flexible closed-loop mode
    sh = input_shaper("zvd", omega=wn[k], zeta=zeta[k])
    r = sweep_1d(pd, arm, joint=0, stiffness_range=(100.0, 400.0), n_points=3, n_modes_truth=N_TRUTH, margins=False,
                 shapers={"zvd": sh}, quiet=True, interval=False)
    mid = r.rows[1]
    assert mid["sigma1"] == pytest.approx(200.0)
    assert mid["shaper_zvd_omega1"] == pytest.approx(wn[k], rel=1e-6)
    assert mid["shaper_zvd"] < 1e-6


# ------------------------------------------------------------------------------------------
# Result object, plots, progress, bad input
# ------------------------------------------------------------------------------------------


def test_result_table_csv_and_summary(tmp_path, sweep_lqi):
    r = sweep_lqi
    assert isinstance(r, SweepResult) and r.kind == "1d" and r.n_samples == 40
    np.testing.assert_allclose(r.stiffness[:, 0], np.geomspace(20.0, 2000.0, 40))
    assert r.column("sigma1").tolist() == r.stiffness[:, 0].tolist()
    out = tmp_path / "t.csv"
    r.to_csv(out)
    lines = out.read_text().splitlines()
    assert lines[0].split(",")[:3] == ["index", "sigma1", "stable"] and len(lines) == 41
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]  # written via a renamed temporary
    s = r.summary(percentiles=(10, 90))
    assert s["fraction_stable"] == pytest.approx(r.stable.mean())
    ld = s["metrics"]["least_damping"]
    stable_ld = r.column("least_damping")[r.stable]
    assert ld["p10"] == pytest.approx(np.percentile(stable_ld, 10)) and ld["n"] == r.stable.sum()
    json.dumps(s)


def test_plots_return_figures(arm, sweep_lqi, pd, lqi):
    from matplotlib.figure import Figure

    r_pd = sweep_1d(pd, arm, joint=0, stiffness_range=(20.0, 2000.0), n_points=6, n_modes_truth=N_TRUTH,
                    margins=False, quiet=True)
    mc = monte_carlo(pd, arm, {0: LogNormal(log_std=0.3)}, n_samples=12, seed=1, n_modes_truth=N_TRUTH,
                     margins=False, quiet=True)
    m2 = sweep_2d(lqi, arm, stiffness_ranges=((20.0, 2000.0), (20.0, 500.0)), n_points=4, n_modes_truth=N_TRUTH,
                  quiet=True)
    figs = [plots.plot_metrics(sweep_lqi), plots.plot_stability_map(m2), plots.plot_monte_carlo(mc),
            plots.plot_controller_comparison({"LQI": sweep_lqi, "PD": r_pd})]
    assert all(isinstance(f, Figure) for f in figs)
    ax = figs[0].axes[0]
    assert any(abs(line.get_xdata()[0] - 200.0) < 1e-9 for line in ax.get_lines() if len(line.get_xdata()) == 2)
    with pytest.raises(ValueError, match="2-D"):
        plots.plot_stability_map(sweep_lqi)


def test_progress_bar_only_on_a_terminal_outside_ci(monkeypatch):
    class Tty:
        def __init__(self, tty):
            self.tty, self.text = tty, ""

        def isatty(self):
            return self.tty

        def write(self, s):
            self.text += s

        def flush(self):
            pass

    monkeypatch.delenv("CI", raising=False)
    t = Tty(True)
    p = _Progress(10, 0, quiet=False, label="sweep", stream=t)
    p.update(10)
    p.close()
    assert "10/10" in t.text and t.text.endswith("\n")
    for tty, quiet, ci in ((False, False, None), (True, True, None), (True, False, "true")):
        if ci:
            monkeypatch.setenv("CI", ci)
        t = Tty(tty)
        p = _Progress(10, 0, quiet=quiet, label="sweep", stream=t)
        p.update(10)
        p.close()
        assert t.text == ""


def test_bad_input_says_what_and_how(arm, pd):
    kw = dict(n_modes_truth=N_TRUTH, margins=False, quiet=True)
    with pytest.raises(ValueError, match="excludes the nominal"):
        sweep_1d(pd, arm, joint=0, stiffness_range=(300.0, 900.0), n_points=5, **kw)
    with pytest.raises(ValueError, match="> 0 N m/rad"):
        sweep_1d(pd, arm, joint=0, stiffness_range=(0.0, 900.0), n_points=5, **kw)
    with pytest.raises(ValueError, match="> 0 N m/rad"):
        sweep_1d(pd, arm, joint=0, stiffness_range=(-10.0, 900.0), n_points=5, **kw)
    with pytest.raises(ValueError, match="joint index in \\[0, 1\\]"):
        sweep_1d(pd, arm, joint=2, stiffness_range=(10.0, 900.0), n_points=5, **kw)
    with pytest.raises(ValueError, match="n_samples must be an integer >= 1"):
        monte_carlo(pd, arm, {0: LogNormal(log_std=0.2)}, n_samples=0, seed=1, **kw)
    with pytest.raises(ValueError, match="n_points"):
        sweep_1d(pd, arm, joint=0, stiffness_range=(10.0, 900.0), n_points=0, **kw)
    with pytest.raises(ValueError, match="joint index"):
        monte_carlo(pd, arm, {5: LogNormal(log_std=0.2)}, n_samples=3, seed=1, **kw)
    with pytest.raises(ValueError, match="excludes its nominal"):
        monte_carlo(pd, arm, {0: Uniform(low=300.0, high=400.0)}, n_samples=3, seed=1, **kw)
    with pytest.raises(ValueError, match="log_std"):
        LogNormal(log_std=0.0)
    with pytest.raises(ValueError, match="low < high"):
        Uniform(low=5.0, high=1.0)
    with pytest.raises(ValueError, match="seed"):
        monte_carlo(pd, arm, {0: LogNormal(log_std=0.2)}, n_samples=3, seed=-1, **kw)
    with pytest.raises(ValueError, match="two different joints"):
        sweep_2d(pd, arm, joints=(0, 0), stiffness_ranges=((10, 900), (10, 900)), n_points=3, **kw)
    with pytest.raises(ValueError, match="submit"):
        sweep_1d(pd, arm, joint=0, stiffness_range=(10.0, 900.0), n_points=3, executor=object(), **kw)
    with pytest.raises(ValueError, match="controller"):
        sweep_1d("pd", arm, joint=0, stiffness_range=(10.0, 900.0), n_points=3, **kw)
