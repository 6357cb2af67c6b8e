"""The one planar-chain kinematics (flexctrl.models.arm.kinematics) against hand computations.

References are written out here from trigonometry, independently of the recursion: the two-link
positions ``l1 e(a) + w1 n(a) + l2 e(phi2) + w2 n(phi2)`` with ``e(t) = (cos t, sin t)``,
``n(t) = (-sin t, cos t)``; velocities by central differences of those positions along a path;
the gravity torque of the rigid arm as the sum of weights times horizontal lever arms; and the
design loader's own (separately written) holding-torque estimate.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from arms import two_link_arm

from flexctrl.errors import ParameterError
from flexctrl.models.arm.kinematics import planar_chain, rigid_chain
from flexctrl.models.lumping import LumpingPolicy, lumped_tip_bodies

L1, L2 = 0.5, 0.4
ANGLES = [(0.0, 0.0), (0.3, -0.5), (math.pi / 2, math.pi / 3), (-2.0, 1.2)]


def e(t):
    return np.array([math.cos(t), math.sin(t)])


def n(t):
    return np.array([-math.sin(t), math.cos(t)])


def hand(a, b, w1=0.0, s1=0.0, w2=0.0, s2=0.0):
    """Joint 2, tip and tip angle of the two-link chain, written out."""
    joint2 = L1 * e(a) + w1 * n(a)
    phi2 = a + s1 + b
    tip = joint2 + L2 * e(phi2) + w2 * n(phi2)
    return joint2, tip, phi2 + s2


@pytest.mark.parametrize("a, b", ANGLES)
def test_rigid_two_link_positions_by_hand(a, b):
    pose = planar_chain([L1, L2], [a, b])
    joint2, tip, psi = hand(a, b)
    np.testing.assert_allclose(pose.joints[0], [0.0, 0.0], atol=0)
    np.testing.assert_allclose(pose.joints[1], joint2, atol=1e-15)
    np.testing.assert_allclose(pose.tip, tip, atol=1e-15)
    np.testing.assert_allclose(pose.frame_angles, [a, a + b], atol=1e-15)
    assert pose.tip_angle == pytest.approx(psi, abs=1e-15)
    np.testing.assert_allclose(pose.point(1, L2 / 2), joint2 + L2 / 2 * e(a + b), atol=1e-15)
    centre, velocity = pose.along_tip(0.02)
    np.testing.assert_allclose(centre, tip + 0.02 * e(psi), atol=1e-15)
    assert velocity is None


@pytest.mark.parametrize("a, b", ANGLES)
def test_deflected_chain_positions_by_hand_and_same_numbers_on_casadi_sx(a, b):
    w1, s1, w2, s2 = 0.03, -0.08, -0.02, 0.05
    pose = planar_chain([L1, L2], [a, b], tip_deflections=[w1, w2], tip_slopes=[s1, s2])
    joint2, tip, psi = hand(a, b, w1, s1, w2, s2)
    np.testing.assert_allclose(pose.joints[1], joint2, atol=1e-15)
    np.testing.assert_allclose(pose.tip, tip, atol=1e-15)
    assert pose.tip_angle == pytest.approx(psi, abs=1e-15)
    # the same function on CasADi symbols, evaluated at the same numbers
    v = ca.SX.sym("v", 6)
    sym = planar_chain([L1, L2], [v[0], v[1]], tip_deflections=[v[2], v[4]], tip_slopes=[v[3], v[5]])
    f = ca.Function("f", [v], [ca.vertcat(*sym.joints[1], *sym.tip, sym.tip_angle)])
    got = np.asarray(f([a, b, w1, s1, w2, s2])).ravel()
    np.testing.assert_allclose(got, [*joint2, *tip, psi], atol=1e-15)


def test_velocities_equal_central_differences_of_the_hand_positions():
    """q(t) a smooth path; the recursion's velocities against d/dt of the hand-written positions."""
    def path(t):
        return (0.3 + 0.7 * t, -0.5 + 0.4 * t**2, 0.03 * math.cos(3 * t), -0.08 + 0.1 * t, 0.02 * t, 0.05 * math.sin(t))

    def rates(t):
        return (0.7, 0.8 * t, -0.09 * math.sin(3 * t), 0.1, 0.02, 0.05 * math.cos(t))

    t, h = 0.6, 1e-5
    a, b, w1, s1, w2, s2 = path(t)
    ad, bd, w1d, s1d, w2d, s2d = rates(t)
    pose = planar_chain([L1, L2], [a, b], tip_deflections=[w1, w2], tip_slopes=[s1, s2], joint_rates=[ad, bd],
                        tip_deflection_rates=[w1d, w2d], tip_slope_rates=[s1d, s2d])
    plus, minus = hand(*path(t + h)), hand(*path(t - h))
    for got, k in ((pose.joint_velocities[1], 0), (pose.tip_velocity, 1)):
        np.testing.assert_allclose(got, (plus[k] - minus[k]) / (2 * h), rtol=1e-8, atol=1e-9)
    assert pose.tip_rate == pytest.approx((plus[2] - minus[2]) / (2 * h), rel=1e-8)
    _, centre_velocity = pose.along_tip(0.02)
    fd = ((plus[1] + 0.02 * e(plus[2])) - (minus[1] + 0.02 * e(minus[2]))) / (2 * h)
    np.testing.assert_allclose(centre_velocity, fd, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("a, b", ANGLES)
def test_gravity_torque_of_the_rigid_chain_by_hand_and_equal_to_the_loader_estimate(a, b):
    from flexctrl.design.feasibility import _rigid_holding_torque  # the feasibility check, on the one kinematics copy

    arm = two_link_arm(gravity=9.81)
    g, (k1, k2), pl = arm.gravity, arm.links, arm.payload
    chain = rigid_chain(arm.links, arm.payload, [a, b])
    tau = [g * sum(body.mass * (body.centre[0] - chain.pose.joints[i][0]) for body in chain.bodies if body.link >= i)
           for i in range(2)]
    c1, c12 = math.cos(a), math.cos(a + b)
    hand1 = g * (k1.mass * L1 / 2 * c1 + k2.hub_mass * L1 * c1 + k2.mass * (L1 * c1 + L2 / 2 * c12)
                 + pl.mass * (L1 * c1 + (L2 + pl.offset) * c12))
    hand2 = g * (k2.mass * L2 / 2 * c12 + pl.mass * (L2 + pl.offset) * c12)
    np.testing.assert_allclose(tau, [hand1, hand2], rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(tau, _rigid_holding_torque(arm, [a, b]), rtol=1e-13, atol=1e-14)


def test_lumped_tip_body_of_link_one_by_hand_extended_and_folded():
    arm = two_link_arm()
    k2, pl = arm.links[1], arm.payload
    reach = L2 + pl.offset
    inertia = k2.hub_inertia + k2.mass * L2**2 / 3 + pl.inertia + pl.mass * reach**2
    for cfg, md in (((0.0, 0.0), k2.mass * L2 / 2 + pl.mass * reach), ((0.0, math.pi / 2), 0.0)):
        body = lumped_tip_bodies(arm, LumpingPolicy(configuration=cfg))[0]
        assert body.mass == pytest.approx(k2.hub_mass + k2.mass + pl.mass, rel=1e-14)
        assert body.inertia == pytest.approx(inertia, rel=1e-13)
        assert body.first_moment == pytest.approx(md, abs=1e-15)


def test_mismatched_lengths_are_refused():
    with pytest.raises(ParameterError, match="tip_slopes has 1 entries for 2 links"):
        planar_chain([L1, L2], [0.0, 0.0], tip_slopes=[0.1])


def test_the_kinematics_does_not_load_casadi():
    import subprocess
    import sys

    code = ("import sys; from flexctrl.models.arm.kinematics import rigid_chain; import flexctrl.models.lumping; "
            "print('casadi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
