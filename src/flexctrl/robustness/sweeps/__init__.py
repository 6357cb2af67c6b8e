"""Robustness sweeps over joint stiffness: 1-D, 2-D maps, Monte Carlo; any executor; resumable.

The protocol (DESIGN section 4): a controller designed once at the nominal stiffness is evaluated
on truth plants (more modes than the design model, new roots and modes at every stiffness). Each
sample is one row of :func:`~flexctrl.robustness.evaluate_sample` (stability, spectral radius and
abscissa, least damping, stability-gated margins, and with a manoeuvre its settling time, residual
vibration, peak torque and tracking error), plus, for input shapers, the shaper's residual
vibration at the true modes of that sample (its insensitivity seen through the frequency equation).

Samples
    :func:`sweep_1d` (one joint, log-spaced), :func:`sweep_2d` (two joints, a log-spaced grid),
    :func:`monte_carlo` (independent :class:`LogNormal` or :class:`Uniform` stiffnesses, drawn
    up front from ``numpy.random.default_rng(seed)``, so reproducible whatever the executor),
    :func:`shaper_sweep` (residual vibration of shapers only, with or without a controller).

Executors
    ``executor=None`` runs in this process. Anything with the :mod:`concurrent.futures`
    ``submit`` interface runs the samples in tasks (chunks of ``chunk_size`` samples): a
    :class:`~concurrent.futures.ProcessPoolExecutor` (:func:`process_pool` makes one with
    single-threaded BLAS workers), or a Dask ``client.get_executor()``, so a large Monte Carlo
    runs on a cluster unchanged. A task carries only picklable descriptions (arm, controller
    matrices, settings); each worker builds its :class:`~flexctrl.robustness.TruthPlants` once
    and caches them in a module-level dict keyed by a hash of (arm, modes, configuration,
    lumping). BLAS runs single-threaded while a sweep computes: the matrices are 30-50 wide,
    where threads cost more than they give (and workers already use every core).

Results
    With ``results=path`` every row is appended to a JSON-lines file as its sample finishes and
    the file is fsync-ed after every completed task; restarting the same call resumes it (no
    sample lost or computed twice, identical final table); other arguments are refused. See
    :mod:`flexctrl.robustness.results`.

Progress
    A one-line progress bar on stderr when it is a terminal, unless ``quiet=True`` or the
    environment variable ``CI`` is set.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import sys
import threading
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ...controllers.base import LinearController
from ...controllers.shaping import InputShaper
from ...errors import ParameterError
from ...modal.roots import wave_numbers
from ...params import Arm, dimensionless_groups
from ...maneuver import Maneuver
from ..closed_loop import check_delay
from ..evaluate import _eigen_part, _eigen_rows, _other_parts
from ..interval import stability_interval
from ..results import ResultsFile, SweepResult, _dumps
from ..truth import TruthPlants, sample_column, sample_items
from ..uncertainty import parameter_value

__all__ = ["LogNormal", "Uniform", "sweep_1d", "sweep_2d", "monte_carlo", "shaper_sweep", "process_pool",
           "blas_threads"]

_MODE_SOURCES = ("closed_loop", "plant", "link")


# --------------------------------------------------------------------------------------------
# BLAS threads (threadpoolctl-free: OpenBLAS's own setter, found among the loaded libraries)
# --------------------------------------------------------------------------------------------


def _openblas_libs():
    libs = []
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and ".so" in line}
    except OSError:  # pragma: no cover - not Linux
        return libs
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:  # pragma: no cover
            continue
        for setter, getter in (("openblas_set_num_threads", "openblas_get_num_threads"),
                               ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                               ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
                               ("openblas_set_num_threads64_", "openblas_get_num_threads64_")):
            if hasattr(lib, setter) and hasattr(lib, getter):
                libs.append((getattr(lib, setter), getattr(lib, getter)))
                break
    return libs


_BLAS_LOCK = threading.Lock()
_BLAS_DEPTH = [0, []]


@contextmanager
def blas_threads(n: int = 1):
    """Limit the OpenBLAS thread pools of this process to ``n`` threads inside the block.

    Sweeps run single-threaded BLAS: at the sizes of a closed loop (30-50 states) the thread
    hand-off costs more than the arithmetic (here ~40 % slower with 2 threads). Nested and
    concurrent uses are counted; the previous setting is restored when the outermost block ends.
    Without an OpenBLAS library loaded this does nothing.
    """
    with _BLAS_LOCK:
        if _BLAS_DEPTH[0] == 0:
            libs = _openblas_libs()
            saved = [(s, g()) for s, g in libs]
            for s, _ in libs:
                s(int(n))
            _BLAS_DEPTH[1] = saved
        _BLAS_DEPTH[0] += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_DEPTH[0] -= 1
            if _BLAS_DEPTH[0] == 0:
                for s, v in _BLAS_DEPTH[1]:
                    s(int(v))
                _BLAS_DEPTH[1] = []


_WORKER_READY = [False]


def _limit_worker_threads():
    """In a worker process: single-threaded BLAS and numba for good (the sweep owns the worker)."""
    if _WORKER_READY[0]:
        return
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    for s, _ in _openblas_libs():
        s(1)
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # noqa: BLE001 - numba's threading layer may be unavailable; not essential
        pass
    _WORKER_READY[0] = True


def process_pool(max_workers: int) -> cf.ProcessPoolExecutor:
    """A process pool for sweeps: ``spawn`` start method, single-threaded BLAS/numba workers.

    ``spawn`` (not ``fork``): forking a process that runs threads (a Dask client, BLAS pools)
    can deadlock the children. Each worker builds its truth plants on its first task (~1 s).
    """
    if isinstance(max_workers, bool) or not isinstance(max_workers, (int, np.integer)) or max_workers < 1:
        raise ParameterError(f"max_workers must be an integer >= 1, got {max_workers!r}")
    return cf.ProcessPoolExecutor(int(max_workers), mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_limit_worker_threads)


# --------------------------------------------------------------------------------------------
# Stiffness distributions
# --------------------------------------------------------------------------------------------


def _positive(name, value, *, allow_none=False):
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True, kw_only=True)
class LogNormal:
    """Log-normal joint stiffness: sigma = median * exp(log_std * N(0, 1)) [N m/rad].

    Parameters
    ----------
    log_std : float
        Standard deviation of ln(sigma), > 0 (0.3 is a spread of about +/-35 % at one sigma).
    median : float, optional
        Median stiffness [N m/rad], > 0; default the joint's nominal stiffness.
    """

    log_std: float
    median: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "log_std", _positive("LogNormal.log_std", self.log_std))
        object.__setattr__(self, "median", _positive("LogNormal.median [N m/rad]", self.median, allow_none=True))

    def _draw(self, rng: np.random.Generator, n: int, nominal: float) -> np.ndarray:
        med = nominal if self.median is None else self.median
        return med * np.exp(self.log_std * rng.standard_normal(n))

    def _check(self, joint: int, nominal: float) -> None:
        pass


@dataclass(frozen=True, kw_only=True)
class Uniform:
    """Uniform joint stiffness on ``[low, high]`` (``N m/rad``); the range must contain the nominal."""

    low: float
    high: float

    def __post_init__(self) -> None:
        lo = _positive("Uniform.low [N m/rad]", self.low)
        hi = _positive("Uniform.high [N m/rad]", self.high)
        if not lo < hi:
            raise ParameterError(f"Uniform needs low < high [N m/rad], got low={self.low!r}, high={self.high!r}")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def _draw(self, rng: np.random.Generator, n: int, nominal: float) -> np.ndarray:
        return rng.uniform(self.low, self.high, n)

    def _check(self, joint: int, nominal: float) -> None:
        if not self.low <= nominal <= self.high:
            raise ParameterError(
                f"Uniform(low={self.low:g}, high={self.high:g}) N m/rad for joint {joint + 1} (index {joint}) excludes its "
                f"nominal "
                f"stiffness {nominal:g} N m/rad (the controller's design point); choose a range containing it, "
                f"e.g. Uniform(low={nominal / 2:g}, high={nominal * 2:g})"
            )


# --------------------------------------------------------------------------------------------
# Picklable task descriptions
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _LinearInit:
    """Picklable stand-in for a linear ``xc0`` map: xc0(dy, dr) = Py dy + Pr dr."""

    Py: np.ndarray
    Pr: np.ndarray

    def __call__(self, yd, rd):
        return self.Py @ np.asarray(yd, float) + self.Pr @ np.asarray(rd, float)


def _picklable_controller(controller: LinearController) -> LinearController:
    """The controller, with a closure ``xc0`` (LQG) replaced by the linear map it computes."""
    import pickle

    c = controller
    if c.xc0 is not None and not isinstance(c.xc0, _LinearInit):
        try:
            pickle.dumps(c.xc0)
        except Exception:  # noqa: BLE001 - closures do not pickle; probe the map instead
            ny, n = len(c.sensors), c.n_joints
            f = c.xc0
            f0 = np.asarray(f(np.zeros(ny), np.zeros(n)), float)
            Py = np.column_stack([np.asarray(f(e, np.zeros(n)), float) - f0 for e in np.eye(ny)]) if ny else \
                np.zeros((f0.size, 0))
            Pr = np.column_stack([np.asarray(f(np.zeros(ny), e), float) - f0 for e in np.eye(n)])
            rng = np.random.default_rng(0)
            a, b = rng.standard_normal(ny), rng.standard_normal(n)
            lin = _LinearInit(Py, Pr)
            ref = np.asarray(f(a, b), float)
            tol = 1e-12 * (1 + np.max(np.abs(ref)))
            if np.max(np.abs(f0)) > 0 or not np.allclose(lin(a, b), ref, rtol=1e-12, atol=tol):
                raise ParameterError(
                    f"the controller's xc0 (initial-state map) cannot be pickled and is not linear; sweeps ship "
                    f"controllers to worker processes: pass a picklable (module-level) xc0 for {c.name!r}"
                ) from None
            c = dataclasses.replace(c, xc0=lin)
    try:
        pickle.dumps(c)
    except Exception as exc:  # noqa: BLE001
        raise ParameterError(
            f"the controller {c.name!r} cannot be pickled ({exc}); sweeps ship it to worker processes"
        ) from None
    return c


@dataclass(frozen=True)
class _ShaperSpec:
    name: str
    kind: str
    times: tuple
    amplitudes: tuple
    omega: tuple
    zeta: tuple
    modes: tuple  # index into the ascending list of true modes, one per design mode


@dataclass(frozen=True)
class _Spec:
    plants_key: str
    arm: Arm
    n_modes_truth: object
    configuration: tuple
    lumping: object
    controller: LinearController | None
    joints: tuple
    margins: bool
    maneuver: Maneuver | None
    t_final: float | None
    torque_limit: object
    shapers: tuple
    shaper_modes: str
    seed: int | None
    parent_pid: int
    delay: int = 0


def _canon(obj):
    """A canonical JSON-able description (for the identity hash and the results header)."""
    if isinstance(obj, LinearController):
        return {"__type__": "LinearController", "name": obj.name, "dt": _canon(obj.dt),
                "sensors": list(obj.sensors), "n_joints": obj.n_joints,
                **{k: _canon(getattr(obj, k)) for k in ("Ac", "Bc", "Cc", "Dc", "y0", "r0", "u0")},
                "xc0": _canon(obj.xc0),
                # saturation behaviour (simulated rows): only when set, so older identities still match
                **{k: _canon(getattr(obj, k)) for k in ("torque_limit", "Baw") if getattr(obj, k) is not None}}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__type__": type(obj).__name__,
                **{f.name: _canon(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, np.ndarray):
        return {"shape": list(obj.shape), "data": [_canon(v) for v in obj.ravel().tolist()]}
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else repr(v)
    if isinstance(obj, complex):
        return [_canon(obj.real), _canon(obj.imag)]
    if isinstance(obj, dict):
        return {str(k): _canon(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canon(v) for v in obj]
    if obj is None or isinstance(obj, str):
        return obj
    raise ParameterError(f"cannot describe a {type(obj).__name__} in a sweep's identity")


def _hash(desc) -> str:
    return hashlib.sha256(json.dumps(desc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------------

_PLANTS: dict = {}
_PLANTS_LOCK = threading.Lock()
_PLANTS_MAX = 4


def _plants_for(spec: _Spec) -> TruthPlants:
    with _PLANTS_LOCK:
        plants = _PLANTS.get(spec.plants_key)
        if plants is None:
            plants = TruthPlants(spec.arm, spec.configuration, n_modes=spec.n_modes_truth, lumping=spec.lumping)
            while len(_PLANTS) >= _PLANTS_MAX:
                _PLANTS.pop(next(iter(_PLANTS)))
            _PLANTS[spec.plants_key] = plants
        return plants


def _modes_from_poles(s: np.ndarray):
    s = s[s.imag > 1e-3]
    wn = np.abs(s)
    order = np.argsort(wn, kind="stable")
    return wn[order], np.clip((-s.real / wn)[order], 0.0, 1.0 - 1e-12)


def _true_modes(spec: _Spec, plants: TruthPlants, stiffness: dict, z=None, stable=True):
    """(omega_n [rad/s], zeta) of the true modes, ascending, from the spec's mode source."""
    if spec.shaper_modes == "closed_loop":
        if not stable:
            return None
        with np.errstate(divide="ignore"):
            return _modes_from_poles(np.log(z.astype(complex)) / spec.controller.dt)
    if spec.shaper_modes == "plant":
        A = plants.matrices(stiffness)[0]
        return _modes_from_poles(np.linalg.eigvals(A))
    # "link": constrained modes of every link through the frequency equation, link by link and in
    # ascending order within a link. Not sorted across links: one link's roots are simple and never
    # cross as K varies, so (link, rank) is an exact mode identity, whereas modes of different
    # links do cross (a softer joint pulls its link's first mode below the next link's)
    wn, zeta = [], []
    for j, (link, tip, m) in enumerate(zip(spec.arm.links, plants._tips, plants.n_modes)):
        sigma = stiffness.get(j, link.joint_stiffness)
        g = dimensionless_groups(link, tip)
        alpha = wave_numbers(sigma * link.length / link.flexural_rigidity, g.Lambda, g.Gamma, g.mu, n_modes=m)
        wn.append(np.asarray(alpha) ** 2 / link.time_scale)
        zeta.append(np.full(m, link.damping_ratio))
    return np.concatenate(wn), np.concatenate(zeta)


