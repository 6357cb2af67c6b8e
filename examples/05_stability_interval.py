"""How far may joint 1's stiffness drift before each controller goes unstable?

Designs PD and LQI once at the nominal stiffness and finds, on truth plants with new modes at every
stiffness, the interval of joint-1 stiffness over which each sampled loop stays stable. Usage::

    python examples/05_stability_interval.py [OUT_DIR]    # default: ./stability

Writes OUT_DIR/spectral_radius.png (spectral radius against stiffness, boundary marked).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import flexctrl  # noqa: E402
from flexctrl.controllers import joint_pd, lqg, lqr_design  # noqa: E402
from flexctrl.io import atomic_write, png_bytes  # noqa: E402
from flexctrl.robustness import TruthPlants, spectral_radius, stability_interval  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else "stability")
links = [
    flexctrl.Link(length=0.5, flexural_rigidity=10.0, linear_density=1.0, joint_stiffness=200.0, hub_inertia=0.01,
                  damping_ratio=0.01),
    flexctrl.Link(length=0.4, flexural_rigidity=5.0, linear_density=0.8, joint_stiffness=100.0,
                  hub_inertia=0.005, hub_mass=0.5, damping_ratio=0.01),
]
arm = flexctrl.Arm(links=links, payload=flexctrl.Payload(mass=0.2, inertia=1e-4, offset=0.02))
design = flexctrl.coupled_model(arm, [0.0, 0.0], n_modes=2)
controllers = {
    "PD": joint_pd([8.0, 1.0], [2.5, 0.1], dt=0.002, n_joints=2),
    "LQI": lqg(lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3,
                                   "tip_deflection2": 1e3}, 1.0, dt=0.002, integral=True, integral_weight=100.0),
               sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"]),
}
plants = TruthPlants(arm, [0.0, 0.0], n_modes=3)
sigma = np.geomspace(50.0, 800.0, 25)
fig = Figure(figsize=(5.5, 3.5), layout="constrained")
ax = fig.add_subplot()
for name, ctl in controllers.items():
    si = stability_interval(ctl, arm, joint=0, n_modes_truth=3, plants=plants)
    lo = "none found" if si.lower is None else f"{si.lower:.6g}"
    hi = "none found" if si.upper is None else f"{si.upper:.6g}"
    print(f"{name}: stable for joint-1 stiffness from {lo} to {hi} N m/rad (nominal {si.nominal:g})")
    rho = [spectral_radius(ctl, plants, {0: s}) for s in sigma]
    line, = ax.semilogx(sigma, rho, label=name)
    for end in (si.lower, si.upper):
        if end is not None:
            ax.axvline(end, color=line.get_color(), ls=":")
ax.axhline(1.0, color="k", lw=0.8)
ax.axvline(200.0, color="grey", lw=0.8, ls="--")
ax.set_xlabel("joint 1 stiffness [N m/rad]")
ax.set_ylabel("spectral radius")
ax.legend()
atomic_write(out / "spectral_radius.png", png_bytes(fig))
