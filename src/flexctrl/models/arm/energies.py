"""Kinetic and potential energy of the coupled arm (DESIGN §2.3), as CasADi SX expressions.

With ``v = [-phidot w, phidot x + wdot]`` (velocity of a link point relative to ``r_i``, in the
link frame), ``|pdot|^2 = |rdot|^2 + 2 rdot . R(phi) v + |v|^2`` is integrated in closed form over
the uniform link with the modal integrals of :class:`~flexctrl.modal.ModeShapes` (``int rho``,
``int rho x``, ``int rho x^2``, ``int rho Phi_j``, ``int rho x Phi_j``, ``int rho Phi_j Phi_k``), so
the link's kinetic energy is exact for the chosen basis. Rigid bodies:

* hub i: rotor inertia ``J_h`` about its shaft, angular velocity ``phidot_i``; for i >= 2 the
  actuator mass ``hub_mass`` is a point mass at ``r_i`` (link 1's actuator is fixed to the ground);
* payload: mass, inertia about its centre of mass, centre at ``p_n(l_n) + offset * t`` with ``t``
  the deformed tip tangent at angle ``psi = phi_n + w_n'(l_n)``; it rotates at ``psidot``.

``V = sum_ij 1/2 m_i omega_ij^2 delta_ij^2`` (link bending plus joint spring: the modes were
computed with the spring) plus gravity ``g`` along -y on links, hubs and payload. The frames,
joint positions and velocities come from :func:`.kinematics.planar_chain`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .kinematics import ChainPose, planar_chain
from .layout import ParameterLayout

__all__ = ["ArmEnergies", "arm_energies"]


@dataclass(frozen=True, eq=False)
class ArmEnergies:
    """T(q, qdot), V(q) and the per-mode damping coefficients, as SX expressions.

    Attributes
    ----------
    kinetic : casadi.SX
        T [J].
    potential : casadi.SX
        V [J] (elastic including the joint springs, plus gravity).
    damping : casadi.SX, shape (n_q,)
        Coefficients of the generalised damping force ``-damping * qdot``: 0 on the joints,
        ``2 zeta_i omega_ij rho_i l_i`` on mode j of link i [N s/m].
    outputs : casadi.SX, shape (5 n_links + 2,)
        The signals of :class:`~flexctrl.models.arm.ArmDynamics` (same order as its output names).
    """

    kinetic: ca.SX
    potential: ca.SX
    damping: ca.SX
    outputs: ca.SX


def _modal_tip(P: dict, l, d, dd) -> dict:
    """Tip deflection w(l), slope w'(l) and their rates of one link from its modal coordinates."""
    return dict(w=ca.dot(P["phi_tip"], d), w_dot=ca.dot(P["phi_tip"], dd),
                slope=ca.dot(P["dphi_tip"], d) / l, slope_dot=ca.dot(P["dphi_tip"], dd) / l)


def _link_kinetic(P: dict, pose: ChainPose, i: int, d, dd):
    """Kinetic energy of link i (closed-form modal integrals, module docstring) plus its hub's rotor."""
    l, rho = P["length"], P["linear_density"]
    mass = rho * l
    S_x = rho * l**2 / 2
    S_xx = rho * l**3 / 3
    S_w = mass * ca.dot(P["int_phi"], d)
    S_wd = mass * ca.dot(P["int_phi"], dd)
    S_xwd = rho * l**2 * ca.dot(P["int_x_phi"], dd)
    Pmat = ca.reshape(P["int_phi_phi"], d.shape[0], d.shape[0])
    S_ww = mass * ca.bilin(Pmat, d, d)
    S_wdwd = mass * ca.bilin(Pmat, dd, dd)
    c, s, phidot = pose.cos[i], pose.sin[i], pose.frame_rates[i]
    rdot = pose.joint_velocities[i]
    # base velocity in the link frame (R(phi)^T rdot)
    a1 = c * rdot[0] + s * rdot[1]
    a2 = -s * rdot[0] + c * rdot[1]
    speed2 = rdot[0] ** 2 + rdot[1] ** 2
    T = 0.5 * (mass * speed2 + 2 * (a1 * (-phidot * S_w) + a2 * (phidot * S_x + S_wd))
               + phidot**2 * (S_ww + S_xx) + 2 * phidot * S_xwd + S_wdwd)
    T += 0.5 * P["hub_inertia"] * phidot**2
    if i > 0:  # link 1's actuator is fixed to the ground: its mass never moves
        T += 0.5 * P["hub_mass"] * speed2
    return T


