"""Modal core (issue 2): wave numbers, their certificate, eq. 24/25, and eq. 30 mode shapes.

References are independent of flexctrl: the mpmath table and mode shapes of
tests/reference/mp_reference.py (its own derivation of the 3x3 system, 40 digits), the Hermite
finite-element model of tests/reference/fem.py, published values, and closed forms written here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import flexctrl
from flexctrl.errors import InadmissibleTipBodyError, NotCertifiedWarning, ParameterError

REF = Path(__file__).parent / "reference"


from reference import fem  # noqa: E402
from reference import mp_reference as mpref  # noqa: E402
TABLE = json.loads((REF / "wave_numbers_mp.json").read_text())["cases"]


def _K(v):
    return math.inf if v == "inf" else float(v)


# --------------------------------------------------------------------------------------------
# Wave numbers against the 40-digit reference
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("case", [c for c in TABLE if c["admissible"]], ids=lambda c: f"case{c['id']}")
def test_wave_numbers_match_mpmath_table(case):
    ref = np.array([float(x) for x in case["wave_numbers"]])
    alpha = flexctrl.wave_numbers(_K(case["K"]), case["Lambda"], case["Gamma"], case["mu"], n_modes=ref.size)
    scale = np.where(ref == 0.0, 1.0, ref)
    assert np.max(np.abs(alpha - ref) / scale) <= 1e-13
    if _K(case["K"]) == 0.0:
        assert alpha[0] == 0.0


def test_table_covers_the_issue_range():
    Ks = {_K(c["K"]) for c in TABLE if c["admissible"]}
    assert {0.0, 1e-3, 1e8, math.inf} <= Ks
    assert max(c["Lambda"] for c in TABLE) == 100 and max(c["Gamma"] for c in TABLE) == 100
    assert all(c["n_modes"] == 50 for c in TABLE if c["admissible"])


@pytest.mark.parametrize("K,L,G,m", [(0.37, 2.0, 0.5, 0.3), (25.0, 0.0, 7.0, 0.0), (math.inf, 50.0, 0.01, 0.5)])
def test_wave_numbers_match_live_mpmath(K, L, G, m):
    """A few parameter sets outside the stored table, computed here at 30 digits."""
    ref = np.array([float(r) for r in mpref.mp_wave_numbers(K, L, G, m, 8, dps=30)])
    alpha = flexctrl.wave_numbers(K, L, G, m, n_modes=8)
    assert np.max(np.abs(alpha - ref) / ref) <= 1e-13


def test_inadmissible_seed_set_with_opt_in():
    case = next(c for c in TABLE if not c["admissible"])
    ref = np.array([float(x) for x in case["wave_numbers"]])
    with pytest.warns(NotCertifiedWarning), pytest.warns(flexctrl.InadmissibleTipBodyWarning):
        alpha = flexctrl.wave_numbers(_K(case["K"]), case["Lambda"], case["Gamma"], case["mu"],
                                      n_modes=ref.size, allow_inadmissible=True)
    np.testing.assert_allclose(alpha, ref, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# Published values, symmetry, degenerate cases (eqs. 32, 33)
# --------------------------------------------------------------------------------------------

def test_known_values():
    np.testing.assert_allclose(flexctrl.wave_numbers(np.inf, n_modes=2), [1.87510406871196, 4.69409113297417],
                               rtol=1e-14)
    a = flexctrl.wave_numbers(0.0, n_modes=2)
    assert a[0] == 0.0
    np.testing.assert_allclose(a[1], 3.92660231204792, rtol=1e-14)


@pytest.mark.parametrize("K,L", [(2.0, 3.0), (0.05, 40.0), (300.0, 0.2)])
def test_stiffness_mass_duality(K, L):
    """(K, Lambda) and (1/Lambda, 1/K) share wave numbers when Gamma = mu = 0."""
    a = flexctrl.wave_numbers(K, L, n_modes=20)
    b = flexctrl.wave_numbers(1.0 / L, 1.0 / K, n_modes=20)
    np.testing.assert_allclose(a, b, rtol=1e-13)


def _eq32(a, L, G, m):
    """Eq. 32 as printed, in mpmath (clamped base, K -> inf)."""
    c, s, ch, sh = mp.cos(a), mp.sin(a), mp.cosh(a), mp.sinh(a)
    return (1 + c * ch - L * a * (s * ch - c * sh) - G * a**3 * (s * ch + c * sh)
            + L * G * a**4 * (1 - c * ch) - m**2 * a**4 * (1 - c * ch) - 2 * m * a**2 * s * sh)


def _eq33(a, K):
    """Eq. 33 as printed, in mpmath (no tip body)."""
    c, s, ch, sh = mp.cos(a), mp.sin(a), mp.cosh(a), mp.sinh(a)
    return -a * (s * ch - c * sh) + K * (1 + c * ch)


@pytest.mark.parametrize("L,G,m", [(0.0, 0.0, 0.0), (3.76, 0.96, 1.149), (10.0, 2.0, 4.0)])
def test_eq32_holds_at_clamped_roots(L, G, m):
    mp.mp.dps = 40
    for a in flexctrl.wave_numbers(np.inf, L, G, m, n_modes=12):
        a = mp.mpf(a)
        # relative to the size of its largest term: a root to double precision leaves ~1e-16
        size = (1 + L * a + G * a**3 + (L * G + m * m) * a**4 + 2 * m * a**2) * mp.cosh(a)
        assert abs(_eq32(a, L, G, m)) / size < 1e-14


@pytest.mark.parametrize("K", [1e-3, 1.0, 40.0, 1e6])
def test_eq33_holds_at_bare_tip_roots(K):
    mp.mp.dps = 40
    for a in flexctrl.wave_numbers(K, n_modes=12):
        a = mp.mpf(a)
        size = (a + K) * mp.cosh(a)
        assert abs(_eq33(a, K)) / size < 1e-14


def test_det_F_is_minus_twice_eq25():
    rng = np.random.default_rng(1)
    a = rng.uniform(0.1, 12, 50)
    K, L, G, m = rng.uniform(0, 20, (4, 50))
    np.testing.assert_allclose(flexctrl.frequency_determinant(a, K, L, G, m), -2 * flexctrl.eq25(a, K, L, G, m),
                               rtol=1e-9)
    F = flexctrl.frequency_matrix(a, np.inf, L, G, m)
    np.testing.assert_array_equal(F[:, 0], np.tile([0.0, -1.0, -1.0], (50, 1)))


def test_characteristic_function_is_scaled_eq25():
    rng = np.random.default_rng(2)
    a = rng.uniform(0.05, 20, 200)
    K, L, G, m = rng.uniform(0, 20, (4, 200))
    scaled = flexctrl.characteristic_function(a, K, L, G, m) * np.cosh(a) * (1 + K)
    np.testing.assert_allclose(scaled, flexctrl.eq25(a, K, L, G, m), rtol=1e-9, atol=1e-12)


def test_frequency_matrix_is_singular_at_roots():
    a = flexctrl.wave_numbers(3.0, 1.0, 0.2, 0.1, n_modes=5)
    F = flexctrl.frequency_matrix(a, 3.0, 1.0, 0.2, 0.1)
    s = np.linalg.svd(F, compute_uv=False)
    assert np.all(s[:, -1] / s[:, 0] < 1e-12)


# --------------------------------------------------------------------------------------------
# Completeness: the Wittrick-Williams count, and an independent finite-element model
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("case", [c for c in TABLE if c["admissible"]][::4], ids=lambda c: f"case{c['id']}")
def test_count_matches_reference_roots(case):
    """N(alpha) = number of reference roots below alpha, at points away from every root."""
    ref = np.array([float(x) for x in case["wave_numbers"]])
    rng = np.random.default_rng(case["id"])
    x = rng.uniform(1e-3, ref[-1], 400)
    x = x[np.min(np.abs(x[:, None] - ref[None, :]), axis=1) > 1e-9 * ref[-1]]
    expected = np.sum(ref[None, :] < x[:, None], axis=1)
    got = flexctrl.count_wave_numbers_below(x, _K(case["K"]), case["Lambda"], case["Gamma"], case["mu"])
    np.testing.assert_array_equal(got, expected)


def test_count_at_exact_multiples_of_quarter_pi():
    """Regression: at alpha = 7.25 pi (K = 0) a leading minor is exactly zero in floating point."""
    x = np.pi / 4 * np.arange(1, 120)
    for K, L in [(0.0, 1.0), (0.0, 0.0), (np.inf, 0.0), (1.0, 0.0)]:
        ref = np.array([float(r) for r in mpref.mp_wave_numbers(K, L, 0.0, 0.0, 32, dps=25)])
        far = np.min(np.abs(x[:, None] - ref[None, :]), axis=1) > 1e-9
        expected = np.sum(ref[None, :] < x[far, None], axis=1)
        np.testing.assert_array_equal(flexctrl.count_wave_numbers_below(x[far], K, L, 0.0, 0.0), expected)


admissible_sets = st.tuples(
    st.one_of(st.just(0.0), st.just(math.inf), st.floats(1e-3, 1e6)),
    st.floats(0.0, 100.0),
    st.floats(0.0, 100.0),
    st.floats(0.0, 1.0),
).map(lambda t: (t[0], t[1], t[2], t[3] * math.sqrt(t[1] * t[2])))


@given(admissible_sets)
def test_no_root_missed_or_duplicated_against_fem(groups):
    """Property: the first 6 wave numbers agree with an independent FE model of the same link."""
    K, L, G, m = groups
    alpha = flexctrl.wave_numbers(K, L, G, m, n_modes=6)
    assert np.all(np.diff(alpha) > 0)
    omega = fem.fem_link_frequencies(length=1.0, flexural_rigidity=1.0, linear_density=1.0, joint_stiffness=K,
                                     hub_inertia=1.0, tip_mass=L, tip_inertia=G, tip_first_moment=m,
                                     n_elements=60, clamp_shaft=True)
    ref = np.sqrt(omega[:6])
    np.testing.assert_allclose(alpha, ref, rtol=2e-5, atol=1e-7)
    counts = flexctrl.count_wave_numbers_below(alpha[alpha > 0] * (1 + 1e-9), K, L, G, m)
    np.testing.assert_array_equal(counts, np.arange(1, 7)[alpha > 0])


def test_broadcast_shape_and_order():
    K = np.logspace(-1, 3, 7)[:, None]
    L = np.array([0.0, 1.0, 5.0])[None, :]
    a = flexctrl.wave_numbers(K, L, 0.3, 0.0, n_modes=4)
    assert a.shape == (7, 3, 4)
    for i in range(7):
        for j in range(3):
            np.testing.assert_allclose(a[i, j], flexctrl.wave_numbers(K[i, 0], L[0, j], 0.3, 0.0, n_modes=4),
                                       rtol=1e-15)
    assert np.all(np.diff(a[..., 0], axis=0) > 0)  # stiffer joint, higher frequency
    assert np.all(np.diff(a[..., 0], axis=1) < 0)  # heavier tip, lower frequency


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,name", [
    (dict(K=-1.0), "K"), (dict(K=np.nan), "K"), (dict(K=1.0, Lambda=-0.1), "Lambda"),
    (dict(K=1.0, Gamma=np.inf), "Gamma"), (dict(K=1.0, mu=-1.0), "mu"),
])
def test_bad_groups_rejected(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        flexctrl.wave_numbers(**kwargs, n_modes=3)


@pytest.mark.parametrize("n", [0, -2, 2.5, True])
def test_bad_n_modes_rejected(n):
    with pytest.raises(ValueError, match="n_modes"):
        flexctrl.wave_numbers(1.0, n_modes=n)


def test_inadmissible_tip_body_rejected_with_fix():
    with pytest.raises(InadmissibleTipBodyError, match=r"Lambda\*Gamma >= mu\*\*2.*allow_inadmissible=True"):
        flexctrl.wave_numbers(1.0, 3.76, 0.96, 3.0, n_modes=2)
    with pytest.raises(ValueError):
        flexctrl.mode_shapes(1.0, 3.76, 0.96, 3.0, n_modes=2)


# --------------------------------------------------------------------------------------------
# Mode shapes
# --------------------------------------------------------------------------------------------

SHAPE_SETS = [
    (math.inf, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (1e-3, 0.0, 0.0, 0.0), (1.0, 3.76, 0.96, 1.149),
    (1e8, 100.0, 100.0, 0.0), (0.0, 100.0, 0.5, 5.0), (10.0, 2.0, 100.0, 10.0), (0.2, 0.7, 0.0028, 0.02),
]


def _independent_inner_products(ms, n_nodes=3000):
    """Eq. 30 inner products by composite Gauss-Legendre on 60 panels (not the class's rule)."""
    x, w = np.polynomial.legendre.leggauss(n_nodes // 60)
    edges = np.linspace(0, 1, 61)
    X = np.concatenate([(edges[i] + edges[i + 1]) / 2 + (edges[i + 1] - edges[i]) / 2 * x for i in range(60)])
    W = np.concatenate([(edges[i + 1] - edges[i]) / 2 * w for i in range(60)])
    phi = ms.evaluate(X)
    end0 = ms.evaluate([1.0])[:, 0]
    end1 = ms.evaluate([1.0], derivative=1)[:, 0]
    dd = ms.evaluate(X, derivative=2)
    base1 = ms.evaluate([0.0], derivative=1)[:, 0]
    mass = (phi * W) @ phi.T + ms.Lambda * np.outer(end0, end0) + ms.Gamma * np.outer(end1, end1) \
        + ms.mu * (np.outer(end0, end1) + np.outer(end1, end0))
    spring = 0.0 if math.isinf(ms.K) else ms.K * np.outer(base1, base1)
    return mass, (dd * W) @ dd.T + spring


@pytest.mark.parametrize("groups", SHAPE_SETS)
def test_mode_shapes_orthonormal_to_mode_50(groups):
    ms = flexctrl.mode_shapes(*groups, n_modes=50)
    mass, stiff = _independent_inner_products(ms)
    assert np.max(np.abs(mass - np.eye(50))) <= 1e-10
    a4 = ms.alpha**4
    scale = np.sqrt(np.outer(np.maximum(a4, 1.0), np.maximum(a4, 1.0)))
    assert np.max(np.abs(stiff - np.diag(a4)) / scale) <= 1e-10
    np.testing.assert_allclose(ms.mass_matrix, mass, atol=1e-11)
    np.testing.assert_allclose(ms.stiffness_matrix / scale, stiff / scale, atol=1e-11)


@pytest.mark.parametrize("groups", SHAPE_SETS)
def test_mode_shapes_satisfy_boundary_conditions(groups):
    """Eqs. 13-16 to 1e-9, each residual relative to the natural size of its terms.

    A term c * Phi^(d)(X) has natural size |c| alpha^d max|Phi| (the size of Phi^(d) on the link):
    that is the backward-error scale of the condition. (With Gamma = 100 at mode 50, Phi'(1) is
    ~1e-12 of its natural size, so no double-precision evaluation gives it a relative accuracy.)
    """
    K, L, G, m = groups
    ms = flexctrl.mode_shapes(*groups, n_modes=50)
    a = np.maximum(ms.alpha, 1.0)
    a4 = ms.alpha**4
    size = np.max(np.abs(ms.evaluate(np.linspace(0, 1, 2001))), axis=1)
    d0, d1, d2, d3 = (ms.evaluate([0.0, 1.0], derivative=d) for d in range(4))

    def rel(residual, *scales):
        return np.max(np.abs(residual) / (size * sum(scales)))

    assert rel(d0[:, 0], 1.0) <= 1e-9                                                # eq. 13
    if math.isinf(K):
        assert rel(d1[:, 0], a) <= 1e-9                                              # clamped
    else:
        assert rel(d2[:, 0] - K * d1[:, 0], a**2, K * a) <= 1e-9                     # eq. 14
    r15 = d2[:, 1] - a4 * (G * d1[:, 1] + m * d0[:, 1])
    assert rel(r15, a**2, a4 * G * a, a4 * m) <= 1e-9                                 # eq. 15
    r16 = d3[:, 1] + a4 * (L * d0[:, 1] + m * d1[:, 1])
    assert rel(r16, a**3, a4 * L, a4 * m * a) <= 1e-9                                 # eq. 16


@pytest.mark.parametrize("groups,modes", [((1.0, 3.76, 0.96, 1.149), [0, 1, 7, 29]),
                                          ((0.0, 2.0, 1.0, 0.5), [0, 1, 2, 19]),
                                          ((math.inf, 0.0, 0.0, 0.0), [0, 11, 39])])
def test_mode_shapes_match_mpmath_reference(groups, modes):
    """Values, derivatives and the sign convention Phi'(0) + Phi''(0) > 0 against 30 digits."""
    ms = flexctrl.mode_shapes(*groups, n_modes=max(modes) + 1)
    X = [0.0, 0.13, 0.5, 0.91, 1.0]
    for j in modes:
        ref = mpref.mp_mode_shape(mp.mpf(repr(float(ms.alpha[j]))), *groups, dps=30)
        for d, f in enumerate(ref):
            got = ms.evaluate(X, derivative=d)[j]
            want = np.array([float(f(x)) for x in X])
            scale = max(ms.alpha[j], 1.0) ** d
            np.testing.assert_allclose(got / scale, want / scale, atol=1e-11)


def test_naive_cos_cosh_evaluation_fails_where_bounded_basis_does_not():
    """Eq. 23 with C from the null vector of F loses orthonormality by mode ~12: why the basis exists."""
    K, L, G, m = 1.0, 0.5, 0.1, 0.1
    ms = flexctrl.mode_shapes(K, L, G, m, n_modes=25)
    X, w = np.polynomial.legendre.leggauss(400)
    X, w = (X + 1) / 2, w / 2

    def naive(a):
        F = flexctrl.frequency_matrix(a, K, L, G, m)
        c = np.linalg.svd(F)[2][-1]
        phi = lambda x: c[0] * (np.cos(a * x) - np.cosh(a * x)) + c[1] * np.sin(a * x) + c[2] * np.sinh(a * x)  # noqa: E731
        dphi1 = a * (c[0] * (-np.sin(a) - np.sinh(a)) + c[1] * np.cos(a) + c[2] * np.cosh(a))
        n2 = (phi(X) ** 2) @ w + L * phi(1.0) ** 2 + G * dphi1**2 + 2 * m * phi(1.0) * dphi1
        return phi(X) / np.sqrt(n2)

    def err(j, k, p, q):
        return abs(p @ (w * q) - (j == k))  # tip terms omitted equally in both: compare like with like

    good = ms.evaluate(X)
    bad = [naive(a) for a in ms.alpha]
    # compare the bulk integral between modes 19 and 20 (their true value is -tip terms)
    truth = good[19] @ (w * good[20])
    assert abs(bad[19] @ (w * bad[20]) - truth) > 1e-6
    assert abs(good[2] @ (w * good[3]) - bad[2] @ (w * bad[3])) < 1e-10


def test_modal_integrals_and_spring_moment_identity():
    """omega_j^2 h_j = sigma phi_j'(0) (DESIGN 2.2) in dimensionless form, and the listed integrals."""
    for K, L, G, m in [(5.0, 1.0, 0.3, 0.2), (math.inf, 2.0, 0.1, 0.1), (0.0, 1.0, 1.0, 0.5)]:
        ms = flexctrl.mode_shapes(K, L, G, m, n_modes=12)
        h = ms.int_x_phi + L * ms.phi_tip + G * ms.dphi_tip + m * (ms.dphi_tip + ms.phi_tip)
        spring = ms.ddphi_base if math.isinf(K) or K == 0 else K * ms.dphi_base
        np.testing.assert_allclose(ms.alpha**4 * h, spring, rtol=1e-10, atol=1e-10 * ms.alpha.max() ** 2)
        X = np.linspace(0, 1, 20001)
        phi = ms.evaluate(X)
        np.testing.assert_allclose(ms.int_phi, np.trapezoid(phi, X, axis=1), atol=1e-7)
        np.testing.assert_allclose(ms.int_x_phi, np.trapezoid(phi * X, X, axis=1), atol=1e-7)
        np.testing.assert_allclose(ms.int_phi_phi, np.trapezoid(phi[:, None] * phi[None], X, axis=2), atol=1e-7)
        np.testing.assert_allclose(ms.phi_tip, phi[:, -1], rtol=1e-14, atol=1e-14)


def test_sign_convention():
    for K in (0.0, 0.5, 1e3, math.inf):
        ms = flexctrl.mode_shapes(K, 1.0, 0.2, 0.1, n_modes=20)
        assert np.all(ms.dphi_base + ms.ddphi_base > 0)


def test_mode_shapes_input_checks():
    with pytest.raises(ParameterError, match="scalar"):
        flexctrl.mode_shapes([1.0, 2.0], n_modes=2)
    ms = flexctrl.mode_shapes(1.0, n_modes=2)
    with pytest.raises(ParameterError, match="derivative"):
        ms.evaluate([0.5], derivative=4)
    with pytest.raises(ParameterError, match=r"\[0, 1\]"):
        ms.evaluate([1.5])


# --------------------------------------------------------------------------------------------
# SI parameters
# --------------------------------------------------------------------------------------------

def test_link_groups_and_time_scale():
    link = flexctrl.Link(length=0.8, flexural_rigidity=12.0, linear_density=0.6, joint_stiffness=90.0,
                         hub_inertia=0.01)
    tip = flexctrl.TipBody(mass=0.3, inertia=0.02, first_moment=0.05)
    g = flexctrl.dimensionless_groups(link, tip)
    assert g.K == pytest.approx(90.0 * 0.8 / 12.0)
    assert g.Lambda == pytest.approx(0.3 / (0.6 * 0.8))
    assert g.Gamma == pytest.approx(0.02 / (0.6 * 0.8**3))
    assert g.mu == pytest.approx(0.05 / (0.6 * 0.8**2))
    assert link.time_scale == pytest.approx(0.8**2 * math.sqrt(0.6 / 12.0))
    alpha = flexctrl.wave_numbers(*g.as_tuple(), n_modes=3)
    w = flexctrl.wave_number_to_rad_per_s(alpha, link)
    np.testing.assert_allclose(flexctrl.wave_number_to_hz(alpha, link), w / (2 * np.pi))
    np.testing.assert_allclose(flexctrl.rad_per_s_to_wave_number(w, link), alpha)
    # the SI frequency agrees with the FE model of the dimensional link
    ref = fem.fem_link_frequencies(length=0.8, flexural_rigidity=12.0, linear_density=0.6, joint_stiffness=90.0,
                                   hub_inertia=1.0, tip_mass=0.3, tip_inertia=0.02, tip_first_moment=0.05,
                                   n_elements=100, clamp_shaft=True)[:3]
    np.testing.assert_allclose(w, ref, rtol=1e-6)


@pytest.mark.parametrize("field,value", [("length", 0.0), ("flexural_rigidity", -1.0), ("linear_density", np.nan),
                                         ("joint_stiffness", -5.0), ("hub_inertia", 0.0), ("damping_ratio", 1.0)])
def test_link_validation_names_the_field(field, value):
    kw = dict(length=1.0, flexural_rigidity=1.0, linear_density=1.0, joint_stiffness=1.0, hub_inertia=1.0)
    kw[field] = value
    with pytest.raises(ValueError, match=field):
        flexctrl.Link(**kw)


def test_tip_body_admissibility():
    with pytest.raises(InadmissibleTipBodyError, match="first_moment"):
        flexctrl.TipBody(mass=1.0, inertia=0.1, first_moment=1.0)
    assert flexctrl.Payload(mass=2.0, inertia=0.1, offset=0.5).tip_body().inertia == pytest.approx(0.6)
    with pytest.raises(ValueError, match="links"):
        flexctrl.Arm(links=[])
