"""Loop analysis, stiffness root locus and their figures (issue 11).

References are independent of the code under test:

* a rigid body plus one flexible mode, collocated, under joint PD: the sampled loop's transfer
  function in closed form (ZOH by partial fractions of G(s)/s, z-transforms of 1/s^k and
  1/(s - p)), crossovers by ``scipy.optimize.brentq`` on that closed form;
* a first-order plant under a pure gain: crossover and phase margin from |e^{j theta} - p| = K;
* a pure delay: z^-d multiplies the loop, the phase margin drops by omega_c d dt exactly;
* python-control's ``disk_margins`` (SISO; MIMO where slycot is installed), a brute-force mu of a
  2 x 2 matrix, state-space matrices built here for Ms and Mt on a very fine grid;
* gain margins of the two-link arm checked by scaling one actuator's gain in a closed-loop matrix
  built here, and the root locus against ``closed_loop(...).poles()`` and ``stability_interval``.
"""

from __future__ import annotations

import math

import control
import matplotlib
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from flexctrl.controllers.base import LinearController
from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.controllers.pd import joint_pd
from flexctrl.errors import ParameterError
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness.closed_loop import closed_loop
from flexctrl.robustness.interval import stability_interval
from flexctrl.robustness.loop_analysis import loop_analysis, structured_singular_value
from flexctrl.robustness.loop_plots import plot_loop_gains, plot_root_locus, plot_singular_values
from flexctrl.robustness.root_locus import stiffness_root_locus
from flexctrl.robustness.truth import TruthPlants
from arms import two_link_arm

matplotlib.use("Agg")

# rigid body + one collocated mode: theta = q_r + b eta, J q_r'' = tau, eta'' + 2 z w eta' + w^2 eta = b tau
J, BM, W0, Z0, DT = 0.05, 2.0, 2 * math.pi * 5.0, 0.02, 0.005
KP, KD = 2.0, 0.3


def modal_plant(zeta=Z0):
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, -W0**2, 0, -2 * zeta * W0]], float)
    B = np.array([[0], [0], [1 / J], [BM]])
    C = np.array([[1, BM, 0, 0], [0, 0, 1, BM]], float)
    return control.ss(A, B, C, np.zeros((2, 1)), inputs=["tau1"], outputs=["theta1", "theta1_dot"])


def loop_closed_form(z, *, zeta=Z0, kp=KP, kd=KD, delay=0, dt=DT):
    """L(z) = z^-d (kp P_theta + kd P_rate) of the sampled PD loop, ZOH in closed form."""
    z = np.asarray(z, complex)
    p1, p2 = np.roots([1.0, 2 * zeta * W0, W0**2])
    e1, e2 = np.exp(p1 * dt), np.exp(p2 * dt)
    # rigid body: (1 - 1/z) Z{1/(J s^3)} and (1 - 1/z) Z{1/(J s^2)}
    P_th = dt**2 * (z + 1) / (2 * J * (z - 1) ** 2)
    P_v = dt / (J * (z - 1))
    # mode, theta: b^2 / (s (s - p1)(s - p2)) by residues; (1 - 1/z) r z / (z - e) = r (z - 1) / (z - e)
    r0, r1, r2 = BM**2 / (p1 * p2), BM**2 / (p1 * (p1 - p2)), BM**2 / (p2 * (p2 - p1))
    P_th = P_th + r0 + r1 * (z - 1) / (z - e1) + r2 * (z - 1) / (z - e2)
    # mode, rate: b^2 / ((s - p1)(s - p2))
    q1, q2 = BM**2 / (p1 - p2), BM**2 / (p2 - p1)
    P_v = P_v + q1 * (z - 1) / (z - e1) + q2 * (z - 1) / (z - e2)
    return (kp * P_th + kd * P_v) * z ** (-delay)


def _roots(g, w):
    v = g(w)
    return [scipy.optimize.brentq(g, w[k], w[k + 1], xtol=1e-14) for k in np.flatnonzero(np.sign(v[:-1]) != np.sign(v[1:]))]


