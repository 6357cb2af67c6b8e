"""Sanity checks of the independent mpmath reference (tests/reference/mp_reference.py).

These tests exercise only the reference itself (no flexctrl import): closed-form
classical cases, the K -> inf limit, the (K, Lambda) <-> (1/Lambda, 1/K) duality,
boundary conditions / normalisation / orthogonality of the mode shapes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from mpmath import mp

sys.path.insert(0, str(Path(__file__).resolve().parent / "reference"))
from mp_reference import (  # noqa: E402
    mp_determinant,
    mp_mode_shape,
    mp_wave_numbers,
)

DPS = 30
TABLE = Path(__file__).resolve().parent / "reference" / "wave_numbers_mp.json"
TINY = mp.mpf(10) ** -27  # relative agreement demanded of 30-digit roots


@pytest.fixture(autouse=True)
def _high_precision():
    """Do the tests' own arithmetic (differences, 1/L, ...) at 50 digits."""
    with mp.workdps(50):
        yield


# --------------------------------------------------------------------------- roots

def test_clamped_free_known_values():
    r = mp_wave_numbers("inf", 0, 0, 0, 3, dps=DPS)
    known = ["1.87510406871196", "4.69409113297417", "7.85475743823761"]
    assert len(r) == 3
    for x, k in zip(r, known):
        assert abs(x - mp.mpf(k)) < 1e-13


def test_clamped_free_closed_form_25_digits():
    # independent closed form: 1 + cos(a) cosh(a) = 0
    r = mp_wave_numbers(float("inf"), 0, 0, 0, 6, dps=DPS)
    for x in r:
        exact = mp.findroot(lambda a: 1 / mp.cosh(a) + mp.cos(a), x)
        assert abs(x - exact) / exact < TINY


def test_pinned_free_known_values_and_closed_form():
    r = mp_wave_numbers(0, 0, 0, 0, 6, dps=DPS)
    assert r[0] == 0
    known = ["3.92660231204792", "7.06858274562873"]
    for x, k in zip(r[1:], known):
        assert abs(x - mp.mpf(k)) < 1e-13
    # independent closed form: tan(a) = tanh(a)
    for x in r[1:]:
        exact = mp.findroot(lambda a: mp.sin(a) - mp.cos(a) * mp.tanh(a), x)
        assert abs(x - exact) / exact < TINY


def test_inf_spellings_agree():
    a = mp_wave_numbers("inf", 1, 0.5, 0.2, 2, dps=DPS)
    b = mp_wave_numbers(float("inf"), 1, 0.5, 0.2, 2, dps=DPS)
    c = mp_wave_numbers(mp.inf, 1, 0.5, 0.2, 2, dps=DPS)
    assert a == b == c


def test_float_parameters_are_decimal():
    # 3.76 (float) means the decimal 3.76, not the binary double nearest to it
    a = mp_wave_numbers(1, 3.76, 0.96, 1.149, 3, dps=DPS)
    b = mp_wave_numbers(1, "3.76", "0.96", "1.149", 3, dps=DPS)
    assert a == b


def test_large_K_close_to_clamped():
    for body in [(0, 0, 0), (3.76, 0.96, 1.149)]:
        clamped = mp_wave_numbers("inf", *body, 3, dps=DPS)
        stiff = mp_wave_numbers(1e8, *body, 3, dps=DPS)
        for s, c in zip(stiff, clamped):
            assert s < c  # a softer base lowers every wave number
            assert (c - s) / c < 1e-6


def test_roots_increase_with_K():
    prev = None
    for K in [0, 1e-3, 1, 1e3, "inf"]:
        r = mp_wave_numbers(K, 1, 0.1, 0.1, 3, dps=20)
        if prev is not None:
            assert all(x > p for x, p in zip(r, prev))
        prev = r


@pytest.mark.parametrize("K, L", [(3, "0.25"), ("0.05", 40)])
def test_duality_K_Lambda(K, L):
    # with Gamma = mu = 0, X -> 1 - X, Phi -> Phi'' maps (K, Lambda) to (1/Lambda, 1/K)
    K, L = mp.mpf(K), mp.mpf(L)
    a = mp_wave_numbers(K, L, 0, 0, 5, dps=DPS)
    b = mp_wave_numbers(1 / L, 1 / K, 0, 0, 5, dps=DPS)
    for x, y in zip(a, b):
        assert abs(x - y) / x < TINY


