r"""Input shapers: impulse sequences that cancel the residual vibration of lightly damped modes.

An input shaper is a sequence of :math:`N` impulses with amplitudes :math:`A_i` [-] at times
:math:`t_i` [s], :math:`0 = t_1 < t_2 < \dots < t_N`, :math:`\sum_i A_i = 1`. Convolving a
reference :math:`r(t)` with it gives the shaped reference

.. math:: y(t) = \sum_{i=1}^{N} A_i \, r(t - t_i),

which has the same final value as :math:`r` and reaches it :math:`t_N` seconds later. For a mode
of natural frequency :math:`\omega` [rad/s] and damping ratio :math:`\zeta` [-] the *percentage
residual vibration* (Singer & Seering 1990) is

.. math::

    V(\omega, \zeta) = e^{-\zeta\omega t_N}
        \sqrt{\Big(\sum_i A_i e^{\zeta\omega t_i}\cos\omega_d t_i\Big)^2
            + \Big(\sum_i A_i e^{\zeta\omega t_i}\sin\omega_d t_i\Big)^2},
    \qquad \omega_d = \omega\sqrt{1-\zeta^2},

the amplitude of the vibration left after the last impulse, as a fraction of the amplitude a
single unit impulse applied at :math:`t_N` would leave (``0.05`` means 5 %).

Kinds (:func:`input_shaper`)
----------------------------
``"zv"``, ``"zvd"``, ``"zvdd"``
    Zero vibration (and zero first / second derivative of :math:`V` with respect to
    :math:`\omega`) at the design mode. Closed form (Singer & Seering 1990): with
    :math:`K = \exp(-\zeta\pi/\sqrt{1-\zeta^2})` the amplitudes are the binomial coefficients of
    :math:`(1 + K)^n` normalised to sum 1 and the impulses are half a damped period
    :math:`T_d/2 = \pi/\omega_d` apart (:math:`n = 1, 2, 3`).
``"ei"``, ``"ei2"``, ``"ei3"``
    Extra-insensitive shapers with one, two or three humps (Singhose, Seering & Singer 1994;
    Singhose, Porter, Tuttle & Singer 1997). The residual vibration is allowed to rise to the
    tolerance ``vtol`` (default 0.05) at the humps, which buys zero vibration at frequencies
    on either side and a much wider band with :math:`V \le` ``vtol``:

    * ``"ei"`` (3 impulses): :math:`V(\omega) = V_{tol}` and :math:`dV/d\omega = 0` at the
      design frequency, :math:`V = 0` at one frequency below and one above it.
    * ``"ei2"`` (4 impulses): :math:`V = 0` at the design frequency, two humps
      (:math:`V = V_{tol}`, :math:`dV/d\omega = 0`) around it and two more zeros outside them.
    * ``"ei3"`` (5 impulses): a hump at the design frequency, two side humps and four zeros.

    All three are **solved numerically and exactly** for these conditions (a square nonlinear
    system in the amplitudes, times, hump and zero frequencies, solved with
    :func:`scipy.optimize.root` by continuation in the damping ratio starting from the undamped
    closed forms, which satisfy the conditions exactly: EI ``A = [(1+V)/4, (1-V)/2, (1+V)/4]``;
    two- and three-hump EI from Singhose et al. 1997). Singhose's published curve fit for the
    damped EI shaper is *not* used for the design; it agrees with the exact solution to
    about 3e-3 in the amplitudes and 2.5e-2 T_d in the times for :math:`\zeta \le 0.3`
    (the fit fixes :math:`t_3 = T_d` and does not put the hump maximum exactly at the design
    frequency). With damping an EI-family design only exists up to a damping ratio that
    depends on the kind and ``vtol`` (for ``vtol=0.05`` about 0.686 for ``"ei"``, 0.445 for
    ``"ei2"``, 0.276 for ``"ei3"``; smaller for larger ``vtol``): the solution branch either
    sends its highest zero-vibration frequency to infinity (EI, two-hump EI) or folds back
    (three-hump EI). Beyond it :func:`input_shaper` raises
    :class:`~flexctrl.errors.ParameterError` stating the admissible range.
``"si"``
    Specified insensitivity (Singhose, Seering & Singer 1996): the shortest shaper with
    non-negative amplitudes whose residual vibration stays :math:`\le` ``vtol`` over a given
    band. Designed numerically: feasibility linear programs in the amplitudes on a uniform
    time grid (1/16 of the shortest damped period; the disc :math:`|Z| \le V_{tol}` replaced by
    an inscribed 24-gon on a frequency grid, plus any violated points of a 6001-point check
    grid per band), the shortest feasible grid found by bisection; adjacent impulses are then
    merged and times and amplitudes polished as continuous variables with SLSQP (minimum
    duration subject to :math:`V \le V_{tol}` on an exchange set of frequencies), kept only if it
    verifies on the check grid. The result is a local optimum of duration (verified not longer
    than the EI-family shaper covering the same band in the tests) with few impulses; typical
    designs take 0.2-2 s, very wide bands (insensitivity > 1.2) up to ~15 s. Designs are cached
    per (nondimensional band, damping, ``vtol``).

Several modes
-------------
``omega`` may be a sequence of modal frequencies (``zeta`` a scalar or a sequence of the same
length). ``method="convolve"`` (default) convolves single-mode shapers; ``method="simultaneous"``
designs one shaper for all modes at once: for ``"zv"``/``"zvd"``/``"zvdd"`` the shortest
non-negative shaper satisfying the zero-vibration (and derivative) constraints of every mode
jointly (Singhose, Crain & Seering 1997); for the EI kinds and ``"si"`` the shortest shaper
with :math:`V \le V_{tol}` on every mode's band (for EI kinds the band of the single-mode shaper
of that kind). It is typically shorter than the convolution.

The shaper object is an immutable description (:class:`InputShaper`); running a shaper on-line
uses an explicit state object (:meth:`InputShaper.start` returns a :class:`ShaperState`).

References
----------
.. [1] N. C. Singer and W. P. Seering, "Preshaping command inputs to reduce system vibration",
   ASME J. Dyn. Sys., Meas., Control 112(1):76-82, 1990.
.. [2] W. Singhose, W. Seering and N. Singer, "Residual vibration reduction using vector
   diagrams to generate shaping inputs", ASME J. Mech. Design 116(2):654-659, 1994.
.. [3] W. Singhose, W. Seering and N. Singer, "Input shaping for vibration reduction with
   specified insensitivity to modeling errors", Japan-USA Symp. on Flexible Automation, 1996.
.. [4] W. Singhose, L. Porter, T. Tuttle and N. Singer, "Vibration reduction using multi-hump
   input shapers", ASME J. Dyn. Sys., Meas., Control 119(2):320-326, 1997.
.. [5] W. Singhose, E. Crain and W. Seering, "Convolved and simultaneous two-mode input
   shapers", IEE Proc. Control Theory Appl. 144(6):515-520, 1997.
.. [6] W. Singhose, "Command shaping for flexible systems: a review of the first 50 years",
   Int. J. Precision Engineering and Manufacturing 10(4):153-168, 2009.
"""

from __future__ import annotations

import bisect
import difflib
import math
import types
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import brentq, linprog, minimize, root

from flexctrl.errors import ParameterError, SolverError

__all__ = [
    "KINDS",
    "InputShaper",
    "ShaperState",
    "input_shaper",
    "convolve",
]

#: The shaper kinds understood by :func:`input_shaper`.
KINDS: tuple[str, ...] = ("zv", "zvd", "zvdd", "ei", "ei2", "ei3", "si")

