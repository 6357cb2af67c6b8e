"""Weighted least squares on certified natural frequencies: :func:`identify_stiffness`.

Given measured frequencies f_k with standard deviations s_k, the estimate minimises

    chi2(p) = sum_k ((f_k - f_k(p)) / s_k)^2

over the unknowns p, with the exact Jacobian of the forward model (:mod:`.model`: implicit function
theorem on eq. 25 for clamped links, eigenvalue derivatives for the coupled arm). The search runs in
log coordinates for positive quantities (:mod:`.unknowns`) with scipy's trust-region least squares;
with coupled-arm modes the modal basis is re-centred on the estimate until it stops moving.

Uncertainty. The covariance is the linearised (J^T W J)^-1 (W = diag(1/s^2), the std taken as
known). For each unknown the profile chi-square (the others re-optimised) is evaluated at the ends
of the linearised 95 % interval; where its increase differs from chi2_1(0.95) = 3.84 by more than
10 %, the linearisation is not trusted and the profile-likelihood interval
{p_k : min chi2 - chi2_min <= 3.84} is reported instead. One unknown and one frequency is solved
exactly (a closed form for a joint stiffness from its own clamped link, eq. 25 being linear in K;
otherwise a bracketed root find of the monotone certified frequency), and its interval is the exact
inverse image of f +- 1.96 s.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize
import scipy.stats

from ..errors import ParameterError, SolverError
from ..models.lumping import LumpingPolicy
from ..params import Arm
from .frequencies import ClampedLinkMode, check_measured
from .link import joint_stiffness_from_frequency, link_frequency_limits
from .model import FrequencyModel
from .results import Identification, _unit, identifiability_words
from .unknowns import arm_with, is_log, resolve_unknowns, values_of

__all__ = ["identify_stiffness", "CHI2_95"]

#: chi-square quantile of one degree of freedom at 95 %
CHI2_95 = float(scipy.stats.chi2.ppf(0.95, 1))
_Z95 = float(scipy.stats.norm.ppf(0.975))


def _to_x(names, p):
    return np.array([math.log(v) if is_log(n) else v for n, v in zip(names, p)])


def _to_p(names, x):
    return np.array([math.exp(v) if is_log(n) else v for n, v in zip(names, x)])


class _Problem:
    """Residuals and chi-square of the fit in the solver's coordinates x."""

    def __init__(self, model: FrequencyModel, f, s):
        self.model, self.f, self.s = model, f, s
        self.names = model.names

    def residual(self, x):
        pred, _ = self.model.evaluate(_to_p(self.names, x), gradient=False)
        return (pred - self.f) / self.s

    def jacobian(self, x):
        p = _to_p(self.names, x)
        _, J = self.model.evaluate(p, gradient=True)
        scale = np.array([v if is_log(n) else 1.0 for n, v in zip(self.names, p)])  # dp/dx
        return J * scale / self.s[:, None]

    def solve(self, x0, *, fixed: dict | None = None):
        """Minimise chi2 from x0 with the unknowns in ``fixed`` {index: x} held; returns (x, chi2)."""
        fixed = fixed or {}
        free = [k for k in range(len(x0)) if k not in fixed]

        def full(xf):
            x = np.array(x0, dtype=float)
            x[free] = xf
            for k, v in fixed.items():
                x[k] = v
            return x

        if not free:
            x = full(np.zeros(0))
            return x, float(np.sum(self.residual(x) ** 2))
        lb = np.array([-np.inf if is_log(self.names[k]) else 0.0 for k in free])
        start = np.clip(np.asarray(x0, float)[free], lb, None)
        try:
            res = scipy.optimize.least_squares(lambda xf: self.residual(full(xf)),
                                               start, jac=lambda xf: self.jacobian(full(xf))[:, free],
                                               bounds=(lb, np.inf), method="trf", x_scale="jac",
                                               ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=200)
        except ParameterError as exc:  # a step to an inadmissible body, e.g. payload inertia < 0
            raise SolverError(f"weighted least squares left the admissible parameters: {exc}") from exc
        if res.status <= 0:
            raise SolverError(f"weighted least squares did not converge: {res.message}")
        x = full(res.x)
        return x, float(np.sum(res.fun**2))


