"""``simulate(x0=...)``: a run started from a given state equals a run whose sample k is that state.

With a memoryless controller (joint PD without rate filter) and a constant reference, the closed
loop is a time-invariant map of the plant state alone, so a run started at x0 = X_A[k] (the state
of run A at sample k) must reproduce run A from sample k on. Checked on the nonlinear plant (RK4)
and on the linear one, whose run is also compared with a loop written here on scipy's matrix
exponential (independent of control.c2d and of the simulator).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from arms import two_link_arm

from flexctrl.controllers.pd import joint_pd
from flexctrl.models.arm import arm_dynamics
from flexctrl.models.linearize import coupled_model
from flexctrl.simulation import simulate

DT = 0.002
KP, KD = 8.0, 0.4


def _pd():
    return joint_pd(KP, KD, dt=DT, n_joints=2)


def _reference(t):
    return np.array([0.2, -0.1])


def test_nonlinear_run_from_a_given_state_continues_the_run_it_was_taken_from():
    plant = arm_dynamics(two_link_arm(damping_ratio=0.01), n_modes=2)
    start = np.zeros(plant.n_x)
    start[plant.n_q] = 0.5  # theta1_dot kick
    start[2] = 1e-3  # delta1_1
    run_a = simulate(_pd(), plant, t_final=60 * DT, reference=_reference, x0=start, compile=False)
    np.testing.assert_array_equal(run_a.x[0], start)
    k = 25
    run_b = simulate(_pd(), plant, t_final=35 * DT, reference=_reference, x0=run_a.x[k], compile=False)
    np.testing.assert_array_equal(run_b.x[0], run_a.x[k])
    np.testing.assert_allclose(run_b.x, run_a.x[k:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run_b.u, run_a.u[k:], rtol=0, atol=1e-10)


def test_linear_run_from_a_given_state_equals_a_hand_loop_and_continues_the_longer_run():
    model = coupled_model(two_link_arm(damping_ratio=0.01), (0.0, 0.0), n_modes=2)
    A, B, C = (np.asarray(m) for m in (model.ss.A, model.ss.B, model.ss.C))
    nx, nu = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((nu, nx + nu))]]) * DT)
    Ad, Bd = E[:nx, :nx], E[:nx, nx:]
    names = list(model.ss.output_labels)
    rows = [names.index(s) for s in ("theta1", "theta2")], [names.index(s) for s in ("theta1_dot", "theta2_dot")]
    start = np.zeros(nx)
    start[model.dynamics.n_q + 1] = -0.3
    x, hand = start.copy(), [start.copy()]
    for _ in range(40):
        y = model.y0 + C @ x
        u = KP * (_reference(0.0) - y[rows[0]]) - KD * y[rows[1]]
        x = Ad @ x + Bd @ (u - model.u0)
        hand.append(x.copy())
    run_a = simulate(_pd(), model, t_final=40 * DT, reference=_reference, x0=start)
    np.testing.assert_allclose(run_a.x, np.array(hand), rtol=0, atol=1e-12)
    k = 15
    run_b = simulate(_pd(), model, t_final=25 * DT, reference=_reference, x0=run_a.x[k])
    np.testing.assert_allclose(run_b.x, run_a.x[k:], rtol=0, atol=1e-13)
