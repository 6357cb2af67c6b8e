"""Physical parameters in SI units and the seed's dimensionless groups.

A link is an Euler-Bernoulli beam of length ``l`` [m], flexural rigidity ``EI`` [N m^2] and linear
density ``rho`` [kg/m], tied to its actuator's gearhead shaft by a rotational spring of stiffness
``sigma`` [N m/rad]. The rigid body at its distal end (the next hub and everything beyond it, or the
payload) is a :class:`TipBody`. The seed's dimensionless groups (eqs. 9-12) are

    K = sigma l / EI,  Lambda = M_L / (rho l),  Gamma = J_L / (rho l^3),  mu = MD / (rho l^2)

and its time scale (eq. 3) is ``tau = l^2 sqrt(rho / EI)`` [s]; a dimensionless wave number
``alpha`` (eq. 21) is the natural frequency ``omega = alpha^2 / tau`` [rad/s].

Every class here is a frozen, keyword-only dataclass validated at construction: a wrong value
raises :class:`flexctrl.errors.ParameterError` (a ``ValueError``) naming the field.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import InadmissibleTipBodyError, ParameterError

__all__ = [
    "Link",
    "Payload",
    "Arm",
    "TipBody",
    "DimensionlessGroups",
    "dimensionless_groups",
    "time_scale",
    "wave_number_to_rad_per_s",
    "wave_number_to_hz",
    "rad_per_s_to_wave_number",
]


def _check(name: str, value: float, *, positive: bool = False, allow_inf: bool = False,
           signed: bool = False, owner: str = "") -> float:
    """Return ``value`` as float after checking it; raise ParameterError naming ``name``.

    Accepted types: Python int and float, numpy integer and floating scalars (and 0-d real
    arrays). Strings, bools and other objects are refused rather than coerced: ``float('1.0')``
    or ``float(True)`` would hide a mistake in the caller.
    """
    where = f"{owner}.{name}" if owner else name
    ok = isinstance(value, (numbers.Real, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if not ok and isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        ok = True
    if not ok:
        raise ParameterError(
            f"{where} must be a real number (int or float), got {value!r} of type {type(value).__name__}; "
            "pass a number, not a string or bool"
        )
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not (allow_inf and v > 0)):
        extra = " (math.inf is allowed and means rigid)" if allow_inf else ""
        raise ParameterError(f"{where} must be finite{extra}, got {v!r}")
    if positive and not v > 0:
        raise ParameterError(f"{where} must be > 0, got {v!r}; give a positive value in SI units")
    if not positive and not signed and v < 0:
        raise ParameterError(f"{where} must be >= 0, got {v!r}; give a non-negative value in SI units")
    return v


@dataclass(frozen=True, kw_only=True)
class TipBody:
    """Rigid body carried at a link's distal end, as the link's mode problem sees it.

    Parameters
    ----------
    mass : float
        M_L [kg], >= 0.
    inertia : float
        J_L [kg m^2], rotary inertia about the tip point (not about the body's centre of mass), >= 0.
    first_moment : float
        MD [kg m], mass times the signed offset of the centre of mass along the tip tangent:
        positive beyond the tip, negative inboard of it (eqs. 24-25 and the Wittrick-Williams count
        hold for either sign of an admissible body).

    Notes
    -----
    The body is physically admissible when its mass matrix ``[[M_L, MD], [MD, J_L]]`` is positive
    semidefinite, i.e. ``M_L * J_L >= MD**2``; that is checked here.
    """

    mass: float = 0.0
    inertia: float = 0.0
    first_moment: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass", "inertia"):
            object.__setattr__(self, name, _check(name, getattr(self, name), owner="TipBody"))
        object.__setattr__(self, "first_moment",
                           _check("first_moment", self.first_moment, signed=True, owner="TipBody"))
        if self.mass * self.inertia < self.first_moment**2 * (1 - 1e-12):
            raise InadmissibleTipBodyError(
                f"TipBody(mass={self.mass}, inertia={self.inertia}, first_moment="
                f"{self.first_moment}) has mass*inertia < first_moment**2: its mass matrix is not "
                "positive semidefinite; the inertia about the tip must be at least "
                f"first_moment**2/mass = {self.first_moment**2 / self.mass if self.mass else math.inf:g} kg m^2"
            )


@dataclass(frozen=True, kw_only=True)
class Link:
    """One flexible link with its actuator (SI units).

    Parameters
    ----------
    length : float
        l [m], > 0.
    flexural_rigidity : float
        EI [N m^2], > 0.
    linear_density : float
        rho [kg/m], > 0.
    joint_stiffness : float
        sigma [N m/rad], >= 0: the rotational spring between the actuator's gearhead shaft and the
        link's base; ``math.inf`` is a rigid (clamped) connection, 0 a pinned one.
    hub_inertia : float
        J_h [kg m^2], > 0: rotor and gearhead inertia reflected to the shaft.
    hub_mass : float, optional
        [kg], >= 0: the actuator's mass, carried at the tip of the previous link (ignored for the
        first link, whose actuator is fixed to the ground).
    damping_ratio : float, optional
        zeta [-] in [0, 1): modal damping ratio of every flexible mode of this link.
    """

    length: float
    flexural_rigidity: float
    linear_density: float
    joint_stiffness: float
    hub_inertia: float
    hub_mass: float = 0.0
    damping_ratio: float = 0.0

    def __post_init__(self) -> None:
        for name in ("length", "flexural_rigidity", "linear_density", "hub_inertia"):
            object.__setattr__(self, name, _check(name, getattr(self, name), positive=True, owner="Link"))
        object.__setattr__(self, "joint_stiffness",
                           _check("joint_stiffness", self.joint_stiffness, allow_inf=True, owner="Link"))
        object.__setattr__(self, "hub_mass", _check("hub_mass", self.hub_mass, owner="Link"))
        z = _check("damping_ratio", self.damping_ratio, owner="Link")
        if z >= 1.0:
            raise ParameterError(f"Link.damping_ratio must be in [0, 1), got {z!r}")
        object.__setattr__(self, "damping_ratio", z)

    @property
    def mass(self) -> float:
        """Link mass rho*l [kg] (also the modal mass of every eq. 31-normalised mode)."""
        return self.linear_density * self.length

    @property
    def time_scale(self) -> float:
        """tau = l^2 sqrt(rho/EI) [s] (eq. 3)."""
        return time_scale(self)

    def groups(self, tip: TipBody | None = None) -> "DimensionlessGroups":
        """Dimensionless groups (eqs. 9-12) of this link with tip body ``tip``."""
        return dimensionless_groups(self, tip)


@dataclass(frozen=True, kw_only=True)
class Payload:
    """Rigid payload at the end effector.

    Parameters
    ----------
    mass : float
        [kg], >= 0.
    inertia : float
        [kg m^2], >= 0, about the payload's own centre of mass.
    offset : float, optional
        [m]: signed distance of the centre of mass from the last link's tip along its tangent,
        positive beyond the tip, negative inboard of it (e.g. a gripper mounted over the link's
        end). Its tip body has first moment ``mass * offset`` of the same sign.
    """

    mass: float
    inertia: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass", "inertia"):
            object.__setattr__(self, name, _check(name, getattr(self, name), owner="Payload"))
        object.__setattr__(self, "offset", _check("offset", self.offset, signed=True, owner="Payload"))

    def tip_body(self) -> TipBody:
        """The payload as a tip body about the last link's tip point (parallel-axis theorem)."""
        return TipBody(mass=self.mass, inertia=self.inertia + self.mass * self.offset**2,
                       first_moment=self.mass * self.offset)