@pytest.mark.parametrize("delay", [0, 1])
def test_margins_of_rigid_body_plus_mode_under_pd_match_closed_form(delay):
    a = loop_analysis(joint_pd(KP, KD, dt=DT, n_joints=1), modal_plant(), delay=delay)
    assert a.stable

    def Lw(w):
        return loop_closed_form(np.exp(1j * w * DT), delay=delay)

    nyq = math.pi / DT
    w = np.linspace(1e-3, nyq - 1e-9, 20001)
    wc = _roots(lambda x: abs(Lw(x)) - 1.0, w)
    pms = [(math.degrees(np.angle(Lw(x))) + 360.0) % 360.0 - 180.0 for x in wc]
    k = int(np.argmin(np.abs(pms)))
    assert a.phase_margin_deg[0] == pytest.approx(pms[k], abs=1e-6)
    assert a.gain_crossover_hz[0] == pytest.approx(wc[k] / (2 * math.pi), rel=1e-8)
    # critical gains: L real and negative (interior crossings of Im L = 0, and z = -1)
    crit = [(-1.0 / Lw(x).real, x) for x in _roots(lambda x: Lw(x).imag, w) if Lw(x).real < 0]
    if Lw(nyq).real < 0:
        crit.append((-1.0 / Lw(nyq).real, nyq))
    k_up, w_up = min(c for c in crit if c[0] > 1)
    assert a.gain_margin_upper_db[0] == pytest.approx(20 * math.log10(k_up), abs=1e-7)
    assert a.phase_crossover_upper_hz[0] == pytest.approx(w_up / (2 * math.pi), rel=1e-8)
    assert not [c for c in crit if c[0] < 1]
    assert a.gain_margin_lower_db[0] == -math.inf and math.isnan(a.phase_crossover_lower_hz[0])
    # the loop's own response agrees with the closed form
    om = np.array([0.3, 7.0, W0, 200.0])
    assert np.allclose(a.joint_loop_response(om)[:, 0], Lw(om), rtol=1e-9)
    assert np.allclose(a.frequency_response(om).L[:, 0, 0], Lw(om), rtol=1e-9)


def test_pure_gain_on_first_order_plant_closed_form():
    a_, b_, k, dt = 3.0, 2.0, 4.0, 0.01
    plant = control.ss([[-a_]], [[b_]], [[1.0]], [[0.0]], inputs=["tau1"], outputs=["y1"])
    ctrl = LinearController(name="gain", dt=dt, sensors=("y1",), n_joints=1, Ac=np.zeros((0, 0)),
                            Bc=np.zeros((0, 2)), Cc=np.zeros((1, 0)), Dc=np.array([[-k, k]]),
                            y0=np.zeros(1), r0=np.zeros(1), u0=np.zeros(1))
    a = loop_analysis(ctrl, plant)
    p = math.exp(-a_ * dt)
    Kp = k * b_ * (1 - p) / a_  # L(z) = Kp / (z - p)
    # phase crossover only at z = -1: L(-1) = -Kp / (1 + p)
    assert a.gain_margin_upper_db[0] == pytest.approx(20 * math.log10((1 + p) / Kp), abs=1e-9)
    assert a.phase_crossover_upper_hz[0] == pytest.approx(0.5 / dt, rel=1e-12)
    # gain crossover |e^{j th} - p| = Kp
    th = math.acos((1 + p * p - Kp * Kp) / (2 * p))
    pm = 180.0 - math.degrees(np.angle(np.exp(1j * th) - p))
    assert a.phase_margin_deg[0] == pytest.approx(pm, abs=1e-7)
    assert a.gain_crossover_hz[0] == pytest.approx(th / dt / (2 * math.pi), rel=1e-9)
    assert a.gain_margin_lower_db[0] == -math.inf
    # S = (z - p) / (z - p + Kp): its peak is at z = -1 (the closed-loop pole p - Kp is on the real axis)
    assert a.sensitivity_peak == pytest.approx((1 + p) / (1 + p - Kp), rel=1e-9)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_pure_delay_lowers_phase_margin_by_omega_c_d_dt(delay):
    ctrl = joint_pd(KP, KD, dt=DT, n_joints=1)
    a0 = loop_analysis(ctrl, modal_plant())
    ad = loop_analysis(ctrl, modal_plant(), delay=delay)
    wc = 2 * math.pi * a0.gain_crossover_hz[0]
    assert ad.gain_crossover_hz[0] == pytest.approx(a0.gain_crossover_hz[0], rel=1e-9)
    assert ad.phase_margin_deg[0] == pytest.approx(a0.phase_margin_deg[0] - math.degrees(wc * delay * DT), abs=1e-6)


