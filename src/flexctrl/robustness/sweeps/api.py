"""The public sweeps: :func:`sweep_1d`, :func:`sweep_2d`, :func:`monte_carlo`, :func:`shaper_sweep`.

Each validates its arguments, makes its samples (log-spaced, a grid, or seeded draws) and hands a
:class:`~.engine.SweepRequest` to :func:`~.engine.run`.
"""

from __future__ import annotations

import numpy as np

from ...controllers.base import LinearController
from ...errors import ParameterError
from ...params import Arm
from ..results import SweepResult
from .checks import check_arm, check_controller, check_count, check_joint, check_range, check_seed
from .distributions import LogNormal, Uniform
from .engine import RunOptions, SweepRequest, run
from .spec import describe

__all__ = ["sweep_1d", "sweep_2d", "monte_carlo", "shaper_sweep"]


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
    controller = check_controller(controller)
    check_arm(arm)
    joint = check_joint(arm, joint)
    lo, hi = check_range(arm, joint, stiffness_range)
    n_points = check_count("n_points", n_points, 2)
    s = np.geomspace(lo, hi, n_points)[:, None]
    s0 = arm.links[joint].joint_stiffness
    request = SweepRequest(kind="1d", label="sweep_1d", controller=controller, arm=arm, joints=(joint,), stiffness=s,
                           n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping,
                           margins=margins, maneuver=maneuver, t_final=t_final, torque_limit=torque_limit,
                           shapers=shapers, shaper_modes=shaper_modes,
                           sample_desc={"range": [lo, hi], "n_points": n_points}, delay=delay,
                           interval_range=(lo / s0, hi / s0) if interval else None, interval_rtol=interval_rtol)
    return run(request, RunOptions(executor=executor, results=results, quiet=quiet, chunk_size=chunk_size,
                                   after_row=_after_row))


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
    controller = check_controller(controller)
    check_arm(arm)
    try:
        ja, jb = joints
    except (TypeError, ValueError):
        raise ParameterError(f"joints must be two joint indices (a, b), got {joints!r}") from None
    ja, jb = check_joint(arm, ja, "joints[0]"), check_joint(arm, jb, "joints[1]")
    if ja == jb:
        raise ParameterError(f"joints must be two different joints, got {joints!r}")
    try:
        ra, rb = stiffness_ranges
    except (TypeError, ValueError):
        raise ParameterError(f"stiffness_ranges must be ((low, high), (low, high)) in N m/rad, got "
                             f"{stiffness_ranges!r}") from None
    ra = check_range(arm, ja, ra, "stiffness_ranges[0]")
    rb = check_range(arm, jb, rb, "stiffness_ranges[1]")
    na, nb = (n_points, n_points) if np.ndim(n_points) == 0 else tuple(n_points)
    na, nb = check_count("n_points[0]", na, 2), check_count("n_points[1]", nb, 2)
    sa, sb = np.geomspace(*ra, na), np.geomspace(*rb, nb)
    s = np.column_stack([np.repeat(sa, nb), np.tile(sb, na)])
    request = SweepRequest(kind="2d", label="sweep_2d", controller=controller, arm=arm, joints=(ja, jb), stiffness=s,
                           n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping,
                           margins=margins, maneuver=maneuver, t_final=t_final, torque_limit=torque_limit,
                           shapers=shapers, shaper_modes=shaper_modes,
                           sample_desc={"ranges": [list(ra), list(rb)], "n_points": [na, nb]}, grid_shape=(na, nb),
                           delay=delay)
    return run(request, RunOptions(executor=executor, results=results, quiet=quiet, chunk_size=chunk_size))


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
    controller = check_controller(controller)
    check_arm(arm)
    if not isinstance(distributions, dict) or not distributions:
        raise ParameterError("distributions must be a non-empty dict {joint index: LogNormal(...) or Uniform(...)}")
    n_samples = check_count("n_samples", n_samples, 1)
    seed = check_seed(seed)
    joints = []
    for j, d in distributions.items():
        j = check_joint(arm, j, "distributions key (joint)")
        if not isinstance(d, (LogNormal, Uniform)):
            raise ParameterError(f"distributions[{j}] must be LogNormal(...) or Uniform(...), got {type(d).__name__}")
        d._check(j, arm.links[j].joint_stiffness)
        joints.append(j)
    joints = sorted(joints)
    rng = np.random.default_rng(int(seed))
    s = np.column_stack([distributions[j]._draw(rng, n_samples, arm.links[j].joint_stiffness) for j in joints])
    request = SweepRequest(kind="monte_carlo", label="monte_carlo", controller=controller, arm=arm,
                           joints=tuple(joints), stiffness=s, n_modes_truth=n_modes_truth,
                           configuration=configuration, lumping=lumping, margins=margins, maneuver=maneuver,
                           t_final=t_final, torque_limit=torque_limit, shapers=shapers, shaper_modes=shaper_modes,
                           seed=seed, sample_desc={"distributions": {str(j): describe(distributions[j]) for j in joints},
                                                   "n_samples": n_samples, "seed": seed}, delay=delay)
    return run(request, RunOptions(executor=executor, results=results, quiet=quiet, chunk_size=chunk_size,
                                   after_row=_after_row))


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
    controller = check_controller(controller, allow_none=True)
    check_arm(arm)
    joint = check_joint(arm, joint)
    lo, hi = check_range(arm, joint, stiffness_range)
    n_points = check_count("n_points", n_points, 2)
    if not shapers:
        raise ParameterError("shapers must be a non-empty dict {name: InputShaper}")
    source = shaper_modes or ("closed_loop" if controller is not None else "plant")
    s = np.geomspace(lo, hi, n_points)[:, None]
    request = SweepRequest(kind="shaper", label="shaper_sweep", controller=controller, arm=arm, joints=(joint,),
                           stiffness=s, n_modes_truth=n_modes_truth, configuration=configuration, lumping=lumping,
                           margins=False, shapers=shapers, shaper_modes=source,
                           sample_desc={"range": [lo, hi], "n_points": n_points}, delay=delay)
    return run(request, RunOptions(executor=executor, results=results, quiet=quiet, chunk_size=chunk_size))
