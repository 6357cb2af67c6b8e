"""Validate the independent FE reference (tests/reference/fem.py) against closed forms.

Everything here is derived independently of ``flexctrl``: closed-form
Euler-Bernoulli frequency equations, solved with ``scipy.optimize.brentq``.

Notation: ``b = beta l`` with ``beta^4 = rho omega^2 / EI``, i.e.
``omega = b^2 sqrt(EI / (rho l^4))``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from reference import fem
fem_link_frequencies = fem.fem_link_frequencies

# Roots b = beta l (tabulated, 15 significant digits).
CANTILEVER_B = (1.87510406871196, 4.69409113297417, 7.85475743823761)  # 1 + cos b cosh b = 0
PINNED_FREE_B = (3.92660231204792, 7.06858274562873)  # tan b = tanh b

# A non-trivial SI parameter set (deliberately not all ones).
L, EI, RHO = 0.85, 3.7, 0.62
OMEGA_SCALE = math.sqrt(EI / (RHO * L**4))


def freqs(**kw):
    base = dict(length=L, flexural_rigidity=EI, linear_density=RHO)
    base.update(kw)
    return fem_link_frequencies(**base)


def roots_by_scan(f, n_roots, b_min=0.05, b_max=30.0, step=0.01):
    """First ``n_roots`` sign changes of ``f`` on a fine grid, polished by brentq."""
    out = []
    b0, f0 = b_min, f(b_min)
    while b0 < b_max and len(out) < n_roots:
        b1 = b0 + step
        f1 = f(b1)
        if f0 == 0.0:
            out.append(b0)
        elif f0 * f1 < 0.0:
            out.append(brentq(f, b0, b1, xtol=1e-15, rtol=1e-15, maxiter=200))
        b0, f0 = b1, f1
    if len(out) == n_roots:
        return np.array(out)
    raise AssertionError(f"only {len(out)} roots found below b = {b_max}")


def rel_err(approx, exact):
    return np.asarray(approx) / np.asarray(exact) - 1.0


# ----------------------------------------------------------------------------
# Closed-form frequency equations
# ----------------------------------------------------------------------------
#
# Free hub (inertia J_h, angle theta) with the beam clamped to it (sigma = inf):
#   w(0) = 0, w'(0) = theta, EI w''(l) = EI w'''(l) = 0, and, from the variation of
#   L = 1/2 J_h theta'^2 + int 1/2 rho w_t^2 - 1/2 EI w''^2 dx, the hub equation
#   J_h theta_tt = EI w''(0, t).
# With w = W(x) e^{i omega t}, W = A (cosh bx - cos bx) + B sinh bx + C sin bx
# (x in units of l) already satisfies W(0) = 0; the hub equation gives
#   A = -(j/2)(B + C),   j = J_h b^3 / (rho l^3),
# and the two free-end conditions leave the 2x2 determinant
#   (sh - P)(-Q - c) - (-P - s)(ch - Q) = 0,  P = (j/2)(ch + c),  Q = (j/2)(sh - s),
# which, using ch^2 - sh^2 = 1, simplifies to
#
#   (J_h b^3 / (rho l^3)) (1 + cos b cosh b) + (sin b cosh b - cos b sinh b) = 0.
#
# Limits: J_h -> inf gives 1 + cos b cosh b = 0 (clamped-free), J_h -> 0 gives
# tan b = tanh b (pinned-free).  (Note: the form with the inertia ratio
# multiplying (cos b sinh b - sin b cosh b) instead fails both limits.)
def hub_clamped_beam_equation(j_ratio):
    def f(b):  # divided by cosh b to stay O(1)
        return j_ratio * b**3 * (1.0 / math.cosh(b) + math.cos(b)) + (
            math.sin(b) - math.cos(b) * math.tanh(b)
        )

    return f


# Cantilever with a tip point mass M_L (mu = M_L / (rho l)), classical:
#   1 + cos b cosh b + mu b (cos b sinh b - sin b cosh b) = 0
# (mu -> inf gives the clamped-pinned equation tan b = tanh b).
def tip_mass_cantilever_equation(mu):
    def f(b):
        return (1.0 / math.cosh(b) + math.cos(b)) + mu * b * (
            math.cos(b) * math.tanh(b) - math.sin(b)
        )

    return f


def general_determinant(*, jh, sigma, ml, jl, md, clamp):
    """Characteristic function of the full continuum model with l = EI = rho = 1.

    W(x) = a1 cos bx + a2 sin bx + a3 cosh bx + a4 sinh bx, omega^2 = b^4, and
      W(0) = 0;
      base (spring sigma between shaft angle Theta and W'(0), EI W''(0) = sigma (W'(0) - Theta),
            hub: -J_h omega^2 Theta = sigma (W'(0) - Theta)), eliminating Theta:
         clamped shaft (Theta = 0):  W''(0) - sigma W'(0) = 0    (sigma = inf: W'(0) = 0)
         free hub, sigma > 0:        (1 - J_h omega^2 / sigma) W''(0) + J_h omega^2 W'(0) = 0
         free hub, sigma = 0:        W''(0) = 0
      tip body (kinetic energy 1/2 (M_L v^2 + J_L s^2 + 2 MD v s)):
         EI W''(1)  =  omega^2 (J_L W'(1) + MD W(1))
         EI W'''(1) = -omega^2 (M_L W(1) + MD W'(1))
    Rows are normalised by their largest entry (a positive factor: roots and
    sign changes are unchanged).
    """

    def f(b):
        w2 = b**4
        c, s, ch, sh = math.cos(b), math.sin(b), math.cosh(b), math.sinh(b)
        p0 = np.array([1.0, 0.0, 1.0, 0.0])
        d1_0 = b * np.array([0.0, 1.0, 0.0, 1.0])
        d2_0 = b**2 * np.array([-1.0, 0.0, 1.0, 0.0])
        p1 = np.array([c, s, ch, sh])
        d1_1 = b * np.array([-s, c, sh, ch])
        d2_1 = b**2 * np.array([-c, -s, ch, sh])
        d3_1 = b**3 * np.array([s, -c, sh, ch])
        if clamp:
            row2 = d1_0 if math.isinf(sigma) else d2_0 - sigma * d1_0
        elif sigma == 0.0:
            row2 = d2_0
        else:
            row2 = (1.0 - (jh * w2 / sigma if math.isfinite(sigma) else 0.0)) * d2_0 + jh * w2 * d1_0
        row3 = d2_1 - w2 * (jl * d1_1 + md * p1)
        row4 = d3_1 + w2 * (ml * p1 + md * d1_1)
        rows = [r / np.max(np.abs(r)) for r in (p0, row2, row3, row4)]
        return float(np.linalg.det(np.vstack(rows)))

    return f


# ----------------------------------------------------------------------------
# Tests
# ----------------------------------------------------------------------------

# Measured discretisation errors of the Hermite-cubic model are ~ (beta h)^4 / 1.6e4;
# at 100 elements the 3rd cantilever mode (2.6e-8) and the 2nd pinned-free mode
# (1.7e-8) are above 1e-8, so those get a 5e-8 / 3e-8 bound there; at 200
# elements every checked mode is below 5e-9.
@pytest.mark.parametrize("n_el, tol", [(100, (1e-8, 1e-8, 5e-8)), (200, (1e-8, 1e-8, 1e-8))])
def test_clamped_free_cantilever(n_el, tol):
    w = freqs(joint_stiffness=math.inf, hub_inertia=1.0, clamp_shaft=True, n_elements=n_el)
    assert w.shape == (2 * n_el,)
    assert np.all(np.diff(w) >= 0.0)
    assert w[0] > 0.0  # no rigid mode
    exact = np.array(CANTILEVER_B) ** 2 * OMEGA_SCALE
    err = rel_err(w[:3], exact)
    assert np.all(err > -1e-10)  # Rayleigh-Ritz: from above (up to round-off)
    assert np.all(np.abs(err) < np.array(tol)), err


def test_hub_inertia_inf_equals_clamp():
    a = freqs(joint_stiffness=math.inf, hub_inertia=math.inf, n_elements=40)
    b = freqs(joint_stiffness=math.inf, hub_inertia=7.0, clamp_shaft=True, n_elements=40)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n_el, tol", [(100, (1e-8, 3e-8)), (200, (1e-8, 1e-8))])
def test_pinned_free_beam(n_el, tol):
    w = freqs(joint_stiffness=0.0, hub_inertia=1.0, clamp_shaft=True, n_elements=n_el)
    assert w.shape == (2 * n_el + 1,)
    assert w[0] == 0.0 and w[1] > 0.0  # exactly one rigid mode, reported as 0.0
    exact = np.array(PINNED_FREE_B) ** 2 * OMEGA_SCALE
    err = rel_err(w[1:3], exact)
    assert np.all(np.abs(err) < np.array(tol)), err


def test_massless_hub_is_pinned_free():
    # J_h = 0: the shaft follows the base slope, the link is pinned-free.
    exact = np.array(PINNED_FREE_B) ** 2 * OMEGA_SCALE
    for sigma in (0.0, 5.0, math.inf):
        w = freqs(joint_stiffness=sigma, hub_inertia=0.0, n_elements=200)
        assert w[0] == 0.0 and w[1] > 0.0
        assert np.all(np.abs(rel_err(w[1:3], exact)) < 1e-8)


def test_free_stiff_link_is_rigid():
    # EI huge: the only low frequency is the rigid mode; all flexible modes lie
    # far above it (they scale like sqrt(EI/(rho l^4)) ~ 3.5e6 rad/s here).
    ei = 1e12
    w = fem_link_frequencies(
        length=L, flexural_rigidity=ei, linear_density=RHO, joint_stiffness=math.inf,
        hub_inertia=0.3, tip_mass=0.2, tip_inertia=1e-3, tip_first_moment=1e-2, n_elements=30,
    )
    assert w[0] == 0.0
    assert np.count_nonzero(w < 1e6) == 1


def test_free_stiff_link_with_spring_two_inertia_mode():
    # Stiff link on a soft joint: hub and (rigid) arm form a two-inertia system,
    # omega^2 = sigma (1/J_h + 1/J_arm), J_arm = rho l^3/3 + M_L l^2 + 2 MD l + J_L.
    jh, sigma, ml, jl, md = 0.3, 20.0, 0.2, 1e-3, 1e-2
    w = fem_link_frequencies(
        length=L, flexural_rigidity=1e10, linear_density=RHO, joint_stiffness=sigma,
        hub_inertia=jh, tip_mass=ml, tip_inertia=jl, tip_first_moment=md, n_elements=20,
    )
    j_arm = RHO * L**3 / 3.0 + ml * L**2 + 2.0 * md * L + jl
    exact = math.sqrt(sigma * (1.0 / jh + 1.0 / j_arm))
    assert w[0] == 0.0
    assert abs(w[1] / exact - 1.0) < 1e-6
    assert w[2] > 1e3 * exact


@pytest.mark.parametrize("j_ratio", [0.05, 0.5, 3.0, 50.0])
def test_free_hub_clamped_beam_closed_form(j_ratio):
    jh = j_ratio * RHO * L**3
    b = roots_by_scan(hub_clamped_beam_equation(j_ratio), 3)
    # The roots lie between the clamped-free and pinned-free ones.
    assert CANTILEVER_B[0] < b[0] < PINNED_FREE_B[0]
    exact = b**2 * OMEGA_SCALE
    w = freqs(joint_stiffness=math.inf, hub_inertia=jh, n_elements=200)
    assert w.shape == (2 * 200 + 1,)
    assert w[0] == 0.0 and w[1] > 0.0
    err = rel_err(w[1:4], exact)
    assert np.all(np.abs(err) < 1e-8), err
    # The general characteristic determinant gives the same roots.
    b_det = roots_by_scan(
        general_determinant(jh=j_ratio, sigma=math.inf, ml=0.0, jl=0.0, md=0.0, clamp=False), 3
    )
    np.testing.assert_allclose(b_det, b, rtol=1e-12)


@pytest.mark.parametrize("mu", [0.3, 2.0])
def test_cantilever_tip_mass_closed_form(mu):
    b = roots_by_scan(tip_mass_cantilever_equation(mu), 3)
    w = freqs(joint_stiffness=math.inf, hub_inertia=1.0, clamp_shaft=True,
              tip_mass=mu * RHO * L, n_elements=200)
    assert np.all(np.abs(rel_err(w[:3], b**2 * OMEGA_SCALE)) < 1e-8)


GENERAL_CASES = {
    # name: (J_h, sigma, M_L, J_L, MD, clamp) in units rho = EI = l = 1
    "hub+spring+tip": (0.4, 8.0, 0.3, 0.02, 0.05, False),
    "hub+rigid+tip": (1.5, math.inf, 0.5, 0.01, -0.06, False),
    "ground-spring+tip": (1.0, 3.0, 0.2, 0.004, 0.02, True),
    "hub+pin+tip": (0.4, 0.0, 0.3, 0.02, 0.05, False),
}


@pytest.mark.parametrize("case", list(GENERAL_CASES))
def test_general_system_against_characteristic_determinant(case):
    jh, sigma, ml, jl, md, clamp = GENERAL_CASES[case]
    b = roots_by_scan(general_determinant(jh=jh, sigma=sigma, ml=ml, jl=jl, md=md, clamp=clamp), 3)
    exact = b**2 * OMEGA_SCALE
    w = freqs(
        joint_stiffness=sigma * EI / L, hub_inertia=jh * RHO * L**3, tip_mass=ml * RHO * L,
        tip_inertia=jl * RHO * L**3, tip_first_moment=md * RHO * L**2, clamp_shaft=clamp,
        n_elements=200,
    )
    n_rigid = 0 if (clamp and sigma > 0) else (2 if (sigma == 0 and not clamp) else 1)
    assert np.all(w[:n_rigid] == 0.0) and w[n_rigid] > 0.0
    err = rel_err(w[n_rigid : n_rigid + 3], exact)
    assert np.all(np.abs(err) < 1e-8), err


def test_convergence_order_h4():
    # Cantilever and the general free system: the error drops by ~16x per halving.
    exact_c = np.array(CANTILEVER_B) ** 2 * OMEGA_SCALE
    jh, sigma, ml, jl, md, clamp = GENERAL_CASES["hub+spring+tip"]
    b = roots_by_scan(general_determinant(jh=jh, sigma=sigma, ml=ml, jl=jl, md=md, clamp=clamp), 3)
    exact_g = b**2 * OMEGA_SCALE
    ns = [6, 12, 24, 48]
    err_c, err_g = [], []
    for n in ns:
        wc = freqs(joint_stiffness=math.inf, hub_inertia=1.0, clamp_shaft=True, n_elements=n)
        err_c.append(rel_err(wc[:3], exact_c))
        wg = freqs(
            joint_stiffness=sigma * EI / L, hub_inertia=jh * RHO * L**3, tip_mass=ml * RHO * L,
            tip_inertia=jl * RHO * L**3, tip_first_moment=md * RHO * L**2, n_elements=n,
        )
        err_g.append(rel_err(wg[1:4], exact_g))
    for errs in (np.array(err_c), np.array(err_g)):
        assert np.all(errs > 0.0)  # consistent mass: upper bounds
        ratios = errs[:-1] / errs[1:]
        assert np.all(ratios > 12.0), ratios  # order >= ~3.6 (h^4 gives 16)
        order = np.log2(ratios)
        assert np.all(order[-1] > 3.8), order


def test_frequency_scaling_and_svd_matches_eigh():
    kw = dict(joint_stiffness=12.0, hub_inertia=0.2, tip_mass=0.1, tip_inertia=2e-3,
              tip_first_moment=4e-3, n_elements=20)
    w = freqs(**kw)
    w_eigh = freqs(method="eigh", **kw)
    np.testing.assert_allclose(w_eigh[1:6], w[1:6], rtol=1e-9)
    assert w_eigh[0] == 0.0
    # Scaling all inertias/stiffnesses consistently: omega ~ sqrt(EI/(rho l^4)).
    s_l, s_ei, s_rho = 2.0, 9.0, 0.25
    w2 = fem_link_frequencies(
        length=L * s_l, flexural_rigidity=EI * s_ei, linear_density=RHO * s_rho,
        joint_stiffness=12.0 * s_ei / s_l, hub_inertia=0.2 * s_rho * s_l**3,
        tip_mass=0.1 * s_rho * s_l, tip_inertia=2e-3 * s_rho * s_l**3,
        tip_first_moment=4e-3 * s_rho * s_l**2, n_elements=20,
    )
    np.testing.assert_allclose(w2, w * math.sqrt(s_ei / (s_rho * s_l**4)), rtol=1e-10, atol=0)


def test_rigid_mode_counts():
    base = dict(n_elements=10)
    assert np.count_nonzero(freqs(joint_stiffness=5.0, hub_inertia=1.0, **base) == 0.0) == 1
    assert np.count_nonzero(freqs(joint_stiffness=math.inf, hub_inertia=1.0, **base) == 0.0) == 1
    assert np.count_nonzero(freqs(joint_stiffness=0.0, hub_inertia=1.0, **base) == 0.0) == 2
    assert np.count_nonzero(freqs(joint_stiffness=5.0, hub_inertia=1.0, clamp_shaft=True, **base) == 0.0) == 0
    assert len(freqs(joint_stiffness=5.0, hub_inertia=1.0, **base)) == 2 * 10 + 2


@pytest.mark.parametrize(
    "bad",
    [
        dict(length=0.0), dict(length=-1.0), dict(flexural_rigidity=0.0),
        dict(linear_density=math.nan), dict(joint_stiffness=-1.0), dict(hub_inertia=-1.0),
        dict(tip_mass=-0.1), dict(tip_inertia=-1e-3),
        dict(tip_mass=0.1, tip_inertia=1e-3, tip_first_moment=0.1),  # MD^2 > M_L J_L
        dict(n_elements=0), dict(method="qr"),
    ],
)
def test_input_validation(bad):
    kw = dict(length=L, flexural_rigidity=EI, linear_density=RHO, joint_stiffness=1.0,
              hub_inertia=1.0, n_elements=5)
    kw.update(bad)
    with pytest.raises(ValueError):
        fem_link_frequencies(**kw)


def test_n_elements_type():
    with pytest.raises(TypeError):
        freqs(joint_stiffness=1.0, hub_inertia=1.0, n_elements=10.0)
