"""The shaper as a pure pre-filter, its bounded caches, and simultaneous designs of heavily damped modes (issue 13).

References are independent of the code under test: the shaped ramp of a ZV shaper in closed form,
and the ZV/ZVD/ZVDD closed forms of Singer & Seering (1990) written out here (binomial amplitudes
in K = exp(-zeta pi / sqrt(1 - zeta^2)), impulses half a damped period apart).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexctrl.controllers.shaping import (ShaperState, ShaperStep, clear_shaper_caches,
                                          input_shaper)
from flexctrl.controllers.shaping import band, ei, simultaneous
from flexctrl.errors import ParameterError


def _run(shaper, state, ts, rs):
    out = []
    for t, r in zip(ts, rs):
        step = shaper.step(state, t, r)
        assert isinstance(step, ShaperStep)
        out.append(step.r)
        state = step.state
    return np.array(out), state


# ------------------------------------------------------------------------------------------
# the pure step
# ------------------------------------------------------------------------------------------
def test_step_shapes_a_ramp_like_the_closed_form():
    # undamped ZV at omega = pi rad/s: impulses 1/2 at t = 0 and t = pi/omega = 1 s, so a ramp
    # r(t) = t (rest value 0 before t = 0) becomes y(t) = t/2 + max(t - 1, 0)/2
    zv = input_shaper("zv", omega=math.pi)
    ts = np.arange(0.0, 3.0, 0.1)
    y, _ = _run(zv, zv.start(0.0), ts, ts)
    np.testing.assert_allclose(y, 0.5 * ts + 0.5 * np.maximum(ts - 1.0, 0.0), atol=1e-12)


def test_step_is_pure_and_a_state_can_branch():
    s = input_shaper("zvd", omega=7.0, zeta=0.05)
    ts = np.linspace(0.0, 1.5, 151)
    _, state = _run(s, s.start(0.0), ts[:100], np.sin(ts[:100]))
    times, values = state.times.copy(), state.values.copy()
    a1 = s.step(state, ts[100], 1.0)
    a2 = s.step(state, ts[100], 1.0)
    b = s.step(state, ts[100], -3.0)
    assert a1.r == a2.r and a1.r != b.r
    # the state stepped from is untouched, and the branches do not see each other
    np.testing.assert_array_equal(state.times, times)
    np.testing.assert_array_equal(state.values, values)
    assert a1.state.values[-1] == 1.0 and b.state.values[-1] == -3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.r0 = None  # type: ignore[misc]
    with pytest.raises(ValueError):
        state.times[0] = 0.0
    with pytest.raises(ValueError):
        a1.state.values[-1] = 0.0


def test_start_before_any_sample_and_bad_steps():
    s = input_shaper("zv", omega=2.0)
    state = s.start()
    assert isinstance(state, ShaperState) and state.time is None and state.r0 is None
    first = s.step(state, 0.0, [1.0, 2.0])
    # no rest value given: the first sample's value is used before it, so y = r
    np.testing.assert_allclose(first.r, [1.0, 2.0], atol=1e-15)
    assert first.state.time == 0.0
    with pytest.raises(ParameterError, match="shape of the earlier samples"):
        s.step(first.state, 0.1, 1.0)
    with pytest.raises(ParameterError, match="state must be the ShaperState"):
        s.step(None, 0.0, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="r0 must be finite"):
        s.start(float("nan"))


# ------------------------------------------------------------------------------------------
# bounded caches
# ------------------------------------------------------------------------------------------
def test_caches_are_bounded_and_clearing_changes_nothing_but_time():
    assert ei._ei_branch.cache_info().maxsize == ei.EI_BRANCHES_CACHED
    assert band._cached_band_design.cache_info().maxsize == band.BAND_DESIGNS_CACHED
    clear_shaper_caches()
    assert ei._ei_branch.cache_info().currsize == 0
    assert band._cached_band_design.cache_info().currsize == 0
    fresh = input_shaper("si", omega=3.0, zeta=0.02, insensitivity=0.4)
    assert band._cached_band_design.cache_info().currsize == 1
    cached = input_shaper("si", omega=3.0, zeta=0.02, insensitivity=0.4)
    np.testing.assert_array_equal(cached.times, fresh.times)
    np.testing.assert_array_equal(cached.amplitudes, fresh.amplitudes)
    # more (kind, vtol) branches than the cache holds: the oldest are dropped
    for i in range(ei.EI_BRANCHES_CACHED + 3):
        input_shaper("ei", omega=1.0, vtol=0.01 + 0.001 * i)
    assert ei._ei_branch.cache_info().currsize == ei.EI_BRANCHES_CACHED
    clear_shaper_caches()


def test_an_ei_branch_keeps_at_most_its_bound_and_its_undamped_root(monkeypatch):
    clear_shaper_caches()
    reference = input_shaper("ei", omega=2.0, zeta=0.3)
    clear_shaper_caches()
    monkeypatch.setattr(ei, "EI_BRANCH_POINTS", 4)
    for z in np.linspace(0.02, 0.4, 12):
        input_shaper("ei", omega=2.0, zeta=float(z))
    points = ei._ei_branch("ei", 0.05)._points
    assert len(points) <= 4 and points[0][0] == 0.0
    again = input_shaper("ei", omega=2.0, zeta=0.3)
    np.testing.assert_allclose(again.times, reference.times, rtol=1e-9)
    np.testing.assert_allclose(again.amplitudes, reference.amplitudes, atol=1e-9)
    clear_shaper_caches()


# ------------------------------------------------------------------------------------------
# simultaneous designs of heavily damped modes
# ------------------------------------------------------------------------------------------
def _closed_form(n: int, omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    k = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
    amps = np.array([math.comb(n, i) * k**i for i in range(n + 1)])
    return np.arange(n + 1) * math.pi / (omega * math.sqrt(1.0 - zeta * zeta)), amps / amps.sum()


@pytest.mark.parametrize("kind,n", [("zv", 1), ("zvd", 2), ("zvdd", 3)])
@pytest.mark.parametrize("zeta", [0.8, 0.9, 0.99])
def test_simultaneous_design_of_one_heavily_damped_mode_is_the_closed_form(kind, n, zeta):
    times, amps = _closed_form(n, 2.0, zeta)
    sim = input_shaper(kind, omega=[2.0], zeta=zeta, method="simultaneous")
    np.testing.assert_allclose(sim.times, times, rtol=1e-6, atol=1e-9)
    # amplitudes down to e^-66 (ZVDD at 0.99): each to a relative 1e-6
    np.testing.assert_allclose(sim.amplitudes, amps, rtol=1e-6, atol=0.0)


def test_simultaneous_modes_of_very_different_decay_are_refused_with_the_remedy():
    w, z = [1.0, 2.3], [0.99, 0.0]
    with pytest.raises(ParameterError, match=r"spread D = .* above the 18 .*method='convolve'"):
        input_shaper("zvdd", omega=w, zeta=z, method="simultaneous")
    conv = input_shaper("zvdd", omega=w, zeta=z)
    assert max(conv.residual_vibration(wi, zi) for wi, zi in zip(w, z)) <= 1e-9
    # within the bound a heavily damped mode beside an undamped one is designed, and shorter
    inside = input_shaper("zvd", omega=w, zeta=[0.95, 0.0], method="simultaneous")
    assert max(inside.residual_vibration(wi, zi) for wi, zi in zip(w, [0.95, 0.0])) <= 1e-9
    assert inside.duration < inside.design["convolved_duration"]
    assert simultaneous.MAX_DECAY_SPREAD == 18.0
