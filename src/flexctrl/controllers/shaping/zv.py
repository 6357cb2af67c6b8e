r"""ZV, ZVD and ZVDD shapers in closed form (Singer & Seering 1990).

With :math:`K = \exp(-\zeta\pi/\sqrt{1-\zeta^2})` the ZV\ :sup:`n` shaper
(:math:`n = 1, 2, 3` for ``"zv"``, ``"zvd"``, ``"zvdd"``) has the binomial coefficients of
:math:`(1 + K)^n`, normalised to sum 1, as amplitudes and its impulses half a damped period
:math:`T_d/2 = \pi/\omega_d` apart. Near :math:`\zeta = 1` the trailing amplitudes underflow
the double range; :func:`_check_zv_damping` refuses such damping ratios up front.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from flexctrl.errors import ParameterError

from .validation import _ZV_ORDER, _scalar_or_tuple

__all__: list[str] = []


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