def test_precision_convergence():
    args = (1, 3.76, 0.96, 1.149, 5)
    a = mp_wave_numbers(*args, dps=30)
    b = mp_wave_numbers(*args, dps=45, scan_step=0.011)
    for x, y in zip(a, b):
        assert abs(x - y) / y < TINY


def test_determinant_tiny_at_roots_and_bounded():
    body = (100, 0.5, 5)
    r = mp_wave_numbers(10, *body, 12, dps=DPS)
    assert all(b - a > 0.5 for a, b in zip(r, r[1:]))
    with mp.workdps(DPS):
        for x in r:
            assert abs(mp_determinant(x, 10, *body)) < mp.mpf(10) ** -25
        for K in [0, 10, "inf"]:
            vals = [abs(mp_determinant(mp.mpf(k) * 3 / 4, K, *body)) for k in range(1, 220)]
            assert max(vals) < 10


def test_small_K_first_root_rayleigh_bound():
    # alpha_1^4 <= K / (1/3 + Lambda + Gamma + 2 mu) (rigid trial function), and
    # close to it for a weak spring
    K, body = mp.mpf("1e-3"), (100, 100, 0)
    a1 = mp_wave_numbers(K, *body, 2, dps=DPS)[0]
    bound = (K / (mp.mpf(1) / 3 + 200)) ** 0.25
    assert a1 < bound
    assert (bound - a1) / bound < 1e-3


# --------------------------------------------------------------------------- modes

def _bc_residuals(alpha, K, L, G, m, shape):
    """Residuals of the four boundary conditions, tip ones divided by 1 + alpha^4."""
    phi, d1, d2, d3 = shape
    L, G, m = mp.mpf(L), mp.mpf(G), mp.mpf(m)
    a4 = alpha ** 4
    res = [phi(0)]
    if K == "inf":
        res.append(d1(0))
    else:
        res.append(d2(0) - mp.mpf(K) * d1(0))
    res.append((d2(1) - a4 * (G * d1(1) + m * phi(1))) / (1 + a4))
    res.append((d3(1) + a4 * (L * phi(1) + m * d1(1))) / (1 + a4))
    return res


MODE_CASES = [
    ("inf", 0, 0, 0),
    (0, 0, 0, 0),
    (1, "3.76", "0.96", "1.149"),
    ("1e8", "3.76", "0.96", "1.149"),
    ("1e-3", 100, 100, 0),
    (10, 2, 100, 10),
]


@pytest.mark.parametrize("case", MODE_CASES)
def test_mode_shapes_boundary_conditions(case):
    K, L, G, m = case
    roots = mp_wave_numbers(K, L, G, m, 4, dps=40)
    x0, h = mp.mpf("0.37"), mp.mpf("1e-12")
    for n in [0, 1, 3]:
        alpha = roots[n]
        shape = mp_mode_shape(alpha, K, L, G, m, dps=40)
        for r in _bc_residuals(alpha, K, L, G, m, shape):
            assert abs(r) < 1e-20, (n, r)
        phi, d1, d2, d3 = shape
        assert d1(0) + d2(0) > 0  # sign convention
        # derivatives consistent with each other, and Phi'''' = alpha^4 Phi
        for f, df in [(phi, d1), (d1, d2), (d2, d3)]:
            fd = (f(x0 + h) - f(x0 - h)) / (2 * h)
            assert abs(fd - df(x0)) < 1e-18 * (1 + alpha ** 6)
        d4 = (d3(x0 + h) - d3(x0 - h)) / (2 * h)
        assert abs(d4 - alpha ** 4 * phi(x0)) < 1e-18 * (1 + alpha ** 6)


@pytest.mark.parametrize("case", [("inf", 0, 0, 0), ("1e8", 100, 100, 0), (0, 2, 100, 10)])
def test_high_mode_boundary_conditions(case):
    # alpha ~ 150: the cos/cosh basis cancels by ~65 digits here, which checks the
    # guard-digit bookkeeping of the determinant and of the mode shape.  Locate one
    # root near 48 pi directly (sign change of the determinant on a short window).
    K, L, G, m = case
    with mp.workdps(DPS):
        xs = [mp.mpf(150) + mp.mpf(k) / 20 for k in range(80)]
        fs = [mp_determinant(x, K, L, G, m) for x in xs]
        k = next(k for k in range(79) if fs[k] * fs[k + 1] < 0)
        alpha = mp.findroot(lambda x: mp_determinant(x, K, L, G, m), (xs[k], xs[k + 1]),
                            solver="anderson")
    shape = mp_mode_shape(alpha, K, L, G, m, dps=40)
    for r in _bc_residuals(alpha, K, L, G, m, shape):
        assert abs(r) < 1e-20, r
    assert shape.dphi(0) + shape.d2phi(0) > 0
    for x in ["0", "0.3", "0.5", "0.9", "1"]:
        assert abs(shape.phi(x)) < 10


