"""Everything measured of one controller at one sample of joint stiffness (one row of a sweep).

Per sample: stability (spectral radius of the sampled loop), the spectral abscissa and the least
damping ratio of its poles mapped to the s-plane (s = ln z / dt), stability-gated loop margins
(each actuator loop broken in turn with the others closed: gain and phase margins, and the disk
margin, from the loop's exact frequency response, :func:`loop_margins`), and optionally, from a
simulation of the design's manoeuvre on the linear truth plant, settling time, overshoot, residual
vibration, end-effector error and peak torque (:mod:`flexctrl.performance`).
"""

from __future__ import annotations

import math

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from ..controllers.base import LinearController
from ..performance import metrics as run_metrics
from ..simulation import simulate
from .closed_loop import _eigvals, check_delay, closed_loop_poles, delay_augmented  # noqa: F401 - _eigvals: callers import it here
from .truth import TruthPlants, sample_column, sample_items

__all__ = ["evaluate_sample", "loop_at_input", "loop_margins"]


def loop_at_input(controller: LinearController, Ad, Bd, Cs, i: int, *, delay: int = 0) -> control.StateSpace:
    """Loop transfer L_i(z) broken at actuator i (negative-feedback convention), others closed.

    A signal v injected at actuator i returns as the controller's command w_i; L_i = -w_i / v,
    so the loop is stable iff the Nyquist plot of L_i does not encircle -1 (with the other loops
    closed), and :func:`loop_margins` (L_i) are the classical margins of that loop. With
    ``delay`` samples of computation delay the loop runs through the delay buffers too (the
    break is at the controller's output, before the delay, so L_i contains it).
    """
    Ad, Bd, Cs = delay_augmented(np.asarray(Ad), np.asarray(Bd), np.asarray(Cs), delay)
    n = controller.n_joints
    ny = Cs.shape[0]
    Bcy, Dcy = controller.Bc[:, :ny], controller.Dc[:, :ny]
    S = np.eye(n)
    S[i, i] = 0.0
    e = np.zeros((n, 1))
    e[i, 0] = 1.0
    A = np.block([[Ad + Bd @ S @ Dcy @ Cs, Bd @ S @ controller.Cc], [Bcy @ Cs, controller.Ac]])
    B = np.vstack([Bd @ e, np.zeros((controller.Ac.shape[0], 1))])
    C = -np.hstack([Dcy[i] @ Cs, controller.Cc[i]])[None, :]
    return control.ss(A, B, C, np.zeros((1, 1)), controller.dt)


class _Response:
    """L(z) = C (z I - A)^-1 B of a SISO loop at points z: batched LU solves on A itself.

    Deliberately no transfer function (its coefficients lose every digit at 40 states) and no
    Hessenberg or eigen-decomposition shortcut: a loop broken at one actuator keeps that joint's
    rigid-body mode, a Jordan block at z = 1, and any similarity computed in floating point
    perturbs it by ~sqrt(eps) near z = 1 (seen: 4e-4 relative error at 0.01 rad/s, against
    1e-13 for the direct solve, checked in extended precision).
    """

    def __init__(self, A, B, C):
        self.A = np.asarray(A, float)
        self.B = np.asarray(B, float).astype(complex)
        self.C = np.asarray(C, float)

    def __call__(self, z):
        z = np.atleast_1d(np.asarray(z, complex))
        n = self.A.shape[0]
        out = np.empty(z.size, complex)
        ident = np.eye(n)
        for k in range(0, z.size, 128):
            zz = z[k:k + 128]
            x = np.linalg.solve(zz[:, None, None] * ident - self.A, np.broadcast_to(self.B, (zz.size, n, 1)))
            out[k:k + 128] = (self.C @ x)[:, 0, 0]
        return out


def _response(A, B, C, z):
    """L(z) at the points z (see :class:`_Response`)."""
    return _Response(A, B, C)(z)