_SHAPERS: dict = {}


def _shaper(sh: _ShaperSpec) -> InputShaper:
    key = (sh.name, sh.times, sh.amplitudes)
    obj = _SHAPERS.get(key)
    if obj is None:
        obj = InputShaper(np.array(sh.times), np.array(sh.amplitudes), kind=sh.kind,
                          design={"omega": sh.omega, "zeta": sh.zeta})
        _SHAPERS[key] = obj
    return obj


def _shaper_columns(spec: _Spec, modes) -> dict:
    out = {}
    for sh in spec.shapers:
        vals, oms = [], []
        for k, idx in enumerate(sh.modes):
            if modes is None or idx >= modes[0].size:
                v, w = math.nan, math.nan
            else:
                w, zt = float(modes[0][idx]), float(modes[1][idx])
                v = float(_shaper(sh).residual_vibration(w, zt))
            vals.append(v)
            oms.append(w)
        out[f"shaper_{sh.name}"] = max(vals) if all(np.isfinite(vals)) else math.nan
        for k, (v, w) in enumerate(zip(vals, oms), start=1):
            out[f"shaper_{sh.name}_V{k}"] = v
            out[f"shaper_{sh.name}_omega{k}"] = w
    return out


def _evaluate_one(spec: _Spec, plants: TruthPlants, index: int, values) -> dict:
    stiffness = {j: float(v) for j, v in zip(spec.joints, values)}
    row = {"index": int(index)}
    if spec.seed is not None:
        row["seed"] = spec.seed
    if spec.controller is not None:
        r, z, Ad, Bd, Cs = _eigen_part(spec.controller, plants, stiffness, spec.delay)
        r = _other_parts(spec.controller, plants, stiffness, r, Ad, Bd, Cs, margins=spec.margins,
                         maneuver=spec.maneuver, t_final=spec.t_final, torque_limit=spec.torque_limit,
                         delay=spec.delay)
        row.update(r)
    else:
        z = None
        row.update({sample_column(j): v for j, v in sample_items(stiffness)})
    if spec.shapers:
        modes = _true_modes(spec, plants, stiffness, z, row.get("stable", True))
        row.update(_shaper_columns(spec, modes))
    return row


