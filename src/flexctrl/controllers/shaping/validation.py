r"""Argument checks shared by the shaper designs: kinds, options, frequencies, damping, tolerances.

Everything a user passes to :func:`~flexctrl.controllers.shaping.input_shaper` is checked here,
at the API boundary, and refused with a :class:`~flexctrl.errors.ParameterError` that names the
argument, the value given and how to fix it. The designs behind the factory trust their inputs.
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Mapping, Sequence

import numpy as np

from flexctrl.errors import ParameterError

__all__ = ["KINDS"]

#: The shaper kinds understood by :func:`~flexctrl.controllers.shaping.input_shaper`.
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


def _increasing_pair(name: str, value: Any, unit: str, example: str) -> tuple[float, float]:
    """``value`` as a pair 0 <= lo < hi < inf of frequencies in ``unit``; ParameterError otherwise."""
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name} must be a pair (lo, hi) in {unit}, got {value!r}; pass e.g. {example}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ParameterError(
            f"{name} must satisfy 0 <= lo < hi < inf, got {value!r}; pass an increasing pair "
            f"of frequencies in {unit}"
        )
    return lo, hi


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

