r"""Convolution of shapers: one applied after the other, coincident impulses merged.

The convolution of shapers with impulses :math:`(t_i, A_i)` and :math:`(s_j, B_j)` has impulses
:math:`A_i B_j` at :math:`t_i + s_j`; its residual vibration is the product of the factors', so
it suppresses every mode either factor suppresses. This is how multi-mode shapers are built with
``method="convolve"`` (:func:`~flexctrl.controllers.shaping.input_shaper`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexctrl.errors import ParameterError

from .core import InputShaper
from .validation import _scalar_or_tuple

__all__ = ["convolve"]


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
