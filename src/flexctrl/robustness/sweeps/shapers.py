"""Input shapers in a sweep: the true modes of a sample, and each shaper's residual vibration at them.

A shaper designed at the nominal modes is matched once (:func:`shaper_specs`: each design mode
to the nearest nominal mode in log frequency); a worker then evaluates V = residual vibration at
that mode of every sample (:func:`shaper_columns`), the mode taken from the spec's source
(:func:`true_modes`: the closed loop's poles, the truth plant's, or each link's frequency equation).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ...controllers.shaping import InputShaper
from ...errors import ParameterError
from ...modal.roots import wave_numbers
from ...params import dimensionless_groups
from ..evaluate import _eigen_part
from ..truth import TruthPlants
from .spec import ShaperSpec, SweepSpec

__all__ = ["MODE_SOURCES", "true_modes", "shaper_columns", "shaper_specs", "clear_shaper_cache"]

#: where a sweep takes the true modes from (``shaper_modes``)
MODE_SOURCES = ("closed_loop", "plant", "link")


def _modes_from_poles(s: np.ndarray):
    s = s[s.imag > 1e-3]
    wn = np.abs(s)
    order = np.argsort(wn, kind="stable")
    return wn[order], np.clip((-s.real / wn)[order], 0.0, 1.0 - 1e-12)


def true_modes(spec: SweepSpec, plants: TruthPlants, stiffness: dict, z=None, stable=True):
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


@functools.lru_cache(maxsize=32)
def _shaper(sh: ShaperSpec) -> InputShaper:
    """The shaper object of a spec, built once per worker (bounded: a sweep has a few shapers)."""
    return InputShaper(np.array(sh.times), np.array(sh.amplitudes), kind=sh.kind,
                       design={"omega": sh.omega, "zeta": sh.zeta})


def clear_shaper_cache() -> None:
    """Forget the shaper objects built from specs in this process."""
    _shaper.cache_clear()


def shaper_columns(spec: SweepSpec, modes) -> dict:
    """Columns ``shaper_<name>`` (worst V), ``shaper_<name>_V<k>``, ``shaper_<name>_omega<k>`` [rad/s] of a sample."""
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


def shaper_specs(shapers, source, controller, plants: TruthPlants, base_spec: SweepSpec) -> tuple:
    """Validated :class:`ShaperSpec` of each shaper, its design modes matched to the nominal modes of ``source``."""
    if not shapers:
        return ()
    if not isinstance(shapers, dict):
        raise ParameterError("shapers must be a dict {name: InputShaper}, e.g. {'zvd': input_shaper('zvd', ...)}")
    if source not in MODE_SOURCES:
        raise ParameterError(f"shaper_modes must be one of {MODE_SOURCES}, got {source!r}")
    if source == "closed_loop" and controller is None:
        raise ParameterError("shaper_modes='closed_loop' needs a controller; pass one or use 'plant' or 'link'")
    z, stable = None, True
    if source == "closed_loop":
        r, z, *_ = _eigen_part(controller, plants, {}, base_spec.delay)
        stable = r["stable"]
        if not stable:
            raise ParameterError("the closed loop is unstable at the nominal stiffness: it has no closed-loop modes "
                                 "to track; use shaper_modes='plant' or redesign the controller")
    wn, _ = true_modes(base_spec, plants, {}, z, stable)  # the index into this list is the mode identity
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
        out.append(ShaperSpec(name=name, kind=sh.kind, times=tuple(float(v) for v in sh.times),
                               amplitudes=tuple(float(v) for v in sh.amplitudes), omega=tuple(om.tolist()),
                               zeta=tuple(zt.tolist()), modes=idx))
    return tuple(out)


