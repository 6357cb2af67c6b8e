"""The API refuses what it cannot honour (issue 12) and accepts signed first moments (issue 13).

References are independent of flexctrl: a 40-digit mpmath determinant of eq. 24 written here from
the boundary conditions (signed mu), the finite-element model of tests/reference/fem.py, the
40-digit mpmath reference of tests/reference/mp_reference.py, and closed forms.
"""

from __future__ import annotations

import math
import warnings

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexctrl.controllers.shaping import input_shaper
from flexctrl.errors import InadmissibleTipBodyError, ParameterError
from flexctrl.models.lumping import lumped_tip_bodies
from flexctrl.modal import _kernels
from flexctrl.modal.roots import (
    INBOARD_RATIO_MAX,
    K_RANGE,
    MAX_N_MODES,
    TIP_GROUP_MAX,
    count_wave_numbers_below,
    wave_numbers,
)
from flexctrl.modal.shapes import MAX_SHAPE_MODES, modal_integrals, mode_shapes
from flexctrl.params import Arm, DimensionlessGroups, Link, Payload, TipBody



from reference import fem  # noqa: E402
from reference import mp_reference as mpref  # noqa: E402

LINK = dict(length=1.0, flexural_rigidity=1.0, linear_density=1.0, joint_stiffness=1.0, hub_inertia=1.0)


def _certified(alpha, K, L, G, m):
    """Strictly increasing, and the count brackets every root: N(a(1-d)) = j-1, N(a(1+d)) = j."""
    alpha = np.asarray(alpha)
    assert np.all(np.diff(alpha) > 0), alpha
    flex = alpha > 0
    j = np.arange(1, alpha.size + 1)[flex]
    np.testing.assert_array_equal(count_wave_numbers_below(alpha[flex] * (1 + 1e-9), K, L, G, m), j)
    np.testing.assert_array_equal(count_wave_numbers_below(alpha[flex] * (1 - 1e-9), K, L, G, m), j - 1)


# --------------------------------------------------------------------------------------------
# n_modes: a documented upper bound, refused up front
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [10**9, 10**30, MAX_N_MODES + 1])
def test_n_modes_past_the_limit_is_refused_before_allocating(n):
    with pytest.raises(ParameterError, match=r"n_modes=\d+ exceeds the supported maximum 1,000,000"):
        wave_numbers(10.0, n_modes=n)


def test_total_roots_per_call_is_bounded():
    with pytest.raises(ParameterError, match="roots, more than"):
        wave_numbers(np.linspace(1.0, 2.0, 100), n_modes=MAX_N_MODES)


@pytest.mark.parametrize("n", [2.0, True, np.bool_(True), "3", None, 0, -1])
def test_n_modes_must_be_a_positive_int(n):
    with pytest.raises(ParameterError, match="n_modes"):
        wave_numbers(10.0, n_modes=n)


def test_n_modes_numpy_int_accepted():
    np.testing.assert_array_equal(wave_numbers(10.0, n_modes=np.int64(3)), wave_numbers(10.0, n_modes=3))


def test_mode_shapes_n_modes_limit():
    with pytest.raises(ParameterError, match="n_modes=1001 exceeds the supported maximum 1,000"):
        mode_shapes(10.0, n_modes=MAX_SHAPE_MODES + 1)
    with pytest.raises(ParameterError, match="n_modes"):
        modal_integrals(10.0, 1.0, 0.1, 0.0, n_modes=10**9)


# --------------------------------------------------------------------------------------------
# Extreme groups: refused with the supported range, or certified
# --------------------------------------------------------------------------------------------

def test_issue_duplicate_root_case_is_refused_with_the_range():
    # it used to return [1.5e-75, 1.5e-75] (Lambda * Gamma overflowed to inf inside the kernel)
    with pytest.raises(ParameterError, match=r"Lambda=1e\+300 exceeds the supported maximum 1e\+12"):
        wave_numbers(10, 1e300, 1e300, 0, n_modes=2)
    with pytest.raises(ParameterError, match=r"K=1e-300 is outside the supported range.*\[1e-16, 1e\+16\]"):
        wave_numbers(1e-300, n_modes=2)
    with pytest.raises(ParameterError, match=r"\|mu\|"):
        wave_numbers(1.0, 1.0, 1.0, -1e13, n_modes=2, allow_inadmissible=True)


def test_far_inboard_body_is_refused_naming_mu():
    # a point mass 1e4 link masses sitting on the joint axis: eq. 25 cancels by 1.2e5
    with pytest.raises(ParameterError, match=r"mu=-10000 .*outside the supported range.*at most 1000"):
        wave_numbers(1e-4, 1e4, 1e4, -1e4, n_modes=3)


