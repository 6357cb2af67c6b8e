"""H-infinity mixed-sensitivity controller: its norm bound, its envelope, its stability over the range.

Every reference is computed here from frequency responses and closed loops built separately:
P(j w) and K(j w) by direct solves of the state-space matrices, S = 1 / (1 + P K), T = P K S;
truth plants from ``coupled_model`` of the arm at the new stiffness (not TruthPlants), and the
sampled loop by :func:`flexctrl.robustness.closed_loop.closed_loop`.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

from flexctrl.controllers.base import LinearController
from flexctrl.controllers.hinf import hinf_design
from flexctrl.errors import ParameterError
from flexctrl.maneuver import Maneuver
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm, Link
from flexctrl.robustness.closed_loop import closed_loop
from flexctrl.robustness.interval import stability_interval
from flexctrl.robustness.truth import with_joint_stiffness
from flexctrl.simulation import metrics, simulate

DT = 0.002
RANGE = (100.0, 400.0)
N_TRUTH = 2


def one_link():
    return Arm(links=(Link(length=0.5, flexural_rigidity=10.0, linear_density=1.0, joint_stiffness=200.0,
                           hub_inertia=0.01, damping_ratio=0.01),), gravity=0.0)


@pytest.fixture(scope="module")
def design():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # python-control's own deprecations inside augw
        return hinf_design(one_link(), joints=0, stiffness_range=RANGE, n_modes_truth=N_TRUTH, dt=DT, bandwidth=2.0)


def freq(sys, w):
    A, B, C, D = (np.asarray(m, float) for m in control.ssdata(sys))
    out = np.empty(w.size, complex)
    for k, wk in enumerate(w):
        out[k] = (C @ np.linalg.solve(1j * wk * np.eye(A.shape[0]) - A, B) + D)[0, 0] if A.size else D[0, 0]
    return out


def tf_at(tf, w):
    num, den = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
    return np.polyval(num, 1j * w) / np.polyval(den, 1j * w)


def grid(design):
    w = np.geomspace(1e-3, np.pi / DT, 6000)
    poles = np.linalg.eigvals(np.asarray(design.design_plant.A))
    near = [abs(p) * (1 + np.linspace(-0.05, 0.05, 201)) for p in poles if abs(p.imag) > 1e-6]
    return np.unique(np.concatenate([w] + near))


def weighted_blocks(design, K, w):
    P, Kj = freq(design.design_plant, w), freq(K, w)
    S = 1.0 / (1.0 + P * Kj)
    T = P * Kj * S
    ws, wt = tf_at(design.W_S, w), tf_at(design.W_T, w)
    two = np.sqrt(np.abs(ws * S) ** 2 + np.abs(wt * T) ** 2)
    three = np.sqrt(two**2 + np.abs(design.W_U * Kj * S) ** 2)
    return two, three


def test_full_controller_meets_its_weighted_norm_bound(design):
    assert design.norm < 1  # a design whose weights can be met at this bandwidth
    two, three = weighted_blocks(design, design.K_full, grid(design))
    assert two.max() <= design.norm * (1 + 1e-6)
    assert three.max() <= design.norm * (1 + 1e-6)
    assert three.max() >= design.norm * 0.99  # the reported norm is the peak (refined), not a loose bound
    assert design.norm == pytest.approx(design.gamma, rel=0.01)  # sb10ad's estimate, to its tolerance


def test_reduced_controller_norm_is_as_reported(design):
    _, three = weighted_blocks(design, design.K_reduced, grid(design))
    assert three.max() <= design.reduced_norm * (1 + 1e-6)
    assert design.reduced_norm <= 1.1 * design.norm
    assert design.order == design.K_reduced.nstates <= design.full_order
    assert design.controller.Ac.shape == (design.order, design.order)


def test_uncertainty_weight_bounds_the_truth_plants_spread(design):
    w = design.omega[::7]
    names = None
    H = {}
    for s in [200.0] + list(np.geomspace(*RANGE, 15)):
        m = coupled_model(with_joint_stiffness(one_link(), {0: float(s)}), [0.0], n_modes=N_TRUTH)
        names = list(m.ss.output_labels)
        sub = control.ss(m.ss.A, m.ss.B, np.asarray(m.ss.C)[[names.index("theta1")]], 0)
        H[s] = freq(sub, w)
    ell = np.max([np.abs(H[s] / H[200.0] - 1.0) for s in H if s != 200.0], axis=0)
    assert np.all(np.abs(tf_at(design.W_T, w)) >= ell)
    wt = design.W_T
    assert np.all(np.real(wt.poles()) < 0) and np.all(np.real(wt.zeros()) < 0)  # stable, minimum phase


def test_sampled_loop_is_stable_over_the_weighted_range(design):
    c = design.controller
    assert isinstance(c, LinearController) and c.sensors == ("theta1",)
    for s in np.geomspace(*RANGE, 7):
        plant = coupled_model(with_joint_stiffness(one_link(), {0: float(s)}), [0.0], n_modes=N_TRUTH)
        assert np.max(np.abs(closed_loop(c, plant).poles())) < 1.0
    iv = stability_interval(c, one_link(), joint=0, n_modes_truth=N_TRUTH)
    assert (iv.lower is None or iv.lower < RANGE[0]) and (iv.upper is None or iv.upper > RANGE[1])


def test_it_tracks_a_move_like_any_linear_controller(design):
    m = Maneuver(start=(0.0,), goal=(0.5,), duration=1.0)
    plant = coupled_model(one_link(), [0.0], n_modes=N_TRUTH)
    res = simulate(design.controller, plant, t_final=8.0, reference=m)
    # error feedback: within a few % of the goal (W_S's low-frequency level A = 1e-2 leaves a slow
    # pole near -w_B A, so the last percent creeps in over tens of seconds)
    assert abs(res.output("theta1")[-1] - 0.5) < 0.05 * 0.5
    assert np.isfinite(metrics(res, m, settling_band=0.05).settling_time[0])


def test_bad_inputs_are_refused():
    with pytest.raises(ParameterError, match="stiffness_range"):
        hinf_design(one_link(), joints=0, stiffness_range=(300.0, 400.0), n_modes_truth=1, dt=DT, bandwidth=1.0)
    with pytest.raises(ParameterError, match="bandwidth"):
        hinf_design(one_link(), joints=0, stiffness_range=RANGE, n_modes_truth=1, dt=DT, bandwidth=-1.0)
