r"""Extra-insensitive shapers (EI, two- and three-hump EI), solved exactly by continuation in the damping.

The conditions (Singhose, Seering & Singer 1994; Singhose, Porter, Tuttle & Singer 1997) are a
square nonlinear system in the amplitudes, the impulse times, the hump frequencies and the
zero-vibration frequencies. At :math:`\zeta = 0` the published closed forms satisfy it exactly
(:func:`_ei_closed_form`); :func:`_ei_design` follows the solution branch in
:math:`\beta = \zeta/\sqrt{1-\zeta^2}` with :func:`scipy.optimize.root`, accepting only small
moves (Newton near a fold can jump to another branch), and refuses damping ratios beyond the end
of the branch with the admissible range.

The solved branch points are cached per ``(kind, vtol)`` (:data:`EI_BRANCHES_CACHED` branches of
at most :data:`EI_BRANCH_POINTS` points each, least recently used dropped first) so that a new
damping ratio continues from the nearest solved one;
:func:`~flexctrl.controllers.shaping.clear_shaper_caches` empties them.
"""

from __future__ import annotations

import functools
import math
import threading
import warnings
from typing import Any

import numpy as np
from scipy.optimize import root

from flexctrl.errors import ParameterError, SolverError

from .validation import _TWO_PI

__all__ = ["EI_BRANCHES_CACHED", "EI_BRANCH_POINTS"]

# layout per kind: (impulses, hump at design frequency?, side humps, zero frequencies)
_EI_SPEC: dict[str, tuple[int, bool, int, int]] = {
    "ei": (3, True, 0, 2),
    "ei2": (4, False, 2, 2),
    "ei3": (5, True, 2, 4),
}
_EI_R_MAX = 50.0  # a zero-vibration frequency above 50x the design one means "no design"


def _ei_closed_form(kind: str, vtol: float) -> np.ndarray:
    """Undamped EI-family solution vector [A (n), tau_2..tau_n, r_humps, r_zeros].

    Times tau are in periods of the design frequency, r = omega/omega_design. EI: Singhose,
    Seering & Singer 1994; two- and three-hump EI: Singhose, Porter, Tuttle & Singer 1997.
    """
    v = vtol
    if kind == "ei":
        amps = [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4]
        taus = [0.5, 1.0]
        x0 = math.acos(-(1 - v) / (1 + v)) / math.pi  # zeros of A2 + 2 A1 cos(pi r)
        humps: list[float] = []
        zeros = [x0, 2 - x0]
    elif kind == "ei2":
        xx = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1 / 3)
        a1 = (3 * xx * xx + 2 * xx + 3 * v * v) / (16 * xx)
        a2 = 0.5 - a1
        amps = [a1, a2, a2, a1]
        taus = [0.5, 1.0, 1.5]
        a = 8 * a1
        xh = math.acos(math.sqrt((a - 1) / (3 * a))) * 2 / math.pi
        xz = math.acos(math.sqrt((a - 1) / a)) * 2 / math.pi
        humps = [xh, 2 - xh]
        zeros = [xz, 2 - xz]
    else:
        a1 = (1 + 3 * v + 2 * math.sqrt(2 * v * (v + 1))) / 16
        a2 = (1 - v) / 4
        a3 = 1 - 2 * (a1 + a2)
        amps = [a1, a2, a3, a2, a1]
        taus = [0.5, 1.0, 1.5, 2.0]
        xh = math.acos(-a2 / (4 * a1)) / math.pi
        humps = [xh, 2 - xh]
        # zeros of 4 a1 c^2 + 2 a2 c + a3 - 2 a1 with c = cos(pi r)
        disc = math.sqrt(4 * a2 * a2 - 16 * a1 * (a3 - 2 * a1))
        cs = sorted([(-2 * a2 - disc) / (8 * a1), (-2 * a2 + disc) / (8 * a1)])
        xs = sorted(math.acos(c) / math.pi for c in cs)
        zeros = [xs[0], xs[1], 2 - xs[1], 2 - xs[0]]
    return np.array(amps + taus + humps + zeros, dtype=float)


def _ei_unpack(x: np.ndarray, n: int, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                        np.ndarray]:
    amps = x[:n]
    taus = np.concatenate([[0.0], x[n:2 * n - 1]])
    r_h = x[2 * n - 1:2 * n - 1 + h]
    r_z = x[2 * n - 1 + h:]
    return amps, taus, r_h, r_z