@dataclass(frozen=True, kw_only=True)
class Arm:
    """A planar serial arm of flexible links.

    Parameters
    ----------
    links : sequence of Link
        At least one; link 0 is driven by the ground-fixed actuator.
    payload : Payload or None
        Rigid payload at the tip of the last link.
    gravity : float
        g [m/s^2], >= 0, acting in the arm's plane along -y (0 for a horizontal plane).
    """

    links: tuple[Link, ...]
    payload: Payload | None = None
    gravity: float = 0.0

    def __post_init__(self) -> None:
        links = tuple(self.links) if isinstance(self.links, Sequence) else self.links
        if not isinstance(links, tuple) or len(links) == 0:
            raise ParameterError(
                f"Arm.links must be a non-empty sequence of Link, got {self.links!r}; "
                "pass links=[Link(...), ...]"
            )
        for i, link in enumerate(links):
            if not isinstance(link, Link):
                raise ParameterError(f"Arm.links[{i}] must be a Link, got {type(link).__name__}")
        if self.payload is not None and not isinstance(self.payload, Payload):
            raise ParameterError(f"Arm.payload must be a Payload or None, got {type(self.payload).__name__}")
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "gravity", _check("gravity", self.gravity, owner="Arm"))

    @property
    def n_links(self) -> int:
        """Number of links."""
        return len(self.links)


