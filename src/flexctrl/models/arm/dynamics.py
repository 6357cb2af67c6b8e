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

Kinematics and energies
-----------------------
The frames, joint positions and velocities are :func:`.kinematics.planar_chain` (the exact
nonlinear kinematics of the deformed chain; each link is linear-elastic in its own frame, as usual
for Euler-Bernoulli links); T and V are :func:`.energies.arm_energies` (closed-form modal
integrals, hubs and payload as rigid bodies, gravity along -y).

Generalised forces: actuator torque ``tau_i`` on ``theta_i`` (it acts between stator i and shaft i,
whose relative angle is exactly ``theta_i``), and modal damping ``-2 zeta_i omega_ij m_i
deltadot_ij``. Lagrange's equations, with ``T`` quadratic in ``qdot`` and ``M(q)`` its Hessian in ``qdot``
(the mass matrix):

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
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from ...errors import ParameterError
from ...modal import ModeShapes, mode_shapes
from ...params import Arm, TipBody, dimensionless_groups
from ...integrators import jit_compile, resolve_compile
from ..lumping import LumpingPolicy, lumped_tip_bodies
from .energies import arm_energies
from .lagrange import equations_of_motion, linearization
from .layout import ParameterLayout, input_names, normalise_n_modes, output_names, state_names

__all__ = ["ArmDynamics", "ArmSymbolic", "arm_dynamics", "arm_symbolic", "normalise_n_modes", "resolve_compile",
           "link_parameters", "global_parameters",
           "clear_arm_symbolic_cache"]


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
    layout: ParameterLayout = field(repr=False)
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
        or ``cc``); compiling takes ~0.4 s for the two-link model (:func:`flexctrl.integrators.jit_compile`:
        the one JIT policy, which leaves no build folder behind).

        Raises
        ------
        SolverError
            If no C compiler is available or compilation fails.
        """
        return jit_compile(self.forward_dynamics, name="forward_dynamics_jit")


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


def _function(name, ins, outs, in_names, out_names, cse=False) -> ca.Function:
    # AD leaves repeated subexpressions (the same cos(phi_i) in many Hessian entries): eliminating
    # them makes the hot right-hand side ~7 % cheaper; on the large, once-per-model linearisation
    # graph it would cost more build time than it saves.
    return ca.Function(name, ins, ca.cse(list(outs)) if cse else outs, in_names, out_names)


def clear_arm_symbolic_cache() -> None:
    """Forget every cached :class:`ArmSymbolic` (at most 64 structures are kept, least recently used dropped)."""
    _build_symbolic.cache_clear()


@functools.lru_cache(maxsize=64)
def _build_symbolic(n_modes: tuple[int, ...]) -> ArmSymbolic:
    """The :class:`ArmSymbolic` of one structure (cached: 64 structures, ``_build_symbolic.cache_clear()``)."""
    n = len(n_modes)
    lay = ParameterLayout(n_modes)
    nq = n + sum(n_modes)
    p = ca.SX.sym("p", lay.size)
    q = ca.SX.sym("q", nq)
    qd = ca.SX.sym("qdot", nq)
    u = ca.SX.sym("u", n)
    en = arm_energies(q, qd, p, lay)
    T, V = en.kinetic, en.potential
    eom = equations_of_motion(T, V, en.damping, q, qd, u)
    x = ca.vertcat(q, qd)
    xdot = ca.vertcat(qd, eom.qdd)
    A, B = linearization(eom, q, qd, u)
    fn = _function
    return ArmSymbolic(
        n_modes=n_modes, n_q=nq, n_p=lay.size, layout=lay,
        kinetic_energy=fn("kinetic_energy", [q, qd, p], [T], ["q", "qdot", "p"], ["T"]),
        potential_energy=fn("potential_energy", [q, p], [V], ["q", "p"], ["V"]),
        energy=fn("energy", [x, p], [T + V], ["x", "p"], ["E"]),
        mass_matrix=fn("mass_matrix", [q, p], [eom.mass], ["q", "p"], ["M"]),
        forward_dynamics=fn("forward_dynamics", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], cse=True),
        outputs=fn("outputs", [x, p], [en.outputs], ["x", "p"], ["y"]),
        linearization=fn("linearization", [x, u, p], [A, B, ca.jacobian(en.outputs, x)],
                         ["x", "u", "p"], ["A", "B", "C"]),
        potential_gradient=fn("potential_gradient", [q, p], [ca.gradient(V, q)], ["q", "p"], ["dVdq"]),
        potential_hessian=fn("potential_hessian", [q, p], [ca.hessian(V, q)[0]], ["q", "p"], ["K"]),
    )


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
        Entries of the parameter vector for this link (see :class:`.layout.ParameterLayout`).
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
        state_names=state_names(modes), input_names=input_names(n), output_names=output_names(n), parameters=p, symbolic=sym,
        mass_matrix=_bind(sym.mass_matrix, p, "mass_matrix", 1),
        forward_dynamics=_bind(sym.forward_dynamics, p, "forward_dynamics", 2),
        energy=_bind(sym.energy, p, "energy", 1),
        kinetic_energy=_bind(sym.kinetic_energy, p, "kinetic_energy", 2),
        potential_energy=_bind(sym.potential_energy, p, "potential_energy", 1),
        outputs=_bind(sym.outputs, p, "outputs", 1),
    )