def _evaluate_chunk(spec: _Spec, indices, values) -> list:
    """One task: rows of the samples ``indices`` (stiffness rows ``values``), in order."""
    if os.getpid() != spec.parent_pid:
        _limit_worker_threads()
    plants = _plants_for(spec)
    if spec.controller is not None and not spec.margins and spec.maneuver is None and \
            not getattr(spec, "delay", 0):  # the eigen-only rows of a chunk in one batch (same numbers)
        return _evaluate_batch(spec, plants, indices, values)
    return [_evaluate_one(spec, plants, i, v) for i, v in zip(indices, values)]


def _evaluate_batch(spec: _Spec, plants: TruthPlants, indices, values) -> list:
    """:func:`_evaluate_one` of every sample of a chunk without margins or manoeuvre, batched."""
    samples = [{j: float(v) for j, v in zip(spec.joints, vals)} for vals in values]
    eig_rows, z = _eigen_rows(spec.controller, plants, samples)
    out = []
    for index, sample, r, zk in zip(indices, samples, eig_rows, z):
        row = {"index": int(index)}
        if spec.seed is not None:
            row["seed"] = spec.seed
        row.update(r)
        if spec.shapers:
            row.update(_shaper_columns(spec, _true_modes(spec, plants, sample, zk, r["stable"])))
        out.append(row)
    return out


