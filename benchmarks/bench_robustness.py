"""Benchmark: eigen-analysis robustness sweep (robustness/truth.py, evaluate.py, sweeps.py).

The sample: the two-link test arm's truth plant rebuilt at a new joint-1 stiffness (6 modes per
link: new certified roots, new modal integrals, M, K, C of the coupled model, A and B, ZOH at the
controller's period) and the closed-loop eigenvalues with an LQG controller designed on 2 modes
per link (sensors theta1, theta2, joint_deflection1, joint_deflection2): one row of
``evaluate_sample(..., margins=False)`` (stable, spectral radius and abscissa, least damping).

1. Breakdown of one sample, stage by stage, on one core (BLAS single-threaded), against the
   reference path it replaces (``mode_shapes``, the CasADi linearisation Function, ``control.c2d``).
   CPU time (``time.process_time``) so that other processes on the machine do not count; best of 5.
2. ``sweep_1d`` serial (one core): samples per second, CPU and wall clock.
3. The same sweep on ``process_pool(2)`` (2 worker processes, chunks of 64 samples, workers warmed
   up first), interleaved with serial runs of the same size, best of 3 each: wall-clock samples
   per second and the speed-up over serial. The workers' own CPU time (read with psutil, if
   installed) gives the share of the 2 cores the OS actually gave them and the samples per
   worker-CPU-second: a per-CPU efficiency of ~1 with a low share means the speed-up is limited by
   other jobs on the machine, not by the sweep (the load average is printed too).

4. With gravity (the arm at theta = (-1.2, 0.5) rad, g = 9.81 m/s^2, LQG designed there): one
   ``evaluate_sample`` on one core, where each sample re-solves the static sag at the new
   stiffness (Newton on dV/ddelta), against the full rebuild it replaces (``coupled_model`` of the
   arm with the new stiffness, ``control.c2d``, eigenvalues), and the largest difference of their
   closed-loop spectral radii.

5. Before/after (issue 14), in the same run: the per-sample path as it was before issue 14
   (``baseline_eigen_row`` below, a verbatim copy of the old ``evaluate_sample(margins=False)``
   body: numpy Cholesky and inverse, a CasADi buffer made per call, the x-coordinate transforms)
   against today's ``evaluate_sample`` and today's serial sweep (chunks evaluated as stacks); and
   the manoeuvre path of a sample: the old truth plant (``TruthPlants.plant``, a CasADi rebuild of
   the coupled model) against ``TruthPlants.linear_plant`` (the fast matrices), each followed by
   the same simulation and metrics.

Target: >= 2000 samples/s per core (issue 14; issue 5 asked 500); near-linear scaling with workers.
Prints a table, then one line of JSON with the figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import math

import control
import numpy as np
import scipy.linalg

import flexctrl
from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.modal.shapes import modal_integrals, mode_shapes
from flexctrl.models.arm import global_parameters, link_parameters
from flexctrl.models.linearize import coupled_model
from flexctrl.robustness import TruthPlants, blas_threads, evaluate_sample, process_pool, sweep_1d
from flexctrl.robustness.closed_loop import closed_loop_matrix
from flexctrl.robustness.evaluate import _eigvals
from flexctrl.simulation import Maneuver, metrics, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from arms import two_link_arm  # noqa: E402 - the arm the tests verify is the arm measured here

DT = 0.002
N_TRUTH = 6
N_SERIAL = 2000
N_PARALLEL = 4000


def make_arm():
    return two_link_arm(damping_ratio=0.01)


def make_lqg(arm, configuration=(0.0, 0.0)):
    design = coupled_model(arm, configuration, n_modes=2)
    d = lqr_design(design, {"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1e3, "tip_deflection2": 1e3},
                   1.0, dt=DT)
    return lqg(d, sensors=["theta1", "theta2", "joint_deflection1", "joint_deflection2"])


# ---- the per-sample path before issue 14 (the baseline), copied verbatim from that version -----


def _baseline_raw(plants, stiffness):
    p, omegas = plants._parameters(stiffness)
    nq, nx = plants.n_q, 2 * plants.n_q
    Mt, Kt, Ct = np.empty((nq, nq)), np.empty((nq, nq)), np.empty((nx, plants._ny))
    q0 = plants._operating_point(p)
    buf, run = plants._mkc_fn.buffer()
    buf.set_arg(0, memoryview(p))
    buf.set_arg(1, memoryview(q0))
    buf.set_res(0, memoryview(Mt))
    buf.set_res(1, memoryview(Kt))
    buf.set_res(2, memoryview(Ct))
    run()
    M = 0.5 * (Mt + Mt.T)
    K = 0.5 * (Kt + Kt.T)
    d = plants._d0.copy()
    for j, om in omegas.items():
        off, m, link = plants._link_offset[j], plants.n_modes[j], plants.arm.links[j]
        d[off:off + m] = 2.0 * link.damping_ratio * om * link.mass
    return M, d, K, Ct.T


def _baseline_discrete_similar(plants, stiffness, dt):
    M, d, K, C = _baseline_raw(plants, stiffness)
    nq, n, nu = plants.n_q, 2 * plants.n_q, plants.arm.n_links
    L = np.linalg.cholesky(M)
    Li = np.linalg.inv(L)
    Ks = Li @ K @ Li.T
    Ds = (Li * d) @ Li.T
    c = math.sqrt(max(float(np.max(np.diag(Ks))), 1.0))
    E = np.zeros((n + nu, n + nu))
    E[:nq, nq:n] = np.eye(nq) * (c * dt)
    E[nq:n, :nq] = Ks * (-dt / c)
    E[nq:n, nq:n] = Ds * (-dt)
    E[nq:n, n:] = Li[:, :nu] * (dt / c)
    F = scipy.linalg.expm(E)
    Tl = np.zeros((n, n))
    Tl[:nq, :nq] = Li.T
    Tl[nq:, nq:] = Li.T * c
    Tr = np.zeros((n, n))
    Tr[:nq, :nq] = L.T
    Tr[nq:, nq:] = L.T / c
    return F[:n, :n], F[:n, n:], C @ Tl


def baseline_eigen_row(controller, plants, stiffness):
    """One eigen-analysis row exactly as ``evaluate_sample(margins=False)`` computed it before issue 14."""
    Ad, Bd, C = _baseline_discrete_similar(plants, stiffness, controller.dt)
    rows = [plants.output_names.index(s) for s in controller.sensors]
    Cs = C[rows]
    z = _eigvals(closed_loop_matrix(controller, Ad, Bd, Cs))
    rho = float(np.max(np.abs(z)))
    with np.errstate(divide="ignore"):
        s = np.log(z.astype(complex)) / controller.dt
    osc = s[np.abs(s.imag) > 1e-6]
    row = {f"sigma{j + 1}": float(v) for j, v in sorted(stiffness.items())}
    row.update(stable=bool(rho < 1.0), spectral_radius=rho, spectral_abscissa=float(np.max(s.real)),
               least_damping=float(np.min(-osc.real / np.abs(osc))) if osc.size else math.inf)
    return row


def _max_rel_diff(rows_a, rows_b, keys=("spectral_radius", "least_damping", "spectral_abscissa")):
    out = {}
    for k in keys:
        a = np.array([r[k] for r in rows_a])
        b = np.array([r[k] for r in rows_b])
        out[k] = float(np.max(np.abs(a - b) / np.abs(a)))
    return out


def cpu_us(fn, n=200, reps=5):
    """Best-of-reps CPU time per call [us]."""
    fn(0)
    best = float("inf")
    for _ in range(reps):
        t0 = time.process_time()
        for k in range(n):
            fn(k)
        best = min(best, (time.process_time() - t0) / n)
    return best * 1e6


def _worker_processes(ex):
    try:
        import psutil  # only to read the workers' CPU time (a Dask dependency, not flexctrl's)
    except ImportError:
        return []
    return [psutil.Process(pid) for pid in list(getattr(ex, "_processes", {}) or {})]


def _cpu(procs) -> float:
    if not procs:
        return float("nan")
    return sum(p.cpu_times().user + p.cpu_times().system for p in procs)


def main() -> None:
    arm = make_arm()
    ctrl = make_lqg(arm)
    plants = TruthPlants(arm, [0.0, 0.0], n_modes=N_TRUTH)
    sig = np.geomspace(20.0, 2000.0, 997)
    link, tip = arm.links[0], plants._tips[0]
    g = flexctrl.dimensionless_groups(link, tip)
    Ks = sig * link.length / link.flexural_rigidity
    rows = [plants.output_names.index(s) for s in ctrl.sensors]

    with blas_threads(1):
        st = {0: 150.0}
        A, B, C = plants.matrices(st)
        Ad, Bd, _ = plants.discrete(st, DT)
        Adz, Bdz, Cz = plants.discrete_similar(st, DT)
        Acl = closed_loop_matrix(ctrl, Ad, Bd, C[rows])
        stages = {
            # the path evaluate_sample(margins=False) takes
            "modes: certified roots + modal integrals": cpu_us(
                lambda k: modal_integrals(Ks[k % 997], g.Lambda, g.Gamma, g.mu, n_modes=N_TRUTH)),
            "parameter vector + CasADi M, K, C (buffers)": None,
            "ZOH: mass-normalised scaled expm": None,  # discrete_similar (no transform back)
            "closed-loop matrix + LAPACK dgeev": cpu_us(lambda k: _eigvals(closed_loop_matrix(ctrl, Adz, Bdz, Cz[rows]))),
            "row (log z, damping, abscissa, dict)": None,
        }
        t_raw = cpu_us(lambda k: plants._raw({0: sig[k % 997]}))
        t_disc = cpu_us(lambda k: plants.discrete_similar({0: sig[k % 997]}, DT))
        t_eval = cpu_us(lambda k: evaluate_sample(ctrl, plants, {0: sig[k % 997]}, margins=False))
        t_modes = stages["modes: certified roots + modal integrals"]
        stages["parameter vector + CasADi M, K, C (buffers)"] = t_raw - t_modes
        stages["ZOH: mass-normalised scaled expm"] = t_disc - t_raw
        stages["row (log z, damping, abscissa, dict)"] = t_eval - t_disc - stages["closed-loop matrix + LAPACK dgeev"]
        stages["evaluate_sample (total)"] = t_eval
        ref = {
            "modes (mode_shapes)": cpu_us(lambda k: mode_shapes(Ks[k % 997], g.Lambda, g.Gamma, g.mu,
                                                                 n_modes=N_TRUTH), n=50),
            "link_parameters + pack + CasADi linearization": cpu_us(
                lambda k: plants._sym.linearization(
                    plants._x0, plants._u0,
                    plants._sym.layout.pack([link_parameters(
                        flexctrl.robustness.with_joint_stiffness(arm, {0: sig[k % 997]}).links[0], tip, N_TRUTH)[2],
                        plants._values[1]], global_parameters(arm))), n=50),
            "control.c2d": cpu_us(lambda k: control.c2d(control.ss(A, B, C, 0), DT, method="zoh"), n=50),
            "closed_loop_matrix + numpy eigvals": cpu_us(
                lambda k: np.linalg.eigvals(closed_loop_matrix(ctrl, Ad, Bd, C[rows]))),
        }
        # accuracy of the fast path on this benchmark's plant
        d = control.c2d(control.ss(A, B, C, 0), DT, method="zoh")
        err_zoh = max(np.max(np.abs(Ad - d.A)) / np.max(np.abs(d.A)), np.max(np.abs(Bd - d.B)) / np.max(np.abs(d.B)))
        lin = coupled_model(flexctrl.robustness.with_joint_stiffness(arm, st), [0, 0], n_modes=N_TRUTH)
        err_lin = max(np.max(np.abs(X - np.asarray(Y))) / np.max(np.abs(np.asarray(Y)))
                      for X, Y in ((A, lin.ss.A), (B, lin.ss.B), (C, lin.ss.C)))

        # ---- with gravity: the sag is re-solved per sample; reference: the full rebuild
        g_arm = dataclasses.replace(arm, gravity=9.81)
        g_cfg = [-1.2, 0.5]
        g_ctrl = make_lqg(g_arm, g_cfg)
        g_plants = TruthPlants(g_arm, g_cfg, n_modes=N_TRUTH)
        t_grav = cpu_us(lambda k: evaluate_sample(g_ctrl, g_plants, {0: sig[k % 997]}, margins=False))

        def rebuild(k):
            m = coupled_model(flexctrl.robustness.with_joint_stiffness(g_arm, {0: sig[k % 997]}), g_cfg,
                              n_modes=N_TRUTH)
            d = control.c2d(m.ss, DT, method="zoh")
            return float(np.max(np.abs(np.linalg.eigvals(
                closed_loop_matrix(g_ctrl, np.asarray(d.A), np.asarray(d.B), np.asarray(m.ss.C)[rows])))))

        t_grav_ref = cpu_us(rebuild, n=10, reps=3)
        grav_err = max(abs(evaluate_sample(g_ctrl, g_plants, {0: sig[k]}, margins=False)["spectral_radius"]
                           - rebuild(k)) for k in range(0, 997, 97))

    # ---- serial sweep (one core) ----------------------------------------------------------------
    kw = dict(joint=0, stiffness_range=(20.0, 2000.0), n_modes_truth=N_TRUTH, margins=False, interval=False,
              quiet=True)
    sweep_1d(ctrl, arm, n_points=50, **kw)  # warm-up (truth plants cached in this process)
    t0, c0 = time.perf_counter(), time.process_time()
    serial = sweep_1d(ctrl, arm, n_points=N_SERIAL, **kw)
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    rate_serial_wall, rate_serial_cpu = N_SERIAL / wall_s, N_SERIAL / cpu_s

    # ---- 2 worker processes (interleaved with serial runs of the same size, best of 3 each: other
    # jobs on the machine come and go) ------------------------------------------------------------
    rate_par = rate_serial_same = 0.0
    cpu_p = float("nan")
    with process_pool(2) as ex:
        sweep_1d(ctrl, arm, n_points=256, executor=ex, chunk_size=8, **kw)  # warm up both workers
        workers = _worker_processes(ex)
        for _ in range(3):
            cpu0 = _cpu(workers)
            t0 = time.perf_counter()
            par = sweep_1d(ctrl, arm, n_points=N_PARALLEL, executor=ex, chunk_size=64, **kw)
            wall_p = time.perf_counter() - t0
            if N_PARALLEL / wall_p > rate_par:
                rate_par, cpu_p, wall_best = N_PARALLEL / wall_p, _cpu(workers) - cpu0, wall_p
            t0 = time.perf_counter()
            sweep_1d(ctrl, arm, n_points=N_PARALLEL, **kw)
            rate_serial_same = max(rate_serial_same, N_PARALLEL / (time.perf_counter() - t0))
    speedup = rate_par / rate_serial_same
    # CPU the OS gave the workers (other jobs share the cores) and their cost per sample
    cpu_share = cpu_p / (2 * wall_best)
    rate_par_per_worker_cpu = N_PARALLEL / cpu_p if cpu_p > 0 else float("nan")
    efficiency = rate_par_per_worker_cpu / rate_serial_cpu
    assert par.n_samples == N_PARALLEL and serial.n_samples == N_SERIAL
    load = os.getloadavg()

    # ---- before/after (issue 14), same run, interleaved best-of-3 ------------------------------------
    s_ab = np.geomspace(20.0, 2000.0, N_SERIAL)
    with blas_threads(1):
        old_rows = [baseline_eigen_row(ctrl, plants, {0: v}) for v in s_ab[:200]]
        new_rows = [evaluate_sample(ctrl, plants, {0: v}, margins=False) for v in s_ab[:200]]
        sweep_rows = sweep_1d(ctrl, arm, n_points=N_SERIAL, **kw).rows[:200]
        diff_sample = _max_rel_diff(old_rows, new_rows)
        diff_sweep = _max_rel_diff(old_rows, [r for r in sweep_rows][:200])
        rate_old = rate_new_sample = rate_new_sweep = 0.0
        for _ in range(3):
            c0 = time.process_time()
            for v in s_ab:
                baseline_eigen_row(ctrl, plants, {0: v})
            rate_old = max(rate_old, N_SERIAL / (time.process_time() - c0))
            c0 = time.process_time()
            for v in s_ab:
                evaluate_sample(ctrl, plants, {0: v}, margins=False)
            rate_new_sample = max(rate_new_sample, N_SERIAL / (time.process_time() - c0))
            c0 = time.process_time()
            sweep_1d(ctrl, arm, n_points=N_SERIAL, **kw)
            rate_new_sweep = max(rate_new_sweep, N_SERIAL / (time.process_time() - c0))
        # the manoeuvre path of one sample: the truth plant handed to simulate, then the run itself
        man = Maneuver(start=(0.0, 0.0), goal=(0.2, -0.1), duration=0.3)
        t_plant_old = cpu_us(lambda k: plants.plant({0: sig[k % 997]}), n=10, reps=3)
        t_plant_new = cpu_us(lambda k: plants.linear_plant({0: sig[k % 997]}), n=10, reps=3)

        def run_metrics(P):
            r = simulate(ctrl, P, t_final=1.3, reference=man)
            return metrics(r, man)

        t_man_old = cpu_us(lambda k: run_metrics(plants.plant({0: sig[k % 997]})), n=5, reps=3)
        t_man_new = cpu_us(lambda k: run_metrics(plants.linear_plant({0: sig[k % 997]})), n=5, reps=3)
        m_old, m_new = run_metrics(plants.plant({0: 150.0})), run_metrics(plants.linear_plant({0: 150.0}))
        man_diff = max(abs(a - b) / max(abs(a), 1e-300) for a, b in
                       zip(list(m_old.peak_torque) + list(m_old.residual_vibration_peak) + [m_old.ee_error],
                           list(m_new.peak_torque) + list(m_new.residual_vibration_peak) + [m_new.ee_error]))
        man_settling_equal = bool(np.array_equal(m_old.settling_time, m_new.settling_time, equal_nan=True))

    print(f"eigen-analysis sample: two-link arm, truth {N_TRUTH}+{N_TRUTH} modes ({2 * plants.n_q} states), "
          f"LQG on 2+2 modes ({ctrl.Ac.shape[0]} states), closed loop {Acl.shape[0]} states")
    print(f"{'stage (one core, CPU time)':48s} {'us':>9s}")
    for k, v in stages.items():
        print(f"  {k:46s} {v:9.1f}")
    print(f"{'reference path it replaces':48s}")
    for k, v in ref.items():
        print(f"  {k:46s} {v:9.1f}")
    print(f"fast path vs control.c2d: max rel. error {err_zoh:.2e}; vs CasADi linearisation {err_lin:.2e}")
    print(f"{'sweep_1d':28s} {'samples':>8s} {'samples/s':>10s}")
    print(f"  {'serial, wall clock':26s} {N_SERIAL:8d} {rate_serial_wall:10.1f}")
    print(f"  {'serial, CPU time':26s} {N_SERIAL:8d} {rate_serial_cpu:10.1f}")
    print(f"  {'serial (same size as pool)':26s} {N_PARALLEL:8d} {rate_serial_same:10.1f}")
    print(f"  {'process_pool(2), wall':26s} {N_PARALLEL:8d} {rate_par:10.1f}   speed-up {speedup:.2f}x")
    print(f"  {'per worker CPU second':26s} {N_PARALLEL:8d} {rate_par_per_worker_cpu:10.1f}   (workers got "
          f"{100 * cpu_share:.0f} % of 2 cores; per-CPU efficiency vs serial {efficiency:.2f})")
    print(f"with gravity, one core: evaluate_sample {t_grav:.0f} us ({1e6 / t_grav:.0f} samples/s); full rebuild it "
          f"replaces {t_grav_ref:.0f} us ({t_grav_ref / t_grav:.0f}x); max |spectral radius difference| {grav_err:.1e}")
    print("before/after issue 14 (one core, CPU time, best of 3, same samples):")
    print(f"  {'old per-sample path (baseline)':36s} {rate_old:10.1f} samples/s")
    print(f"  {'evaluate_sample (per sample)':36s} {rate_new_sample:10.1f} samples/s  "
          f"({rate_new_sample / rate_old:.2f}x)")
    print(f"  {'sweep_1d serial (chunks as stacks)':36s} {rate_new_sweep:10.1f} samples/s  "
          f"({rate_new_sweep / rate_old:.2f}x)   target 2000")
    print(f"  max rel. difference to the baseline: per sample {diff_sample}, sweep {diff_sweep}")
    print(f"  manoeuvre sample: truth plant {t_plant_old / 1e3:.1f} ms (CasADi rebuild) -> {t_plant_new / 1e3:.2f} ms "
          f"(linear_plant); with the {1.3:.1f} s run and metrics {t_man_old / 1e3:.1f} -> {t_man_new / 1e3:.1f} ms; "
          f"metrics max rel. diff {man_diff:.1e}, settling times equal: {man_settling_equal}")
    print(f"load average (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(json.dumps({
        "benchmark": "robustness_eigen_sweep",
        "truth_modes_per_link": N_TRUTH, "design_modes_per_link": 2, "closed_loop_states": int(Acl.shape[0]),
        "samples_per_s_one_core_wall": round(rate_serial_wall, 1),
        "samples_per_s_one_core_cpu": round(rate_serial_cpu, 1),
        "samples_per_s_2_workers_wall": round(rate_par, 1),
        "speedup_2_workers": round(speedup, 3),
        "samples_per_worker_cpu_s": round(rate_par_per_worker_cpu, 1),
        "workers_cpu_share_of_2_cores": round(cpu_share, 3),
        "parallel_efficiency_per_cpu_second": round(efficiency, 3),
        "target_samples_per_s_per_core": 2000,
        "before_after": {
            "baseline_old_path_samples_per_s_cpu": round(rate_old, 1),
            "evaluate_sample_samples_per_s_cpu": round(rate_new_sample, 1),
            "sweep_serial_samples_per_s_cpu": round(rate_new_sweep, 1),
            "speedup_sweep_vs_baseline": round(rate_new_sweep / rate_old, 3),
            "max_rel_diff_per_sample": diff_sample, "max_rel_diff_sweep": diff_sweep,
            "maneuver_plant_ms_old": round(t_plant_old / 1e3, 3), "maneuver_plant_ms_new": round(t_plant_new / 1e3, 3),
            "maneuver_sample_ms_old": round(t_man_old / 1e3, 2), "maneuver_sample_ms_new": round(t_man_new / 1e3, 2),
            "maneuver_metrics_max_rel_diff": float(man_diff), "maneuver_settling_times_equal": bool(man_settling_equal),
        },
        "stage_us": {k: round(v, 1) for k, v in stages.items()},
        "reference_stage_us": {k: round(v, 1) for k, v in ref.items()},
        "gravity_sample_us": round(t_grav, 1), "gravity_full_rebuild_us": round(t_grav_ref, 1),
        "gravity_speedup_vs_rebuild": round(t_grav_ref / t_grav, 1),
        "gravity_max_spectral_radius_diff": float(grav_err),
        "zoh_max_rel_error_vs_c2d": float(err_zoh), "linearisation_max_rel_error": float(err_lin),
        "load_average": [round(v, 2) for v in load], "cpu_count": os.cpu_count(),
    }))


if __name__ == "__main__":
    main()
