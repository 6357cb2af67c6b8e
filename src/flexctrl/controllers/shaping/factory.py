r"""The public factory :func:`input_shaper`: checks the request, dispatches to a design, verifies.

Data flow: :mod:`~flexctrl.controllers.shaping.validation` checks kind, options, modes ->
one mode: the closed form (:mod:`~flexctrl.controllers.shaping.zv`), the EI continuation
(:mod:`~flexctrl.controllers.shaping.ei`) or the band LP (:mod:`~flexctrl.controllers.shaping.band`);
several modes: their convolution (:mod:`~flexctrl.controllers.shaping.convolution`) or one
simultaneous design (:mod:`~flexctrl.controllers.shaping.simultaneous` for the ZV family, the
band LP on every mode's band otherwise) -> :class:`~flexctrl.controllers.shaping.core.InputShaper`
-> :mod:`~flexctrl.controllers.shaping.verify`.

The EI branches and band designs are memoised in bounded least-recently-used caches
(:data:`~flexctrl.controllers.shaping.ei.EI_BRANCHES_CACHED`,
:data:`~flexctrl.controllers.shaping.band.BAND_DESIGNS_CACHED`); :func:`clear_shaper_caches`
empties them (a cached design is the design recomputed: clearing changes only the time taken).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from flexctrl.errors import ParameterError, SolverError

from .band import _cached_band_design
from .convolution import _convolve_arrays
from .core import InputShaper
from .ei import _EI_SPEC, _ei_branch, _ei_shaper_arrays
from .simultaneous import _check_decay_spread, _zero_design
from .validation import (_DEFAULT_VTOL, _METHODS, _ZV_ORDER, _check_kind, _check_options,
                         _check_vtol, _modes, _scalar_or_tuple, _si_bands)
from .verify import _verify
from .zv import _check_zv_damping, _zv_family

__all__ = ["clear_shaper_caches", "input_shaper"]

_Arrays = tuple[np.ndarray, np.ndarray, dict[str, Any]]  # times or theta, amplitudes, info


def clear_shaper_caches() -> None:
    """Empty the memoised EI solution branches and band (SI, simultaneous EI) designs.

    Both caches are bounded (least recently used entries dropped first), so clearing is never
    needed for memory; use it to time designs from scratch or to release the memory at once.
    """
    _ei_branch.cache_clear()
    _cached_band_design.cache_clear()


def input_shaper(kind: str, *, omega: Any, zeta: Any = 0.0, **options: Any) -> InputShaper:
    r"""Design an input shaper.

    Parameters
    ----------
    kind : {"zv", "zvd", "zvdd", "ei", "ei2", "ei3", "si"}
        Shaper kind (see :mod:`flexctrl.controllers.shaping`); case-insensitive.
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
            (default) or design for all modes at once. A simultaneous ZV-family design
            needs the modes' decay rates :math:`\zeta_j\omega_j` to spread by at most
            :math:`D = \tfrac12(\max - \min)\,T_{conv} \le 18` over the convolved duration
            :math:`T_{conv}` [s] (:mod:`~flexctrl.controllers.shaping.simultaneous`); one mode,
            or modes of similar decay, work at any admissible damping.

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
        EI-family design does not exist, one so close to 1 that a ZV-family amplitude
        underflows, or (``method="simultaneous"``, ZV family) modes whose decay rates differ
        too much for the joint design.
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
        return InputShaper(t, a, kind=k, design={**base_design, **info})
    if method == "convolve":
        t, a, info = _convolved(k, omegas, zetas, options)
    else:
        t, a, info = _simultaneous(k, omegas, zetas, options)
    return InputShaper(t, a, kind=k, design={**base_design, "method": method, **info})


