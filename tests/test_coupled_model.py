"""Correctness of the coupled n-link flexible arm (models/arm.py, models/linearize.py).

References used here are independent of the CasADi energy assembly under test:

* kinetic and potential energy recomputed by brute force in numpy (positions of Gauss points of the
  deformed chain, velocities by finite differences of positions, bending energy from the mode
  shapes' curvature, not from the modal frequencies);
* the closed-form inertia matrix and gravity torques of a rigid two-link arm;
* central finite differences of the nonlinear forward dynamics;
* an independent Hermite finite-element model of one link on an elastic joint (tests/reference/fem.py);
* conservation of energy along accurate simulations.
"""

from __future__ import annotations

import functools
import math
import shutil

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexctrl.errors import ParameterError
from flexctrl.models.arm import arm_dynamics, arm_symbolic
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm, Link

from arms import two_link_arm
from reference import fem

G = 9.81


def two_link(gravity: float = 0.0, scale: float = 1.0, damping: float = 0.0) -> Arm:
    return two_link_arm(damping_ratio=damping, gravity=gravity, scale=scale)


def links(scale: float = 1.0, damping: float = 0.0) -> tuple[Link, Link]:
    """The test arm's links; ``scale`` multiplies EI and the joint stiffness (rigid limit)."""
    return two_link(scale=scale, damping=damping).links


PAYLOAD = two_link().payload


@pytest.fixture(scope="module")
def dyn_g():
    return arm_dynamics(two_link(G), n_modes=(2, 3))


def np_out(f, *args) -> np.ndarray:
    return np.asarray(f(*args), dtype=float).squeeze()


# --------------------------------------------------------------------------------------------
# Independent brute-force energies
# --------------------------------------------------------------------------------------------

def _chain(dyn, q, X):
    """Positions of the Gauss points of every link, hub positions, payload centre and angles."""
    arm, n = dyn.arm, dyn.n_links
    theta = q[:n]
    k = n
    r = np.zeros(2)
    phi = 0.0
    slope = 0.0
    pts, hubs, phis = [], [], []
    for i, (link, ms) in enumerate(zip(arm.links, dyn.mode_shapes)):
        d = q[k:k + ms.n_modes]
        k += ms.n_modes
        phi = phi + slope + theta[i]
        hubs.append(r.copy())
        phis.append(phi)
        x = X * link.length
        w = d @ ms.evaluate(X)
        R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        pts.append(r[:, None] + R @ np.vstack([x, w]))
        w_tip = d @ ms.evaluate([1.0])[:, 0]
        slope = d @ ms.evaluate([1.0], derivative=1)[:, 0] / link.length
        r = r + R @ np.array([link.length, w_tip])
    psi = phi + slope
    off = arm.payload.offset if arm.payload else 0.0
    centre = r + off * np.array([math.cos(psi), math.sin(psi)])
    return pts, hubs, phis, centre, psi, r


@functools.lru_cache
def _gauss(n_nodes):
    xg, wg = np.polynomial.legendre.leggauss(n_nodes)
    return 0.5 * (xg + 1), 0.5 * wg


