"""Coupled-arm natural frequencies as functions of the unknowns, with exact eigenvalue derivatives.

The coupled model (:func:`flexctrl.coupled_model`, no gravity) at joint angles theta0 is
M(q0) q'' + K q = B tau, a Rayleigh-Ritz model in the basis of each link's clamped-shaft modes. Here
the basis is held fixed at a reference arm (the current estimate) while the energies follow the
unknowns exactly:

* joint stiffness sigma_j enters V only through the spring energy 1/2 sigma_j w_j'(0)^2, so in the
  fixed basis K(sigma_j) = K_ref + (sigma_j - sigma_j,ref) b_j b_j^T with b_j = Phi_j'(0) / l_j
  (the stiffness orthogonality of the modes, docs/theory.md section 6, splits K_ref = diag(m omega^2)
  into bending, K_bend = diag(m omega^2) - sigma_ref b b^T, and spring);
* EI_j scales link j's bending energy: K += (EI_j / EI_j,ref - 1) K_bend,j;
* payload mass, inertia and offset enter the kinetic energy directly (they are entries of the
  CasADi model's parameter vector), so M and dM/dp come from the model itself by automatic
  differentiation (exact).

At the reference the model is :func:`flexctrl.coupled_model` exactly; the fit re-centres the basis on
the estimate until it no longer moves (:mod:`.fit`). The eigenvalue derivative of the generalised
symmetric problem K v = lambda M v (v^T M v = 1) is d lambda = v^T (dK - lambda dM) v, and
f = sqrt(lambda) / (2 pi) gives df = d lambda / (8 pi^2 f). The derivative is exact for this Ritz
model; holding the basis fixed ignores only the basis' own sensitivity, which is of the order of the
Ritz truncation error (it shrinks as ``n_modes`` grows; compared in the tests).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
import scipy.linalg

from ..errors import ParameterError, SolverError
from ..models.arm import arm_dynamics
from ..models.lumping import LumpingPolicy
from ..params import Arm
from ..robustness.uncertainty import _parse, parameter_value
from .frequencies import CoupledArmMode

__all__ = ["FrozenBasisArm"]

_PAYLOAD = ("payload_mass", "payload_inertia", "payload_offset")


@functools.lru_cache(maxsize=16)
def _mass_functions(sym):
    """(q, p) -> M and (q, p) -> dvec(M)/d(payload mass, inertia, offset), built once per structure."""
    p = ca.SX.sym("p", sym.n_p)
    q = ca.SX.sym("q", sym.n_q)
    M = sym.mass_matrix(q, p)
    pay = ca.vertcat(*(p[sym.layout.globals[k].start] for k in _PAYLOAD))
    J = ca.jacobian(ca.vec(M), pay)
    return ca.Function("M", [q, p], [ca.densify(M)]), ca.Function("dM", [q, p], [ca.densify(J)])


class FrozenBasisArm:
    """Coupled-arm frequencies f(p) [Hz] and df/dp in the modal basis of a reference arm.

    Parameters
    ----------
    arm : Arm
        Reference arm (no gravity); the basis is its links' clamped-shaft modes.
    names : sequence of str
        Unknowns (``joint_stiffness<j>``, ``flexural_rigidity<j>``, ``payload_*``).
    n_modes : int or sequence of int
        Modes per link of the coupled model.
    lumping : LumpingPolicy, optional
    """

    def __init__(self, arm: Arm, names, *, n_modes, lumping: LumpingPolicy | None = None):
        if arm.gravity > 0:
            raise ParameterError("coupled-arm frequencies are supported without gravity only (gravity = 0)")
        self.arm, self.names = arm, tuple(names)
        self.dyn = arm_dynamics(arm, n_modes=n_modes, lumping=lumping)
        sym, lay = self.dyn.symbolic, self.dyn.symbolic.layout
        self._Mf, self._dMf = _mass_functions(sym)
        n, nq = arm.n_links, sym.n_q
        self.n = n
        self._p0 = np.array(self.dyn.parameters)
        self._ref = np.array([parameter_value(arm, k) for k in self.names])
        self._K0 = np.zeros((nq, nq))
        self._dK = {}
        off = n
        for i, (link, m) in enumerate(zip(arm.links, self.dyn.n_modes)):
            sl = slice(off, off + m)
            om = self.dyn.modal_frequencies[i]
            kdiag = np.diag(link.mass * om**2)
            b = self._p0[lay.links[i]["dphi_base"]] / link.length
            spring = np.outer(b, b)
            sigma = link.joint_stiffness
            self._K0[sl, sl] = kdiag
            Kspring, Kbend = np.zeros((nq, nq)), np.zeros((nq, nq))
            Kspring[sl, sl] = spring
            Kbend[sl, sl] = kdiag - (sigma * spring if math.isfinite(sigma) else 0.0)
            self._dK[f"joint_stiffness{i + 1}"] = Kspring
            self._dK[f"flexural_rigidity{i + 1}"] = Kbend / link.flexural_rigidity
            off += m
        self._pay_index = [lay.globals[k].start for k in _PAYLOAD]
        for k in self.names:
            kind, _ = _parse(k, arm)
            if not (kind in _PAYLOAD or k in self._dK):
                raise ParameterError(f"unknown {k!r} is not a parameter of the coupled-arm frequencies")

    def matrices(self, values, configuration):
        """M, K at the unknowns ``values`` and joint angles ``configuration``; dM (n_q^2, 3) for the payload."""
        K = self._K0.copy()
        p = self._p0.copy()
        for k, v, v0 in zip(self.names, values, self._ref):
            if k in self._dK:
                # linear in sigma and in EI (the bending block is proportional to EI)
                K += (v - v0) * self._dK[k]
            else:
                p[self._pay_index[_PAYLOAD.index(k)]] = v
        q0 = np.concatenate([np.asarray(configuration, float), np.zeros(self.dyn.n_q - self.n)])
        M = np.asarray(self._Mf(q0, p))
        dM = np.asarray(self._dMf(q0, p)) if any(k in _PAYLOAD for k in self.names) else None
        return 0.5 * (M + M.T), K, dM

    def frequencies(self, values, mode: CoupledArmMode, *, gradient: bool = True):
        """All flexible-mode frequencies [Hz] of the problem ``mode`` names, and df/dp (n_f, n_p)."""
        M, K, dM = self.matrices(values, mode.configuration)
        nq, n = K.shape[0], self.n
        sl = slice(0, nq) if mode.rotors == "free" else slice(n, nq)
        lam, V = scipy.linalg.eigh(K[sl, sl], M[sl, sl])
        if mode.rotors == "free":  # no gravity: the n_links rigid-body modes (lambda = 0) are dropped
            lam, V = lam[n:], V[:, n:]
        if np.any(lam <= 0):
            raise SolverError(f"{mode.describe()}: non-positive eigenvalue {lam.min():.3e} of (K, M)")
        f = np.sqrt(lam) / (2 * math.pi)
        if not gradient:
            return f, None
        G = np.zeros((f.size, len(self.names)))
        for c, k in enumerate(self.names):
            if k in self._dK:
                dK = self._dK[k][sl, sl]
                G[:, c] = np.einsum("ij,ik,kj->j", V, dK, V)
            else:
                dMk = dM[:, _PAYLOAD.index(k)].reshape(nq, nq, order="F")[sl, sl]
                G[:, c] = -lam * np.einsum("ij,ik,kj->j", V, dMk, V)
        return f, G / (8 * math.pi**2 * f[:, None])
