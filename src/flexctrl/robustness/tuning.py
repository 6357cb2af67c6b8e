"""Robust tuning: the free parameters of a controller structure for the best worst case over a stiffness range.

:func:`robust_tune` maximises the worst case, over truth plants spanning each tuned joint's
stiffness range, of a sample-time-independent figure of the sampled closed loop (DESIGN 4.1):

- ``objective="damping"``: the least damping ratio zeta = -Re s / |s| of the closed-loop poles
  mapped to s = ln z / dt (every pole; a real pole counts +1 stable, -1 unstable), so a worst case
  > 0 means stable over the range;
- ``objective="decay"``: the least decay rate -max Re s [1/s] (minus the spectral abscissa).

Each joint's range is swept with the other joints at their nominal stiffness (the one-joint-at-a-time
convention of :func:`~flexctrl.robustness.interval.stability_interval`; joint combinations are the
:class:`~flexctrl.robustness.uncertainty.Uncertainty` analyses' job). The worst case of a candidate
is found on a log-spaced grid (plants discretised once and reused by every candidate), then refined
by bounded Brent minimisation (``scipy.optimize.minimize_scalar``) in log(sigma) between the grid
neighbours of the grid minimum, so it is not limited to the grid's resolution.

Constraints (:class:`TuningConstraints`) hold at the nominal truth plant: a minimum disk margin
(each actuator loop broken in turn, :func:`~flexctrl.robustness.evaluate.loop_margins`) and a
maximum settling time of a manoeuvre simulated on the linear nominal truth plant
(:func:`flexctrl.simulation.simulate`). A candidate violating them scores 1 + its relative violation,
above every feasible score (which lies in (-1, 1)), so the search is drawn back to the feasible set.

Search: Nelder-Mead with bounds in log10 of the parameters, from the nominal design and from
``n_starts - 1`` further starts drawn by a seeded Latin hypercube; each start is one task (run on
``executor`` if given), with single-threaded BLAS, so the result does not depend on the executor.
The best start wins (ties: the lowest index). The result is then verified on a grid four times
finer, and certified by :func:`~flexctrl.robustness.interval.stability_interval` on every tuned joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from scipy.stats import qmc

from ..controllers.base import LinearController
from ..errors import ParameterError, SolverError
from ..params import Arm
from ..simulation import metrics as run_metrics
from ..simulation import simulate
from .closed_loop import closed_loop_poles
from .evaluate import loop_at_input, loop_margins
from .interval import spectral_radius, stability_interval
from .sweeps.parallel import blas_threads
from .sweeps.worker import PlantsKey, plants_for
from .tuning_types import DesignFigures, JointCertificate, RobustTuning, TuningConstraints, TuningIteration

__all__ = ["TuningConstraints", "TuningIteration", "DesignFigures", "JointCertificate", "RobustTuning",
           "robust_tune"]

_OBJECTIVES = ("damping", "decay")
_FAILED = 1e6  # score of a candidate whose design itself failed (no controller)


# --------------------------------------------------------------------------------------------
# The evaluation of one candidate (runs in workers: everything here is rebuilt from picklables)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Problem:
    structure: object
    arm: Arm
    configuration: tuple
    n_modes_truth: object
    lumping: object
    joints: tuple
    ranges: tuple
    n_grid: int
    objective: str
    constraints: TuningConstraints
    max_evaluations: int
    xatol: float


def _figure(z: np.ndarray, dt: float, objective: str) -> float:
    """Least damping ratio (every pole; z = 0 is infinitely damped) or least decay rate of poles z."""
    with np.errstate(divide="ignore"):
        s = np.log(z.astype(complex)) / dt
    if objective == "decay":
        return float(-np.max(s.real))
    finite = np.isfinite(s)
    if not finite.any():
        return 1.0
    s = s[finite]
    return float(np.min(-s.real / np.abs(s)))


class _Evaluator:
    """Scores candidates of one problem; the grid plants are discretised once."""

    def __init__(self, problem: _Problem, *, grid_factor: int = 1):
        self.p = problem
        self.plants = plants_for(PlantsKey.of(problem.arm, problem.n_modes_truth, problem.configuration,
                                              problem.lumping))
        st = problem.structure
        self.dt = float(st.dt)
        self.rows = [self.plants.output_names.index(s) for s in st.sensors]
        self.nominal = {j: self.plants.arm.links[j].joint_stiffness for j in problem.joints}
        n = problem.n_grid * grid_factor
        self.grids = [np.unique(np.concatenate([np.geomspace(lo, hi, n), [self.nominal[j]]]))
                      for j, (lo, hi) in zip(problem.joints, problem.ranges)]
        self._cache = {}

    def _plant(self, joint, sigma, cache=True):
        key = (joint, float(sigma))
        out = self._cache.get(key)
        if out is None:
            Ad, Bd, C = self.plants.discrete_similar({joint: float(sigma)}, self.dt)
            out = (Ad, Bd, C[self.rows])
            if cache:
                self._cache[key] = out
        return out

    def value(self, c: LinearController, joint: int, sigma: float, cache=False) -> float:
        Ad, Bd, Cs = self._plant(joint, sigma, cache)
        return _figure(closed_loop_poles(c, Ad, Bd, Cs), self.dt, self.p.objective)

    def worst(self, c: LinearController):
        """(worst figure, {joint: sigma} where) over all tuned joints' ranges."""
        best_v, best_at = math.inf, {}
        for j, grid in zip(self.p.joints, self.grids):
            vals = np.array([self.value(c, j, s, cache=True) for s in grid])
            k = int(np.argmin(vals))
            v, at = float(vals[k]), float(grid[k])
            a, b = math.log(grid[max(k - 1, 0)]), math.log(grid[min(k + 1, grid.size - 1)])
            if b > a:  # refine between the grid neighbours (the minimum may sit between grid points)
                r = scipy.optimize.minimize_scalar(lambda u: self.value(c, j, math.exp(u)), bounds=(a, b),
                                                   method="bounded", options={"xatol": self.p.xatol})
                if r.fun < v:
                    v, at = float(r.fun), float(math.exp(r.x))
            if v < best_v:
                best_v, best_at = v, {j: at}
        return best_v, best_at

    def constraints(self, c: LinearController):
        """(least disk margin, largest settling time, relative violation) at the nominal truth plant."""
        cons = self.p.constraints
        Ad, Bd, C = self.plants.discrete_similar(dict(self.nominal), self.dt)
        Cs = C[self.rows]
        stable = np.max(np.abs(closed_loop_poles(c, Ad, Bd, Cs))) < 1.0
        dm = ts = math.nan
        if stable and cons.min_disk_margin is not None:
            try:
                dm = min(loop_margins(loop_at_input(c, Ad, Bd, Cs, i))["disk_margin"] for i in range(c.n_joints))
            except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
                dm = math.nan
        if stable and cons.maneuver is not None:
            m = cons.maneuver
            res = simulate(c, self.plants.nominal, t_final=cons.t_final or 3 * m.duration + 1.0, reference=m,
                           torque_limit=cons.torque_limit)
            st = run_metrics(res, m, settling_band=cons.band).settling_time  # NaN where not settled
            ts = math.nan if any(math.isnan(v) for v in st) else float(max(st))
        viol = 0.0
        if cons.min_disk_margin is not None:
            viol += 1.0 if math.isnan(dm) else max(0.0, (cons.min_disk_margin - dm) / cons.min_disk_margin)
        if cons.max_settling_time is not None:
            viol += 1.0 if math.isnan(ts) else max(0.0, (ts - cons.max_settling_time) / cons.max_settling_time)
        if not stable:
            viol += 1.0
        return dm, ts, viol

    def score(self, params):
        """(score to minimise, worst figure, feasible) of parameters ``params``."""
        try:
            c = self.p.structure.build(params)
        except (ParameterError, SolverError, np.linalg.LinAlgError, ValueError, ArithmeticError):
            return _FAILED, math.nan, False  # no controller for these parameters
        w, _ = self.worst(c)
        _, _, viol = self.constraints(c)
        if viol > 0:
            return 1.0 + viol, w, False
        return -w / (1.0 + abs(w)), w, True  # monotone in w, inside (-1, 1): below every infeasible score

    def figures(self, params) -> DesignFigures:
        names = self.p.structure.names
        c = self.p.structure.build(params)
        w, at = self.worst(c)
        Ad, Bd, C = self.plants.discrete_similar(dict(self.nominal), self.dt)
        v0 = _figure(closed_loop_poles(c, Ad, Bd, C[self.rows]), self.dt, self.p.objective)
        dm, ts, viol = self.constraints(c)
        return DesignFigures(parameters=dict(zip(names, (float(v) for v in params))), worst_case=w,
                             worst_stiffness=at, nominal_value=v0, min_disk_margin=dm, settling_time=ts,
                             feasible=viol == 0)