def _single(kind: str, omega: float, zeta: float, options: Mapping[str, Any]) -> _Arrays:
    if kind in _ZV_ORDER:
        t, a = _zv_family(_ZV_ORDER[kind], omega, zeta)
        return t, a, {"solution": "closed form (Singer & Seering 1990)"}
    vtol = _check_vtol(options.get("vtol", _DEFAULT_VTOL))
    if kind in _EI_SPEC:
        return _ei_shaper_arrays(kind, omega, zeta, vtol)
    (lo, hi), = _si_bands([omega], options)
    return _si_arrays([(lo, hi, zeta)], omega, vtol)


def _convolved(k: str, omegas: list[float], zetas: list[float],
               options: Mapping[str, Any]) -> _Arrays:
    """The convolution of the single-mode shapers; info ``factors`` lists theirs."""
    bands = _si_bands(omegas, options) if k == "si" else None
    t = np.zeros(1)
    a = np.ones(1)
    parts = []
    for i, (w, z) in enumerate(zip(omegas, zetas)):
        if bands is not None:
            ti, ai, info = _si_arrays([(bands[i][0], bands[i][1], z)], w,
                                      _check_vtol(options.get("vtol", _DEFAULT_VTOL)))
        else:
            ti, ai, info = _single(k, w, z, {o: v for o, v in options.items() if o != "method"})
        parts.append(info)
        t, a = _convolve_arrays(t, a, ti, ai)
    return t, a, {"factors": tuple(parts)}


def _simultaneous(k: str, omegas: list[float], zetas: list[float],
                  options: Mapping[str, Any]) -> _Arrays:
    """One shaper for all modes: zero-vibration LP (ZV family) or band LP on every mode's band."""
    w_ref = min(omegas)
    if k in _ZV_ORDER:
        conv = input_shaper(k, omega=omegas, zeta=zetas, method="convolve")
        _check_decay_spread(k, omegas, zetas, conv.duration)
        theta, amps, info = _zero_design([(w / w_ref, z) for w, z in zip(omegas, zetas)],
                                         _ZV_ORDER[k], conv.duration * w_ref)
        info["grid_lp_duration"] = info.pop("lp_duration_nondim") / w_ref
        info["convolved_duration"] = conv.duration
        return theta / w_ref, amps, info
    vtol = _check_vtol(options.get("vtol", _DEFAULT_VTOL))
    if k == "si":
        bands = _si_bands(omegas, options)
    else:  # the band of the single-mode shaper of that kind, per mode
        bands = [_edges(input_shaper(k, omega=w, zeta=z, vtol=vtol), w, z, vtol)
                 for w, z in zip(omegas, zetas)]
    return _si_arrays([(lo, hi, z) for (lo, hi), z in zip(bands, zetas)], w_ref, vtol)


def _si_arrays(bands_abs: list[tuple[float, float, float]], omega_ref: float,
               vtol: float) -> _Arrays:
    """Band design for absolute bands (lo, hi [rad/s], zeta), times in s, via the cache."""
    # nondimensional key, rounded so that omega * (1 -+ I/2) / omega hits the cache
    key = tuple((_round12(lo / omega_ref), _round12(hi / omega_ref), z) for lo, hi, z in bands_abs)
    theta, amps, info = _cached_band_design(key, vtol)
    info = dict(info)
    info["grid_lp_duration"] = info.pop("lp_duration_nondim") / omega_ref
    info["bands"] = tuple((lo, hi) for lo, hi, _ in bands_abs)
    return theta / omega_ref, amps, info


def _round12(x: float) -> float:
    return float(f"{x:.12g}")


def _edges(shaper: InputShaper, wm: float, zm: float, vtol: float) -> tuple[float, float]:
    """Edges [rad/s] of the V <= vtol band of a single-mode shaper around wm, shrunk by 1e-6."""
    edges = shaper._band_edges(wm, zm, vtol, 0.0, 10.0 * wm)
    if edges is None:  # pragma: no cover - EI designs keep V(wm) <= vtol
        raise SolverError(f"the {shaper.kind!r} shaper has V > vtol at its design frequency")
    lo, hi = edges
    span = hi - lo
    return lo + 1e-6 * span, hi - 1e-6 * span
