r"""Verification of every designed shaper before :func:`~flexctrl.controllers.shaping.input_shaper` returns it.

A design that fails its check is a bug, not a user error, and raises
:class:`~flexctrl.errors.SolverError` rather than returning a shaper that does not do what its
kind promises.
"""

from __future__ import annotations

import numpy as np

from flexctrl.errors import SolverError

from .core import InputShaper
from .validation import _DEFAULT_VTOL, _ZV_ORDER

__all__: list[str] = []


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
