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

A sample is a dict of joint stiffnesses ``{joint index: sigma}`` (the sweeps' historical form) and/or
of named uncertain parameters ``{name: value}`` (:mod:`flexctrl.robustness.uncertainty`, e.g.
``{"payload_mass": 0.3, "flexural_rigidity2": 4.0}``). Any parameter other than a joint stiffness
may change every link's mode problem (a distal mass changes the proximal links' tip bodies), so
such a sample recomputes the tip bodies and the modes of every link whose dimensionless groups or
time scale moved, and writes the link and payload numbers into the parameter vector: still one
evaluation of the same CasADi Functions, no symbolic rebuild. :meth:`TruthPlants.linear_plant`
assembles a :class:`~flexctrl.models.linearize.CoupledModel` from these matrices for simulation,
without building a nonlinear model.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Mapping

import casadi as ca
import numpy as np
import control
import scipy.linalg
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dtrtri as _dtrtri

from ..errors import ParameterError
from ..models.arm import arm_dynamics, global_parameters, link_parameters
from ..modal.shapes import modal_integrals
from ..models.linearize import CoupledModel, coupled_model, newton_deflection
from ..models.lumping import lumped_tip_bodies
from ..params import Arm, dimensionless_groups
from .uncertainty import PARAMETER_KINDS, _parse, with_parameters

__all__ = ["TruthPlants", "with_joint_stiffness", "plants_for_controller"]


def _validate(arm: Arm, stiffness: dict) -> None:
    n = len(arm.links)
    for j, sigma in stiffness.items():
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < n:
            raise ParameterError(f"joint must be an index in [0, {n - 1}], got {j!r}")
        if not (sigma > 0) or math.isnan(sigma) or math.isinf(sigma):
            raise ParameterError(f"joint_stiffness of joint {j + 1} (index {j}) must be finite and > 0 N m/rad, "
                                 f"got {sigma!r}")


def _split_sample(arm: Arm, sample: Mapping) -> tuple[dict, dict]:
    """({joint: sigma}, {name: value}) of a sample; a ``joint_stiffness<j>`` name joins the first.

    Raises ParameterError for an unknown key or a value outside the parameter's physical range.
    """
    stiffness, named = {}, {}
    for key, v in sample.items():
        if isinstance(key, str):
            kind, j = _parse(key, arm)
            try:
                v = float(v)
            except (TypeError, ValueError):
                v = math.nan
            if kind == "joint_stiffness":
                stiffness[j] = v
                continue
            ok = (0.0 <= v < 1.0) if kind == "damping_ratio" else \
                (v >= 0.0 if kind.startswith("payload") else v > 0.0)
            if not (math.isfinite(v) and ok):
                rng = "in [0, 1)" if kind == "damping_ratio" else (">= 0" if kind.startswith("payload") else "> 0")
                raise ParameterError(f"uncertain parameter {key!r} must be finite and {rng} "
                                     f"({PARAMETER_KINDS[kind][2]}), got {sample[key]!r}")
            named[key] = v
        else:
            stiffness[key] = v
    _validate(arm, stiffness)
    return stiffness, named


def sample_items(sample: Mapping) -> list:
    """A sample's (key, value) pairs in column order: joint indices ascending, then names as given."""
    joints = sorted((k, v) for k, v in sample.items() if not isinstance(k, str))
    return joints + [(k, v) for k, v in sample.items() if isinstance(k, str)]


def sample_column(key) -> str:
    """Column name of a sample key: ``sigma<j>`` (1-based) for a joint index, the name itself otherwise."""
    return key if isinstance(key, str) else f"sigma{key + 1}"


def with_joint_stiffness(arm: Arm, stiffness: dict) -> Arm:
    """A copy of ``arm`` whose joints ``{index: sigma [N m/rad]}`` have new stiffnesses."""
    _validate(arm, stiffness)
    links = list(arm.links)
    for j, sigma in stiffness.items():
        links[j] = dataclasses.replace(links[j], joint_stiffness=float(sigma))
    return dataclasses.replace(arm, links=tuple(links))


