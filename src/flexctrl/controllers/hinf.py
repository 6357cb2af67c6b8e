"""H-infinity mixed-sensitivity control with weights from the truth plants' spread over a stiffness range.

Structure (MIMO, all joints at once). The controller reads the joint angles theta_i and the
references r_i and acts on the errors, u - u0 = K(s) (r - theta) (python-control's ``mixsyn``
convention: its K is fed the error e = r - y). The design plant G is the nominal truth plant
tau -> theta (continuous, :class:`~flexctrl.robustness.truth.TruthPlants` at the nominal
stiffness, ``n_modes_truth`` modes per link) with its state matrix shifted by -shift I: the rigid
joint modes sit at s = 0, where the synthesis's rank conditions fail, and the shift moves them
(and everything else) by ``shift`` [rad/s] into the left half plane.

Weights (scalar times identity):

- W_T bounds the output-multiplicative uncertainty envelope
  l(omega) = max_k sigma_max((P_k(j omega) - P_0(j omega)) P_0(j omega)^-1) over truth plants P_k
  sampled over the stiffness range (P_0 the nominal, unshifted): W_T(s) = r0 ((s/w_a + 1)/(s/w_b + 1))^n,
  stable and minimum phase, rising from r0 to r_inf = 3 margin max l; w_a is the largest corner
  (a bisection) for which |W_T| >= margin l on the whole grid (:func:`fit_uncertainty_weight`).
  ``||W_T T||_inf < 1`` then guarantees stability for every plant inside that envelope (small-gain
  theorem), which holds the sampled truth plants.
- W_S(s) = (s / M_s + w_B) / (s + w_B A) from the stated bandwidth w_B [rad/s], sensitivity peak
  M_s and low-frequency error A (Skogestad & Postlethwaite, eq. 2.105).
- W_U: a constant ``effort_weight`` on K S (needed: the plant is strictly proper, so without it
  the problem is singular).

``control.mixsyn`` (SLICOT sb10ad through slycot) returns K and its estimate gamma of the optimal
||[W_S S; W_U K S; W_T T]||_inf; the norm K achieves is measured (:func:`weighted_norm`: it can
exceed gamma by the gamma iteration's tolerance, ~0.3 % seen). K is reduced by balanced truncation
(``control.balred``, unstable part kept) to the smallest order whose controller still stabilises the
design plant with a weighted norm within ``reduction_tolerance`` of the full-order one and whose
sampled loop on the nominal truth plant is stable, then discretised with Tustin's method at dt: the
bilinear map takes the stable left half plane onto the unit disk (a stable K stays stable) and keeps
the frequency response up to the warping omega_d = (2/dt) tan(omega dt / 2), negligible below the
bandwidth at these sample rates; ZOH would be exact only for piecewise-constant inputs, which the
controller's error signal is not. The result is a
:class:`~flexctrl.controllers.base.LinearController`, so simulation, stability intervals, sweeps and
loop margins take it like any linear controller.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import control
import numpy as np
import scipy.optimize

from ..errors import ParameterError, SolverError
from ..params import Arm
from .base import LinearController

__all__ = ["HinfDesign", "hinf_design", "uncertainty_envelope", "fit_uncertainty_weight", "weighted_norm"]


def _response(A, B, C, D, w):
    """G(j w) = C (j w I - A)^-1 B + D, shape (len(w), n_y, n_u), by batched solves."""
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D, (w.size,) + D.shape).astype(complex)
    X = np.linalg.solve(1j * w[:, None, None] * np.eye(n) - A, np.broadcast_to(B.astype(complex), (w.size,) + B.shape))
    return C @ X + D


def _plant_frequencies(A) -> np.ndarray:
    p = np.linalg.eigvals(A)
    return np.abs(p[np.abs(p.imag) > 1e-9])


def uncertainty_envelope(plants, *, joints, stiffness_range, dt: float, n_samples: int = 15, n_frequencies: int = 1500):
    """Output-multiplicative envelope l(omega) of the truth plants' spread over a stiffness range.

    Parameters
    ----------
    plants : TruthPlants
        Truth-plant factory (nominal = its arm's stiffnesses).
    joints : sequence of int
        0-based joints whose stiffness varies (one at a time, the others nominal).
    stiffness_range : sequence of (float, float)
        One (lo, hi) [N m/rad] per joint.
    dt : float
        Sample period [s]; the grid ends at the Nyquist frequency pi / dt.
    n_samples : int
        Log-spaced stiffnesses per joint.
    n_frequencies : int
        Log-spaced frequencies on [1e-2, pi/dt] rad/s, plus every sampled plant's modal frequency.

    Returns
    -------
    omega : numpy.ndarray
        Frequencies [rad/s], ascending.
    envelope : numpy.ndarray
        l(omega) = max_k sigma_max((P_k - P_0) P_0^-1) (j omega), tau -> theta.
    """
    n = plants.arm.n_links
    rows = [plants.output_names.index(f"theta{i + 1}") for i in range(n)]
    nominal = {j: plants.arm.links[j].joint_stiffness for j in joints}
    A0, B0, C0 = plants.matrices(nominal)
    samples = [plants.matrices({j: float(s)}) for j, (lo, hi) in zip(joints, stiffness_range)
               for s in np.geomspace(lo, hi, n_samples)]
    nyq = math.pi / dt
    w = [np.geomspace(1e-2, nyq, n_frequencies)] + [_plant_frequencies(A) for A, _, _ in [(A0, B0, C0)] + samples]
    w = np.unique(np.concatenate(w))
    w = w[(w >= 1e-2) & (w <= nyq)]
    D = np.zeros((n, n))
    H0 = _response(A0, B0, C0[rows], D, w)
    H0inv = np.linalg.inv(H0)
    ell = np.zeros(w.size)
    for A, B, C in samples:
        E = _response(A, B, C[rows], D, w) @ H0inv - np.eye(n)
        ell = np.maximum(ell, np.linalg.norm(E, ord=2, axis=(1, 2)))
    return w, ell


def fit_uncertainty_weight(omega, envelope, *, order: int = 2, margin: float = 1.1, low_frequency_gain: float = 1e-3):
    """A stable minimum-phase W_T(s) = r0 ((s/w_a + 1)/(s/w_b + 1))^n with |W_T(j w)| >= margin l(w) on the grid.

    r0 = max(``low_frequency_gain``, margin l(w_min)), r_inf = 3 margin max l (room for w_b to sit
    above the envelope's peak), w_b = w_a (r_inf / r0)^(1/n); w_a is the largest corner that keeps
    the bound (|W_T| falls at every frequency as w_a grows, so bisection in log w_a finds it).

    Returns
    -------
    control.TransferFunction
        SISO W_T.
    """
    w, ell = np.asarray(omega, float), np.asarray(envelope, float)
    if not (isinstance(order, int) and order >= 1):
        raise ParameterError(f"order must be an integer >= 1, got {order!r}")
    if not margin >= 1:
        raise ParameterError(f"margin must be >= 1, got {margin!r}")
    target = margin * ell
    r0 = max(float(low_frequency_gain), float(target[0]))
    rinf = 3.0 * float(np.max(target))
    if rinf <= r0:  # a flat envelope: a constant weight bounds it
        return control.tf([r0], [1.0])

    def mag(wa):
        wb = wa * (rinf / r0) ** (1.0 / order)
        return r0 * np.abs((1j * w / wa + 1) / (1j * w / wb + 1)) ** order

    lo, hi = w[0] * 1e-6, w[-1]
    if not np.all(mag(lo) >= target):
        raise SolverError("no weight of this form bounds the uncertainty envelope; raise margin or order")
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if np.all(mag(mid) >= target) else (lo, mid)
        if hi / lo < 1 + 1e-9:
            break
    wa = lo
    wb = wa * (rinf / r0) ** (1.0 / order)
    s = control.tf("s")
    return r0 * ((s / wa + 1) / (s / wb + 1)) ** order


def weighted_norm(G, K, WS, WU, WT, omega) -> float:
    """||[W_S S; W_U K S; W_T T]||_inf of the loop (the lower LFT of ``control.augw`` with K).

    sigma_max on the grid ``omega`` [rad/s], then each of the five largest local maxima refined by
    bounded Brent search in log(omega) between its grid neighbours (a lightly damped peak falls
    between grid points).
    """
    with warnings.catch_warnings():  # python-control's augw calls its own deprecated connect()
        warnings.simplefilter("ignore", FutureWarning)
        P = control.augw(G, WS, WU, WT)
    cl = P.lft(control.ss(K), nu=G.ninputs, ny=G.noutputs)
    mats = [np.asarray(m, float) for m in control.ssdata(cl)]
    w = np.asarray(omega, float)

    def sigma(x):
        return np.linalg.norm(_response(*mats, np.atleast_1d(x)), ord=2, axis=(1, 2))

    h = sigma(w)
    best = float(np.max(h))
    peaks = [k for k in range(1, w.size - 1) if h[k] >= h[k - 1] and h[k] >= h[k + 1]]
    for k in sorted(peaks, key=lambda i: -h[i])[:5]:
        r = scipy.optimize.minimize_scalar(lambda u: -float(sigma(math.exp(u))[0]),
                                           bounds=(math.log(w[k - 1]), math.log(w[k + 1])), method="bounded",
                                           options={"xatol": 1e-10})
        best = max(best, -float(r.fun))
    return best


@dataclass(frozen=True, kw_only=True, eq=False)
class HinfDesign:
    """An H-infinity mixed-sensitivity design (module docstring).

    Attributes
    ----------
    controller : LinearController
        The reduced, discretised (Tustin) controller; sensors ``theta1..n``.
    gamma : float
        sb10ad's estimate of the optimal ||[W_S S; W_U K S; W_T T]||_inf (from its gamma iteration;
        the synthesised K can exceed it slightly, by the iteration's tolerance).
    norm : float
        That norm achieved by the full-order K on the design plant (:func:`weighted_norm`).
    reduced_norm : float
        The same norm of the reduced continuous controller.
    order, full_order : int
        States of the reduced and of the synthesised controller.
    K_full, K_reduced : control.StateSpace
        Continuous controllers (input e = r - theta, output u - u0).
    design_plant : control.StateSpace
        G: nominal truth tau -> theta with A - shift I.
    W_S, W_T : control.TransferFunction
        SISO weights (times identity).
    W_U : float
        Constant effort weight.
    omega, envelope : numpy.ndarray
        The uncertainty envelope W_T bounds.
    bandwidth, shift : float
        w_B and the design plant's shift [rad/s].
    robust_stability_bound : float
        max_w |W_T T| sigma_max of the reduced loop on the grid; < 1 guarantees (continuous) stability
        for every plant inside the envelope.
    discretisation : str
        "tustin".
    """

    controller: LinearController
    gamma: float
    norm: float
    reduced_norm: float
    order: int
    full_order: int
    K_full: control.StateSpace = field(repr=False)
    K_reduced: control.StateSpace = field(repr=False)
    design_plant: control.StateSpace = field(repr=False)
    W_S: control.TransferFunction = field(repr=False)
    W_T: control.TransferFunction = field(repr=False)
    W_U: float
    omega: np.ndarray = field(repr=False)
    envelope: np.ndarray = field(repr=False)
    bandwidth: float
    shift: float
    robust_stability_bound: float
    discretisation: str = "tustin"


def _complementary_bound(G, K, WT, omega) -> float:
    L = _response(*(np.asarray(m) for m in control.ssdata(control.series(K, G))), np.asarray(omega))
    n = G.noutputs
    T = np.linalg.solve(np.eye(n) + L, L)  # (I + L)^-1 L = L (I + L)^-1
    wt = np.abs(np.asarray(WT(1j * np.asarray(omega)))).ravel()
    return float(np.max(wt * np.linalg.norm(T, ord=2, axis=(1, 2))))


def _as_linear_controller(Kd: control.StateSpace, dt, n, configuration, u0, info) -> LinearController:
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in control.ssdata(Kd))
    sensors = tuple(f"theta{i + 1}" for i in range(n))
    r0 = np.asarray(configuration, float)
    return LinearController(name="H-infinity", dt=float(dt), sensors=sensors, n_joints=n, Ac=Ak,
                            Bc=np.hstack([-Bk, Bk]), Cc=Ck, Dc=np.hstack([-Dk, Dk]), y0=r0.copy(), r0=r0.copy(),
                            u0=np.asarray(u0, float), info=info)


def _check(arm, joints, stiffness_range, dt, bandwidth, peak_sensitivity, steady_state_error, effort_weight, shift):
    if not isinstance(arm, Arm):
        raise ParameterError(f"arm must be an Arm, got {type(arm).__name__}")
    joints = (joints,) if isinstance(joints, (int, np.integer)) and not isinstance(joints, bool) else tuple(joints)
    if not joints or any(isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < arm.n_links
                         for j in joints):
        raise ParameterError(f"joints must be 0-based joint indices in [0, {arm.n_links - 1}], got {joints!r}")
    raw = [stiffness_range[j] for j in joints] if isinstance(stiffness_range, dict) else [stiffness_range] * len(joints)
    ranges = []
    for j, r in zip(joints, raw):
        lo, hi = (float(v) for v in r)
        if not (0 < lo <= arm.links[j].joint_stiffness <= hi < math.inf):
            raise ParameterError(f"stiffness_range of joint {j + 1} must be (lo, hi) N m/rad around the nominal "
                                 f"{arm.links[j].joint_stiffness:g}, got {r!r}")
        ranges.append((lo, hi))
    for name, v in (("dt", dt), ("bandwidth", bandwidth), ("effort_weight", effort_weight), ("shift", shift)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be a positive number, got {v!r}")
    if not peak_sensitivity > 1:
        raise ParameterError(f"peak_sensitivity must be > 1, got {peak_sensitivity!r}")
    if not 0 < steady_state_error < 1:
        raise ParameterError(f"steady_state_error must be in (0, 1), got {steady_state_error!r}")
    return joints, ranges


def hinf_design(arm: Arm, *, joints, stiffness_range, n_modes_truth, dt: float, bandwidth: float,
                configuration=None, lumping=None, peak_sensitivity: float = 2.0, steady_state_error: float = 1e-2,
                effort_weight: float = 1e-2, shift: float = 0.05, weight_order: int = 2, margin: float = 1.1,
                n_samples: int = 15, order: int | None = None, reduction_tolerance: float = 0.1,
                plants=None) -> HinfDesign:
    """Mixed-sensitivity H-infinity controller robust to the joint-stiffness range (module docstring).

    Parameters
    ----------
    arm : Arm
        Nominal arm.
    joints : int or sequence of int
        0-based joints whose stiffness is uncertain.
    stiffness_range : (float, float) or dict
        (lo, hi) [N m/rad] per joint, containing the nominal.
    n_modes_truth : int or sequence of int
        Modes per link of the truth plants (the design plant is the nominal one of them).
    dt : float
        Sample period [s].
    bandwidth : float
        w_B [rad/s] of W_S (the closed loop's intended bandwidth).
    configuration : sequence of float, optional
        Joint angles [rad] (default zeros).
    peak_sensitivity, steady_state_error : float
        M_s (> 1) and A (0 < A < 1) of W_S.
    effort_weight : float
        W_U [1/(N m) per rad].
    shift : float
        Shift of the design plant, as a fraction of ``bandwidth`` (module docstring).
    weight_order, margin : int, float
        Of :func:`fit_uncertainty_weight`.
    n_samples : int
        Truth plants per joint in the envelope.
    order : int, optional
        Controller order after reduction; None picks the smallest acceptable one.
    reduction_tolerance : float
        Accepted relative growth of the weighted norm by the reduction.
    plants : TruthPlants, optional
        Reuse a truth-plant factory.

    Returns
    -------
    HinfDesign

    Raises
    ------
    SolverError
        When the synthesis fails or no reduced order keeps the loop stable.
    """
    from ..robustness.truth import TruthPlants  # the truth plants (a later stage; needed only here)

    joints, ranges = _check(arm, joints, stiffness_range, dt, bandwidth, peak_sensitivity, steady_state_error,
                            effort_weight, shift)
    n = arm.n_links
    cfg = tuple(float(v) for v in np.ravel(configuration if configuration is not None else [0.0] * n))
    if plants is None:
        plants = TruthPlants(arm, cfg, n_modes=n_modes_truth, lumping=lumping)
    w, ell = uncertainty_envelope(plants, joints=joints, stiffness_range=ranges, dt=dt, n_samples=n_samples)
    WT = fit_uncertainty_weight(w, ell, order=weight_order, margin=margin)
    s = control.tf("s")
    WS = (s / peak_sensitivity + bandwidth) / (s + bandwidth * steady_state_error)
    rows = [plants.output_names.index(f"theta{i + 1}") for i in range(n)]
    A, B, C = plants.matrices({j: arm.links[j].joint_stiffness for j in joints})
    eps = shift * bandwidth
    G = control.ss(A - eps * np.eye(A.shape[0]), B, C[rows], np.zeros((n, n)))
    WSm = control.append(*[control.ss(WS)] * n) if n > 1 else control.ss(WS)
    WTm = control.append(*[control.ss(WT)] * n) if n > 1 else control.ss(WT)
    WUm = control.ss([], [], [], effort_weight * np.eye(n))
    try:
        with warnings.catch_warnings():  # python-control's augw calls its own deprecated connect()
            warnings.simplefilter("ignore", FutureWarning)
            K, _, info = control.mixsyn(G, WSm, WUm, WTm)
    except Exception as exc:  # noqa: BLE001 - slycot raises its own types; report as a solver failure
        raise SolverError(f"H-infinity synthesis (sb10ad) failed: {exc}") from None
    gamma = float(info[0])
    grid = np.unique(np.concatenate([w, np.geomspace(1e-3 * bandwidth, w[0], 50)]))
    full_norm = weighted_norm(G, K, WSm, WUm, WTm, grid)
    Kr, kn = _reduce(G, K, WSm, WUm, WTm, full_norm, grid, order, reduction_tolerance, plants, dt, rows)
    rs = _complementary_bound(G, Kr, WT, grid)
    Kd = control.c2d(Kr, dt, method="tustin")
    info = dict(gamma=gamma, norm=full_norm, reduced_norm=kn, order=Kr.nstates, full_order=K.nstates,
                bandwidth=bandwidth, discretisation="tustin")
    c = _as_linear_controller(Kd, dt, n, cfg, plants.nominal.u0, info)
    return HinfDesign(controller=c, gamma=gamma, norm=full_norm, reduced_norm=kn, order=Kr.nstates,
                      full_order=K.nstates, K_full=K,
                      K_reduced=Kr, design_plant=G, W_S=WS, W_T=WT, W_U=float(effort_weight), omega=w, envelope=ell,
                      bandwidth=float(bandwidth), shift=eps, robust_stability_bound=rs)


def _reduce(G, K, WS, WU, WT, gamma, grid, order, tol, plants, dt, rows):
    """The reduced controller and its weighted norm (smallest acceptable order, or the one asked for)."""
    from ..robustness.closed_loop import closed_loop_matrix
    from ..robustness.evaluate import _eigvals

    n = G.ninputs
    Ad, Bd, Cz = plants.discrete_similar({0: plants.arm.links[0].joint_stiffness}, dt)

    def acceptable(Kr):
        cl = control.feedback(control.series(Kr, G), np.eye(n))
        if not np.all(np.real(cl.poles()) < 0):
            return False, math.inf
        kn = weighted_norm(G, Kr, WS, WU, WT, grid)
        Kd = control.c2d(Kr, dt, method="tustin")
        c = _as_linear_controller(Kd, dt, n, np.zeros(n), np.zeros(n), {})
        rho = np.max(np.abs(_eigvals(closed_loop_matrix(c, Ad, Bd, Cz[rows]))))
        return bool(kn <= (1 + tol) * gamma and rho < 1.0), kn

    full = K.nstates
    if order is not None:
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= full:
            raise ParameterError(f"order must be an integer in [1, {full}] (the synthesised order), got {order!r}")
        Kr = K if order == full else control.balred(K, int(order))
        ok, kn = acceptable(Kr)
        if not ok:
            raise SolverError(f"the controller reduced to order {order} does not keep the loop stable within "
                              f"{tol:.0%} of gamma = {gamma:.4g} (weighted norm {kn:.4g}); choose a higher order or "
                              f"order=None")
        return Kr, kn
    for r in range(n, full + 1):
        try:
            Kr = K if r == full else control.balred(K, r)
        except ValueError:  # fewer states than the unstable part of K
            continue
        ok, kn = acceptable(Kr)
        if ok:
            return Kr, kn
    raise SolverError(f"the synthesised controller (order {full}, gamma {gamma:.4g}) does not stabilise the sampled "
                      f"nominal truth plant at dt = {dt} s; lower the bandwidth or dt")