# --------------------------------------------------------------------------------------------
# Progress bar (stderr, only on a terminal, silent in CI or with quiet=True)
# --------------------------------------------------------------------------------------------


class _Progress:
    def __init__(self, total: int, done: int, *, quiet: bool, label: str, stream=None):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(not quiet and not os.environ.get("CI") and callable(isatty) and isatty())
        self.total, self.done, self.start_done = total, done, done
        self.label = label
        self.t0 = time.monotonic()
        self.last = 0.0
        self.shown = False
        self._draw(force=True)

    def update(self, k: int) -> None:
        self.done += k
        self._draw()

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self.last < 0.1 and self.done < self.total:
            return
        self.last = now
        frac = self.done / self.total if self.total else 1.0
        width = 28
        fill = int(round(frac * width))
        el = now - self.t0
        rate = (self.done - self.start_done) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        eta_s = f"{eta:5.0f}s" if math.isfinite(eta) else "    ?s"
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} "
                          f"{rate:7.1f}/s ETA {eta_s}")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.enabled and self.shown:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()


# --------------------------------------------------------------------------------------------
# The engine
# --------------------------------------------------------------------------------------------


def _check_controller(controller, *, allow_none=False):
    if controller is None and allow_none:
        return None
    if not isinstance(controller, LinearController):
        raise ParameterError(
            f"controller must be a linear flexctrl controller (joint_pd, lqg, ...), got {type(controller).__name__}"
        )
    return _picklable_controller(controller)


def _check_arm(arm):
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be a flexctrl.Arm, got {type(arm).__name__}")


def _check_joint(arm, joint, name="joint"):
    n = arm.n_links
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < n:
        raise ParameterError(f"{name} must be a 0-based joint index in [0, {n - 1}] (the arm has {n} joints), "
                             f"got {joint!r}")
    s0 = arm.links[joint].joint_stiffness
    if not (0 < s0 < math.inf):
        raise ParameterError(f"the nominal joint_stiffness of joint {joint + 1} (index {joint}) must be finite and > 0 N m/rad to "
                             f"sweep it, got {s0!r}")
    return int(joint)


def _check_range(arm, joint, rng, name="stiffness_range"):
    s0 = arm.links[joint].joint_stiffness
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be (low, high) in N m/rad, got {rng!r}") from None
    if not (lo > 0 and hi > 0 and math.isfinite(lo) and math.isfinite(hi)):
        raise ParameterError(
            f"{name} must be finite stiffnesses > 0 N m/rad (samples are log-spaced), got {rng!r}; e.g. "
            f"({s0 / 10:g}, {s0 * 10:g}) for a decade either side of the nominal"
        )
    if not lo < hi:
        raise ParameterError(f"{name} needs low < high, got {rng!r}")
    if not lo <= s0 <= hi:
        raise ParameterError(
            f"{name} {rng!r} N m/rad excludes the nominal stiffness {s0:g} N m/rad of joint {joint + 1} (index {joint}; the design "
            f"point); widen it, e.g. ({min(lo, s0 / 2):g}, {max(hi, s0 * 2):g})"
        )
    return lo, hi


def _nominal_value(arm, key) -> float:
    """Nominal value of a sample key: a joint index's stiffness, or a named parameter's value."""
    return parameter_value(arm, key) if isinstance(key, str) else arm.links[key].joint_stiffness


def _check_count(name, n, minimum=1):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {n!r}")
    return int(n)