def _sampled(plant, dt):
    """ZOH (Ad, Bd) by the block-matrix exponential, written here."""
    A, B = np.asarray(plant.A), np.asarray(plant.B)
    n, m = B.shape
    E = np.zeros((n + m, n + m))
    E[:n, :n], E[:n, n:] = A, B
    F = scipy.linalg.expm(E * dt)
    return F[:n, :n], F[:n, n:]


def test_disk_margin_against_python_control_siso():
    plant = modal_plant()
    ctrl = joint_pd(KP, KD, dt=DT, n_joints=1)
    a = loop_analysis(ctrl, plant)
    Ad, Bd = _sampled(plant, DT)
    L = control.ss(Ad, Bd, np.array([[KP, KD]]) @ np.asarray(plant.C), [[0.0]], DT)
    # brute force: a fine linear grid, then a finer one between the neighbours of its worst point
    w = np.linspace(1e-3, math.pi / DT, 40001)
    k = int(np.argmin(control.disk_margins(L, w, skew=0.0, returnall=True)[0]))
    dm, dgm, dpm = control.disk_margins(L, np.linspace(w[max(k - 1, 0)], w[k + 1], 2001), skew=0.0)
    assert a.disk_margin == pytest.approx(dm, rel=1e-6)
    assert a.loop_disk_margin[0] == pytest.approx(dm, rel=1e-6)
    assert a.disk_gain_margin_db == pytest.approx(dgm, rel=1e-5)
    assert a.disk_phase_margin_deg == pytest.approx(dpm, rel=1e-5)
    assert a.loop_disk_gain_margin_db[0] == pytest.approx(dgm, rel=1e-5)


def test_structured_singular_value_of_2x2_against_brute_force():
    """For complex scalar blocks mu(M) = max over diagonal unitary Q of rho(Q M) (Doyle 1982): for
    2 x 2, Q = diag(1, e^{j phi}), a one-dimensional scan with eigenvalues in closed form."""
    rng = np.random.default_rng(3)

    def rho(phi):
        e = np.exp(1j * np.atleast_1d(phi))
        tr, det = M[0, 0] + M[1, 1] * e, np.linalg.det(M) * e
        disc = np.sqrt(tr * tr - 4 * det)
        return np.maximum(np.abs(tr + disc), np.abs(tr - disc)) / 2

    for _ in range(4):
        M = rng.normal(size=(2, 2)) + 1j * rng.normal(size=(2, 2))
        M[0, 1] *= 8.0  # badly scaled: sigma_max is far above mu
        phi = np.linspace(0, 2 * np.pi, 200001)
        k = int(np.argmax(rho(phi)))
        r = scipy.optimize.minimize_scalar(lambda x: -rho(x)[0], bounds=(phi[max(k - 1, 0)], phi[min(k + 1, phi.size - 1)]),
                                           method="bounded", options={"xatol": 1e-13})
        mu = max(-r.fun, rho(phi[k])[0])
        assert structured_singular_value(M) == pytest.approx(mu, rel=1e-7)
        assert mu < 0.9 * np.linalg.norm(M, 2)
    M = np.diag([0.3, 2.0 + 1.0j])  # diagonal: mu is the largest |m_ii|
    assert structured_singular_value(M) == pytest.approx(abs(2.0 + 1.0j), rel=1e-12)


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def plants(arm):
    return TruthPlants(arm, [0.0, 0.0], n_modes=2)


