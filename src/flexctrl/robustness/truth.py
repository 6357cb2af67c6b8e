"""Truth plants at another joint stiffness: new frequency-equation roots and new mode shapes.

The robustness protocol (DESIGN section 4) evaluates a controller designed at the nominal stiffness
on a truth plant built for the true stiffness, with more modes than the design model. Changing
joint i's stiffness sigma_i changes only link i's mode problem (its K = sigma_i l_i / EI_i; the
tip bodies do not depend on stiffness), so :class:`TruthPlants` recomputes that link's modes and
re-evaluates the cached parameter-generic CasADi model: no symbolic rebuild per sample.

Per sample (the robustness sweeps' hot loop). The linearisation at a static equilibrium is exactly
the second-order model M q'' + D q' + K q = B tau (:mod:`flexctrl.models.linearize`), so a sample
needs only: the new link's wave numbers and modal integrals (:func:`flexctrl.modal.shapes.modal_integrals`,
compiled); without gravity the deflection-free operating point, with gravity the new static
deflection (Newton on dV/ddelta from the nominal one: a softer joint sags more, and K holds the
gravity stiffness there); M(q0), K and C(x0) from one CasADi Function of (parameters, q0) evaluated
into numpy buffers; and A = [[0, I], [-M^-1 K, -M^-1 D]], B = [0; M^-1 B_u]. The zero-order hold is
the exponential of the
(2 n_q + n_u) block matrix [[A, B], [0, 0]] dt (``scipy.linalg.expm``) written in mass-normalised
coordinates eta = L^T q (M = L L^T) with the velocities scaled by the fastest modal frequency: the
block then has norm ~omega_max dt instead of ~1e3 omega_max^2 dt (in q, hub inertias [kg m^2] and
modal masses [kg] differ by orders of magnitude), i.e. 2-3 squarings instead of ~20 (cheaper and
more accurate). Both are checked in the tests against the CasADi linearisation and ``control.c2d``
(to 1e-10).
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import scipy.linalg

from ..errors import ParameterError
from ..models.arm import arm_dynamics, global_parameters, link_parameters
from ..modal.shapes import modal_integrals
from ..models.linearize import CoupledModel, coupled_model, newton_deflection
from ..params import Arm, dimensionless_groups

__all__ = ["TruthPlants", "with_joint_stiffness", "zoh"]


def zoh(A: np.ndarray, B: np.ndarray, dt: float, *, n_q: int | None = None, velocity_scale: float | None = None):
    """Zero-order-hold discretisation (Ad, Bd) of x' = A x + B u over dt [s].

    ``expm([[A, B], [0, 0]] dt)``; for a second-order model (x = [q; q'], ``n_q`` positions) the
    velocities are first scaled by ``velocity_scale`` (a diagonal similarity, exact), which
    balances the block matrix (norm ~omega dt instead of omega^2 dt, so fewer squarings).
    """
    n, m = B.shape
    E = np.zeros((n + m, n + m))
    c = float(velocity_scale) if (n_q is not None and velocity_scale) else None
    E[:n, :n] = A
    E[:n, n:] = B
    if c is not None:
        # z = T x, T = diag(I, I / c): T A T^-1 and T B
        E[:n_q, n_q:n] *= c
        E[n_q:n, :n_q] /= c
        E[n_q:n, n:] /= c
    return _unscale(scipy.linalg.expm(E * dt), n, n_q, c)


def _unscale(F, n, n_q, c):
    Ad, Bd = F[:n, :n].copy(), F[:n, n:].copy()
    if c is not None:
        Ad[:n_q, n_q:] /= c
        Ad[n_q:, :n_q] *= c
        Bd[n_q:] *= c
    return Ad, Bd


def _validate(arm: Arm, stiffness: dict) -> None:
    n = len(arm.links)
    for j, sigma in stiffness.items():
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < n:
            raise ParameterError(f"joint must be an index in [0, {n - 1}], got {j!r}")
        if not (sigma > 0) or math.isnan(sigma) or math.isinf(sigma):
            raise ParameterError(f"joint_stiffness of joint {j + 1} (index {j}) must be finite and > 0 N m/rad, "
                                 f"got {sigma!r}")


def with_joint_stiffness(arm: Arm, stiffness: dict) -> Arm:
    """A copy of ``arm`` whose joints ``{index: sigma [N m/rad]}`` have new stiffnesses."""
    _validate(arm, stiffness)
    links = list(arm.links)
    for j, sigma in stiffness.items():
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
        self._x0 = np.asarray(self.nominal.x0)
        self._u0 = np.asarray(self.nominal.u0)
        self.output_names = tuple(self.nominal.ss.output_labels)
        self.n_q = self.nominal.dynamics.n_q
        self._build_functions()

    # ---------------------------------------------------------------- per-sample numerics
    def _build_functions(self):
        sym, lay = self._sym, self._sym.layout
        n, nq = self.arm.n_links, self.n_q
        self._p0 = lay.pack(self._values, global_parameters(self.arm))
        self._groups = [dimensionless_groups(l, t) for l, t in zip(self.arm.links, self._tips)]
        self._gravity = self.arm.gravity != 0.0
        p = ca.SX.sym("p", lay.size)
        q = ca.SX.sym("q", nq)
        # without gravity q0 is the same for every sample: a constant folds into the graph (15 us less)
        q_op = q if self._gravity else ca.DM(self._x0[:nq])
        x = ca.SX.sym("x", 2 * nq)
        C = ca.substitute(ca.jacobian(sym.outputs(x, p), x), x, ca.vertcat(q_op, ca.SX.zeros(nq)))
        K = sym.potential_hessian(q_op, p)
        outs = [ca.densify(v) for v in (sym.mass_matrix(q_op, p), K, C)]
        self._mkc_fn = ca.Function("truth_M_K_C", [p, q], ca.cse(outs), ["p", "q"], ["M", "K", "C"])
        if self._gravity:  # dV/ddelta and its Jacobian for the static deflection of each sample
            grad = sym.potential_gradient(q, p)[n:]
            self._eq_fn = ca.Function("truth_equilibrium", [p, q], [ca.densify(grad), ca.densify(K[n:, n:])],
                                      ["p", "q"], ["g", "H"])
            self._reach = sum(link.length for link in self.arm.links)
        self._ny = C.shape[0]
        self._Bu = np.zeros((nq, n))
        self._Bu[:n] = np.eye(n)
        self._link_offset = [int(v) for v in np.cumsum([n] + list(self.n_modes))[:-1]]
        self._d0 = np.zeros(nq)
        for j, (link, off, m) in enumerate(zip(self.arm.links, self._link_offset, self.n_modes)):
            self._d0[off:off + m] = 2.0 * link.damping_ratio * self._values[j]["omega"] * link.mass

    def _operating_point(self, p: np.ndarray) -> np.ndarray:
        """q0 of the truth plant with parameters p: the nominal one, re-equilibrated under gravity."""
        q = self._x0[:self.n_q].copy()
        if not self._gravity:
            return q
        n, m = self.arm.n_links, self.n_q - self.arm.n_links
        # a buffer bound to q itself (Newton updates q in place), made per call: sweeps on a thread
        # pool share one TruthPlants. (flexctrl._casadi.BufferedFunction would copy q in and g, H out
        # at every iteration: +110 us per sample, measured.)
        g, H = np.empty(m), np.empty((m, m))
        buf, run = self._eq_fn.buffer()
        buf.set_arg(0, memoryview(p))
        buf.set_arg(1, memoryview(q))
        buf.set_res(0, memoryview(g))
        buf.set_res(1, memoryview(H))  # symmetric: CasADi's column-major order does not matter

        def gradient_and_hessian(_q):  # _q is q, already bound to the buffer
            run()
            return g, H

        return newton_deflection(gradient_and_hessian, q, n, reach=self._reach)

    def _parameters(self, stiffness: dict):
        """Parameter vector and per-link modal frequencies [rad/s] with the new joint stiffnesses."""
        p = self._p0.copy()
        lay = self._sym.layout
        omegas = {}
        for j, sigma in stiffness.items():
            link, g = self.arm.links[j], self._groups[j]
            mi = modal_integrals(float(sigma) * link.length / link.flexural_rigidity, g.Lambda, g.Gamma, g.mu,
                                 n_modes=self.n_modes[j])
            omega = mi.alpha**2 / link.time_scale
            omegas[j] = omega
            sl = lay.links[j]
            p[sl["omega"]] = omega
            p[sl["int_phi"]] = mi.int_phi
            p[sl["int_x_phi"]] = mi.int_x_phi
            p[sl["phi_tip"]] = mi.phi_tip
            p[sl["dphi_tip"]] = mi.dphi_tip
            p[sl["dphi_base"]] = mi.dphi_base
            p[sl["ddphi_base"]] = mi.ddphi_base
            p[sl["int_phi_phi"]] = mi.int_phi_phi.ravel(order="F")
        return p, omegas

    def _raw(self, stiffness: dict):
        """M, diagonal of D, K, C at the operating point."""
        _validate(self.arm, stiffness)
        p, omegas = self._parameters(stiffness)
        # evaluate through a CasADi buffer straight into numpy memory (10x cheaper than a call
        # returning DMs); CasADi writes column-major, so fill transposed C-order arrays
        nq, nx = self.n_q, 2 * self.n_q
        Mt, Kt, Ct = np.empty((nq, nq)), np.empty((nq, nq)), np.empty((nx, self._ny))
        q0 = self._operating_point(p)
        buf, run = self._mkc_fn.buffer()
        buf.set_arg(0, memoryview(p))
        buf.set_arg(1, memoryview(q0))
        buf.set_res(0, memoryview(Mt))
        buf.set_res(1, memoryview(Kt))
        buf.set_res(2, memoryview(Ct))
        run()
        M = 0.5 * (Mt + Mt.T)
        K = 0.5 * (Kt + Kt.T)
        d = self._d0.copy()
        for j, om in omegas.items():
            off, m, link = self._link_offset[j], self.n_modes[j], self.arm.links[j]
            d[off:off + m] = 2.0 * link.damping_ratio * om * link.mass
        return M, d, K, Ct.T

    def second_order(self, stiffness: dict):
        """(M, D, K, B_u, C) of the truth plant at its operating point (static equilibrium).

        ``M q'' + D q' + K q = B_u tau``, ``y - y0 = C [q; q']`` (see :class:`CoupledModel`).
        """
        M, d, K, C = self._raw(stiffness)
        return M, np.diag(d), K, self._Bu.copy(), np.ascontiguousarray(C)

    def _first_order_blocks(self, stiffness: dict):
        M, d, K, C = self._raw(stiffness)
        Minv = np.linalg.inv(M)  # symmetric positive definite and well conditioned (a mass matrix)
        MK = Minv @ K
        MD = Minv * d  # M^-1 diag(d)
        MB = Minv[:, :self.arm.n_links]  # B_u = [I; 0]
        return MK, MD, MB, C

    def matrices(self, stiffness: dict):
        """Continuous (A, B, C) of the truth plant with joint stiffnesses ``{index: sigma}``."""
        MK, MD, MB, C = self._first_order_blocks(stiffness)
        nq = self.n_q
        A = np.zeros((2 * nq, 2 * nq))
        A[:nq, nq:] = np.eye(nq)
        A[nq:, :nq] = -MK
        A[nq:, nq:] = -MD
        B = np.zeros((2 * nq, MB.shape[1]))
        B[nq:] = MB
        return A, B, np.ascontiguousarray(C)

    def plant(self, stiffness: dict) -> CoupledModel:
        """The full :class:`CoupledModel` of the truth plant (for simulation)."""
        return coupled_model(with_joint_stiffness(self.arm, stiffness), self.configuration, n_modes=self.n_modes,
                             lumping=self.lumping)

    def discrete(self, stiffness: dict, dt: float):
        """ZOH-discretised (Ad, Bd, C) at period dt [s] (equal to ``control.c2d`` to ~1e-12)."""
        F, Tl, Tr, C = self._zoh_normalised(stiffness, dt)
        n = Tl.shape[0]
        return Tl @ F[:n, :n] @ Tr, Tl @ F[:n, n:], np.ascontiguousarray(C)

    def _zoh_normalised(self, stiffness: dict, dt: float):
        """exp([[A_z, B_z], [0, 0]] dt) in coordinates z = T^-1 x, T, T^-1 and C.

        z = [eta; eta' / c] with eta = L^T q (M = L L^T): the stiffness Ks = L^-1 K L^-T is
        symmetric with norm omega_max^2 and the velocities are scaled by c ~ omega_max, so the
        block matrix has norm ~omega_max dt (in x it is ~1e3 times larger: hub inertias and modal
        masses differ by orders of magnitude), i.e. 2-3 squarings instead of ~20.
        """
        M, d, K, C = self._raw(stiffness)
        nq, n, nu = self.n_q, 2 * self.n_q, self.arm.n_links
        L = np.linalg.cholesky(M)
        Li = np.linalg.inv(L)
        Ks = Li @ K @ Li.T
        Ds = (Li * d) @ Li.T
        c = math.sqrt(max(float(np.max(np.diag(Ks))), 1.0))
        E = np.zeros((n + nu, n + nu))
        E[:nq, nq:n] = np.eye(nq) * (c * dt)
        E[nq:n, :nq] = Ks * (-dt / c)
        E[nq:n, nq:n] = Ds * (-dt)
        E[nq:n, n:] = Li[:, :nu] * (dt / c)  # L^-1 B_u, B_u = [I; 0]
        F = scipy.linalg.expm(E)
        Tl = np.zeros((n, n))  # x = Tl z
        Tl[:nq, :nq] = Li.T
        Tl[nq:, nq:] = Li.T * c
        Tr = np.zeros((n, n))  # z = Tr x
        Tr[:nq, :nq] = L.T
        Tr[nq:, nq:] = L.T / c
        return F, Tl, Tr, C

    def discrete_similar(self, stiffness: dict, dt: float):
        """(Ad_z, Bd_z, C_z): the ZOH model in internal coordinates z = T^-1 x (similar to :meth:`discrete`).

        A state similarity leaves closed-loop eigenvalues and every transfer function unchanged,
        which is all the eigen-analysis and margins need; it skips the transformation back to x.
        """
        F, Tl, _, C = self._zoh_normalised(stiffness, dt)
        n = Tl.shape[0]
        return F[:n, :n], F[:n, n:], C @ Tl

    def nominal_arm_dynamics(self):
        """Nonlinear truth dynamics at the nominal stiffness."""
        return arm_dynamics(self.arm, n_modes=self.n_modes, lumping=self.lumping)