def _frequency_grid(A, dt, n_log: int = 600, w_min: float = 1e-2):
    """Log grid on [w_min, pi/dt] rad/s, refined around every lightly damped pole of the loop."""
    nyq = math.pi / dt
    w = [np.geomspace(w_min, nyq, n_log)]
    with np.errstate(divide="ignore"):
        s = np.log(np.linalg.eigvals(A).astype(complex)) / dt
    s = s[np.isfinite(s) & (s.imag > 0)]
    for p in s:
        wn = abs(p)
        zeta = max(-p.real / wn, 1e-4) if wn > 0 else 1.0
        if zeta < 0.5:
            w.append(wn * (1.0 + zeta * np.linspace(-8.0, 8.0, 33)))
    w = np.concatenate(w)
    return np.unique(w[(w >= w_min) & (w <= nyq)])


def loop_margins(L: control.StateSpace) -> dict:
    """Gain, phase and disk margins of a discrete SISO loop L (negative feedback), from its exact
    frequency response on a grid refined around its poles, crossings refined by Brent's method.

    Returns
    -------
    dict
        ``gain_margin_db``: 20 log10 k of the critical gain factor k (L k crosses -1) nearest to
        1, positive for an increase, negative for a decrease (a conditionally stable loop); +inf
        without phase crossover. ``phase_margin_deg``: 180 deg + arg L at the gain crossover of
        smallest |margin|; +inf without gain crossover. ``disk_margin``: alpha = 1 / max |S - 1/2|,
        S = 1 / (1 + L) (symmetric disk, as ``control.disk_margins`` with skew 0).

    Notes
    -----
    ``control.stability_margins`` goes through a transfer function whose polynomial coefficients
    lose every digit at the orders of these loops (40 states): it reported, e.g., -0.008 dB for a
    loop that stays stable for gains in [0.5, 2]. Here the response is C (zI - A)^-1 B itself.
    """
    A, B, C, dt = np.asarray(L.A), np.asarray(L.B), np.asarray(L.C), float(L.dt)
    nyq = math.pi / dt
    w = _frequency_grid(A, dt)
    resp = _Response(A, B, C)
    H = resp(np.exp(1j * w * dt))

    def f(om):
        return resp(np.exp(1j * om * dt))[0]

    crit = []
    im = H.imag
    for k in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        if min(H.real[k], H.real[k + 1]) >= 0:
            continue
        try:
            om = scipy.optimize.brentq(lambda x: f(x).imag, w[k], w[k + 1], xtol=1e-12 * w[k], rtol=1e-13)
        except ValueError:  # pragma: no cover - sign change lost to rounding
            continue
        re = f(om).real
        if re < 0:
            crit.append(-1.0 / re)
    if w[-1] == nyq and H.real[-1] < 0:  # z = -1: L is real there
        crit.append(-1.0 / H.real[-1])
    crit = [k for k in crit if k > 0 and math.isfinite(k)]
    gm = min(crit, key=lambda k: abs(math.log(k))) if crit else math.inf
    pms = []
    mag = np.abs(H) - 1.0
    for k in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
        try:
            om = scipy.optimize.brentq(lambda x: abs(f(x)) - 1.0, w[k], w[k + 1], xtol=1e-12 * w[k], rtol=1e-13)
        except ValueError:  # pragma: no cover
            continue
        pm = math.degrees(np.angle(f(om))) + 180.0
        pms.append((pm + 180.0) % 360.0 - 180.0)
    pm = min(pms, key=abs) if pms else math.inf
    alpha = float(1.0 / np.max(np.abs(1.0 / (1.0 + H) - 0.5)))
    return {"gain_margin_db": 20.0 * math.log10(gm) if math.isfinite(gm) else math.inf,
            "phase_margin_deg": float(pm), "disk_margin": alpha}


_MARGIN_KEYS = ("gain_margin_db", "phase_margin_deg", "disk_margin")
#: errors of a margin computation that make it a failed margin (NaN and ``margins_failed``)
_MARGIN_ERRORS = (np.linalg.LinAlgError, ValueError, ArithmeticError)


