"""Nonlinear dynamics of the coupled planar n-link flexible arm (DESIGN §2.3), built in CasADi.

One symbolic kinetic energy T(q, qdot) and one potential energy V(q) (casadi ``SX``) give every
other quantity by automatic differentiation, so that simulation, linearisation and nonlinear MPC
share a single model.

Generalised coordinates
-----------------------
``q = (theta_1..theta_n, delta_11..delta_1m1, ..., delta_n1..delta_nmn)``:

* ``theta_i`` [rad]: shaft i's angle relative to its stator. Stator i sits at the tip of link i-1
  and turns with that tip's slope (stator 1 is fixed to the ground).
* ``delta_ij`` [m]: modal coordinate j of link i; the deflection of link i in its shaft frame is
  ``w_i(x, t) = sum_j Phi_ij(x / l_i) delta_ij(t)`` with the eq. 30-normalised modes ``Phi_ij`` of
  :func:`flexctrl.modal.mode_shapes` (modal mass ``m_i = rho_i l_i``).

Kinematics
----------
Link i's frame angle is ``phi_i = sum_{k<=i} theta_k + sum_{k<i} w_k'(l_k)``, a point of link i at
abscissa x is ``p_i(x) = r_i + R(phi_i) [x, w_i(x)]``, with ``r_1 = 0`` and ``r_{i+1} = p_i(l_i)``
(the exact nonlinear kinematics of the deformed chain; the link itself is linear-elastic in its
own frame, as usual for Euler-Bernoulli links).

Energies
--------
With ``v = [-phidot w, phidot x + wdot]`` (velocity of a link point relative to ``r_i``, in the link
frame), ``|pdot|^2 = |rdot|^2 + 2 rdot . R(phi) v + |v|^2`` is integrated in closed form over the
uniform link with the modal integrals of :class:`~flexctrl.modal.ModeShapes` (``int rho``,
``int rho x``, ``int rho x^2``, ``int rho Phi_j``, ``int rho x Phi_j``, ``int rho Phi_j Phi_k``), so
the link's kinetic energy is exact for the chosen basis. Rigid bodies:

* hub i: rotor inertia ``J_h`` about its shaft, angular velocity ``phidot_i``; for i >= 2 the
  actuator mass ``hub_mass`` is a point mass at ``r_i`` (link 1's actuator is fixed to the ground);
* payload: mass, inertia about its centre of mass, centre at ``p_n(l_n) + offset * t`` with ``t``
  the deformed tip tangent at angle ``psi = phi_n + w_n'(l_n)``; it rotates at ``psidot``.

``V = sum_ij 1/2 m_i omega_ij^2 delta_ij^2`` (link bending plus joint spring: the modes were
computed with the spring) plus gravity ``g`` along -y on links, hubs and payload.

Generalised forces: actuator torque ``tau_i`` on ``theta_i`` (it acts between stator i and shaft i,
whose relative angle is exactly ``theta_i``), and modal damping ``-2 zeta_i omega_ij m_i
deltadot_ij``. Lagrange's equations, with ``T`` quadratic in ``qdot``:

    M(q) qddot = B tau - D qdot - (d/dq (M(q) qdot)) qdot + dT/dq - dV/dq.

Caching
-------
The symbolic build depends only on the arm's *structure* (the number of modes of each link). All
numbers (lengths, densities, hub data, modal integrals, frequencies, payload, gravity) enter as a
parameter vector ``p``, so the compiled CasADi Functions are built once per structure and reused by
every arm with that structure (:func:`arm_symbolic`); :func:`arm_dynamics` only evaluates the
modes and binds ``p``.
"""

from __future__ import annotations

import functools
import numbers
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from ...errors import ParameterError, SolverError
from ...modal import ModeShapes, mode_shapes
from ...params import Arm, TipBody, dimensionless_groups
from ..lumping import LumpingPolicy, lumped_tip_bodies