def _fit(problem: _Problem, x0):
    """WLS with re-centring of the coupled model's basis on the estimate (a fixed point)."""
    x = np.asarray(x0, float)
    for _ in range(8):
        x_new, chi2 = problem.solve(x)
        moved = np.max(np.abs(x_new - x)) if problem.model.has_coupled else 0.0
        x = x_new
        if not problem.model.has_coupled or moved < 1e-10:
            return x, chi2
        problem.model.recentre(_to_p(problem.names, x))
    return x, float(np.sum(problem.residual(x) ** 2))


def _exact_inverse(problem: _Problem, arm: Arm, meas, x0, target: float) -> float:
    """The single unknown at which the single frequency equals ``target`` [Hz]; NaN where unattainable."""
    name = problem.names[0]
    mode = meas.mode
    lumping = problem.model.lumping
    if isinstance(mode, ClampedLinkMode) and name == f"joint_stiffness{mode.link}":
        f_pin, f_rigid = link_frequency_limits(arm, mode.link, mode.mode, lumping=lumping)
        if not f_pin < target < f_rigid:
            return math.nan
        return joint_stiffness_from_frequency(arm, mode.link, mode.mode, target, lumping=lumping)

    def g(x):
        return float(problem.model.evaluate(_to_p(problem.names, [x]), gradient=False)[0][0]) - target

    x = float(x0[0])
    for _ in range(8):  # root of the (re-centred) model until the basis sits at the root
        lo = hi = x
        glo = ghi = g(x)
        step = 0.25 if is_log(name) else max(abs(x), 1e-3)
        for _ in range(60):  # expand a bracket around the start until the sign changes
            if glo * ghi <= 0:
                break
            lo, hi = lo - step, hi + step
            if not is_log(name):
                lo = max(lo, 0.0)
            try:
                glo, ghi = g(lo), g(hi)
            except (ParameterError, SolverError):
                return math.nan
            step *= 1.6
        else:
            return math.nan
        x_new = scipy.optimize.brentq(g, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        done = not problem.model.has_coupled or abs(x_new - x) < 1e-13 * max(1.0, abs(x))
        x = x_new
        if done:
            break
        problem.model.recentre(_to_p(problem.names, [x]))
    return float(_to_p(problem.names, [x])[0])


def _profile_delta(problem: _Problem, x_hat, chi2_min: float, k: int, xk: float) -> float:
    """Increase of the profile chi-square with unknown k held at x-coordinate xk (inf if inadmissible)."""
    try:
        return problem.solve(x_hat, fixed={k: xk})[1] - chi2_min
    except (ParameterError, SolverError):
        return math.inf


def _profile_interval(problem: _Problem, x_hat, chi2_min: float, k: int, width: float) -> np.ndarray:
    """Profile-likelihood 95 % interval of unknown k, searched outward from x_hat[k] +- width."""
    name = problem.names[k]
    ends = []
    for side in (-1.0, 1.0):
        inside, d = x_hat[k], width
        for _ in range(30):
            out = x_hat[k] + side * d
            if not is_log(name) and out <= 0.0:
                out = 0.0
            delta = _profile_delta(problem, x_hat, chi2_min, k, out)
            if delta > CHI2_95 or out == 0.0:
                break
            inside, d = out, 2.0 * d
        if delta <= CHI2_95:  # never left the region: unbounded (or bounded by offset >= 0)
            ends.append(0.0 if (not is_log(name) and out == 0.0) else side * math.inf)
            continue
        root = scipy.optimize.brentq(lambda x: _profile_delta(problem, x_hat, chi2_min, k, x) - CHI2_95,
                                     min(inside, out), max(inside, out), xtol=1e-12, rtol=1e-10)
        ends.append(float(_to_p((name,), [root])[0]))
    if is_log(name):
        ends = [0.0 if e == -math.inf else e for e in ends]
    return np.array(ends)


def _check_inputs(arm, measured, unknowns, joints, n_modes, lumping, nonlinearity_tolerance):
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(arm).__name__}")
    items = check_measured(measured, arm)
    names = resolve_unknowns(arm, unknowns, joints)
    if len(items) < len(names):
        raise ParameterError(f"too few frequencies: {len(items)} measured for {len(names)} unknowns "
                             f"{list(names)}; measure at least as many modes as unknowns")
    if lumping is not None and not isinstance(lumping, LumpingPolicy):
        raise ParameterError(f"lumping must be a LumpingPolicy or None, got {type(lumping).__name__}")
    if not (isinstance(nonlinearity_tolerance, (int, float)) and 0 < nonlinearity_tolerance < 1):
        raise ParameterError(f"nonlinearity_tolerance must be in (0, 1), got {nonlinearity_tolerance!r}")
    return items, names


