r"""The shaper description: :class:`InputShaper`, an immutable impulse sequence, and its analysis.

An input shaper is a sequence of :math:`N` impulses with amplitudes :math:`A_i` [-] at times
:math:`t_i` [s], :math:`0 = t_1 < \dots < t_N`, :math:`\sum_i A_i = 1`. It is applied off-line
to a sampled reference with :meth:`InputShaper.shape`, or on-line as a pre-filter with the
controllers' interface: :meth:`InputShaper.start` returns an immutable
:class:`~flexctrl.controllers.shaping.online.ShaperState` and :meth:`InputShaper.step` returns
the shaped sample with the next state (:mod:`flexctrl.controllers.shaping.online`). The residual
vibration :math:`V(\omega, \zeta)` and the insensitivity band are computed here from the kernel
of :mod:`flexctrl.controllers.shaping.kernel`.
"""

from __future__ import annotations

import math
import types
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.optimize import brentq

from flexctrl.errors import ParameterError

from .kernel import _kernel
from .online import ShaperState, ShaperStep, _start, _step
from .validation import _increasing_pair, _modes, _real

__all__ = ["InputShaper"]


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return types.MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        out = np.array(value, copy=True)
        out.setflags(write=False)
        return out
    return value


@dataclass(frozen=True, eq=False)
class InputShaper:
    r"""An immutable input shaper: impulse times and amplitudes plus how it was designed.

    Parameters
    ----------
    times : array_like, shape (N,)
        Impulse times :math:`t_i` [s], strictly ascending, ``times[0] == 0``.
    amplitudes : array_like, shape (N,)
        Impulse amplitudes :math:`A_i` [-], summing to 1 (within 1e-9). Negative amplitudes
        are allowed for hand-made shapers; every kind designed by :func:`input_shaper` has
        positive ones.
    kind : str, optional
        Kind label, e.g. ``"zvd"`` or ``"zv*ei"`` for a convolution. Default ``"custom"``.
    design : mapping, optional
        Design information: ``"omega"`` (design frequency [rad/s], a float or a tuple for
        several modes), ``"zeta"`` (damping ratio(s)), ``"options"`` (the options used) and
        kind-specific entries (e.g. ``"zero_frequencies"``, ``"hump_frequencies"`` [rad/s]).

    Attributes
    ----------
    duration : float
        :math:`t_N` [s], the delay the shaper adds.

    Notes
    -----
    Arrays are stored read-only copies. Equality is identity (``eq=False``); compare
    ``times``/``amplitudes`` with :func:`numpy.allclose`. See :mod:`flexctrl.controllers.shaping`
    for the residual-vibration formula and references.
    """

    times: np.ndarray
    amplitudes: np.ndarray
    kind: str = "custom"
    design: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.array(self.times, dtype=float, copy=True).ravel()
        a = np.array(self.amplitudes, dtype=float, copy=True).ravel()
        if t.size == 0 or t.size != a.size:
            raise ParameterError(
                f"times and amplitudes must be non-empty 1-D arrays of equal length, got "
                f"{t.size} times and {a.size} amplitudes; pass one time per impulse"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise ParameterError(
                "times and amplitudes must be finite, got non-finite entries; check the design"
            )
        if t[0] != 0.0:
            raise ParameterError(
                f"times[0] must be 0 (the first impulse is applied immediately), got "
                f"{t[0]!r}; subtract times[0] from all times"
            )
        if np.any(np.diff(t) <= 0.0):
            raise ParameterError(
                f"times must be strictly ascending, got {t.tolist()!r}; sort them and merge "
                f"coincident impulses (see convolve)"
            )
        s = float(a.sum())
        if abs(s - 1.0) > 1e-9:
            raise ParameterError(
                f"amplitudes must sum to 1 (unity gain), got sum {s!r}; divide them by their sum"
            )
        t.setflags(write=False)
        a.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "kind", str(self.kind))
        object.__setattr__(self, "design", _freeze(dict(self.design)))

    # ---------------------------------------------------------------- basic properties
    @property
    def duration(self) -> float:
        """Time of the last impulse :math:`t_N` [s] (the delay the shaper adds)."""
        return float(self.times[-1])

    @property
    def n_impulses(self) -> int:
        """Number of impulses :math:`N`."""
        return int(self.times.size)

    def __repr__(self) -> str:
        return (f"InputShaper(kind={self.kind!r}, n_impulses={self.n_impulses}, "
                f"duration={self.duration:.6g} s, times={np.array2string(self.times, precision=6)}, "
                f"amplitudes={np.array2string(self.amplitudes, precision=6)})")

    def _design_modes(self) -> list[tuple[float, float]]:
        if "omega" not in self.design:
            raise ParameterError(
                f"this {self.kind!r} shaper has no design frequency (design['omega'] is "
                f"missing); build it with input_shaper(...) or pass design={{'omega': ..., "
                f"'zeta': ...}}"
            )
        w, z, _ = _modes(self.design["omega"], self.design.get("zeta", 0.0))
        out: list[tuple[float, float]] = []
        for pair in zip(w, z):
            if pair not in out:
                out.append(pair)
        return out

    # ---------------------------------------------------------------- analysis
    def residual_vibration(self, omega: Any, zeta: Any = 0.0) -> np.ndarray | float:
        r"""Percentage residual vibration :math:`V(\omega, \zeta)` as a fraction.

        Parameters
        ----------
        omega : float or array_like
            Natural frequency (frequencies) :math:`\omega \ge 0` [rad/s] of the mode the
            shaped command excites.
        zeta : float or array_like, optional
            Damping ratio(s) :math:`0 \le \zeta < 1` [-], broadcast against ``omega``.
            Default 0 (undamped) whatever the design damping was.

        Returns
        -------
        float or numpy.ndarray
            :math:`V` [-], with the broadcast shape of ``omega`` and ``zeta``; ``0.05`` is
            5 % of the vibration an unshaped unit impulse applied at :math:`t_N` would leave.
            :math:`V(0) = 1` for positive shapers.

        Notes
        -----
        :math:`V = |\sum_i A_i e^{-\zeta\omega(t_N - t_i)} e^{j\omega_d t_i}|`, the formula of
        Singer & Seering (1990) written without overflow.
        """
        w = np.asarray(omega, dtype=float)
        z = np.asarray(zeta, dtype=float)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ParameterError(
                f"omega must be finite frequencies >= 0 in rad/s, got {omega!r}; pass "
                f"non-negative finite values"
            )
        if not np.all(np.isfinite(z)) or np.any(z < 0) or np.any(z >= 1):
            raise ParameterError(
                f"zeta must be damping ratios in [0, 1), got {zeta!r}; pass 0 <= zeta < 1"
            )
        w, z = np.broadcast_arrays(w, z)
        v = np.abs(_kernel(self.times, w, z) @ self.amplitudes)
        return float(v) if v.ndim == 0 else v

    def insensitivity(self, vtol: float = 0.05, *, omega_range: Any = None) -> float | np.ndarray:
        r"""Width of the frequency band with :math:`V \le` ``vtol``, as a fraction of the design frequency.

        For each design mode :math:`(\omega_m, \zeta_m)` the connected band
        :math:`[\omega_{lo}, \omega_{hi}] \ni \omega_m` on which
        :math:`V(\omega, \zeta_m) \le V_{tol}` is located on a dense grid (20001 points) and its
        edges refined with Brent's method; the result is
        :math:`(\omega_{hi} - \omega_{lo})/\omega_m`.

        Parameters
        ----------
        vtol : float, optional
            Vibration tolerance :math:`V_{tol}` (fraction, default 0.05 = 5 %), in (0, 1).
        omega_range : tuple of float, optional
            ``(omega_min, omega_max)`` [rad/s] to search; the band is clipped to it. Default
            ``(0, 10*omega_m)`` per mode. If the band reaches ``omega_max`` a
            :class:`UserWarning` says so (heavily damped shapers can keep :math:`V \le V_{tol}`
            up to infinite frequency).

        Returns
        -------
        float or numpy.ndarray
            The width :math:`I` [-] (a float for one design mode, an array of shape
            ``(n_modes,)`` otherwise); 0 if :math:`V(\omega_m) > V_{tol}` (e.g. an EI shaper
            asked for a tolerance below its design ``vtol``). Humps touching :math:`V_{tol}`
            exactly (EI family) count as inside (relative tolerance 1e-9).
        """
        vt = _real("vtol", vtol)
        if not 0.0 < vt < 1.0:
            raise ParameterError(
                f"vtol must be in (0, 1) (fraction of unshaped vibration), got {vt!r}; pass e.g. 0.05"
            )
        rng = None
        if omega_range is not None:
            rng = _increasing_pair("omega_range", omega_range, "rad/s", "(0.0, 20.0)")
        widths = []
        for wm, zm in self._design_modes():
            lo, hi = rng if rng is not None else (0.0, 10.0 * wm)
            if not lo <= wm <= hi:
                raise ParameterError(
                    f"omega_range={omega_range!r} does not contain the design frequency "
                    f"{wm!r} rad/s; widen it"
                )
            widths.append(self._band_width(wm, zm, vt, lo, hi))
        return widths[0] if len(widths) == 1 else np.array(widths)

    def _band_edges(self, wm: float, zm: float, vtol: float, lo: float,
                    hi: float) -> tuple[float, float] | None:
        """Edges [rad/s] of the connected band around ``wm`` with V <= vtol (None if empty)."""
        grid = np.unique(np.concatenate([np.linspace(lo, hi, 20001), [wm]]))
        v = np.abs(_kernel(self.times, grid, np.full_like(grid, zm)) @ self.amplitudes)
        thresh = vtol * (1.0 + 1e-9)
        ok = v <= thresh
        k = int(np.searchsorted(grid, wm))
        if not ok[k]:
            return None

        def f(x: float) -> float:
            return float(np.abs(_kernel(self.times, np.array(x), np.array(zm)) @ self.amplitudes)) - thresh

        i = k
        while i > 0 and ok[i - 1]:
            i -= 1
        j = k
        while j < grid.size - 1 and ok[j + 1]:
            j += 1
        w_lo = grid[0] if i == 0 else brentq(f, grid[i - 1], grid[i], xtol=1e-14 * wm)
        if j == grid.size - 1:
            w_hi = grid[-1]
            warnings.warn(
                f"the band with V <= {vtol} around {wm:.6g} rad/s reaches the end of the "
                f"searched range ({hi:.6g} rad/s); the width is clipped - pass a larger "
                f"omega_range",
                UserWarning, stacklevel=4)
        else:
            w_hi = brentq(f, grid[j], grid[j + 1], xtol=1e-14 * wm)
        return float(w_lo), float(w_hi)

    def _band_width(self, wm: float, zm: float, vtol: float, lo: float, hi: float) -> float:
        edges = self._band_edges(wm, zm, vtol, lo, hi)
        return 0.0 if edges is None else (edges[1] - edges[0]) / wm

    # ---------------------------------------------------------------- applying the shaper
    def shape(self, t: Any, r: Any, *, r0: Any = None) -> np.ndarray:
        r"""Apply the shaper to a sampled reference: :math:`y(t_k) = \sum_i A_i r(t_k - t_i)`.

        Parameters
        ----------
        t : array_like, shape (n,)
            Sample times [s], strictly increasing (need not be uniform).
        r : array_like, shape (n,) or (n, ...)
            Reference samples, time along axis 0 (several channels allowed).
        r0 : float or array_like, optional
            Value of the reference before ``t[0]`` (the rest value); default ``r[0]``.

        Returns
        -------
        numpy.ndarray
            Shaped reference, same shape as ``r``.

        Notes
        -----
        Between samples :math:`r` is interpolated linearly; before ``t[0]`` it equals ``r0``
        (a jump to ``r[0]`` at ``t[0]``). On a uniform grid impulse delays that are integer
        multiples of the sample period (to 1e-6 of it) are applied as exact index shifts.
        """
        tt = np.asarray(t, dtype=float)
        rr = np.asarray(r, dtype=float)
        if tt.ndim != 1 or tt.size == 0:
            raise ParameterError(
                f"t must be a non-empty 1-D array of sample times in s, got shape {tt.shape}; "
                f"pass a vector"
            )
        if rr.ndim == 0 or rr.shape[0] != tt.size:
            raise ParameterError(
                f"r must have the samples along axis 0 with len(r) == len(t) == {tt.size}, got "
                f"shape {rr.shape}; pass one reference sample per time"
            )
        if not (np.all(np.isfinite(tt)) and np.all(np.isfinite(rr))):
            raise ParameterError("t and r must be finite; remove NaN/inf samples")
        dt = np.diff(tt)
        if np.any(dt <= 0):
            raise ParameterError(
                "t must be strictly increasing; sort the samples and drop duplicates"
            )
        init = rr[0] if r0 is None else np.broadcast_to(np.asarray(r0, dtype=float), rr.shape[1:])
        if not np.all(np.isfinite(init)):
            raise ParameterError(f"r0 must be finite, got {r0!r}")
        uniform = tt.size > 1 and np.all(np.abs(dt - dt.mean()) <= 1e-9 * dt.mean())
        h = float(dt.mean()) if tt.size > 1 else 0.0
        out = np.zeros_like(rr)
        for ti, ai in zip(self.times, self.amplitudes):
            if ti == 0.0:
                out += ai * rr
                continue
            s = ti / h if uniform else math.nan
            if uniform and abs(s - round(s)) <= 1e-6:
                m = int(round(s))
                shifted = np.empty_like(rr)
                if m >= tt.size:
                    shifted[...] = init
                else:
                    shifted[:m] = init
                    shifted[m:] = rr[: tt.size - m]
            else:
                shifted = _interp_rows(tt - ti, tt, rr, init)
            out += ai * shifted
        return out

    def start(self, r0: Any = None) -> ShaperState:
        """Start running the shaper on-line (a pre-filter with the controllers' interface).

        Parameters
        ----------
        r0 : float or array_like, optional
            Reference value before the first sample (the rest value); default: the first
            sample's value.

        Returns
        -------
        ShaperState
            The immutable initial state (an empty sample buffer); pass it to :meth:`step`.
        """
        return _start(r0)

    def step(self, state: ShaperState, t: float, r: Any) -> ShaperStep:
        r"""Shape the reference sample ``r`` taken at time ``t`` [s]; pure given ``state``.

        Parameters
        ----------
        state : ShaperState
            The state returned by :meth:`start` or by the previous step (it is not modified, so
            one state can be stepped along several branches).
        t : float
            Sample time [s], strictly greater than the previous sample's. The shaper has no
            sample period of its own, so the time is passed with each sample (samples need not
            be uniform).
        r : float or array_like
            Reference value(s) at ``t``, the same shape at every step.

        Returns
        -------
        ShaperStep
            ``r``: :math:`y(t) = \sum_i A_i r(t - t_i)` with :math:`r` linear between samples and
            ``r0`` before the first one (a float for scalar samples); ``state``: the next state.
            Feeding a signal's samples one by one reproduces :meth:`shape` on them.
        """
        return _step(self.times, self.amplitudes, state, t, r)


def _interp_rows(tau: np.ndarray, t: np.ndarray, r: np.ndarray, init: np.ndarray) -> np.ndarray:
    """Linear interpolation of r(t) (axis 0) at ``tau`` <= ``t[-1]``; ``init`` before ``t[0]``."""
    out = np.empty((tau.size,) + r.shape[1:])
    before = tau < t[0]
    out[before] = init
    if not np.all(before):  # then some t_j - t_i >= t[0], so t has at least two samples
        out[~before] = make_interp_spline(t, r, k=1, axis=0)(tau[~before])
    return out