@dataclass(frozen=True, kw_only=True)
class DimensionlessGroups:
    """The seed's dimensionless groups of one link (eqs. 9-12).

    Attributes
    ----------
    K : float
        sigma l / EI (eq. 9); ``inf`` for a clamped base.
    Lambda : float
        M_L / (rho l) (eq. 12).
    Gamma : float
        J_L / (rho l^3) (eq. 10).
    mu : float
        MD / (rho l^2) (eq. 11), signed like the first moment MD.

    Pass it whole to :func:`~flexctrl.modal.roots.wave_numbers` (``wave_numbers(groups,
    n_modes=6)``), :func:`~flexctrl.modal.shapes.mode_shapes` or
    :func:`~flexctrl.modal.roots.count_wave_numbers_below`, which validate it.
    """

    K: float
    Lambda: float = 0.0
    Gamma: float = 0.0
    mu: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(K, Lambda, Gamma, mu)."""
        return (self.K, self.Lambda, self.Gamma, self.mu)


def dimensionless_groups(link: Link, tip: TipBody | None = None) -> DimensionlessGroups:
    """Dimensionless groups K, Lambda, Gamma, mu (eqs. 9-12) of ``link`` carrying ``tip``."""
    tip = tip or TipBody()
    l, EI, rho = link.length, link.flexural_rigidity, link.linear_density
    return DimensionlessGroups(
        K=link.joint_stiffness * l / EI,
        Lambda=tip.mass / (rho * l),
        Gamma=tip.inertia / (rho * l**3),
        mu=tip.first_moment / (rho * l**2),
    )


def time_scale(link: Link) -> float:
    """tau = l^2 sqrt(rho / EI) [s] (eq. 3)."""
    return link.length**2 * math.sqrt(link.linear_density / link.flexural_rigidity)


def wave_number_to_rad_per_s(alpha, link: Link) -> np.ndarray:
    """Natural frequency omega = alpha^2 / tau [rad/s] of dimensionless wave numbers ``alpha``."""
    return np.asarray(alpha, dtype=float) ** 2 / time_scale(link)


def wave_number_to_hz(alpha, link: Link) -> np.ndarray:
    """Natural frequency f = alpha^2 / (2 pi tau) [Hz] of dimensionless wave numbers ``alpha``."""
    return wave_number_to_rad_per_s(alpha, link) / (2 * math.pi)


def rad_per_s_to_wave_number(omega, link: Link) -> np.ndarray:
    """Dimensionless wave number alpha = sqrt(omega tau) of a frequency ``omega`` [rad/s]."""
    omega = np.asarray(omega, dtype=float)
    if np.any(omega < 0):
        raise ParameterError(f"omega must be >= 0 rad/s, got {omega!r}")
    return np.sqrt(omega * time_scale(link))