@pytest.fixture(scope="module")
def pd2():
    return joint_pd([8.0, 1.0], [2.5, 0.1], dt=0.002, n_joints=2)


@pytest.fixture(scope="module")
def lqi(arm):
    d = lqr_design(coupled_model(arm, [0.0, 0.0], n_modes=2),
                   {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3}, 1.0,
                   dt=0.002, integral=True, integral_weight=100.0)
    return lqg(d, sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])


def _pd_closed_loop(plant, pd, dt, gains):
    """Sampled closed loop of a static joint PD with actuator gain factors ``gains``, built here."""
    ss = plant.ss
    Ad, Bd = _sampled(ss, dt)
    names = list(ss.output_labels)
    Cs = np.asarray(ss.C)[[names.index(s) for s in pd.sensors]]
    K = pd.Dc[:, :len(pd.sensors)]
    return Ad, Bd, Cs, K, Ad + Bd @ np.diag(gains) @ K @ Cs


def test_gain_margins_are_where_an_actuator_gain_destabilises_the_loop(plants, lqi):
    plant = plants.nominal
    a = loop_analysis(lqi, plant)
    assert a.stable
    Ad, Bd = _sampled(plant.ss, lqi.dt)
    names = list(plant.ss.output_labels)
    Cs = np.asarray(plant.ss.C)[[names.index(s) for s in lqi.sensors]]
    ny = len(lqi.sensors)

    def rho(i, k):
        g = np.ones(2)
        g[i] = k
        G = np.diag(g)
        A = np.block([[Ad + Bd @ G @ lqi.Dc[:, :ny] @ Cs, Bd @ G @ lqi.Cc], [lqi.Bc[:, :ny] @ Cs, lqi.Ac]])
        return np.max(np.abs(np.linalg.eigvals(A)))

    for i in range(2):
        for gm in (a.gain_margin_upper_db[i], a.gain_margin_lower_db[i]):
            assert math.isfinite(gm)
            k = 10 ** (gm / 20)
            inside, outside = (k * (1 - 1e-6), k * (1 + 1e-6)) if gm > 0 else (k * (1 + 1e-6), k * (1 - 1e-6))
            assert rho(i, inside) < 1.0 < rho(i, outside)
    # the multivariable disk margin cannot exceed the smallest single-loop one
    assert a.disk_margin <= np.min(a.loop_disk_margin) * (1 + 1e-9)


def test_mimo_disk_margin_against_python_control_with_slycot(plants, lqi):
    pytest.importorskip("slycot")  # python-control's MIMO disk margin needs it
    a = loop_analysis(lqi, plants.nominal)
    w = np.geomspace(1e-2, math.pi / lqi.dt, 4000)
    k = int(np.argmin(control.disk_margins(a.loop, w, skew=0.0, returnall=True)[0]))
    dm, _, _ = control.disk_margins(a.loop, np.linspace(w[k - 1], w[k + 1], 2001), skew=0.0)
    assert a.disk_margin == pytest.approx(dm, rel=1e-7)


def test_sensitivity_peaks_against_a_very_fine_grid(plants, pd2):
    plant = plants.nominal
    a = loop_analysis(pd2, plant)
    Ad, Bd, Cs, K, Acl = _pd_closed_loop(plant, pd2, pd2.dt, np.ones(2))
    w = np.geomspace(1e-2, math.pi / pd2.dt, 200000)
    z = np.exp(1j * w * pd2.dt)
    X = np.linalg.solve(z[:, None, None] * np.eye(Acl.shape[0]) - Acl, np.broadcast_to(Bd.astype(complex), (z.size,) + Bd.shape))
    S = np.eye(2) + (K @ Cs) @ X  # plant-input sensitivity: u = d + K y
    T = np.eye(2) - S
    ms, mt = np.linalg.norm(S, 2, axis=(1, 2)), np.linalg.norm(T, 2, axis=(1, 2))
    assert a.sensitivity_peak == pytest.approx(ms.max(), rel=1e-5)
    assert a.sensitivity_peak >= ms.max() * (1 - 1e-12)
    assert a.complementary_sensitivity_peak == pytest.approx(mt.max(), rel=1e-5)
    assert a.sensitivity_peak_hz == pytest.approx(w[np.argmax(ms)] / (2 * math.pi), rel=1e-3)
    assert a.complementary_sensitivity_peak_hz == pytest.approx(w[np.argmax(mt)] / (2 * math.pi), rel=1e-3)
    fr = a.frequency_response(w[::1000])
    assert np.allclose(fr.S, S[::1000], atol=1e-9) and np.allclose(fr.T, T[::1000], atol=1e-9)
    assert np.allclose(fr.S @ (np.eye(2) + fr.L), np.eye(2), atol=1e-8)


