"""The shared building blocks: the delay-augmented sampled plant and named uncertain parameters."""

import numpy as np
import pytest
from arms import two_link_arm

from flexctrl.errors import ParameterError
from flexctrl.robustness.closed_loop import delay_augmented
from flexctrl.robustness.uncertainty import Uncertainty, parameter_value, with_parameters


def test_delay_augmented_output_is_the_input_delayed_by_d_samples():
    rng = np.random.default_rng(1)
    Ad, Bd, C = 0.5 * rng.standard_normal((3, 3)), rng.standard_normal((3, 2)), rng.standard_normal((1, 3))
    u = rng.standard_normal((30, 2))
    for d in (0, 1, 3):
        A, B, Cg = delay_augmented(Ad, Bd, C, d)
        x, xa, y, ya = np.zeros(3), np.zeros(A.shape[0]), [], []
        for k in range(30):
            y.append(C @ x)
            ya.append(Cg @ xa)
            x = Ad @ x + Bd @ (u[k - d] if k >= d else np.zeros(2))  # the delay written out by hand
            xa = A @ xa + B @ u[k]
        np.testing.assert_allclose(ya, y, atol=1e-12)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1"])
def test_delay_must_be_a_whole_number_of_samples(bad):
    with pytest.raises(ParameterError, match="delay"):
        delay_augmented(np.eye(1), np.eye(1), np.eye(1), bad)


def test_uncertainty_names_apply_and_box():
    arm = two_link_arm()
    u = Uncertainty({"joint_stiffness1": (100.0, 400.0), "payload_mass": (0.1, 0.3), "damping_ratio2": (0.0, 0.05)})
    u.check(arm)
    np.testing.assert_allclose(u.nominal(arm), [200.0, 0.2, 0.0])
    moved = u.apply(arm, [150.0, 0.25, 0.02])
    assert moved.links[0].joint_stiffness == 150.0 and moved.payload.mass == 0.25
    assert moved.links[1].damping_ratio == 0.02 and moved.links[1].joint_stiffness == 100.0
    lo, hi = u.box(arm, 0.5)
    np.testing.assert_allclose(lo, [150.0, 0.15, 0.0])
    np.testing.assert_allclose(hi, [300.0, 0.25, 0.025])
    assert parameter_value(with_parameters(arm, {"hub_inertia2": 0.02}), "hub_inertia2") == 0.02


@pytest.mark.parametrize("ranges, match", [
    ({"joint_stiffness": (1.0, 2.0)}, "link number"),
    ({"stiffness1": (1.0, 2.0)}, "unknown uncertain parameter"),
    ({"joint_stiffness1": (2.0, 1.0)}, "low < high"),
    ({"payload_mass2": (0.1, 0.3)}, "no number"),
    ({}, "non-empty"),
])
def test_uncertainty_refuses_bad_ranges(ranges, match):
    with pytest.raises(ParameterError, match=match):
        Uncertainty(ranges)


def test_uncertainty_range_must_contain_the_nominal_and_name_a_real_link():
    with pytest.raises(ParameterError, match="excludes the nominal"):
        Uncertainty({"joint_stiffness1": (300.0, 400.0)}).check(two_link_arm())
    with pytest.raises(ParameterError, match="links 1..2"):
        Uncertainty({"joint_stiffness3": (300.0, 400.0)}).check(two_link_arm())
