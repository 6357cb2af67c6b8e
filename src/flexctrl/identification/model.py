"""The forward model of an identification: unknowns -> predicted frequencies [Hz] and their Jacobian.

Clamped-link modes are evaluated exactly (certified roots of eq. 25 at the unknowns, derivatives by
the implicit function theorem, :mod:`.link`); coupled-arm modes by the fixed-basis Ritz model of
:mod:`.coupled`, whose basis :meth:`FrequencyModel.recentre` moves to the current estimate.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..models.lumping import LumpingPolicy
from ..params import Arm
from .coupled import FrozenBasisArm
from .frequencies import ClampedLinkMode, CoupledArmMode
from .link import link_frequency
from .unknowns import arm_with

__all__ = ["FrequencyModel"]


class FrequencyModel:
    """Predicted frequencies f(p) [Hz], shape (m,), and df/dp, shape (m, n), of the measured modes.

    Parameters
    ----------
    arm : Arm
        The arm with every known parameter; the unknowns' values in it are the start.
    measured : tuple of MeasuredFrequency
    names : tuple of str
        Unknowns.
    n_modes : int or sequence of int
        Modes per link of the coupled model (coupled measurements only).
    lumping : LumpingPolicy, optional
    """

    def __init__(self, arm: Arm, measured, names, *, n_modes, lumping: LumpingPolicy | None = None):
        self.arm, self.measured, self.names = arm, tuple(measured), tuple(names)
        self.n_modes, self.lumping = n_modes, lumping or LumpingPolicy()
        self._coupled = [k for k, m in enumerate(self.measured) if isinstance(m.mode, CoupledArmMode)]
        self._groups: dict = {}
        for k in self._coupled:
            m = self.measured[k].mode
            self._groups.setdefault((m.configuration, m.rotors), []).append(k)
        self._frozen = None
        self.reference = None

    @property
    def has_coupled(self) -> bool:
        """Whether any measured mode is a coupled-arm mode (then the basis can be re-centred)."""
        return bool(self._coupled)

    def recentre(self, values) -> None:
        """Move the coupled model's modal basis to the unknowns ``values`` (no-op without coupled modes)."""
        if self._coupled:
            self._frozen = FrozenBasisArm(arm_with(self.arm, self.names, values), self.names,
                                          n_modes=self.n_modes, lumping=self.lumping)
        self.reference = np.array(values, dtype=float)

    def evaluate(self, values, *, gradient: bool = True):
        """(f [Hz], df/dp) at the unknowns ``values`` (shape (n,))."""
        if self.reference is None:
            self.recentre(values)
        m, n = len(self.measured), len(self.names)
        f, J = np.empty(m), np.empty((m, n))
        arm = arm_with(self.arm, self.names, values)
        for k, meas in enumerate(self.measured):
            if isinstance(meas.mode, ClampedLinkMode):
                fk, gk = link_frequency(arm, meas.mode.link, meas.mode.mode, self.names if gradient else (),
                                        lumping=self.lumping)
                f[k] = fk
                J[k] = gk if gradient else 0.0
        for rows in self._groups.values():
            mode = self.measured[rows[0]].mode
            fc, Jc = self._frozen.frequencies(values, mode, gradient=gradient)
            for k in rows:
                j = self.measured[k].mode.mode - 1
                if j >= fc.size:
                    raise ParameterError(f"{self.measured[k].mode.describe()}: the coupled model has only "
                                         f"{fc.size} flexible modes; raise n_modes")
                f[k] = fc[j]
                J[k] = Jc[j] if gradient else 0.0
        return f, J
