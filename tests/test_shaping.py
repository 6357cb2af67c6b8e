"""Tests of flexctrl.controllers.shaping (input shapers) and shaping_plots.

Reference values are derived independently in this file from the defining conditions of
each shaper (not copied from the implementation):

* undamped ZV^n (ZV, ZVD = ZV*ZV, ZVDD = ZV^3) has V(w) = |cos(pi w / (2 w_m))|^n, so the
  band with V <= Vtol has width I = (4/pi) arcsin(Vtol^(1/n));
* the undamped EI, two- and three-hump EI are symmetric, half-period spaced, so V is a
  polynomial in a cosine; their amplitudes and band edges follow from the hump / zero
  conditions (solved here with brentq / numpy.roots).

Literature values (Singhose, Seering & Singer 1994; Singhose, Porter, Tuttle & Singer 1997;
Singhose 2009 review, 5 % insensitivity): ZV 0.06, ZVD 0.28-0.29, EI 0.40, two-hump EI 0.72-0.73,
three-hump EI 0.96-0.97. ZVDD (binomial 1:3:3:1) is 0.48 by the closed form; the value 0.63
sometimes quoted belongs to ZV^4 ("ZVDDD"), checked separately below.
"""

from __future__ import annotations

import dataclasses
import math
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from scipy.optimize import brentq  # noqa: E402
from scipy import signal  # noqa: E402

from flexctrl.controllers import InputShaper, ShaperState, convolve, input_shaper  # noqa: E402
from flexctrl.controllers import shaping  # noqa: E402
from flexctrl.errors import ParameterError  # noqa: E402

VTOL = 0.05
TWO_PI = 2.0 * math.pi
# damping ratios inside the existence range of each kind at vtol = 0.05 (see module docs)
ZETA_MAX = {"zv": 0.95, "zvd": 0.95, "zvdd": 0.95, "ei": 0.6, "ei2": 0.4, "ei3": 0.25}


def dense(lo: float, hi: float, n: int = 20001) -> np.ndarray:
    return np.linspace(lo, hi, n)


def slope(s: InputShaper, w: float, z: float, h: float = 1e-5) -> float:
    """dV/dw * w (dimensionless) by central differences."""
    return float((s.residual_vibration(w * (1 + h), z) - s.residual_vibration(w * (1 - h), z))
                 / (2 * h))


# ------------------------------------------------------------------------------------------
# independent closed-form reasoning for the undamped shapers
# ------------------------------------------------------------------------------------------
def zv_power_width(n: int, v: float) -> float:
    """Width of {V <= v} for V = |cos(pi r / 2)|^n around r = 1."""
    return 4.0 / math.pi * math.asin(v ** (1.0 / n))


def ei_width(v: float) -> float:
    # V = |A2 + 2 A1 cos(pi r)|, A1 = (1+v)/4, A2 = (1-v)/2 (V(1) = v, zero slope);
    # |V| <= v  <=>  cos(pi r) <= (v - A2) / (2 A1)
    a1, a2 = (1 + v) / 4, (1 - v) / 2
    r_e = math.acos((v - a2) / (2 * a1)) / math.pi
    return 2 * (1 - r_e)


def ei2_from_conditions(v: float) -> tuple[float, float]:
    """Two-hump EI: returns (A1, width) from the hump condition.

    Impulses A1, A2, A2, A1 at 0, T/2, T, 3T/2, A2 = 1/2 - A1. With c = cos(pi r / 2),
    V = |f(c)|, f = a c^3 + (1 - a) c, a = 8 A1. The humps (f' = 0) have |f| = v:
    c_h^2 = (a - 1) / (3 a), |f(c_h)| = c_h (2/3)(a - 1) = v. The band edge is the third
    root of f(c) = v, c_e = 2 c_h (roots sum to zero, c_h double).
    """
    def hump(a: float) -> float:
        return math.sqrt((a - 1) / (3 * a)) * (2.0 / 3.0) * (a - 1) - v

    a = brentq(hump, 1.0 + 1e-12, 2.0, xtol=1e-15)
    c_h = math.sqrt((a - 1) / (3 * a))
    r_e = 2.0 / math.pi * math.acos(2 * c_h)
    return a / 8.0, 2 * (1 - r_e)