def _nan_margins(n: int) -> dict:
    return {f"{k}{i + 1}": math.nan for i in range(n) for k in _MARGIN_KEYS}


def _margins(controller, Ad, Bd, Cs) -> dict:
    """Margin columns of every actuator loop, and ``margins_failed``: whether any could not be computed.

    A loop whose margins raise (a singular solve, a response that overflows) gets NaN margins and
    the flag, so a failed computation is never read as a margin (nor as an unstable loop: the
    row's ``stable`` says that).
    """
    out, failed = {}, False
    for i in range(controller.n_joints):
        try:
            with np.errstate(over="raise", invalid="raise"):
                m = loop_margins(loop_at_input(controller, Ad, Bd, Cs, i))
        except _MARGIN_ERRORS:
            m, failed = dict.fromkeys(_MARGIN_KEYS, math.nan), True
        out.update({f"{k}{i + 1}": m[k] for k in _MARGIN_KEYS})
    out["margins_failed"] = failed
    return out


def _pole_columns(z: np.ndarray, dt: float) -> dict:
    """stable, spectral_radius, spectral_abscissa, least_damping of the sampled loop's poles z."""
    rho = float(np.max(np.abs(z)))
    with np.errstate(divide="ignore"):  # a pole at z = 0 (deadbeat) is s = -inf: infinitely damped
        s = np.log(z) / dt  # z is complex (from _eigvals)
    osc = s[np.abs(s.imag) > 1e-6]
    return dict(stable=bool(rho < 1.0), spectral_radius=rho, spectral_abscissa=float(np.max(s.real)),
                least_damping=float(np.min(-osc.real / np.abs(osc))) if osc.size else math.inf)


def _eigen_part(controller: LinearController, plants: TruthPlants, stiffness: dict, delay: int = 0):
    """Stability columns of a row, plus the poles and the (delay-augmented) matrices the other parts reuse."""
    # the ZOH model in the plant's internal coordinates: similar to (Ad, Bd, C), so the same
    # closed-loop eigenvalues and loop transfer functions (margins), without transforming back
    Ad, Bd, C = plants.discrete_similar(stiffness, controller.dt)
    rows = [plants.output_names.index(s) for s in controller.sensors]
    Ad, Bd, Cs = delay_augmented(Ad, Bd, C[rows], delay)
    z = closed_loop_poles(controller, Ad, Bd, Cs)
    row = {sample_column(k): float(v) for k, v in sample_items(stiffness)}
    row.update(_pole_columns(z, controller.dt), delay=int(delay))
    return row, z, Ad, Bd, Cs