def reference_energies(dyn, q, qd, n_nodes=100):
    """T and V by quadrature of the deformed chain (no modal integrals, no omega).

    Velocities are fourth-order central differences of positions along qdot, with a step that
    turns every frame by at most ~1e-3 rad (truncation ~1e-13, rounding ~1e-13).
    """
    X, W = _gauss(n_nodes)
    n = dyn.n_links
    rate = np.sum(np.abs(qd[:n]))
    k = n
    for link, ms in zip(dyn.arm.links, dyn.mode_shapes):
        rate += np.sum(np.abs(qd[k:k + ms.n_modes] * ms.dphi_tip)) / link.length
        k += ms.n_modes
    h = 1e-3 / (1.0 + rate)
    chains = {s: _chain(dyn, q + s * h * qd, X) for s in (-2, -1, 0, 1, 2)}

    def rate_of(get):
        """Fourth-order central difference of get(chain) along qdot."""
        c = {s: get(chain) for s, chain in chains.items()}
        return (-c[2] + 8 * c[1] - 8 * c[-1] + c[-2]) / (12 * h)

    mid = chains[0]
    arm, g = dyn.arm, dyn.arm.gravity
    T = V = 0.0
    k = dyn.n_links
    for i, (link, ms) in enumerate(zip(arm.links, dyn.mode_shapes)):
        rho, l = link.linear_density, link.length
        vel = rate_of(lambda c: c[0][i])
        T += 0.5 * rho * l * np.sum(W * np.sum(vel**2, axis=0))
        V += g * rho * l * np.sum(W * mid[0][i][1])
        phidot = rate_of(lambda c: c[2][i])
        T += 0.5 * link.hub_inertia * phidot**2
        if i > 0:
            hv = rate_of(lambda c: c[1][i])
            T += 0.5 * link.hub_mass * hv @ hv
            V += g * link.hub_mass * mid[1][i][1]
        d = q[k:k + ms.n_modes]
        k += ms.n_modes
        curv = d @ ms.evaluate(X, derivative=2) / l**2
        V += 0.5 * link.flexural_rigidity * l * np.sum(W * curv**2)
        if math.isfinite(link.joint_stiffness):
            slope0 = d @ ms.evaluate([0.0], derivative=1)[:, 0] / l
            V += 0.5 * link.joint_stiffness * slope0**2
    if arm.payload is not None:
        pl = arm.payload
        cv = rate_of(lambda c: c[3])
        psidot = rate_of(lambda c: c[4])
        T += 0.5 * pl.mass * cv @ cv + 0.5 * pl.inertia * psidot**2
        V += g * pl.mass * mid[3][1]
    return T, V


state_q = st.lists(st.floats(-math.pi, math.pi), min_size=2, max_size=2)
state_d = st.lists(st.floats(-0.05, 0.05), min_size=5, max_size=5)
state_v = st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7)


@settings(max_examples=20)
@given(state_q, state_d, state_v)
def test_energies_match_brute_force_quadrature(dyn_g, theta, delta, qd):
    """CasADi T(q, qdot) and V(q) equal a brute-force quadrature of the deformed chain."""
    q = np.array(theta + delta)
    qd = np.array(qd)
    T_ref, V_ref = reference_energies(dyn_g, q, qd)
    T = float(dyn_g.kinetic_energy(q, qd))
    V = float(dyn_g.potential_energy(q))
    assert T == pytest.approx(T_ref, rel=1e-10, abs=1e-12)
    # gravity potential has no natural zero: compare against the size of its terms
    assert abs(V - V_ref) <= 1e-11 * (abs(V_ref) + G * 2.0)


@settings(max_examples=30)
@given(state_q, state_d)
def test_mass_matrix_symmetric_positive_definite(dyn_g, theta, delta):
    q = np.array(theta + delta)
    M = np_out(dyn_g.mass_matrix, q)
    assert M.shape == (7, 7)
    assert np.allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 1e-6 * eig.max()
    np.linalg.cholesky(M)


@pytest.mark.parametrize("sigma2, payload", [(0.0, PAYLOAD), (math.inf, PAYLOAD), (100.0, None)])
def test_pinned_clamped_joints_and_no_payload(sigma2, payload):
    """Pinned (rigid mode alpha = 0) and clamped joints, and no payload: energies and M stay right."""
    l1, l2 = links()
    l2 = Link(length=l2.length, flexural_rigidity=l2.flexural_rigidity,
              linear_density=l2.linear_density, joint_stiffness=sigma2,
              hub_inertia=l2.hub_inertia, hub_mass=l2.hub_mass)
    dyn = arm_dynamics(Arm(links=(l1, l2), payload=payload, gravity=G), n_modes=(2, 3))
    if sigma2 == 0.0:
        assert dyn.modal_frequencies[1][0] == 0.0  # the link turns freely on its shaft
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-0.05, 0.05, 5)])
        qd = rng.uniform(-3, 3, 7)
        T_ref, V_ref = reference_energies(dyn, q, qd)
        assert float(dyn.kinetic_energy(q, qd)) == pytest.approx(T_ref, rel=1e-10)
        assert abs(float(dyn.potential_energy(q)) - V_ref) <= 1e-11 * (abs(V_ref) + 2 * G)
        np.linalg.cholesky(np_out(dyn.mass_matrix, q))


# --------------------------------------------------------------------------------------------
# Rigid limit: closed-form two-link inertia and gravity torques
# --------------------------------------------------------------------------------------------