_METHODS = ("convolve", "simultaneous")
_VALID_OPTIONS: dict[str, tuple[str, ...]] = {
    "zv": ("method",),
    "zvd": ("method",),
    "zvdd": ("method",),
    "ei": ("vtol", "method"),
    "ei2": ("vtol", "method"),
    "ei3": ("vtol", "method"),
    "si": ("vtol", "band", "insensitivity", "method"),
}
_ZV_ORDER = {"zv": 0, "zvd": 1, "zvdd": 2}
_DEFAULT_VTOL = 0.05
_VTOL_MAX = 0.5
_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------
def _real(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name} must be a real number, got {value!r} of type {type(value).__name__}; "
            f"pass a float"
        ) from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {v!r}; pass a finite float")
    return v


def _check_omega(value: Any, name: str = "omega") -> float:
    v = _real(name, value)
    if not v > 0.0:
        raise ParameterError(
            f"{name} must be a natural frequency > 0 in rad/s, got {v!r}; pass a positive "
            f"frequency (2*pi*f for f in Hz)"
        )
    return v


def _check_zeta(value: Any, name: str = "zeta") -> float:
    v = _real(name, value)
    if not 0.0 <= v < 1.0:
        raise ParameterError(
            f"{name} must be a damping ratio in [0, 1), got {v!r}; input shaping needs an "
            f"underdamped (oscillatory) mode - pass 0 <= {name} < 1"
        )
    return v


def _check_vtol(value: Any, name: str = "vtol") -> float:
    v = _real(name, value)
    if not 0.0 < v <= _VTOL_MAX:
        raise ParameterError(
            f"{name} must be a residual-vibration tolerance in (0, {_VTOL_MAX}] as a fraction "
            f"of the unshaped vibration (0.05 = 5 %), got {v!r}; pass e.g. {name}=0.05"
        )
    return v


def _modes(omega: Any, zeta: Any) -> tuple[list[float], list[float], bool]:
    """Return (omegas, zetas, is_multi) after validating scalar or sequence input."""
    if np.ndim(omega) == 0:
        w = [_check_omega(omega)]
        multi = False
    else:
        arr = list(np.asarray(omega, dtype=object).ravel())
        if len(arr) == 0:
            raise ParameterError(
                "omega must be a frequency > 0 in rad/s or a non-empty sequence of them, got an "
                "empty sequence; pass at least one modal frequency"
            )
        w = [_check_omega(x, f"omega[{i}]") for i, x in enumerate(arr)]
        multi = True
    if np.ndim(zeta) == 0:
        z = [_check_zeta(zeta)] * len(w)
    else:
        zarr = list(np.asarray(zeta, dtype=object).ravel())
        if len(zarr) != len(w):
            raise ParameterError(
                f"zeta must be a scalar or have one damping ratio per mode: omega has {len(w)} "
                f"entries, zeta has {len(zarr)}; pass a scalar or {len(w)} values"
            )
        z = [_check_zeta(x, f"zeta[{i}]") for i, x in enumerate(zarr)]
        multi = multi or len(w) > 1
    return w, z, multi


def _scalar_or_tuple(values: Sequence[float], multi: bool) -> float | tuple[float, ...]:
    return tuple(float(v) for v in values) if multi else float(values[0])


# --------------------------------------------------------------------------------------------
# residual vibration kernel
# --------------------------------------------------------------------------------------------
def _complex_vibration(amplitudes: np.ndarray, times: np.ndarray, omega: np.ndarray,
                       zeta: np.ndarray) -> np.ndarray:
    r"""Return :math:`\sum_i A_i e^{\zeta\omega(t_i - t_N)} e^{j\omega_d t_i}` (complex).

    Broadcasts ``omega`` and ``zeta``; the result has their broadcast shape. The exponentials
    are at most 1, so nothing overflows.
    """
    w = omega[..., None]
    z = zeta[..., None]
    decay = np.exp(z * w * (times - times[-1]))
    phase = w * np.sqrt(1.0 - z * z) * times
    return (decay * np.exp(1j * phase)) @ amplitudes


# --------------------------------------------------------------------------------------------
# the shaper description and its running state
# --------------------------------------------------------------------------------------------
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
    ``times``/``amplitudes`` with :func:`numpy.allclose`. See the module docstring for the
    residual-vibration formula and references.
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
        v = np.abs(_complex_vibration(self.amplitudes, self.times, w, z))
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
            try:
                lo, hi = (float(x) for x in omega_range)
            except (TypeError, ValueError):
                raise ParameterError(
                    f"omega_range must be a pair (omega_min, omega_max) in rad/s, got "
                    f"{omega_range!r}; pass e.g. (0.0, 20.0)"
                ) from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
                raise ParameterError(
                    f"omega_range must satisfy 0 <= omega_min < omega_max < inf, got "
                    f"{omega_range!r}; pass an increasing pair of frequencies in rad/s"
                )
            rng = (lo, hi)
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
        v = np.abs(_complex_vibration(self.amplitudes, self.times, grid,
                                      np.full_like(grid, zm)))
        thresh = vtol * (1.0 + 1e-9)
        ok = v <= thresh
        k = int(np.searchsorted(grid, wm))
        if not ok[k]:
            return None

        def f(x: float) -> float:
            return float(np.abs(_complex_vibration(self.amplitudes, self.times,
                                                   np.array(x), np.array(zm)))) - thresh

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

    def start(self, r0: Any = None) -> "ShaperState":
        """Start running the shaper on-line.

        Parameters
        ----------
        r0 : float or array_like, optional
            Reference value before the first sample (the rest value); default: the first
            sample's value.

        Returns
        -------
        ShaperState
            A fresh running state; feed it samples with :meth:`ShaperState.step`.
        """
        return ShaperState(self, r0)


def _interp_rows(tau: np.ndarray, t: np.ndarray, r: np.ndarray, init: np.ndarray) -> np.ndarray:
    """Linear interpolation of r(t) (axis 0) at ``tau``; ``init`` before ``t[0]``."""
    out = np.empty((tau.size,) + r.shape[1:])
    before = tau < t[0]
    out[before] = init
    idx = np.clip(np.searchsorted(t, tau, side="right") - 1, 0, t.size - 1)
    nxt = np.minimum(idx + 1, t.size - 1)
    span = t[nxt] - t[idx]
    w = np.where(span > 0, (tau - t[idx]) / np.where(span > 0, span, 1.0), 0.0)
    w = w.reshape((-1,) + (1,) * (r.ndim - 1))
    vals = r[idx] * (1.0 - w) + r[nxt] * w
    out[~before] = vals[~before]
    return out


