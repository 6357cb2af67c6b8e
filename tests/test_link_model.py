"""Per-link model (issue 3): identities, limits and convergence to an independent FE model."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flexctrl
from flexctrl.models.link import link_model
from flexctrl.models.lumping import LumpingPolicy, lumped_tip_bodies
from arms import two_link_arm

from reference import fem


def _arm(sigma=50.0, J_h=0.02, payload=True, zeta=0.0):
    link = flexctrl.Link(length=1.0, flexural_rigidity=6.3, linear_density=0.324, joint_stiffness=sigma,
                         hub_inertia=J_h, damping_ratio=zeta)
    pl = flexctrl.Payload(mass=0.2, inertia=1e-4, offset=0.05) if payload else None
    return flexctrl.Arm(links=[link], payload=pl)


@pytest.mark.parametrize("sigma", [0.5, 50.0, 5e4, math.inf])
def test_spring_moment_identity(sigma):
    """omega_j^2 h_j = sigma phi_j'(0) (EI phi_j''(0) when clamped): DESIGN 2.2."""
    model = link_model(_arm(sigma), 0, n_modes=8)
    l, EI = 1.0, 6.3
    spring = EI * model.modes.ddphi_base / l**2 if math.isinf(sigma) else sigma * model.modes.dphi_base / l
    np.testing.assert_allclose(model.omega**2 * model.h, spring, rtol=1e-9)


def test_heavy_hub_gives_clamped_shaft_frequencies():
    model = link_model(_arm(J_h=1e9), 0, n_modes=6)
    free = model.free_frequencies()
    assert free[0] < 1e-3
    np.testing.assert_allclose(free[1:], model.omega, rtol=1e-7)


@pytest.mark.parametrize("sigma,J_h", [(50.0, 0.02), (5.0, 0.2), (math.inf, 0.05)])
def test_free_frequencies_converge_to_fem(sigma, J_h):
    arm = _arm(sigma, J_h)
    link, pay = arm.links[0], arm.payload
    tip = pay.tip_body()
    ref = fem.fem_link_frequencies(length=link.length, flexural_rigidity=link.flexural_rigidity,
                                   linear_density=link.linear_density, joint_stiffness=sigma, hub_inertia=J_h,
                                   tip_mass=tip.mass, tip_inertia=tip.inertia, tip_first_moment=tip.first_moment,
                                   n_elements=200)
    ref = ref[ref > 1e-6][:3]
    errs = []
    for n in (2, 4, 8):
        free = link_model(arm, 0, n_modes=n).free_frequencies()[1:4]
        errs.append(np.max(np.abs(free[: ref.size] - ref[: free.size]) / ref[: free.size]))
    assert errs[-1] <= 1e-4
    assert errs[-1] < errs[0]


def test_state_space_names_and_structure():
    model = link_model(_arm(zeta=0.02), 0, n_modes=3)
    ss = model.ss
    assert ss.state_labels == ["theta1", "delta1_1", "delta1_2", "delta1_3", "theta1_dot", "delta1_1_dot",
                               "delta1_2_dot", "delta1_3_dot"]
    assert ss.input_labels == ["tau1"]
    assert ss.output_labels == ["theta1", "theta1_dot", "joint_deflection1", "base_curvature1", "tip_deflection1",
                                "tip_position1"]
    # one naming scheme (issue 11): every output the one-link coupled model shares has the same name there
    one = flexctrl.coupled_model(_arm(zeta=0.02), [0.0], n_modes=3)
    assert set(ss.output_labels) - {"tip_position1"} <= set(one.ss.output_labels)
    assert ss.state_labels == list(one.ss.state_labels) and ss.input_labels == list(one.ss.input_labels)
    np.testing.assert_allclose(model.M, model.M.T)
    assert np.all(np.linalg.eigvalsh(model.M) > 0)
    poles = ss.poles()
    assert np.sum(np.abs(poles) < 1e-8) == 2  # the free hub's rigid rotation
    assert np.all(poles.real <= 1e-9)
    # modal damping appears as 2 zeta omega m on the modal coordinates
    np.testing.assert_allclose(np.diag(model.D)[1:], 2 * 0.02 * model.omega * 0.324)
    # static deflection outputs are consistent: tip_position = l theta + tip_deflection
    assert ss.C[5, 0] == pytest.approx(1.0) and np.allclose(ss.C[5, 1:4], ss.C[4, 1:4])


def test_lumping_of_a_two_link_arm():
    arm = two_link_arm()
    t1, t2 = lumped_tip_bodies(arm)
    m2 = 0.8 * 0.4
    assert t1.mass == pytest.approx(0.5 + m2 + 0.2)
    assert t1.first_moment == pytest.approx(m2 * 0.2 + 0.2 * 0.42)
    assert t1.inertia == pytest.approx(0.005 + m2 * 0.4**2 / 3 + 1e-4 + 0.2 * 0.42**2)
    assert t2.mass == pytest.approx(0.2) and t2.first_moment == pytest.approx(0.2 * 0.02)
    folded = lumped_tip_bodies(arm, LumpingPolicy(configuration=(0.0, math.pi / 2)))[0]
    assert folded.first_moment == pytest.approx(0.0, abs=1e-12)
    assert lumped_tip_bodies(arm, LumpingPolicy(include_first_moment=False))[0].first_moment == 0.0
    assert link_model(arm, 1, n_modes=2).tip == t2


@pytest.mark.parametrize("kwargs,match", [(dict(index=1), "index"), (dict(index=-1), "index"),
                                          (dict(n_modes=0), "n_modes"), (dict(n_modes=2.0), "n_modes")])
def test_bad_input(kwargs, match):
    kw = dict(index=0, n_modes=2) | kwargs
    with pytest.raises(ValueError, match=match):
        link_model(_arm(), kw.pop("index"), **kw)
    with pytest.raises(ValueError, match="configuration"):
        lumped_tip_bodies(_arm(), LumpingPolicy(configuration=(0.0, 1.0)))
