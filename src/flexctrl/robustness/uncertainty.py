"""Uncertain arm parameters: named ranges (and optional distributions) over an :class:`~flexctrl.params.Arm`.

A parameter is named by what it is and, for per-link quantities, the 1-based link (joint) it
belongs to, as a person reads it:

=========================  ===============================================  =========
name                       quantity                                         unit
=========================  ===============================================  =========
``joint_stiffness<j>``     sigma_j, joint j's shaft-to-link spring          N m/rad
``flexural_rigidity<j>``   EI_j of link j                                   N m^2
``linear_density<j>``      rho_j of link j                                  kg/m
``hub_inertia<j>``         J_h of actuator j                                kg m^2
``damping_ratio<j>``       modal damping ratio zeta of link j's modes       -
``payload_mass``           payload mass                                     kg
``payload_inertia``        payload inertia about its centre of mass         kg m^2
``payload_offset``         payload centre of mass beyond the last tip       m
=========================  ===============================================  =========

Each parameter has a range [low, high] that contains its nominal value (the arm the controller
was designed on). :meth:`Uncertainty.box` scales the ranges about the nominal by a factor k
(k = 1: the stated ranges), which is the box a robust stability margin is measured in.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import ParameterError
from ..params import Arm, Payload

__all__ = ["Uncertainty", "PARAMETER_KINDS", "parameter_value", "with_parameters"]

#: per-link parameter kinds (suffix: 1-based link number) and payload parameters (no suffix)
PARAMETER_KINDS = {
    "joint_stiffness": ("link", "joint_stiffness", "N m/rad"),
    "flexural_rigidity": ("link", "flexural_rigidity", "N m^2"),
    "linear_density": ("link", "linear_density", "kg/m"),
    "hub_inertia": ("link", "hub_inertia", "kg m^2"),
    "damping_ratio": ("link", "damping_ratio", "-"),
    "payload_mass": ("payload", "mass", "kg"),
    "payload_inertia": ("payload", "inertia", "kg m^2"),
    "payload_offset": ("payload", "offset", "m"),
}

_NAME = re.compile(r"^([a-z_]+?)(\d*)$")


def _parse(name: str, arm: Arm | None = None) -> tuple[str, int | None]:
    """(kind, 0-based link index or None) of a parameter name; ParameterError listing valid names."""
    m = _NAME.match(name) if isinstance(name, str) else None
    kind, num = (m.group(1), m.group(2)) if m else (None, "")
    if kind not in PARAMETER_KINDS:
        raise ParameterError(f"unknown uncertain parameter {name!r}; use one of "
                             f"{[k + ('<j>' if v[0] == 'link' else '') for k, v in PARAMETER_KINDS.items()]} "
                             "(j: 1-based link number, e.g. 'joint_stiffness1')")
    where = PARAMETER_KINDS[kind][0]
    if where == "link":
        if not num or int(num) < 1:
            raise ParameterError(f"uncertain parameter {name!r} needs its 1-based link number, e.g. '{kind}1'")
        j = int(num) - 1
        if arm is not None and j >= arm.n_links:
            raise ParameterError(f"uncertain parameter {name!r}: the arm has links 1..{arm.n_links}")
        return kind, j
    if num:
        raise ParameterError(f"uncertain parameter {name!r}: payload parameters take no number; use {kind!r}")
    if arm is not None and arm.payload is None:
        raise ParameterError(f"uncertain parameter {name!r}: the arm has no payload")
    return kind, None


def parameter_value(arm: Arm, name: str) -> float:
    """The value of parameter ``name`` (module table) in ``arm``."""
    kind, j = _parse(name, arm)
    where, attr, _ = PARAMETER_KINDS[kind]
    return float(getattr(arm.links[j] if where == "link" else arm.payload, attr))


def with_parameters(arm: Arm, values: Mapping[str, float]) -> Arm:
    """A copy of ``arm`` with the named parameters (module table) set to ``values``."""
    links = list(arm.links)
    payload = {} if arm.payload is None else dataclasses.asdict(arm.payload)
    for name, v in values.items():
        kind, j = _parse(name, arm)
        where, attr, _ = PARAMETER_KINDS[kind]
        if where == "link":
            links[j] = dataclasses.replace(links[j], **{attr: float(v)})
        else:
            payload[attr] = float(v)
    return dataclasses.replace(arm, links=tuple(links),
                               payload=None if arm.payload is None else Payload(**payload))


@dataclass(frozen=True)
class Uncertainty:
    """Ranges (and optionally distributions) of uncertain arm parameters.

    Parameters
    ----------
    ranges : mapping of str to (float, float)
        ``{name: (low, high)}`` in the parameter's SI unit (names and units: module table), low < high.
        Each range must contain the nominal value (checked by :meth:`check`).
    distributions : mapping of str to distribution, optional
        ``{name: LogNormal(...) | Uniform(...)}`` (:mod:`flexctrl.robustness.sweeps`) for Monte Carlo;
        a parameter without one is drawn uniformly from its range.

    Examples
    --------
    >>> Uncertainty({"joint_stiffness1": (100.0, 400.0), "payload_mass": (0.1, 0.3)}).names
    ('joint_stiffness1', 'payload_mass')
    """

    ranges: Mapping[str, tuple[float, float]]
    distributions: Mapping[str, object] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.ranges, Mapping) or not self.ranges:
            raise ParameterError(f"Uncertainty.ranges must be a non-empty {{name: (low, high)}} mapping, "
                                 f"got {self.ranges!r}")
        clean = {}
        for name, rng in self.ranges.items():
            _parse(name)
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise ParameterError(f"Uncertainty.ranges[{name!r}] must be (low, high), got {rng!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"Uncertainty.ranges[{name!r}] must be finite with low < high, got {rng!r}")
            clean[name] = (lo, hi)
        for name in self.distributions:
            if name not in clean:
                raise ParameterError(f"Uncertainty.distributions[{name!r}] has no range; add it to ranges")
        object.__setattr__(self, "ranges", clean)
        object.__setattr__(self, "distributions", dict(self.distributions))

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, in the order of every vector this class returns."""
        return tuple(self.ranges)

    @property
    def lower(self) -> np.ndarray:
        """Lower ends of the ranges, shape (n,)."""
        return np.array([r[0] for r in self.ranges.values()])

    @property
    def upper(self) -> np.ndarray:
        """Upper ends of the ranges, shape (n,)."""
        return np.array([r[1] for r in self.ranges.values()])

    def nominal(self, arm: Arm) -> np.ndarray:
        """The parameters' values in ``arm``, shape (n,)."""
        return np.array([parameter_value(arm, k) for k in self.names])

    def check(self, arm: Arm) -> None:
        """Raise ParameterError unless every range names a parameter of ``arm`` and contains its value."""
        for name, (lo, hi) in self.ranges.items():
            v = parameter_value(arm, name)
            if not lo <= v <= hi:
                raise ParameterError(f"Uncertainty.ranges[{name!r}] = ({lo:g}, {hi:g}) excludes the nominal "
                                     f"{v:g} ({PARAMETER_KINDS[_parse(name)[0]][2]}); choose a range containing it")

    def box(self, arm: Arm, k: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The ranges scaled by ``k`` about the nominal: [p0 - k (p0 - low), p0 + k (high - p0)].

        Lower ends of positive parameters are kept above 0 (clamped to 1e-12 of the nominal); payload
        mass and inertia stay >= 0, damping ratios in [0, 1); the payload offset is signed (an inboard
        centre of mass is admissible) and is not clamped.
        """
        if not (math.isfinite(k) and k >= 0):
            raise ParameterError(f"box scale k must be finite and >= 0, got {k!r}")
        p0 = self.nominal(arm)
        lo = p0 - k * (p0 - self.lower)
        hi = p0 + k * (self.upper - p0)
        for i, name in enumerate(self.names):
            kind = _parse(name)[0]
            if kind == "damping_ratio":
                lo[i], hi[i] = max(lo[i], 0.0), min(hi[i], 1.0 - 1e-9)
            elif kind == "payload_offset":
                continue
            elif kind in ("payload_mass", "payload_inertia"):
                lo[i] = max(lo[i], 0.0)
            else:
                lo[i] = max(lo[i], 1e-12 * p0[i])
        return lo, hi

    def scale_of(self, arm: Arm, values) -> float:
        """The smallest box scale k with ``values`` (shape (n,), ordered as :attr:`names`) in ``box(arm, k)``.

        k = max_i (p0_i - v_i) / (p0_i - low_i) for v_i below the nominal p0_i, (v_i - p0_i) /
        (high_i - p0_i) above it (a side of zero width counts as infinitely far when v moves
        that way); the inverse of :meth:`box` before its positivity clamps.
        """
        v = np.asarray(values, float).ravel()
        if v.shape != (len(self.names),):
            raise ParameterError(f"values must hold {len(self.names)} numbers ordered as {list(self.names)}, "
                                 f"got shape {v.shape}")
        p0 = self.nominal(arm)
        k = 0.0
        for vi, p, lo, hi in zip(v, p0, self.lower, self.upper):
            if vi == p:
                continue
            width = (p - lo) if vi < p else (hi - p)
            k = max(k, abs(vi - p) / width if width > 0 else math.inf)
        return k

    def sample(self, arm: Arm, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` Monte Carlo draws, shape (n, len(names)): parameter by parameter in :attr:`names` order.

        Each parameter is drawn ``n`` times from its distribution (a ``LogNormal`` median defaults
        to the nominal value in ``arm``), or uniformly on its range if it has none.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError(f"the number of samples must be an integer >= 1, got {n!r}")
        cols = []
        for name, (lo, hi) in self.ranges.items():
            dist = self.distributions.get(name)
            if dist is None:
                cols.append(rng.uniform(lo, hi, int(n)))
            elif callable(getattr(dist, "_draw", None)):
                cols.append(np.asarray(dist._draw(rng, int(n), parameter_value(arm, name)), float))
            else:
                raise ParameterError(f"Uncertainty.distributions[{name!r}] must be a LogNormal(...) or "
                                     f"Uniform(...) (flexctrl.robustness.sweeps), got {type(dist).__name__}")
        return np.column_stack(cols)

    def apply(self, arm: Arm, values) -> Arm:
        """``arm`` with the parameters set to ``values`` (shape (n,), ordered as :attr:`names`)."""
        values = np.asarray(values, float).ravel()
        if values.shape != (len(self.names),):
            raise ParameterError(f"values must hold {len(self.names)} numbers ordered as {list(self.names)}, "
                                 f"got shape {values.shape}")
        return with_parameters(arm, dict(zip(self.names, values)))