class ShaperState:
    r"""Running state of an :class:`InputShaper` for real-time use.

    Holds the buffer of past reference samples :math:`(t_k, r_k)` needed to evaluate
    :math:`y(t) = \sum_i A_i r(t - t_i)` (the last :math:`t_N` seconds plus one sample); the
    shaper itself stays immutable. Feeding the samples of a signal one by one reproduces
    :meth:`InputShaper.shape` on the same samples.

    Parameters
    ----------
    shaper : InputShaper
        The shaper to run.
    r0 : float or array_like, optional
        Reference value before the first sample; default the first sample's value.
    """

    def __init__(self, shaper: InputShaper, r0: Any = None) -> None:
        if not isinstance(shaper, InputShaper):
            raise ParameterError(
                f"shaper must be an InputShaper, got {type(shaper).__name__}; build one with "
                f"input_shaper(...)"
            )
        self.shaper = shaper
        self._r0 = None if r0 is None else np.asarray(r0, dtype=float)
        if self._r0 is not None and not np.all(np.isfinite(self._r0)):
            raise ParameterError(f"r0 must be finite, got {r0!r}")
        self._t: list[float] = []
        self._r: list[np.ndarray] = []
        self._t_first: float | None = None

    @property
    def time(self) -> float | None:
        """Time [s] of the last sample fed, or None before the first."""
        return self._t[-1] if self._t else None

    def _value_at(self, tau: float) -> np.ndarray:
        if tau < self._t_first:  # type: ignore[operator]
            return self._r0  # type: ignore[return-value]
        k = bisect.bisect_right(self._t, tau) - 1
        if k >= len(self._t) - 1:
            return self._r[-1]
        t0, t1 = self._t[k], self._t[k + 1]
        w = (tau - t0) / (t1 - t0)
        return self._r[k] * (1.0 - w) + self._r[k + 1] * w

    def step(self, t: float, r: Any) -> float | np.ndarray:
        """Feed the reference sample ``r`` taken at time ``t`` [s]; return the shaped value.

        Parameters
        ----------
        t : float
            Sample time [s], strictly greater than the previous one.
        r : float or array_like
            Reference value(s) at ``t``.

        Returns
        -------
        float or numpy.ndarray
            :math:`y(t) = \\sum_i A_i r(t - t_i)` with :math:`r` linear between samples and
            ``r0`` before the first one.
        """
        tk = _real("t", t)
        rk = np.asarray(r, dtype=float)
        if not np.all(np.isfinite(rk)):
            raise ParameterError(f"r must be finite, got {r!r}")
        if self._t and tk <= self._t[-1]:
            raise ParameterError(
                f"t must increase from step to step: got t={tk!r} after t={self._t[-1]!r}; "
                f"feed samples in time order (or start a new state with shaper.start())"
            )
        if self._t_first is None:
            self._t_first = tk
            if self._r0 is None:
                self._r0 = rk.copy()
        self._t.append(tk)
        self._r.append(rk)
        y = sum(a * self._value_at(tk - ti)
                for ti, a in zip(self.shaper.times, self.shaper.amplitudes))
        # keep the last sample at or before t - duration and everything after it
        horizon = tk - self.shaper.duration
        k = bisect.bisect_right(self._t, horizon) - 1
        if k > 64:
            del self._t[:k]
            del self._r[:k]
        y = np.asarray(y, dtype=float)
        return float(y) if y.ndim == 0 else y


# --------------------------------------------------------------------------------------------
# convolution
# --------------------------------------------------------------------------------------------
def convolve(a: InputShaper, b: InputShaper) -> InputShaper:
    r"""Convolve two shapers (apply one after the other), merging coincident impulses.

    Parameters
    ----------
    a, b : InputShaper
        The shapers.

    Returns
    -------
    InputShaper
        Impulses :math:`A_i B_j` at :math:`t_i + s_j`; impulses closer than
        :math:`10^{-9}` of the total duration are merged (amplitudes summed, time averaged
        with the amplitudes as weights) and exact zeros dropped. Its residual vibration is
        the product :math:`V_a(\omega,\zeta) V_b(\omega,\zeta)`, so it suppresses every mode
        either factor suppresses. ``kind`` is ``"<a.kind>*<b.kind>"``; ``design`` lists the
        design modes of both factors.
    """
    for name, s in (("a", a), ("b", b)):
        if not isinstance(s, InputShaper):
            raise ParameterError(
                f"{name} must be an InputShaper, got {type(s).__name__}; build one with "
                f"input_shaper(...)"
            )
    t, amp = _convolve_arrays(a.times, a.amplitudes, b.times, b.amplitudes)
    design: dict[str, Any] = {"options": {"method": "convolve"}, "factors": (a.design, b.design)}
    try:
        modes = a._design_modes() + [m for m in b._design_modes() if m not in a._design_modes()]
        design["omega"] = _scalar_or_tuple([m[0] for m in modes], len(modes) > 1)
        design["zeta"] = _scalar_or_tuple([m[1] for m in modes], len(modes) > 1)
    except ParameterError:
        pass
    return InputShaper(t, amp, kind=f"{a.kind}*{b.kind}", design=design)