class TruthPlants:
    """Linear truth plants of ``arm`` at ``configuration`` for any joint stiffnesses or uncertain parameters.

    Every method taking a ``stiffness`` sample accepts ``{joint index: sigma [N m/rad]}`` and/or
    ``{parameter name: value}`` (names and units: :mod:`flexctrl.robustness.uncertainty`).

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
        self._tls = threading.local()  # per-thread CasADi buffers (sweeps on a thread pool share plants)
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
            self._write_modes(p, lay.links[j], omega, mi)
        return p, omegas

    @staticmethod
    def _write_modes(p, sl, omega, mi):
        p[sl["omega"]] = omega
        p[sl["int_phi"]] = mi.int_phi
        p[sl["int_x_phi"]] = mi.int_x_phi
        p[sl["phi_tip"]] = mi.phi_tip
        p[sl["dphi_tip"]] = mi.dphi_tip
        p[sl["dphi_base"]] = mi.dphi_base
        p[sl["ddphi_base"]] = mi.ddphi_base
        p[sl["int_phi_phi"]] = mi.int_phi_phi.ravel(order="F")

    def _sample_parameters(self, sample: Mapping):
        """(p, d): parameter vector and damping diagonal D [N m s/rad, N s/m] of a sample (module doc)."""
        stiffness, named = _split_sample(self.arm, sample)
        if named:
            return self._general_parameters(stiffness, named)
        p, omegas = self._parameters(stiffness)
        d = self._d0.copy()
        for j, om in omegas.items():
            off, m, link = self._link_offset[j], self.n_modes[j], self.arm.links[j]
            d[off:off + m] = 2.0 * link.damping_ratio * om * link.mass
        return p, d

    def _general_parameters(self, stiffness: dict, named: dict):
        """(p, d) for any named parameters: new tip bodies, new modes where a link's groups moved."""
        values = {f"joint_stiffness{j + 1}": v for j, v in stiffness.items()}
        values.update(named)
        arm = with_parameters(self.arm, values)
        tips = lumped_tip_bodies(arm, self.lumping)
        lay = self._sym.layout
        p, d = self._p0.copy(), self._d0.copy()
        for j, (link, tip, m) in enumerate(zip(arm.links, tips, self.n_modes)):
            sl = lay.links[j]
            for name in ("linear_density", "hub_inertia", "damping_ratio"):
                p[sl[name]] = getattr(link, name)
            g = dimensionless_groups(link, tip)
            if g == self._groups[j] and link.time_scale == self.arm.links[j].time_scale:
                omega = self._values[j]["omega"]
            else:
                mi = modal_integrals(g.K, g.Lambda, g.Gamma, g.mu, n_modes=m)
                omega = mi.alpha**2 / link.time_scale
                self._write_modes(p, sl, omega, mi)
            off = self._link_offset[j]
            d[off:off + m] = 2.0 * link.damping_ratio * omega * link.mass
        if arm.payload is not None:
            for name in ("mass", "inertia", "offset"):
                p[lay.globals[f"payload_{name}"]] = getattr(arm.payload, name)
        return p, d

    def _mkc_buffers(self):
        """This thread's (p, q, M^T, K^T, C^T) arrays bound to a buffer of the M, K, C Function."""
        b = getattr(self._tls, "mkc", None)
        if b is None:
            nq = self.n_q
            arrays = (np.empty(self._p0.size), np.empty(nq), np.empty((nq, nq)), np.empty((nq, nq)),
                      np.empty((2 * nq, self._ny)))
            buf, run = self._mkc_fn.buffer()
            buf.set_arg(0, memoryview(arrays[0]))
            buf.set_arg(1, memoryview(arrays[1]))
            for k in range(3):
                buf.set_res(k, memoryview(arrays[2 + k]))
            b = self._tls.mkc = (arrays, buf, run)
        return b

    def _raw(self, stiffness: dict):
        """M, diagonal of D, K, C at the operating point of a sample (``{joint: sigma}`` and/or names)."""
        return self._raw_full(stiffness)[:4]

    def _raw_full(self, stiffness: dict):
        """(M, d, K, C, p, q0) of a sample."""
        p, d = self._sample_parameters(stiffness)
        q0 = self._operating_point(p)
        # evaluate through a CasADi buffer straight into numpy memory (10x cheaper than a call
        # returning DMs); CasADi writes column-major, so fill transposed C-order arrays
        (pb, qb, Mt, Kt, Ct), _, run = self._mkc_buffers()
        pb[:] = p
        qb[:] = q0
        run()
        M = 0.5 * (Mt + Mt.T)
        K = 0.5 * (Kt + Kt.T)
        return M, d, K, Ct.T.copy(), p, q0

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

    def sample_arm(self, stiffness: dict) -> Arm:
        """The arm of a sample (``{joint: sigma}`` and/or ``{name: value}``)."""
        joints, named = _split_sample(self.arm, stiffness)
        return with_parameters(with_joint_stiffness(self.arm, joints), named)

    def plant(self, stiffness: dict) -> CoupledModel:
        """The full :class:`CoupledModel` of the truth plant, rebuilt through CasADi (reference path).

        :meth:`linear_plant` is the same linear model without the rebuild.
        """
        return coupled_model(self.sample_arm(stiffness), self.configuration, n_modes=self.n_modes,
                             lumping=self.lumping)

    def discrete(self, stiffness: dict, dt: float):
        """ZOH-discretised (Ad, Bd, C) at period dt [s] (equal to ``control.c2d`` to ~1e-12)."""
        F, L, Li, c, C = self._zoh_normalised(stiffness, dt)
        nq = self.n_q
        n = 2 * nq
        Tl = np.zeros((n, n))  # x = Tl z
        Tl[:nq, :nq] = Li.T
        Tl[nq:, nq:] = Li.T * c
        Tr = np.zeros((n, n))  # z = Tr x
        Tr[:nq, :nq] = L.T
        Tr[nq:, nq:] = L.T / c
        return Tl @ F[:n, :n] @ Tr, Tl @ F[:n, n:], np.ascontiguousarray(C)

    def _zoh_normalised(self, stiffness: dict, dt: float):
        """exp([[A_z, B_z], [0, 0]] dt) in coordinates z = T^-1 x, with L (M = L L^T), L^-1, c and C.

        z = [eta; eta' / c] with eta = L^T q (M = L L^T): the stiffness Ks = L^-1 K L^-T is
        symmetric with norm omega_max^2 and the velocities are scaled by c ~ omega_max, so the
        block matrix has norm ~omega_max dt (in x it is ~1e3 times larger: hub inertias and modal
        masses differ by orders of magnitude), i.e. 2-3 squarings instead of ~20. The Cholesky
        factor and its inverse come from LAPACK directly (potrf, trtri: a mass matrix is symmetric
        positive definite), without numpy's per-call overhead.
        """
        M, d, K, C = self._raw(stiffness)
        nq, n, nu = self.n_q, 2 * self.n_q, self.arm.n_links
        L, info = _dpotrf(M, lower=1, clean=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"mass matrix not positive definite (potrf info {info})")
        Li, info = _dtrtri(L, lower=1)
        if info != 0:  # pragma: no cover - a positive definite factor is invertible
            raise np.linalg.LinAlgError(f"singular Cholesky factor (trtri info {info})")
        Ks = Li @ K @ Li.T
        Ds = (Li * d) @ Li.T
        c = math.sqrt(max(float(np.max(np.diag(Ks))), 1.0))
        E = np.zeros((n + nu, n + nu))
        idx = np.arange(nq)
        E[idx, nq + idx] = c * dt
        E[nq:n, :nq] = Ks * (-dt / c)
        E[nq:n, nq:n] = Ds * (-dt)
        E[nq:n, n:] = Li[:, :nu] * (dt / c)  # L^-1 B_u, B_u = [I; 0]
        return scipy.linalg.expm(E), L, Li, c, C

    def discrete_similar(self, stiffness: dict, dt: float):
        """(Ad_z, Bd_z, C_z): the ZOH model in internal coordinates z = T^-1 x (similar to :meth:`discrete`).

        A state similarity leaves closed-loop eigenvalues and every transfer function unchanged,
        which is all the eigen-analysis and margins need; it skips the transformation back to x.
        """
        F, _, Li, c, C = self._zoh_normalised(stiffness, dt)
        nq = self.n_q
        n = 2 * nq
        Cz = np.empty_like(C)
        Cz[:, :nq] = C[:, :nq] @ Li.T  # C Tl, Tl = diag(L^-T, c L^-T)
        Cz[:, nq:] = C[:, nq:] @ (Li.T * c)
        return F[:n, :n], F[:n, n:], Cz

    def discrete_similar_batch(self, samples, dt: float):
        """:meth:`discrete_similar` of many samples at once: arrays (b, n, n), (b, n, n_u), (b, n_y, n).

        The same construction with the per-sample numpy and LAPACK calls made once on stacks
        (``numpy.linalg`` gufuncs, batched ``scipy.linalg.expm``), so a chunk of a sweep pays the
        call overheads once; equal to :meth:`discrete_similar` to rounding (~1e-15 relative).
        """
        raws = [self._raw(s) for s in samples]
        nq, n, nu = self.n_q, 2 * self.n_q, self.arm.n_links
        b = len(raws)
        M = np.stack([r[0] for r in raws])
        d = np.stack([r[1] for r in raws])
        K = np.stack([r[2] for r in raws])
        C = np.stack([r[3] for r in raws])
        Li = np.linalg.inv(np.linalg.cholesky(M))  # M = L L^T, symmetric positive definite
        LiT = np.swapaxes(Li, 1, 2)
        Ks = Li @ K @ LiT
        Ds = (Li * d[:, None, :]) @ LiT
        c = np.sqrt(np.maximum(np.max(np.diagonal(Ks, axis1=1, axis2=2), axis=1), 1.0))
        E = np.zeros((b, n + nu, n + nu))
        idx = np.arange(nq)
        E[:, idx, nq + idx] = (c * dt)[:, None]
        E[:, nq:n, :nq] = Ks * (-dt / c)[:, None, None]
        E[:, nq:n, nq:n] = Ds * (-dt)
        E[:, nq:n, n:] = Li[:, :, :nu] * (dt / c)[:, None, None]
        F = scipy.linalg.expm(E)
        Cz = np.empty_like(C)
        Cz[:, :, :nq] = C[:, :, :nq] @ LiT
        Cz[:, :, nq:] = C[:, :, nq:] @ (LiT * c[:, None, None])
        return F[:, :n, :n], F[:, :n, n:], Cz

    def linear_plant(self, stiffness: dict) -> CoupledModel:
        """The truth plant of a sample as a :class:`CoupledModel`, from the fast matrices (no CasADi build).

        Same linear model as :meth:`plant` (A, B, C to ~1e-12; operating point x0, holding torque u0
        and outputs y0 from the sample's static equilibrium), assembled from :meth:`matrices` and
        two evaluations of the cached Functions, so a manoeuvre per sample does not rebuild the
        nonlinear model. Its ``dynamics`` is None (no nonlinear model is built; use :meth:`plant`
        for one). Signal names as :attr:`nominal`.
        """
        M, d, K, C, p, q0 = self._raw_full(stiffness)
        nq, n = self.n_q, self.arm.n_links
        Minv = np.linalg.inv(M)
        A = np.zeros((2 * nq, 2 * nq))
        A[:nq, nq:] = np.eye(nq)
        A[nq:, :nq] = -(Minv @ K)
        A[nq:, nq:] = -(Minv * d)
        B = np.zeros((2 * nq, n))
        B[nq:] = Minv[:, :n]
        x0 = np.concatenate([q0, np.zeros(nq)])
        sym = self._sym
        y0 = np.asarray(sym.outputs(x0, p)).ravel()
        u0 = np.asarray(sym.potential_gradient(q0, p)).ravel()[:n] if self._gravity else np.zeros(n)
        nom = self.nominal.ss
        ss = control.ss(A, B, C, np.zeros((C.shape[0], n)), states=list(nom.state_labels),
                        inputs=list(nom.input_labels), outputs=list(nom.output_labels), name="coupled_arm")
        for a in (M, K, x0, u0, y0):
            a.setflags(write=False)
        return CoupledModel(ss=ss, M=M, D=np.diag(d), K=K, B=self._Bu.copy(), Cq=C[:, :nq].copy(),
                            Cv=C[:, nq:].copy(), x0=x0, u0=u0, y0=y0,
                            configuration=tuple(float(v) for v in self.configuration), dynamics=None,
                            arm=self.sample_arm(stiffness))

    def nominal_arm_dynamics(self):
        """Nonlinear truth dynamics at the nominal stiffness."""
        return arm_dynamics(self.arm, n_modes=self.n_modes, lumping=self.lumping)


def plants_for_controller(controller, arm: Arm, *, n_modes_truth, configuration=None, lumping=None,
                          plants: TruthPlants | None = None) -> TruthPlants:
    """``plants`` (or new truth plants of ``arm`` at ``configuration``, default the controller's design
    point ``controller.r0``), checked to have every sensor ``controller`` reads (ParameterError if not)."""
    if plants is None:
        cfg = controller.r0 if configuration is None else configuration
        plants = TruthPlants(arm, cfg, n_modes=n_modes_truth, lumping=lumping)
    missing = [s for s in controller.sensors if s not in plants.output_names]
    if missing:
        raise ParameterError(f"the truth plant has no output(s) {missing}; it has {list(plants.output_names)}")
    return plants