def ei3_from_conditions(v: float) -> tuple[float, float, float]:
    """Three-hump EI: returns (A1, A2, width) from V(1) = v and side humps = v.

    Impulses A1, A2, A3, A2, A1 at 0 ... 2T; with c = cos(pi r),
    f(c) = 4 A1 c^2 + 2 A2 c + A3 - 2 A1, A3 = 1 - 2 A1 - 2 A2. f(-1) = v gives
    A2 = (1 - v)/4; min f = -v gives A1; the band edge is the other root of f(c) = v.
    """
    a2 = (1 - v) / 4

    def side(a1: float) -> float:
        a3 = 1 - 2 * a1 - 2 * a2
        return a3 - 2 * a1 - a2 * a2 / (4 * a1) + v

    a1 = brentq(side, a2 / 4 + 1e-12, 0.25, xtol=1e-15)
    a3 = 1 - 2 * a1 - 2 * a2
    roots = np.roots([4 * a1, 2 * a2, a3 - 2 * a1 - v])
    c_e = float(np.max(roots.real))
    r_e = math.acos(c_e) / math.pi
    return a1, a2, 2 * (1 - r_e)


# ------------------------------------------------------------------------------------------
# properties of every designed shaper
# ------------------------------------------------------------------------------------------
def check_basic(s: InputShaper) -> None:
    assert s.times[0] == 0.0
    assert np.all(np.diff(s.times) > 0), "times strictly ascending"
    assert np.all(s.amplitudes > 0), "designed kinds have positive amplitudes"
    assert abs(s.amplitudes.sum() - 1.0) < 1e-12
    assert s.duration == s.times[-1]


@settings(max_examples=40)
@given(kind=st.sampled_from(["zv", "zvd", "zvdd", "ei", "ei2", "ei3"]),
       omega=st.floats(1e-2, 1e3),
       zeta_frac=st.floats(0.0, 1.0))
def test_property_every_closed_or_solved_kind(kind, omega, zeta_frac):
    """Sum 1, ascending times, positive amplitudes, V at the design frequency, 1/omega scaling."""
    zeta = ZETA_MAX[kind] * zeta_frac
    s = input_shaper(kind, omega=omega, zeta=zeta)
    check_basic(s)
    v_design = s.residual_vibration(omega, zeta)
    expected = VTOL if kind in ("ei", "ei3") else 0.0
    assert abs(v_design - expected) < 1e-9
    # the design is scale invariant: t * omega does not depend on omega
    ref = input_shaper(kind, omega=1.0, zeta=zeta)
    np.testing.assert_allclose(s.times * omega, ref.times, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s.amplitudes, ref.amplitudes, rtol=1e-9, atol=1e-12)


@settings(max_examples=6)
@given(omega=st.floats(1e-1, 1e2),
       zeta=st.sampled_from([0.0, 0.1]),
       ins=st.sampled_from([0.3, 0.6]))
def test_property_si(omega, zeta, ins):
    """SI: sum 1, ascending, positive, and V <= vtol on the requested band."""
    s = input_shaper("si", omega=omega, zeta=zeta, insensitivity=ins)
    check_basic(s)
    band = dense(omega * (1 - ins / 2), omega * (1 + ins / 2), 4001)
    assert np.max(s.residual_vibration(band, zeta)) <= VTOL * (1 + 1e-9)