def test_rigid_mode():
    phi, d1, d2, d3 = mp_mode_shape(0, 0, "3.76", "0.96", "1.149")
    k = 1 / mp.sqrt(mp.mpf(1) / 3 + mp.mpf("3.76") + mp.mpf("0.96") + 2 * mp.mpf("1.149"))
    assert abs(phi(mp.mpf("0.5")) - k / 2) < 1e-35
    assert abs(d1(0) - k) < 1e-35 and d2(0) == 0 and d3(1) == 0
    with pytest.raises(ValueError):
        mp_mode_shape(0, 1, 0, 0, 0)


@pytest.mark.parametrize("case", [(1, "3.76", "0.96", "1.149"), (0, 2, 100, 10)])
def test_mode_normalisation_orthogonality_energy(case):
    # independent of the closed-form integral used inside mp_mode_shape: mp.quad
    K, L, G, m = case
    L, G, m = mp.mpf(L), mp.mpf(G), mp.mpf(m)
    with mp.workdps(25):
        roots = mp_wave_numbers(K, L, G, m, 3, dps=25)
        shapes = [mp_mode_shape(a, K, L, G, m, dps=25) for a in roots]
        nodes = [0, 0.25, 0.5, 0.75, 1]

        def mass(s, t):
            integral = mp.quad(lambda x: s.phi(x) * t.phi(x), nodes)
            return (integral + L * s.phi(1) * t.phi(1) + G * s.dphi(1) * t.dphi(1)
                    + m * (s.phi(1) * t.dphi(1) + s.dphi(1) * t.phi(1)))

        def stiff(s, t):
            integral = mp.quad(lambda x: s.d2phi(x) * t.d2phi(x), nodes)
            base = 0 if K == "inf" else mp.mpf(K) * s.dphi(0) * t.dphi(0)
            return integral + base

        for i, s in enumerate(shapes):
            assert abs(mass(s, s) - 1) < 1e-20
            assert abs(stiff(s, s) - roots[i] ** 4) < 1e-20 * (1 + roots[i] ** 4)
            for t in shapes[i + 1:]:
                assert abs(mass(s, t)) < 1e-20


def test_inadmissible_body_rejected_or_handled():
    # Lambda*Gamma < mu^2: real roots still exist, but the modal "mass" of some mode
    # may be non-positive; mp_mode_shape must then raise instead of returning garbage.
    body = ("3.76", "0.96", 3)
    r = mp_wave_numbers(100, *body, 4, dps=DPS)
    assert all(b > a for a, b in zip(r, r[1:]))
    for a in r:
        try:
            shape = mp_mode_shape(a, 100, *body)
        except ValueError:
            continue
        assert all(abs(x) < 1e-20 for x in _bc_residuals(a, 100, *body, shape))


# --------------------------------------------------------------------------- table

@pytest.mark.skipif(not TABLE.exists(), reason="wave_numbers_mp.json not generated")
def test_table_spot_check():
    doc = json.loads(TABLE.read_text())
    assert doc["significant_digits"] == 25
    by_key = {(str(c["K"]), c["Lambda"], c["Gamma"], c["mu"]): c for c in doc["cases"]}
    c = by_key[("inf", 0, 0, 0)]
    assert len(c["wave_numbers"]) == 50
    assert c["wave_numbers"][0].startswith("1.875104068711961166445")
    c = by_key[("0", 0, 0, 0)]
    assert c["wave_numbers"][0] == "0"
    assert c["wave_numbers"][1].startswith("3.926602312047918")
    for c in doc["cases"]:
        vals = [mp.mpf(s) for s in c["wave_numbers"]]
        assert len(vals) == c["n_modes"]
        assert all(b > a for a, b in zip(vals, vals[1:]))
    # a re-computation of one tip-body set agrees to the 25 digits written
    c = by_key[("1", 3.76, 0.96, 1.149)]
    r = mp_wave_numbers(1, 3.76, 0.96, 1.149, 5, dps=DPS)
    for s, x in zip(c["wave_numbers"], r):
        assert abs(mp.mpf(s) - x) / x < mp.mpf(10) ** -24
    assert sum(1 for c in doc["cases"] if not c["admissible"]) == 3