def test_smallest_supported_K_first_root_closed_form():
    # bare tip: -a P + K (1 + cos cosh) = 0 gives alpha_1^4 = 3 K (1 + O(alpha^4)) for small K
    K = K_RANGE[0]
    alpha = wave_numbers(K, n_modes=3)
    assert alpha[0] == pytest.approx((3 * K) ** 0.25, rel=1e-14)
    _certified(alpha, K, 0.0, 0.0, 0.0)


_exp = st.floats(-20, 20)
extreme_groups = st.tuples(
    st.one_of(st.just(0.0), st.just(math.inf), _exp.map(lambda e: 10.0**e)),
    st.one_of(st.just(0.0), st.floats(-20, 16).map(lambda e: 10.0**e)),
    st.one_of(st.just(0.0), st.floats(-20, 16).map(lambda e: 10.0**e)),
    st.one_of(st.just(0.0), st.just(1.0), st.just(-1.0), st.floats(-1.0, 1.0)),
)


@settings(max_examples=300, deadline=None)
@given(extreme_groups)
def test_extreme_groups_are_refused_or_certified(g):
    """Property: refused with the documented ParameterError, or strictly increasing and certified."""
    K, L, G, c = g
    m = c * math.sqrt(L * G)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            alpha = wave_numbers(K, L, G, m, n_modes=6)
        except ParameterError as e:
            assert "supported" in str(e)
            lo, hi = K_RANGE
            ratio = (L + G + 2 * abs(m)) / (1 / 3 + L + G + 2 * m)
            assert (0 < K < lo or hi < K < math.inf or L > TIP_GROUP_MAX or G > TIP_GROUP_MAX
                    or (m < 0 and ratio > INBOARD_RATIO_MAX))
            return
        assert np.all(np.isfinite(alpha)) and np.all(alpha[1:] > 0)
        _certified(alpha, K, L, G, m)


# --------------------------------------------------------------------------------------------
# Newton non-convergence is real, and the count bisection then finds the root
# --------------------------------------------------------------------------------------------

def test_newton_reports_non_convergence_and_the_count_bisection_runs():
    K, L, G, m = 10.0, 3.76, 0.96, 1.149
    ref = np.array([float(r) for r in mpref.mp_wave_numbers(K, L, G, m, 5, dps=30)])
    one = np.ones(1)
    _, brackets = _kernels.solve_serial(K * one, L * one, G * one, m * one, 5)
    lo, hi = brackets[0, 0]
    x, ok = _kernels.newton_bracketed(lo, hi, _kernels.char(lo, K, L, G, m), _kernels.char(hi, K, L, G, m),
                                      K, L, G, m, 1)
    assert not ok                                  # one iteration does not converge ...
    assert abs(x - ref[0]) / ref[0] > 1e-12        # ... and its estimate would be a wrong root
    alpha = _kernels.solve_serial(K * one, L * one, G * one, m * one, 5, 1)[0][0]
    np.testing.assert_allclose(alpha, ref, rtol=2e-15)  # found by bisection on the count instead
    _certified(alpha, K, L, G, m)


# --------------------------------------------------------------------------------------------
# Types at the boundary: no silent coercion
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("field,value", [("length", "1.0"), ("hub_inertia", True), ("flexural_rigidity", None),
                                         ("joint_stiffness", np.bool_(False)), ("damping_ratio", "0"),
                                         ("hub_mass", 1j)])
def test_link_refuses_non_numbers(field, value):
    with pytest.raises(ParameterError, match=rf"Link\.{field} must be a real number.*type"):
        Link(**{**LINK, field: value})


@pytest.mark.parametrize("make,name", [
    (lambda v: TipBody(mass=v), "TipBody.mass"), (lambda v: TipBody(first_moment=v), "TipBody.first_moment"),
    (lambda v: Payload(mass=1.0, inertia=v), "Payload.inertia"),
    (lambda v: Payload(mass=1.0, inertia=0.1, offset=v), "Payload.offset"),
    (lambda v: Arm(links=[Link(**LINK)], gravity=v), "Arm.gravity"),
])
@pytest.mark.parametrize("value", ["9.81", True])
def test_bodies_and_arm_refuse_strings_and_bools(make, name, value):
    with pytest.raises(ParameterError, match=rf"{name} must be a real number.*{type(value).__name__}"):
        make(value)


def test_numpy_scalars_and_ints_still_accepted():
    link = Link(length=np.float64(0.8), flexural_rigidity=np.float32(12.0), linear_density=np.int64(1),
                joint_stiffness=90, hub_inertia=1)
    assert link.length == 0.8 and link.linear_density == 1.0 and type(link.length) is float
    assert Arm(links=[link], gravity=np.float64(9.81)).gravity == 9.81


