"""Results of the uncertainty analyses: :class:`WorstCase` and :class:`RobustMargin`.

Their definitions (least damping over all poles zeta_min, the box B(k), the margin k*) are in
:mod:`flexctrl.robustness.uncertain_analysis`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["WorstCase", "RobustMargin"]


@dataclass(frozen=True, kw_only=True)
class WorstCase:
    """The least-damped parameter set found in the box B(k) (module docstring).

    Attributes
    ----------
    parameters : dict of str to float
        ``{name: value}`` of the worst case, in the parameters' SI units.
    values : numpy.ndarray, shape (n,)
        The same, ordered as ``uncertainty.names``.
    least_damping : float
        zeta_min there [-] (all poles; < 0 means unstable).
    stable : bool
        Whether the loop is stable there (zeta_min > 0, equivalently spectral radius < 1).
    spectral_radius : float
        Of the sampled closed loop there [-].
    scale : float
        k of the box searched.
    lower, upper : numpy.ndarray, shape (n,)
        The box B(k).
    on_boundary : tuple of bool
        Per parameter: whether the worst case sits on a face of the box (within 1e-9 of its width).
    monte_carlo_least_damping : float
        The least zeta_min among the Monte Carlo samples (the worst case is never above it).
    n_samples : int
        Monte Carlo samples evaluated (uniform draws, vertices and the nominal).
    n_starts : int
        Local optimisations run.
    n_evaluations : int
        Evaluations in all (samples and optimiser).
    n_failed : int
        Evaluations whose truth plant could not be built (e.g. buckling under gravity); not candidates.
    """

    parameters: dict
    values: np.ndarray = field(repr=False)
    least_damping: float
    stable: bool
    spectral_radius: float
    scale: float
    lower: np.ndarray = field(repr=False)
    upper: np.ndarray = field(repr=False)
    on_boundary: tuple
    monte_carlo_least_damping: float
    n_samples: int
    n_starts: int
    n_evaluations: int
    n_failed: int


@dataclass(frozen=True, kw_only=True)
class RobustMargin:
    """The largest box scale k for which the loop stays stable (module docstring).

    Attributes
    ----------
    margin : float
        k*, the lower end of the final bracket: the largest scale whose box's worst case was found
        stable [-]. ``k_max`` if no destabilising set was found up to it (then ``margin_upper`` is inf).
    margin_upper : float
        The upper end: the box scale of the first loss of stability found (the destabilising
        set's own scale) [-]; inf if none was found within ``k_max``.
    parameters : dict of str to float or None
        The destabilising parameter set at ``margin_upper`` (on the boundary of that box), or None.
    values : numpy.ndarray or None
        The same, ordered as ``uncertainty.names``.
    worst_case : WorstCase
        The worst case inside B(margin) (stable).
    covers_stated_ranges : bool
        Whether margin >= 1: the loop is robustly stable over the stated ranges.
    statement : str
        That conclusion in words.
    k_max : float
        The largest scale searched.
    rtol : float
        Relative width of the final bracket.
    n_evaluations : int
        Truth-plant evaluations in all.
    """

    margin: float
    margin_upper: float
    parameters: dict | None
    values: np.ndarray | None = field(repr=False)
    worst_case: WorstCase = field(repr=False)
    covers_stated_ranges: bool
    statement: str
    k_max: float
    rtol: float
    n_evaluations: int