def _eigen_rows(controller: LinearController, plants: TruthPlants, samples) -> tuple[list, np.ndarray]:
    """The stability columns of many samples at once (the sweeps' eigen-only fast path), and the poles.

    No computation delay (the sweeps take the per-sample path when there is one).

    The rows of :func:`_eigen_part` (equal to rounding), with the truth plants discretised as a
    stack (:meth:`TruthPlants.discrete_similar_batch`), the loop matrices assembled as a stack
    and their eigenvalues from one batched LAPACK call: per-call overheads paid once per chunk.
    """
    Ad, Bd, C = plants.discrete_similar_batch(samples, controller.dt)
    rows = [plants.output_names.index(s) for s in controller.sensors]
    Cs = C[:, rows]
    n, nc = Ad.shape[1], controller.Ac.shape[0]
    Dcy = controller.Dc[:, :len(rows)]
    A = np.empty((Ad.shape[0], n + nc, n + nc))
    with np.errstate(over="ignore", invalid="ignore"):  # an overflowed loop: eigvals refuses it (LinAlgError)
        A[:, :n, :n] = Ad + Bd @ (Dcy @ Cs) if Dcy.any() else Ad
        A[:, :n, n:] = Bd @ controller.Cc
        A[:, n:, :n] = controller.Bc[:, :len(rows)] @ Cs
    A[:, n:, n:] = controller.Ac
    z = np.linalg.eigvals(A).astype(complex)
    # the columns of _pole_columns, elementwise the same operations, on the whole stack at once
    rho = np.max(np.abs(z), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / controller.dt
        zeta = np.where(np.abs(s.imag) > 1e-6, -s.real / np.abs(s), np.inf)
    abscissa = np.max(s.real, axis=1)
    least = np.min(zeta, axis=1)
    out = []
    for k, sample in enumerate(samples):
        row = {sample_column(key): float(v) for key, v in sample_items(sample)}
        row.update(stable=bool(rho[k] < 1.0), spectral_radius=float(rho[k]), spectral_abscissa=float(abscissa[k]),
                   least_damping=float(least[k]), delay=0)
        out.append(row)
    return out, z


def _other_parts(controller, plants, stiffness, row, Ad, Bd, Cs, *, margins, maneuver, t_final, torque_limit,
                 delay=0):
    # (Ad, Bd, Cs) come from _eigen_part, already augmented with the delay buffers
    n = controller.n_joints
    if margins:
        if row["stable"]:
            row.update(_margins(controller, Ad, Bd, Cs))
        else:  # not computed: an unstable loop has no margins (``stable`` says why they are NaN)
            row.update(_nan_margins(n), margins_failed=False)
    if maneuver is not None:
        keys = [f"settling_time{i + 1}" for i in range(n)] + [f"overshoot{i + 1}" for i in range(n)] + \
               [f"residual_vibration_peak{j + 1}" for j in range(n)] + ["ee_error"] + \
               [f"peak_torque{i + 1}" for i in range(n)]
        if row["stable"]:
            res = simulate(controller, plants.linear_plant(stiffness), t_final=t_final or 3 * maneuver.duration + 1.0,
                           reference=maneuver, torque_limit=torque_limit, delay=delay)
            m = run_metrics(res, maneuver)  # a diverged run has NaN figures
            vals = list(m.settling_time) + list(m.overshoot) + list(m.residual_vibration_peak) + [m.ee_error] + \
                list(m.peak_torque)
            row.update(dict(zip(keys, (float(v) for v in vals))))
        else:
            row.update({k: math.nan for k in keys})
    return row


def evaluate_sample(controller: LinearController, plants: TruthPlants, stiffness: dict, *, margins: bool = True,
                    maneuver=None, t_final: float | None = None, torque_limit=None, delay: int = 0) -> dict:
    """Measure ``controller`` on the truth plant with joint stiffnesses ``stiffness`` {joint: sigma}.

    ``delay``: whole samples of computation delay between sampling y[k] and applying u[k] (>= 0;
    :func:`~flexctrl.robustness.closed_loop.delay_augmented`); it enters the eigenvalues, the
    loops broken at each input (margins) and the simulation.

    Returns
    -------
    dict
        ``sigma<j>`` [N m/rad] for each given joint; ``delay`` [samples]; ``stable`` (bool); ``spectral_radius`` [-];
        ``spectral_abscissa`` [1/s] (max Re of ln(z)/dt); ``least_damping`` [-] (min damping ratio
        of the oscillatory poles); if ``margins`` and stable, ``gain_margin_db<i>``,
        ``phase_margin_deg<i>`` and ``disk_margin<i>`` per actuator loop (NaN when unstable) and
        ``margins_failed`` (bool: a stable loop's margin could not be computed, so it is NaN); if
        ``maneuver`` and stable, from a run of ``t_final`` seconds on the linear truth plant
        (:func:`flexctrl.performance.metrics`, NaN if not settled, undefined or diverged):
        ``settling_time<i>`` [s], ``overshoot<i>`` [%], ``residual_vibration_peak<j>`` [m],
        ``ee_error`` [m], ``peak_torque<i>`` [N m].
    """
    d = check_delay(delay)
    row, _, Ad, Bd, Cs = _eigen_part(controller, plants, stiffness, d)
    return _other_parts(controller, plants, stiffness, row, Ad, Bd, Cs, margins=margins, maneuver=maneuver,
                        t_final=t_final, torque_limit=torque_limit, delay=d)