@pytest.mark.parametrize("position", range(4))
@pytest.mark.parametrize("value", ["10", True, [1.0, True], np.array(["1"]), np.array([True]), 1 + 0j, {}])
def test_wave_numbers_refuse_non_real_groups(position, value):
    args = [10.0, 1.0, 0.5, 0.1]
    args[position] = value
    name = ("K", "Lambda", "Gamma", "mu")[position]
    with pytest.raises(ParameterError, match=rf"^{name} must"):
        wave_numbers(*args, n_modes=2)


def test_omitted_tip_groups_are_zero_but_K_is_required():
    np.testing.assert_array_equal(wave_numbers(10.0, None, None, None, n_modes=2), wave_numbers(10.0, 0, 0, 0, n_modes=2))
    with pytest.raises(ParameterError, match="^K must"):
        wave_numbers(None, n_modes=2)


def test_arrays_and_numpy_scalars_accepted():
    K = np.array([1.0, 10.0])
    a = wave_numbers(K, np.float32(0.5), 0.25, np.int64(0), n_modes=3)
    assert a.shape == (2, 3)
    np.testing.assert_array_equal(a[1], wave_numbers([1, 10.0], 0.5, 0.25, 0.0, n_modes=3)[1])


def test_dimensionless_groups_accepted_whole():
    g = DimensionlessGroups(K=10.0, Lambda=3.76, Gamma=0.96, mu=-1.149)
    four = (10.0, 3.76, 0.96, -1.149)
    np.testing.assert_array_equal(wave_numbers(g, n_modes=5), wave_numbers(*four, n_modes=5))
    np.testing.assert_array_equal(count_wave_numbers_below([1.0, 5.0], g), count_wave_numbers_below([1.0, 5.0], *four))
    np.testing.assert_array_equal(mode_shapes(g, n_modes=3).int_phi, mode_shapes(*four, n_modes=3).int_phi)
    np.testing.assert_allclose(modal_integrals(g, n_modes=3).int_phi, modal_integrals(*four, n_modes=3).int_phi,
                               rtol=1e-12)
    link = Link(**LINK)
    np.testing.assert_array_equal(wave_numbers(link.groups(), n_modes=2), wave_numbers(1.0, n_modes=2))
    with pytest.raises(ParameterError, match="not both.*Lambda"):
        wave_numbers(g, 1.0, n_modes=2)


# --------------------------------------------------------------------------------------------
# Shaper damping edge
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind,n", [("zv", 1), ("zvd", 2), ("zvdd", 3)])
def test_zv_family_damping_edge(kind, n):
    # closed form: the smallest amplitude (K/(1+K))^n is the smallest normal double at the edge
    x = -math.log(np.finfo(float).tiny) / n
    z_edge = x / math.hypot(math.pi, x)
    s = input_shaper(kind, omega=10.0, zeta=z_edge * (1 - 1e-12))
    assert np.all(s.amplitudes > 0) and s.n_impulses == n + 1
    assert s.amplitudes.min() >= np.finfo(float).tiny * 0.99
    with pytest.raises(ParameterError, match=rf"too close to 1 for a '{kind}'.*0 <= zeta <= 0\.9999"):
        input_shaper(kind, omega=10.0, zeta=z_edge * (1 + 1e-9))


def test_issue_zvd_case_is_a_parameter_error():
    with pytest.raises(ParameterError, match="zeta=0.999999 is too close to 1"):
        input_shaper("zvd", omega=10, zeta=0.999999)


# --------------------------------------------------------------------------------------------
# Signed first moment (issue 13): inboard payloads
# --------------------------------------------------------------------------------------------

def _mp_det(a, K, L, G, m):
    """det of eq. 24 from the boundary conditions, Phi = C1 (cos - cosh) + C2 sin + C4 sinh (no scaling)."""
    c, s, ch, sh = mp.cos(a), mp.sin(a), mp.cosh(a), mp.sinh(a)
    p0 = [c - ch, s, sh]                 # Phi(1)
    p1 = [a * (-s - sh), a * c, a * ch]  # Phi'(1)
    p2 = [a**2 * (-c - ch), -a**2 * s, a**2 * sh]
    p3 = [a**3 * (s - sh), -a**3 * c, a**3 * ch]
    # Phi''(0) = K Phi'(0): -2 a^2 C1 = K a (C2 + C4); clamped (K = inf): Phi'(0) = a (C2 + C4) = 0
    r1 = [0, a, a] if mp.isinf(K) else [-2 * a**2, -K * a, -K * a]
    # Phi''(1) = a^4 (Gamma Phi'(1) + mu Phi(1)),  Phi'''(1) = -a^4 (Lambda Phi(1) + mu Phi'(1))
    r2 = [p2[j] - a**4 * (G * p1[j] + m * p0[j]) for j in range(3)]
    r3 = [p3[j] + a**4 * (L * p0[j] + m * p1[j]) for j in range(3)]
    return mp.det(mp.matrix([r1, r2, r3]))


