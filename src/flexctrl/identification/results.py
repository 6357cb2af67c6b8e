"""The result of an identification: estimates, covariance, intervals, consistency, identifiability."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..params import Arm
from ..robustness.uncertainty import PARAMETER_KINDS, Uncertainty, _parse

__all__ = ["Identification", "identifiability_words"]


def _unit(name: str) -> str:
    return PARAMETER_KINDS[_parse(name)[0]][2]


@dataclass(frozen=True, kw_only=True, eq=False)
class Identification:
    """Estimated parameters from measured natural frequencies, with honest uncertainty.

    Attributes
    ----------
    names : tuple of str
        Unknowns (:mod:`flexctrl.robustness.uncertainty` names), the order of every vector here.
    units : tuple of str
        SI unit of each.
    estimate : numpy.ndarray, shape (n,)
        Weighted least-squares estimate (or the exact inverse).
    start : numpy.ndarray, shape (n,)
        The values in the arm passed in (the fit's starting point).
    covariance : numpy.ndarray, shape (n, n)
        Linearised covariance (J^T W J)^-1 at the estimate (W = diag(1/std^2)); NaN rows/columns
        for unknowns the data do not determine.
    standard_error : numpy.ndarray, shape (n,)
        sqrt(diag(covariance)).
    interval : numpy.ndarray, shape (n, 2)
        The reported 95 % interval of each unknown (method in ``interval_method``).
    interval_method : tuple of str
        Per unknown: ``"linearised"``, ``"profile likelihood"`` (the linearisation was off by more
        than 10 % in chi-square at one of its ends), ``"exact inverse"`` (one unknown, one
        frequency: f = f_meas +- 1.96 std mapped through the monotone inverse), or
        ``"not determined"`` (NaN).
    linearised_interval : numpy.ndarray, shape (n, 2)
        x_hat -+ 1.96 se_x in the fit's coordinates x (log p for positive quantities, so the
        interval is exp(log p_hat -+ 1.96 se / p_hat); p itself for the payload offset).
    profile_interval : numpy.ndarray, shape (n, 2)
        Profile-likelihood interval where computed (NaN elsewhere).
    nonlinearity : numpy.ndarray, shape (n,)
        Largest relative deviation of the profile's chi-square increase from 3.84 at the
        linearised interval's ends (0: the problem is linear there); NaN where not evaluated.
    measured : tuple of MeasuredFrequency
    predicted_hz : numpy.ndarray, shape (m,)
        Model frequencies at the estimate [Hz].
    residuals_hz : numpy.ndarray, shape (m,)
        measured - predicted [Hz].
    normalised_residuals : numpy.ndarray, shape (m,)
        residuals / std.
    chi_square : float
        Sum of squared normalised residuals at the estimate.
    dof : int
        m - n.
    p_value : float
        P(chi2_dof >= chi_square); NaN for dof = 0 (nothing to check). A small value (< 0.01)
        says the data and the model (or the stated std) disagree.
    singular_values : numpy.ndarray, shape (n,)
        Of the weighted Jacobian in relative parameter changes, W^1/2 J diag(scale): 1/s is the
        1-sigma relative uncertainty of the corresponding combination of unknowns.
    weak_directions : numpy.ndarray, shape (n, n)
        Right singular vectors (rows, same order as ``singular_values``).
    identifiable : numpy.ndarray of bool, shape (n,)
        False for unknowns that take part in a combination the data do not determine.
    identifiability : tuple of str
        The same in words.
    method : str
        ``"exact inverse"`` or ``"weighted least squares"``.
    arm : Arm
        The arm with the estimates in it.
    notes : tuple of str
        How the model was evaluated (e.g. the coupled model's modes per link).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    estimate: np.ndarray
    start: np.ndarray
    covariance: np.ndarray
    standard_error: np.ndarray
    interval: np.ndarray
    interval_method: tuple[str, ...]
    linearised_interval: np.ndarray
    profile_interval: np.ndarray
    nonlinearity: np.ndarray
    measured: tuple
    predicted_hz: np.ndarray
    residuals_hz: np.ndarray
    normalised_residuals: np.ndarray
    chi_square: float
    dof: int
    p_value: float
    singular_values: np.ndarray
    weak_directions: np.ndarray
    identifiable: np.ndarray
    identifiability: tuple[str, ...]
    method: str
    arm: Arm = field(repr=False)
    notes: tuple[str, ...] = ()

    def value(self, name: str) -> float:
        """The estimate of unknown ``name``."""
        return float(self.estimate[self._index(name)])

    def _index(self, name: str) -> int:
        if name not in self.names:
            raise ParameterError(f"{name!r} was not identified; the unknowns are {list(self.names)}")
        return self.names.index(name)

    def to_uncertainty(self, names=None) -> Uncertainty:
        """The 95 % intervals as an :class:`~flexctrl.robustness.uncertainty.Uncertainty`.

        Its nominal arm is :attr:`arm` (the estimates lie inside every range).

        Raises
        ------
        ParameterError
            For an unknown whose interval is not finite (not determined by the data, or unbounded:
            e.g. a frequency whose upper 95 % end is above the rigid-joint limit).
        """
        names = self.names if names is None else tuple(names)
        ranges = {}
        for name in names:
            lo, hi = self.interval[self._index(name)]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"{name}: the 95 % interval [{lo:g}, {hi:g}] is not finite "
                                     f"({self.interval_method[self._index(name)]}); it cannot bound a robustness study")
            if name.startswith("payload_offset"):
                lo = max(lo, 0.0)
            elif lo <= 0:
                lo = 1e-12 * self.value(name)
            ranges[name] = (float(lo), float(hi))
        return Uncertainty(ranges)

    def summary(self) -> str:
        """Plain-text table of the estimates, intervals, chi-square check and identifiability."""
        lines = [f"identification ({self.method}) from {len(self.measured)} frequencies, {len(self.names)} unknowns"]
        lines.append(f"{'unknown':<22} {'estimate':>12} {'std error':>11} {'95 % interval':>27}  {'unit':<8} method")
        for k, name in enumerate(self.names):
            lo, hi = self.interval[k]
            lines.append(f"{name:<22} {self.estimate[k]:>12.6g} {self.standard_error[k]:>11.3g} "
                         f"[{lo:>11.6g}, {hi:>11.6g}]  {self.units[k]:<8} {self.interval_method[k]}")
        if self.dof > 0:
            verdict = "consistent" if self.p_value >= 0.01 else "INCONSISTENT (p < 0.01)"
            lines.append(f"chi-square {self.chi_square:.4g} on {self.dof} dof, p = {self.p_value:.3g}: {verdict}")
        else:
            lines.append(f"chi-square {self.chi_square:.3g} on 0 dof: exactly determined, no consistency check")
        lines += list(self.identifiability) + list(self.notes)
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """Plain dictionary (JSON-ready) of the numbers."""
        out = {}
        for k, name in enumerate(self.names):
            out[name] = dict(estimate=float(self.estimate[k]), standard_error=float(self.standard_error[k]),
                             interval=[float(v) for v in self.interval[k]], method=self.interval_method[k],
                             unit=self.units[k], identifiable=bool(self.identifiable[k]))
        return dict(unknowns=out, chi_square=self.chi_square, dof=self.dof, p_value=self.p_value,
                    method=self.method, singular_values=[float(s) for s in self.singular_values],
                    identifiability=list(self.identifiability),
                    residuals_hz=[float(r) for r in self.residuals_hz])


