"""Layout of the arm model's numbers: the flat parameter vector ``p`` and the signal names.

The symbolic model (:mod:`.dynamics`) depends only on the arm's *structure* (modes per link); every
number enters through ``p``, whose layout is fixed here: per link the scalars
:data:`LINK_SCALARS`, the per-mode vectors :data:`LINK_VECTORS` (length m_i each) and the
``int_phi_phi`` matrix (m_i x m_i, column-major), then the globals :data:`GLOBALS`. Numpy only
(no CasADi), so the design loader can name signals without loading the numerical back end.
"""

from __future__ import annotations

import numbers
from typing import Sequence

import numpy as np

from ...errors import ParameterError

__all__ = ["ParameterLayout", "normalise_n_modes", "state_names", "input_names", "output_names",
           "LINK_SCALARS", "LINK_VECTORS", "GLOBALS"]

#: per-link scalars of p: length [m], rho [kg/m], J_h [kg m^2], hub mass [kg], zeta [-]
LINK_SCALARS = ("length", "linear_density", "hub_inertia", "hub_mass", "damping_ratio")
#: per-link, per-mode vectors of p: omega [rad/s] and the modal integrals / end values of Phi_j
LINK_VECTORS = ("omega", "int_phi", "int_x_phi", "phi_tip", "dphi_tip", "dphi_base", "ddphi_base")
#: global scalars of p: payload mass [kg], inertia [kg m^2], offset [m], gravity g [m/s^2]
GLOBALS = ("payload_mass", "payload_inertia", "payload_offset", "gravity")


class ParameterLayout:
    """Offsets of every named parameter in the flat vector p (one layout per arm structure).

    Parameters
    ----------
    n_modes : tuple of int
        Modes m_i per link.

    Attributes
    ----------
    links : list of dict
        Per link, ``name -> slice`` into p (names :data:`LINK_SCALARS`, :data:`LINK_VECTORS`,
        ``"int_phi_phi"``).
    globals : dict
        ``name -> slice`` of :data:`GLOBALS`.
    size : int
        Length n_p of p.
    """

    def __init__(self, n_modes: tuple[int, ...]):
        self.n_modes = n_modes
        self.links: list[dict[str, slice]] = []
        k = 0
        for m in n_modes:
            entry = {}
            for name in LINK_SCALARS:
                entry[name] = slice(k, k + 1)
                k += 1
            for name in LINK_VECTORS:
                entry[name] = slice(k, k + m)
                k += m
            entry["int_phi_phi"] = slice(k, k + m * m)
            k += m * m
            self.links.append(entry)
        self.globals = {}
        for name in GLOBALS:
            self.globals[name] = slice(k, k + 1)
            k += 1
        self.size = k

    def pack(self, links: list[dict[str, object]], globals_: dict[str, float]) -> np.ndarray:
        """p, shape (size,), from per-link value dicts and the globals (matrices column-major)."""
        p = np.empty(self.size)
        for entry, values in zip(self.links, links):
            for name, sl in entry.items():
                p[sl] = np.ravel(np.asarray(values[name], dtype=float), order="F")
        for name, sl in self.globals.items():
            p[sl] = globals_[name]
        return p


def normalise_n_modes(n_modes, n_links: int) -> tuple[int, ...]:
    """Validate ``n_modes`` (an int for every link, or one int per link) into a tuple.

    Raises
    ------
    ParameterError
        If it is not an integer >= 1 or a sequence of ``n_links`` such integers.
    """
    def bad(extra: str):
        return ParameterError(
            f"n_modes must be an integer >= 1 (the same for every link) or a sequence of {n_links} "
            f"integers >= 1 (one per link), got {n_modes!r}: {extra}"
        )

    def as_int(v) -> int:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
            raise bad(f"{v!r} is not an integer")
        if int(v) < 1:
            raise bad(f"{v!r} < 1; every link needs at least one mode")
        return int(v)

    if isinstance(n_modes, (numbers.Integral, np.integer)) and not isinstance(n_modes, (bool, np.bool_)):
        return (as_int(n_modes),) * n_links
    if isinstance(n_modes, (str, bytes)) or not isinstance(n_modes, (Sequence, np.ndarray)):
        raise bad("give an int or a list of ints")
    values = tuple(np.ravel(np.asarray(n_modes, dtype=object)))
    if len(values) != n_links:
        raise bad(f"its length {len(values)} differs from the arm's {n_links} links")
    return tuple(as_int(v) for v in values)


def state_names(n_modes: tuple[int, ...]) -> tuple[str, ...]:
    """``theta{i}``, ``delta{i}_{j}``, then the same with ``_dot`` (x = [q; qdot])."""
    pos = [f"theta{i + 1}" for i in range(len(n_modes))]
    pos += [f"delta{i + 1}_{j + 1}" for i, m in enumerate(n_modes) for j in range(m)]
    return tuple(pos + [f"{s}_dot" for s in pos])


def input_names(n_links: int) -> tuple[str, ...]:
    """``tau{i}``, the actuator torques [N m]."""
    return tuple(f"tau{i + 1}" for i in range(n_links))


def output_names(n_links: int) -> tuple[str, ...]:
    """The outputs of :class:`~flexctrl.models.arm.ArmDynamics`, link by link, then ``ee_x, ee_y``."""
    names = []
    for i in range(1, n_links + 1):
        names += [f"theta{i}", f"theta{i}_dot", f"joint_deflection{i}", f"base_curvature{i}",
                  f"tip_deflection{i}"]
    return tuple(names + ["ee_x", "ee_y"])
