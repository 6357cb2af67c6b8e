"""The tip body each link's mode problem sees (the lumping policy).

The modes of link i are computed with its shaft held still (the seed's problem) and its distal
structure replaced by a rigid tip body (M_L, J_L, MD). What that body is, is a modelling choice on
which published benchmarks differ, so it is an explicit, documented option:

* the distal structure (hub i+1: its mass and rotor inertia; links i+1..n as rigid bodies with
  their hubs; the payload) is frozen at a nominal configuration (``configuration``; joint angles in
  radians, default all zero = fully extended) and summed into one rigid body about link i's tip:
  M_L its mass, J_L its inertia about the tip point, MD its mass times the offset of its centre of
  mass along link i's tip tangent;
* ``include_first_moment=False`` drops MD (as in the clamped-mass models of De Luca & Siciliano 1991),
  keeping M_L and J_L about the tip point.

The last link sees only the payload (as a tip body about its tip point). Whatever the policy, the
modes are only a Ritz basis of the coupled model, whose energies are exact; a better lumping makes
fewer modes converge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..params import Arm, TipBody
from .arm.kinematics import rigid_chain

__all__ = ["LumpingPolicy", "lumped_tip_bodies"]


@dataclass(frozen=True, kw_only=True)
class LumpingPolicy:
    """How the distal structure of each link is lumped into its tip body.

    Parameters
    ----------
    include_first_moment : bool
        Keep MD (the first moment of the distal structure along the tip tangent). Default True.
    configuration : tuple of float or None
        Nominal joint angles [rad], one per link, at which the distal structure is frozen;
        None means all zero (the arm fully extended).
    """

    include_first_moment: bool = True
    configuration: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.include_first_moment, bool):
            raise ParameterError(
                f"LumpingPolicy.include_first_moment must be True or False, got {self.include_first_moment!r}"
            )
        if self.configuration is not None:
            cfg = tuple(float(v) for v in np.ravel(self.configuration))
            if not all(math.isfinite(v) for v in cfg):
                raise ParameterError(f"LumpingPolicy.configuration must be finite, got {cfg!r}")
            object.__setattr__(self, "configuration", cfg)


def _bodies_beyond(arm: Arm, i: int, angles: np.ndarray):
    """Mass, first moment (vector) and inertia about link i's tip of everything beyond link i.

    Coordinates: link i's tip frame (x along its tangent), distal links rigid at ``angles``
    (:func:`~flexctrl.models.arm.kinematics.rigid_chain` of links i+1..n from that tip).
    """
    mass = 0.0
    moment = np.zeros(2)
    inertia = 0.0  # about the tip point
    for body in rigid_chain(arm.links[i + 1:], arm.payload, angles[i + 1:]).bodies:
        mass += body.mass
        moment += body.mass * body.centre
        inertia += body.inertia + body.mass * body.centre @ body.centre  # parallel-axis theorem
    return mass, moment, inertia


def lumped_tip_bodies(arm: Arm, policy: LumpingPolicy | None = None) -> tuple[TipBody, ...]:
    """The tip body of every link's mode problem under ``policy`` (see module docstring).

    Returns
    -------
    tuple of TipBody
        One per link: M_L [kg], J_L about the tip point [kg m^2], MD along the tip tangent [kg m].
    """
    policy = policy or LumpingPolicy()
    n = arm.n_links
    if policy.configuration is None:
        angles = np.zeros(n)
    else:
        if len(policy.configuration) != n:
            raise ParameterError(
                f"LumpingPolicy.configuration has {len(policy.configuration)} angles for an arm of {n} "
                f"links; give one angle [rad] per link"
            )
        angles = np.asarray(policy.configuration)
    bodies = []
    for i in range(n):
        mass, moment, inertia = _bodies_beyond(arm, i, angles)
        md = float(moment[0]) if policy.include_first_moment else 0.0
        # signed: a distal centre of mass inboard of the tip (a folded configuration, a payload
        # with a negative offset) gives md < 0, which eqs. 24-25 and the count handle
        bodies.append(TipBody(mass=mass, inertia=inertia, first_moment=md))
    return tuple(bodies)