def identify_stiffness(arm: Arm, measured, *, unknowns=("joint_stiffness",), joints=None, n_modes=6,
                       lumping: LumpingPolicy | None = None, nonlinearity_tolerance: float = 0.1,
                       max_relative_std: float = 1.0) -> Identification:
    """Joint stiffness (and payload, EI) from measured natural frequencies, with 95 % intervals.

    Parameters
    ----------
    arm : Arm
        Every known parameter; the unknowns' values in it are the fit's start.
    measured : sequence of MeasuredFrequency
        Frequencies [Hz] with standard deviations, each tagged with its problem
        (:class:`~.frequencies.ClampedLinkMode` or :class:`~.frequencies.CoupledArmMode`).
    unknowns : sequence of str
        Parameter names (:mod:`flexctrl.robustness.uncertainty`): ``joint_stiffness<j>``,
        ``flexural_rigidity<j>``, ``payload_mass``, ``payload_inertia``, ``payload_offset``; a
        per-link kind without its number means that kind at every joint in ``joints``.
    joints : int or sequence of int, optional
        1-based joints for unnumbered per-link kinds (default: all).
    n_modes : int or sequence of int
        Modes per link of the coupled model (coupled-arm measurements only).
    lumping : LumpingPolicy, optional
        Tip bodies of the clamped-link problems (default: the models' default).
    nonlinearity_tolerance : float
        Relative chi-square deviation at the linearised interval's ends above which the profile
        likelihood interval is reported instead.
    max_relative_std : float
        A combination of unknowns known only to a relative 1-sigma worse than this is "not
        determined" (:func:`~.results.identifiability_words`).

    Returns
    -------
    Identification

    Raises
    ------
    ParameterError
        Bad input; fewer frequencies than unknowns; or a frequency no admissible parameters can
        produce (the message names the measurement and the attainable range).
    SolverError
        If the least-squares search fails.
    """
    items, names = _check_inputs(arm, measured, unknowns, joints, n_modes, lumping, nonlinearity_tolerance)
    _check_attainable(arm, items, names, lumping)
    f = np.array([m.frequency_hz for m in items])
    s = np.array([m.std_hz for m in items])
    model = FrequencyModel(arm, items, names, n_modes=n_modes, lumping=lumping)
    problem = _Problem(model, f, s)
    p0 = values_of(arm, names)
    model.recentre(p0)
    exact = len(names) == 1 and len(items) == 1
    if exact:
        p_hat = _exact_inverse(problem, arm, items[0], _to_x(names, p0), f[0])
        if not math.isfinite(p_hat):
            raise ParameterError(f"{items[0].mode.describe()}: no value of {names[0]} produces "
                                 f"{f[0]:.6g} Hz; check the mode number and the known parameters")
        x_hat = _to_x(names, [p_hat])
        model.recentre([p_hat])
        chi2 = float(np.sum(problem.residual(x_hat) ** 2))
    else:
        x_hat, chi2 = _fit(problem, _to_x(names, p0))
    return _assemble(problem, arm, items, names, x_hat, chi2, exact, nonlinearity_tolerance, max_relative_std)


def _check_attainable(arm, items, names, lumping) -> None:
    """Clamped-link frequencies outside what any joint stiffness can give, when only stiffness is unknown."""
    for m in items:
        if not isinstance(m.mode, ClampedLinkMode):
            continue
        own = f"joint_stiffness{m.mode.link}"
        others = [n for n in names if n != own]
        if own not in names or any(not n.startswith("joint_stiffness") for n in others):
            continue
        f_pin, f_rigid = link_frequency_limits(arm, m.mode.link, m.mode.mode, lumping=lumping)
        if m.frequency_hz >= f_rigid or m.frequency_hz <= f_pin:
            side = "above the rigid-joint limit" if m.frequency_hz >= f_rigid else "below the pinned-joint limit"
            raise ParameterError(
                f"{m.mode.describe()}: the measured {m.frequency_hz:.6g} Hz is {side}: every joint stiffness "
                f"0 <= sigma < inf gives {f_pin:.6g} Hz < f < {f_rigid:.6g} Hz (sigma -> inf bounds the "
                "frequencies from above); check the mode number, EI, density and payload, or the measurement")