__all__ = ["ArmDynamics", "ArmSymbolic", "arm_dynamics", "arm_symbolic", "normalise_n_modes"]


# --------------------------------------------------------------------------------------------
# Parameter vector layout
# --------------------------------------------------------------------------------------------

_LINK_SCALARS = ("length", "linear_density", "hub_inertia", "hub_mass", "damping_ratio")
_LINK_VECTORS = ("omega", "int_phi", "int_x_phi", "phi_tip", "dphi_tip", "dphi_base", "ddphi_base")
_GLOBALS = ("payload_mass", "payload_inertia", "payload_offset", "gravity")


class _Layout:
    """Offsets of every named parameter in the flat vector p (one per arm structure)."""

    def __init__(self, n_modes: tuple[int, ...]):
        self.n_modes = n_modes
        self.links: list[dict[str, slice]] = []
        k = 0
        for m in n_modes:
            entry = {}
            for name in _LINK_SCALARS:
                entry[name] = slice(k, k + 1)
                k += 1
            for name in _LINK_VECTORS:
                entry[name] = slice(k, k + m)
                k += m
            entry["int_phi_phi"] = slice(k, k + m * m)
            k += m * m
            self.links.append(entry)
        self.globals = {}
        for name in _GLOBALS:
            self.globals[name] = slice(k, k + 1)
            k += 1
        self.size = k

    def pack(self, links: list[dict[str, object]], globals_: dict[str, float]) -> np.ndarray:
        p = np.empty(self.size)
        for entry, values in zip(self.links, links):
            for name, sl in entry.items():
                p[sl] = np.ravel(np.asarray(values[name], dtype=float), order="F")
        for name, sl in self.globals.items():
            p[sl] = globals_[name]
        return p


