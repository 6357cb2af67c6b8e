"""Linear MPC with reference preview: each stage's target from that stage's reference.

* The previewed plan equals the minimiser of the MPC cost written here by forward simulation
  (x_{k+1} = A x_k + B (u_k - u0), stage k penalised against the steady state of r_k) and solved
  as a plain least-squares problem, not through the condensed QP.
* On the linear two-link plant (3 modes per link, ZOH from ``control.c2d``) driven in a loop
  written here, the RMS tracking error of theta over a quintic move falls by more than 2x with
  preview.
* A constant window is the single-reference problem exactly; a window for a preview-free MPC or of
  the wrong shape is refused.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from flexctrl.controllers.mpc import linear_mpc
from flexctrl.errors import ParameterError
from flexctrl.maneuver import Maneuver
from flexctrl.models.linearize import coupled_model
from arms import two_link_arm

DT, N = 0.01, 50
Q_OUT = {"theta1": 1e4, "theta2": 1e4, "theta1_dot": 1.0, "theta2_dot": 1.0,
         "tip_deflection1": 1e5, "tip_deflection2": 1e5}
MOVE = Maneuver(start=(0.0, 0.0), goal=(0.5, -0.3), duration=1.0)


@pytest.fixture(scope="module")
def arm():
    return two_link_arm(damping_ratio=0.01)


@pytest.fixture(scope="module")
def model(arm):
    return coupled_model(arm, (0.0, 0.0), n_modes=2)


def _window(t):
    return np.array([MOVE(t + j * DT) for j in range(N + 1)])


def test_previewed_plan_minimises_the_cost_written_by_forward_simulation(model):
    mpc = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2)
    assert mpc.preview_steps == N
    W = _window(0.3)
    x = 1e-3 * np.random.default_rng(0).standard_normal(model.ss.nstates)
    sol = mpc.solve(x, W)
    A, B, n = mpc.Ad, mpc.Bd, mpc.n_joints

    def sqrt_psd(M):
        w, V = np.linalg.eigh(0.5 * (M + M.T))
        return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T

    Qh, Rh, Ph = sqrt_psd(mpc.Q), sqrt_psd(mpc.R), sqrt_psd(mpc.P)
    XS = [mpc.steady_state(r)[0] for r in W]
    US = [mpc.steady_state(r)[1] for r in W]

    def residual(U):  # U: absolute torques (N, n)
        xk, out = x.copy(), []
        for k in range(N):
            out += [Qh @ (xk - XS[k]), Rh @ (U[k] - mpc.u0 - US[k])]
            xk = A @ xk + B @ (U[k] - mpc.u0)
        out.append(Ph @ (xk - XS[N]))
        return np.concatenate(out)

    base = np.tile(mpc.u0, (N, 1))
    r0 = residual(base)
    M = np.column_stack([residual(base + e.reshape(N, n)) - r0 for e in np.eye(N * n)])
    V = np.linalg.lstsq(M, -r0, rcond=None)[0].reshape(N, n) + base
    np.testing.assert_allclose(sol.plan, V, rtol=1e-6, atol=1e-8 * np.abs(V).max())
    # the same with the solver instead of the exact unconstrained shortcut
    sol2 = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2, shortcut=False).solve(x, W)
    np.testing.assert_allclose(sol2.plan, V, rtol=1e-5, atol=1e-6 * np.abs(V).max())


def _run(mpc, plant, use_window):
    d = control.c2d(plant.ss, DT, method="zoh")
    Ad, Bd, C = np.asarray(d.A), np.asarray(d.B), np.asarray(plant.ss.C)
    names = list(plant.ss.output_labels)
    rows = [names.index(s) for s in mpc.sensors]
    th = [names.index("theta1"), names.index("theta2")]
    x = np.zeros(Ad.shape[0])
    y = plant.y0 + C @ x
    st = mpc.start(y[rows], MOVE(0.0))
    err = []
    for k in range(int(round(1.5 / DT))):
        t = k * DT
        r = _window(t) if use_window else MOVE(t)
        out = mpc.step(st, y[rows], r)
        st = out.state
        if t <= MOVE.duration:
            err.append(y[th] - MOVE(t))
        x = Ad @ x + Bd @ (out.u - plant.u0)
        y = plant.y0 + C @ x
    return np.sqrt(np.mean(np.sum(np.array(err) ** 2, axis=1))), np.sqrt(np.mean(np.array(err) ** 2, axis=0))


def test_preview_reduces_the_tracking_error_on_the_linear_two_link_plant(arm, model):
    plant = coupled_model(arm, (0.0, 0.0), n_modes=3)
    with_preview = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2, torque_limit=2.0, preview=True)
    without = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2, torque_limit=2.0, preview=False)
    assert without.preview_steps == 0
    e1, j1 = _run(with_preview, plant, True)
    e0, j0 = _run(without, plant, False)
    print(f"\nRMS |theta - r| over the move [rad]: without preview {e0:.4g} (per joint {j0.round(4)}), "
          f"with preview {e1:.4g} (per joint {j1.round(4)})")
    assert e1 < e0 / 2
    assert np.all(j1 < j0)
    # the small-signal loop is about the feedback, not the reference: identical
    np.testing.assert_array_equal(with_preview.unconstrained_controller().Ac, without.unconstrained_controller().Ac)


def test_constant_window_is_the_single_reference_problem_and_bad_windows_are_refused(model):
    mpc = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2, torque_limit=2.0)
    x = np.zeros(model.ss.nstates)
    r = np.array([0.4, -0.2])
    a, b = mpc.solve(x, r), mpc.solve(x, np.tile(r, (N + 1, 1)))
    np.testing.assert_array_equal(a.u, b.u)
    short = mpc.solve(x, _window(0.5)[:10])  # a short window is held at its last row
    full = mpc.solve(x, np.vstack([_window(0.5)[:10], np.tile(_window(0.5)[9], (N - 9, 1))]))
    np.testing.assert_array_equal(short.u, full.u)
    off = linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2, preview=False)
    with pytest.raises(ParameterError, match="preview=False"):
        off.solve(x, _window(0.0))
    for bad in (np.zeros((N + 2, 2)), np.zeros((5, 3)), np.full((3, 2), np.nan)):
        with pytest.raises(ParameterError, match="window"):
            mpc.solve(x, bad)
    with pytest.raises(ParameterError, match="preview"):
        linear_mpc(model, dt=DT, horizon=N, Q=Q_OUT, R=1e-2, preview="yes")
