"""Uncertainty in several arm parameters: Monte Carlo, worst case, robust stability margin.

The parameters and their box are an :class:`~flexctrl.robustness.uncertainty.Uncertainty` (joint
stiffnesses, flexural rigidities, linear densities, hub inertias, modal damping ratios, payload).
Every evaluation is a truth plant built for the sampled arm (:class:`~flexctrl.robustness.TruthPlants`
with named parameters: new tip bodies, new roots and modes; with gravity the static equilibrium
is re-solved) closed with the controller at its period.

Definitions (s = ln z / dt, the continuous equivalents of the sampled loop's poles z)
    least damping zeta_min(p) = min over *all* poles of -Re s / |s|: an oscillatory pair gives its
    damping ratio, a real pole +1 (stable) or -1 (unstable), a pole at z = 0 gives +1. So
    zeta_min(p) > 0 exactly when the loop is stable, and it falls through 0 at the first loss of
    stability. (The sweeps' ``least_damping`` column is over oscillatory poles only; for a stable
    loop the two agree up to the cap at 1.)

    worst case in the box B(k) = ``uncertainty.box(arm, k)``: the parameter set minimising
    zeta_min over B(k), found by local optimisation (bounded Powell, in coordinates scaled to the
    box) started from the worst Monte Carlo samples of B(k) (uniform draws plus the box's vertices
    and the nominal); the result is the least value ever evaluated, so it is never better than
    the Monte Carlo worst.

    robust stability margin k* = sup {k >= 0 : the loop is stable on all of B(k)} (k = 1 is the
    stated ranges; what MATLAB's ``robstab`` reports as the stability margin of a real parametric
    uncertainty): bisection on k with the worst case inside each box. A destabilising set found
    at scale k bounds k* from above by the scale of the first loss of stability on the segment
    from the nominal to it (located by Brent's method on the spectral radius), so the bracket
    closes on the boundary itself; the margin's parameter set lies on the boundary of B(k*).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..controllers.base import LinearController
from ..errors import ParameterError, SolverError
from ..params import Arm
from .closed_loop import check_delay, closed_loop_poles
from .results import SweepResult
from .sweeps.checks import check_arm, check_controller, check_count, check_seed
from .sweeps.engine import RunOptions, SweepRequest, run
from .sweeps.parallel import blas_threads, limit_worker_threads
from .sweeps.spec import describe
from .sweeps.worker import PlantsKey, plants_for
from .truth import TruthPlants
from .uncertain_results import RobustMargin, WorstCase
from .uncertainty import Uncertainty

__all__ = ["WorstCase", "RobustMargin", "uncertainty_monte_carlo", "worst_case", "robust_stability_margin",
           "least_damping_all_poles"]


# --------------------------------------------------------------------------------------------
# One evaluation: zeta_min and the spectral radius of the sampled loop on the sampled arm
# --------------------------------------------------------------------------------------------


def least_damping_all_poles(z: np.ndarray, dt: float) -> float:
    """zeta_min = min over all poles of -Re s / |s|, s = ln z / dt (module docstring); > 0 iff stable."""
    z = np.asarray(z, complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / dt
        zeta = np.where(np.abs(z) == 0.0, 1.0, -s.real / np.abs(s))
    return float(np.min(np.where(np.isnan(zeta), 0.0, zeta)))  # s = 0 exactly (z = 1): marginal, 0


def _evaluate(controller: LinearController, plants: TruthPlants, names, values, delay: int = 0) -> tuple[float, float]:
    """(zeta_min, spectral radius) at the parameter values with ``delay`` samples of computation delay;
    (nan, nan) if the plant or the loop's poles cannot be computed there (counted as failed)."""
    sample = dict(zip(names, (float(v) for v in values)))
    rows = [plants.output_names.index(s) for s in controller.sensors]
    try:
        Ad, Bd, C = plants.discrete_similar(sample, controller.dt)
        z = closed_loop_poles(controller, Ad, Bd, C[rows], delay=delay)
    except (SolverError, np.linalg.LinAlgError):  # e.g. the links buckle under gravity at this sample
        return math.nan, math.nan
    return least_damping_all_poles(z, controller.dt), float(np.max(np.abs(z)))