# --------------------------------------------------------------------------------------------
# Symbolic model (one per structure)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ArmSymbolic:
    """Parameter-generic CasADi Functions of one arm structure (cached by :func:`arm_symbolic`).

    Every Function takes the parameter vector ``p`` (shape ``(n_p,)``, packed by
    :func:`arm_dynamics`, see :attr:`ArmDynamics.parameters`) as its last input, so one compiled
    Function serves every arm with the same ``n_modes``.

    Attributes
    ----------
    n_modes : tuple of int
        Modes per link.
    n_q : int
        Number of generalised coordinates, ``n_links + sum(n_modes)``.
    n_p : int
        Length of the parameter vector.
    kinetic_energy : casadi.Function
        ``(q, qdot, p) -> T`` [J].
    potential_energy : casadi.Function
        ``(q, p) -> V`` [J] (elastic plus gravity).
    energy : casadi.Function
        ``(x, p) -> T + V`` [J], ``x = [q; qdot]``.
    mass_matrix : casadi.Function
        ``(q, p) -> M`` (n_q, n_q), the Hessian of T in qdot.
    forward_dynamics : casadi.Function
        ``(x, u, p) -> xdot``.
    outputs : casadi.Function
        ``(x, p) -> y`` (see :class:`ArmDynamics` for the signals).
    linearization : casadi.Function
        ``(x, u, p) -> (A, B, C)``: Jacobians of ``xdot`` in x and u and of ``y`` in x.
    potential_gradient : casadi.Function
        ``(q, p) -> dV/dq`` (n_q,).
    potential_hessian : casadi.Function
        ``(q, p) -> d2V/dq2`` (n_q, n_q).
    compiled_forward_dynamics : casadi.Function
        ``forward_dynamics`` compiled to machine code (lazy, see the property).
    forward_dynamics_is_compiled : bool
        Whether that compilation has happened in this process.
    """

    n_modes: tuple[int, ...]
    n_q: int
    n_p: int
    layout: _Layout = field(repr=False)
    kinetic_energy: ca.Function = field(repr=False)
    potential_energy: ca.Function = field(repr=False)
    energy: ca.Function = field(repr=False)
    mass_matrix: ca.Function = field(repr=False)
    forward_dynamics: ca.Function = field(repr=False)
    outputs: ca.Function = field(repr=False)
    linearization: ca.Function = field(repr=False)
    potential_gradient: ca.Function = field(repr=False)
    potential_hessian: ca.Function = field(repr=False)

    @property
    def forward_dynamics_is_compiled(self) -> bool:
        """Whether :attr:`compiled_forward_dynamics` has been built in this process already."""
        return "compiled_forward_dynamics" in vars(self)  # where functools.cached_property keeps it

    @functools.cached_property
    def compiled_forward_dynamics(self) -> ca.Function:
        """``(x, u, p) -> xdot`` just-in-time compiled to C (once per structure and process).

        The interpreted SX Function costs ~10 ns per instruction; compiled, one evaluation of the
        two-link, three-mode model drops from ~20 us to ~1 us. Use it where the right-hand side
        is evaluated thousands of times without derivatives, e.g. in a CVODES Adams integrator with
        functional iteration (``benchmarks/bench_models.py``). Derivatives of this Function are
        generated (interpreted) on request as for any SX Function. Needs a C compiler (``gcc``
        or ``cc``); compiling takes ~0.5 s for the two-link model, objects go to a temporary
        directory.

        Raises
        ------
        SolverError
            If no C compiler is available or compilation fails.
        """
        compiler = shutil.which("gcc") or shutil.which("cc")
        if compiler is None:
            raise SolverError(
                "compiled_forward_dynamics needs a C compiler (gcc or cc) on PATH; none was found. "
                "Use forward_dynamics (interpreted) instead"
            )
        f = self.forward_dynamics
        ins = [ca.SX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(f.n_in())]
        # der_options: derivatives (which integrators build at set-up even when they never call
        # them) stay interpreted; compiling their large graphs would take minutes.
        opts = {"jit": True, "compiler": "shell", "jit_cleanup": True, "der_options": {"jit": False},
                "jit_options": {"compiler": compiler, "flags": ["-O2"],
                                "directory": tempfile.mkdtemp(prefix="flexctrl_jit_") + os.sep}}
        try:
            out = ca.Function("forward_dynamics_jit", ins, [f(*ins)],
                              [f.name_in(k) for k in range(f.n_in())], ["xdot"], opts)
        except RuntimeError as exc:  # casadi reports compiler failures as RuntimeError
            raise SolverError(f"compiling forward_dynamics failed: {exc}") from exc
        return out


def resolve_compile(compile) -> bool:
    """``compile`` option (True, False or "auto": compile when a C compiler is on PATH) as a bool."""
    if compile == "auto":
        return (shutil.which("gcc") or shutil.which("cc")) is not None
    if not isinstance(compile, bool):
        raise ParameterError(f"compile must be True, False or 'auto', got {compile!r}")
    return compile

def _dot(a, b):
    return ca.dot(a, b)


def _ldl(M: ca.SX):
    """Unpivoted LDL^T factors of a symmetric positive definite SX matrix (reads its lower part).

    casadi's generic symbolic ``solve`` builds a QR graph about four times larger; for an SPD
    matrix LDL^T needs no pivoting to be backward stable, and a small graph is what makes every
    evaluation (simulation, Jacobians, NMPC) cheap.
    """
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        acc = M[j, j]
        for k in range(j):
            acc -= L[j][k] * L[j][k] * d[k]
        d[j] = acc
        for i in range(j + 1, n):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i][k] * L[j][k] * d[k]
            L[i][j] = acc / d[j]
    return L, d


def _ldl_solve(factors, rhs: ca.SX) -> ca.SX:
    """M^-1 rhs from the factors of :func:`_ldl` (rhs of shape (n, k))."""
    L, d = factors
    n = len(d)
    cols = []
    for c in range(rhs.shape[1]):
        z = [None] * n
        for i in range(n):  # L z = b
            acc = rhs[i, c]
            for k in range(i):
                acc -= L[i][k] * z[k]
            z[i] = acc
        y = [z[i] / d[i] for i in range(n)]
        for i in reversed(range(n)):  # L^T x = y
            acc = y[i]
            for k in range(i + 1, n):
                acc -= L[k][i] * y[k]
            y[i] = acc
        cols.append(ca.vertcat(*y))
    return ca.horzcat(*cols)


