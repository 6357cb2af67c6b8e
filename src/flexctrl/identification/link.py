"""Clamped-shaft link frequencies (eq. 25) as functions of SI parameters, their derivatives, the inverse.

Link i's mode problem (the modal core's: shaft held still, distal structure as the lumped tip body)
has natural frequencies f_j = alpha_j^2 / (2 pi tau) (eqs. 3, 21) with alpha_j the j-th certified
root of the characteristic function F(alpha; K, Lambda, Gamma, mu) (eq. 25 divided by
cosh(alpha) (1 + K)). The groups depend on the SI parameters through eqs. 9-12:

    K = sigma l / EI,  Lambda = M_L / (rho l),  Gamma = J_L / (rho l^3),  mu = MD / (rho l^2),
    tau = l^2 sqrt(rho / EI),

and the tip body (M_L, J_L, MD) on the payload through the lumping policy
(:mod:`flexctrl.models.lumping`). The derivative of a root with respect to a parameter p is the
implicit function theorem on F(alpha(p), g(p)) = 0:

    d alpha / dp = - (sum_g dF/dg * dg/dp) / (dF/d alpha),

with dF/d alpha from the solver's analytic derivative and dF/dg written out below from eq. 25's
A and B (F = (-alpha A + K B) / (1 + K); F = B for a rigid joint, eq. 32).

Eq. 25 is linear in K, so for a measured frequency the joint stiffness has a closed form:
K = alpha A(alpha) / B(alpha) at alpha = sqrt(2 pi f tau), which is the exact inverse; the
Wittrick-Williams count then checks that the measured frequency is indeed mode j at that K.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..modal import _kernels
from ..modal.roots import count_wave_numbers_below, wave_numbers
from ..models.lumping import LumpingPolicy, lumped_tip_bodies
from ..params import Arm, dimensionless_groups
from ..robustness.uncertainty import _parse

__all__ = ["characteristic_partials", "link_frequency", "link_frequency_limits", "joint_stiffness_from_frequency"]


def characteristic_partials(alpha: float, K: float, Lambda: float, Gamma: float, mu: float) -> np.ndarray:
    """dF/d(alpha, K, Lambda, Gamma, mu) of the bounded characteristic function F at one point.

    With every term divided by cosh(alpha) (as the solver evaluates them) and d = Gamma Lambda - mu^2:

        dA/dLambda = 2 a R - Gamma a^4 P,    dB/dLambda = -a P + Gamma a^4 Cm,
        dA/dGamma  = 2 a^3 c - Lambda a^4 P, dB/dGamma  = -a^3 Q + Lambda a^4 Cm,
        dA/dmu     = 2 a^2 Q + 2 mu a^4 P,   dB/dmu     = -2 a^2 R - 2 mu a^4 Cm,

    (P, Q, R, c, Cm: eq. 25's sin cosh - cos sinh, sin cosh + cos sinh, sin sinh, cos, 1 - cos cosh),
    dF/dg = (-a dA/dg + K dB/dg) / (1 + K), and dF/dK = (B - F) / (1 + K); for K = inf, F = B.

    Returns
    -------
    numpy.ndarray, shape (5,)
    """
    a, K, L, G, m = (float(v) for v in (alpha, K, Lambda, Gamma, mu))
    s, c, t, sech, P, Cm = _kernels.terms(a)
    Q = s + c * t
    R = s * t
    a2 = a * a
    a3, a4 = a2 * a, a2 * a2
    F, dFda = _kernels.char_d(a, K, L, G, m)
    dA = np.array([2 * a * R - G * a4 * P, 2 * a3 * c - L * a4 * P, 2 * a2 * Q + 2 * m * a4 * P])
    dB = np.array([-a * P + G * a4 * Cm, -a3 * Q + L * a4 * Cm, -2 * a2 * R - 2 * m * a4 * Cm])
    if math.isinf(K):
        return np.concatenate([[dFda, 0.0], dB])
    _, B = _kernels._ab(a, L, G, m, s, c, t, sech, P, Cm)
    w = 1.0 / (1.0 + K)
    return np.concatenate([[dFda, (B - F) * w], (-a * dA + K * dB) * w])


def _payload_frame(arm: Arm, i: int, policy: LumpingPolicy):
    """Payload attachment point and direction in link i's tip frame, distal links rigid (as lumping)."""
    angles = np.zeros(arm.n_links) if policy.configuration is None else np.asarray(policy.configuration)
    origin, heading = np.zeros(2), 0.0
    for k in range(i + 1, arm.n_links):
        heading += angles[k]
        origin = origin + arm.links[k].length * np.array([math.cos(heading), math.sin(heading)])
    return origin, np.array([math.cos(heading), math.sin(heading)])


def _group_gradients(arm: Arm, i: int, names, policy: LumpingPolicy):
    """d(K, Lambda, Gamma, mu)/dp and d(ln tau)/dp of link i for each unknown p, shapes (n, 4), (n,)."""
    link = arm.links[i]
    l, EI, rho = link.length, link.flexural_rigidity, link.linear_density
    tip = lumped_tip_bodies(arm, policy)[i]
    K = link.joint_stiffness * l / EI
    dg = np.zeros((len(names), 4))
    dlntau = np.zeros(len(names))
    pay = arm.payload
    if pay is not None:
        origin, u = _payload_frame(arm, i, policy)
        centre = origin + pay.offset * u
        keep_md = policy.include_first_moment and tip.first_moment > 0.0  # MD clipped at 0 otherwise
    for k, name in enumerate(names):
        kind, j = _parse(name, arm)
        if kind == "joint_stiffness" and j == i:
            dg[k, 0] = l / EI
        elif kind == "flexural_rigidity" and j == i:
            dg[k, 0] = -K / EI if math.isfinite(K) else 0.0
            dlntau[k] = -0.5 / EI
        elif kind.startswith("payload_"):
            # d(M_L, J_L, MD)/dp of the lumped body: mass m_p at centre, inertia J_p about it
            if kind == "payload_mass":
                dM, dJ, dMD = 1.0, float(centre @ centre), float(centre[0])
            elif kind == "payload_inertia":
                dM, dJ, dMD = 0.0, 1.0, 0.0
            else:
                dM, dJ, dMD = 0.0, 2.0 * pay.mass * float(centre @ u), pay.mass * float(u[0])
            dg[k, 1:] = (dM / (rho * l), dJ / (rho * l**3), (dMD if keep_md else 0.0) / (rho * l**2))
    return dg, dlntau


def link_frequency(arm: Arm, link: int, mode: int, names=(), *, lumping: LumpingPolicy | None = None):
    """Clamped-shaft natural frequency f [Hz] of ``link``'s mode ``mode`` (1-based) and df/dp.

    Parameters
    ----------
    arm : Arm
    link, mode : int
        1-based link and mode numbers.
    names : sequence of str
        Unknowns (see :mod:`.unknowns`) to differentiate with respect to.
    lumping : LumpingPolicy, optional
        Tip bodies of the mode problems (default: :class:`~flexctrl.models.lumping.LumpingPolicy`).

    Returns
    -------
    f : float
        [Hz].
    gradient : numpy.ndarray, shape (len(names),)
        df/dp [Hz per SI unit of p], by the implicit function theorem on eq. 25.
    """
    policy = lumping or LumpingPolicy()
    i = link - 1
    lk = arm.links[i]
    g = dimensionless_groups(lk, lumped_tip_bodies(arm, policy)[i])
    alpha = float(wave_numbers(*g.as_tuple(), n_modes=mode)[mode - 1])
    tau = lk.time_scale
    f = alpha**2 / (2 * math.pi * tau)
    if not len(names):
        return f, np.zeros(0)
    if alpha == 0.0:
        raise ParameterError(f"link {link} mode {mode} is the rigid mode of a pinned joint (0 Hz); it has no "
                             "frequency to fit")
    dF = characteristic_partials(alpha, *g.as_tuple())
    dg, dlntau = _group_gradients(arm, i, names, policy)
    dalpha = -(dg @ dF[1:]) / dF[0]
    return f, 2 * f * dalpha / alpha - f * dlntau


def link_frequency_limits(arm: Arm, link: int, mode: int, *, lumping: LumpingPolicy | None = None):
    """(f at a pinned joint, f at a rigid joint) [Hz] of a clamped-shaft link mode, the rest as in ``arm``.

    The frequencies of a link grow monotonically with its joint stiffness (more stiffness, higher
    frequencies: Rayleigh), from the pinned (sigma = 0) to the clamped (sigma -> inf) limit, so
    these bound every frequency any joint stiffness can produce.
    """
    policy = lumping or LumpingPolicy()
    lk = arm.links[link - 1]
    g = dimensionless_groups(lk, lumped_tip_bodies(arm, policy)[link - 1])
    a = wave_numbers(np.array([0.0, math.inf]), g.Lambda, g.Gamma, g.mu, n_modes=mode)[:, mode - 1]
    return tuple(float(v) for v in a**2 / (2 * math.pi * lk.time_scale))


def joint_stiffness_from_frequency(arm: Arm, link: int, mode: int, frequency_hz: float, *,
                                   lumping: LumpingPolicy | None = None) -> float:
    """The joint stiffness sigma [N m/rad] at which link ``link``'s mode ``mode`` has ``frequency_hz``.

    Exact inverse of eq. 25 (linear in K): K = alpha A(alpha) / B(alpha) at alpha = sqrt(2 pi f tau),
    sigma = K EI / l; the Wittrick-Williams count confirms that f is mode ``mode`` at that K.

    Raises
    ------
    ParameterError
        If no joint stiffness in [0, inf) produces ``frequency_hz`` as mode ``mode``: the frequency
        is at or above the rigid-joint (clamped) limit, or at or below the pinned-joint limit.
    """
    policy = lumping or LumpingPolicy()
    lk = arm.links[link - 1]
    f_pin, f_rigid = link_frequency_limits(arm, link, mode, lumping=policy)
    if not f_pin < frequency_hz < f_rigid:
        side = ("at or above the rigid-joint limit" if frequency_hz >= f_rigid
                else "at or below the pinned-joint limit")
        raise ParameterError(
            f"link {link} clamped, mode {mode}: the measured {frequency_hz:.6g} Hz is {side}: any joint "
            f"stiffness gives {f_pin:.6g} Hz (sigma = 0) < f < {f_rigid:.6g} Hz (sigma -> inf) with this "
            "link's EI, density and tip body; check the mode number, the link data or the measurement")
    g = dimensionless_groups(lk, lumped_tip_bodies(arm, policy)[link - 1])
    alpha = math.sqrt(2 * math.pi * frequency_hz * lk.time_scale)
    s, c, t, sech, P, Cm = _kernels.terms(alpha)
    A, B = _kernels._ab(alpha, g.Lambda, g.Gamma, g.mu, s, c, t, sech, P, Cm)
    K = alpha * A / B
    count = int(count_wave_numbers_below(alpha * (1 - 1e-9), K, g.Lambda, g.Gamma, g.mu))
    if not (K > 0 and count == mode - 1):
        raise ParameterError(f"link {link} clamped: {frequency_hz:.6g} Hz is not mode {mode} at any joint stiffness "
                             f"(closed-form K = {K:.6g}, {count} modes below it)")
    return K * lk.flexural_rigidity / lk.length
