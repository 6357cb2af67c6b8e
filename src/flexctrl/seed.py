"""The seed paper's parametric study (Figures 2-11): wave numbers against joint stiffness K.

Each figure plots the first or second wave number of link 1 or link 2 against K from 1 to 1e4
(log axis) for three (or two) values of one tip-body group. The captions and the text give the
fixed groups; where they do not give the varied values (Figures 4-5) the values used here are
marked as assumed. See docs/theory.md for a discussion against the seed's text.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .modal.roots import check_groups, wave_numbers
from .errors import ParameterError

__all__ = ["SeedFigure", "SEED_FIGURES", "seed_figure"]


@dataclass(frozen=True, kw_only=True)
class _Spec:
    number: int
    link: int
    mode: int
    varied: str
    values: tuple[float, ...]
    fixed: dict
    assumed: str = ""


_ASSUMED_MU2 = "assumed: mu = 0 for link 2 (the seed gives no mu for link 2)"
_ASSUMED_L2 = "assumed: Lambda values and mu = 0 (not stated in the seed)"

_FIG = {
    2: _Spec(number=2, link=1, mode=1, varied="Lambda", values=(2.0, 3.76, 4.5), fixed=dict(Gamma=0.96, mu=1.149)),
    3: _Spec(number=3, link=1, mode=2, varied="Lambda", values=(2.0, 3.76, 4.5), fixed=dict(Gamma=0.96, mu=1.149)),
    4: _Spec(number=4, link=2, mode=1, varied="Lambda", values=(0.5, 0.7, 1.0), fixed=dict(Gamma=0.0028, mu=0.0), assumed=_ASSUMED_L2),
    5: _Spec(number=5, link=2, mode=2, varied="Lambda", values=(0.5, 0.7, 1.0), fixed=dict(Gamma=0.0028, mu=0.0), assumed=_ASSUMED_L2),
    6: _Spec(number=6, link=1, mode=1, varied="Gamma", values=(0.4, 0.96, 1.3), fixed=dict(Lambda=3.76, mu=1.149)),
    7: _Spec(number=7, link=1, mode=2, varied="Gamma", values=(0.4, 0.96, 1.3), fixed=dict(Lambda=3.76, mu=1.149)),
    8: _Spec(number=8, link=2, mode=1, varied="Gamma", values=(0.0028, 0.01), fixed=dict(Lambda=0.7, mu=0.0), assumed=_ASSUMED_MU2),
    9: _Spec(number=9, link=2, mode=2, varied="Gamma", values=(0.0028, 0.01), fixed=dict(Lambda=0.7, mu=0.0), assumed=_ASSUMED_MU2),
    10: _Spec(number=10, link=1, mode=1, varied="mu", values=(0.5, 1.149, 3.0), fixed=dict(Lambda=3.76, Gamma=0.96)),
    11: _Spec(number=11, link=1, mode=2, varied="mu", values=(0.5, 1.149, 3.0), fixed=dict(Lambda=3.76, Gamma=0.96)),
}
SEED_FIGURES = tuple(sorted(_FIG))


@dataclass(frozen=True, kw_only=True)
class SeedFigure:
    """Data of one of the seed's Figures 2-11.

    Attributes
    ----------
    number, link, mode : int
        Figure number, link (1 or 2) and wave-number index (1 or 2).
    K : numpy.ndarray, shape (n_K,)
        Dimensionless joint stiffness (eq. 9), log-spaced from 1 to 1e4.
    varied : str
        Name of the group that changes between curves ("Lambda", "Gamma" or "mu").
    values : tuple of float
        Its values, one per curve.
    fixed : dict
        The other groups.
    alpha : numpy.ndarray, shape (len(values), n_K)
        The wave number alpha_{link, mode} of each curve.
    admissible : tuple of bool
        Whether each curve's tip body is physically admissible (Lambda Gamma >= mu^2); an
        inadmissible curve is computed uncertified.
    assumed : str
        What flexctrl had to assume where the seed does not state a value ("" if nothing).
    """

    number: int
    link: int
    mode: int
    K: np.ndarray
    varied: str
    values: tuple
    fixed: dict
    alpha: np.ndarray
    admissible: tuple
    assumed: str


def seed_figure(number: int, *, n_K: int = 400) -> SeedFigure:
    """Compute the curves of the seed's Figure ``number`` (2..11).

    Raises
    ------
    ParameterError
        ``number`` is not one of 2..11, or ``n_K < 2``.
    """
    if number not in _FIG:
        raise ParameterError(f"number must be one of {SEED_FIGURES}, got {number!r}")
    if not isinstance(n_K, int) or n_K < 2:
        raise ParameterError(f"n_K must be an integer >= 2, got {n_K!r}")
    spec = _FIG[number]
    K = np.logspace(0.0, 4.0, n_K)
    curves, adm = [], []
    for v in spec.values:
        groups = dict(spec.fixed, **{spec.varied: v})
        ok = bool(check_groups(0.0, groups["Lambda"], groups["Gamma"], groups["mu"], allow_inadmissible=True)[4])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the inadmissible curve is flagged in `admissible`
            a = wave_numbers(K, groups["Lambda"], groups["Gamma"], groups["mu"], n_modes=spec.mode,
                             allow_inadmissible=not ok)
        curves.append(a[:, spec.mode - 1])
        adm.append(ok)
    return SeedFigure(number=number, link=spec.link, mode=spec.mode, K=K, varied=spec.varied,
                      values=spec.values, fixed=dict(spec.fixed), alpha=np.array(curves),
                      admissible=tuple(adm), assumed=spec.assumed)