def arm_symbolic(n_modes) -> ArmSymbolic:
    """The parameter-generic CasADi model of an arm structure (built once, then cached).

    Parameters
    ----------
    n_modes : sequence of int
        Modes m_i >= 1 of every link (its length is the number of links).

    Returns
    -------
    ArmSymbolic
    """
    if isinstance(n_modes, (numbers.Integral, str, bytes)) or not isinstance(n_modes, (Sequence, np.ndarray)):
        raise ParameterError(
            f"n_modes must be a sequence with one integer >= 1 per link, got {n_modes!r}; "
            "e.g. arm_symbolic((3, 3)) for two links with three modes each"
        )
    return _build_symbolic(normalise_n_modes(n_modes, len(n_modes)))


@functools.lru_cache(maxsize=64)
def _build_symbolic(n_modes: tuple[int, ...]) -> ArmSymbolic:
    n = len(n_modes)
    lay = _Layout(n_modes)
    nq = n + sum(n_modes)
    p = ca.SX.sym("p", lay.size)
    q = ca.SX.sym("q", nq)
    qd = ca.SX.sym("qdot", nq)
    u = ca.SX.sym("u", n)

    g = p[lay.globals["gravity"]]
    T = 0
    V = 0
    damping = []
    outputs = []
    r = ca.SX.zeros(2)
    rdot = ca.SX.zeros(2)
    phi = 0
    phidot = 0
    slope = 0
    slope_dot = 0
    k = n
    for i, m in enumerate(n_modes):
        P = {name: p[sl] for name, sl in lay.links[i].items()}
        l, rho = P["length"], P["linear_density"]
        Jh, mh, zeta = P["hub_inertia"], P["hub_mass"], P["damping_ratio"]
        Pmat = ca.reshape(P["int_phi_phi"], m, m)
        d, dd = q[k:k + m], qd[k:k + m]
        k += m
        # frame angle: previous frame, previous tip slope (the stator turns with it), own shaft
        phi = phi + slope + q[i]
        phidot = phidot + slope_dot + qd[i]
        mass = rho * l
        S_x = rho * l**2 / 2
        S_xx = rho * l**3 / 3
        S_w = mass * _dot(P["int_phi"], d)
        S_wd = mass * _dot(P["int_phi"], dd)
        S_xwd = rho * l**2 * _dot(P["int_x_phi"], dd)
        S_ww = mass * ca.bilin(Pmat, d, d)
        S_wdwd = mass * ca.bilin(Pmat, dd, dd)
        c, s = ca.cos(phi), ca.sin(phi)
        # base velocity in the link frame (R(phi)^T rdot)
        a1 = c * rdot[0] + s * rdot[1]
        a2 = -s * rdot[0] + c * rdot[1]
        T += 0.5 * (mass * ca.sumsqr(rdot)
                    + 2 * (a1 * (-phidot * S_w) + a2 * (phidot * S_x + S_wd))
                    + phidot**2 * (S_ww + S_xx) + 2 * phidot * S_xwd + S_wdwd)
        T += 0.5 * Jh * phidot**2
        V += g * (mass * r[1] + s * S_x + c * S_w)
        if i > 0:  # link 1's actuator is fixed to the ground: its mass never moves
            T += 0.5 * mh * ca.sumsqr(rdot)
            V += g * mh * r[1]
        V += 0.5 * mass * _dot(P["omega"] ** 2, d**2)
        damping.append(2 * zeta * mass * P["omega"])

        w_tip = _dot(P["phi_tip"], d)
        w_tip_dot = _dot(P["phi_tip"], dd)
        slope = _dot(P["dphi_tip"], d) / l
        slope_dot = _dot(P["dphi_tip"], dd) / l
        tip_local = ca.vertcat(l, w_tip)
        tip_local_dot = ca.vertcat(-phidot * w_tip, phidot * l + w_tip_dot)
        Rm = ca.blockcat([[c, -s], [s, c]])
        r = r + Rm @ tip_local
        rdot = rdot + Rm @ tip_local_dot
        outputs += [q[i], qd[i], _dot(P["dphi_base"], d) / l, _dot(P["ddphi_base"], d) / l**2, w_tip]

    # payload: rigid body beyond the deformed tip, along its tangent
    mp = p[lay.globals["payload_mass"]]
    Jp = p[lay.globals["payload_inertia"]]
    off = p[lay.globals["payload_offset"]]
    psi = phi + slope
    psidot = phidot + slope_dot
    centre_dot = rdot + off * psidot * ca.vertcat(-ca.sin(psi), ca.cos(psi))
    centre_y = r[1] + off * ca.sin(psi)
    T += 0.5 * mp * ca.sumsqr(centre_dot) + 0.5 * Jp * psidot**2
    V += g * mp * centre_y
    outputs += [r[0], r[1]]

    # T was written with the velocities propagated by hand (cheaper graphs than jtimes);
    # it is quadratic in qdot, so its Hessian in qdot is M(q) exactly.
    M_raw = ca.hessian(T, qd)[0]
    M = 0.5 * (M_raw + M_raw.T)  # exactly symmetric output; the solves read only the lower part
    factors = _ldl(M_raw)
    mom = ca.gradient(T, qd)
    coriolis = ca.jtimes(mom, q, qd)
    dTdq = ca.gradient(T, q)
    dVdq = ca.gradient(V, q)
    Dvec = ca.vertcat(ca.SX.zeros(n), *damping)
    Bu = ca.vertcat(u, ca.SX.zeros(nq - n))
    rhs = Bu - Dvec * qd - coriolis + dTdq - dVdq
    qdd = _ldl_solve(factors, rhs)
    x = ca.vertcat(q, qd)
    xdot = ca.vertcat(qd, qdd)
    y = ca.vertcat(*outputs)
    Kq = ca.hessian(V, q)[0]

    # Jacobian of qdd = M^-1 rhs without differentiating through the symbolic factorisation
    # (that graph grows like n_q^4): d qdd = M^-1 (d rhs - (dM) qdd), with qdd frozen in the
    # product, i.e. the chain rule written out once.
    a = ca.SX.sym("a", nq)
    dMa_dq = ca.substitute(ca.jacobian(M_raw @ a, q), a, qdd)
    J_rhs = ca.jacobian(rhs, ca.vertcat(x, u)) - ca.horzcat(dMa_dq, ca.SX.zeros(nq, nq + n))
    J_qdd = _ldl_solve(factors, J_rhs)
    A_lin = ca.vertcat(ca.horzcat(ca.SX.zeros(nq, nq), ca.SX.eye(nq)), J_qdd[:, : 2 * nq])
    B_lin = ca.vertcat(ca.SX.zeros(nq, n), J_qdd[:, 2 * nq:])

    def fn(name, ins, outs, in_names, out_names, cse=False):
        # AD leaves repeated subexpressions (the same cos(phi_i) in many Hessian entries):
        # eliminating them makes the hot right-hand side ~7 % cheaper; on the large, once-per-
        # model linearisation graph it would cost more build time than it saves.
        return ca.Function(name, ins, ca.cse(list(outs)) if cse else outs, in_names, out_names)

    sym = ArmSymbolic(
        n_modes=n_modes, n_q=nq, n_p=lay.size, layout=lay,
        kinetic_energy=fn("kinetic_energy", [q, qd, p], [T], ["q", "qdot", "p"], ["T"]),
        potential_energy=fn("potential_energy", [q, p], [V], ["q", "p"], ["V"]),
        energy=fn("energy", [x, p], [T + V], ["x", "p"], ["E"]),
        mass_matrix=fn("mass_matrix", [q, p], [M], ["q", "p"], ["M"]),
        forward_dynamics=fn("forward_dynamics", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], cse=True),
        outputs=fn("outputs", [x, p], [y], ["x", "p"], ["y"]),
        linearization=fn("linearization", [x, u, p],
                         [A_lin, B_lin, ca.jacobian(y, x)],
                         ["x", "u", "p"], ["A", "B", "C"]),
        potential_gradient=fn("potential_gradient", [q, p], [dVdq], ["q", "p"], ["dVdq"]),
        potential_hessian=fn("potential_hessian", [q, p], [Kq], ["q", "p"], ["K"]),
    )
    return sym


