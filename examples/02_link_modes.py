"""Modal analysis of one flexible link with an elastic joint and an offset payload.

Builds a :class:`flexctrl.Link` (SI units) and the rigid :class:`flexctrl.TipBody` at its tip,
computes the seed's dimensionless groups (eqs. 9-12) and time scale (eq. 3), the certified wave
numbers (eq. 21) and natural frequencies in rad/s and Hz, and the eq. 30-normalised mode shapes;
prints a table, checks orthonormality, and saves a plot of the modes.

Usage::

    python examples/02_link_modes.py [OUT_DIR]        # default: ./link-modes

Writes OUT_DIR/link_modes.png. Runs headless (matplotlib's Agg backend).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display needed

import numpy as np  # noqa: E402

import flexctrl  # noqa: E402
from flexctrl.plotting import plot_mode_shapes  # noqa: E402

N_MODES = 6


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path("link-modes")
    out.mkdir(parents=True, exist_ok=True)

    # An aluminium strip 1 m x 40 mm x 3 mm on a geared motor through a compliant coupling.
    link = flexctrl.Link(
        length=1.0,                # l [m]
        flexural_rigidity=6.3,     # EI [N m^2]: E = 70 GPa, I = 40 mm (3 mm)^3 / 12
        linear_density=0.324,      # rho [kg/m]: 2700 kg/m^3 x 40 mm x 3 mm
        joint_stiffness=50.0,      # sigma [N m/rad]
        hub_inertia=0.02,          # J_h [kg m^2] (not used by the mode problem: shaft held still)
    )
    # Payload of 0.2 kg, centroidal inertia 1e-4 kg m^2, centre of mass 50 mm beyond the tip along
    # the tangent. About the tip point: J_L = J_c + m d^2 (parallel axes) and MD = m d, so the body
    # is admissible by construction (M_L J_L - MD^2 = M_L J_c >= 0).
    m_p, J_c, d = 0.2, 1e-4, 0.05
    tip = flexctrl.TipBody(mass=m_p, inertia=J_c + m_p * d**2, first_moment=m_p * d)

    g = flexctrl.dimensionless_groups(link, tip)  # K, Lambda, Gamma, mu (eqs. 9-12)
    tau = link.time_scale                         # tau = l^2 sqrt(rho / EI) [s] (eq. 3)
    print(f"link: l = {link.length} m, EI = {link.flexural_rigidity} N m^2, rho = {link.linear_density} kg/m, "
          f"sigma = {link.joint_stiffness} N m/rad")
    print(f"tip body: M_L = {tip.mass} kg, J_L = {tip.inertia:.4g} kg m^2, MD = {tip.first_moment:.4g} kg m")
    print(f"groups: K = {g.K:.6g}, Lambda = {g.Lambda:.6g}, Gamma = {g.Gamma:.6g}, mu = {g.mu:.6g}; "
          f"tau = {tau:.6g} s")

    # Certified wave numbers (Wittrick-Williams) and the frequencies omega = alpha^2 / tau.
    alpha = flexctrl.wave_numbers(*g.as_tuple(), n_modes=N_MODES)
    omega = flexctrl.wave_number_to_rad_per_s(alpha, link)
    f_hz = flexctrl.wave_number_to_hz(alpha, link)
    # The same link with a rigid coupling (K = inf) and with a free hinge (K = 0), for comparison;
    # with K = 0 the first wave number is the rigid-body mode, alpha = 0 exactly.
    alpha_rigid = flexctrl.wave_numbers(np.inf, g.Lambda, g.Gamma, g.mu, n_modes=N_MODES)
    alpha_pinned = flexctrl.wave_numbers(0.0, g.Lambda, g.Gamma, g.mu, n_modes=N_MODES)

    # Eq. 30-normalised modes (P = 1): the mass inner products are the identity, the stiffness ones
    # diag(alpha^4); in SI units every mode's modal mass is the link mass rho l.
    modes = flexctrl.mode_shapes(*g.as_tuple(), n_modes=N_MODES)
    err_m = np.max(np.abs(modes.mass_matrix - np.eye(N_MODES)))
    err_k = np.max(np.abs(modes.stiffness_matrix - np.diag(alpha**4))) / alpha[-1] ** 4

    print()
    print(f"{'mode':>4} {'alpha':>12} {'omega [rad/s]':>14} {'f [Hz]':>10} {'f, K=inf [Hz]':>14} "
          f"{'f, K=0 [Hz]':>12} {'Phi_j(1)':>9} {'dPhi_j(0)':>10}")
    f_rigid = flexctrl.wave_number_to_hz(alpha_rigid, link)
    f_pinned = flexctrl.wave_number_to_hz(alpha_pinned, link)
    for j in range(N_MODES):
        print(f"{j + 1:>4} {alpha[j]:>12.8f} {omega[j]:>14.6g} {f_hz[j]:>10.5g} {f_rigid[j]:>14.5g} "
              f"{f_pinned[j]:>12.5g} {modes.phi_tip[j]:>9.4f} {modes.dphi_base[j]:>10.4f}")
    print("Phi_j(1): tip deflection, dPhi_j(0) = Phi_j'(0): joint (spring) deflection, per unit modal "
          "coordinate; the K=inf and K=0 columns are the same tip body on a rigid and on a free base")
    print()
    print(f"orthonormality: max |M - I| = {err_m:.1e}, max |S - diag(alpha^4)| / alpha_max^4 = {err_k:.1e}; "
          f"modal mass rho l = {link.mass:g} kg")

    fig = plot_mode_shapes(modes, length=link.length)
    path = out / "link_modes.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