def _local_search(problem: _Problem, start: int, u0) -> dict:
    """Nelder-Mead in u = log10(params) from u0: best point, score, iterations (a task, picklable in and out)."""
    with blas_threads(1):  # the same arithmetic in every process and thread: results equal to serial
        ev = _Evaluator(problem)
        st = problem.structure
        lo, hi = np.log10(st.lower), np.log10(st.upper)
        memo = {}

        def f(u):
            u = np.clip(u, lo, hi)
            key = u.tobytes()
            if key not in memo:
                memo[key] = ev.score(10.0 ** u)
            return memo[key][0]

        hist = []

        def record(intermediate_result):
            u = np.clip(intermediate_result.x, lo, hi)
            sc, w, ok = memo.get(u.tobytes(), (intermediate_result.fun, math.nan, False))
            hist.append(dict(start=start, iteration=len(hist) + 1, u=u.tolist(), objective=float(sc),
                             worst_case=float(w), feasible=bool(ok)))

        u0 = np.clip(np.asarray(u0, float), lo, hi)
        step = np.minimum(0.3, 0.5 * (hi - lo))  # a factor of 2 per parameter, inside the bounds
        simplex = [u0]
        for i in range(u0.size):
            v = u0.copy()
            v[i] = v[i] + step[i] if v[i] + step[i] <= hi[i] else v[i] - step[i]
            simplex.append(v)
        f(u0)
        r = scipy.optimize.minimize(f, u0, method="Nelder-Mead", bounds=list(zip(lo, hi)), callback=record,
                                    options={"initial_simplex": np.array(simplex), "maxfev": problem.max_evaluations,
                                             "xatol": 1e-3, "fatol": 1e-6})
        u = np.clip(r.x, lo, hi)
        return dict(start=start, u=u.tolist(), score=float(f(u)), history=hist, n_evaluations=len(memo))