UNSTABLE_PD = {"kp": [8.0, 1.0], "kd": [60.0, 0.1]}  # kd dt / J_hub >> 2: the sampled rate loop diverges


def test_unstable_loop_is_flagged_and_has_no_margins(plants):
    pd = joint_pd(**UNSTABLE_PD, dt=0.002, n_joints=2)
    a = loop_analysis(pd, plants.nominal)
    _, _, _, _, Acl = _pd_closed_loop(plants.nominal, pd, pd.dt, np.ones(2))
    assert np.max(np.abs(np.linalg.eigvals(Acl))) > 1.0
    assert a.stable is False and a.spectral_abscissa > 0
    for name in ("gain_margin_lower_db", "gain_margin_upper_db", "phase_margin_deg", "gain_crossover_hz",
                 "loop_disk_margin", "loop_disk_gain_margin_db", "loop_disk_phase_margin_deg"):
        assert np.all(np.isnan(getattr(a, name))), name
    for name in ("disk_margin", "disk_gain_margin_db", "disk_phase_margin_deg", "sensitivity_peak",
                 "complementary_sensitivity_peak", "sensitivity_peak_hz"):
        assert math.isnan(getattr(a, name)), name


def test_grid_resolves_a_lightly_damped_peak():
    # a small rate gain leaves the closed-loop rigid-body mode (sqrt(kp / J) = 6.3 rad/s) with
    # damping ratio ~0.0016 (the hold's lag eats most of kd): |T| peaks at ~300 in a 0.01 rad/s band
    kd = 0.006
    a = loop_analysis(joint_pd(KP, kd, dt=DT, n_joints=1), modal_plant())
    assert a.stable and a.least_damping < 0.002

    def T(w):
        L = loop_closed_form(np.exp(1j * np.asarray(w) * DT), kd=kd)
        return np.abs(L / (1 + L))

    w_cl = math.sqrt(KP / J)
    w = np.linspace(0.8 * w_cl, 1.2 * w_cl, 400001)  # the true peak: a fine scan, then a local search
    k = int(np.argmax(T(w)))
    r = scipy.optimize.minimize_scalar(lambda x: -T(x), bounds=(w[k - 1], w[k + 1]), method="bounded",
                                       options={"xatol": 1e-12})
    true = -r.fun
    assert true > 100  # a sharp resonance
    on_grid = np.max(np.abs(a.frequency_response().T[:, 0, 0]))
    assert on_grid == pytest.approx(true, rel=1e-2) and on_grid <= true * (1 + 1e-9)
    assert a.complementary_sensitivity_peak == pytest.approx(true, rel=1e-6)  # refined between grid points
    plain = T(np.geomspace(a.omega[0], a.omega[-1], a.omega.size))  # a log grid of the same size misses it
    assert plain.max() < 0.9 * true


