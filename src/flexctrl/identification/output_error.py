"""Output-error fit of joint stiffnesses and modal damping directly to a torque/encoder record.

For records whose resonances are not separable as peaks. The model is the coupled arm linearised at
the record's configuration (no gravity), in the fixed modal basis of :mod:`.coupled`:

    M q'' + D(zeta) q' + K(sigma) q = B tau,    y = C q,

with K(sigma) = K_ref + sum_j (sigma_j - sigma_j,ref) b_j b_j^T (exact in that basis) and
D = diag(0, 2 zeta_i omega_ij m_i) (:class:`flexctrl.models.arm.ArmDynamics`). The input is held over
each sample (zero-order hold): the exact discretisation (Ad, Bd) is a CasADi expression of the
unknowns (matrix exponential by scaling and squaring), and the record is propagated by
``mapaccum``, so the simulated outputs are differentiable in the unknowns (single shooting). The
minimisation is Gauss-Newton (scipy's trust-region least squares) on the residuals and their exact
Jacobian, both evaluated by CasADi (forward-mode automatic differentiation through the record;
IPOPT with a limited-memory Hessian was tried and stalled on this badly scaled problem):

    1/2 sum_k sum_c ((y_sim,c[k] - y_c[k]) / s_c)^2

over log sigma and zeta (0 <= zeta < 1). The record must start at rest at the configuration; the
outputs are taken as the model defines them (hub angles absolute, equal to the configuration at rest). After convergence the basis is moved to the
estimate and the fit repeated until it no longer moves (as :func:`~.fit.identify_stiffness` does).
Noise levels s_c are estimated from the residuals (so the fit weighs the channels by their own
noise), and the covariance is the Gauss-Newton (J^T W J)^-1 with those levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize

from ..errors import ParameterError, SolverError
from ..models.linearize import coupled_model
from ..params import Arm
from .unknowns import arm_with

__all__ = ["OutputErrorFit", "output_error_fit"]

_Z95 = 1.959963984540054


@dataclass(frozen=True, kw_only=True, eq=False)
class OutputErrorFit:
    """Result of :func:`output_error_fit`.

    Attributes
    ----------
    names : tuple of str
        ``joint_stiffness<j>`` [N m/rad] and ``damping_ratio<i>`` [-] estimated.
    estimate, standard_error : numpy.ndarray, shape (n,)
    interval : numpy.ndarray, shape (n, 2)
        Linearised 95 % intervals (in log sigma for stiffnesses, in zeta for damping ratios).
    covariance : numpy.ndarray, shape (n, n)
    noise_std : numpy.ndarray, shape (n_y,)
        Residual standard deviation of each output [output unit].
    outputs : tuple of str
    t : numpy.ndarray, shape (N,)
    simulated : numpy.ndarray, shape (N, n_y)
        Model outputs at the estimate [output units] (rest values added back).
    iterations : int
        Residual evaluations of the last pass.
    arm : Arm
        The arm with the estimates.
    """

    names: tuple[str, ...]
    estimate: np.ndarray
    standard_error: np.ndarray
    interval: np.ndarray
    covariance: np.ndarray
    noise_std: np.ndarray
    outputs: tuple[str, ...]
    t: np.ndarray
    simulated: np.ndarray
    iterations: int
    arm: Arm


def _check_record(arm, t, u, y, outputs):
    t = np.asarray(t, float)
    u = np.asarray(u, float).reshape(t.size, -1) if np.size(u) == t.size * arm.n_links else None
    if u is None or u.shape[1] != arm.n_links:
        raise ParameterError(f"u must hold one torque column per joint ({arm.n_links}) and {t.size} rows")
    y = np.asarray(y, float)
    y = y[:, None] if y.ndim == 1 else y
    if y.shape != (t.size, len(outputs)):
        raise ParameterError(f"y must have shape ({t.size}, {len(outputs)}) for outputs {list(outputs)}, got {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ParameterError("the record must be finite (no NaN or inf samples)")
    dt = np.diff(t)
    if t.size < 20 or np.any(dt <= 0) or np.max(np.abs(dt - dt.mean())) > 1e-6 * dt.mean():
        raise ParameterError("t must be uniformly sampled, increasing, with at least 20 samples")
    return t, u, y, float(dt.mean())


def _zoh_expm(A, B, dt: float, omega_max: float):
    """Zero-order hold (Ad, Bd) = blocks of expm([[A, B], [0, 0]] dt) as a CasADi expression.

    Scaling and squaring: the block is divided by 2^s until its norm (~omega_max dt) is below 1/2,
    exponentiated by its Taylor series to order 12 (remainder < 0.5^13 / 13! ~ 1e-14), then squared
    s times; exact to rounding, and differentiable in the unknowns by CasADi.
    """
    n, m = B.shape
    E = ca.vertcat(ca.horzcat(A, B), ca.DM.zeros(m, n + m)) * dt
    s = max(0, math.ceil(math.log2(max(omega_max * dt, 1e-12) / 0.5)) + 1)
    E = E / 2.0**s
    F = ca.DM.eye(n + m)
    term = ca.DM.eye(n + m)
    for k in range(1, 13):
        term = term @ E / k
        F = F + term
    for _ in range(s):
        F = F @ F
    return F[:n, :n], F[:n, n:]


class _Simulator:
    """The record's simulated outputs as a CasADi function of the unknowns (basis fixed at ``arm``)."""

    def __init__(self, arm, joints, damping_links, configuration, n_modes, outputs, dt, n_samples):
        cm = coupled_model(arm, configuration, n_modes=n_modes)
        dyn, lay = cm.dynamics, cm.dynamics.symbolic.layout
        n, nq = arm.n_links, cm.M.shape[0]
        rows = [cm.ss.output_labels.index(o) for o in outputs]
        C = np.asarray(cm.Cq)[rows]
        Minv = np.linalg.inv(cm.M)
        theta = ca.SX.sym("theta", len(joints) + len(damping_links))
        K = ca.DM(cm.K)
        D = ca.DM.zeros(nq, nq)
        offsets = np.cumsum([n] + list(dyn.n_modes))
        for c, j in enumerate(joints):  # theta[c] = log sigma_j
            i = j - 1
            b = np.zeros(nq)
            b[offsets[i]:offsets[i + 1]] = dyn.parameters[lay.links[i]["dphi_base"]] / arm.links[i].length
            K = K + (ca.exp(theta[c]) - arm.links[i].joint_stiffness) * ca.DM(np.outer(b, b))
        self.omega_max = float(np.sqrt(np.max(np.linalg.eigvals(Minv @ cm.K).real)))
        for c, i in enumerate(damping_links):  # theta[len(joints) + c] = zeta_i
            d = np.zeros(nq)
            d[offsets[i - 1]:offsets[i]] = 2.0 * dyn.modal_frequencies[i - 1] * arm.links[i - 1].mass
            D = D + theta[len(joints) + c] * ca.DM(np.diag(d))
        A = ca.vertcat(ca.horzcat(ca.DM.zeros(nq, nq), ca.DM.eye(nq)),
                       ca.horzcat(-ca.DM(Minv) @ K, -ca.DM(Minv) @ D))
        B = ca.DM(np.vstack([np.zeros((nq, n)), Minv[:, :n]]))
        Ad, Bd = _zoh_expm(A, B, dt, self.omega_max)
        discretise = ca.Function("zoh", [theta], [Ad, Bd])
        x, uk = ca.MX.sym("x", 2 * nq), ca.MX.sym("u", n)
        Ad_s, Bd_s = ca.MX.sym("Ad", 2 * nq, 2 * nq), ca.MX.sym("Bd", 2 * nq, n)
        step = ca.Function("step", [x, uk, Ad_s, Bd_s], [Ad_s @ x + Bd_s @ uk])
        U = ca.MX.sym("U", n, n_samples)
        th = ca.MX.sym("th", theta.size1())
        Ad_th, Bd_th = discretise(th)
        X = step.mapaccum(n_samples)(ca.MX.zeros(2 * nq), U, Ad_th, Bd_th)
        Xk = ca.horzcat(ca.MX.zeros(2 * nq), X[:, :-1])  # y[k] is measured before u[k] acts
        Y = ca.DM(np.hstack([C, np.zeros_like(C)])) @ Xk
        self.outputs_fn = ca.Function("y_sim", [th, U], [Y])
        self.theta, self.U, self.Y = th, U, Y