def _link_potential(P: dict, pose: ChainPose, i: int, d, g):
    """Elastic (modes with the joint spring) and gravity potential of link i and its hub."""
    l, rho = P["length"], P["linear_density"]
    mass = rho * l
    c, s, r = pose.cos[i], pose.sin[i], pose.joints[i]
    V = g * (mass * r[1] + s * (rho * l**2 / 2) + c * (mass * ca.dot(P["int_phi"], d)))
    if i > 0:
        V += g * P["hub_mass"] * r[1]
    return V + 0.5 * mass * ca.dot(P["omega"] ** 2, d**2)


def _link_outputs(P: dict, q, qd, i: int, d, tip: dict) -> list:
    """theta, theta_dot, joint deflection w'(0), base curvature w''(0), tip deflection w(l) of link i."""
    l = P["length"]
    return [q[i], qd[i], ca.dot(P["dphi_base"], d) / l, ca.dot(P["ddphi_base"], d) / l**2, tip["w"]]


def arm_energies(q: ca.SX, qd: ca.SX, p: ca.SX, layout: ParameterLayout) -> ArmEnergies:
    """T, V, damping and outputs of the arm structure ``layout.n_modes`` in q, qdot and p.

    Parameters
    ----------
    q, qd : casadi.SX, shape (n_q,)
        Generalised coordinates ``(theta_1..theta_n, delta_11..delta_nm_n)`` and their rates.
    p : casadi.SX, shape (layout.size,)
        Parameter vector (:class:`~.layout.ParameterLayout`).
    layout : ParameterLayout

    Returns
    -------
    ArmEnergies
    """
    n_modes = layout.n_modes
    n = len(n_modes)
    params, coords, rates, tips = [], [], [], []
    k = n
    for i, m in enumerate(n_modes):
        P = {name: p[sl] for name, sl in layout.links[i].items()}
        d, dd = q[k:k + m], qd[k:k + m]
        k += m
        params.append(P)
        coords.append(d)
        rates.append(dd)
        tips.append(_modal_tip(P, P["length"], d, dd))
    pose = planar_chain([P["length"] for P in params], [q[i] for i in range(n)],
                        tip_deflections=[t["w"] for t in tips], tip_slopes=[t["slope"] for t in tips],
                        joint_rates=[qd[i] for i in range(n)], tip_deflection_rates=[t["w_dot"] for t in tips],
                        tip_slope_rates=[t["slope_dot"] for t in tips])
    g = p[layout.globals["gravity"]]
    T, V, damping, outputs = 0, 0, [], []
    for i, P in enumerate(params):
        T += _link_kinetic(P, pose, i, coords[i], rates[i])
        V += _link_potential(P, pose, i, coords[i], g)
        damping.append(2 * P["damping_ratio"] * (P["linear_density"] * P["length"]) * P["omega"])
        outputs += _link_outputs(P, q, qd, i, coords[i], tips[i])
    # payload: rigid body beyond the deformed tip, along its tangent
    mp = p[layout.globals["payload_mass"]]
    Jp = p[layout.globals["payload_inertia"]]
    centre, centre_dot = pose.along_tip(p[layout.globals["payload_offset"]])
    T += 0.5 * mp * (centre_dot[0] ** 2 + centre_dot[1] ** 2) + 0.5 * Jp * pose.tip_rate**2
    V += g * mp * centre[1]
    outputs += [pose.tip[0], pose.tip[1]]
    return ArmEnergies(kinetic=T, potential=V, damping=ca.vertcat(ca.SX.zeros(n), *damping),
                       outputs=ca.vertcat(*outputs))