def _assemble(problem, arm, items, names, x_hat, chi2, exact, tol, max_relative_std) -> Identification:
    model, f, s = problem.model, problem.f, problem.s
    p_hat = _to_p(names, x_hat)
    pred, J = model.evaluate(p_hat)
    n, m = len(names), len(items)
    Jw = J / s[:, None]
    scale = np.array([abs(v) if (is_log(k) or v != 0) else 0.01 for k, v in zip(names, p_hat)])
    _, sv, vt = np.linalg.svd(Jw * scale, full_matrices=False)
    identifiable, words = identifiability_words(names, sv, vt, max_relative_std=max_relative_std)
    cov = np.full((n, n), np.nan)
    if np.all(identifiable):
        cov = np.linalg.inv(Jw.T @ Jw)
    else:
        ok = np.flatnonzero(identifiable)
        if ok.size:  # the determined unknowns, others held (their covariance is not finite)
            cov[np.ix_(ok, ok)] = np.linalg.inv(Jw[:, ok].T @ Jw[:, ok])
    se = np.sqrt(np.diag(cov))
    # linearised in the fit's coordinates: log for positive quantities (never below 0), else linear
    se_x = np.array([e / v if is_log(k) else e for k, e, v in zip(names, se, p_hat)])
    lin = np.array([_to_p((k,), [x - _Z95 * e])[0] for k, x, e in zip(names, x_hat, se_x)])
    lin = np.column_stack([lin, [_to_p((k,), [x + _Z95 * e])[0] for k, x, e in zip(names, x_hat, se_x)]])
    if any(not is_log(k) for k in names):
        lin[:, 0] = np.where([is_log(k) for k in names], lin[:, 0], np.maximum(lin[:, 0], 0.0))
    prof = np.full((n, 2), np.nan)
    nonlin = np.full(n, np.nan)
    interval, methods = lin.copy(), ["linearised"] * n
    if exact:
        grows = J[0, 0] > 0  # frequency increasing in the unknown: f - 1.96 s gives the lower end
        lo = _exact_end(problem, arm, items[0], x_hat, f[0], s[0], -1 if grows else 1)
        hi = _exact_end(problem, arm, items[0], x_hat, f[0], s[0], 1 if grows else -1)
        prof[0] = interval[0] = (lo, hi)
        methods = ["exact inverse"]
        nonlin[0] = 0.0
    else:
        for k in range(n):
            if not identifiable[k]:
                interval[k], methods[k] = (np.nan, np.nan), "not determined"
                continue
            deltas = [_profile_delta(problem, x_hat, chi2, k, _to_x((names[k],), [v])[0]) for v in lin[k]]
            nonlin[k] = max(abs(d / CHI2_95 - 1.0) for d in deltas)
            if nonlin[k] > tol:
                prof[k] = _profile_interval(problem, x_hat, chi2, k, _Z95 * se_x[k])
                interval[k], methods[k] = prof[k], "profile likelihood"
    dof = m - n
    p_value = float(scipy.stats.chi2.sf(chi2, dof)) if dof > 0 else math.nan
    notes = ()
    if model.has_coupled:
        notes = (f"coupled-arm frequencies: Ritz model with n_modes={model.n_modes} per link, basis of the "
                 "clamped-shaft modes at the estimate",)
    return Identification(
        names=names, units=tuple(_unit(k) for k in names), estimate=p_hat, start=values_of(arm, names),
        covariance=cov, standard_error=se, interval=interval, interval_method=tuple(methods),
        linearised_interval=lin, profile_interval=prof, nonlinearity=nonlin, measured=tuple(items),
        predicted_hz=pred, residuals_hz=f - pred, normalised_residuals=(f - pred) / s, chi_square=chi2,
        dof=dof, p_value=p_value, singular_values=sv, weak_directions=vt, identifiable=identifiable,
        identifiability=words, method="exact inverse" if exact else "weighted least squares",
        arm=arm_with(arm, names, p_hat), notes=notes)


def _exact_end(problem, arm, meas, x_hat, f, s, side) -> float:
    """End of the exact-inverse interval: the unknown at f + side 1.96 s (inf/0 if unattainable)."""
    v = _exact_inverse(problem, arm, meas, x_hat, f + side * _Z95 * s)
    problem.model.recentre(_to_p(problem.names, x_hat))
    if math.isfinite(v):
        return v
    grows_with_f = side > 0
    return math.inf if grows_with_f == (problem.jacobian(x_hat)[0, 0] > 0) else 0.0