# ------------------------------------------------------------------------------------------
# ZV / ZVD / ZVDD
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.0, 0.02, 0.2, 0.7])
@pytest.mark.parametrize("kind,order", [("zv", 0), ("zvd", 1), ("zvdd", 2)])
def test_zv_family_zero_vibration_and_derivatives(kind, order, zeta):
    """V = 0 at the design frequency (damped too); ZVD/ZVDD also flatten V there."""
    w = TWO_PI * 3.0
    s = input_shaper(kind, omega=w, zeta=zeta)
    assert s.n_impulses == order + 2
    assert s.residual_vibration(w, zeta) < 1e-12
    # V ~ |dw|^(order+1) near the design frequency: check the local power law
    v1 = s.residual_vibration(w * (1 + 1e-3), zeta)
    v2 = s.residual_vibration(w * (1 + 2e-3), zeta)
    assert v2 / v1 == pytest.approx(2.0 ** (order + 1), rel=5e-3)
    # half damped period spacing, binomial amplitudes in K
    wd = w * math.sqrt(1 - zeta**2)
    np.testing.assert_allclose(np.diff(s.times), math.pi / wd, rtol=1e-12)
    big_k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    ratios = s.amplitudes[1:] / s.amplitudes[:-1]
    binom = np.array([math.comb(order + 1, i + 1) / math.comb(order + 1, i)
                      for i in range(order + 1)])
    np.testing.assert_allclose(ratios, binom * big_k, rtol=1e-12)


def test_residual_vibration_matches_simulation():
    """V from the formula equals the measured residual amplitude ratio of a simulated mode.

    A ZVD shaper with pi/w_d = 0.25 s drives x'' + 2 z w x' + w^2 x = w^2 u off-design
    (w = 1.13 w_s, z = 0.05); the shaped step (exact on the 1 ms grid) is simulated with a
    zero-order hold (exact for a staircase) and compared with a unit step delayed to t_N.
    """
    zs = 0.03
    ws = math.pi / 0.25 / math.sqrt(1 - zs**2)
    s = input_shaper("zvd", omega=ws, zeta=zs)
    wp, zp = 1.13 * ws, 0.05
    dt = 1e-3
    t = np.arange(0.0, 4.0, dt)
    r = np.ones_like(t)
    u_shaped = s.shape(t, r, r0=0.0)
    u_delayed = np.where(t >= s.duration - 1e-12, 1.0, 0.0)
    plant = signal.lti([wp**2], [1.0, 2 * zp * wp, wp**2])
    after = t >= s.duration + 1e-9
    wd = wp * math.sqrt(1 - zp**2)
    basis = np.column_stack([np.exp(-zp * wp * t[after]) * np.cos(wd * t[after]),
                             np.exp(-zp * wp * t[after]) * np.sin(wd * t[after])])
    amps = []
    for u in (u_shaped, u_delayed):
        _, y, _ = signal.lsim(plant, u, t, interp=False)
        coef, *_ = np.linalg.lstsq(basis, y[after] - 1.0, rcond=None)
        amps.append(math.hypot(*coef))
    assert amps[0] / amps[1] == pytest.approx(s.residual_vibration(wp, zp), rel=1e-6)


# ------------------------------------------------------------------------------------------
# EI family
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.15, 0.3])
@pytest.mark.parametrize("vtol", [0.02, 0.05, 0.1])
def test_ei_vtol_and_zero_slope_at_design_frequency(zeta, vtol):
    """EI: V(w_m) = vtol with zero slope, V = 0 at a frequency below and one above."""
    w = 7.0
    s = input_shaper("ei", omega=w, zeta=zeta, vtol=vtol)
    check_basic(s)
    assert s.n_impulses == 3
    assert s.residual_vibration(w, zeta) == pytest.approx(vtol, abs=1e-12)
    assert abs(slope(s, w, zeta)) < 1e-6
    lo, hi = s.design["zero_frequencies"]
    assert lo < w < hi
    assert s.residual_vibration(np.array([lo, hi]), zeta).max() < 1e-10
    # V <= vtol between the zeros, and the design frequency is a local maximum
    assert np.max(s.residual_vibration(dense(lo, hi), zeta)) <= vtol * (1 + 1e-9)


