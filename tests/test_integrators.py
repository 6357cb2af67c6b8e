"""The one RK4 and the one JIT policy (flexctrl.integrators).

* order 4: on x' = x (1 - x) (logistic; exact solution 1 / (1 + (1/x0 - 1) e^-t)) the error at t = 1
  falls by 2^4 per halving of the step, through the unrolled, the ``mapaccum`` and the remainder paths;
* sensitivities: on a linear x' = A x + B u, RK4 with step h is x+ = P(hA) x + ... with
  P(z) = 1 + z + z^2/2 + z^3/6 + z^4/24, so d x(dt)/dx = P(hA)^N exactly (written here with numpy);
* equality with the unrolled step the simulation used before this module (copied below verbatim)
  on the two-link arm, to 1e-12;
* the JIT policy: a subprocess with its own TMPDIR compiles, evaluates and exits; TMPDIR stays empty.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from arms import two_link_arm

from flexctrl.errors import ParameterError
from flexctrl.integrators import c_compiler, rk4, rk4_with_sensitivities
from flexctrl.models.arm import arm_dynamics


def _logistic():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return ca.Function("f", [x, u], [x * (1 - x) + u])


def test_rk4_converges_with_order_four_through_every_block_layout():
    f, x0 = _logistic(), 0.1
    exact = 1.0 / (1.0 + (1.0 / x0 - 1.0) * math.exp(-1.0))
    steps = [5, 10, 20, 40, 80]  # 40 and 80 exceed max_unrolled=32: mapaccum blocks (80 = 2 x 27 + a remainder of 26)
    errors = [abs(float(rk4(f, 1.0, substeps=s)(x0, 0.0)) - exact) for s in steps]
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert all(3.8 < p < 4.2 for p in orders), (errors, orders)
    # the layout does not change the arithmetic: 40 steps unrolled at once or as blocks of 7 + remainder
    one = float(rk4(f, 1.0, substeps=40, max_unrolled=40)(x0, 0.0))
    assert float(rk4(f, 1.0, substeps=40, max_unrolled=7)(x0, 0.0)) == pytest.approx(one, abs=1e-15)


def test_sensitivities_are_the_exact_derivatives_of_the_rk4_map_on_a_linear_system():
    A = np.array([[0.0, 1.0], [-4.0, -0.3]])
    B = np.array([[0.0], [1.0]])
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.DM(A) @ x + ca.DM(B) @ u])
    dt, N = 0.5, 37
    out = rk4_with_sensitivities(rk4(f, dt, substeps=N))([0.3, -0.2], [0.7])
    z = (dt / N) * A
    P = np.eye(2) + z + z @ z / 2 + z @ z @ z / 6 + z @ z @ z @ z / 24
    Ad = np.linalg.matrix_power(P, N)
    Q = dt / N * (np.eye(2) + z / 2 + z @ z / 6 + z @ z @ z / 24) @ B  # per-step input map
    Bd = sum(np.linalg.matrix_power(P, k) for k in range(N)) @ Q
    np.testing.assert_allclose(np.asarray(out[1]), Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(out[2]), Bd, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(out[0]).ravel(), Ad @ [0.3, -0.2] + Bd @ [0.7], rtol=1e-12)


def _old_simulation_rk4(f, x, u, h, blocks, per_block):
    """simulation._NonlinearPlant._rk4 as it was before flexctrl.integrators (verbatim)."""
    xk = x
    for _ in range(per_block):
        k1 = f(xk, u)
        k2 = f(xk + h / 2 * k1, u)
        k3 = f(xk + h / 2 * k2, u)
        k4 = f(xk + h * k3, u)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    block = ca.Function("plant_block", [x, u], [ca.densify(xk)])
    if blocks == 1:
        return block
    xm, um = ca.MX.sym("x", x.shape[0]), ca.MX.sym("u", u.shape[0])
    trajectory = block.mapaccum("plant_blocks", blocks)(xm, ca.repmat(um, 1, blocks))
    return ca.Function("plant_step", [xm, um], [trajectory[:, -1]])


@pytest.mark.parametrize("blocks, per_block", [(1, 9), (3, 20)])
def test_equal_to_the_old_unrolled_step_on_the_arm(blocks, per_block):
    dyn = arm_dynamics(two_link_arm(gravity=9.81, damping_ratio=0.02), n_modes=2)
    dt = 0.002
    x, u = ca.SX.sym("x", dyn.n_x), ca.SX.sym("u", 2)
    old = _old_simulation_rk4(dyn.forward_dynamics, x, u, dt / (blocks * per_block), blocks, per_block)
    new = rk4(dyn.forward_dynamics, dt, substeps=blocks * per_block)
    rng = np.random.default_rng(7)
    for _ in range(3):
        xv, uv = 0.1 * rng.normal(size=dyn.n_x), rng.normal(size=2)
        a, b = np.asarray(new(xv, uv)).ravel(), np.asarray(old(xv, uv)).ravel()
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))


def test_bad_arguments_are_refused():
    f = _logistic()
    with pytest.raises(ParameterError, match="substeps"):
        rk4(f, 1.0, substeps=0)
    with pytest.raises(ParameterError, match="dt"):
        rk4(f, -1.0)
    with pytest.raises(ParameterError, match="graph"):
        rk4(f, 1.0, graph="ssa")


@pytest.mark.skipif(c_compiler() is None, reason="needs a C compiler")
def test_jit_compile_leaves_no_build_folder_behind(tmp_path):
    code = """
import casadi as ca
from flexctrl.integrators import jit_compile, rk4
x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
f = ca.Function("f", [x, u], [ca.vertcat(x[1], -x[0] + u)])
fast = jit_compile(f)
assert [float(v) for v in fast([1.0, 2.0], 3.0).nonzeros()] == [2.0, 2.0]
step = rk4(fast, 1.0, substeps=40, graph="mx")        # the compiled code, called after its folder is gone
print(float(step([1.0, 0.0], 0.0)[0]))
"""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) == pytest.approx(math.cos(1.0), abs=1e-8)  # RK4 error ~3e-9 here
    assert "WARNING" not in out.stderr
    assert list(tmp.iterdir()) == []


def test_dt_must_not_be_a_bool():
    with pytest.raises(ParameterError, match="dt"):
        rk4(_logistic(), True)