@dataclass(frozen=True)
class _Task:
    plants: PlantsKey
    controller: LinearController
    names: tuple
    parent_pid: int
    delay: int = 0


def _evaluate_chunk(task: _Task, values) -> list:
    """Worker side: (zeta_min, rho) of each parameter vector in ``values``."""
    if os.getpid() != task.parent_pid:
        limit_worker_threads()
    plants = plants_for(task.plants)
    with blas_threads(1):
        return [_evaluate(task.controller, plants, task.names, v, task.delay) for v in values]


class _Problem:
    """The controller, the truth plants and the uncertainty of one analysis (validated once)."""

    def __init__(self, controller, arm, uncertainty, *, n_modes_truth, configuration, lumping, executor, delay=0):
        self.delay = check_delay(delay)
        self.controller = check_controller(controller)
        check_arm(arm)
        if not isinstance(uncertainty, Uncertainty):
            raise ParameterError(f"uncertainty must be a flexctrl Uncertainty, got {type(uncertainty).__name__}")
        uncertainty.check(arm)
        if executor is not None and not callable(getattr(executor, "submit", None)):
            raise ParameterError(f"executor must have the concurrent.futures submit() interface, or be None, got "
                                 f"{type(executor).__name__}")
        if self.controller.n_joints != arm.n_links:
            raise ParameterError(f"the controller drives {self.controller.n_joints} joints, the arm has {arm.n_links}")
        cfg = self.controller.r0 if configuration is None else configuration
        cfg = tuple(float(v) for v in np.ravel(np.asarray(cfg, float)))
        key = PlantsKey.of(arm, n_modes_truth, cfg, lumping)
        self.arm, self.uncertainty, self.executor = arm, uncertainty, executor
        self.names = uncertainty.names
        self.task = _Task(key, self.controller, self.names, os.getpid(), self.delay)
        with blas_threads(1):
            self.plants = plants_for(key)
        missing = [s for s in self.controller.sensors if s not in self.plants.output_names]
        if missing:
            raise ParameterError(f"the truth plant has no output(s) {missing} the controller reads")
        self.nominal = uncertainty.nominal(arm)
        self.n_evaluations = 0

    def evaluate(self, values) -> tuple[float, float]:
        self.n_evaluations += 1
        return _evaluate(self.controller, self.plants, self.names, values, self.delay)

    def evaluate_many(self, values: np.ndarray) -> np.ndarray:
        """(zeta_min, rho) rows for each row of ``values``, on the executor if there is one (same numbers)."""
        values = [tuple(float(x) for x in v) for v in values]
        self.n_evaluations += len(values)
        if self.executor is None:
            out = _evaluate_chunk(self.task, values)
        else:
            size = max(1, min(32, len(values) // 16))
            futs = [self.executor.submit(_evaluate_chunk, self.task, values[i:i + size])
                    for i in range(0, len(values), size)]
            out = [r for f in futs for r in f.result()]
        return np.array(out, float).reshape(len(values), 2)


# --------------------------------------------------------------------------------------------
# Monte Carlo over the uncertainty (the sweeps' engine: executors, resumable results)
# --------------------------------------------------------------------------------------------


def uncertainty_monte_carlo(controller: LinearController, arm: Arm, uncertainty: Uncertainty, *, n_samples: int,
                            seed: int, n_modes_truth, configuration=None, lumping=None, margins: bool = False,
                            maneuver=None, t_final=None, torque_limit=None, executor=None, results=None,
                            quiet: bool = False, chunk_size: int | None = None, delay: int = 0) -> SweepResult:
    """Monte Carlo of ``controller`` over the uncertain parameters, seeded, on any executor, resumable.

    Parameters
    ----------
    controller : LinearController
        Designed once on the nominal ``arm``.
    arm : Arm
        The nominal arm; every range of ``uncertainty`` must contain its value.
    uncertainty : Uncertainty
        Parameters, ranges and optional distributions. Draws: :meth:`Uncertainty.sample` with
        ``numpy.random.default_rng(seed)`` up front (parameters in ``uncertainty.names`` order,
        ``n_samples`` each), so they do not depend on the executor or on resuming.
    n_samples : int
        >= 1.
    seed : int
        >= 0; every row carries it.
    n_modes_truth, configuration, lumping, margins, maneuver, t_final, torque_limit, executor, results,
    quiet, chunk_size
        As in :func:`flexctrl.robustness.sweeps.monte_carlo`.
    delay : int
        Whole samples of computation delay between sampling y[k] and applying u[k] (>= 0; DESIGN
        4.1), in every row's eigenvalues, margins and simulation; part of the results file's identity.

    Returns
    -------
    SweepResult
        ``kind="uncertainty"``; ``joints`` holds the parameter names, ``nominal`` their nominal
        values, ``stiffness`` the draws (shape (n_samples, n_parameters), in the parameters' SI
        units); each row has one column per parameter (named as in ``uncertainty``) and the
        columns of :func:`~flexctrl.robustness.evaluate_sample`.
    """
    controller = check_controller(controller)
    check_arm(arm)
    if not isinstance(uncertainty, Uncertainty):
        raise ParameterError(f"uncertainty must be a flexctrl Uncertainty, got {type(uncertainty).__name__}")
    uncertainty.check(arm)
    n_samples = check_count("n_samples", n_samples, 1)
    seed = check_seed(seed)
    draws = uncertainty.sample(arm, n_samples, np.random.default_rng(seed))
    request = SweepRequest(kind="uncertainty", label="uncertainty_monte_carlo", controller=controller, arm=arm,
                           joints=uncertainty.names, stiffness=draws, n_modes_truth=n_modes_truth,
                           configuration=configuration, lumping=lumping, margins=margins, maneuver=maneuver,
                           t_final=t_final, torque_limit=torque_limit, seed=seed,
                           sample_desc={"uncertainty": describe(uncertainty), "n_samples": n_samples, "seed": seed},
                           delay=check_delay(delay))
    return run(request, RunOptions(executor=executor, results=results, quiet=quiet, chunk_size=chunk_size))


# --------------------------------------------------------------------------------------------
# Worst case in a box
# --------------------------------------------------------------------------------------------


def _box_candidates(lo, hi, p0, n_samples, rng, vertices):
    """Uniform draws in [lo, hi], the nominal, and (if asked and at most 64) the box's vertices."""
    n = lo.size
    pts = [np.clip(p0, lo, hi)[None, :], lo + (hi - lo) * rng.random((n_samples, n))]
    if vertices and n <= 6:
        corners = np.array(np.meshgrid(*[[0.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
        pts.append(lo + (hi - lo) * corners)
    return np.vstack(pts)


def _search(problem: _Problem, scale, *, n_samples, n_starts, seed, vertices, max_evaluations) -> WorstCase:
    lo, hi = problem.uncertainty.box(problem.arm, scale)
    width = hi - lo
    cand = _box_candidates(lo, hi, problem.nominal, n_samples, np.random.default_rng(seed), vertices)
    res = problem.evaluate_many(cand)
    failed = int(np.sum(~np.isfinite(res[:, 0])))
    ok = np.isfinite(res[:, 0])
    if not ok.any():
        raise SolverError(f"worst_case: no truth plant in the box of scale {scale:g} could be built "
                          f"({failed} failures); check the ranges (e.g. buckling under gravity)")
    best = {"zeta": math.inf, "rho": math.nan, "v": None}

    def consider(v, zeta, rho):
        if math.isfinite(zeta) and zeta < best["zeta"]:
            best.update(zeta=zeta, rho=rho, v=np.array(v, float))

    for v, (zeta, rho) in zip(cand, res):
        consider(v, zeta, rho)
    mc_worst = best["zeta"]
    order = [i for i in np.argsort(np.where(ok, res[:, 0], np.inf), kind="stable") if ok[i]]
    starts = order[:n_starts]
    scaled = width > 0

    def point(u):
        v = lo.copy()
        v[scaled] = lo[scaled] + width[scaled] * np.clip(u, 0.0, 1.0)
        return v

    def fun(u):
        nonlocal failed
        v = point(u)
        zeta, rho = problem.evaluate(v)
        if not math.isfinite(zeta):
            failed += 1
            return 2.0  # above any damping ratio: a failed plant is never the optimiser's choice
        consider(v, zeta, rho)
        return zeta

    if scaled.any():
        for i in starts:
            u0 = (cand[i][scaled] - lo[scaled]) / width[scaled]
            scipy.optimize.minimize(fun, u0, method="Powell", bounds=[(0.0, 1.0)] * int(scaled.sum()),
                                    options={"maxfev": int(max_evaluations), "xtol": 1e-6, "ftol": 1e-10})
        # Powell stops within its tolerance of a face the worst case presses against: try the faces
        u = (best["v"][scaled] - lo[scaled]) / width[scaled]
        near = np.flatnonzero((u < 1e-3) | (u > 1 - 1e-3))
        if near.size:
            fun(np.where(u < 0.5, np.where(np.isin(np.arange(u.size), near), 0.0, u),
                         np.where(np.isin(np.arange(u.size), near), 1.0, u)))
    v = best["v"]
    assert best["zeta"] <= mc_worst  # by construction: the least value ever evaluated
    tol = 1e-9 * np.where(width > 0, width, 1.0)
    return WorstCase(parameters=dict(zip(problem.names, (float(x) for x in v))), values=v,
                     least_damping=float(best["zeta"]), stable=bool(best["zeta"] > 0),
                     spectral_radius=float(best["rho"]), scale=float(scale), lower=lo, upper=hi,
                     on_boundary=tuple(bool(a) for a in (np.abs(v - lo) <= tol) | (np.abs(v - hi) <= tol)),
                     monte_carlo_least_damping=float(mc_worst), n_samples=int(cand.shape[0]),
                     n_starts=len(starts) if scaled.any() else 0, n_evaluations=problem.n_evaluations,
                     n_failed=failed)


def _check_search_options(n_samples, n_starts, seed, max_evaluations, vertices):
    check_count("n_samples", n_samples, 0)
    check_count("n_starts", n_starts, 0)
    check_count("max_evaluations", max_evaluations, 1)
    check_seed(seed, "the same seed gives the same result")
    if not isinstance(vertices, bool):
        raise ParameterError(f"vertices must be True or False, got {vertices!r}")


def worst_case(controller: LinearController, arm: Arm, uncertainty: Uncertainty, *, n_modes_truth,
               scale: float = 1.0, n_samples: int = 64, n_starts: int = 3, seed: int = 0, vertices: bool = True,
               max_evaluations: int = 200, configuration=None, lumping=None, executor=None,
               delay: int = 0) -> WorstCase:
    """The parameter set in the box with the least damping ratio (or the first loss of stability).

    Parameters
    ----------
    controller : LinearController
        Designed on the nominal ``arm``.
    arm : Arm
        The nominal arm (the box's centre p0).
    uncertainty : Uncertainty
        The parameters and their stated ranges.
    n_modes_truth : int or sequence of int
        Modes per link of the truth plants.
    scale : float
        k of the box B(k) = ``uncertainty.box(arm, k)`` (1: the stated ranges), >= 0.
    n_samples : int
        Uniform Monte Carlo draws in the box (``numpy.random.default_rng(seed)``); the nominal and,
        with ``vertices`` and at most 6 parameters, the 2^n vertices are evaluated too.
    n_starts : int
        Local optimisations (bounded Powell on coordinates scaled to [0, 1]) started from the
        ``n_starts`` worst samples.
    seed : int
        >= 0; the same seed gives the same result whatever the executor.
    vertices : bool
        Evaluate the box's vertices (a worst case often sits there).
    max_evaluations : int
        Function evaluations per local optimisation.
    configuration, lumping
        As in the sweeps (default configuration: the controller's design point).
    executor : concurrent.futures.Executor, optional
        Evaluates the Monte Carlo samples (the local searches run in this process).
    delay : int
        Whole samples of computation delay of the loop (>= 0; DESIGN 4.1).

    Returns
    -------
    WorstCase
        The least zeta_min ever evaluated (so never above the Monte Carlo worst).
    """
    _check_search_options(n_samples, n_starts, seed, max_evaluations, vertices)
    if not (isinstance(scale, (int, float, np.floating)) and math.isfinite(scale) and scale >= 0):
        raise ParameterError(f"scale must be a finite box scale k >= 0, got {scale!r}")
    problem = _Problem(controller, arm, uncertainty, n_modes_truth=n_modes_truth, configuration=configuration,
                       lumping=lumping, executor=executor, delay=delay)
    with blas_threads(1):  # small matrices: BLAS threads cost more than they give (and set once, not per call)
        return _search(problem, float(scale), n_samples=int(n_samples), n_starts=int(n_starts), seed=int(seed),
                       vertices=vertices, max_evaluations=int(max_evaluations))


# --------------------------------------------------------------------------------------------
# Robust stability margin
# --------------------------------------------------------------------------------------------


def _first_crossing(problem: _Problem, v_unstable, *, xtol: float = 1e-13) -> np.ndarray:
    """The first loss of stability on the segment nominal -> v_unstable: t* by Brent on rho(t) - 1.

    A coarse scan (16 steps) finds the first bracket; the point returned is on the unstable side
    of the root (within ``xtol`` in t), so it is itself a destabilising parameter set.
    """
    p0 = problem.nominal
    d = np.asarray(v_unstable, float) - p0

    def g(t):
        _, rho = problem.evaluate(p0 + t * d)
        return (rho - 1.0) if math.isfinite(rho) else 1.0  # a plant that cannot be built counts as lost

    ts = np.linspace(0.0, 1.0, 17)
    a, b = 0.0, 1.0
    for t in ts[1:]:
        if g(t) >= 0.0:
            b = float(t)
            break
        a = float(t)
    t = scipy.optimize.brentq(g, a, b, xtol=xtol, rtol=4 * np.finfo(float).eps)
    if g(t) < 0.0:
        t = min(t + 2 * xtol, b)
    return p0 + t * d


def robust_stability_margin(controller: LinearController, arm: Arm, uncertainty: Uncertainty, *, n_modes_truth,
                            k_max: float = 4.0, rtol: float = 1e-6, n_samples: int = 64, n_starts: int = 3,
                            seed: int = 0, vertices: bool = True, max_evaluations: int = 200, configuration=None,
                            lumping=None, executor=None, max_iterations: int = 60, delay: int = 0) -> RobustMargin:
    """The largest scale k of the box around the nominal for which the loop stays stable.

    Bisection on k in [0, ``k_max``]; at each k the worst case in B(k) (:func:`worst_case`) decides
    stability. A destabilising set found lowers the upper end to the box scale of the first loss
    of stability on the segment from the nominal to it, so the bracket closes on the boundary.

    Parameters
    ----------
    k_max : float
        Largest scale searched, > 0 (the margin is reported as >= k_max if B(k_max) is stable).
    rtol : float
        Stop when margin_upper - margin <= rtol * margin_upper, in (0, 0.1].
    max_iterations : int
        Worst-case searches at most.
    n_samples, n_starts, seed, vertices, max_evaluations
        Of each worst-case search (see :func:`worst_case`).
    n_modes_truth, configuration, lumping, executor, delay
        As in :func:`worst_case`.

    Returns
    -------
    RobustMargin

    Raises
    ------
    ParameterError
        If the loop is unstable at the nominal (it has no margin), or for bad options.
    """
    _check_search_options(n_samples, n_starts, seed, max_evaluations, vertices)
    check_count("max_iterations", max_iterations, 1)
    if not (isinstance(k_max, (int, float, np.floating)) and math.isfinite(k_max) and k_max > 0):
        raise ParameterError(f"k_max must be a finite box scale > 0, got {k_max!r}")
    if not (isinstance(rtol, (int, float, np.floating)) and 0 < rtol <= 0.1):
        raise ParameterError(f"rtol must be in (0, 0.1], got {rtol!r}")
    problem = _Problem(controller, arm, uncertainty, n_modes_truth=n_modes_truth, configuration=configuration,
                       lumping=lumping, executor=executor, delay=delay)
    with blas_threads(1):
        return _margin(problem, k_max=float(k_max), rtol=float(rtol), max_iterations=int(max_iterations),
                       opts=dict(n_samples=int(n_samples), n_starts=int(n_starts), seed=int(seed), vertices=vertices,
                                 max_evaluations=int(max_evaluations)))


def _margin(problem: _Problem, *, k_max, rtol, max_iterations, opts) -> RobustMargin:
    zeta0, _ = problem.evaluate(problem.nominal)
    if not zeta0 > 0:
        raise ParameterError("robust_stability_margin: the loop is unstable at the nominal parameters, so it has "
                             "no stability margin; redesign the controller (or check the arm)")
    unc = problem.uncertainty
    lo, hi, v_hi = 0.0, math.inf, None
    wc_lo = _search(problem, 0.0, **opts)
    k = float(k_max)
    for _ in range(max_iterations):
        wc = _search(problem, k, **opts)
        if wc.stable:
            lo, wc_lo = k, wc
        else:
            v_hi = _first_crossing(problem, wc.values)
            hi = min(hi, unc.scale_of(problem.arm, v_hi))
        if not math.isfinite(hi):
            break  # B(k_max) is stable: the margin is at least k_max
        if hi - lo <= rtol * hi:
            break
        # try just below the boundary found first: usually the worst case there is stable and the
        # bracket closes in one step; otherwise halve
        k = hi * (1.0 - 0.5 * rtol) if (wc.stable is False and lo < hi * (1.0 - 0.5 * rtol)) else 0.5 * (lo + hi)
    if math.isfinite(hi):
        covers = lo >= 1.0
        text = (f"robustly stable over the stated ranges: margin k* = {lo:.6g} >= 1" if covers else
                f"NOT robustly stable over the stated ranges: margin k* = {lo:.6g} < 1 (stability is lost at "
                f"{_fmt(v_hi, unc.names)})")
    else:
        covers = k_max >= 1.0
        text = (f"no loss of stability found up to k_max = {k_max:g}: margin k* >= {k_max:g}"
                + (" (robustly stable over the stated ranges)" if covers else " (the stated ranges are not covered "
                                                                              "by the search; raise k_max)"))
        lo = float(k_max)
    return RobustMargin(margin=float(lo), margin_upper=float(hi),
                        parameters=None if v_hi is None else dict(zip(unc.names, (float(x) for x in v_hi))),
                        values=v_hi, worst_case=wc_lo, covers_stated_ranges=bool(covers), statement=text,
                        k_max=float(k_max), rtol=float(rtol), n_evaluations=problem.n_evaluations)


def _fmt(values, names) -> str:
    """``name = value, ...`` of a parameter set (for statements)."""
    return ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, values))
