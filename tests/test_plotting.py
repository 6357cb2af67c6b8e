"""Figures and the arm animation: compute first, plot separately, never show."""

from __future__ import annotations

import numpy as np
import pytest

from flexctrl import plotting
from flexctrl.controllers.pd import joint_pd
from flexctrl.models.arm import arm_dynamics
from flexctrl.simulation import Maneuver, simulate
from arms import two_link_arm


@pytest.fixture(scope="module")
def run():
    arm = two_link_arm()
    dyn = arm_dynamics(arm, n_modes=2)
    ctl = joint_pd([8.0, 1.0], [2.5, 0.1], dt=0.002, n_joints=2)
    man = Maneuver(start=(0.0, 0.0), goal=(0.6, -0.4), duration=0.5)
    return dyn, simulate(ctl, dyn, t_final=0.6, reference=man, torque_limit=1.0)


def test_arm_shape_ends_at_the_models_end_effector(run):
    dyn, res = run
    for k in (0, res.t.size // 2, res.t.size - 1):
        tip = plotting.arm_shape(dyn, res.x[k, :dyn.n_q])[-1][-1]
        np.testing.assert_allclose(tip, [res.output("ee_x")[k], res.output("ee_y")[k]], atol=1e-12)


def test_response_and_comparison_figures(run, tmp_path):
    _, res = run
    fig = plotting.plot_response(res, title="PD")
    assert len(fig.axes) == 3 and fig.axes[2].get_ylabel() == "torque [N m]"
    fig = plotting.plot_comparison({"a": res, "b": res}, output="tip_deflection2")
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["a", "b"]


def test_animation_writes_a_gif(run, tmp_path):
    dyn, res = run
    path = tmp_path / "arm.gif"
    plotting.animate_arm(res, dyn, path, fps=10, exaggeration=20)
    assert path.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
