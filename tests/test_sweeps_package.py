"""Issue 13 (robustness/sweeps package): JSON encoding, failed samples, failed margins, the Wilson
interval, BLAS thread limits, the closed-loop matrix, and delay in the uncertainty analyses.

References are independent of the code under test: the Wilson score interval written out here
from its textbook formula; one step of plant and controller simulated by hand against the
closed-loop matrix; thread counts read back through ``threadpoolctl.threadpool_info``; the delayed
loop's poles from python-control's ``closed_loop(...).poles()`` on the arm rebuilt at the
parameters (``coupled_model``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import stat

import numpy as np
import pytest
import threadpoolctl

from arms import baseline_lqg, baseline_pd, two_link_arm
from flexctrl.controllers.pd import joint_pd
from flexctrl.jsonio import canonical_dumps, compact_dumps, to_jsonable
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness import TruthPlants, closed_loop
from flexctrl.robustness.closed_loop import closed_loop_matrix, delay_augmented
from flexctrl.robustness.results import SweepResult, read_results, wilson_interval
from flexctrl.robustness.sweeps import blas_threads, clear_caches, sweep_1d
from flexctrl.robustness.sweeps.spec import picklable_controller
from flexctrl.robustness.uncertain_analysis import least_damping_all_poles, worst_case
from flexctrl.robustness.uncertainty import Uncertainty, with_parameters

DT = 0.002
N_TRUTH = 3


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def pd():
    return baseline_pd(dt=DT)


@pytest.fixture(scope="module")
def lqg_ctl(arm):
    return baseline_lqg(arm, integral=False, dt=DT)


# ------------------------------------------------------------------------------------------
# jsonio
# ------------------------------------------------------------------------------------------


def test_to_jsonable_numbers_arrays_and_non_finite():
    value = {1: np.float64(0.5), "a": np.arange(3, dtype=np.int32), "b": (np.bool_(True), None, "s"),
             "nan": math.nan, "inf": np.inf, "minf": -math.inf, "c": 1.5 - 2j, "m": np.array([[1.0, np.nan]])}
    out = to_jsonable(value)
    assert out == {"1": 0.5, "a": [0, 1, 2], "b": [True, None, "s"], "nan": None, "inf": "inf", "minf": "-inf",
                   "c": [1.5, -2.0], "m": [[1.0, None]]}
    assert type(out["a"][0]) is int and type(out["b"][0]) is bool and type(out["1"]) is float
    json.dumps(out, allow_nan=False)  # strict JSON: no NaN / Infinity tokens left
    with pytest.raises(TypeError, match="object"):
        to_jsonable({"x": object()})


def test_to_jsonable_default_hook_is_asked_first_and_recursed():
    @dataclasses.dataclass
    class P:
        x: float

    out = to_jsonable([P(math.inf), 2], default=lambda o: {"P": o.x} if isinstance(o, P) else NotImplemented)
    assert out == [{"P": "inf"}, 2]


def test_canonical_dumps_is_order_free_compact_and_round_trips_non_finite():
    a = {"b": [1.0, math.nan], "a": {"y": math.inf, "x": 0.1}}
    b = {"a": {"x": 0.1, "y": math.inf}, "b": [1.0, math.nan]}
    assert canonical_dumps(a) == canonical_dumps(b) == '{"a":{"x":0.1,"y":Infinity},"b":[1.0,NaN]}'
    assert canonical_dumps(json.loads(compact_dumps(a))) == canonical_dumps(a)  # what row checksums rely on
    assert compact_dumps(a).startswith('{"b"')  # compact keeps insertion order


# ------------------------------------------------------------------------------------------
# Wilson interval: scipy's equals the textbook score interval (the formula the code used before)
# ------------------------------------------------------------------------------------------


def _wilson_textbook(k, n, z=1.959963984540054):
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, c - h), min(1.0, c + h)


@pytest.mark.parametrize("k, n", [(0, 1), (1, 1), (0, 10), (1, 10), (5, 10), (10, 10), (37, 40), (499, 1000)])
def test_wilson_interval_equals_the_score_formula(k, n):
    lo, hi = wilson_interval(k, n)
    ref = _wilson_textbook(k, n)
    assert lo == pytest.approx(ref[0], rel=1e-12, abs=1e-15)
    assert hi == pytest.approx(ref[1], rel=1e-12, abs=1e-15)


def test_wilson_interval_of_no_samples_is_nan():
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


# ------------------------------------------------------------------------------------------
# BLAS threads through threadpoolctl
# ------------------------------------------------------------------------------------------


def _blas_threads_now():
    return sorted({p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"})


def test_blas_threads_limits_and_restores_nested_and_overlapping():
    if not _blas_threads_now():
        pytest.skip("no BLAS library threadpoolctl can control")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        assert _blas_threads_now() == [2]
        with blas_threads(1):
            assert _blas_threads_now() == [1]
            with blas_threads(1):
                pass
            assert _blas_threads_now() == [1]  # the inner block does not restore early
        assert _blas_threads_now() == [2]
        # overlapping blocks (what two threads of a process do): A opens, B opens, A closes, B closes
        a, b = blas_threads(1), blas_threads(1)
        a.__enter__()
        b.__enter__()
        a.__exit__(None, None, None)
        assert _blas_threads_now() == [1]  # B is still inside
        b.__exit__(None, None, None)
        assert _blas_threads_now() == [2]  # the setting from before the first block
    with pytest.raises(ValueError, match="n >= 1"):
        with blas_threads(0):
            pass


# ------------------------------------------------------------------------------------------
# The closed-loop matrix: one step of plant and controller, by hand
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0, 2])
def test_closed_loop_matrix_is_one_step_of_plant_and_controller(arm, lqg_ctl, delay):
    plants = TruthPlants(arm, [0.0, 0.0], n_modes=N_TRUTH)
    Ad, Bd, C = plants.discrete({0: 150.0}, DT)
    Cs = C[[plants.output_names.index(s) for s in lqg_ctl.sensors]]
    c = lqg_ctl
    ny, m = Cs.shape[0], Bd.shape[1]
    rng = np.random.default_rng(3)
    x, xc = rng.standard_normal(Ad.shape[0]), rng.standard_normal(c.Ac.shape[0])
    buffers = [rng.standard_normal(m) for _ in range(delay)]  # b_1 (newest) ... b_d (oldest)
    # by hand: the controller reads y, computes u; the plant gets the command computed d samples ago
    y = Cs @ x
    u = c.Cc @ xc + c.Dc[:, :ny] @ y
    applied = buffers[-1] if delay else u
    x_next = Ad @ x + Bd @ applied
    xc_next = c.Ac @ xc + c.Bc[:, :ny] @ y
    b_next = [u] + buffers[:-1] if delay else []
    A = closed_loop_matrix(c, Ad, Bd, Cs, delay=delay)
    assert A.flags.f_contiguous  # ready for LAPACK without a copy
    got = A @ np.concatenate([x, *buffers, xc])
    want = np.concatenate([x_next, *b_next, xc_next])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


# ------------------------------------------------------------------------------------------
# Failed samples: a row with status "failed", the sweep goes on
# ------------------------------------------------------------------------------------------


def test_overflowing_controller_gives_failed_rows_not_a_crash(arm, tmp_path, capfd):
    huge = joint_pd([1e308, 1e308], [2.5, 0.1], dt=DT, n_joints=2)
    path = tmp_path / "huge.jsonl"
    r = sweep_1d(huge, arm, joint=0, stiffness_range=(100.0, 400.0), n_points=4, n_modes_truth=N_TRUTH,
                 margins=False, quiet=True, interval=False, results=path)
    assert r.n_samples == 4 and r.failed.all()
    for row in r.rows:
        assert row["status"] == "failed" and "non-finite" in row["reason"] and "spectral_radius" not in row
    s = r.summary()
    assert s["n_failed"] == 4 and s["n_stable"] == 0 and math.isnan(s["fraction_stable"])
    assert "illegal value" not in capfd.readouterr().err  # LAPACK never saw the overflowed matrix
    head, rows = read_results(path)  # written with checksums, read back
    assert [r_["status"] for r_ in rows] == ["failed"] * 4
    again = sweep_1d(huge, arm, joint=0, stiffness_range=(100.0, 400.0), n_points=4, n_modes_truth=N_TRUTH,
                     margins=False, quiet=True, interval=False, results=path)
    assert again.n_computed == 0 and again.rows == r.rows  # failed rows resume like any other


def _poison_above(monkeypatch, threshold):
    """Truth plants whose ZOH overflows (inf entries) above a joint-1 stiffness: a failure of one sample."""
    single, batch = TruthPlants.discrete_similar, TruthPlants.discrete_similar_batch

    def one(self, stiffness, dt):
        Ad, Bd, C = single(self, stiffness, dt)
        if stiffness.get(0, 0.0) > threshold:
            Ad = Ad.copy()
            Ad[0, 0] = np.inf
        return Ad, Bd, C

    def many(self, samples, dt):
        Ad, Bd, C = batch(self, samples, dt)
        for k, s in enumerate(samples):
            if s.get(0, 0.0) > threshold:
                Ad[k, 0, 0] = np.inf
        return Ad, Bd, C

    monkeypatch.setattr(TruthPlants, "discrete_similar", one)
    monkeypatch.setattr(TruthPlants, "discrete_similar_batch", many)


@pytest.mark.parametrize("margins", [False, True])
def test_only_the_failing_sample_is_failed_and_the_others_unchanged(arm, pd, monkeypatch, margins):
    kw = dict(joint=0, stiffness_range=(100.0, 400.0), n_points=5, n_modes_truth=N_TRUTH, margins=margins,
              quiet=True, interval=False)
    clean = sweep_1d(pd, arm, **kw)
    clear_caches()
    _poison_above(monkeypatch, 300.0)
    try:
        r = sweep_1d(pd, arm, **kw)  # one chunk: the batched path falls back to sample by sample
    finally:
        clear_caches()
    sigma = clean.column("sigma1")
    assert list(r.failed) == list(sigma > 300.0) and r.failed.sum() == 1
    for a, b in zip(clean.rows, r.rows):
        if b.get("status") == "failed":
            assert b["sigma1"] == a["sigma1"] and b["index"] == a["index"]
        else:  # the same row (to rounding: a chunk with a failure is evaluated sample by sample, not stacked)
            assert a.keys() == b.keys()
            for k in a:
                assert b[k] == (pytest.approx(a[k], rel=1e-9, nan_ok=True) if isinstance(a[k], float) else a[k]), k
    s, s_clean = r.summary(), clean.summary()
    assert s["n_failed"] == 1 and s["n_samples"] == 5
    assert s["n_stable"] == s_clean["n_stable"] - int(clean.stable[sigma > 300.0].sum())
    assert s["fraction_stable"] == pytest.approx(s["n_stable"] / 4)


# ------------------------------------------------------------------------------------------
# Margins that could not be computed are flagged, not silent NaN
# ------------------------------------------------------------------------------------------


def test_failed_margin_is_flagged_and_told_apart_from_unstable(arm, lqg_ctl, monkeypatch):
    import flexctrl.robustness.evaluate as ev

    real = ev.loop_margins
    calls = []

    def flaky(L):
        calls.append(1)
        if len(calls) % 2 == 0:  # the second actuator loop of every row
            raise np.linalg.LinAlgError("singular matrix")
        return real(L)

    monkeypatch.setattr(ev, "loop_margins", flaky)
    r = sweep_1d(lqg_ctl, arm, joint=0, stiffness_range=(30.0, 400.0), n_points=4, n_modes_truth=N_TRUTH,
                 margins=True, quiet=True, interval=False)
    stable = r.stable
    assert stable.any() and not stable.all()
    for row in r.rows:
        if row["stable"]:
            assert row["margins_failed"] is True
            assert math.isfinite(row["disk_margin1"]) and math.isnan(row["disk_margin2"])
        else:  # not computed because unstable: NaN, but not a failure
            assert row["margins_failed"] is False and math.isnan(row["disk_margin1"])
    s = r.summary()
    assert s["n_margins_failed"] == int(stable.sum()) and "margins_failed" not in s["metrics"]
    assert r.column("margins_failed").dtype == bool


# ------------------------------------------------------------------------------------------
# Controllers, files
# ------------------------------------------------------------------------------------------


def test_picklable_controller_ships_the_array_xc0_as_it_is(lqg_ctl):
    ny, n = len(lqg_ctl.sensors), lqg_ctl.n_joints
    X0 = np.arange(lqg_ctl.Ac.shape[0] * (ny + n), dtype=float).reshape(lqg_ctl.Ac.shape[0], ny + n)
    as_array = dataclasses.replace(lqg_ctl, xc0=X0)
    assert picklable_controller(as_array).xc0 is X0
    back = pickle.loads(pickle.dumps(picklable_controller(lqg_ctl)))  # the LQG's own xc0 is a matrix too
    np.testing.assert_array_equal(back.xc0, lqg_ctl.xc0)


def test_to_csv_gets_the_usual_file_mode(arm, pd, tmp_path):
    r = sweep_1d(pd, arm, joint=0, stiffness_range=(100.0, 400.0), n_points=2, n_modes_truth=N_TRUTH,
                 margins=False, quiet=True, interval=False)
    umask = os.umask(0)
    os.umask(umask)
    r.to_csv(tmp_path / "t.csv")
    assert stat.S_IMODE(os.stat(tmp_path / "t.csv").st_mode) == 0o666 & ~umask
    assert (tmp_path / "t.csv").read_text().splitlines()[0].startswith("index,sigma1")


def test_summary_of_rows_without_failures_has_zero_failed():
    rows = ({"index": 0, "sigma1": 1.0, "stable": True, "x": 1.0}, {"index": 1, "sigma1": 2.0, "stable": False})
    r = SweepResult(kind="1d", rows=rows, joints=(0,), nominal=(1.0,), stiffness=np.array([[1.0], [2.0]]),
                    identity="", arguments={})
    s = r.summary()
    assert s["n_failed"] == 0 and s["fraction_stable"] == 0.5 and s["metrics"]["x"]["n"] == 1
    assert not r.failed.any() and "status" not in r.column_names


# ------------------------------------------------------------------------------------------
# Delay in the uncertainty analyses
# ------------------------------------------------------------------------------------------


def test_worst_case_with_delay_is_the_delayed_loops(arm, pd):
    unc = Uncertainty({"joint_stiffness1": (100.0, 400.0), "payload_mass": (0.0, 0.4)})
    wc = worst_case(pd, arm, unc, n_modes_truth=N_TRUTH, n_samples=8, n_starts=1, max_evaluations=30, delay=1)
    full = coupled_model(with_parameters(arm, wc.parameters), [0.0, 0.0], n_modes=N_TRUTH)
    z1 = closed_loop(pd, full, delay=1).poles()
    z0 = closed_loop(pd, full).poles()
    assert wc.spectral_radius == pytest.approx(float(np.max(np.abs(z1))), rel=1e-9)
    assert wc.least_damping == pytest.approx(least_damping_all_poles(z1, DT), rel=1e-7)
    assert abs(np.max(np.abs(z1)) - np.max(np.abs(z0))) > 1e-6  # the delay changes the answer
