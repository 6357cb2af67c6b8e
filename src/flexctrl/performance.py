"""Time-domain metrics of a closed-loop run, defined once (DESIGN 4.1; formulas in docs/metrics.md).

The module is not called ``metrics`` on purpose: ``flexctrl.metrics`` is the function (a submodule
of that name would replace it on the package as soon as it was imported).

Every figure is measured against the manoeuvre's goal, never against where the run happened to end:
settling with a hold window, overshoot in percent of the move, steady-state and end-effector errors
against the goal in static equilibrium (the sag the model computes at the goal is not an error),
residual vibration about the final static deflection (sag is not vibration), torque peak, RMS and
time at the limit. A diverged run (see :func:`flexctrl.simulation.simulate`) has no metrics: every
figure is NaN here and ``None`` with ``"status": "diverged"`` in :meth:`Metrics.as_dict`.

Notation (per joint i, per link j; samples t_k = k dt, k = 0..N, t_N = t_final):

* move m_i = goal_i - start_i (the :class:`~flexctrl.maneuver.Maneuver`'s), band_i =
  ``settling_band`` x max(|m_i|, :data:`MOVE_FLOOR`);
* t_ref_end = the first sample from which the applied (shaped) reference no longer changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from .errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from .maneuver import Maneuver
    from .simulation import SimulationResult

__all__ = ["Metrics", "metrics", "MOVE_FLOOR"]

#: Zero-move floor [rad]: a joint whose move |m_i| is below it is a "zero move"; its settling band is
#: ``settling_band`` x 0.01 rad (0.2 mrad at 2 %, about one count of a 15-bit encoder) and its
#: overshoot (a percentage of a move it does not make) is NaN.
MOVE_FLOOR = 0.01

#: Relative tolerance under which the reference counts as no longer changing (t_ref_end) and a
#: torque counts as at its limit (time_at_limit).
_REL_TOL = 1e-12

_PER_JOINT = ("settling_time", "settled", "overshoot", "steady_state_error", "peak_torque", "rms_torque",
              "time_at_limit")


@dataclass(frozen=True, kw_only=True)
class Metrics:
    """Performance figures of one run (formulas: docs/metrics.md). Tuples are per joint i or link j.

    Attributes
    ----------
    settling_time : tuple of float
        [s] earliest sample t_k with |theta_i(t_s) - goal_i| <= band_i for every sample t_s in
        [t_k, t_final]; NaN when not ``settled``.
    settled : tuple of bool
        The band holds over (at least) the last ``hold`` seconds: settling_time_i <= t_final - hold.
    overshoot : tuple of float
        [%] 100 max(0, max_k sign(m_i) (theta_i(t_k) - goal_i)) / |m_i|; NaN for a zero move.
    steady_state_error : tuple of float
        [rad] |theta_i(t_final) - goal_i|.
    ee_error : float
        [m] distance from the end effector at t_final to the end effector of the goal configuration
        in static equilibrium (at rest, deflected by gravity as the plant model computes it); NaN if
        the result carries no ``static_output`` or no ``ee_x``/``ee_y`` outputs.
    residual_vibration_peak : tuple of float
        [m] max |w_j(t_k) - w_j(t_final)| of link j's tip deflection w_j over t_k in
        [t_ref_end, t_final]; a static deflection (sag) counts zero. NaN if the reference still
        changes at t_final (no residual phase was simulated).
    residual_vibration_rms : tuple of float
        [m] RMS of the same deviations over the same samples.
    peak_torque : tuple of float
        [N m] max_k |u_i[k]| of the applied torque.
    rms_torque : tuple of float
        [N m] sqrt(mean_k u_i[k]^2) of the applied torque (the time RMS under the zero-order hold).
    time_at_limit : tuple of float
        [s] dt x the number of hold intervals with |u_i[k]| at the torque limit (to 1e-12
        relative); 0 without a limit.
    diverged : bool
        The simulation stopped on divergence (then every figure above is NaN / not settled).
    diverged_at : float or None
        [s] time of the first sample outside the bounds, None if not diverged.
    failed_steps : int
        Controller steps whose status was not "ok" (solver failures, fallbacks).
    t_ref_end : float
        [s] when the applied reference stopped changing (start of the residual-vibration window).
    hold : float
        [s] hold window used for ``settled``.
    """

    settling_time: tuple[float, ...]
    settled: tuple[bool, ...]
    overshoot: tuple[float, ...]
    steady_state_error: tuple[float, ...]
    ee_error: float
    residual_vibration_peak: tuple[float, ...]
    residual_vibration_rms: tuple[float, ...]
    peak_torque: tuple[float, ...]
    rms_torque: tuple[float, ...]
    time_at_limit: tuple[float, ...]
    diverged: bool
    diverged_at: float | None
    failed_steps: int
    t_ref_end: float
    hold: float

    def as_dict(self) -> dict:
        """Plain JSON-able values: lists for tuples, None for NaN, and ``"status"`` ("ok" or "diverged").

        For a diverged run every metric (all fields but ``diverged`` and ``diverged_at``) is None.
        """
        out: dict = {"status": "diverged" if self.diverged else "ok"}
        for f in fields(self):
            v = getattr(self, f.name)
            if self.diverged and f.name not in ("diverged", "diverged_at"):
                out[f.name] = None
            elif isinstance(v, tuple):
                out[f.name] = [_plain(w) for w in v]
            else:
                out[f.name] = _plain(v)
        return out


def _plain(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _check_options(settling_band, hold, t_final: float) -> float:
    if isinstance(settling_band, bool) or not isinstance(settling_band, (int, float, np.floating, np.integer)) \
            or not 0.0 < float(settling_band) < 1.0:
        raise ParameterError(f"settling_band must be a fraction of the move in (0, 1), e.g. 0.02 for a 2 % band, "
                             f"got {settling_band!r}")
    if hold is None:
        return max(0.5, 0.1 * t_final)
    if isinstance(hold, bool) or not isinstance(hold, (int, float, np.floating, np.integer)) \
            or not (math.isfinite(hold) and hold >= 0.0):
        raise ParameterError(f"hold must be a finite duration >= 0 s (None: max(0.5 s, 10 % of t_final)), "
                             f"got {hold!r}")
    return float(hold)


def _check_maneuver(maneuver, n: int):
    try:
        start = np.asarray(maneuver.start, float).ravel()
        goal = np.asarray(maneuver.goal, float).ravel()
    except (AttributeError, TypeError, ValueError):
        raise ParameterError(f"maneuver must be a Maneuver (start, goal [rad]), got {type(maneuver).__name__}") from None
    if start.size != n or goal.size != n:
        raise ParameterError(f"maneuver moves {goal.size} joint(s) but the run drives {n}; pass the Maneuver the "
                             "run tracked")
    return start, goal


def _settling(t, theta, goal, band, hold):
    """Per joint: settling time (NaN if not settled) and whether it settled (see :class:`Metrics`)."""
    t_final = t[-1]
    ts, ok = [], []
    for i in range(goal.size):
        outside = np.flatnonzero(~(np.abs(theta[:, i] - goal[i]) <= band[i]))  # NaN counts as outside
        k = 0 if outside.size == 0 else outside[-1] + 1
        settled = k < t.size and t[k] <= t_final - hold + 1e-9 * (t[1] - t[0] if t.size > 1 else 1.0)
        ts.append(float(t[k]) if settled else math.nan)
        ok.append(bool(settled))
    return tuple(ts), tuple(ok)


def _reference_end(reference: np.ndarray) -> int:
    """Index of the first sample from which the reference equals its final value (to 1e-12 relative)."""
    tol = _REL_TOL * np.maximum(1.0, np.abs(reference[-1]))
    moving = np.flatnonzero(np.any(np.abs(reference - reference[-1]) > tol, axis=1))
    return 0 if moving.size == 0 else int(moving[-1]) + 1


def _residual(result, k0: int, n_links: int):
    peak, rms = [], []
    for j in range(n_links):
        name = f"tip_deflection{j + 1}"
        if name not in result.output_names or k0 >= result.t.size - 1:
            peak.append(math.nan)
            rms.append(math.nan)
            continue
        w = result.output(name)[k0:]
        d = w - w[-1]
        peak.append(float(np.max(np.abs(d))))
        rms.append(float(np.sqrt(np.mean(d**2))))
    return tuple(peak), tuple(rms)


def _ee_error(result, goal) -> float:
    static = getattr(result, "static_output", None)
    if static is None or "ee_x" not in result.output_names or "ee_y" not in result.output_names:
        return math.nan
    ix, iy = result.output_names.index("ee_x"), result.output_names.index("ee_y")
    y_goal = np.asarray(static(goal), float).ravel()
    return float(math.hypot(result.y[-1, ix] - y_goal[ix], result.y[-1, iy] - y_goal[iy]))


def _torques(result):
    u = np.asarray(result.u, float)
    lim = result.torque_limit
    at = np.zeros(u.shape[1]) if lim is None else \
        result.dt * np.sum(np.abs(u) >= np.asarray(lim) * (1.0 - _REL_TOL), axis=0)
    return (tuple(float(v) for v in np.max(np.abs(u), axis=0)),
            tuple(float(v) for v in np.sqrt(np.mean(u**2, axis=0))), tuple(float(v) for v in at))


def metrics(result: SimulationResult, maneuver: Maneuver, *, settling_band: float = 0.02,
            hold: float | None = None) -> Metrics:
    """The figures of :class:`Metrics` for a run ``result`` of the move ``maneuver``.

    Parameters
    ----------
    result : SimulationResult
        A run of :func:`flexctrl.simulation.simulate` (outputs ``theta<i>``, ``tip_deflection<j>``,
        ``ee_x``, ``ee_y``; ``static_output`` for the end-effector error).
    maneuver : Maneuver
        The move the run tracked: start and goal [rad], one per joint of the run.
    settling_band : float
        Band half-width as a fraction of |m_i| (0.02: 2 %), in (0, 1); for a zero move (|m_i| <
        :data:`MOVE_FLOOR`) a fraction of MOVE_FLOOR.
    hold : float, optional
        [s] how long the band must hold at the end of the run for a joint to count as settled;
        default max(0.5 s, 0.1 t_final). A hold longer than the run leaves nothing settled.

    Returns
    -------
    Metrics

    Raises
    ------
    ParameterError
        For ``settling_band`` outside (0, 1), ``hold`` < 0, or a ``maneuver`` whose joint count
        differs from the run's.
    """
    t = np.asarray(result.t, float)
    n = result.u.shape[1]
    hold = _check_options(settling_band, hold, float(t[-1]))
    start, goal = _check_maneuver(maneuver, n)
    failed = sum(s != "ok" for s in result.status)
    if getattr(result, "diverged", False):
        nan = (math.nan,) * n
        return Metrics(settling_time=nan, settled=(False,) * n, overshoot=nan, steady_state_error=nan,
                       ee_error=math.nan, residual_vibration_peak=nan, residual_vibration_rms=nan,
                       peak_torque=nan, rms_torque=nan, time_at_limit=nan, diverged=True,
                       diverged_at=result.diverged_at, failed_steps=failed, t_ref_end=math.nan, hold=hold)
    theta = np.column_stack([result.output(f"theta{i + 1}") for i in range(n)])
    move = goal - start
    big = np.abs(move) >= MOVE_FLOOR
    band = float(settling_band) * np.maximum(np.abs(move), MOVE_FLOOR)
    settling_time, settled = _settling(t, theta, goal, band, hold)
    excess = np.max(np.sign(move) * (theta - goal), axis=0)
    overshoot = tuple(float(100.0 * max(0.0, excess[i]) / abs(move[i])) if big[i] else math.nan for i in range(n))
    k0 = _reference_end(np.asarray(result.reference, float))
    peak_v, rms_v = _residual(result, k0, n)
    peak_u, rms_u, at_limit = _torques(result)
    return Metrics(settling_time=settling_time, settled=settled, overshoot=overshoot,
                   steady_state_error=tuple(float(v) for v in np.abs(theta[-1] - goal)),
                   ee_error=_ee_error(result, goal), residual_vibration_peak=peak_v, residual_vibration_rms=rms_v,
                   peak_torque=peak_u, rms_torque=rms_u, time_at_limit=at_limit, diverged=False, diverged_at=None,
                   failed_steps=failed, t_ref_end=float(t[k0]), hold=hold)