def _shaper_specs(shapers, source, controller, plants: TruthPlants, base_spec: _Spec):
    if not shapers:
        return ()
    if not isinstance(shapers, dict):
        raise ParameterError("shapers must be a dict {name: InputShaper}, e.g. {'zvd': input_shaper('zvd', ...)}")
    if source not in _MODE_SOURCES:
        raise ParameterError(f"shaper_modes must be one of {_MODE_SOURCES}, got {source!r}")
    if source == "closed_loop" and controller is None:
        raise ParameterError("shaper_modes='closed_loop' needs a controller; pass one or use 'plant' or 'link'")
    z, stable = None, True
    if source == "closed_loop":
        r, z, *_ = _eigen_part(controller, plants, {}, base_spec.delay)
        stable = r["stable"]
        if not stable:
            raise ParameterError("the closed loop is unstable at the nominal stiffness: it has no closed-loop modes "
                                 "to track; use shaper_modes='plant' or redesign the controller")
    wn, _ = _true_modes(base_spec, plants, {}, z, stable)  # the index into this list is the mode identity
    out = []
    for name, sh in shapers.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise ParameterError(f"shaper names become column names and must be identifiers, got {name!r}")
        if not isinstance(sh, InputShaper):
            raise ParameterError(f"shapers[{name!r}] must be an InputShaper, got {type(sh).__name__}")
        design = sh.design
        if "omega" not in design:
            raise ParameterError(f"shapers[{name!r}] has no design frequency (design['omega']); build it with "
                                 "input_shaper(...)")
        om = np.atleast_1d(np.asarray(design["omega"], float))
        zt = np.broadcast_to(np.atleast_1d(np.asarray(design.get("zeta", 0.0), float)), om.shape)
        if wn.size == 0:
            raise ParameterError(f"the nominal {source} model has no oscillatory modes to compare shapers with")
        idx = tuple(int(np.argmin(np.abs(np.log(wn / w)))) for w in om)
        out.append(_ShaperSpec(name=name, kind=sh.kind, times=tuple(float(v) for v in sh.times),
                               amplitudes=tuple(float(v) for v in sh.amplitudes), omega=tuple(om.tolist()),
                               zeta=tuple(zt.tolist()), modes=idx))
    return tuple(out)