def identifiability_words(names, singular_values, vt, *, max_relative_std: float = 1.0):
    """Which unknowns the data cannot determine or separate, in words, and a per-unknown flag.

    A direction v (right singular vector, in relative changes of the unknowns) with singular value
    s is determined to a relative 1-sigma of 1/s. A direction with 1/s > ``max_relative_std`` (or
    s below 1e-10 s_max: no information at all) is weak; every unknown with a component above 0.1
    in a weak direction is flagged.
    """
    n = len(names)
    ok = np.ones(n, dtype=bool)
    words = []
    smax = float(np.max(singular_values)) if n else 0.0
    for s, v in zip(singular_values, vt):
        rel = math.inf if s <= 1e-10 * smax else 1.0 / s
        if rel <= max_relative_std:
            continue
        involved = [k for k in range(n) if abs(v[k]) > 0.1]
        v = v * (1.0 if v[involved[0]] >= 0 else -1.0)
        ok[involved] = False
        combo = " ".join(f"{'+' if v[k] >= 0 else '-'} {abs(v[k]):.2f} d{names[k]}" for k in involved)[2:]
        how = "not at all" if math.isinf(rel) else f"only to {rel:.3g} (relative, 1 sigma)"
        if len(involved) == 1:
            words.append(f"the data do not determine {names[involved[0]]}: its relative change is known {how}")
        else:
            words.append(f"the data cannot separate {' and '.join(names[k] for k in involved)}: the combination "
                         f"{combo} (relative changes) is determined {how}")
    if not words:
        words.append(f"identifiable: every combination of the unknowns is determined to better than "
                     f"{100 * max_relative_std:.0f} % (smallest singular value {float(np.min(singular_values)):.3g})")
    return ok, tuple(words)