def _convolve_arrays(ta: np.ndarray, aa: np.ndarray, tb: np.ndarray,
                     ab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = (ta[:, None] + tb[None, :]).ravel()
    amp = (aa[:, None] * ab[None, :]).ravel()
    order = np.argsort(t, kind="stable")
    t, amp = t[order], amp[order]
    tol = 1e-9 * max(float(t[-1]), 1e-300)
    mt: list[float] = []
    ma: list[float] = []
    group_t: list[float] = [t[0]]
    group_a: list[float] = [amp[0]]
    for ti, ai in zip(t[1:], amp[1:]):
        if ti - group_t[-1] <= tol:
            group_t.append(ti)
            group_a.append(ai)
        else:
            mt.append(_merge_time(group_t, group_a))
            ma.append(float(sum(group_a)))
            group_t, group_a = [ti], [ai]
    mt.append(_merge_time(group_t, group_a))
    ma.append(float(sum(group_a)))
    mt_arr, ma_arr = np.array(mt), np.array(ma)
    keep = ma_arr != 0.0
    keep[0] = True
    mt_arr, ma_arr = mt_arr[keep], ma_arr[keep]
    mt_arr[0] = 0.0
    return mt_arr, ma_arr / ma_arr.sum()


def _merge_time(ts: list[float], amps: list[float]) -> float:
    s = sum(amps)
    if len(ts) == 1 or s == 0.0 or any(x < 0 for x in amps):
        return float(ts[0])
    return float(sum(x * y for x, y in zip(ts, amps)) / s)


# --------------------------------------------------------------------------------------------
# ZV / ZVD / ZVDD closed forms
# --------------------------------------------------------------------------------------------
_LN_TINY = math.log(np.finfo(float).tiny)  # ln of the smallest normal double, -708.4


def _zv_zeta_max(kind: str) -> float:
    """Largest damping ratio whose single-mode ``kind`` shaper has only normal-double amplitudes.

    The smallest ZV-family amplitude is (K / (1 + K))^n with K = exp(-zeta pi / sqrt(1 - zeta^2))
    and n = 1, 2, 3 (zv, zvd, zvdd); requiring it >= the smallest normal double gives
    zeta pi / sqrt(1 - zeta^2) <= x = -ln(tiny) / n (ln(1 + K) is negligible there).
    """
    x = -_LN_TINY / (_ZV_ORDER[kind] + 1)
    return x / math.hypot(math.pi, x)


def _check_zv_damping(kind: str, zetas: Sequence[float]) -> None:
    """Refuse damping ratios whose ZV-family amplitudes underflow the double range.

    Near zeta = 1 the trailing impulses' amplitudes K^i/(1 + K)^n fall below 2.2e-308 and then
    to exactly 0 (zeta = 0.999999: K = e^-2221), so the shaper would not be the one designed. A
    mode that damped barely rings: leave it out of the shaped modes instead. For several modes
    (convolved) the amplitudes multiply, so the bound applies to the sum of their logarithms.
    """
    n = _ZV_ORDER[kind] + 1
    log_min = 0.0
    for z in zetas:
        x = z * math.pi / math.sqrt(1.0 - z * z)
        log_min += n * (-x - math.log1p(math.exp(-x)))
    if log_min < _LN_TINY:
        zmax = math.floor(_zv_zeta_max(kind) * 1e6) / 1e6  # rounded down: the stated bound holds
        raise ParameterError(
            f"zeta={_scalar_or_tuple(list(zetas), len(zetas) > 1)!r} is too close to 1 for a {kind!r} shaper: its "
            f"smallest impulse amplitude would be about 10^{log_min / math.log(10):.0f}, below the "
            f"double range (2.2e-308), and the designed shaper would lose impulses. A single "
            f"{kind!r} mode admits 0 <= zeta <= {zmax:.6f}; several convolved modes need the "
            "product of their smallest amplitudes in range. Such a mode barely oscillates: leave it "
            "out of the shaped modes"
        )


def _zv_family(order: int, omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form ZV^(order+1) shaper: binomial amplitudes in K, half-period spacing."""
    n = order + 1
    wd = omega * math.sqrt(1.0 - zeta * zeta)
    big_k = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
    coeffs = np.array([math.comb(n, i) * big_k**i for i in range(n + 1)])
    times = np.arange(n + 1) * (math.pi / wd)
    return times, coeffs / coeffs.sum()


# --------------------------------------------------------------------------------------------
# EI family: exact numerical solution by continuation in the damping
# --------------------------------------------------------------------------------------------
# layout per kind: (impulses, hump at design frequency?, side humps, zero frequencies)
_EI_SPEC: dict[str, tuple[int, bool, int, int]] = {
    "ei": (3, True, 0, 2),
    "ei2": (4, False, 2, 2),
    "ei3": (5, True, 2, 4),
}
_EI_R_MAX = 50.0  # a zero-vibration frequency above 50x the design one means "no design"
_EI_CACHE: dict[tuple[str, float], list[tuple[float, np.ndarray]]] = {}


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


def _ei_design(kind: str, zeta: float, vtol: float) -> np.ndarray:
    """Solve the EI-family conditions at damping ``zeta``; returns the solution vector."""
    beta = zeta / math.sqrt(1.0 - zeta * zeta)
    key = (kind, vtol)
    path = _EI_CACHE.get(key)
    if path is None:
        x0 = _ei_closed_form(kind, vtol)
        x0 = _ei_solve_at(x0, kind, 0.0, vtol)
        if x0 is None:  # pragma: no cover - the closed forms are exact
            raise SolverError(f"could not polish the undamped {kind!r} closed form (vtol={vtol})")
        path = [(0.0, x0)]
        _EI_CACHE[key] = path
    for b, x in path:
        if b == beta:
            return x
    b, x = min(path, key=lambda p: abs(p[0] - beta))
    direction = 1.0 if beta > b else -1.0
    step = 0.05
    while b != beta:
        bn = b + direction * min(step, abs(beta - b))
        xn = _ei_solve_at(x, kind, bn, vtol)
        # accept only small moves along the branch (Newton near a fold can jump elsewhere)
        if xn is not None and np.max(np.abs(xn - x)) <= 0.05 * max(1.0, float(np.max(x))):
            b, x = bn, xn
            path.append((b, x))
            step = min(step * 1.5, 0.5)
            continue
        step /= 2.0
        if step < 1e-5:
            zeta_last = b / math.sqrt(1.0 + b * b)
            n, _, h, _ = _EI_SPEC[kind]
            r_z = _ei_unpack(x, n, h)[3]
            if direction > 0:
                why = ("its highest zero-vibration frequency runs off to infinity"
                       if np.max(r_z) > 20.0 else "the solution branch folds back")
                raise ParameterError(
                    f"zeta={zeta!r} is too large for an {kind!r} shaper with vtol={vtol!r}: the "
                    f"exact solution of the EI conditions stops existing near zeta="
                    f"{zeta_last:.4f} ({why}). Admissible: 0 <= zeta < {zeta_last:.4f} for "
                    f"this kind and vtol; use 'zvd'/'zvdd', a smaller vtol or 'si' with a band "
                    f"for more heavily damped modes"
                )
            raise SolverError(  # pragma: no cover - the cached branch is smooth below
                f"continuation of the {kind!r} design in damping stalled at zeta="
                f"{zeta_last:.6f} (target zeta={zeta!r}, vtol={vtol!r})"
            )
    return x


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


# --------------------------------------------------------------------------------------------
# numerical designs: band-limited (SI, simultaneous EI) and simultaneous zero-vibration
# --------------------------------------------------------------------------------------------
# All numerical designs work in nondimensional time theta = omega_ref * t with modes given by
# r = omega / omega_ref and their damping ratio.
def _kernel(theta: np.ndarray, r: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """E[j, k] = exp(zeta_j r_j (theta_k - theta_N)) exp(i r_j sqrt(1 - zeta_j^2) theta_k)."""
    rr = r[:, None]
    zz = zeta[:, None]
    with np.errstate(over="ignore", under="ignore"):
        return np.exp(zz * rr * (theta - theta[-1])) * np.exp(1j * rr * np.sqrt(1 - zz * zz) * theta)


def _kernel_grad(x: np.ndarray, m: int, r: np.ndarray, zeta: np.ndarray, q: int = 0,
                 scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """G_j = sum_k A_k (theta_k/scale)^q E_jk and dG_j/dx, x = [A (m), delta (m-1)]."""
    amps = x[:m]
    theta = np.concatenate([[0.0], np.cumsum(x[m:])])
    e = _kernel(theta, r, zeta)
    p = (theta / scale) ** q
    g = e @ (amps * p)
    s = (r * (zeta + 1j * np.sqrt(1 - zeta * zeta)))[:, None]
    # d/dtheta_k of the k-th term
    dp = q * theta ** max(q - 1, 0) / scale**q if q > 0 else np.zeros_like(theta)
    dth = e * amps * (dp + p * s)
    dth[:, -1] -= (r * zeta) * g  # the reference time theta_N moves every decay factor
    d_a = e * p
    # theta_k = sum_{l <= k} delta_l  ->  d/d delta_l = sum_{k >= l} d/d theta_k
    d_delta = np.cumsum(dth[:, ::-1], axis=1)[:, ::-1][:, 1:]
    return g, np.hstack([d_a, d_delta])


def _cluster(theta: np.ndarray, amps: np.ndarray, gap: float) -> tuple[np.ndarray, np.ndarray]:
    keep = amps > 1e-9
    theta, amps = theta[keep], amps[keep]
    out_t: list[float] = []
    out_a: list[float] = []
    gt, ga = [theta[0]], [amps[0]]
    for t, a in zip(theta[1:], amps[1:]):
        if t - gt[-1] < gap:
            gt.append(t)
            ga.append(a)
        else:
            out_t.append(float(np.dot(gt, ga) / sum(ga)))
            out_a.append(float(sum(ga)))
            gt, ga = [t], [a]
    out_t.append(float(np.dot(gt, ga) / sum(ga)))
    out_a.append(float(sum(ga)))
    th = np.array(out_t)
    th -= th[0]
    a = np.array(out_a)
    return th, a / a.sum()


def _band_lp(theta: np.ndarray, bands: list[tuple[float, float, float]], vtol: float,
             r_check: np.ndarray, z_check: np.ndarray) -> np.ndarray | None:
    r"""Feasibility LP in the amplitudes on fixed impulse times ``theta`` (ascending, 0 first).

    Constraints: A >= 0, sum A = 1, the last amplitude >= 1e-6 (so the decay reference
    :math:`t_N` is ``theta[-1]``) and :math:`|Z(r)| \le V_{tol}`, with the disc replaced by
    the inscribed regular 24-gon (conservative by at most 0.86 %, removed again by the
    polishing step) on a grid of 16 points per period of the highest harmonic; check
    frequencies where the solution still exceeds ``vtol`` get their 24-gon too and the LP is
    solved again. All constraints are inner approximations, so a returned solution is
    feasible; None means the (slightly conservative) LP is infeasible or not verified within
    20 rounds (the caller then treats the grid as infeasible, which only lengthens it).
    """
    n = theta.size
    per_band = [max(30, int(math.ceil(16 * (hi - lo) * theta[-1] / _TWO_PI)))
                for lo, hi, _ in bands]
    r_grid = np.concatenate([np.linspace(lo, hi, k) for (lo, hi, _), k in zip(bands, per_band)])
    z_grid = np.concatenate([np.full(k, z) for (_, _, z), k in zip(bands, per_band)])
    n_dir = 24
    phis = np.exp(-1j * np.arange(n_dir) * (_TWO_PI / n_dir))
    bound = vtol * math.cos(math.pi / n_dir) * (1.0 - 1e-4)
    e_check = _kernel(theta, r_check, z_check)
    a_ub = np.real(phis[:, None, None] * _kernel(theta, r_grid, z_grid)[None]).reshape(-1, n)
    for _ in range(20):
        res = linprog(np.zeros(n), A_ub=a_ub, b_ub=np.full(a_ub.shape[0], bound),
                      A_eq=np.ones((1, n)), b_eq=[1.0],
                      bounds=[(0.0, None)] * (n - 1) + [(1e-6, None)], method="highs")
        if res.status != 0:
            return None
        amps = np.clip(res.x, 0.0, None)
        amps /= amps.sum()
        mag = np.abs(e_check @ amps)
        if np.max(mag) <= vtol * (1.0 - 1e-6):
            return amps
        over = mag > vtol * (1.0 - 1e-6)
        peak = over & (mag >= np.roll(mag, 1)) & (mag >= np.roll(mag, -1))
        bad = np.nonzero(peak if np.any(peak) else over)[0]
        a_ub = np.vstack([a_ub, np.real(phis[:, None, None] * e_check[bad][None]).reshape(-1, n)])
    return None


def _band_design(bands: list[tuple[float, float, float]],
                 vtol: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Shortest non-negative shaper with V <= vtol on every band (r_lo, r_hi, zeta).

    1. Uniform time grid of 1/16 of the shortest damped period; the shortest feasible grid
       (LP :func:`_band_lp`) is found by doubling and bisection.
    2. Clusters of adjacent impulses are merged (amplitudes re-solved by LP) and SLSQP
       (:func:`_band_polish`) minimises the duration over continuous times and amplitudes.
    3. Only if that fails: the grid is refined 8x around the impulses found, the duration
       bisected as a continuous variable, and the polish repeated.

    Every candidate is verified on a 6001-point grid per band; the shortest verified one is
    kept. Returns nondimensional theta (ascending, theta[0] = 0), amplitudes and info.
    """
    n_fine, n_check = 400, 6001
    r_fine = np.concatenate([np.linspace(lo, hi, n_fine) for lo, hi, _ in bands])
    z_fine = np.concatenate([np.full(n_fine, z) for _, _, z in bands])
    seg = np.arange(len(bands) + 1) * n_fine
    r_check = np.concatenate([np.linspace(lo, hi, n_check) for lo, hi, _ in bands])
    z_check = np.concatenate([np.full(n_check, z) for _, _, z in bands])
    r_top = max(hi * math.sqrt(1 - z * z) for _, hi, z in bands)
    r_low = min(lo * math.sqrt(1 - z * z) for lo, _, z in bands)
    dth = _TWO_PI / r_top / 16.0
    n_max = int(math.ceil(40 * _TWO_PI / r_low / dth))

    def lp_n(n: int) -> np.ndarray | None:
        return _band_lp(np.arange(n + 1) * dth, bands, vtol, r_check, z_check)

    # 1. coarse uniform grid: exponential search, then bisection
    n_hi = max(2, int(math.ceil(0.5 * _TWO_PI / r_top / dth)))
    amps_hi = lp_n(n_hi)
    n_lo = 0
    while amps_hi is None:
        n_lo = n_hi
        n_hi *= 2
        if n_hi > n_max:
            raise SolverError(
                f"no shaper of duration <= 40 periods keeps V <= {vtol} on the bands "
                f"{[(lo, hi) for lo, hi, _ in bands]} (relative frequencies); narrow the band "
                f"or raise vtol"
            )
        amps_hi = lp_n(n_hi)
    while n_hi - n_lo > 1:
        mid = (n_lo + n_hi) // 2
        amps = lp_n(mid)
        if amps is None:
            n_lo = mid
        else:
            n_hi, amps_hi = mid, amps
    theta, amps = np.arange(n_hi + 1) * dth, amps_hi
    lp_duration = float(theta[-1])
    keep = amps > 1e-10
    keep[-1] = True
    theta, amps = theta[keep] - theta[keep][0], amps[keep] / amps[keep].sum()

    def verified(th: np.ndarray, a: np.ndarray) -> bool:
        return bool(th.size >= 1 and th[0] == 0.0 and np.all(a >= 0)
                    and np.all(np.diff(th) > 0)
                    and np.max(np.abs(_kernel(th, r_check, z_check) @ a)) <= vtol)

    if not verified(theta, amps):  # pragma: no cover - _band_lp checks the same grid
        raise SolverError(
            f"the LP shaper failed verification on the check grid (max V = "
            f"{np.max(np.abs(_kernel(theta, r_check, z_check) @ amps))!r}, vtol = {vtol!r})")
    best = (theta, amps, "LP on a uniform time grid")

    def polish(th: np.ndarray, a: np.ndarray, step: float, label: str) -> None:
        nonlocal best
        th_m, _ = _cluster(th, a, 1.5 * step)
        a_m = _band_lp(th_m, bands, vtol, r_check, z_check) if th_m.size > 1 else None
        start = (th_m, a_m) if a_m is not None and verified(th_m, a_m) else (th, a)
        if start[0][-1] < best[0][-1]:
            best = (start[0], start[1], label)
        if start[0].size > 16:
            return
        out = _band_polish(start[0], start[1], r_fine, z_fine, seg, r_check, z_check, vtol,
                           gap=1.5 * step)
        if out is not None and verified(*out) and out[0][-1] <= best[0][-1]:
            best = (out[0], out[1], label + ", polished with SLSQP")

    polish(theta, amps, dth, "LP on a uniform time grid")
    if best[2].endswith("SLSQP"):
        info = {"solution": best[2], "lp_duration_nondim": lp_duration}
        return best[0], best[1], info
    # 2. the polish failed: refine the grid locally around the support (8x finer, +-1 coarse
    #    step), bisect on the continuous duration, and polish again
    h = dth / 8.0
    support = theta[amps > 1e-9]
    base = np.unique(np.round((support[:, None] + np.arange(-8, 9)[None, :] * h).ravel() / h) * h)
    base = base[base >= 0.0]
    t_hi, t_lo = float(theta[-1]), max(float(theta[-1]) - 2.0 * dth, 0.0)
    best_grid = (theta, amps)
    for _ in range(6):
        t_mid = 0.5 * (t_lo + t_hi)
        grid = np.unique(np.concatenate([[0.0], base[base < t_mid - 0.5 * h], [t_mid]]))
        a_mid = _band_lp(grid, bands, vtol, r_check, z_check)
        if a_mid is None:
            t_lo = t_mid
        else:
            t_hi, best_grid = t_mid, (grid, a_mid)
    theta, amps = best_grid
    keep = amps > 1e-10
    keep[-1] = True
    theta, amps = theta[keep] - theta[keep][0], amps[keep] / amps[keep].sum()
    if verified(theta, amps) and theta[-1] < best[0][-1]:
        best = (theta, amps, "LP on a locally refined time grid")
    polish(theta, amps, h, "LP on a locally refined time grid")
    info = {"solution": best[2], "lp_duration_nondim": lp_duration}
    return best[0], best[1], info


def _local_max_set(mag: np.ndarray, seg: np.ndarray, vtol: float) -> np.ndarray:
    """Indices of local maxima of ``mag`` above vtol/4 within each band segment, +-2 neighbours,
    plus the segment ends."""
    idx: set[int] = set()
    for lo, hi in zip(seg[:-1], seg[1:]):
        part = mag[lo:hi]
        idx.update((lo, hi - 1))
        inner = np.nonzero((part[1:-1] >= part[:-2]) & (part[1:-1] >= part[2:])
                           & (part[1:-1] > 0.25 * vtol))[0] + 1
        for k in inner:
            idx.update(range(lo + max(k - 2, 0), lo + min(k + 3, hi - lo)))
    return np.array(sorted(idx), dtype=int)


def _band_polish(theta: np.ndarray, amps: np.ndarray, r_fine: np.ndarray, z_fine: np.ndarray,
                 seg: np.ndarray, r_check: np.ndarray, z_check: np.ndarray, vtol: float,
                 gap: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Minimise the duration over continuous times/amplitudes from a clustered LP start.

    SLSQP on x = [A (m), delta (m-1)] (theta = cumsum(delta)) minimising theta_N subject to
    ``|Z(r_j)|^2 <= vtol^2`` (scaled by 1/vtol^2) on an exchange set: the local maxima of
    ``|Z|`` on ``r_fine`` (with neighbours and band ends, ``seg`` marks the band segments)
    plus every check frequency found violated so far. After each round impulses closer than
    ``gap/100`` are merged and vanishing ones dropped; the result is checked on ``r_check``.
    Returns the shortest verified shaper or None.
    """
    th, a = _cluster(theta, amps, gap)
    bound = (1.0 - 1e-5) ** 2
    inv = 1.0 / vtol**2
    extra_r = np.zeros(0)
    extra_z = np.zeros(0)
    best: tuple[np.ndarray, np.ndarray] | None = None
    for _ in range(5):
        m = th.size
        if m < 2:
            break
        mag = np.abs(_kernel(th, r_fine, z_fine) @ a)
        act = _local_max_set(mag, seg, vtol)
        r_c = np.concatenate([r_fine[act], extra_r])
        z_c = np.concatenate([z_fine[act], extra_z])

        def cons(y: np.ndarray, m: int = m, r_c: np.ndarray = r_c,
                 z_c: np.ndarray = z_c) -> np.ndarray:
            g, _ = _kernel_grad(y, m, r_c, z_c)
            return bound - inv * np.abs(g) ** 2

        def cons_jac(y: np.ndarray, m: int = m, r_c: np.ndarray = r_c,
                     z_c: np.ndarray = z_c) -> np.ndarray:
            g, dg = _kernel_grad(y, m, r_c, z_c)
            return -2.0 * inv * np.real(np.conj(g)[:, None] * dg)

        cost = np.concatenate([np.zeros(m), np.ones(m - 1)])
        eq_jac = np.concatenate([np.ones(m), np.zeros(m - 1)])
        x = np.concatenate([a, np.diff(th)])
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            res = minimize(lambda y: float(cost @ y), x, jac=lambda y: cost, method="SLSQP",
                           bounds=[(0.0, 1.0)] * m + [(0.0, None)] * (m - 1),
                           constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac},
                                        {"type": "eq", "fun": lambda y: np.sum(y[:m]) - 1.0,
                                         "jac": lambda y: eq_jac}],
                           options={"maxiter": 100, "ftol": 1e-13})
        if not np.all(np.isfinite(res.x)):
            break
        a_new = np.clip(res.x[:m], 0.0, None)
        th_new = np.concatenate([[0.0], np.cumsum(np.clip(res.x[m:], 0.0, None))])
        th_new, a_new = _cluster(th_new, a_new, gap / 100.0)
        mag = np.abs(_kernel(th_new, r_check, z_check) @ a_new)
        if np.max(mag) <= vtol and th_new.size > 1 and np.all(np.diff(th_new) > 0):
            improved = best is None or th_new[-1] < best[0][-1] * (1 - 1e-5)
            if best is None or th_new[-1] < best[0][-1]:
                best = (th_new, a_new)
            if not improved or res.status != 9:
                break
        else:
            worst = np.nonzero(mag > vtol * (1 - 1e-6))[0]
            extra_r = np.concatenate([extra_r, r_check[worst]])
            extra_z = np.concatenate([extra_z, z_check[worst]])
        th, a = th_new, a_new
    return best


def _zero_design(modes: list[tuple[float, float]], order: int,
                 upper: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Shortest non-negative shaper with zero vibration (and derivatives up to ``order``).

    ``modes`` are (r, zeta) with r relative to omega_ref; ``upper`` is the nondimensional
    duration of a known feasible shaper (the convolution). Returns theta, amplitudes, info.
    """
    r = np.array([m[0] for m in modes])
    z = np.array([m[1] for m in modes])
    r_top = float(np.max(r * np.sqrt(1 - z * z)))
    dth = _TWO_PI / r_top / 60.0
    scale = upper

    def rows(theta: np.ndarray) -> np.ndarray:
        e = _kernel(theta, r, z)
        blocks = [np.ones((1, theta.size))]
        for q in range(order + 1):
            g = e * (theta / scale) ** q
            blocks += [g.real, g.imag]
        return np.vstack(blocks)

    def lp(n: int) -> np.ndarray | None:
        theta = np.arange(n + 1) * dth
        mat = rows(theta)
        b = np.zeros(mat.shape[0])
        b[0] = 1.0
        res = linprog(np.zeros(n + 1), A_eq=mat, b_eq=b, bounds=[(0.0, None)] * (n + 1),
                      method="highs")
        return None if res.status != 0 else np.clip(res.x, 0.0, None)

    n_hi = int(math.ceil(upper / dth)) + 2
    amps_hi = lp(n_hi)
    while amps_hi is None:
        n_hi = int(n_hi * 1.5) + 1
        if n_hi * dth > 4 * upper:  # pragma: no cover - the convolution is feasible
            raise SolverError("simultaneous design: no feasible grid shaper found")
        amps_hi = lp(n_hi)
    n_lo = 0
    while n_hi - n_lo > 1:
        mid = (n_lo + n_hi) // 2
        amps = lp(mid)
        if amps is None:
            n_lo = mid
        else:
            n_hi, amps_hi = mid, amps
    theta_grid = np.arange(n_hi + 1) * dth

    def project(theta: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Minimum-norm correction of the amplitudes onto the equality constraints."""
        mat = rows(theta)
        b = np.zeros(mat.shape[0])
        b[0] = 1.0
        for _ in range(3):
            a = a + np.linalg.lstsq(mat, b - mat @ a, rcond=None)[0]
        return a

    def residual(theta: np.ndarray, a: np.ndarray) -> float:
        mat = rows(theta)
        b = np.zeros(mat.shape[0])
        b[0] = 1.0
        return float(np.max(np.abs(mat @ a - b)))

    th_lp, a_lp = theta_grid, amps_hi
    for _ in range(5):  # drop vanishing impulses, project, repeat if any went negative
        keep = a_lp > 1e-9
        th_lp, a_lp = th_lp[keep] - th_lp[keep][0], a_lp[keep]
        a_lp = project(th_lp, a_lp)
        if np.all(a_lp > 0):
            break
    if not (np.all(a_lp > 0) and residual(th_lp, a_lp) < 1e-11):  # pragma: no cover
        raise SolverError(
            f"simultaneous design: the LP solution failed verification (min amplitude "
            f"{np.min(a_lp)!r}, constraint residual {residual(th_lp, a_lp)!r})")
    best = (th_lp, a_lp, "linear programming on a time grid, amplitudes projected")
    # polish continuous times with SLSQP (equality constraints, minimum duration)
    th0, a0 = _cluster(th_lp, a_lp, 0.05 * _TWO_PI / r_top)
    m = th0.size
    x0 = np.concatenate([a0, np.diff(th0)])

    def eqs(y: np.ndarray) -> np.ndarray:
        out = [np.sum(y[:m]) - 1.0]
        for q in range(order + 1):
            g, _ = _kernel_grad(y, m, r, z, q, scale)
            out += [g.real, g.imag]
        return np.concatenate([np.atleast_1d(o) for o in out])

    def eqs_jac(y: np.ndarray) -> np.ndarray:
        out = [np.concatenate([np.ones(m), np.zeros(m - 1)])[None, :]]
        for q in range(order + 1):
            _, dg = _kernel_grad(y, m, r, z, q, scale)
            out += [dg.real, dg.imag]
        return np.vstack(out)

    if m >= 2:
        cost = np.concatenate([np.zeros(m), np.ones(m - 1)])
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            res = minimize(lambda y: float(cost @ y), x0, jac=lambda y: cost, method="SLSQP",
                           bounds=[(0.0, 1.0)] * m + [(1e-9, None)] * (m - 1),
                           constraints=[{"type": "eq", "fun": eqs, "jac": eqs_jac}],
                           options={"maxiter": 500, "ftol": 1e-14})
        if np.all(np.isfinite(res.x)):
            a = res.x[:m]
            th = np.concatenate([[0.0], np.cumsum(res.x[m:])])
            keep = a > 1e-10
            keep[0] = True
            th, a = th[keep], a[keep]
            th = th - th[0]
            if th.size > 1 and np.all(np.diff(th) > 1e-9):
                a = project(th, a)
                if (np.all(a > 0) and residual(th, a) < 1e-11
                        and th[-1] <= th_lp[-1] * (1 + 1e-12)):
                    best = (th, a, "LP on a time grid, polished with SLSQP, amplitudes projected")
    return best[0], best[1] / best[1].sum(), {"solution": best[2],
                                              "lp_duration_nondim": float(th_lp[-1])}


# --------------------------------------------------------------------------------------------
# public factory
# --------------------------------------------------------------------------------------------
def _check_kind(kind: Any) -> str:
    if not isinstance(kind, str):
        raise ParameterError(
            f"kind must be a string, one of {', '.join(map(repr, KINDS))}; got {kind!r}"
        )
    k = kind.strip().lower()
    if k not in KINDS:
        close = difflib.get_close_matches(k, KINDS, n=3, cutoff=0.5)
        hint = f" - did you mean {' or '.join(map(repr, close))}?" if close else ""
        raise ParameterError(
            f"kind={kind!r} is not a known shaper kind{hint} Valid kinds: "
            f"{', '.join(map(repr, KINDS))}"
        )
    return k


def _check_options(kind: str, options: Mapping[str, Any]) -> None:
    valid = _VALID_OPTIONS[kind]
    for name in options:
        if name not in valid:
            close = difflib.get_close_matches(name, valid, n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ParameterError(
                f"unknown option {name!r}={options[name]!r} for kind {kind!r}{hint}; valid "
                f"options for {kind!r}: {', '.join(map(repr, valid)) or 'none'}"
            )


def _si_bands(omegas: list[float], options: Mapping[str, Any]) -> list[tuple[float, float]]:
    """Absolute bands [rad/s] per mode from ``band`` or ``insensitivity``."""
    has_band = options.get("band") is not None
    has_ins = options.get("insensitivity") is not None
    if has_band == has_ins:
        raise ParameterError(
            f"kind 'si' needs exactly one of band=(omega_lo, omega_hi) [rad/s] or "
            f"insensitivity=I (fractional band width around omega); got band="
            f"{options.get('band')!r}, insensitivity={options.get('insensitivity')!r}"
        )
    n = len(omegas)
    if has_band:
        band = options["band"]
        arr = np.asarray(band, dtype=object)
        if arr.ndim == 1 and arr.size == 2 and n == 1:
            pairs = [tuple(arr)]
        elif arr.ndim == 2 and arr.shape == (n, 2):
            pairs = [tuple(p) for p in arr]
        else:
            raise ParameterError(
                f"band must be a pair (omega_lo, omega_hi) in rad/s (or one pair per mode for "
                f"{n} modes), got {band!r}; pass e.g. band=(0.8*omega, 1.2*omega)"
            )
        out = []
        for w, (lo, hi) in zip(omegas, pairs):
            lo_f = _check_omega(lo, "band[0] (omega_lo)")
            hi_f = _check_omega(hi, "band[1] (omega_hi)")
            if not lo_f < w < hi_f:
                raise ParameterError(
                    f"band=({lo_f!r}, {hi_f!r}) rad/s must satisfy omega_lo < omega < "
                    f"omega_hi with omega={w!r} rad/s; pass a band around the design frequency"
                )
            if hi_f / lo_f > 20.0:
                raise ParameterError(
                    f"band=({lo_f!r}, {hi_f!r}) rad/s spans a ratio {hi_f / lo_f:.3g} > 20; "
                    f"pass a narrower band"
                )
            out.append((lo_f, hi_f))
        return out
    ins = options["insensitivity"]
    vals = [ins] * n if np.ndim(ins) == 0 else list(np.asarray(ins, dtype=object).ravel())
    if len(vals) != n:
        raise ParameterError(
            f"insensitivity must be a scalar or one value per mode ({n}), got {ins!r}"
        )
    out = []
    for w, i_val in zip(omegas, vals):
        i_f = _real("insensitivity", i_val)
        if not 0.0 < i_f <= 1.8:
            raise ParameterError(
                f"insensitivity must be a fractional band width in (0, 1.8], got {i_f!r}; the "
                f"band is omega*(1 - I/2, 1 + I/2) - pass e.g. insensitivity=0.6"
            )
        out.append((w * (1 - i_f / 2), w * (1 + i_f / 2)))
    return out


def _single(kind: str, omega: float, zeta: float,
            options: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    if kind in _ZV_ORDER:
        t, a = _zv_family(_ZV_ORDER[kind], omega, zeta)
        return t, a, {"solution": "closed form (Singer & Seering 1990)"}
    vtol = _check_vtol(options.get("vtol", _DEFAULT_VTOL))
    if kind in _EI_SPEC:
        return _ei_shaper_arrays(kind, omega, zeta, vtol)
    (lo, hi), = _si_bands([omega], options)
    return _si_arrays([(lo, hi, zeta)], omega, vtol)


def _si_arrays(bands_abs: list[tuple[float, float, float]], omega_ref: float,
               vtol: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    # nondimensional key, rounded so that omega * (1 -+ I/2) / omega hits the cache
    key = (tuple((_round12(lo / omega_ref), _round12(hi / omega_ref), z)
                 for lo, hi, z in bands_abs), vtol)
    if key not in _SI_CACHE:
        _SI_CACHE[key] = _band_design(list(key[0]), vtol)
    theta, amps, info = _SI_CACHE[key]
    info = dict(info)
    info["grid_lp_duration"] = info.pop("lp_duration_nondim") / omega_ref
    info["bands"] = tuple((lo, hi) for lo, hi, _ in bands_abs)
    return theta / omega_ref, amps, info


_SI_CACHE: dict[Any, tuple[np.ndarray, np.ndarray, dict[str, Any]]] = {}


def _round12(x: float) -> float:
    return float(f"{x:.12g}")


def input_shaper(kind: str, *, omega: Any, zeta: Any = 0.0, **options: Any) -> InputShaper:
    r"""Design an input shaper.

    Parameters
    ----------
    kind : {"zv", "zvd", "zvdd", "ei", "ei2", "ei3", "si"}
        Shaper kind (see the module docstring); case-insensitive.
    omega : float or sequence of float
        Design natural frequency :math:`\omega` [rad/s], > 0 and finite, or one per mode.
    zeta : float or sequence of float, optional
        Damping ratio :math:`0 \le \zeta < 1` [-] (scalar or one per mode). Default 0. The ZV
        family needs every amplitude to be a normal double: one mode admits
        :math:`\zeta \le` 0.999990 (``"zv"``), 0.999960 (``"zvd"``), 0.999911 (``"zvdd"``);
        convolved modes need the product of their smallest amplitudes above 2.2e-308. The EI
        kinds have their own (lower) limits, reported when exceeded.
    **options
        ``vtol`` : float, kinds ``"ei"``, ``"ei2"``, ``"ei3"``, ``"si"``
            Vibration tolerance (fraction, default 0.05 = 5 %), in (0, 0.5].
        ``band`` : (float, float), kind ``"si"``
            ``(omega_lo, omega_hi)`` [rad/s] with ``omega_lo < omega < omega_hi`` over which
            :math:`V \le V_{tol}`; for several modes, one pair per mode.
        ``insensitivity`` : float, kind ``"si"``
            Alternative to ``band``: fractional width :math:`I` in (0, 1.8], band
            :math:`\omega(1 - I/2, 1 + I/2)`; scalar or one per mode.
        ``method`` : {"convolve", "simultaneous"}
            Multi-mode design (ignored for one mode): convolve single-mode shapers
            (default) or design for all modes at once.

    Returns
    -------
    InputShaper
        ``design`` holds ``omega``, ``zeta``, ``options`` and (several modes) ``method``;
        EI kinds add ``hump_frequencies`` and ``zero_frequencies`` [rad/s]; every design adds
        ``solution`` (how it was obtained); LP-based designs add ``grid_lp_duration`` [s]
        (duration of the time-grid LP solution before polishing) and SI ``bands`` [rad/s];
        simultaneous ZV-family designs add ``convolved_duration`` [s] for comparison.

    Raises
    ------
    flexctrl.errors.ParameterError
        Unknown kind (with a suggestion) or option, omega not > 0 / not finite, zeta outside
        [0, 1), vtol outside (0, 0.5], inconsistent SI band, a damping ratio for which the
        EI-family design does not exist, or one so close to 1 that a ZV-family amplitude
        underflows.
    flexctrl.errors.SolverError
        A numerical design failed.

    Examples
    --------
    >>> s = input_shaper("zvd", omega=2 * np.pi * 1.5, zeta=0.02)
    >>> s.n_impulses, round(float(s.amplitudes.sum()), 12)
    (3, 1.0)
    """
    k = _check_kind(kind)
    _check_options(k, options)
    shaper = _design(k, omega, zeta, options)
    _verify(shaper)
    return shaper


def _design(k: str, omega: Any, zeta: Any, options: Mapping[str, Any]) -> InputShaper:
    method = options.get("method", "convolve")
    if method not in _METHODS:
        raise ParameterError(
            f"method={method!r} is not valid; use 'convolve' (convolve single-mode shapers) or "
            f"'simultaneous' (design for all modes at once)"
        )
    omegas, zetas, multi = _modes(omega, zeta)
    if k in _ZV_ORDER:
        _check_zv_damping(k, zetas)
    if "vtol" in options:
        _check_vtol(options["vtol"])
    base_design = {"omega": _scalar_or_tuple(omegas, multi),
                   "zeta": _scalar_or_tuple(zetas, multi),
                   "options": dict(options)}
    if not multi:
        t, a, info = _single(k, omegas[0], zetas[0], options)
        design = {**base_design, **info}
        return InputShaper(t, a, kind=k, design=design)

    if k == "si":
        bands = _si_bands(omegas, options)
    if method == "convolve":
        t = np.zeros(1)
        a = np.ones(1)
        parts = []
        for i, (w, z) in enumerate(zip(omegas, zetas)):
            if k == "si":
                ti, ai, info = _si_arrays([(bands[i][0], bands[i][1], z)], w,
                                          _check_vtol(options.get("vtol", _DEFAULT_VTOL)))
            else:
                ti, ai, info = _single(k, w, z, {o: v for o, v in options.items()
                                                 if o != "method"})
            parts.append(info)
            t, a = _convolve_arrays(t, a, ti, ai)
        design = {**base_design, "method": "convolve", "factors": tuple(parts)}
        return InputShaper(t, a, kind=k, design=design)

    # simultaneous
    w_ref = min(omegas)
    if k in _ZV_ORDER:
        conv = input_shaper(k, omega=omegas, zeta=zetas, method="convolve")
        theta, amps, info = _zero_design([(w / w_ref, z) for w, z in zip(omegas, zetas)],
                                         _ZV_ORDER[k], conv.duration * w_ref)
        info["grid_lp_duration"] = info.pop("lp_duration_nondim") / w_ref
        info["convolved_duration"] = conv.duration
    else:
        vtol = _check_vtol(options.get("vtol", _DEFAULT_VTOL))
        if k != "si":
            bands = []
            for w, z in zip(omegas, zetas):
                single = input_shaper(k, omega=w, zeta=z, vtol=vtol)
                lo, hi = _edges(single, w, z, vtol)
                bands.append((lo, hi))
        bands_z = [(lo, hi, z) for (lo, hi), z in zip(bands, zetas)]
        t_abs, amps, info = _si_arrays(bands_z, w_ref, vtol)
        theta = t_abs * w_ref
    design = {**base_design, "method": "simultaneous", **info}
    return InputShaper(theta / w_ref, amps, kind=k, design=design)


def _verify(shaper: InputShaper) -> None:
    r"""Check a designed shaper: positive amplitudes, unit sum, V at the design modes.

    ZV family: :math:`V \le 10^{-9}` at every design mode. One-mode EI / three-hump EI:
    :math:`|V(\omega_m) - V_{tol}| \le 10^{-9}`; two-hump EI: :math:`V(\omega_m) \le 10^{-9}`;
    otherwise (SI, several EI modes) :math:`V \le V_{tol}` at every design mode and, for SI,
    on the whole band. Raises SolverError on failure (a bug, not a user error).
    """
    a = shaper.amplitudes
    problems = []
    if not np.all(a > 0):
        problems.append(f"non-positive amplitude {a.min()!r}")
    if abs(a.sum() - 1.0) > 1e-12:
        problems.append(f"amplitudes sum to {a.sum()!r}")
    modes = shaper._design_modes()
    v = np.array([shaper.residual_vibration(w, z) for w, z in modes])
    kind = shaper.kind
    vtol = float(shaper.design["options"].get("vtol", _DEFAULT_VTOL))
    if kind in _ZV_ORDER:
        if np.max(v) > 1e-9:
            problems.append(f"V at the design modes is {v.tolist()!r}, not 0")
    elif len(modes) == 1 and kind in ("ei", "ei3"):
        if abs(v[0] - vtol) > 1e-9:
            problems.append(f"V(omega) = {v[0]!r}, not vtol = {vtol!r}")
    elif len(modes) == 1 and kind == "ei2":
        if v[0] > 1e-9:
            problems.append(f"V(omega) = {v[0]!r}, not 0")
    elif np.max(v) > vtol * (1 + 1e-9):
        problems.append(f"V at the design modes is {v.tolist()!r} > vtol = {vtol!r}")
    if kind == "si":
        for (lo, hi), (_, z) in zip(shaper.design.get("bands", ()), modes):
            vb = shaper.residual_vibration(np.linspace(lo, hi, 2001), z)
            if np.max(vb) > vtol * (1 + 1e-9):
                problems.append(f"V = {np.max(vb)!r} > vtol on the band ({lo!r}, {hi!r})")
    if problems:  # pragma: no cover - designs are verified as they are built
        raise SolverError(f"the designed {kind!r} shaper failed its check: {'; '.join(problems)}")


def _edges(shaper: InputShaper, wm: float, zm: float, vtol: float) -> tuple[float, float]:
    """Edges [rad/s] of the V <= vtol band of a single-mode shaper around wm, shrunk by 1e-6."""
    edges = shaper._band_edges(wm, zm, vtol, 0.0, 10.0 * wm)
    if edges is None:  # pragma: no cover - EI designs keep V(wm) <= vtol
        raise SolverError(f"the {shaper.kind!r} shaper has V > vtol at its design frequency")
    lo, hi = edges
    span = hi - lo
    return lo + 1e-6 * span, hi - 1e-6 * span
