"""Uncertainty in several parameters (issue 14): Monte Carlo, worst case, robust stability margin,
truth plants at named parameters, and the manoeuvre path without a CasADi rebuild.

Independent references:

* the stability boundary of a one-link, one-mode arm under a sampled joint PD, derived here from
  the physics (frequency equation root from ``flexctrl.wave_numbers``, an eq. 23 mode shape solved
  and normalised in this file, hub/modal masses and coupling by quadrature, ZOH by
  ``scipy.linalg.expm``, the crossing of |z| = 1 by ``scipy.optimize.brentq``); with the box of
  ``Uncertainty.box`` the margin is k* = (sigma0 - sigma_b) / (sigma0 - low);
* ``flexctrl.models.linearize.coupled_model`` of the arm rebuilt with the parameters (CasADi
  linearisation, static equilibrium by its own Newton solve);
* python-control: ``closed_loop(...).poles()`` on full rebuilt plants.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import flexctrl
from reference import one_mode_link
from arms import baseline_lqg, baseline_pd, two_link_arm
from flexctrl.controllers.pd import joint_pd
from flexctrl.errors import ParameterError
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness import TruthPlants, closed_loop
from flexctrl.robustness.uncertain_analysis import (least_damping_all_poles, robust_stability_margin,
                                                     uncertainty_monte_carlo, worst_case)
from flexctrl.robustness.uncertainty import Uncertainty, with_parameters
from flexctrl.simulation import Maneuver, metrics, simulate

DT = 0.002
N_TRUTH = 3


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def pd():
    return baseline_pd(dt=DT)


@pytest.fixture(scope="module")
def lqi(arm):
    return baseline_lqg(arm, integral=True, dt=DT)


# ------------------------------------------------------------------------------------------
# The closed-form boundary: one link, one mode, sampled joint PD (built from the physics here)
# ------------------------------------------------------------------------------------------

L, EI, RHO, JH, ZETA = one_mode_link.L, one_mode_link.EI, one_mode_link.RHO, one_mode_link.JH, one_mode_link.ZETA
KP, KD, DT1, SIGMA0 = one_mode_link.KP, one_mode_link.KD, one_mode_link.DT, 500.0


_rho_physics = one_mode_link.spectral_radius


@pytest.fixture(scope="module")
def boundary():
    grid = np.geomspace(5.0, SIGMA0, 30)
    f = [_rho_physics(s) - 1.0 for s in grid]
    k = max(i for i in range(len(grid) - 1) if f[i] > 0 >= f[i + 1])
    return scipy.optimize.brentq(lambda s: _rho_physics(s) - 1.0, grid[k], grid[k + 1], xtol=1e-12, rtol=1e-14)


def _one_link():
    link = flexctrl.Link(length=L, flexural_rigidity=EI, linear_density=RHO, joint_stiffness=SIGMA0,
                         hub_inertia=JH, damping_ratio=ZETA)
    return flexctrl.Arm(links=[link]), joint_pd(KP, KD, dt=DT1, n_joints=1)


@pytest.mark.parametrize("low_factor", [0.5, 1.5])
def test_robust_margin_matches_the_closed_form_boundary(boundary, low_factor):
    arm1, c = _one_link()
    low = low_factor * boundary
    unc = Uncertainty({"joint_stiffness1": (low, 2 * SIGMA0)})
    expected = (SIGMA0 - boundary) / (SIGMA0 - low)  # box: sigma0 - k (sigma0 - low) reaches the boundary
    m = robust_stability_margin(c, arm1, unc, n_modes_truth=1, rtol=1e-9)
    assert m.margin == pytest.approx(expected, rel=1e-6)
    assert m.margin_upper == pytest.approx(expected, rel=1e-6)
    assert m.covers_stated_ranges == (expected >= 1.0)
    assert ("NOT" in m.statement) == (expected < 1.0)
    # the destabilising set is the boundary itself, on the face of the box of that scale
    assert m.parameters["joint_stiffness1"] == pytest.approx(boundary, rel=1e-8)
    lo, _ = unc.box(arm1, m.margin_upper)
    assert m.values[0] == pytest.approx(lo[0], rel=1e-12)
    assert _rho_physics(m.parameters["joint_stiffness1"]) >= 1.0 - 1e-9
    assert m.worst_case.stable and m.worst_case.scale == pytest.approx(m.margin)


def test_worst_case_on_the_box_boundary_when_the_margin_is_below_one(arm, lqi):
    # the LQI designed at 200 N m/rad loses stability near 119 N m/rad on joint 1 (issue 14)
    unc = Uncertainty({"joint_stiffness1": (80.0, 400.0), "payload_mass": (0.1, 0.4)})
    m = robust_stability_margin(lqi, arm, unc, n_modes_truth=N_TRUTH, rtol=1e-6, n_samples=16, n_starts=1,
                                max_evaluations=60)
    assert m.margin < 1.0 and not m.covers_stated_ranges
    assert m.margin_upper - m.margin <= 1e-6 * m.margin_upper
    lo, hi = unc.box(arm, m.margin_upper)
    on_face = np.isclose(m.values, lo, rtol=1e-9, atol=0) | np.isclose(m.values, hi, rtol=1e-9, atol=0)
    assert on_face.any()
    assert np.all(m.values >= lo * (1 - 1e-12)) and np.all(m.values <= hi * (1 + 1e-12))
    # independently: the full rebuild at that set is unstable (python-control poles)
    P = TruthPlants(arm, [0.0, 0.0], n_modes=N_TRUTH)
    rho = float(np.max(np.abs(closed_loop(lqi, P.plant(m.parameters)).poles())))
    assert rho >= 1.0 - 1e-9
    # and the worst case of the stated box is unstable, on its boundary
    wc = worst_case(lqi, arm, unc, n_modes_truth=N_TRUTH, n_samples=16, n_starts=1, max_evaluations=60)
    assert not wc.stable and wc.least_damping < 0
    assert wc.on_boundary[0] and wc.parameters["joint_stiffness1"] == 80.0  # the softest joint


def test_worst_case_never_better_than_monte_carlo_and_real(arm, pd):
    unc = Uncertainty({"joint_stiffness1": (100.0, 400.0), "payload_mass": (0.0, 0.6),
                       "flexural_rigidity2": (3.0, 8.0)})
    wc = worst_case(pd, arm, unc, n_modes_truth=N_TRUTH, n_samples=32, n_starts=2, max_evaluations=80)
    assert wc.least_damping <= wc.monte_carlo_least_damping
    # an independent Monte Carlo (other draws, other seed): the worst case is at least as bad
    mc = uncertainty_monte_carlo(pd, arm, unc, n_samples=60, seed=11, n_modes_truth=N_TRUTH, quiet=True)
    zeta_mc = np.where(mc.stable, np.minimum(mc.column("least_damping"), 1.0), -np.inf)
    assert wc.least_damping <= zeta_mc.min() + 1e-12
    # the number is the loop's: poles by python-control on the arm rebuilt at the worst case
    full = coupled_model(with_parameters(arm, wc.parameters), [0.0, 0.0], n_modes=N_TRUTH)
    z = closed_loop(pd, full).poles()
    assert least_damping_all_poles(z, DT) == pytest.approx(wc.least_damping, rel=1e-7)
    assert np.all(wc.values >= wc.lower) and np.all(wc.values <= wc.upper)


def test_least_damping_over_all_poles_by_hand():
    dt = 0.01
    s = np.array([-1 + 10j, -1 - 10j, -3.0, -0.5 + 1j, -0.5 - 1j])
    assert least_damping_all_poles(np.exp(s * dt), dt) == pytest.approx(1.0 / math.hypot(1.0, 10.0), rel=1e-12)
    s_unstable = np.array([-1 + 10j, -1 - 10j, 0.2])  # a real unstable pole: -1
    assert least_damping_all_poles(np.exp(s_unstable * dt), dt) == pytest.approx(-1.0)
    assert least_damping_all_poles(np.array([0.0, 0.5]), dt) == pytest.approx(1.0)  # deadbeat pole: +1


# ------------------------------------------------------------------------------------------
# Monte Carlo: documented draws, seeds, executors
# ------------------------------------------------------------------------------------------

UNC2 = Uncertainty({"joint_stiffness1": (120.0, 300.0), "linear_density2": (0.6, 1.0),
                    "payload_inertia": (5e-5, 3e-4)},
                   distributions={"joint_stiffness1": flexctrl.robustness.LogNormal(log_std=0.2)})


def _same_rows(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            x, y = ra[k], rb[k]
            assert (isinstance(x, float) and math.isnan(x) and math.isnan(y)) or x == y, (k, x, y)


def test_monte_carlo_reproducible_with_the_documented_draws(arm, pd):
    kw = dict(n_samples=10, n_modes_truth=N_TRUTH, quiet=True)
    a = uncertainty_monte_carlo(pd, arm, UNC2, seed=4, **kw)
    b = uncertainty_monte_carlo(pd, arm, UNC2, seed=4, **kw)
    c = uncertainty_monte_carlo(pd, arm, UNC2, seed=5, **kw)
    _same_rows(a.rows, b.rows)
    assert not np.array_equal(a.stiffness, c.stiffness)
    rng = np.random.default_rng(4)  # parameters in order, n each; LogNormal median = nominal
    np.testing.assert_array_equal(a.column("joint_stiffness1"), 200.0 * np.exp(0.2 * rng.standard_normal(10)))
    np.testing.assert_array_equal(a.column("linear_density2"), rng.uniform(0.6, 1.0, 10))
    np.testing.assert_array_equal(a.column("payload_inertia"), rng.uniform(5e-5, 3e-4, 10))
    assert a.kind == "uncertainty" and a.joints == UNC2.names and all(r["seed"] == 4 for r in a.rows)
    # each row is the loop on that arm: python-control poles on the full rebuild
    r = a.rows[3]
    full = coupled_model(with_parameters(arm, {k: r[k] for k in UNC2.names}), [0.0, 0.0], n_modes=N_TRUTH)
    assert r["spectral_radius"] == pytest.approx(float(np.max(np.abs(closed_loop(pd, full).poles()))), rel=1e-9)
    w1 = worst_case(pd, arm, UNC2, n_modes_truth=N_TRUTH, n_samples=8, n_starts=1, max_evaluations=20, seed=3)
    w2 = worst_case(pd, arm, UNC2, n_modes_truth=N_TRUTH, n_samples=8, n_starts=1, max_evaluations=20, seed=3)
    assert w1.least_damping == w2.least_damping and np.array_equal(w1.values, w2.values)


def test_resumable_results_file(tmp_path, arm, pd):
    path = tmp_path / "u.jsonl"
    kw = dict(n_samples=6, seed=2, n_modes_truth=N_TRUTH, quiet=True, results=path)
    full = uncertainty_monte_carlo(pd, arm, UNC2, **kw)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:4]) + "\n")  # header + 3 rows survive an interruption
    again = uncertainty_monte_carlo(pd, arm, UNC2, **kw)
    assert again.n_resumed == 3 and again.n_computed == 3
    _same_rows(full.rows, again.rows)
    with pytest.raises(ParameterError, match="different arguments"):
        uncertainty_monte_carlo(pd, arm, UNC2, **{**kw, "seed": 3})


def test_thread_pool_equals_serial(arm, pd):
    from concurrent.futures import ThreadPoolExecutor

    kw = dict(n_samples=8, seed=1, n_modes_truth=N_TRUTH, quiet=True)
    wkw = dict(n_modes_truth=N_TRUTH, n_samples=8, n_starts=1, max_evaluations=20)
    serial, wserial = uncertainty_monte_carlo(pd, arm, UNC2, **kw), worst_case(pd, arm, UNC2, **wkw)
    with ThreadPoolExecutor(2) as ex:
        par = uncertainty_monte_carlo(pd, arm, UNC2, executor=ex, chunk_size=2, **kw)
        wpar = worst_case(pd, arm, UNC2, executor=ex, **wkw)
    _same_rows(serial.rows, par.rows)
    assert wpar.least_damping == wserial.least_damping and np.array_equal(wpar.values, wserial.values)


@pytest.mark.slow
def test_dask_local_cluster_equals_serial(arm, pd):
    distributed = pytest.importorskip("distributed")
    kw = dict(n_samples=8, seed=1, n_modes_truth=N_TRUTH, quiet=True)
    wkw = dict(n_modes_truth=N_TRUTH, n_samples=8, n_starts=1, max_evaluations=20)
    serial, wserial = uncertainty_monte_carlo(pd, arm, UNC2, **kw), worst_case(pd, arm, UNC2, **wkw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        ex = client.get_executor()
        par = uncertainty_monte_carlo(pd, arm, UNC2, executor=ex, chunk_size=2, **kw)
        wpar = worst_case(pd, arm, UNC2, executor=ex, **wkw)
    _same_rows(serial.rows, par.rows)
    assert par.identity == serial.identity
    assert wpar.least_damping == wserial.least_damping and np.array_equal(wpar.values, wserial.values)


# ------------------------------------------------------------------------------------------
# Truth plants at named parameters (gravity: the static equilibrium re-solved) and the fast
# manoeuvre path
# ------------------------------------------------------------------------------------------

VALUES = {"payload_mass": 0.5, "linear_density2": 1.1, "flexural_rigidity1": 7.0, "hub_inertia2": 0.008,
          "damping_ratio1": 0.03, "joint_stiffness2": 60.0, "payload_offset": 0.05}


@pytest.mark.parametrize("gravity, cfg", [(0.0, [0.0, 0.0]), (9.81, [-1.2, 0.5])])
def test_named_parameters_equal_the_full_rebuild(arm, gravity, cfg):
    g_arm = dataclasses.replace(arm, gravity=gravity)
    plants = TruthPlants(g_arm, cfg, n_modes=N_TRUTH)
    ref = coupled_model(with_parameters(g_arm, VALUES), cfg, n_modes=N_TRUTH)
    A, B, C = plants.matrices(VALUES)
    for X, Y in ((A, ref.ss.A), (B, ref.ss.B), (C, ref.ss.C)):
        assert np.max(np.abs(X - np.asarray(Y))) <= 1e-9 * np.max(np.abs(Y))
    lin = plants.linear_plant(VALUES)
    np.testing.assert_allclose(lin.x0, ref.x0, rtol=0, atol=1e-9 * np.max(np.abs(ref.x0)) + 1e-15)
    np.testing.assert_allclose(lin.u0, ref.u0, rtol=0, atol=1e-9 * (np.max(np.abs(ref.u0)) + 1.0))
    np.testing.assert_allclose(lin.y0, ref.y0, rtol=0, atol=1e-9 * np.max(np.abs(ref.y0)))
    np.testing.assert_allclose(lin.D, ref.D, rtol=1e-9, atol=0)
    if gravity:  # the sag moved with the parameters: the equilibrium was solved anew, not reused
        nq = ref.M.shape[0]
        assert np.max(np.abs(ref.x0[2:nq] - plants.nominal.x0[2:nq])) > 1e-6
        assert np.max(np.abs(ref.u0 - plants.nominal.u0)) > 1e-3
    # the joint-index and name forms of a stiffness are one plant
    np.testing.assert_array_equal(plants.matrices({1: 60.0})[0], plants.matrices({"joint_stiffness2": 60.0})[0])


def test_fast_manoeuvre_path_equals_the_rebuild(arm, lqi):
    from flexctrl.robustness.evaluate import evaluate_sample

    plants = TruthPlants(arm, [0.0, 0.0], n_modes=N_TRUTH)
    man = Maneuver(start=(0.0, 0.0), goal=(0.2, -0.1), duration=0.3)
    sample = {0: 170.0, "payload_mass": 0.3}
    runs = [simulate(lqi, P, t_final=2.0, reference=man) for P in (plants.plant(sample), plants.linear_plant(sample))]
    old, new = (metrics(r, man) for r in runs)
    np.testing.assert_array_equal(new.settling_time, old.settling_time)
    for f in ("residual_vibration_peak", "residual_vibration_rms", "overshoot", "peak_torque"):
        np.testing.assert_allclose(getattr(new, f), getattr(old, f), rtol=1e-9)
    assert new.ee_error == pytest.approx(old.ee_error, rel=1e-6, abs=1e-12)
    np.testing.assert_allclose(runs[1].y, runs[0].y, rtol=0, atol=1e-9 * np.max(np.abs(runs[0].y)))
    row = evaluate_sample(lqi, plants, sample, margins=False, maneuver=man, t_final=2.0)
    np.testing.assert_array_equal(row["settling_time1"], old.settling_time[0])
    assert row["sigma1"] == 170.0
    assert row["residual_vibration_peak1"] == pytest.approx(old.residual_vibration_peak[0], rel=1e-9)


# ------------------------------------------------------------------------------------------
# Uncertainty helpers and bad input
# ------------------------------------------------------------------------------------------


def test_scale_of_inverts_the_box(arm):
    unc = Uncertainty({"joint_stiffness1": (100.0, 400.0), "payload_mass": (0.1, 0.3)})
    for k in (0.3, 1.0, 2.0):
        lo, hi = unc.box(arm, k)
        assert unc.scale_of(arm, [lo[0], 0.2]) == pytest.approx(k)
        assert unc.scale_of(arm, [200.0, hi[1]]) == pytest.approx(k)
    assert unc.scale_of(arm, unc.nominal(arm)) == 0.0


def test_bad_input_says_what_and_how(arm, pd):
    unc = Uncertainty({"joint_stiffness1": (100.0, 400.0)})
    with pytest.raises(ParameterError, match="scale"):
        worst_case(pd, arm, unc, n_modes_truth=N_TRUTH, scale=-1.0)
    with pytest.raises(ParameterError, match="rtol"):
        robust_stability_margin(pd, arm, unc, n_modes_truth=N_TRUTH, rtol=0.0)
    with pytest.raises(ParameterError, match="excludes the nominal"):
        worst_case(pd, arm, Uncertainty({"joint_stiffness1": (300.0, 400.0)}), n_modes_truth=N_TRUTH)
    with pytest.raises(ParameterError, match="Uncertainty"):
        worst_case(pd, arm, {"joint_stiffness1": (100.0, 400.0)}, n_modes_truth=N_TRUTH)
    with pytest.raises(TypeError):
        worst_case(pd, arm, unc, n_modes_truth=N_TRUTH, n_start=2)  # unknown options are rejected
    plants = TruthPlants(arm, [0.0, 0.0], n_modes=N_TRUTH)
    with pytest.raises(ParameterError, match="damping_ratio1"):
        plants.matrices({"damping_ratio1": 1.5})
    with pytest.raises(ParameterError, match="unknown uncertain parameter"):
        plants.matrices({"stiffness1": 10.0})
    unstable = dataclasses.replace(pd, Dc=-pd.Dc)  # positive feedback: the rigid modes diverge
    with pytest.raises(ParameterError, match="unstable at the nominal"):
        robust_stability_margin(unstable, arm, unc, n_modes_truth=N_TRUTH)