# --------------------------------------------------------------------------------------------
# Numeric model of one arm
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ArmDynamics:
    """Nonlinear dynamics of one arm: CasADi Functions with the arm's numbers bound.

    State ``x = [q; qdot]`` (shape ``(2 n_q,)``), input ``u = tau`` (shape ``(n_links,)``), output
    ``y`` (shape ``(5 n_links + 2,)``); ``n_q = n_links + sum(n_modes)``.

    ===============================  ===========  ================================================
    signal                           unit         meaning
    ===============================  ===========  ================================================
    state ``theta{i}``               rad          shaft angle of joint i relative to its stator
    state ``delta{i}_{j}``           m            modal coordinate j of link i (modal mass rho l)
    state ``theta{i}_dot``           rad/s        its rate
    state ``delta{i}_{j}_dot``       m/s          its rate
    input ``tau{i}``                 N m          actuator torque of joint i
    output ``theta{i}``              rad          hub (shaft) angle
    output ``theta{i}_dot``          rad/s        hub rate
    output ``joint_deflection{i}``   rad          spring deflection w_i'(0) = sum Phi_ij'(0)/l_i delta_ij
    output ``base_curvature{i}``     1/m          w_i''(0) = sum Phi_ij''(0)/l_i^2 delta_ij (base strain
                                                  is this times the half-thickness)
    output ``tip_deflection{i}``     m            w_i(l_i) = sum Phi_ij(1) delta_ij, in link i's frame
    output ``ee_x``, ``ee_y``        m            end effector: the tip p_n(l_n) of the last link (not
                                                  the payload's centre of mass), base frame
    ===============================  ===========  ================================================

    Outputs are ordered link by link (``theta1, theta1_dot, joint_deflection1, base_curvature1,
    tip_deflection1, theta2, ...``), then ``ee_x, ee_y``.

    Attributes
    ----------
    arm : Arm
        The arm modelled.
    n_links : int
        n.
    n_modes : tuple of int
        m_i, modes per link.
    lumping : LumpingPolicy
        Policy that produced the tip bodies of the mode problems.
    tip_bodies : tuple of TipBody
        Tip body each link's mode problem saw (:func:`~flexctrl.models.lumping.lumped_tip_bodies`).
    mode_shapes : tuple of ModeShapes
        The modes Phi_ij of each link.
    modal_frequencies : tuple of numpy.ndarray
        omega_ij = alpha_ij^2 / tau_i [rad/s], shape (m_i,) each (constrained modes: shaft held).
    damping_ratios : tuple of float
        zeta_i [-] of every mode of link i.
    state_names, input_names, output_names : tuple of str
        Signal names (table above).
    parameters : numpy.ndarray, shape (n_p,)
        Parameter vector p bound into the Functions (layout private to :class:`ArmSymbolic`).
    symbolic : ArmSymbolic
        The cached parameter-generic Functions (take ``p`` as last input; reuse them, e.g. in a
        parametric NMPC or a parameter sweep, to avoid any rebuild).
    mass_matrix : casadi.Function
        ``q -> M(q)`` [kg, kg m, kg m^2 blocks], shape (n_q, n_q), symmetric positive definite.
    forward_dynamics : casadi.Function
        ``(x, u) -> xdot``.
    energy : casadi.Function
        ``x -> T + V`` [J].
    kinetic_energy : casadi.Function
        ``(q, qdot) -> T`` [J].
    potential_energy : casadi.Function
        ``q -> V`` [J] (elastic, including joint springs, plus gravity).
    outputs : casadi.Function
        ``x -> y``.
    """

    arm: Arm
    n_links: int
    n_modes: tuple[int, ...]
    lumping: LumpingPolicy
    tip_bodies: tuple[TipBody, ...]
    mode_shapes: tuple[ModeShapes, ...] = field(repr=False)
    modal_frequencies: tuple[np.ndarray, ...]
    damping_ratios: tuple[float, ...]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    parameters: np.ndarray = field(repr=False)
    symbolic: ArmSymbolic = field(repr=False)
    mass_matrix: ca.Function = field(repr=False)
    forward_dynamics: ca.Function = field(repr=False)
    energy: ca.Function = field(repr=False)
    kinetic_energy: ca.Function = field(repr=False)
    potential_energy: ca.Function = field(repr=False)
    outputs: ca.Function = field(repr=False)

    @property
    def n_q(self) -> int:
        """Number of generalised coordinates, n_links + sum(n_modes)."""
        return self.symbolic.n_q

    @property
    def n_x(self) -> int:
        """Number of states, 2 n_q."""
        return 2 * self.symbolic.n_q

    @property
    def damping_matrix(self) -> np.ndarray:
        """D [N m s/rad, N s/m], shape (n_q, n_q): diag(0 on joints, 2 zeta_i omega_ij rho_i l_i)."""
        d = [np.zeros(self.n_links)]
        for link, om, z in zip(self.arm.links, self.modal_frequencies, self.damping_ratios):
            d.append(2.0 * z * om * link.mass)
        return np.diag(np.concatenate(d))

    @property
    def input_matrix(self) -> np.ndarray:
        """B [-], shape (n_q, n_links): torque tau_i is the generalised force on theta_i."""
        B = np.zeros((self.n_q, self.n_links))
        B[: self.n_links] = np.eye(self.n_links)
        return B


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


