"""Computation delay in the linear analysis (DESIGN 4.1: y[k] sampled, u[k] applied d samples later).

References are built here by hand, never with ``delay_augmented``:

* the closed loop with one sample of delay on the state [x; u_prev; xc] (x+ = Ad x + Bd u_prev,
  u_prev+ = u[k] = Cc xc + Dc_y C_s x, xc+ = Ac xc + Bc_y C_s x), written out from ``control.c2d``;
* a single-actuator loop broken at its input: with one sample of delay it is z^-1 times the
  delay-free loop, a closed form;
* the ends of the two-link LQI's stability interval with delay 1 are checked to be real boundaries
  with the hand-built loop on a linear truth model at that stiffness (spectral radius below 1 just
  inside, above 1 just outside).
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest

import flexctrl
from flexctrl.controllers.pd import joint_pd
from flexctrl.design.loader import load_design
from flexctrl.errors import ParameterError
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm, Link
from flexctrl.report import build_controller
from flexctrl.robustness.closed_loop import closed_loop, closed_loop_matrix
from flexctrl.robustness.evaluate import evaluate_sample, loop_at_input
from flexctrl.robustness.interval import stability_interval
from flexctrl.robustness.sweeps import monte_carlo, LogNormal, sweep_1d
from flexctrl.robustness.truth import TruthPlants, with_joint_stiffness

TWO_LINK = Path(flexctrl.__file__).parent / "designs" / "two_link.toml"


def _hand_loop_one_sample_delay(ctl, plant):
    """Closed-loop matrix on [x; u_prev; xc] with u applied one sample late, written out by hand."""
    d = control.c2d(plant.ss, ctl.dt, method="zoh")
    Ad, Bd = np.asarray(d.A), np.asarray(d.B)
    names = list(plant.ss.output_labels)
    Cs = np.asarray(plant.ss.C)[[names.index(s) for s in ctl.sensors]]
    ny, n, nx, nc = Cs.shape[0], ctl.n_joints, Ad.shape[0], ctl.Ac.shape[0]
    Dcy, Bcy = ctl.Dc[:, :ny], ctl.Bc[:, :ny]
    A = np.zeros((nx + n + nc, nx + n + nc))
    A[:nx, :nx] = Ad
    A[:nx, nx:nx + n] = Bd                    # the plant receives last sample's command
    A[nx:nx + n, :nx] = Dcy @ Cs              # this sample's command, stored for the next
    A[nx:nx + n, nx + n:] = ctl.Cc
    A[nx + n:, :nx] = Bcy @ Cs
    A[nx + n:, nx + n:] = ctl.Ac
    return A


@pytest.fixture(scope="module")
def lqi_design():
    d = load_design(TWO_LINK)
    spec = next(c for c in d.controllers if c.name == "LQI")
    dm = coupled_model(d.arm, d.configuration, n_modes=d.design_modes, lumping=d.lumping)
    return d, build_controller(spec, dm, d.arm.n_links, d.torque_limit)


def _same_spectrum(a, b, tol):
    a, b = np.asarray(a), np.asarray(b)
    assert a.size == b.size
    assert max(np.min(np.abs(b - z)) for z in a) < tol
    assert max(np.min(np.abs(a - z)) for z in b) < tol


def test_closed_loop_with_one_sample_of_delay_is_the_hand_built_augmentation(lqi_design):
    d, ctl = lqi_design
    plant = coupled_model(d.arm, d.configuration, n_modes=3, lumping=d.lumping)
    A_hand = _hand_loop_one_sample_delay(ctl, plant)
    cl = closed_loop(ctl, plant, delay=1)
    np.testing.assert_allclose(cl.A, A_hand, rtol=1e-12, atol=1e-12)
    _same_spectrum(cl.poles(), np.linalg.eigvals(A_hand), 1e-8)
    z0 = closed_loop(ctl, plant).poles()
    assert max(np.min(np.abs(cl.poles() - z)) for z in z0) > 1e-2  # the delay moves the poles
    assert cl.nstates == closed_loop(ctl, plant).nstates + ctl.n_joints
    assert "u_delay1_2" in cl.state_labels
    # the fast path (sensor rows only) is the same matrix
    dd = control.c2d(plant.ss, ctl.dt, method="zoh")
    names = list(plant.ss.output_labels)
    Cs = np.asarray(plant.ss.C)[[names.index(s) for s in ctl.sensors]]
    np.testing.assert_allclose(closed_loop_matrix(ctl, dd.A, dd.B, Cs, delay=1), A_hand, rtol=1e-12, atol=1e-12)


def test_a_single_loop_with_one_sample_of_delay_is_z_inverse_times_the_loop():
    link = Link(length=0.5, flexural_rigidity=10.0, linear_density=1.0, joint_stiffness=200.0, hub_inertia=0.01,
                damping_ratio=0.01)
    arm = Arm(links=[link])
    plant = coupled_model(arm, (0.0,), n_modes=2)
    ctl = joint_pd(2.0, 0.2, dt=0.002, n_joints=1)
    d = control.c2d(plant.ss, ctl.dt, method="zoh")
    names = list(plant.ss.output_labels)
    Cs = np.asarray(plant.ss.C)[[names.index(s) for s in ctl.sensors]]

    def response(L, z):
        A, B, C, D = (np.asarray(m) for m in (L.A, L.B, L.C, L.D))
        return (C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D)[0, 0]

    L0 = loop_at_input(ctl, d.A, d.B, Cs, 0)
    L1 = loop_at_input(ctl, d.A, d.B, Cs, 0, delay=1)
    for w in (1.0, 30.0, 300.0, 1200.0):
        z = np.exp(1j * w * ctl.dt)
        assert response(L1, z) == pytest.approx(response(L0, z) / z, rel=1e-9)


def test_stability_interval_with_one_sample_of_delay(lqi_design):
    d, ctl = lqi_design
    joint = d.robustness.joint
    plants = TruthPlants(d.arm, d.configuration, n_modes=d.truth_modes, lumping=d.lumping)
    si0 = stability_interval(ctl, d.arm, joint=joint, n_modes_truth=d.truth_modes, plants=plants)
    si1 = stability_interval(ctl, d.arm, joint=joint, n_modes_truth=d.truth_modes, plants=plants, delay=1)
    print(f"\nLQI stability interval in sigma{joint + 1} [N m/rad]: delay 0 [{si0.lower}, {si0.upper}], "
          f"delay 1 [{si1.lower}, {si1.upper}]")
    assert si0.delay == 0 and si1.delay == 1 and si1.as_dict()["delay"] == 1
    assert (si0.lower, si0.upper) != (si1.lower, si1.upper)
    ends = [e for e in (si1.lower, si1.upper) if e is not None]
    assert ends, "with one sample of delay the interval has at least one end in 1e-3..1e3 x nominal"
    for end in ends:
        rho = {}
        for side, f in (("below", 1 - 1e-4), ("above", 1 + 1e-4)):
            arm = with_joint_stiffness(d.arm, {joint: end * f})
            plant = coupled_model(arm, d.configuration, n_modes=d.truth_modes, lumping=d.lumping)
            rho[side] = float(np.max(np.abs(np.linalg.eigvals(_hand_loop_one_sample_delay(ctl, plant)))))
        inside, outside = (rho["above"], rho["below"]) if end == si1.lower else (rho["below"], rho["above"])
        assert inside < 1.0 < outside, (end, rho)


def test_sweep_rows_record_the_delay_and_a_resume_with_another_delay_is_refused(lqi_design, tmp_path):
    d, ctl = lqi_design
    s0 = d.arm.links[0].joint_stiffness
    path = tmp_path / "rows.jsonl"
    kw = dict(joint=0, stiffness_range=(0.5 * s0, 2 * s0), n_points=2, n_modes_truth=d.truth_modes,
              configuration=d.configuration, lumping=d.lumping, margins=False, interval=False, quiet=True)
    res = sweep_1d(ctl, d.arm, results=path, delay=1, **kw)
    assert all(r["delay"] == 1 for r in res.rows)
    plants = TruthPlants(d.arm, d.configuration, n_modes=d.truth_modes, lumping=d.lumping)
    row = evaluate_sample(ctl, plants, {0: 0.5 * s0}, margins=False, delay=1)
    assert row["spectral_radius"] == pytest.approx(res.rows[0]["spectral_radius"], rel=1e-12)
    assert row["spectral_radius"] != pytest.approx(evaluate_sample(ctl, plants, {0: 0.5 * s0}, margins=False)
                                                   ["spectral_radius"], rel=1e-6)
    with pytest.raises(ParameterError):
        sweep_1d(ctl, d.arm, results=path, delay=0, **kw)
    assert "delay" not in res.summary()["metrics"]


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1", None])
def test_bad_delay_is_refused_naming_it(lqi_design, bad):
    d, ctl = lqi_design
    plant = coupled_model(d.arm, d.configuration, n_modes=2, lumping=d.lumping)
    with pytest.raises(ParameterError, match="delay"):
        closed_loop(ctl, plant, delay=bad)
    with pytest.raises(ParameterError, match="delay"):
        stability_interval(ctl, d.arm, joint=0, n_modes_truth=2, delay=bad)
    with pytest.raises(ParameterError, match="delay"):
        monte_carlo(ctl, d.arm, {0: LogNormal(log_std=0.1)}, n_samples=1, seed=0, n_modes_truth=2, quiet=True,
                    delay=bad)
