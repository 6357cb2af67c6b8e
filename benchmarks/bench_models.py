"""Benchmark: coupled two-link flexible arm, 3 modes per link (models/arm/, models/linearize.py).

1. Build + linearise. The first ``coupled_model`` call of a process builds the CasADi graph of the
   structure (cached afterwards); then every new arm (here: EI and joint stiffness changed each
   time, so nothing numeric is reused) costs its mode shapes, the lumping and numeric evaluation of
   the cached Functions. Median of 7. Target: < 0.2 s after the first build.
2. One second of nonlinear simulation: gravity on, from the static equilibrium at
   theta = (0.3, -0.5) rad with a 0.5 rad/s kick on joint 1, holding torque applied. Methods:
   CVODES (Adams or BDF) on the interpreted SX right-hand side, CVODES Adams with functional
   iteration on the JIT-compiled right-hand side, fixed-step RK4 on the compiled right-hand side
   (one step per control sample, zero-order-hold input, the whole horizon in one ``mapaccum``
   call), and scipy ``solve_ivp`` (DOP853; BDF with the CasADi Jacobian) calling the CasADi
   Function. Accuracy: largest error of the positions q [rad, m] on a 10 ms grid against CVODES
   Adams at rtol 1e-12. Target: >= 100x faster than real time; methods are compared at equal
   accuracy (error <= 1e-6). Column ``rtol|dt``: relative tolerance, or the RK4 step [s].

Prints a table, then one line of JSON with the figures.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from flexctrl.models.linearize import coupled_model
from flexctrl.models.lumping import lumped_tip_bodies
from flexctrl.modal import mode_shapes
from flexctrl.params import Arm, dimensionless_groups

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from arms import two_link_arm  # noqa: E402 - the arm the tests verify is the arm measured here

N_MODES = 3
CONFIG = (0.3, -0.5)
T_END = 1.0
G = 9.81


def make_arm(scale: float = 1.0, gravity: float = G) -> Arm:
    """The two-link test arm; ``scale`` multiplies EI and the joint stiffnesses."""
    return two_link_arm(gravity=gravity, scale=scale)


def median_time(fn, repeats: int = 7) -> float:
    times = []
    for k in range(repeats):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


T_GRID = np.linspace(0.01, T_END, 100)  # where trajectories are compared


def cvodes(ode_x, ode_u, ode_p, ode, opts):
    return ca.integrator("sim", "cvodes", {"x": ode_x, "u": ode_u, "p": ode_p, "ode": ode},
                         0.0, T_GRID, opts)


def main() -> None:
    # ---- build + linearise -------------------------------------------------------------------
    t0 = time.perf_counter()
    model = coupled_model(make_arm(), CONFIG, n_modes=N_MODES)
    t_first = time.perf_counter() - t0

    scales = [1.0 + 0.05 * k for k in range(1, 8)]
    t_rebuild = median_time(lambda k: coupled_model(make_arm(scales[k]), CONFIG, n_modes=N_MODES))

    def modes_only(k):
        arm = make_arm(scales[k])
        for link, tip in zip(arm.links, lumped_tip_bodies(arm)):
            mode_shapes(*dimensionless_groups(link, tip).as_tuple(), n_modes=N_MODES)

    t_modes = median_time(modes_only)

    # ---- simulation --------------------------------------------------------------------------
    dyn = model.dynamics
    sym, p = dyn.symbolic, dyn.parameters
    x0 = model.x0.copy()
    x0[dyn.n_q] = 0.5  # theta1_dot kick
    u0 = model.u0.copy()
    xs, us, ps = ca.SX.sym("x", dyn.n_x), ca.SX.sym("u", 2), ca.SX.sym("p", sym.n_p)
    ode_sx = sym.forward_dynamics(xs, us, ps)

    ref = cvodes(xs, us, ps, ode_sx, {"abstol": 1e-14, "reltol": 1e-12,
                                      "linear_multistep_method": "adams", "max_num_steps": 10**7})
    x_ref = np.asarray(ref(x0=x0, u=u0, p=p)["xf"])

    t0 = time.perf_counter()
    f_jit = sym.compiled_forward_dynamics
    t_jit = time.perf_counter() - t0
    xm, um, pm = ca.MX.sym("x", dyn.n_x), ca.MX.sym("u", 2), ca.MX.sym("p", sym.n_p)
    ode_jit = f_jit(xm, um, pm)

    rows = []

    def record(name, rtol, run, repeats=7):
        times, traj = [], None
        for _ in range(repeats):
            t1 = time.perf_counter()
            traj = run()
            times.append(time.perf_counter() - t1)
        t = min(times)
        err = float(np.max(np.abs(traj[: dyn.n_q] - x_ref[: dyn.n_q])))
        rows.append(dict(method=name, setting=rtol, time_s=t, realtime_factor=T_END / t, max_error=err))

    for rtol in (1e-4, 1e-6, 1e-8):
        base = {"abstol": rtol * 1e-2, "reltol": rtol, "max_num_steps": 10**7}
        for label, extra, (X, U, P, ode) in (
            ("cvodes adams, SX (interpreted)", {"linear_multistep_method": "adams"}, (xs, us, ps, ode_sx)),
            ("cvodes bdf, SX (interpreted)", {"linear_multistep_method": "bdf"}, (xs, us, ps, ode_sx)),
            ("cvodes adams functional, JIT rhs", {"linear_multistep_method": "adams",
                                                  "nonlinear_solver_iteration": "functional"},
             (xm, um, pm, ode_jit)),
        ):
            integ = cvodes(X, U, P, ode, dict(base, **extra))
            record(label, rtol, lambda: np.asarray(integ(x0=x0, u=u0, p=p)["xf"]))

    # fixed-step RK4 on the compiled right-hand side, one step per control sample (ZOH input);
    # mapaccum runs the whole horizon inside one CasADi call
    for dt in (1e-3, 5e-4):
        n = int(round(T_END / dt))
        k1 = f_jit(xm, um, pm)
        k2 = f_jit(xm + dt / 2 * k1, um, pm)
        k3 = f_jit(xm + dt / 2 * k2, um, pm)
        k4 = f_jit(xm + dt * k3, um, pm)
        step = ca.Function("rk4", [xm, um, pm], [xm + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        horizon = step.mapaccum(n)
        U = np.tile(u0[:, None], (1, n))
        cols = np.rint(T_GRID / dt).astype(int) - 1
        record(f"RK4 fixed dt={dt * 1e3:g} ms, JIT rhs", dt,
               lambda: np.asarray(horizon(x0, U, p))[:, cols])

    # scipy: every right-hand side call crosses Python <-> CasADi (~0.1 ms here)
    F = sym.forward_dynamics
    lin = sym.linearization

    def rhs(t, x):
        return np.asarray(F(x, u0, p)).ravel()

    def jac(t, x):
        return np.asarray(lin(x, u0, p)[0])

    for rtol in (1e-6,):
        record("scipy DOP853", rtol, lambda: solve_ivp(rhs, (0, T_END), x0, method="DOP853", rtol=rtol,
                                                       atol=rtol * 1e-2, t_eval=T_GRID).y, repeats=1)
        record("scipy BDF + CasADi jacobian", rtol,
               lambda: solve_ivp(rhs, (0, T_END), x0, method="BDF", jac=jac, rtol=rtol,
                                 atol=rtol * 1e-2, t_eval=T_GRID).y, repeats=1)

    # ---- report ------------------------------------------------------------------------------
    f_max = float(np.max(model.natural_frequencies)) / (2 * math.pi)
    print(f"two-link arm, {N_MODES} modes/link, n_x = {dyn.n_x}, highest linear frequency "
          f"{f_max:.1f} Hz; cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f} "
          "(timings are the best of 7 runs, 1 for scipy)")
    print(f"{'step':<46}{'time [s]':>12}")
    print(f"{'first coupled_model (CasADi build + modes)':<46}{t_first:>12.4f}")
    print(f"{'coupled_model, new parameters (median of 7)':<46}{t_rebuild:>12.4f}")
    print(f"{'  of which mode shapes of both links':<46}{t_modes:>12.4f}")
    print(f"{'JIT compile of the right-hand side (once)':<46}{t_jit:>12.4f}")
    print()
    print(f"{'1 s simulation':<36}{'rtol|dt':>8}{'time [s]':>11}{'x real time':>13}{'max err':>11}")
    for r in rows:
        print(f"{r['method']:<36}{r['setting']:>8.0e}{r['time_s']:>11.4f}{r['realtime_factor']:>13.1f}"
              f"{r['max_error']:>11.1e}")
    # compare methods at equal accuracy: positions within 1e-5 / 1e-6 (rad, m) of the reference
    best = {}
    for tol in (1e-5, 1e-6):
        accurate = [r for r in rows if r["max_error"] <= tol]
        best[tol] = max(accurate, key=lambda r: r["realtime_factor"])
    ok_build = t_rebuild < 0.2
    print(f"target build + linearisation < 0.2 s: {'met' if ok_build else 'NOT met'} ({t_rebuild:.3f} s)")
    for tol, r in best.items():
        print(f"target simulation >= 100x real time with error <= {tol:.0e}: "
              f"{'met' if r['realtime_factor'] >= 100 else 'NOT met'} ({r['realtime_factor']:.0f}x, "
              f"{r['method']}, error {r['max_error']:.1e})")
    print(json.dumps({
        "benchmark": "coupled_two_link", "n_modes": [N_MODES, N_MODES], "n_states": dyn.n_x,
        "first_build_s": round(t_first, 4), "rebuild_linearize_median_s": round(t_rebuild, 4),
        "mode_shapes_median_s": round(t_modes, 4), "jit_compile_s": round(t_jit, 3),
        "load_average": round(os.getloadavg()[0], 2),
        "simulation": [{k: (float(f"{v:.4g}") if isinstance(v, float) else v) for k, v in r.items()}
                       for r in rows],
        "best_realtime_factor_err_1e-5": round(best[1e-5]["realtime_factor"], 1),
        "best_method_err_1e-5": best[1e-5]["method"],
        "best_realtime_factor_err_1e-6": round(best[1e-6]["realtime_factor"], 1),
        "best_method_err_1e-6": best[1e-6]["method"],
        "target_build_met": ok_build,
        "target_sim_met_err_1e-5": best[1e-5]["realtime_factor"] >= 100,
        "target_sim_met_err_1e-6": best[1e-6]["realtime_factor"] >= 100,
    }))


if __name__ == "__main__":
    main()
