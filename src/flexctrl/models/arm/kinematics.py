"""Planar kinematics of the serial chain: the one copy (used by the energies, the lumping, the loader).

A chain of n links, link i of length l_i, starts at the origin along the x axis. Its frame angles
and joint positions are (DESIGN §2.3)

    phi_i = phi_{i-1} + s_{i-1} + theta_i,          phi_0 = s_0 = 0,
    r_{i+1} = r_i + R(phi_i) [l_i, w_i],            r_1 = 0,

with theta_i the joint angle [rad] (shaft i relative to its stator, which turns with the previous
tip's slope), w_i the tip deflection of link i in its own frame [m] and s_i = w_i'(l_i) its tip
slope [rad]; R(phi) is the rotation by phi. The tip tangent of the last link points at
``psi = phi_n + s_n``. A point of link i at abscissa x with deflection w is
``r_i + R(phi_i) [x, w]``. For a rigid chain (w = s = 0) phi_i is the cumulative sum of the
joint angles.

With rates (theta_i', w_i', s_i') the velocities follow from the same recursion:
``phi_i' = phi_{i-1}' + s_{i-1}' + theta_i'`` and ``r_{i+1}' = r_i' + R(phi_i) [-phi_i' w_i,
phi_i' l_i + w_i']``. They are propagated by hand rather than by automatic differentiation
because the CasADi graphs come out smaller (the energies are differentiated twice more).

:func:`planar_chain` works on Python/numpy floats and on CasADi SX scalars alike (the formula is
written once; only cos and sin are taken from the back end of the inputs), so this module does not
import CasADi unless it is given CasADi values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError

__all__ = ["ChainPose", "planar_chain", "RigidMass", "RigidChain", "rigid_chain"]


@dataclass(frozen=True, kw_only=True, eq=False)
class ChainPose:
    """Frame angles, joint positions (and optionally velocities) of a planar chain.

    Scalars are floats or CasADi SX, matching the inputs of :func:`planar_chain`; a position or
    velocity is a pair ``(x, y)`` [m] or [m/s] in the base frame.

    Attributes
    ----------
    frame_angles : tuple
        phi_i [rad], one per link.
    cos, sin : tuple
        cos(phi_i), sin(phi_i) (computed once; the energies reuse them).
    joints : tuple of pairs
        r_i, the base of link i (r_1 = origin), one per link.
    tip : pair
        r_{n+1} = p_n(l_n), the deformed tip of the last link (the end effector).
    tip_angle : scalar
        psi = phi_n + s_n [rad], the direction of the last tip's tangent.
    frame_rates, joint_velocities, tip_velocity, tip_rate
        phi_i' [rad/s], r_i' [m/s], r_{n+1}' [m/s] and psi' [rad/s]; None without rates.
    """

    frame_angles: tuple
    cos: tuple
    sin: tuple
    joints: tuple
    tip: tuple
    tip_angle: object
    frame_rates: tuple | None = None
    joint_velocities: tuple | None = None
    tip_velocity: tuple | None = None
    tip_rate: object = None

    def point(self, i: int, x, w=0.0) -> tuple:
        """Position of the point of link i (0-based) at abscissa x [m] with deflection w [m]."""
        (rx, ry), c, s = self.joints[i], self.cos[i], self.sin[i]
        return (rx + (c * x - s * w), ry + (s * x + c * w))

    def along_tip(self, offset) -> tuple[tuple, tuple | None]:
        """(position, velocity or None) of the point ``offset`` [m] beyond the tip along its tangent."""
        cos, sin = _trig(self.tip_angle)
        cp, sp = cos(self.tip_angle), sin(self.tip_angle)
        position = (self.tip[0] + offset * cp, self.tip[1] + offset * sp)
        if self.tip_velocity is None:
            return position, None
        k = offset * self.tip_rate
        return position, (self.tip_velocity[0] + k * (-sp), self.tip_velocity[1] + k * cp)


def _is_casadi(value) -> bool:
    return type(value).__module__.split(".")[0] == "casadi"


def _trig(*values):
    """(cos, sin) of the back end of ``values``: CasADi's for SX/MX, numpy's otherwise."""
    if any(_is_casadi(v) for v in values):
        import casadi  # only reached with CasADi values, so CasADi is loaded already

        return casadi.cos, casadi.sin
    return np.cos, np.sin


def planar_chain(lengths, joint_angles, *, tip_deflections=None, tip_slopes=None, joint_rates=None,
                 tip_deflection_rates=None, tip_slope_rates=None) -> ChainPose:
    """Frame angles and joint positions of the planar chain of the module docstring.

    Parameters
    ----------
    lengths : sequence of scalar
        l_i [m], one per link.
    joint_angles : sequence of scalar
        theta_i [rad] (relative angles).
    tip_deflections, tip_slopes : sequence of scalar, optional
        w_i(l_i) [m] and w_i'(l_i) [rad] in link i's frame; default 0 (a rigid chain).
    joint_rates, tip_deflection_rates, tip_slope_rates : sequence of scalar, optional
        theta_i' [rad/s], w_i(l_i)' [m/s], w_i'(l_i)' [rad/s]; give ``joint_rates`` to get the
        velocities (the other two then default to 0).

    Returns
    -------
    ChainPose

    Raises
    ------
    ParameterError
        If the sequences differ in length.
    """
    n = len(lengths)
    zeros = (0.0,) * n
    w = zeros if tip_deflections is None else tuple(tip_deflections)
    slopes = zeros if tip_slopes is None else tuple(tip_slopes)
    angles = tuple(joint_angles)
    rated = joint_rates is not None
    rates = tuple(joint_rates) if rated else zeros
    w_dot = zeros if tip_deflection_rates is None else tuple(tip_deflection_rates)
    s_dot = zeros if tip_slope_rates is None else tuple(tip_slope_rates)
    for name, seq in (("joint_angles", angles), ("tip_deflections", w), ("tip_slopes", slopes),
                      ("joint_rates", rates), ("tip_deflection_rates", w_dot), ("tip_slope_rates", s_dot)):
        if len(seq) != n:
            raise ParameterError(f"planar_chain: {name} has {len(seq)} entries for {n} links; give one per link")
    cos, sin = _trig(*lengths, *angles, *w, *slopes, *rates, *w_dot, *s_dot)
    phi = phidot = slope = slope_dot = 0.0
    r, rdot = (0.0, 0.0), (0.0, 0.0)
    out = {"frame_angles": [], "cos": [], "sin": [], "joints": [], "frame_rates": [], "joint_velocities": []}
    for i in range(n):
        # the stator of joint i turns with the previous tip's slope
        phi = phi + slope + angles[i]
        phidot = phidot + slope_dot + rates[i]
        c, s = cos(phi), sin(phi)
        for key, value in (("frame_angles", phi), ("cos", c), ("sin", s), ("joints", r),
                           ("frame_rates", phidot), ("joint_velocities", rdot)):
            out[key].append(value)
        l = lengths[i]
        r = (r[0] + (c * l - s * w[i]), r[1] + (s * l + c * w[i]))
        if rated:
            v = (-phidot * w[i], phidot * l + w_dot[i])  # tip velocity relative to r_i, link frame
            rdot = (rdot[0] + (c * v[0] - s * v[1]), rdot[1] + (s * v[0] + c * v[1]))
        slope, slope_dot = slopes[i], s_dot[i]
    pose = {key: tuple(value) for key, value in out.items()}
    if not rated:
        pose.update(frame_rates=None, joint_velocities=None)
    return ChainPose(**pose, tip=r, tip_angle=phi + slope, tip_velocity=rdot if rated else None,
                     tip_rate=phidot + slope_dot if rated else None)


@dataclass(frozen=True, kw_only=True)
class RigidMass:
    """One rigid body of :func:`rigid_chain`.

    Attributes
    ----------
    name : str
        ``"hub{k}"``, ``"link{k}"`` (1-based within the chain given) or ``"payload"``.
    link : int
        0-based link it belongs to: joints 0..link move it (a hub sits at its link's joint, the
        payload belongs to the last link).
    mass : float
        [kg].
    inertia : float
        [kg m^2] about its own centre (a hub's rotor inertia, l^2/12 of a uniform link).
    centre : numpy.ndarray, shape (2,)
        [m] centre of mass in the chain's base frame.
    """

    name: str
    link: int
    mass: float
    inertia: float
    centre: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class RigidChain:
    """The rigid chain of :func:`rigid_chain`: its pose and its bodies (hubs, links, payload)."""

    pose: ChainPose
    bodies: tuple[RigidMass, ...]


def rigid_chain(links, payload, joint_angles) -> RigidChain:
    """Undeformed chain ``links`` (``Link`` objects) with ``payload`` at joint angles ``joint_angles``.

    Hub k is a point mass ``hub_mass`` with rotor inertia ``hub_inertia`` at joint k, link k a
    uniform rod (mass rho l, centre at l/2), the payload (``Payload`` or None) centred ``offset``
    beyond the last tip along its tangent. The chain starts at the origin along x: for an arm's
    links i+1..n this is link i's tip frame (the lumping), for all links the base frame.

    Parameters
    ----------
    links : sequence of Link
    payload : Payload or None
    joint_angles : sequence of float
        theta_k [rad], one per link.

    Returns
    -------
    RigidChain

    Examples
    --------
    Gravity torque on joint i (g along -y) of everything it carries::

        chain = rigid_chain(arm.links, arm.payload, angles)
        tau_i = g * sum(b.mass * (b.centre[0] - chain.pose.joints[i][0])
                        for b in chain.bodies if b.link >= i)
    """
    angles = tuple(float(a) for a in np.ravel(joint_angles))
    pose = planar_chain([link.length for link in links], angles)
    bodies = []
    for k, link in enumerate(links):
        bodies.append(RigidMass(name=f"hub{k + 1}", link=k, mass=link.hub_mass, inertia=link.hub_inertia,
                                centre=np.array(pose.joints[k])))
        bodies.append(RigidMass(name=f"link{k + 1}", link=k, mass=link.mass, inertia=link.mass * link.length**2 / 12.0,
                                centre=np.array(pose.point(k, 0.5 * link.length))))
    if payload is not None:
        centre, _ = pose.along_tip(payload.offset)
        bodies.append(RigidMass(name="payload", link=max(len(links) - 1, 0), mass=payload.mass,
                                inertia=payload.inertia, centre=np.array(centre)))
    return RigidChain(pose=pose, bodies=tuple(bodies))
