"""Benchmark: C compiler flags of the one JIT policy (flexctrl.integrators.JIT_FLAGS).

The two-link test arm's right-hand side (3 modes per link, gravity) compiled at -O0 .. -O3 the way
:func:`flexctrl.integrators.jit_compile` does (build folder removed after loading), then 1000 RK4
steps (h = 1 ms, one ``mapaccum`` call) timed, best of 15 interleaved rounds. The policy's flags should be the cheapest
whose step time is within ~10 % of the fastest. Prints a table, then one line of JSON.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from flexctrl.integrators import JIT_FLAGS, c_compiler, rk4
from flexctrl.models.linearize import coupled_model

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from arms import two_link_arm  # noqa: E402

FLAG_SETS = (("-O0",), ("-O1",), ("-O2",), ("-O3",))


def main() -> None:
    compiler = c_compiler()
    if compiler is None:
        print(json.dumps({"benchmark": "jit_flags", "skipped": "no C compiler"}))
        return
    model = coupled_model(two_link_arm(gravity=9.81), (0.3, -0.5), n_modes=3)
    dyn = model.dynamics
    f, p = dyn.symbolic.forward_dynamics, ca.DM(dyn.parameters)
    U = np.tile(np.asarray(model.u0)[:, None], (1, 1000))
    rows, horizons = {}, {}
    for flags in FLAG_SETS:
        folder = tempfile.mkdtemp(prefix="flexctrl_bench_jit_")
        ins = [ca.SX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(f.n_in())]
        t0 = time.perf_counter()
        fc = ca.Function("fj", ins, [f(*ins)], {
            "jit": True, "compiler": "shell", "jit_cleanup": False, "der_options": {"jit": False},
            "jit_options": {"compiler": compiler, "flags": list(flags), "directory": folder + os.sep,
                            "cleanup": False}})
        rows[" ".join(flags)] = {"compile_s": round(time.perf_counter() - t0, 3)}
        shutil.rmtree(folder)
        x, u = ca.MX.sym("x", dyn.n_x), ca.MX.sym("u", 2)
        horizons[" ".join(flags)] = rk4(ca.Function("f", [x, u], [fc(x, u, p)]), 1e-3, graph="mx").mapaccum(1000)
    # rounds interleave the flag sets, so a burst of load on the shared machine hits them alike
    best = dict.fromkeys(horizons, float("inf"))
    for _ in range(15):
        for name, horizon in horizons.items():
            t0 = time.perf_counter()
            horizon(model.x0, U)
            best[name] = min(best[name], time.perf_counter() - t0)
    for name in rows:
        rows[name]["rk4_step_us"] = round(best[name] / 1000 * 1e6, 2)
    print(f"{'flags':<8}{'compile [s]':>12}{'RK4 step [us]':>15}   (load average {os.getloadavg()[0]:.1f})")
    for name, r in rows.items():
        print(f"{name:<8}{r['compile_s']:>12.3f}{r['rk4_step_us']:>15.2f}")
    print(f"policy: {' '.join(JIT_FLAGS)}")
    print(json.dumps({"benchmark": "jit_flags", "policy": list(JIT_FLAGS), "flags": rows,
                      "load_average": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