@pytest.mark.parametrize("kind", ["ei2", "ei3"])
@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.2])
def test_multi_hump_conditions(kind, zeta):
    """Humps touch vtol with zero slope, zeros are zeros, V <= vtol between outer zeros."""
    w = 2.0
    s = input_shaper(kind, omega=w, zeta=zeta)
    check_basic(s)
    humps = np.array(s.design["hump_frequencies"])
    zeros = np.array(s.design["zero_frequencies"])
    assert len(humps) == (2 if kind == "ei2" else 3)
    assert len(zeros) == (3 if kind == "ei2" else 4)
    np.testing.assert_allclose(s.residual_vibration(humps, zeta), VTOL, atol=1e-11)
    assert max(abs(slope(s, h, zeta)) for h in humps) < 1e-6
    assert np.max(s.residual_vibration(zeros, zeta)) < 1e-10
    band = dense(zeros.min(), zeros.max())
    assert np.max(s.residual_vibration(band, zeta)) <= VTOL * (1 + 1e-9)


def test_undamped_multi_hump_match_conditions_and_singhose_closed_forms():
    """zeta = 0: amplitudes equal those derived here from the hump conditions and the
    closed forms of Singhose et al. (1997); times are 0, T/2, T, ..."""
    for v in (0.01, 0.05, 0.1):
        a1, _ = ei2_from_conditions(v)
        x = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1 / 3)
        a1_pub = (3 * x * x + 2 * x + 3 * v * v) / (16 * x)
        assert a1_pub == pytest.approx(a1, abs=1e-12)
        s2 = input_shaper("ei2", omega=TWO_PI, vtol=v)
        np.testing.assert_allclose(s2.amplitudes, [a1, 0.5 - a1, 0.5 - a1, a1], atol=1e-12)
        np.testing.assert_allclose(s2.times, [0, 0.5, 1.0, 1.5], atol=1e-12)

        b1, b2, _ = ei3_from_conditions(v)
        b1_pub = (1 + 3 * v + 2 * math.sqrt(2 * v * (v + 1))) / 16
        assert b1_pub == pytest.approx(b1, abs=1e-12)
        s3 = input_shaper("ei3", omega=TWO_PI, vtol=v)
        np.testing.assert_allclose(
            s3.amplitudes, [b1, b2, 1 - 2 * b1 - 2 * b2, b2, b1], atol=1e-12)
        np.testing.assert_allclose(s3.times, [0, 0.5, 1.0, 1.5, 2.0], atol=1e-12)

        s1 = input_shaper("ei", omega=TWO_PI, vtol=v)
        np.testing.assert_allclose(s1.amplitudes, [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4],
                                   atol=1e-12)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.1, 0.2])
@pytest.mark.parametrize("vtol", [0.02, 0.05, 0.1])
def test_damped_ei_close_to_singhose_curve_fit(zeta, vtol):
    """The exact damped EI agrees with Singhose's published curve fit within its accuracy.

    The fit fixes t3 = T_d and is itself approximate (V(w_m) off by up to ~5 % of vtol),
    so the tolerance is 0.004 in amplitude and 0.025 T_d in time.
    """
    w = 1.0
    s = input_shaper("ei", omega=w, zeta=zeta, vtol=vtol)
    td = TWO_PI / (w * math.sqrt(1 - zeta**2))
    t_fit, a_fit = shaping._ei_singhose_fit(zeta, vtol)
    np.testing.assert_allclose(s.amplitudes, a_fit, atol=4e-3)
    np.testing.assert_allclose(s.times / td, t_fit, atol=2.5e-2)


def test_ei_beyond_existence_rejected():
    """Above the damping where the EI conditions stop having a solution: ParameterError."""
    with pytest.raises(ParameterError, match=r"zeta=0\.4 is too large for an 'ei3'.*"
                                             r"Admissible: 0 <= zeta < 0\.27"):
        input_shaper("ei3", omega=1.0, zeta=0.4)


# ------------------------------------------------------------------------------------------
# insensitivity
# ------------------------------------------------------------------------------------------
LITERATURE_5PCT = {"zv": 0.06, "zvd": 0.285, "ei": 0.40, "ei2": 0.725, "ei3": 0.965}


