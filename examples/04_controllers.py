"""Joint PD, LQI through a Kalman filter, and input shaping on the two-link arm.

Designs on a 2-mode model, runs a rest-to-rest move on a 3-mode nonlinear truth plant, and prints
the metrics of each run. Usage::

    python examples/04_controllers.py [OUT_DIR]        # default: ./controllers

Writes OUT_DIR/response_<controller>.png.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import flexctrl  # noqa: E402
from flexctrl.controllers import input_shaper, joint_pd, lqg, lqr_design  # noqa: E402
from flexctrl.io import atomic_write, png_bytes  # noqa: E402
from flexctrl.plotting import plot_response  # noqa: E402
from flexctrl.robustness import closed_loop_modes  # noqa: E402
from flexctrl.simulation import Maneuver, metrics, simulate  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else "controllers")
links = [
    flexctrl.Link(length=0.5, flexural_rigidity=10.0, linear_density=1.0, joint_stiffness=200.0, hub_inertia=0.01,
                  damping_ratio=0.01),
    flexctrl.Link(length=0.4, flexural_rigidity=5.0, linear_density=0.8, joint_stiffness=100.0,
                  hub_inertia=0.005, hub_mass=0.5, damping_ratio=0.01),
]
arm = flexctrl.Arm(links=links, payload=flexctrl.Payload(mass=0.2, inertia=1e-4, offset=0.02))
design = flexctrl.coupled_model(arm, [0.0, 0.0], n_modes=2)
truth = flexctrl.arm_dynamics(arm, n_modes=3)

pd = joint_pd([8.0, 1.0], [2.5, 0.1], dt=0.002, n_joints=2)
lqi = lqg(lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3},
                     1.0, dt=0.002, integral=True, integral_weight=100.0),
          sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])
wn, zeta = closed_loop_modes(pd, design)
shaper = input_shaper("zvd", omega=list(wn[zeta < 0.3]), zeta=list(zeta[zeta < 0.3]))

move = Maneuver(start=(0.0, 0.0), goal=(0.6, -0.4), duration=1.0)
print(f"{'controller':<10} {'settling [s]':>12} {'overshoot [%]':>13} {'residual [mm]':>14} {'peak torque':>12}")
for name, ctl, sh in (("PD", pd, None), ("PD+ZVD", pd, shaper), ("LQI", lqi, None)):
    res = simulate(ctl, truth, t_final=5.0, reference=move, shaper=sh, torque_limit=[3.0, 1.0])
    m = metrics(res, move)  # residual vibration counted from the end of the (shaped) reference
    settling = f"{max(m.settling_time):.3f}" if all(m.settled) else "not settled"
    print(f"{name:<10} {settling:>12} {max(m.overshoot):>13.2f} {1e3 * max(m.residual_vibration_peak):>14.4f} "
          f"{max(m.peak_torque):>12.3f}")
    atomic_write(out / f"response_{name.lower().replace('+', '_')}.png", png_bytes(plot_response(res, title=name)))
