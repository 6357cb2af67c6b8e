"""Per-link model: hub, elastic joint and the link's eq. 30 modes (DESIGN 2.2).

Link ``index`` of an arm, its base fixed (the links before it held still), its distal structure
lumped into a tip body (:mod:`.lumping`). Shaft angle theta [rad] (hub inertia J_h, torque tau
[N m]); deflection w(x, t) = sum_j Phi_j(x / l) q_j(t) in the shaft frame, q_j [m], with the
modes of the seed's problem (shaft held still, spring sigma at the base, tip body at the end):

    [ J_h + I_o   h^T ] [theta'']   [ 0   0  ] [theta'  ]   [ 0     0       ] [theta]   [1]
    [ h           m I ] [q''    ] + [ 0   Dq ] [q'      ] + [ 0  m Omega^2  ] [q    ] = [0] tau

m = rho l; I_o = rho l^3 / 3 + J_L + 2 MD l + M_L l^2 (link and tip body about the joint);
h_j = rho l^2 [int X Phi_j + Lambda Phi_j(1) + Gamma Phi_j'(1) + mu (Phi_j'(1) + Phi_j(1))];
Omega = diag(omega_j), omega_j = alpha_j^2 / tau; Dq = diag(2 zeta omega_j m) (modal damping).
The mode equations give omega_j^2 h_j = sigma phi_j'(0), the spring moment of mode j.

Signals are named as in :func:`flexctrl.coupled_model` (one scheme, k = index + 1 the 1-based link
number): states theta{k}, delta{k}_1..delta{k}_n (the modal coordinates q_j), then their rates
theta{k}_dot, delta{k}_j_dot. Input: tau{k}. Outputs (SI):

=================== ====== ===============================================================
name                unit   meaning
=================== ====== ===============================================================
theta{k}            rad    hub (shaft) angle
theta{k}_dot        rad/s  hub rate
joint_deflection{k} rad    spring deflection w'(0) = sum Phi_j'(0) q_j / l
base_curvature{k}   1/m    w''(0) = sum Phi_j''(0) q_j / l^2 (strain = curvature * distance
                           from the neutral axis)
tip_deflection{k}   m      w(l) = sum Phi_j(1) q_j
tip_position{k}     m      l theta + w(l), the tip's arc position (linear; the coupled model's
                           end effector is ee_x, ee_y instead)
=================== ====== ===============================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ..errors import ParameterError
from ..modal.shapes import ModeShapes, mode_shapes
from ..params import Arm, TipBody, dimensionless_groups
from .lumping import LumpingPolicy, lumped_tip_bodies

__all__ = ["LinkModel", "link_model", "second_order_to_state_space"]


def _check_n_modes(n_modes, name="n_modes") -> int:
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ParameterError(f"{name} must be an integer >= 1, got {n_modes!r}")
    return int(n_modes)


def second_order_to_state_space(M, D, K, B, Cq, Cv, *, states, inputs, outputs, name=None):
    """python-control StateSpace of M q'' + D q' + K q = B u with outputs y = Cq q + Cv q'.

    State x = [q; q'] (positions first); A = [[0, I], [-M^-1 K, -M^-1 D]], B = [0; M^-1 B].
    """
    n = M.shape[0]
    Minv_K = np.linalg.solve(M, K)  # M, D, K: mass, damping, stiffness matrices
    Minv_D = np.linalg.solve(M, D)
    Minv_B = np.linalg.solve(M, B)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv_K, -Minv_D]])
    Bs = np.vstack([np.zeros_like(B), Minv_B])
    C = np.hstack([Cq, Cv])
    Dd = np.zeros((C.shape[0], B.shape[1]))
    return control.ss(A, Bs, C, Dd, states=states, inputs=inputs, outputs=outputs, name=name)


@dataclass(frozen=True, kw_only=True, eq=False)
class LinkModel:
    """The per-link model of one link (see module docstring).

    Attributes
    ----------
    ss : control.StateSpace
        States ``theta, q1..qn, theta_dot, q1_dot..qn_dot``; input ``tau``; named outputs.
    M, D, K : numpy.ndarray, shape (n + 1, n + 1)
        Second-order mass [kg m^2 | kg m | kg], damping and stiffness matrices in (theta, q) (K is
        the stiffness matrix, not the dimensionless joint stiffness of the groups).
    B : numpy.ndarray, shape (n + 1, 1)
        Input matrix (torque on theta).
    Cq, Cv : numpy.ndarray, shape (n_outputs, n + 1)
        Outputs y = Cq (theta, q) + Cv (theta_dot, q_dot).
    modes : ModeShapes
        The eq. 30 modes used.
    tip : TipBody
        The tip body the modes were computed with.
    omega : numpy.ndarray, shape (n,)
        Clamped-shaft modal frequencies alpha_j^2 / tau [rad/s].
    h : numpy.ndarray, shape (n,)
        Rigid-flexible coupling h_j [kg m].
    index : int
        Which link of the arm.
    """

    ss: control.StateSpace
    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    B: np.ndarray
    Cq: np.ndarray
    Cv: np.ndarray
    modes: ModeShapes
    tip: TipBody
    omega: np.ndarray
    h: np.ndarray
    index: int

    def free_frequencies(self) -> np.ndarray:
        """Natural frequencies [rad/s] of the free (torque-less) model, ascending, rigid 0 first."""
        w2 = np.linalg.eigvals(np.linalg.solve(self.M, self.K)).real
        return np.sqrt(np.clip(np.sort(w2), 0.0, None))


def link_model(arm: Arm, index: int, *, n_modes: int, lumping: LumpingPolicy | None = None) -> LinkModel:
    """Per-link model of link ``index`` (0-based) of ``arm`` with ``n_modes`` eq. 30 modes.

    Parameters
    ----------
    arm : Arm
        The arm; link ``index``'s distal structure is lumped into its tip body by ``lumping``.
    index : int
        0-based link index.
    n_modes : int
        Number of flexible modes, >= 1.
    lumping : LumpingPolicy, optional
        Tip-body policy (default: first moment included, arm fully extended).

    Returns
    -------
    LinkModel
    """
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be a flexctrl.Arm, got {type(arm).__name__}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < arm.n_links:
        raise ParameterError(f"index must be an integer in [0, {arm.n_links - 1}], got {index!r}")
    n = _check_n_modes(n_modes)
    link = arm.links[index]
    tip = lumped_tip_bodies(arm, lumping)[index]
    groups = dimensionless_groups(link, tip)  # holds the dimensionless stiffness, not a matrix
    modes = mode_shapes(*groups.as_tuple(), n_modes=n)
    l, rho = link.length, link.linear_density
    m = rho * l
    omega = modes.alpha**2 / link.time_scale
    h = rho * l**2 * (modes.int_x_phi + groups.Lambda * modes.phi_tip + groups.Gamma * modes.dphi_tip
                      + groups.mu * (modes.dphi_tip + modes.phi_tip))
    I_o = rho * l**3 / 3.0 + tip.inertia + 2.0 * tip.first_moment * l + tip.mass * l**2
    mass = np.zeros((n + 1, n + 1))
    mass[0, 0] = link.hub_inertia + I_o
    mass[0, 1:] = mass[1:, 0] = h
    mass[1:, 1:] = m * modes.mass_matrix  # the identity to rounding: eq. 30 with P = 1
    stiffness = np.zeros_like(mass)
    stiffness[1:, 1:] = m * np.diag(omega**2)
    damping = np.zeros_like(mass)
    damping[1:, 1:] = np.diag(2.0 * link.damping_ratio * omega * m)
    B = np.zeros((n + 1, 1))
    B[0, 0] = 1.0
    z = np.zeros(n + 1)
    rows_q = [
        np.r_[1.0, np.zeros(n)], z, np.r_[0.0, modes.dphi_base / l], np.r_[0.0, modes.ddphi_base / l**2],
        np.r_[0.0, modes.phi_tip], np.r_[l, modes.phi_tip],
    ]
    rows_v = [z, np.r_[1.0, np.zeros(n)], z, z, z, z]
    k = index + 1
    outputs = [f"theta{k}", f"theta{k}_dot", f"joint_deflection{k}", f"base_curvature{k}", f"tip_deflection{k}",
               f"tip_position{k}"]
    Cq, Cv = np.array(rows_q), np.array(rows_v)
    states = [f"theta{k}"] + [f"delta{k}_{j + 1}" for j in range(n)]
    states += [s + "_dot" for s in states]
    ss = second_order_to_state_space(mass, damping, stiffness, B, Cq, Cv, states=states, inputs=[f"tau{k}"],
                                     outputs=outputs, name=f"link{index + 1}")
    for a in (mass, damping, stiffness, B, Cq, Cv, omega, h):
        a.setflags(write=False)
    return LinkModel(ss=ss, M=mass, D=damping, K=stiffness, B=B, Cq=Cq, Cv=Cv, modes=modes, tip=tip, omega=omega, h=h,
                     index=index)