def exact_width(kind: str, v: float) -> float:
    if kind in ("zv", "zvd", "zvdd"):
        return zv_power_width({"zv": 1, "zvd": 2, "zvdd": 3}[kind], v)
    if kind == "ei":
        return ei_width(v)
    if kind == "ei2":
        return ei2_from_conditions(v)[1]
    return ei3_from_conditions(v)[2]


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd", "ei", "ei2", "ei3"])
def test_undamped_insensitivity_matches_closed_form_and_literature(kind):
    """Measured 5 % widths equal the exact closed-form widths (1e-8) and the literature (0.01).

    Exact values (vtol = 0.05): ZV (4/pi) asin(0.05) = 0.06369, ZVD 0.28713, ZVDD 0.48038,
    EI 0.39945, two-hump EI 0.72454, three-hump EI 0.96389.
    """
    s = input_shaper(kind, omega=TWO_PI * 2.0)
    measured = s.insensitivity(VTOL)
    assert measured == pytest.approx(exact_width(kind, VTOL), abs=1e-8)
    if kind == "zv":
        assert measured == pytest.approx(4 / math.pi * math.asin(0.05), abs=1e-8)
    if kind == "zvdd":
        assert measured == pytest.approx(0.48, abs=0.01)
    else:
        assert measured == pytest.approx(LITERATURE_5PCT[kind], abs=0.01)


def test_the_quoted_063_is_zv_to_the_fourth():
    """0.63 is the 5 % width of ZV^4 (ZVD*ZVD), not of the binomial ZVDD."""
    zvd = input_shaper("zvd", omega=1.0)
    zv4 = convolve(zvd, zvd)
    assert zv4.n_impulses == 5
    assert zv4.insensitivity(VTOL) == pytest.approx(zv_power_width(4, VTOL), abs=1e-8)
    assert zv4.insensitivity(VTOL) == pytest.approx(0.63, abs=0.01)


def test_insensitivity_grows_with_damping_for_zvd_and_is_zero_below_ei_vtol():
    s0 = input_shaper("zvd", omega=1.0, zeta=0.0).insensitivity()
    s1 = input_shaper("zvd", omega=1.0, zeta=0.1).insensitivity()
    assert s1 > s0
    ei = input_shaper("ei", omega=1.0, vtol=0.05)
    assert ei.insensitivity(0.04) == 0.0  # V(w_m) = 0.05 > 0.04
    assert ei.insensitivity(0.2) > ei.insensitivity(0.05)


# ------------------------------------------------------------------------------------------
# SI
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.0, 0.1])
def test_si_meets_vtol_over_band_and_is_wider_than_ei(zeta):
    w = 5.0
    ins = 0.6
    s = input_shaper("si", omega=w, zeta=zeta, insensitivity=ins)
    check_basic(s)
    band = dense(w * (1 - ins / 2), w * (1 + ins / 2))
    assert np.max(s.residual_vibration(band, zeta)) <= VTOL * (1 + 1e-9)
    ei = input_shaper("ei", omega=w, zeta=zeta)
    assert s.insensitivity(VTOL) >= ins - 1e-9
    assert s.insensitivity(VTOL) > ei.insensitivity(VTOL)
    assert s.n_impulses <= 5  # few impulses: the polished LP solution is sparse


def test_si_is_not_longer_than_the_ei_shapers_covering_its_band():
    """Minimum-duration check: for the band of an EI-family shaper, SI is no longer."""
    w = 1.0
    for kind in ("ei", "ei2"):
        ref = input_shaper(kind, omega=w)
        lo, hi = ref._band_edges(w, 0.0, VTOL, 0.0, 10 * w)
        shrink = 1e-4 * (hi - lo)
        s = input_shaper("si", omega=w, band=(lo + shrink, hi - shrink))
        assert np.max(s.residual_vibration(dense(lo + shrink, hi - shrink), 0.0)) <= VTOL
        assert s.duration <= ref.duration * (1 + 1e-3)


def test_si_band_option_and_design_record():
    w = 3.0
    s = input_shaper("si", omega=w, band=(0.8 * w, 1.25 * w), vtol=0.03)
    band = dense(0.8 * w, 1.25 * w)
    assert np.max(s.residual_vibration(band)) <= 0.03 * (1 + 1e-9)
    assert s.design["options"]["vtol"] == 0.03
    assert s.design["bands"] == ((0.8 * w, 1.25 * w),)