def rigid_two_link(theta1: float, theta2: float):
    """Inertia matrix and gravity torques of the rigid two-link arm (uniform rods).

    Bodies: rotor 1 (J_h1, rate th1'), rod 1 (m1, about joint 1: m1 l1^2 / 3), hub 2 (point mass
    m_h2 at joint 2, rotor J_h2 at rate th1' + th2'), rod 2 (m2, centre l2/2 beyond joint 2,
    m2 l2^2 / 12 about its centre), payload (m_p, J_p about its centre, centre d = l2 + offset
    beyond joint 2).
    """
    L1, L2 = links()
    l1, l2 = L1.length, L2.length
    m1, m2 = L1.mass, L2.mass
    J1, J2, mh2 = L1.hub_inertia, L2.hub_inertia, L2.hub_mass
    mp, Jp, d = PAYLOAD.mass, PAYLOAD.inertia, L2.length + PAYLOAD.offset
    c2 = math.cos(theta2)
    M11 = (J1 + J2 + m1 * l1**2 / 3 + mh2 * l1**2
           + m2 * (l1**2 + l2**2 / 3 + l1 * l2 * c2)
           + mp * (l1**2 + d**2 + 2 * l1 * d * c2) + Jp)
    M12 = J2 + m2 * (l2**2 / 3 + l1 * l2 * c2 / 2) + mp * (d**2 + l1 * d * c2) + Jp
    M22 = J2 + m2 * l2**2 / 3 + mp * d**2 + Jp
    M = np.array([[M11, M12], [M12, M22]])
    c1, c12 = math.cos(theta1), math.cos(theta1 + theta2)
    tau2 = G * (m2 * l2 / 2 + mp * d) * c12
    tau1 = G * (m1 * l1 / 2 + (mh2 + m2 + mp) * l1) * c1 + tau2
    tip = np.array([l1 * math.cos(theta1) + l2 * math.cos(theta1 + theta2),
                    l1 * math.sin(theta1) + l2 * math.sin(theta1 + theta2)])
    return M, np.array([tau1, tau2]), tip


@pytest.mark.parametrize("config", [(0.0, 0.0), (0.4, 1.1), (-1.2, -2.5), (2.0, math.pi)])
def test_rigid_limit_matches_closed_form_two_link(config):
    """EI and joint stiffness x 1e9: joint block of M, holding torque and tip as a rigid arm."""
    model = coupled_model(two_link(G, scale=1e9), config, n_modes=2)
    M_ref, tau_ref, tip_ref = rigid_two_link(*config)
    # the static sag is ~1e-10 m at this stiffness, so M(q0) differs from M at zero deflection
    # by ~1e-10 of its size
    np.testing.assert_allclose(model.M[:2, :2], M_ref, rtol=0, atol=1e-9 * np.abs(M_ref).max())
    np.testing.assert_allclose(model.u0, tau_ref, rtol=1e-7, atol=1e-7 * np.abs(tau_ref).max())
    out = dict(zip(model.ss.output_labels, model.y0))
    np.testing.assert_allclose([out["ee_x"], out["ee_y"]], tip_ref, atol=1e-9)
    # the same joint block also at nominal stiffness (M does not depend on EI at zero deflection)
    nominal = arm_dynamics(two_link(), n_modes=2)
    M_nom = np_out(nominal.mass_matrix, np.concatenate([config, np.zeros(4)]))
    np.testing.assert_allclose(M_nom[:2, :2], M_ref, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# Linearisation
# --------------------------------------------------------------------------------------------

def fd_jacobian(f, x, u, rel=1e-6):
    """Central finite differences of xdot = f(x, u) in x and in u."""
    def ev(xx, uu):
        return np.asarray(f(xx, uu)).ravel()

    def column(z, j, fun):
        h = rel * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        return (fun(zp) - fun(zm)) / (2 * h)

    A = np.column_stack([column(x, j, lambda z: ev(z, u)) for j in range(x.size)])
    B = np.column_stack([column(u, j, lambda z: ev(x, z)) for j in range(u.size)])
    return A, B


def assert_columns_close(J, J_fd, rtol):
    scale = np.abs(J).max()
    for j in range(J.shape[1]):
        err = np.linalg.norm(J[:, j] - J_fd[:, j])
        assert err <= rtol * max(np.linalg.norm(J[:, j]), 1e-3 * scale), (j, err)


@pytest.mark.parametrize("gravity", [0.0, G])
def test_linearisation_equals_finite_difference_jacobian(gravity):
    model = coupled_model(two_link(gravity, damping=0.02), [0.3, -0.7], n_modes=3)
    f = model.dynamics.forward_dynamics
    A_fd, B_fd = fd_jacobian(f, model.x0.copy(), model.u0.copy())
    assert_columns_close(model.ss.A, A_fd, 1e-6)
    assert_columns_close(model.ss.B, B_fd, 1e-6)
    # the operating point is an equilibrium
    xdot0 = np.asarray(f(model.x0, model.u0)).ravel()
    assert np.abs(xdot0).max() <= 1e-8


def test_general_jacobian_equals_finite_differences_off_equilibrium(dyn_g):
    """The parametric linearisation Function is a true Jacobian at any state, not only at rest."""
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-0.03, 0.03, 5), rng.uniform(-2, 2, 7)])
    u = rng.normal(size=2)
    A, B, C = (np.asarray(v) for v in dyn_g.symbolic.linearization(x, u, dyn_g.parameters))
    A_fd, B_fd = fd_jacobian(dyn_g.forward_dynamics, x, u)
    assert_columns_close(A, A_fd, 1e-6)
    assert_columns_close(B, B_fd, 1e-6)
    C_fd, _ = fd_jacobian(lambda xx, uu: dyn_g.outputs(xx), x, u)
    assert_columns_close(C, C_fd, 1e-6)