def test_root_locus_nominal_poles_equal_closed_loop_poles(arm, plants, lqi):
    rl = stiffness_root_locus(lqi, arm, joint=0, stiffness_range=(40.0, 1000.0), n_points=25, n_modes_truth=2,
                              plants=plants)
    z = closed_loop(lqi, coupled_model(arm, [0.0, 0.0], n_modes=2)).poles()
    s = np.log(z.astype(complex)) / lqi.dt
    cost = np.abs(s[:, None] - rl.nominal_poles[None, :])
    i, j = scipy.optimize.linear_sum_assignment(cost)
    assert np.all(cost[i, j] <= 1e-6 * np.maximum(1.0, np.abs(s[i])))
    assert rl.poles.shape == (25, s.size) and np.all(np.diff(rl.stiffness) > 0)
    # the boundary next to the nominal is the stability interval's end
    si = stability_interval(lqi, arm, joint=0, n_modes_truth=2, search_range=(40.0 / 200.0, 1000.0 / 200.0),
                            plants=plants)
    assert si.lower is not None and rl.interval_lower == pytest.approx(si.lower, rel=3e-6)
    assert (rl.interval_upper is None) == (si.upper is None)
    for b in rl.boundaries:  # stable on one side, unstable on the other, by python-control's poles
        rho = [np.max(np.abs(closed_loop(lqi, plants.plant({0: b * f})).poles())) for f in (1 - 1e-5, 1 + 1e-5)]
        assert (rho[0] < 1.0) != (rho[1] < 1.0)
    assert np.array_equal(rl.stable, rl.spectral_abscissa < 0)


def test_figures_build_with_labelled_axes(arm, plants, lqi, pd2):
    a = loop_analysis(lqi, plants.nominal)
    fig = plot_singular_values(a)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "frequency [Hz]" and ax.get_ylabel() == "singular value [dB]"
    assert "plant input" in ax.get_title()
    fig = plot_loop_gains(a)
    assert len(fig.axes) == 4
    assert [ax.get_title() for ax in fig.axes[:2]] == ["joint 1: loop broken at actuator 1",
                                                      "joint 2: loop broken at actuator 2"]
    assert all(ax.get_xlabel() == "frequency [Hz]" for ax in fig.axes[2:])
    texts = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert "phase margin" in texts and "gain margin" in texts
    bad = loop_analysis(joint_pd(**UNSTABLE_PD, dt=0.002, n_joints=2), plants.nominal)
    assert "no margins" in " ".join(t.get_text() for ax in plot_loop_gains(bad).axes for t in ax.texts)
    assert "UNSTABLE" in plot_singular_values(bad).axes[0].get_title()
    rl = stiffness_root_locus(lqi, arm, joint=0, stiffness_range=(40.0, 1000.0), n_points=12, n_modes_truth=2,
                              plants=plants)
    fig = plot_root_locus(rl)
    ax, cax = fig.axes
    assert cax.get_ylabel() == "joint 1 stiffness sigma_1 [N m/rad]"
    assert ax.get_xlabel().startswith("real part Re s [1/s]") and "[Hz]" in ax.get_ylabel()
    labels = [h.get_label() for h in ax.get_legend().legend_handles]
    assert any(lab.startswith("nominal poles") for lab in labels)
    assert any(lab.startswith("stability boundary") for lab in labels)


def test_bad_input_says_what_and_how(arm, plants, lqi):
    with pytest.raises(ParameterError, match="plant must be"):
        loop_analysis(lqi, "plant")
    with pytest.raises(ParameterError, match="delay"):
        loop_analysis(lqi, plants.nominal, delay=-1)
    a = loop_analysis(joint_pd(KP, KD, dt=DT, n_joints=1), modal_plant())
    with pytest.raises(ParameterError, match="omega"):
        a.frequency_response([1.0, 2 * math.pi / DT])
    with pytest.raises(ParameterError, match="stiffness_range"):
        stiffness_root_locus(lqi, arm, joint=0, stiffness_range=(100.0, 10.0), n_points=5, n_modes_truth=2)
    with pytest.raises(ParameterError, match="joint"):
        stiffness_root_locus(lqi, arm, joint=2, stiffness_range=(10.0, 100.0), n_points=5, n_modes_truth=2)
    with pytest.raises(ParameterError, match="2 joints"):
        loop_analysis(lqi, modal_plant())
    with pytest.raises(ParameterError, match="sensor"):
        loop_analysis(joint_pd(1.0, 0.1, dt=DT, n_joints=1),
                      control.ss(modal_plant().A, modal_plant().B, modal_plant().C, modal_plant().D,
                                 inputs=["tau1"], outputs=["a", "b"]))