def output_error_fit(arm: Arm, t, u, y, *, outputs, configuration=None, joints=None, fit_damping: bool = True,
                     n_modes=3, max_iter: int = 200) -> OutputErrorFit:
    """Joint stiffnesses and modal damping ratios fitted to a torque/encoder record (output error).

    Parameters
    ----------
    arm : Arm
        Known parameters; its joint stiffnesses and damping ratios are the start.
    t : array_like, shape (N,)
        Uniform sample times [s].
    u : array_like, shape (N, n_links)
        Applied joint torques [N m], held over each sample.
    y : array_like, shape (N, n_y)
        Measured outputs named by ``outputs`` (model output names, e.g. ``theta1``,
        ``joint_deflection2``), starting at rest.
    outputs : sequence of str
    configuration : array_like, optional
        Joint angles [rad] of the record (default: all zero).
    joints : sequence of int, optional
        1-based joints whose stiffness is fitted (default: all).
    fit_damping : bool
        Also fit each link's modal damping ratio.
    n_modes : int or sequence of int
        Modes per link of the model.
    max_iter : int
        Residual evaluations per pass.

    Raises
    ------
    ParameterError
        Bad record (shapes, non-finite, non-uniform), unknown outputs, or gravity.
    SolverError
        If the least-squares search fails.
    """
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(arm).__name__}")
    if arm.gravity > 0:
        raise ParameterError("output_error_fit needs an arm without gravity (gravity = 0)")
    outputs = tuple(outputs)
    t, u, y, dt = _check_record(arm, t, u, y, outputs)
    configuration = tuple([0.0] * arm.n_links if configuration is None else np.ravel(configuration).tolist())
    joints = tuple(range(1, arm.n_links + 1)) if joints is None else tuple(joints)
    damping_links = tuple(range(1, arm.n_links + 1)) if fit_damping else ()
    names = tuple(f"joint_stiffness{j}" for j in joints) + tuple(f"damping_ratio{i}" for i in damping_links)
    from ..models.arm import arm_dynamics

    dyn0 = arm_dynamics(arm, n_modes=n_modes)
    x_rest = np.concatenate([configuration, np.zeros(2 * dyn0.n_q - arm.n_links)])
    unknown_outputs = [o for o in outputs if o not in dyn0.output_names]
    if unknown_outputs:
        raise ParameterError(f"unknown output(s) {unknown_outputs}; the model's outputs are {list(dyn0.output_names)}")
    y0 = np.asarray(dyn0.outputs(x_rest)).ravel()[[dyn0.output_names.index(o) for o in outputs]]
    Ym = (y - y0).T
    scale = np.maximum(np.std(Ym, axis=1), 1e-300)
    values = np.array([arm.links[j - 1].joint_stiffness for j in joints]
                      + [max(arm.links[i - 1].damping_ratio, 1e-3) for i in damping_links])
    ref = arm
    for _ in range(4):
        sim = _Simulator(ref, joints, damping_links, configuration, n_modes, outputs, dt, t.size)
        th0 = np.concatenate([np.log(values[:len(joints)]), values[len(joints):]])
        W = ca.DM(np.repeat(1.0 / scale[:, None], t.size, axis=1))
        r = ca.vec((sim.Y - ca.DM(Ym)) * W)
        rj = ca.Function("r_J", [sim.theta, sim.U], [r, ca.jacobian(r, sim.theta)])
        U = ca.DM(u.T)
        cache = {}

        def eval_rj(theta_, cache=cache, rj=rj, U=U):
            key = theta_.tobytes()
            if key not in cache:
                cache.clear()
                rv, Jv = rj(theta_, U)
                cache[key] = (np.asarray(rv).ravel(), np.asarray(Jv))
            return cache[key]

        lb = [-np.inf] * len(joints) + [0.0] * len(damping_links)
        ub = [np.inf] * len(joints) + [0.99] * len(damping_links)
        sol = scipy.optimize.least_squares(lambda q: eval_rj(q)[0], th0, jac=lambda q: eval_rj(q)[1],
                                           bounds=(lb, ub), method="trf", x_scale="jac", max_nfev=max_iter,
                                           xtol=1e-12, ftol=1e-12, gtol=1e-10)
        if sol.status <= 0:
            raise SolverError(f"output-error fit did not converge: {sol.message}")
        iterations = int(sol.nfev)
        scale = np.sqrt(np.mean(sol.fun.reshape(t.size, -1) ** 2, axis=0)) * scale  # next pass: the noise
        th = sol.x
        new = np.concatenate([np.exp(th[:len(joints)]), th[len(joints):]])
        moved = np.max(np.abs(new - values) / np.maximum(np.abs(values), 1e-6))
        values = new
        ref = arm_with(arm, names, values)
        if moved < 1e-6:  # well inside the standard errors
            break
    # covariance with each channel weighed by its own residual noise
    J_fn = ca.Function("J", [sim.theta, sim.U], [ca.jacobian(ca.vec(sim.Y), sim.theta), sim.Y])
    Jm, Ys = (np.asarray(v) for v in J_fn(th, ca.DM(u.T)))
    res = Ys - Ym
    noise = np.sqrt(np.mean(res**2, axis=1))
    w = np.tile(1.0 / noise, t.size)  # vec() is column-major: the channel varies fastest
    Jw = Jm * w[:, None]
    cov_th = np.linalg.inv(Jw.T @ Jw)
    se_th = np.sqrt(np.diag(cov_th))
    nj = len(joints)
    jac = np.concatenate([values[:nj], np.ones(len(damping_links))])  # d value / d theta
    cov = cov_th * np.outer(jac, jac)
    interval = np.column_stack([np.concatenate([np.exp(th[:nj] - _Z95 * se_th[:nj]), th[nj:] - _Z95 * se_th[nj:]]),
                                np.concatenate([np.exp(th[:nj] + _Z95 * se_th[:nj]), th[nj:] + _Z95 * se_th[nj:]])])
    return OutputErrorFit(names=names, estimate=values, standard_error=np.sqrt(np.diag(cov)), interval=interval,
                          covariance=cov, noise_std=noise, outputs=outputs, t=t, simulated=(Ys.T + y0),
                          iterations=iterations, arm=ref)