@pytest.mark.parametrize("gravity", [0.0, G])
def test_linearisation_is_second_order_form(gravity):
    """A = [[0, I], [-M^-1 K, -M^-1 D]], B = [0; M^-1 B], y = Cq dq + Cv dq'."""
    model = coupled_model(two_link(gravity, damping=0.01), [0.5, 0.9], n_modes=(3, 2))
    nq = model.M.shape[0]
    Minv = np.linalg.inv(model.M)
    A = np.block([[np.zeros((nq, nq)), np.eye(nq)], [-Minv @ model.K, -Minv @ model.D]])
    B = np.vstack([np.zeros((nq, 2)), Minv @ model.B])
    np.testing.assert_allclose(model.ss.A, A, rtol=0, atol=1e-10 * np.abs(A).max())
    np.testing.assert_allclose(model.ss.B, B, rtol=0, atol=1e-10 * np.abs(B).max())
    np.testing.assert_allclose(model.ss.C, np.hstack([model.Cq, model.Cv]))
    assert np.all(model.ss.D == 0)
    assert np.allclose(model.K, model.K.T)
    if gravity == 0.0:
        assert np.all(model.u0 == 0) and np.all(model.x0[2:] == 0)
        # no joint stiffness: exactly n_links rigid modes
        assert np.allclose(model.omega_squared[:2], 0, atol=1e-9 * model.omega_squared[-1])
        assert model.omega_squared[2] > 1.0
    else:
        assert np.abs(model.u0).min() > 0.1 and np.any(model.x0[2:nq] != 0)