def _state_names(n_modes: tuple[int, ...]) -> tuple[str, ...]:
    pos = [f"theta{i + 1}" for i in range(len(n_modes))]
    pos += [f"delta{i + 1}_{j + 1}" for i, m in enumerate(n_modes) for j in range(m)]
    return tuple(pos + [f"{s}_dot" for s in pos])


def _output_names(n_links: int) -> tuple[str, ...]:
    names = []
    for i in range(1, n_links + 1):
        names += [f"theta{i}", f"theta{i}_dot", f"joint_deflection{i}", f"base_curvature{i}",
                  f"tip_deflection{i}"]
    return tuple(names + ["ee_x", "ee_y"])


def _bind(f: ca.Function, p: np.ndarray, name: str, n_in: int) -> ca.Function:
    """``f`` with its last input (p) fixed: a thin MX wrapper, so no SX graph is rebuilt."""
    ins = [ca.MX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(n_in)]
    out = f(*ins, ca.DM(p))
    out = out if isinstance(out, (list, tuple)) else [out]
    return ca.Function(name, ins, list(out), [f.name_in(k) for k in range(n_in)],
                       [f.name_out(k) for k in range(f.n_out())])


def link_parameters(link, tip: TipBody, n_modes: int):
    """Modes of one link with tip body ``tip`` and the numbers the symbolic model takes for it.

    Returns
    -------
    modes : ModeShapes
    omega : numpy.ndarray, shape (n_modes,)
        Constrained modal frequencies alpha^2 / tau [rad/s].
    values : dict
        Entries of the parameter vector for this link (see ``_Layout``).
    """
    ms = mode_shapes(*dimensionless_groups(link, tip).as_tuple(), n_modes=n_modes)
    omega = ms.alpha**2 / link.time_scale
    omega.setflags(write=False)
    values = dict(
        length=link.length, linear_density=link.linear_density, hub_inertia=link.hub_inertia,
        hub_mass=link.hub_mass, damping_ratio=link.damping_ratio, omega=omega,
        int_phi=ms.int_phi, int_x_phi=ms.int_x_phi, phi_tip=ms.phi_tip, dphi_tip=ms.dphi_tip,
        dphi_base=ms.dphi_base, ddphi_base=ms.ddphi_base,
        # symmetrise: the quadrature's rounding must not leak an antisymmetric part into T
        int_phi_phi=0.5 * (ms.int_phi_phi + ms.int_phi_phi.T),
    )
    return ms, omega, values