def _ei_z(amps: np.ndarray, taus: np.ndarray, r: np.ndarray,
          beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Z(r) and dZ/dr in nondimensional form (tau in design damped periods)."""
    c = _TWO_PI * (beta * (taus - taus[-1]) + 1j * taus)
    e = np.exp(np.outer(r, c))
    return e @ amps, (e * c) @ amps


def _ei_residual(x: np.ndarray, kind: str, beta: float, vtol: float) -> np.ndarray:
    n, centre_hump, h, _ = _EI_SPEC[kind]
    amps, taus, r_h, r_z = _ei_unpack(x, n, h)
    with np.errstate(over="ignore", invalid="ignore"):
        eqs = [amps.sum() - 1.0]
        z1, dz1 = _ei_z(amps, taus, np.array([1.0]), beta)
        if centre_hump:
            eqs += [(abs(z1[0]) ** 2 - vtol**2) / vtol, 2 * np.real(np.conj(z1[0]) * dz1[0]) / vtol]
        else:
            eqs += [z1[0].real, z1[0].imag]
        if h:
            zh, dzh = _ei_z(amps, taus, r_h, beta)
            eqs += list((np.abs(zh) ** 2 - vtol**2) / vtol)
            eqs += list(2 * np.real(np.conj(zh) * dzh) / vtol)
        zz, _ = _ei_z(amps, taus, r_z, beta)
        eqs += list(zz.real) + list(zz.imag)
        out = np.array(eqs, dtype=float)
    return np.where(np.isfinite(out), out, 1e6)


def _ei_valid(x: np.ndarray, kind: str) -> bool:
    n, _, h, _ = _EI_SPEC[kind]
    amps, taus, r_h, r_z = _ei_unpack(x, n, h)
    return bool(np.all(amps > 0) and np.all(np.diff(taus) > 1e-6) and np.all(r_z > 0)
                and np.all(r_h > 0) and np.max(r_z) < _EI_R_MAX)


def _ei_solve_at(x0: np.ndarray, kind: str, beta: float, vtol: float) -> np.ndarray | None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sol = root(_ei_residual, x0, args=(kind, beta, vtol), method="hybr",
                   options={"xtol": 1e-14, "maxfev": 40 * (x0.size + 1)})
    if not np.all(np.isfinite(sol.x)):
        return None
    if np.max(np.abs(_ei_residual(sol.x, kind, beta, vtol))) > 1e-10:
        return None
    return sol.x if _ei_valid(sol.x, kind) else None


#: How many ``(kind, vtol)`` solution branches :func:`_ei_branch` keeps (least recently used
#: dropped first). A design program uses one or two tolerances; 32 leaves ample room.
EI_BRANCHES_CACHED = 32
#: Most solved points kept on one branch; beyond it the oldest (after the undamped root) are
#: dropped. Each point costs ~0.2 kB, a new damping ratio adds a handful.
EI_BRANCH_POINTS = 256


class _Branch:
    """Solved points ``(beta, x)`` of one EI-family branch, the undamped solution first.

    Appending and the nearest-point search take a lock, so threads designing shapers of the same
    kind and tolerance share the branch safely.
    """

    def __init__(self, x0: np.ndarray) -> None:
        self._points: list[tuple[float, np.ndarray]] = [(0.0, x0)]
        self.lock = threading.Lock()

    def nearest(self, beta: float) -> tuple[float, np.ndarray]:
        for b, x in self._points:
            if b == beta:
                return b, x
        return min(self._points, key=lambda p: abs(p[0] - beta))

    def add(self, beta: float, x: np.ndarray) -> None:
        self._points.append((beta, x))
        if len(self._points) > EI_BRANCH_POINTS:
            del self._points[1]  # the undamped root stays: every continuation can restart there


@functools.lru_cache(maxsize=EI_BRANCHES_CACHED)
def _ei_branch(kind: str, vtol: float) -> _Branch:
    """The cached solution branch of ``kind`` at ``vtol``, started at the undamped closed form."""
    x0 = _ei_solve_at(_ei_closed_form(kind, vtol), kind, 0.0, vtol)
    if x0 is None:  # pragma: no cover - the closed forms are exact
        raise SolverError(f"could not polish the undamped {kind!r} closed form (vtol={vtol})")
    return _Branch(x0)


def _ei_design(kind: str, zeta: float, vtol: float) -> np.ndarray:
    r"""Solve the EI-family conditions at damping ``zeta``; returns the solution vector.

    Continues from the nearest solved point of the cached branch in steps of
    :math:`\beta = \zeta/\sqrt{1-\zeta^2}` (0.05, grown 1.5x on success up to 0.5, halved on
    failure); a step is accepted only if the solution moves by at most 5 % of its largest entry.
    """
    beta = zeta / math.sqrt(1.0 - zeta * zeta)
    branch = _ei_branch(kind, vtol)
    with branch.lock:
        b, x = branch.nearest(beta)
        direction = 1.0 if beta > b else -1.0
        step = 0.05
        while b != beta:
            bn = b + direction * min(step, abs(beta - b))
            xn = _ei_solve_at(x, kind, bn, vtol)
            # accept only small moves along the branch (Newton near a fold can jump elsewhere)
            if xn is not None and np.max(np.abs(xn - x)) <= 0.05 * max(1.0, float(np.max(x))):
                b, x = bn, xn
                branch.add(b, x)
                step = min(step * 1.5, 0.5)
                continue
            step /= 2.0
            if step < 1e-5:
                raise _branch_end_error(kind, zeta, vtol, b, x, direction)
    return x


def _branch_end_error(kind: str, zeta: float, vtol: float, b: float, x: np.ndarray,
                      direction: float) -> Exception:
    """The error for a continuation that cannot reach ``zeta`` from ``b`` (last point ``x``)."""
    zeta_last = b / math.sqrt(1.0 + b * b)
    n, _, h, _ = _EI_SPEC[kind]
    r_z = _ei_unpack(x, n, h)[3]
    if direction > 0:
        why = ("its highest zero-vibration frequency runs off to infinity"
               if np.max(r_z) > 20.0 else "the solution branch folds back")
        return ParameterError(
            f"zeta={zeta!r} is too large for an {kind!r} shaper with vtol={vtol!r}: the "
            f"exact solution of the EI conditions stops existing near zeta="
            f"{zeta_last:.4f} ({why}). Admissible: 0 <= zeta < {zeta_last:.4f} for "
            f"this kind and vtol; use 'zvd'/'zvdd', a smaller vtol or 'si' with a band "
            f"for more heavily damped modes"
        )
    return SolverError(  # pragma: no cover - the cached branch is smooth below
        f"continuation of the {kind!r} design in damping stalled at zeta="
        f"{zeta_last:.6f} (target zeta={zeta!r}, vtol={vtol!r})"
    )


def _ei_shaper_arrays(kind: str, omega: float, zeta: float,
                      vtol: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    x = _ei_design(kind, zeta, vtol)
    n, centre_hump, h, _ = _EI_SPEC[kind]
    amps, taus, r_h, r_z = _ei_unpack(x, n, h)
    td = _TWO_PI / (omega * math.sqrt(1.0 - zeta * zeta))
    humps = sorted(list(r_h * omega) + ([omega] if centre_hump else []))
    zeros = sorted(list(r_z * omega) + ([] if centre_hump else [omega]))
    info = {"hump_frequencies": tuple(humps), "zero_frequencies": tuple(zeros),
            "solution": "exact numerical (scipy.optimize.root, continuation in zeta)"}
    return taus * td, amps / amps.sum(), info


def _ei_singhose_fit(zeta: float, vtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Singhose's curve fit for the damped EI shaper (times in damped periods T_d).

    Used only as a cross-check (tests); valid for roughly 0 <= zeta <= 0.3, vtol <= 0.15.
    See Singhose (2009), Table 1.
    """
    z, v = zeta, vtol
    a1 = 0.24968 + 0.24962 * v + 0.80008 * z + 1.23328 * v * z + 0.49599 * z * z \
        + 3.17316 * v * z * z
    a3 = 0.25149 + 0.21474 * v - 0.83249 * z + 1.41498 * v * z + 0.85181 * z * z \
        - 4.90094 * v * z * z
    t2 = 0.49990 + 0.46159 * v * z + 4.26169 * v * z * z + 1.75601 * v * z**3 \
        + 8.57843 * v * v * z - 108.644 * v * v * z * z + 336.989 * v * v * z**3
    return np.array([0.0, t2, 1.0]), np.array([a1, 1.0 - a1 - a3, a3])