def test_gravity_hanging_is_stable_and_upright_is_not():
    """Hanging straight down: no sag, no holding torque, pendulum stiffness; upright: unstable."""
    hanging = coupled_model(two_link(G), [-math.pi / 2, 0.0], n_modes=2)
    assert np.abs(hanging.u0).max() < 1e-12 and np.abs(hanging.x0[2:6]).max() < 1e-12
    assert np.all(hanging.omega_squared > 0)
    # the rigid-body pair: roughly a double pendulum of ~0.5 m, i.e. a few rad/s
    assert 1.0 < math.sqrt(hanging.omega_squared[0]) < 10.0
    upright = coupled_model(two_link(G), [math.pi / 2, 0.0], n_modes=2)
    assert upright.omega_squared[0] < 0
    flat = coupled_model(two_link(), [-math.pi / 2, 0.0], n_modes=2)
    assert np.allclose(flat.omega_squared[:2], 0, atol=1e-9 * flat.omega_squared[-1])


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                    reason="needs a C compiler")
def test_compiled_forward_dynamics_matches_interpreted(dyn_g):
    f_jit = dyn_g.symbolic.compiled_forward_dynamics
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-0.03, 0.03, 5), rng.uniform(-2, 2, 7)])
    u = rng.normal(size=2)
    a = np_out(f_jit, x, u, dyn_g.parameters)
    b = np_out(dyn_g.forward_dynamics, x, u)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_named_signals_and_metadata():
    model = coupled_model(two_link(), [0.0, 0.0], n_modes=(1, 2))
    sys_ = model.ss
    assert sys_.state_labels == ["theta1", "theta2", "delta1_1", "delta2_1", "delta2_2",
                                 "theta1_dot", "theta2_dot", "delta1_1_dot", "delta2_1_dot",
                                 "delta2_2_dot"]
    assert sys_.input_labels == ["tau1", "tau2"]
    assert sys_.output_labels == [
        "theta1", "theta1_dot", "joint_deflection1", "base_curvature1", "tip_deflection1",
        "theta2", "theta2_dot", "joint_deflection2", "base_curvature2", "tip_deflection2",
        "ee_x", "ee_y"]
    dyn = model.dynamics
    assert dyn.n_links == 2 and dyn.n_modes == (1, 2)
    assert [ms.n_modes for ms in dyn.mode_shapes] == [1, 2]
    for link, ms, om in zip(dyn.arm.links, dyn.mode_shapes, dyn.modal_frequencies):
        np.testing.assert_allclose(om, ms.alpha**2 / link.time_scale)
    # sensor rows are the modal slopes/curvatures/tip values of the mode shapes
    ms2, l2 = dyn.mode_shapes[1], dyn.arm.links[1].length
    row = dict(zip(sys_.output_labels, model.Cq))
    np.testing.assert_allclose(row["joint_deflection2"][3:5], ms2.dphi_base / l2)
    np.testing.assert_allclose(row["base_curvature2"][3:5], ms2.ddphi_base / l2**2)
    np.testing.assert_allclose(row["tip_deflection2"][3:5], ms2.phi_tip)
    assert model.y0[-2] == pytest.approx(0.9) and model.y0[-1] == pytest.approx(0.0, abs=1e-15)


