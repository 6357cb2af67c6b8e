"""Truth plants at another joint stiffness: new frequency-equation roots and new mode shapes.

The robustness protocol (DESIGN section 4) evaluates a controller designed at the nominal stiffness
on a truth plant built for the true stiffness, with more modes than the design model. Changing
joint i's stiffness sigma_i changes only link i's mode problem (its K = sigma_i l_i / EI_i; the
tip bodies do not depend on stiffness), so :class:`TruthPlants` recomputes that link's modes and
re-evaluates the cached parameter-generic CasADi linearisation: no symbolic rebuild per sample.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np

from ..errors import ParameterError
from ..models.arm import arm_dynamics, global_parameters, link_parameters
from ..models.linearize import CoupledModel, coupled_model
from ..params import Arm

__all__ = ["TruthPlants", "with_joint_stiffness"]


def with_joint_stiffness(arm: Arm, stiffness: dict) -> Arm:
    """A copy of ``arm`` whose joints ``{index: sigma [N m/rad]}`` have new stiffnesses."""
    links = list(arm.links)
    for j, sigma in stiffness.items():
        if not isinstance(j, (int, np.integer)) or not 0 <= j < len(links):
            raise ParameterError(f"joint must be an index in [0, {len(links) - 1}], got {j!r}")
        if not (sigma > 0) or math.isnan(sigma):
            raise ParameterError(f"joint_stiffness of joint {j} must be > 0 N m/rad, got {sigma!r}")
        links[j] = dataclasses.replace(links[j], joint_stiffness=float(sigma))
    return dataclasses.replace(arm, links=tuple(links))


class TruthPlants:
    """Linear truth plants of ``arm`` at ``configuration`` for any joint stiffnesses.

    Parameters
    ----------
    arm : Arm
        Nominal arm.
    configuration : array_like, shape (n_links,)
        Joint angles [rad] of the linearisation.
    n_modes : int or sequence of int
        Truth-model modes per link (more than the design model's).
    lumping : LumpingPolicy, optional
        As in :func:`flexctrl.coupled_model`.
    """

    def __init__(self, arm: Arm, configuration, *, n_modes, lumping=None):
        self.arm = arm
        self.configuration = np.asarray(configuration, dtype=float)
        self.lumping = lumping
        self.nominal = coupled_model(arm, configuration, n_modes=n_modes, lumping=lumping)
        dyn = self.nominal.dynamics
        self.n_modes = dyn.n_modes
        self._sym = dyn.symbolic
        self._tips = dyn.tip_bodies
        self._values = [link_parameters(l, t, m)[2] for l, t, m in zip(arm.links, self._tips, self.n_modes)]
        self._fast = arm.gravity == 0.0  # without gravity the operating point is deflection-free
        self._x0 = np.asarray(self.nominal.x0)
        self._u0 = np.asarray(self.nominal.u0)
        self.output_names = tuple(self.nominal.ss.output_labels)

    def matrices(self, stiffness: dict):
        """Continuous (A, B, C) of the truth plant with joint stiffnesses ``{index: sigma}``."""
        arm = with_joint_stiffness(self.arm, stiffness)
        if not self._fast:
            m = coupled_model(arm, self.configuration, n_modes=self.n_modes, lumping=self.lumping)
            return np.asarray(m.ss.A), np.asarray(m.ss.B), np.asarray(m.ss.C)
        values = list(self._values)
        for j in stiffness:
            values[j] = link_parameters(arm.links[j], self._tips[j], self.n_modes[j])[2]
        p = self._sym.layout.pack(values, global_parameters(arm))
        A, B, C = self._sym.linearization(self._x0, self._u0, p)
        return np.asarray(A), np.asarray(B), np.asarray(C)

    def plant(self, stiffness: dict) -> CoupledModel:
        """The full :class:`CoupledModel` of the truth plant (for simulation)."""
        return coupled_model(with_joint_stiffness(self.arm, stiffness), self.configuration, n_modes=self.n_modes,
                             lumping=self.lumping)

    def discrete(self, stiffness: dict, dt: float):
        """ZOH-discretised (Ad, Bd, C) at period dt [s]."""
        A, B, C = self.matrices(stiffness)
        sys = control.c2d(control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1]))), dt, method="zoh")
        return np.asarray(sys.A), np.asarray(sys.B), C

    def nominal_arm_dynamics(self):
        """Nonlinear truth dynamics at the nominal stiffness."""
        return arm_dynamics(self.arm, n_modes=self.n_modes, lumping=self.lumping)