def _executor_slots(executor) -> int:
    """Workers (threads) behind an executor, if it says: a process pool, or a Dask client's executor."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int):
        return n
    client = getattr(executor, "_client", None)
    try:
        return int(sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - unknown executor kinds: a fixed window
        return 0


def _run(*, kind, label, controller, arm, joints, stiffness, n_modes_truth, configuration, lumping, margins,
         maneuver, t_final, torque_limit, shapers, shaper_modes, seed, sample_desc, executor, results, quiet,
         chunk_size, delay=0, interval_range=None, interval_rtol=1e-6, grid_shape=None,
         _after_row=None) -> SweepResult:
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ParameterError(f"executor must have the concurrent.futures submit() interface (a ProcessPoolExecutor, "
                             f"a Dask client.get_executor()), or be None for serial, got {type(executor).__name__}")
    if chunk_size is not None:
        chunk_size = _check_count("chunk_size", chunk_size)
    delay = check_delay(delay)
    if delay and controller is None:
        raise ParameterError("delay is a property of the feedback loop: it needs a controller; drop it")
    if maneuver is not None and not isinstance(maneuver, Maneuver):
        raise ParameterError(f"maneuver must be a flexctrl.simulation.Maneuver or None, got {type(maneuver).__name__}")
    if maneuver is not None and controller is None:
        raise ParameterError("a manoeuvre needs a controller")
    if t_final is not None and not (math.isfinite(float(t_final)) and float(t_final) > 0):
        raise ParameterError(f"t_final must be a positive duration in seconds or None, got {t_final!r}")
    cfg = controller.r0 if (configuration is None and controller is not None) else configuration
    if cfg is None:
        cfg = np.zeros(arm.n_links)
    cfg = tuple(float(v) for v in np.ravel(np.asarray(cfg, float)))
    plants_desc = _canon({"arm": arm, "n_modes_truth": n_modes_truth, "configuration": cfg, "lumping": lumping})
    plants_key = _hash(plants_desc)
    spec = _Spec(plants_key=plants_key, arm=arm, n_modes_truth=n_modes_truth, configuration=cfg, lumping=lumping,
                 controller=controller, joints=tuple(joints), margins=bool(margins), maneuver=maneuver,
                 t_final=None if t_final is None else float(t_final), torque_limit=torque_limit, shapers=(),
                 shaper_modes=shaper_modes, seed=seed, parent_pid=os.getpid(), delay=delay)

    with blas_threads(1):
        # the main process's own truth plants: validation, shaper mode matching, the interval
        plants = _plants_for(spec)
        if controller is not None:
            missing = [s for s in controller.sensors if s not in plants.output_names]
            if missing:
                raise ParameterError(f"the truth plant has no output(s) {missing} the controller reads; its outputs "
                                     f"are {list(plants.output_names)}")
            if controller.n_joints != arm.n_links:
                raise ParameterError(f"the controller drives {controller.n_joints} joints, the arm has {arm.n_links}")
        spec = dataclasses.replace(spec, shapers=_shaper_specs(shapers, shaper_modes, controller, plants, spec))

        import flexctrl

        desc = {"flexctrl": flexctrl.__version__, "format": 1, "kind": kind, "plants": plants_desc,
                "controller": _canon(controller), "joints": list(joints), "margins": bool(margins),
                "maneuver": _canon(maneuver), "t_final": _canon(spec.t_final), "torque_limit": _canon(torque_limit),
                "shapers": _canon(spec.shapers), "shaper_modes": shaper_modes if spec.shapers else None,
                "samples": sample_desc, "stiffness_sha256": hashlib.sha256(stiffness.tobytes()).hexdigest(),
                "delay": delay}
        identity = _hash(desc)

        interval = None
        if interval_range is not None and controller is not None:
            lo_f, hi_f = interval_range
            search = (min(lo_f, 1 - 1e-9), max(hi_f, 1 + 1e-9))  # it needs lo < 1 < hi strictly
            try:
                interval = stability_interval(controller, arm, joint=joints[0], n_modes_truth=n_modes_truth,
                                              configuration=cfg, search_range=search, rtol=interval_rtol,
                                              lumping=lumping, plants=plants, delay=delay)
            except ParameterError as exc:
                warnings.warn(f"no stability interval: {exc}", UserWarning, stacklevel=3)

        n = stiffness.shape[0]
        store = None
        done: dict[int, dict] = {}
        if results is not None:
            store = ResultsFile(results, identity, {"kind": kind, "arguments": desc})
            for row in store.rows:
                k = row["index"]
                if not (isinstance(k, int) and 0 <= k < n) or k in done:
                    store.close()
                    raise ParameterError(f"results: {store.path!r} holds an invalid or repeated sample index {k!r}; "
                                         "the file is corrupt: delete it, or start afresh with another results file (flexctrl run: another "
                                         "--out, or --force)")
                for c, j in enumerate(joints):
                    if row.get(sample_column(j)) != float(stiffness[k, c]):
                        store.close()
                        raise ParameterError(f"results: row {k} of {store.path!r} has another stiffness than this "
                                             "sweep's sample; the file is corrupt: delete it, or start afresh with another results "
                                             "file (flexctrl run: another --out, or --force)")
                done[k] = row
        n_resumed = len(done)
        todo = np.array([k for k in range(n) if k not in done], dtype=int)
        if chunk_size is None:
            # serial: fsync every 32 rows (~30 ms of work); parallel: >= ~256 tasks for balance,
            # at most 64 samples per task (task overhead is ~1 sample)
            chunk_size = 32 if executor is None else int(min(64, max(1, todo.size // 256)))
        progress = _Progress(n, n_resumed, quiet=quiet, label=label)
        written = [0]

        def accept(rows):
            for r in rows:  # row by row: an interruption between two rows leaves exactly the rows before it
                if store is not None:
                    store.append([r])
                done[r["index"]] = json.loads(_dumps(r))  # the table is what the file holds, exactly
                progress.update(1)
                written[0] += 1
                if _after_row is not None:
                    _after_row(written[0])

        try:
            chunks = [todo[i:i + chunk_size] for i in range(0, todo.size, chunk_size)]
            if executor is None:
                for ch in chunks:  # a whole chunk per call: the eigen-only rows are computed as a stack
                    accept(_evaluate_chunk(spec, [int(k) for k in ch], [tuple(stiffness[k]) for k in ch]))
                    if store is not None:
                        store.sync()
            else:
                pending = set()
                it = iter(chunks)
                window = max(64, 4 * _executor_slots(executor))  # keep every worker busy, bound memory
                exhausted = False
                while True:
                    while not exhausted and len(pending) < window:
                        ch = next(it, None)
                        if ch is None:
                            exhausted = True
                            break
                        pending.add(executor.submit(_evaluate_chunk, spec, [int(k) for k in ch],
                                                    [tuple(float(v) for v in stiffness[k]) for k in ch]))
                    if not pending:
                        break
                    finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                    for fut in finished:
                        try:
                            rows = fut.result()
                        except BaseException:
                            for p in pending:
                                p.cancel()
                            raise
                        accept(rows)
                        if store is not None:
                            store.sync()
        finally:
            progress.close()
            if store is not None:
                store.close()

    rows = tuple(done[k] for k in range(n))
    return SweepResult(kind=kind, rows=rows, joints=tuple(joints),
                       nominal=tuple(_nominal_value(arm, j) for j in joints), stiffness=stiffness,
                       identity=identity, arguments=desc, grid_shape=grid_shape, interval=interval,
                       controller_name=controller.name if controller is not None else "",
                       path=None if results is None else os.fspath(results), n_computed=n - n_resumed,
                       n_resumed=n_resumed)


_COMMON_DOC = """
    n_modes_truth : int or sequence of int
        Modes per link of the truth plants (more than the design model's).
    configuration : array_like, optional
        Joint angles [rad] of the linearisation (default: the controller's design point).
    lumping : LumpingPolicy, optional
        Tip bodies of the truth plants' mode problems.
    margins : bool
        Stability-gated gain, phase and disk margins per actuator loop (the slow part of a row).
    maneuver : Maneuver, optional
        Simulate it on each stable truth plant: settling time, residual vibration, peak torque,
        tracking error (``t_final`` [s], ``torque_limit`` [N m] as in ``evaluate_sample``).
    shapers : dict of {str: InputShaper}, optional
        Residual vibration V of each shaper at the true modes of every sample: each design mode is
        matched (nearest in log frequency) to a mode of the nominal model, and that mode is followed
        across samples: exactly by (link, rank) for ``shaper_modes="link"``; by its rank in
        ascending frequency among the oscillatory modes otherwise (samples are independent, so a
        crossing of two coupled modes, or a mode turning overdamped below it, changes which mode
        that rank names). Columns ``shaper_<name>`` (worst
        V over its modes), ``shaper_<name>_V<k>``, ``shaper_<name>_omega<k>`` [rad/s].
    shaper_modes : {"closed_loop", "plant", "link"}
        Which true modes: the closed loop's (s = ln z / dt; NaN when unstable), the truth plant's
        (open loop, eigenvalues of A), or each link's constrained modes from the frequency equation
        (``flexctrl.wave_numbers`` at its K, with the link's modal damping).
    executor : concurrent.futures.Executor, optional
        None: serial in this process; or a process pool (:func:`process_pool`), a Dask
        ``client.get_executor()``, ...
    results : str or os.PathLike, optional
        Resumable JSON-lines results file (:mod:`flexctrl.robustness.results`).
    quiet : bool
        No progress bar (it is shown only when stderr is a terminal and ``CI`` is unset).
    chunk_size : int, optional
        Samples per task (default 32 serial; with an executor 1..64 by sweep size). The results
        file is fsync-ed after every task.
    delay : int
        Whole samples of computation delay between sampling y[k] and applying u[k] (>= 0; DESIGN
        4.1), in every row's eigenvalues, margins and simulation and in the interval; each row
        records it (column ``delay``), and it is part of the results file's identity (a file
        written with another delay is refused).
"""


def sweep_1d(controller: LinearController, arm: Arm, *, joint: int, stiffness_range, n_points: int, n_modes_truth,
             configuration=None, lumping=None, margins: bool = True, maneuver=None, t_final=None, torque_limit=None,
             shapers=None, shaper_modes: str = "closed_loop", interval: bool = True, interval_rtol: float = 1e-6,
             executor=None, results=None, quiet: bool = False, chunk_size: int | None = None,
             delay: int = 0, _after_row=None) -> SweepResult:
    """Sweep joint ``joint``'s stiffness over a log-spaced range.

    Parameters
    ----------
    controller : LinearController
        Designed once at the nominal stiffness.
    arm : Arm
        The nominal arm (``arm.links[joint].joint_stiffness`` is the nominal sigma_0).
    joint : int
        0-based joint index.
    stiffness_range : (float, float)
        (low, high) [N m/rad], 0 < low < high, containing sigma_0.
    n_points : int
        Samples, >= 2, log-spaced (``numpy.geomspace``).
    interval : bool
        Also locate the exact stability interval containing the nominal inside the range
        (:func:`~flexctrl.robustness.stability_interval`, relative width ``interval_rtol``).
    """ + _COMMON_DOC + """
    Returns
    -------
    SweepResult
        ``kind="1d"``; ``interval`` set if requested.
    """
    controller = _check_controller(controller)
    _check_arm(arm)
    joint = _check_joint(arm, joint)
    lo, hi = _check_range(arm, joint, stiffness_range)
    n_points = _check_count("n_points", n_points, 2)
    s = np.geomspace(lo, hi, n_points)[:, None]
    s0 = arm.links[joint].joint_stiffness
    return _run(kind="1d", label="sweep_1d", controller=controller, arm=arm, joints=(joint,), stiffness=s,
                n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping, margins=margins,
                maneuver=maneuver, t_final=t_final, torque_limit=torque_limit, shapers=shapers,
                shaper_modes=shaper_modes, seed=None, sample_desc={"range": [lo, hi], "n_points": n_points},
                executor=executor, results=results, quiet=quiet, chunk_size=chunk_size,
                interval_range=(lo / s0, hi / s0) if interval else None, interval_rtol=interval_rtol,
                delay=delay, _after_row=_after_row)


def sweep_2d(controller: LinearController, arm: Arm, *, joints=(0, 1), stiffness_ranges, n_points, n_modes_truth,
             configuration=None, lumping=None, margins: bool = False, maneuver=None, t_final=None,
             torque_limit=None, shapers=None, shaper_modes: str = "closed_loop", executor=None, results=None,
             quiet: bool = False, chunk_size: int | None = None, delay: int = 0) -> SweepResult:
    """A stability map over two joints' stiffnesses (log-spaced grid).

    Parameters
    ----------
    joints : (int, int)
        Two different 0-based joint indices (a, b).
    stiffness_ranges : ((float, float), (float, float))
        (low, high) [N m/rad] of each, each containing its nominal.
    n_points : int or (int, int)
        Grid size per axis, >= 2. Sample index = i_a * n_b + i_b; ``result.grid(name)`` reshapes.
    margins : bool
        Default False here (maps are for stability and damping).
    """ + _COMMON_DOC + """
    Returns
    -------
    SweepResult
        ``kind="2d"``, ``grid_shape = (n_a, n_b)``.
    """
    controller = _check_controller(controller)
    _check_arm(arm)
    try:
        ja, jb = joints
    except (TypeError, ValueError):
        raise ParameterError(f"joints must be two joint indices (a, b), got {joints!r}") from None
    ja, jb = _check_joint(arm, ja, "joints[0]"), _check_joint(arm, jb, "joints[1]")
    if ja == jb:
        raise ParameterError(f"joints must be two different joints, got {joints!r}")
    try:
        ra, rb = stiffness_ranges
    except (TypeError, ValueError):
        raise ParameterError(f"stiffness_ranges must be ((low, high), (low, high)) in N m/rad, got "
                             f"{stiffness_ranges!r}") from None
    ra = _check_range(arm, ja, ra, "stiffness_ranges[0]")
    rb = _check_range(arm, jb, rb, "stiffness_ranges[1]")
    na, nb = (n_points, n_points) if np.ndim(n_points) == 0 else tuple(n_points)
    na, nb = _check_count("n_points[0]", na, 2), _check_count("n_points[1]", nb, 2)
    sa, sb = np.geomspace(*ra, na), np.geomspace(*rb, nb)
    s = np.column_stack([np.repeat(sa, nb), np.tile(sb, na)])
    return _run(kind="2d", label="sweep_2d", controller=controller, arm=arm, joints=(ja, jb), stiffness=s,
                n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping, margins=margins,
                maneuver=maneuver, t_final=t_final, torque_limit=torque_limit, shapers=shapers,
                shaper_modes=shaper_modes, seed=None,
                sample_desc={"ranges": [list(ra), list(rb)], "n_points": [na, nb]}, executor=executor,
                results=results, quiet=quiet, chunk_size=chunk_size, grid_shape=(na, nb), delay=delay)


def monte_carlo(controller: LinearController, arm: Arm, distributions: dict, *, n_samples: int, seed: int,
                n_modes_truth, configuration=None, lumping=None, margins: bool = True, maneuver=None, t_final=None,
                torque_limit=None, shapers=None, shaper_modes: str = "closed_loop", executor=None, results=None,
                quiet: bool = False, chunk_size: int | None = None, delay: int = 0, _after_row=None) -> SweepResult:
    """Monte Carlo over independent joint-stiffness distributions, seeded and reproducible.

    Parameters
    ----------
    distributions : dict of {int: LogNormal or Uniform}
        Per 0-based joint index; the other joints keep their nominal stiffness.
    n_samples : int
        >= 1.
    seed : int
        >= 0: ``numpy.random.default_rng(seed)`` draws every sample up front (joints in ascending
        order, ``n_samples`` each), so the samples do not depend on the executor or on resuming.
        Each row carries the seed.
    """ + _COMMON_DOC + """
    Returns
    -------
    SweepResult
        ``kind="monte_carlo"``.
    """
    controller = _check_controller(controller)
    _check_arm(arm)
    if not isinstance(distributions, dict) or not distributions:
        raise ParameterError("distributions must be a non-empty dict {joint index: LogNormal(...) or Uniform(...)}")
    n_samples = _check_count("n_samples", n_samples, 1)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0 (a Monte Carlo must be reproducible), got {seed!r}")
    joints = []
    for j, d in distributions.items():
        j = _check_joint(arm, j, "distributions key (joint)")
        if not isinstance(d, (LogNormal, Uniform)):
            raise ParameterError(f"distributions[{j}] must be LogNormal(...) or Uniform(...), got {type(d).__name__}")
        d._check(j, arm.links[j].joint_stiffness)
        joints.append(j)
    joints = sorted(joints)
    rng = np.random.default_rng(int(seed))
    s = np.column_stack([distributions[j]._draw(rng, n_samples, arm.links[j].joint_stiffness) for j in joints])
    return _run(kind="monte_carlo", label="monte_carlo", controller=controller, arm=arm, joints=tuple(joints),
                stiffness=s, n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping,
                margins=margins, maneuver=maneuver, t_final=t_final, torque_limit=torque_limit, shapers=shapers,
                shaper_modes=shaper_modes, seed=int(seed),
                sample_desc={"distributions": {str(j): _canon(distributions[j]) for j in joints},
                             "n_samples": n_samples, "seed": int(seed)},
                executor=executor, results=results, quiet=quiet, chunk_size=chunk_size, delay=delay,
                _after_row=_after_row)


def shaper_sweep(shapers: dict, arm: Arm, *, joint: int, stiffness_range, n_points: int, n_modes_truth,
                 controller: LinearController | None = None, shaper_modes: str | None = None, configuration=None,
                 lumping=None, executor=None, results=None, quiet: bool = False,
                 chunk_size: int | None = None, delay: int = 0) -> SweepResult:
    """Residual vibration of input shapers designed at the nominal modes, against joint stiffness.

    A shaper's insensitivity is a band of frequency; what a robustness study needs is that band
    seen through the frequency equation: V(K) = ``shaper.residual_vibration(omega_true(K), zeta)``
    with the true modal frequencies at each stiffness. With a controller, the eigen-analysis
    columns come too (stable, spectral radius, least damping; margins off). Parameters not listed
    here are those of :func:`sweep_1d`.

    Parameters
    ----------
    shapers : dict of {str: InputShaper}
        Designed at the nominal modes (``design['omega']``, ``design['zeta']``).
    shaper_modes : {"closed_loop", "plant", "link"}, optional
        Default "closed_loop" with a controller, else "plant" (see :func:`sweep_1d`).
    delay : int
        Samples of computation delay of the controller's loop (needs a controller; see :func:`sweep_1d`).

    Returns
    -------
    SweepResult
        ``kind="shaper"``; plot with :func:`flexctrl.robustness.plots.plot_shaper_residual`.
    """
    controller = _check_controller(controller, allow_none=True)
    _check_arm(arm)
    joint = _check_joint(arm, joint)
    lo, hi = _check_range(arm, joint, stiffness_range)
    n_points = _check_count("n_points", n_points, 2)
    if not shapers:
        raise ParameterError("shapers must be a non-empty dict {name: InputShaper}")
    source = shaper_modes or ("closed_loop" if controller is not None else "plant")
    s = np.geomspace(lo, hi, n_points)[:, None]
    return _run(kind="shaper", label="shaper_sweep", controller=controller, arm=arm, joints=(joint,), stiffness=s,
                n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping, margins=False,
                maneuver=None, t_final=None, torque_limit=None, shapers=shapers, shaper_modes=source, seed=None,
                sample_desc={"range": [lo, hi], "n_points": n_points}, executor=executor, results=results,
                quiet=quiet, chunk_size=chunk_size, delay=delay)