def test_damping_matrix_and_power_balance():
    """dE/dt along the flow = qdot.(B tau - D qdot), with D = 2 zeta omega rho l on the modes."""
    dyn = arm_dynamics(two_link(G, damping=0.05), n_modes=2)
    D = dyn.damping_matrix
    expect = np.concatenate([[0, 0]] + [2 * 0.05 * om * L.mass for om, L in
                                         zip(dyn.modal_frequencies, dyn.arm.links)])
    np.testing.assert_allclose(np.diag(D), expect)
    x = ca.MX.sym("x", dyn.n_x)
    u = ca.MX.sym("u", 2)
    power = ca.Function("P", [x, u], [ca.jtimes(dyn.energy(x), x, dyn.forward_dynamics(x, u))])
    rng = np.random.default_rng(7)
    for _ in range(5):
        xv = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-0.03, 0.03, 4), rng.uniform(-3, 3, 6)])
        uv = rng.normal(size=2)
        qd = xv[6:]
        expected = qd @ (dyn.input_matrix @ uv - D @ qd)
        assert float(power(xv, uv)) == pytest.approx(expected, rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------------------------
# Energy conservation of the nonlinear model
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("gravity", [0.0, G])
def test_energy_conserved_undamped_unforced(gravity):
    """Adams (cvodes, tolerances 1e-12) on the SX right-hand side; E = T + V stays constant."""
    dyn = arm_dynamics(two_link(gravity), n_modes=2)
    x = ca.SX.sym("x", dyn.n_x)
    ode = dyn.symbolic.forward_dynamics(x, np.zeros(2), dyn.parameters)
    t_grid = np.linspace(0.0, 10.0, 201)
    sim = ca.integrator("sim", "cvodes", {"x": x, "ode": ode}, 0.0, t_grid,
                        {"abstol": 1e-13, "reltol": 1e-12, "linear_multistep_method": "adams",
                         "max_num_steps": 10**7})
    x0 = np.array([0.3, -0.5, 0.01, -0.002, 0.005, 0.001, 2.0, -3.0, 0.1, 0.2, -0.3, 0.05])
    traj = np.asarray(sim(x0=x0)["xf"])
    E = np.asarray(dyn.energy.map(traj.shape[1])(traj)).ravel()
    E0 = float(dyn.energy(x0))
    # the arm really moves: joints swing and the links vibrate
    assert np.ptp(traj[0]) > 1.0 and np.ptp(traj[2]) > 1e-3
    scale = abs(E0) if gravity == 0.0 else float(dyn.kinetic_energy(x0[:6], x0[6:])) + abs(E0)
    assert np.max(np.abs(E - E0)) <= 1e-8 * scale


# --------------------------------------------------------------------------------------------
# Convergence in the number of modes, and the single-link FE reference
# --------------------------------------------------------------------------------------------

def test_frequencies_converge_with_modes():
    arm = two_link()
    table = []
    for m in range(1, 7):
        f = coupled_model(arm, [0.0, math.pi / 3], n_modes=m).natural_frequencies / (2 * math.pi)
        flex = f[2:]
        table.append([flex[k] if k < flex.size else math.nan for k in range(3)])
    table = np.array(table)
    lines = ["| modes/link | f1 [Hz] | f2 [Hz] | f3 [Hz] |", "|---:|---:|---:|---:|"]
    lines += [f"| {m} | " + " | ".join("-" if math.isnan(v) else f"{v:.6f}" for v in row) + " |"
              for m, row in zip(range(1, 7), table)]
    print("\nflexible frequencies of the two-link arm at theta = (0, pi/3), no gravity")
    print("\n".join(lines))
    for k in range(3):
        col = table[~np.isnan(table[:, k]), k]
        # Rayleigh-Ritz with nested bases: upper bounds that can only decrease
        assert np.all(np.diff(col) <= 1e-9 * col[0])
        steps = -np.diff(col)
        # The increments decay, but adding a mode to one link can matter more than the mode added
        # before it (f1: 5.7e-5 Hz then 6.6e-5 Hz at 3->4->5 modes), so compare increments over two
        # added modes, which must shrink strictly; f2 and f3 shrink at every single step.
        pairs = steps[:-1] + steps[1:]
        assert np.all(pairs[1:] < pairs[:-1]), (k, steps)
        if k > 0:
            assert np.all(steps[1:] < steps[:-1]), (k, steps)
        assert steps[-1] < 1e-4 * col[-1]  # 5 -> 6 modes: observed 1.8e-5 (f3)


def test_single_link_matches_finite_element_reference():
    link = links()[0]
    arm = Arm(links=(link,), payload=PAYLOAD)
    f = coupled_model(arm, [0.4], n_modes=8).natural_frequencies
    tip = PAYLOAD.tip_body()
    ref = fem.fem_link_frequencies(
        length=link.length, flexural_rigidity=link.flexural_rigidity,
        linear_density=link.linear_density, joint_stiffness=link.joint_stiffness,
        hub_inertia=link.hub_inertia, tip_mass=tip.mass, tip_inertia=tip.inertia,
        tip_first_moment=tip.first_moment, n_elements=200)
    assert f[0] == 0.0 or f[0] < 1e-6 * f[1]
    rel = np.abs(f[1:4] - ref[1:4]) / ref[1:4]
    # brief: <= 1e-4; observed ~6e-10 (the FE discretisation floor), so check much tighter
    assert np.all(rel <= 1e-7), rel


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n_modes", [[3], [3, 3, 3], 0, [2, 0], -1, 2.5, [2, 1.5], True, "3", None])
def test_bad_n_modes(n_modes):
    with pytest.raises(ValueError, match="n_modes"):
        arm_dynamics(two_link(), n_modes=n_modes)
    with pytest.raises(ParameterError, match="n_modes"):
        coupled_model(two_link(), [0.0, 0.0], n_modes=n_modes)


@pytest.mark.parametrize("configuration", [[0.0], [0.0, 0.0, 0.0], [0.0, math.nan],
                                           [math.inf, 0.0], "ab", [[0.0, 0.0]], None])
def test_bad_configuration(configuration):
    with pytest.raises(ParameterError, match="configuration"):
        coupled_model(two_link(), configuration, n_modes=2)


def test_arm_symbolic_is_cached_and_validated():
    assert arm_symbolic((2, 3)) is arm_symbolic([2, 3])
    with pytest.raises(ParameterError, match="n_modes"):
        arm_symbolic(3)
    with pytest.raises(ParameterError, match="n_modes"):
        arm_symbolic((2, 0))


def test_bad_arm_and_lumping():
    with pytest.raises(ValueError, match="links"):
        Arm(links=())
    with pytest.raises(ParameterError, match="arm"):
        arm_dynamics(links(), n_modes=2)
    with pytest.raises(ParameterError, match="lumping"):
        arm_dynamics(two_link(), n_modes=2, lumping="extended")
