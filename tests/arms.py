"""The two-link test arm most tests use (one definition; tests import it as ``from arms import ...``).

Link 1: 0.5 m, EI 10 N m^2, 1 kg/m, joint 200 N m/rad, hub 0.01 kg m^2. Link 2: 0.4 m, EI 5 N m^2,
0.8 kg/m, joint 100 N m/rad, hub 0.005 kg m^2 and 0.5 kg. Payload 0.2 kg, 1e-4 kg m^2, 0.02 m.
"""

from __future__ import annotations

from flexctrl.params import Arm, Link, Payload


def two_link_arm(*, damping_ratio: float = 0.0, gravity: float = 0.0, scale: float = 1.0) -> Arm:
    """The test arm; ``scale`` multiplies EI and the joint stiffnesses (rigid limit as it grows)."""
    return Arm(
        links=(
            Link(length=0.5, flexural_rigidity=10.0 * scale, linear_density=1.0, joint_stiffness=200.0 * scale,
                 hub_inertia=0.01, damping_ratio=damping_ratio),
            Link(length=0.4, flexural_rigidity=5.0 * scale, linear_density=0.8, joint_stiffness=100.0 * scale,
                 hub_inertia=0.005, hub_mass=0.5, damping_ratio=damping_ratio),
        ),
        payload=Payload(mass=0.2, inertia=1e-4, offset=0.02),
        gravity=gravity,
    )


def baseline_pd(*, dt: float = 0.002):
    """The tests' joint PD on the test arm (kp [8, 1] N m/rad, kd [2.5, 0.1] N m s/rad)."""
    from flexctrl.controllers.pd import joint_pd

    return joint_pd([8.0, 1.0], [2.5, 0.1], dt=dt, n_joints=2)


def baseline_lqg(arm: Arm, *, integral: bool, dt: float = 0.002, integral_weight: float = 100.0):
    """The tests' LQG (or LQI) on ``arm``'s 2-mode design model, reading joint angles and deflections."""
    from flexctrl.controllers.lqr import lqg, lqr_design
    from flexctrl.models.linearize import coupled_model

    design = coupled_model(arm, [0.0, 0.0], n_modes=2)
    d = lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3},
                   1.0, dt=dt, integral=integral, integral_weight=integral_weight)
    return lqg(d, sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])