# --------------------------------------------------------------------------------------------
# The public function
# --------------------------------------------------------------------------------------------


def _check_inputs(structure, arm, joints, stiffness_range, objective, constraints, executor, n_grid, n_starts,
                  max_evaluations):
    for attr in ("names", "initial", "lower", "upper", "build", "dt", "sensors"):
        if not hasattr(structure, attr):
            raise ParameterError(f"structure must be a tuning structure (PDStructure, LQRStructure, LQGStructure), "
                                 f"got {type(structure).__name__} without {attr!r}")
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(arm).__name__}")
    joints = (joints,) if isinstance(joints, (int, np.integer)) and not isinstance(joints, bool) else tuple(joints)
    if not joints or any(isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < arm.n_links
                         for j in joints) or len(set(joints)) != len(joints):
        raise ParameterError(f"joints must be distinct 0-based joint indices in [0, {arm.n_links - 1}], got {joints!r}")
    if isinstance(stiffness_range, dict):
        if set(stiffness_range) != set(joints):
            raise ParameterError(f"stiffness_range as a dict must have one (lo, hi) per tuned joint {list(joints)}, "
                                 f"got keys {sorted(stiffness_range)}")
        raw = [stiffness_range[j] for j in joints]
    else:
        raw = [stiffness_range] * len(joints)
    ranges = []
    for j, r in zip(joints, raw):
        try:
            lo, hi = (float(v) for v in r)
        except (TypeError, ValueError):
            raise ParameterError(f"stiffness_range of joint {j + 1} must be (lo, hi) in N m/rad, got {r!r}") from None
        s0 = arm.links[j].joint_stiffness
        if not (0 < lo <= s0 <= hi < math.inf) or lo == hi:
            raise ParameterError(f"stiffness_range of joint {j + 1} must be (lo, hi) N m/rad with 0 < lo <= nominal "
                                 f"({s0:g}) <= hi and lo < hi (the constraints and the certificate are about the "
                                 f"nominal's interval), got {r!r}")
        ranges.append((lo, hi))
    if objective not in _OBJECTIVES:
        raise ParameterError(f"objective must be one of {_OBJECTIVES}, got {objective!r}")
    if constraints is not None and not isinstance(constraints, TuningConstraints):
        raise ParameterError(f"constraints must be a TuningConstraints or None, got {type(constraints).__name__}")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ParameterError(f"executor must have the concurrent.futures submit() interface (a ThreadPoolExecutor, a "
                             f"ProcessPoolExecutor, a Dask client.get_executor()), or be None, got "
                             f"{type(executor).__name__}")
    for name, v, m in (("n_grid", n_grid, 3), ("n_starts", n_starts, 1), ("max_evaluations", max_evaluations, 10)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < m:
            raise ParameterError(f"{name} must be an integer >= {m}, got {v!r}")
    return joints, tuple(ranges)


def _starts(structure, n_starts: int, seed: int) -> list:
    lo, hi = np.log10(structure.lower), np.log10(structure.upper)
    starts = [np.log10(structure.initial)]
    if n_starts > 1:
        pts = qmc.LatinHypercube(d=lo.size, seed=np.random.default_rng(seed)).random(n_starts - 1)
        starts += list(lo + pts * (hi - lo))
    return starts


def robust_tune(structure, arm: Arm, *, joints, stiffness_range, n_modes_truth, objective: str = "damping",
                constraints: TuningConstraints | None = None, seed: int = 0, executor=None, n_starts: int = 4,
                n_grid: int = 17, max_evaluations: int = 300, xatol: float = 1e-4, configuration=None,
                lumping=None) -> RobustTuning:
    """Tune ``structure`` for the best worst case over a stiffness range (module docstring).

    Parameters
    ----------
    structure : PDStructure, LQRStructure or LQGStructure
        The controller family and its free parameters (:mod:`flexctrl.robustness.structures`).
    arm : Arm
        Nominal arm (the nominal stiffnesses are its joints').
    joints : int or sequence of int
        0-based joints whose stiffness is uncertain.
    stiffness_range : (float, float) or dict
        ``(lo, hi)`` [N m/rad] for every tuned joint, or ``{joint: (lo, hi)}``; must contain the nominal.
    n_modes_truth : int or sequence of int
        Modes per link of the truth plants.
    objective : {"damping", "decay"}
        Least damping ratio or least decay rate [1/s], continuous equivalent (s = ln z / dt).
    constraints : TuningConstraints, optional
        At the nominal truth plant.
    seed : int
        Seed of the Latin-hypercube starts.
    executor : concurrent.futures.Executor, optional
        Runs the starts as tasks (threads, processes, Dask ``client.get_executor()``); same result as serial.
    n_starts : int
        Local searches: the nominal design plus ``n_starts - 1`` seeded starts.
    n_grid : int
        Grid points per joint range (log-spaced, plus the nominal) before refinement.
    max_evaluations : int
        Candidate evaluations per start.
    xatol : float
        Tolerance in ln(sigma) of the worst-stiffness refinement.
    configuration : sequence of float, optional
        Joint angles [rad] of the truth plants (default: the structure's design configuration, else zeros).
    lumping : LumpingPolicy, optional
        As in :func:`flexctrl.coupled_model`.

    Returns
    -------
    RobustTuning

    Raises
    ------
    ParameterError
        Bad arguments, or a nominal design that cannot be built.
    """
    joints, ranges = _check_inputs(structure, arm, joints, stiffness_range, objective, constraints, executor, n_grid,
                                   n_starts, max_evaluations)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ParameterError(f"seed must be an integer, got {seed!r}")
    if not (math.isfinite(xatol) and xatol > 0):
        raise ParameterError(f"xatol must be > 0, got {xatol!r}")
    cfg = configuration if configuration is not None else (getattr(structure, "configuration", None) or
                                                          [0.0] * arm.n_links)
    cfg = tuple(float(v) for v in np.ravel(cfg))
    problem = _Problem(structure=structure, arm=arm, configuration=cfg, n_modes_truth=n_modes_truth, lumping=lumping,
                       joints=joints, ranges=ranges, n_grid=int(n_grid), objective=objective,
                       constraints=constraints or TuningConstraints(), max_evaluations=int(max_evaluations),
                       xatol=float(xatol))
    nominal_controller = structure.build(structure.initial)  # fail early (ParameterError) on a bad nominal
    starts = _starts(structure, int(n_starts), int(seed))
    if executor is None:
        runs = [_local_search(problem, k, u) for k, u in enumerate(starts)]
    else:
        futures = [executor.submit(_local_search, problem, k, u) for k, u in enumerate(starts)]
        runs = [f.result() for f in futures]
    best = min(runs, key=lambda r: (r["score"], r["start"]))
    params = 10.0 ** np.asarray(best["u"])
    names = structure.names
    history = tuple(TuningIteration(start=h["start"], iteration=h["iteration"],
                                    parameters=dict(zip(names, (float(v) for v in 10.0 ** np.asarray(h["u"])))),
                                    objective=h["objective"], worst_case=h["worst_case"], feasible=h["feasible"])
                    for r in runs for h in r["history"])
    with blas_threads(1):
        fine = _Evaluator(problem, grid_factor=4)  # verification on a grid four times finer
        tuned_fig, nominal_fig = fine.figures(params), fine.figures(structure.initial)
        controller = structure.build(params)
        certs, before = _certify(controller, nominal_controller, problem, fine.plants)
    return RobustTuning(controller=controller, parameters=tuned_fig.parameters, objective=objective, tuned=tuned_fig,
                        nominal=nominal_fig, certificate=certs, nominal_intervals=before,
                        history=history, n_evaluations=sum(r["n_evaluations"] for r in runs),
                        ranges=dict(zip(joints, ranges)))


def _certify(controller, nominal_controller, problem: _Problem, plants) -> tuple[tuple, tuple]:
    """Per tuned joint: the certificate of the tuned controller, and the nominal design's interval."""
    arm, certs, before = problem.arm, [], []
    for j, (lo, hi) in zip(problem.joints, problem.ranges):
        s0 = arm.links[j].joint_stiffness
        search = (min(1e-3, 0.5 * lo / s0), max(1e3, 2.0 * hi / s0))
        iv = _interval(controller, arm, j, problem.n_modes_truth, problem.configuration, search, plants)
        before.append(_interval(nominal_controller, arm, j, problem.n_modes_truth, problem.configuration, search,
                                plants))
        ok = iv is not None and (iv.lower is None or iv.lower < lo) and (iv.upper is None or iv.upper > hi)
        certs.append(JointCertificate(joint=j, requested=(lo, hi), interval=iv, contains=bool(ok)))
    return tuple(certs), tuple(before)


def _interval(controller, arm, joint, n_modes_truth, cfg, search, plants):
    """stability_interval, or None when the loop is unstable at the nominal (nothing to certify)."""
    s0 = {joint: arm.links[joint].joint_stiffness}
    if not spectral_radius(controller, plants, s0) < 1.0:
        return None
    return stability_interval(controller, arm, joint=joint, n_modes_truth=n_modes_truth, configuration=cfg,
                              search_range=search, plants=plants)
