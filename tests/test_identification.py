"""Identification from natural frequencies: derivatives, exact inverse, coverage, identifiability."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.stats
from arms import two_link_arm

from flexctrl.errors import ParameterError
from flexctrl.identification.coupled import FrozenBasisArm
from flexctrl.identification.fit import identify_stiffness
from flexctrl.identification.frequencies import ClampedLinkMode, CoupledArmMode, MeasuredFrequency
from flexctrl.identification.link import (characteristic_partials, joint_stiffness_from_frequency, link_frequency,
                                        link_frequency_limits)
from flexctrl.identification.unknowns import arm_with, values_of
from flexctrl.modal.frequency_equation import eq25
from flexctrl.modal.roots import wave_numbers
from flexctrl.models.linearize import coupled_model
from flexctrl.models.lumping import lumped_tip_bodies
from flexctrl.params import Arm, Link, Payload
from flexctrl.robustness.uncertainty import Uncertainty

ALL = ("joint_stiffness1", "joint_stiffness2", "flexural_rigidity1", "flexural_rigidity2",
       "payload_mass", "payload_inertia", "payload_offset")


def _single_link(sigma=50.0, payload=Payload(mass=0.1, inertia=2e-4, offset=0.01)):
    return Arm(links=(Link(length=0.6, flexural_rigidity=8.0, linear_density=0.9, joint_stiffness=sigma,
                           hub_inertia=0.01),), payload=payload)


def _clamped_frequency(arm, link, mode):
    """Independent forward model: roots of the literal eq. 25 by bisection on a fine grid, f = a^2/(2 pi tau)."""
    lk = arm.links[link - 1]
    tip = lumped_tip_bodies(arm)[link - 1]
    K = lk.joint_stiffness * lk.length / lk.flexural_rigidity
    L, G, m = tip.mass / (lk.linear_density * lk.length), tip.inertia / (lk.linear_density * lk.length**3), \
        tip.first_moment / (lk.linear_density * lk.length**2)
    a = np.linspace(1e-3, 12.0, 24001)
    v = eq25(a, K, L, G, m)
    idx = np.flatnonzero(np.sign(v[:-1]) != np.sign(v[1:]))[mode - 1]
    root = scipy.optimize.brentq(lambda x: float(eq25(x, K, L, G, m)), a[idx], a[idx + 1], xtol=1e-15)
    return root**2 / (2 * math.pi * lk.time_scale)



@pytest.mark.parametrize("link, mode", [(1, 1), (1, 3), (2, 1), (2, 2)])
def test_link_frequency_matches_literal_eq25_and_its_ift_derivative_matches_finite_differences(link, mode):
    arm = two_link_arm()
    f, grad = link_frequency(arm, link, mode, ALL)
    assert f == pytest.approx(_clamped_frequency(arm, link, mode), rel=1e-10)
    v = values_of(arm, ALL)
    for k, name in enumerate(ALL):
        h = 1e-5 * abs(v[k])
        up, dn = v.copy(), v.copy()
        up[k] += h
        dn[k] -= h
        fd = (_clamped_frequency(arm_with(arm, ALL, up), link, mode)
              - _clamped_frequency(arm_with(arm, ALL, dn), link, mode)) / (2 * h)
        assert grad[k] == pytest.approx(fd, rel=2e-5, abs=1e-9 * f / abs(v[k])), name


def test_characteristic_partials_against_finite_differences_of_eq25_form():
    from flexctrl.modal.frequency_equation import characteristic_function as F
    x = np.array([2.3, 7.0, 1.3, 0.4, 0.5])  # alpha, K, Lambda, Gamma, mu (admissible: 0.52 >= 0.25)
    d = characteristic_partials(*x)
    for k in range(5):
        h = 1e-6
        up, dn = x.copy(), x.copy()
        up[k] += h
        dn[k] -= h
        assert d[k] == pytest.approx((F(*up) - F(*dn)) / (2 * h), rel=1e-7, abs=1e-10)


@pytest.mark.parametrize("mode, where", [(1, 0.3), (2, 0.5), (3, 0.8)])
def test_exact_inverse_reproduces_the_measured_frequency_to_1e_12(mode, where):
    arm = _single_link()
    f_pin, f_rigid = link_frequency_limits(arm, 1, mode)
    f_meas = f_pin + where * (f_rigid - f_pin)
    sigma = joint_stiffness_from_frequency(arm, 1, mode, f_meas)
    back = _single_link(sigma=sigma)
    f = link_frequency(back, 1, mode)[0]
    assert abs(f - f_meas) <= 1e-12 * f_meas
    ident = identify_stiffness(arm, [MeasuredFrequency(frequency_hz=f_meas, std_hz=0.01 * f_meas,
                                                       mode=ClampedLinkMode(link=1, mode=mode))])
    assert ident.method == "exact inverse" and ident.interval_method == ("exact inverse",)
    assert ident.value("joint_stiffness1") == pytest.approx(sigma, rel=1e-14)
    lo, hi = ident.interval[0]  # the interval maps f -+ 1.96 std exactly
    z = scipy.stats.norm.ppf(0.975)
    assert link_frequency(_single_link(sigma=lo), 1, mode)[0] == pytest.approx(f_meas * (1 - 0.01 * z), rel=1e-12)
    assert link_frequency(_single_link(sigma=hi), 1, mode)[0] == pytest.approx(f_meas * (1 + 0.01 * z), rel=1e-12)


def test_frequency_above_the_rigid_joint_limit_is_a_clear_error():
    arm = _single_link()
    g = arm.links[0].groups(arm.payload.tip_body())
    a_rigid = wave_numbers(math.inf, g.Lambda, g.Gamma, g.mu, n_modes=1)[0]
    f_rigid = a_rigid**2 / (2 * math.pi * arm.links[0].time_scale)
    meas = [MeasuredFrequency(frequency_hz=1.01 * f_rigid, std_hz=0.01, mode=ClampedLinkMode(link=1, mode=1))]
    with pytest.raises(ParameterError, match="above the rigid-joint limit") as exc:
        identify_stiffness(arm, meas)
    assert "link 1 clamped, mode 1" in str(exc.value)


def test_too_few_frequencies_for_the_unknowns():
    arm = two_link_arm()
    meas = [MeasuredFrequency(frequency_hz=1.3, std_hz=0.01, mode=ClampedLinkMode(link=1, mode=1))]
    with pytest.raises(ParameterError, match="too few frequencies"):
        identify_stiffness(arm, meas, unknowns=("joint_stiffness",))
    with pytest.raises(ParameterError, match="finite and > 0"):
        MeasuredFrequency(frequency_hz=math.nan, std_hz=0.01, mode=ClampedLinkMode(link=1, mode=1))


def _draws(truth, modes, rel_std, n_draws, seed):
    rng = np.random.default_rng(seed)
    f0 = np.array([link_frequency(truth, link, mode)[0] for link, mode in modes])
    for _ in range(n_draws):
        yield [MeasuredFrequency(frequency_hz=f * (1 + rel_std * e), std_hz=rel_std * f,
                                 mode=ClampedLinkMode(link=link, mode=mode))
               for f, e, (link, mode) in zip(f0, rng.standard_normal(len(f0)), modes)]


@pytest.mark.slow
def test_95_percent_intervals_cover_the_truth_in_95_percent_of_200_noise_draws_and_are_unbiased():
    arm = two_link_arm()  # design values 200, 100 N m/rad: the fit starts there
    names = ("joint_stiffness1", "joint_stiffness2")
    truth_values = np.array([150.0, 130.0])
    truth = arm_with(arm, names, truth_values)
    modes = [(1, 1), (1, 2), (2, 1), (2, 2)]
    n = 200
    est, se, hits, pvals = [], [], np.zeros(2, int), []
    for meas in _draws(truth, modes, 0.01, n, seed=15):
        ident = identify_stiffness(arm, meas)
        est.append(ident.estimate)
        se.append(ident.standard_error)
        hits += (ident.interval[:, 0] <= truth_values) & (truth_values <= ident.interval[:, 1])
        pvals.append(ident.p_value)
    est, se = np.array(est), np.array(se)
    for k in range(2):  # two-sided binomial test of the 95 % coverage
        assert scipy.stats.binomtest(int(hits[k]), n, 0.95).pvalue > 0.01, (names[k], hits[k])
        # unbiased within the standard error of the mean of 200 estimates (3 sigma)
        assert abs(est[:, k].mean() - truth_values[k]) < 3 * est[:, k].std(ddof=1) / math.sqrt(n)
        # the stated standard error is the spread of the estimates (within 15 %)
        assert np.median(se[:, k]) == pytest.approx(est[:, k].std(ddof=1), rel=0.15)
    # the chi-square p-values of a correct model are uniform: about 5 % below 0.05
    assert scipy.stats.binomtest(int(np.sum(np.array(pvals) < 0.05)), n, 0.05).pvalue > 0.01


def test_inconsistent_data_fail_the_chi_square_check():
    arm = two_link_arm()
    truth = arm_with(arm, ("joint_stiffness1",), [150.0])
    meas = [MeasuredFrequency(frequency_hz=link_frequency(truth, 1, m)[0] * (1.05 if m == 3 else 1.0),
                              std_hz=0.002 * link_frequency(truth, 1, m)[0], mode=ClampedLinkMode(link=1, mode=m))
            for m in (1, 2, 3)]
    ident = identify_stiffness(arm, meas, joints=1)
    assert ident.dof == 2 and ident.p_value < 1e-6
    assert "INCONSISTENT" in ident.summary()


def test_identifiability_flags_payload_mass_and_inertia_one_mode_cannot_separate():
    arm = _single_link(payload=Payload(mass=0.3, inertia=3e-2, offset=0.0))
    f1 = link_frequency(arm, 1, 1)[0]
    # the first mode measured twice (two tap tests): one number about two unknowns
    meas = [MeasuredFrequency(frequency_hz=f1 * (1 + d), std_hz=0.002 * f1, mode=ClampedLinkMode(link=1, mode=1))
            for d in (0.001, -0.001)]
    ident = identify_stiffness(arm, meas, unknowns=("payload_mass", "payload_inertia"))
    assert not ident.identifiable.any()
    assert any("cannot separate payload_mass and payload_inertia" in w for w in ident.identifiability)
    assert np.all(np.isnan(ident.interval)) and ident.interval_method == ("not determined",) * 2
    with pytest.raises(ParameterError, match="not finite"):
        ident.to_uncertainty()
    # two modes do separate them (their sensitivities to tip mass and inertia differ)
    f = [link_frequency(arm, 1, m)[0] for m in (1, 2, 3)]
    meas = [MeasuredFrequency(frequency_hz=v, std_hz=0.002 * v, mode=ClampedLinkMode(link=1, mode=m + 1))
            for m, v in enumerate(f)]
    ident = identify_stiffness(arm, meas, unknowns=("payload_mass", "payload_inertia"))
    assert ident.identifiable.all()
    assert ident.estimate == pytest.approx([0.3, 3e-2], rel=1e-8)


def test_to_uncertainty_gives_the_intervals_under_the_robustness_names():
    arm = two_link_arm()
    truth = arm_with(arm, ("joint_stiffness1", "joint_stiffness2"), [180.0, 90.0])
    meas = [MeasuredFrequency(frequency_hz=link_frequency(truth, l, m)[0], std_hz=0.01 * link_frequency(truth, l, m)[0],
                              mode=ClampedLinkMode(link=l, mode=m)) for l in (1, 2) for m in (1, 2)]
    ident = identify_stiffness(arm, meas)
    u = ident.to_uncertainty()
    assert isinstance(u, Uncertainty) and u.names == ("joint_stiffness1", "joint_stiffness2")
    np.testing.assert_allclose(u.lower, ident.interval[:, 0])
    np.testing.assert_allclose(u.upper, ident.interval[:, 1])
    u.check(ident.arm)  # the estimate lies inside
    assert ident.arm.links[0].joint_stiffness == pytest.approx(180.0, rel=1e-9)


def _coupled_hz(arm, mode, n_modes):
    cm = coupled_model(arm, mode.configuration, n_modes=n_modes)
    n = arm.n_links
    if mode.rotors == "free":
        lam = scipy.linalg.eigh(cm.K, cm.M, eigvals_only=True)[n:]
    else:
        lam = scipy.linalg.eigh(cm.K[n:, n:], cm.M[n:, n:], eigvals_only=True)
    return np.sqrt(lam) / (2 * math.pi)


@pytest.mark.parametrize("rotors", ["free", "locked"])
def test_coupled_eigenvalue_derivatives(rotors):
    arm = two_link_arm()
    names = ("joint_stiffness1", "joint_stiffness2", "flexural_rigidity2", "payload_mass", "payload_offset")
    mode = CoupledArmMode(mode=1, configuration=(0.3, -0.5), rotors=rotors)
    model = FrozenBasisArm(arm, names, n_modes=4)
    v = values_of(arm, names)
    f, G = model.frequencies(v, mode)
    np.testing.assert_allclose(f, _coupled_hz(arm, mode, 4), rtol=1e-12)  # = coupled_model at the reference
    for k in range(len(names)):  # the fixed-basis model's own finite differences
        h = 1e-4 * abs(v[k])
        up, dn = v.copy(), v.copy()
        up[k] += h
        dn[k] -= h
        fd = (model.frequencies(up, mode, gradient=False)[0] - model.frequencies(dn, mode, gradient=False)[0]) / (2 * h)
        np.testing.assert_allclose(G[:, k], fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))
    # against coupled_model rebuilt (new modes) at each point: the basis' own sensitivity is a
    # Ritz truncation effect, small with 8 modes per link on the first three frequencies
    model8 = FrozenBasisArm(arm, names, n_modes=8)
    _, G8 = model8.frequencies(v, mode)
    for k in (0, 1, 3):
        h = 1e-4 * abs(v[k])
        up, dn = v.copy(), v.copy()
        up[k] += h
        dn[k] -= h
        fd = (_coupled_hz(arm_with(arm, names, up), mode, 8)[:3] - _coupled_hz(arm_with(arm, names, dn), mode, 8)[:3]) / (2 * h)
        np.testing.assert_allclose(G8[:3, k], fd, rtol=3e-3, atol=1e-3 * np.max(np.abs(fd)))


def test_coupled_identification_recovers_both_stiffnesses():
    arm = two_link_arm()
    names = ("joint_stiffness1", "joint_stiffness2")
    truth = arm_with(arm, names, [150.0, 130.0])
    mode = CoupledArmMode(mode=1, configuration=(0.0, 0.0))
    f = _coupled_hz(truth, mode, 5)[:4]
    meas = [MeasuredFrequency(frequency_hz=v, std_hz=0.005 * v, mode=CoupledArmMode(mode=k + 1, configuration=(0, 0)))
            for k, v in enumerate(f)]
    ident = identify_stiffness(arm, meas, n_modes=5)
    assert ident.estimate == pytest.approx([150.0, 130.0], rel=1e-7)  # noise-free: the truth, same model
    assert ident.chi_square < 1e-10
    assert np.all(ident.interval[:, 0] < [150.0, 130.0]) and np.all([150.0, 130.0] < ident.interval[:, 1])


def test_stable_over_agrees_with_the_spectral_radius_at_the_interval_ends():
    from flexctrl.controllers.lqr import lqg, lqr_design
    from flexctrl.identification.stability import stable_over
    from flexctrl.robustness.interval import spectral_radius
    from flexctrl.robustness.truth import TruthPlants

    arm = two_link_arm(damping_ratio=0.01)
    design = coupled_model(arm, [0.0, 0.0], n_modes=2)
    lqi = lqg(lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3},
                         1.0, dt=0.002, integral=True, integral_weight=100.0),
              sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])
    plants = TruthPlants(arm, [0.0, 0.0], n_modes=3)
    for sigma_true in (170.0, 112.0):  # the LQI loses stability near 119 N m/rad on joint 1
        truth = arm_with(arm, ("joint_stiffness1",), [sigma_true])
        meas = [MeasuredFrequency(frequency_hz=link_frequency(truth, 1, m)[0], std_hz=0.003 * link_frequency(truth, 1, m)[0],
                                  mode=ClampedLinkMode(link=1, mode=m)) for m in (1, 2)]
        ident = identify_stiffness(arm, meas, joints=1)
        (verdict,) = stable_over(ident, lqi, arm, n_modes_truth=3, rtol=1e-4)
        lo, hi = ident.interval[0]
        rho = [spectral_radius(lqi, plants, {0: s}) for s in (lo, hi)]
        assert verdict.stable == (max(rho) < 1.0), (sigma_true, ident.interval, rho, verdict.statement)
        assert ("NOT stable" in verdict.statement) == (not verdict.stable)
    assert not verdict.stable  # the soft case straddles the boundary