# ------------------------------------------------------------------------------------------
# multi-mode
# ------------------------------------------------------------------------------------------
MODES_W = [TWO_PI * 1.0, TWO_PI * 2.3]
MODES_Z = [0.02, 0.05]


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd"])
def test_multi_mode_zv_family_suppresses_every_mode(kind):
    conv = input_shaper(kind, omega=MODES_W, zeta=MODES_Z)
    sim = input_shaper(kind, omega=MODES_W, zeta=MODES_Z, method="simultaneous")
    for s in (conv, sim):
        check_basic(s)
        for w, z in zip(MODES_W, MODES_Z):
            assert s.residual_vibration(w, z) <= 1e-9
            if kind != "zv":
                assert abs(slope(s, w, z)) < 1e-6
    assert sim.duration < conv.duration
    assert sim.n_impulses < conv.n_impulses
    assert conv.design["method"] == "convolve" and sim.design["method"] == "simultaneous"
    assert isinstance(conv.insensitivity(), np.ndarray) and conv.insensitivity().shape == (2,)


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd"])
@pytest.mark.parametrize("zeta", [0.0, 0.3])
def test_simultaneous_optimiser_rediscovers_single_mode_closed_form(kind, zeta):
    """With one mode the minimum-duration LP/NLP design is the closed-form ZV/ZVD/ZVDD."""
    closed = input_shaper(kind, omega=2.0, zeta=zeta)
    sim = input_shaper(kind, omega=[2.0], zeta=zeta, method="simultaneous")
    np.testing.assert_allclose(sim.times, closed.times, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(sim.amplitudes, closed.amplitudes, atol=1e-6)


def test_simultaneous_si_covers_every_band():
    ins = 0.3
    s = input_shaper("si", omega=MODES_W, zeta=MODES_Z, insensitivity=ins,
                     method="simultaneous")
    check_basic(s)
    for w, z in zip(MODES_W, MODES_Z):
        band = dense(w * (1 - ins / 2), w * (1 + ins / 2), 4001)
        assert np.max(s.residual_vibration(band, z)) <= VTOL * (1 + 1e-9)


def test_convolve_multiplies_vibration_and_merges_impulses():
    a = input_shaper("zv", omega=3.0, zeta=0.1)
    b = input_shaper("ei", omega=8.0, zeta=0.05)
    c = convolve(a, b)
    check_basic(c)
    w = np.linspace(0.1, 20.0, 500)
    for z in (0.0, 0.05, 0.1):
        np.testing.assert_allclose(c.residual_vibration(w, z),
                                   a.residual_vibration(w, z) * b.residual_vibration(w, z),
                                   atol=1e-13)
    assert c.duration == pytest.approx(a.duration + b.duration, rel=1e-14)
    # ZV * ZV = ZVD: the two middle impulses coincide and are merged
    zv = input_shaper("zv", omega=3.0, zeta=0.1)
    zvd = input_shaper("zvd", omega=3.0, zeta=0.1)
    zz = convolve(zv, zv)
    assert zz.n_impulses == 3
    np.testing.assert_allclose(zz.times, zvd.times, rtol=1e-12)
    np.testing.assert_allclose(zz.amplitudes, zvd.amplitudes, rtol=1e-12)
    assert zz.kind == "zv*zv"
    assert zz.design["omega"] == 3.0


# ------------------------------------------------------------------------------------------
# applying a shaper
# ------------------------------------------------------------------------------------------
def test_shaped_step_is_a_staircase_reaching_the_step_after_duration():
    """Exact-shift path: impulse delays are multiples of dt."""
    s = input_shaper("zvd", omega=TWO_PI, zeta=0.0)  # impulses at 0, 0.5, 1.0 s
    dt = 1e-3
    t = np.arange(0.0, 3.0, dt)
    t_step = 0.2
    r = np.where(t >= t_step - 1e-12, 1.0, 0.0)
    y = s.shape(t, r)
    levels = np.cumsum(s.amplitudes)
    for k, (ti, level) in enumerate(zip(s.times, levels)):
        nxt = s.times[k + 1] if k + 1 < s.n_impulses else t[-1] - t_step + dt
        seg = (t >= t_step + ti - 1e-9) & (t < t_step + nxt - 1e-9)
        np.testing.assert_allclose(y[seg], level, atol=1e-15)
    assert np.all(y[t < t_step - 1e-9] == 0.0)
    done = t >= t_step + s.duration - 1e-9
    np.testing.assert_allclose(y[done], 1.0, atol=1e-15)
    assert y[~done].max() < 1.0


def test_shaped_step_with_fractional_delays():
    """Interpolation path (damped EI times are not on the grid)."""
    s = input_shaper("ei", omega=5.3, zeta=0.07)
    dt = 2e-3
    t = np.arange(0.0, 4.0, dt)
    t_step = 0.1
    r = np.where(t >= t_step - 1e-12, 1.0, 0.0)
    y = s.shape(t, r)
    assert np.all(np.diff(y) >= -1e-15), "positive shaper: monotone staircase"
    np.testing.assert_allclose(y[t >= t_step + s.duration + dt], 1.0, atol=1e-14)
    assert np.all(y[t < t_step - dt] == 0.0)
    levels = np.cumsum(s.amplitudes)
    for k in range(s.n_impulses - 1):  # mid-plateau values
        tm = t_step + 0.5 * (s.times[k] + s.times[k + 1])
        assert y[np.argmin(abs(t - tm))] == pytest.approx(levels[k], abs=1e-14)
    # the reference before t[0] defaults to r[0]; r0 overrides it
    ones = np.ones_like(t)
    np.testing.assert_allclose(s.shape(t, ones), 1.0, atol=1e-15)
    y0 = s.shape(t, ones, r0=0.0)
    assert y0[0] == pytest.approx(s.amplitudes[0])


def test_running_state_reproduces_batch_shaping():
    rng = np.random.default_rng(1)
    s = input_shaper("zvdd", omega=9.0, zeta=0.03)
    t_uni = np.arange(0.0, 5.0, 0.01)
    t_non = np.sort(rng.uniform(0.0, 5.0, 400))
    for t in (t_uni, t_non):
        r = np.column_stack([np.sin(1.7 * t) + 0.2 * rng.standard_normal(t.size),
                             np.cos(0.3 * t)])
        batch = s.shape(t, r, r0=[0.5, -1.0])
        state = s.start(r0=[0.5, -1.0])
        assert isinstance(state, ShaperState)
        online = []
        for tk, rk in zip(t, r):
            step = s.step(state, tk, rk)
            online.append(step.r)
            state = step.state
        np.testing.assert_allclose(np.array(online), batch, atol=1e-12)
        # the buffer holds the last sample at or before t - t_N and the later ones, no more
        assert state.times[0] <= t[-1] - s.duration < state.times[1]
    # the shaper itself is untouched and immutable
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.kind = "x"  # type: ignore[misc]
    with pytest.raises(ValueError):
        s.times[0] = 1.0
    with pytest.raises(TypeError):
        s.design["omega"] = 1.0  # type: ignore[index]


def test_running_state_rejects_time_going_backwards():
    s = input_shaper("zv", omega=1.0)
    state = s.step(s.start(0.0), 0.0, 1.0).state
    with pytest.raises(ParameterError, match="t must increase"):
        s.step(state, 0.0, 1.0)


# ------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("omega", [0.0, -1.0, float("nan"), float("inf"), "fast", []])
def test_bad_omega(omega):
    with pytest.raises(ParameterError, match="omega"):
        input_shaper("zv", omega=omega)


@pytest.mark.parametrize("zeta", [1.0, 1.5, -0.1, float("nan")])
def test_bad_zeta(zeta):
    with pytest.raises(ParameterError, match=r"zeta must be a damping ratio in \[0, 1\)|zeta must be finite"):
        input_shaper("zvd", omega=1.0, zeta=zeta)


def test_unknown_kind_suggests():
    with pytest.raises(ParameterError, match=r"did you mean 'zv'") as exc:
        input_shaper("zvv", omega=1.0)
    assert "Valid kinds" in str(exc.value)
    with pytest.raises(ParameterError, match=r"did you mean 'ei2'"):
        input_shaper("e12", omega=1.0)
    with pytest.raises(ParameterError, match="kind must be a string"):
        input_shaper(3, omega=1.0)  # type: ignore[arg-type]


def test_unknown_option_names_it_and_lists_valid_ones():
    with pytest.raises(ParameterError, match=r"unknown option 'vtol'.*'zv'.*'method'"):
        input_shaper("zv", omega=1.0, vtol=0.05)
    with pytest.raises(ParameterError, match=r"'vtoll'.*did you mean 'vtol'.*'vtol', 'method'"):
        input_shaper("ei", omega=1.0, vtoll=0.05)


def test_other_bad_input():
    with pytest.raises(ParameterError, match="vtol"):
        input_shaper("ei", omega=1.0, vtol=0.0)
    with pytest.raises(ParameterError, match="method"):
        input_shaper("zv", omega=[1.0, 2.0], method="parallel")
    with pytest.raises(ParameterError, match="one damping ratio per mode"):
        input_shaper("zv", omega=[1.0, 2.0], zeta=[0.1, 0.2, 0.3])
    with pytest.raises(ParameterError, match="exactly one of band"):
        input_shaper("si", omega=1.0)
    with pytest.raises(ParameterError, match="omega_lo < omega < omega_hi"):
        input_shaper("si", omega=1.0, band=(1.2, 1.5))
    with pytest.raises(ParameterError, match="insensitivity"):
        input_shaper("si", omega=1.0, insensitivity=-0.2)
    s = input_shaper("zv", omega=1.0)
    with pytest.raises(ParameterError, match="omega"):
        s.residual_vibration(-1.0)
    with pytest.raises(ParameterError, match="zeta"):
        s.residual_vibration(1.0, 1.0)
    with pytest.raises(ParameterError, match="strictly increasing"):
        s.shape([0.0, 0.2, 0.1], [1.0, 1.0, 1.0])
    with pytest.raises(ParameterError, match="sum to 1"):
        InputShaper([0.0, 1.0], [0.5, 0.6])
    with pytest.raises(ParameterError, match="strictly ascending"):
        InputShaper([0.0, 1.0, 0.5], [0.2, 0.3, 0.5])
    with pytest.raises(ParameterError, match=r"times\[0\] must be 0"):
        InputShaper([0.1, 1.0], [0.5, 0.5])
    assert issubclass(ParameterError, ValueError)


# ------------------------------------------------------------------------------------------
# plotting
# ------------------------------------------------------------------------------------------
def test_plot_sensitivity_returns_figure_without_showing(monkeypatch):
    import matplotlib
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    from flexctrl.controllers.shaping_plots import plot_sensitivity

    assert matplotlib.get_backend().lower() == "agg"

    def no_show(*args, **kwargs):  # pragma: no cover - must not be called
        raise AssertionError("plt.show() called")

    monkeypatch.setattr(plt, "show", no_show)
    shapers = [input_shaper(k, omega=4.0) for k in ("zv", "zvd", "ei")]
    fig = plot_sensitivity(shapers, omega_range=(0.0, 2.0), vtol=0.05)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    lines = ax.get_lines()
    assert len(lines) == 4  # three curves and the tolerance line
    x, y = lines[1].get_data()
    np.testing.assert_allclose(y, 100 * shapers[1].residual_vibration(4.0 * x), atol=1e-12)

    fig2, ax2 = plt.subplots()
    out = plot_sensitivity({"ZV": shapers[0]}, omega_range=(0.0, 10.0), normalize=False,
                           ax=ax2)
    assert out is fig2
    assert ax2.get_lines()[0].get_label() == "ZV"
    plt.close(fig2)
    with pytest.raises(ParameterError, match="omega_range"):
        plot_sensitivity(shapers, omega_range=(2.0, 1.0))