def global_parameters(arm: Arm) -> dict:
    """Payload and gravity entries of the parameter vector."""
    pl = arm.payload
    return dict(payload_mass=pl.mass if pl else 0.0, payload_inertia=pl.inertia if pl else 0.0,
                payload_offset=pl.offset if pl else 0.0, gravity=arm.gravity)


def arm_dynamics(arm: Arm, *, n_modes, lumping: LumpingPolicy | None = None) -> ArmDynamics:
    """Nonlinear dynamics of the coupled planar flexible arm (DESIGN §2.3), as CasADi Functions.

    Parameters
    ----------
    arm : Arm
        Links, payload and gravity (SI units).
    n_modes : int or sequence of int
        Modes m_i >= 1 per link: one int for every link, or one per link (length n_links).
    lumping : LumpingPolicy or None
        Tip body each link's mode problem sees (default :class:`LumpingPolicy()`: distal
        structure lumped with its first moment, arm extended).

    Returns
    -------
    ArmDynamics
        Functions ``mass_matrix(q)``, ``forward_dynamics(x, u)``, ``energy(x)``, ``outputs(x)``
        and the metadata (signal names, modes, modal frequencies [rad/s] and damping ratios).

    Raises
    ------
    ParameterError
        For a wrong ``arm``, ``n_modes`` or ``lumping``.

    Notes
    -----
    The CasADi graph is built once per ``n_modes`` structure (:func:`arm_symbolic`) and cached; a
    new arm with the same structure only computes its modes and binds its numbers.
    """
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(arm).__name__}; build one with Arm(links=[...])")
    if lumping is None:
        lumping = LumpingPolicy()
    elif not isinstance(lumping, LumpingPolicy):
        raise ParameterError(
            f"lumping must be a LumpingPolicy or None, got {type(lumping).__name__}; "
            "pass lumping=LumpingPolicy(...)"
        )
    n = arm.n_links
    modes = normalise_n_modes(n_modes, n)
    tips = lumped_tip_bodies(arm, lumping)
    shapes, freqs, link_values = [], [], []
    for link, tip, m in zip(arm.links, tips, modes):
        ms, omega, values = link_parameters(link, tip, m)
        shapes.append(ms)
        freqs.append(omega)
        link_values.append(values)
    sym = _build_symbolic(modes)
    p = sym.layout.pack(link_values, global_parameters(arm))
    p.setflags(write=False)
    return ArmDynamics(
        arm=arm, n_links=n, n_modes=modes, lumping=lumping, tip_bodies=tips,
        mode_shapes=tuple(shapes), modal_frequencies=tuple(freqs),
        damping_ratios=tuple(link.damping_ratio for link in arm.links),
        state_names=_state_names(modes), input_names=tuple(f"tau{i + 1}" for i in range(n)),
        output_names=_output_names(n), parameters=p, symbolic=sym,
        mass_matrix=_bind(sym.mass_matrix, p, "mass_matrix", 1),
        forward_dynamics=_bind(sym.forward_dynamics, p, "forward_dynamics", 2),
        energy=_bind(sym.energy, p, "energy", 1),
        kinetic_energy=_bind(sym.kinetic_energy, p, "kinetic_energy", 2),
        potential_energy=_bind(sym.potential_energy, p, "potential_energy", 1),
        outputs=_bind(sym.outputs, p, "outputs", 1),
    )
