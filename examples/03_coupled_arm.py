"""The coupled two-link arm: nonlinear CasADi model, linearisation, and mode-count convergence.

Usage::

    python examples/03_coupled_arm.py [OUT_DIR]        # default: ./coupled-arm

Prints the linearised natural frequencies for 1..4 modes per link (they converge from above, the
modes being a Ritz basis) and writes OUT_DIR/mode_convergence.png.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import flexctrl  # noqa: E402
from flexctrl.io import png_bytes, atomic_write  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else "coupled-arm")
links = [
    flexctrl.Link(length=0.5, flexural_rigidity=10.0, linear_density=1.0, joint_stiffness=200.0, hub_inertia=0.01),
    flexctrl.Link(length=0.4, flexural_rigidity=5.0, linear_density=0.8, joint_stiffness=100.0,
                  hub_inertia=0.005, hub_mass=0.5),
]
arm = flexctrl.Arm(links=links, payload=flexctrl.Payload(mass=0.2, inertia=1e-4, offset=0.02))

rows = []
for m in (1, 2, 3, 4):
    model = flexctrl.coupled_model(arm, [0.0, np.pi / 3], n_modes=m)
    f = model.natural_frequencies[2:5] / (2 * np.pi)  # the first two are the rigid joints
    rows.append(np.pad(f, (0, 3 - f.size), constant_values=np.nan))
    print(f"{m} mode(s)/link: states {model.ss.nstates:>2}, flexible frequencies [Hz] "
          + ", ".join(f"{v:9.5f}" for v in f))

dyn = model.dynamics
M = np.asarray(dyn.mass_matrix(np.r_[0.0, 0.3, np.zeros(dyn.n_q - 2)]))
print("mass matrix symmetric positive definite:", bool(np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)))

fig = Figure(figsize=(5, 3.5), layout="constrained")
ax = fig.add_subplot()
rows = np.array(rows)
for j in range(3):
    ax.plot([1, 2, 3, 4], rows[:, j], "o-", label=f"flexible mode {j + 1}")
ax.set_xlabel("modes per link")
ax.set_ylabel("frequency [Hz]")
ax.legend()
atomic_write(out / "mode_convergence.png", png_bytes(fig))