def _mp_roots(K, L, G, m, n, top=20.0):
    with mp.workdps(40):
        K, L, G, m = (mp.inf if math.isinf(v) else mp.mpf(repr(v)) for v in (K, L, G, m))
        xs = [mp.mpf(k) / 200 for k in range(1, int(top * 200))]
        fs = [_mp_det(x, K, L, G, m) for x in xs]
        out = [mp.findroot(lambda a: _mp_det(a, K, L, G, m), (xs[i], xs[i + 1]), solver="anderson")
               for i in range(len(xs) - 1) if fs[i] * fs[i + 1] < 0]
    assert len(out) >= n
    return np.array([float(r) for r in out[:n]])


@pytest.mark.parametrize("K,L,G,m", [(7.0, 2.0, 0.5, -0.8), (0.3, 1.5, 0.4, -0.7745), (math.inf, 4.0, 0.2, -0.5)])
def test_negative_mu_roots_match_independent_mpmath(K, L, G, m):
    assert L * G >= m * m
    # (mp_reference's row scaling 1 + Gamma a^3 + mu a^2 assumes mu >= 0: it vanishes for mu < 0)
    ref = _mp_roots(K, L, G, m, 6)
    alpha = wave_numbers(K, L, G, m, n_modes=6)
    np.testing.assert_allclose(alpha, ref, rtol=1e-13)
    _certified(alpha, K, L, G, m)


def test_negative_payload_offset_matches_fem():
    link = Link(length=0.8, flexural_rigidity=12.0, linear_density=0.6, joint_stiffness=90.0, hub_inertia=1.0)
    payload = Payload(mass=0.3, inertia=0.004, offset=-0.25)
    tip = payload.tip_body()
    assert tip.first_moment == pytest.approx(-0.075) and tip.inertia == pytest.approx(0.004 + 0.3 * 0.0625)
    g = link.groups(tip)
    assert g.mu < 0
    alpha = wave_numbers(g, n_modes=4)
    omega = alpha**2 / link.time_scale
    ref = fem.fem_link_frequencies(length=0.8, flexural_rigidity=12.0, linear_density=0.6, joint_stiffness=90.0,
                                   hub_inertia=1.0, tip_mass=0.3, tip_inertia=0.004 + 0.3 * 0.25**2,
                                   tip_first_moment=-0.075, n_elements=100, clamp_shaft=True)[:4]
    np.testing.assert_allclose(omega, ref, rtol=1e-6)
    # the inboard centre lowers the joint inertia, so the first frequency rises above the outboard twin
    out = wave_numbers(link.groups(Payload(mass=0.3, inertia=0.004, offset=0.25).tip_body()), n_modes=1)
    assert alpha[0] > out[0]


def test_negative_mu_modes_orthonormal_and_lean_path_agrees():
    K, L, G, m = 5.0, 2.0, 0.5, -0.9
    ms = mode_shapes(K, L, G, m, n_modes=12)
    np.testing.assert_allclose(ms.mass_matrix, np.eye(12), atol=1e-12)
    np.testing.assert_allclose(ms.stiffness_matrix / ms.alpha[-1] ** 4, np.diag(ms.alpha**4) / ms.alpha[-1] ** 4,
                               atol=1e-12)
    mi = modal_integrals(K, L, G, m, n_modes=12)
    np.testing.assert_allclose(mi.int_phi, ms.int_phi, atol=1e-12)
    np.testing.assert_allclose(mi.phi_tip, ms.phi_tip, atol=1e-12)
    # boundary condition at the tip written here: Phi''(1) = alpha^4 (Gamma Phi'(1) + mu Phi(1))
    d0, d1, d2 = (ms.evaluate([1.0], d)[:, 0] for d in range(3))
    np.testing.assert_allclose(d2, ms.alpha**4 * (G * d1 + m * d0), rtol=1e-9, atol=1e-9 * ms.alpha[-1] ** 4)


def test_lumping_keeps_a_negative_first_moment():
    link = Link(**LINK)
    arm = Arm(links=[link], payload=Payload(mass=0.5, inertia=0.01, offset=-0.2))
    (tip,) = lumped_tip_bodies(arm)
    assert tip.first_moment == pytest.approx(0.5 * -0.2)      # mass x signed offset
    assert tip.inertia == pytest.approx(0.01 + 0.5 * 0.2**2)  # parallel axes
    with pytest.raises(InadmissibleTipBodyError):
        TipBody(mass=1.0, inertia=0.1, first_moment=-1.0)
