"""A stability boundary derived from the physics: one link with one mode under a sampled joint PD.

Written from the seed's equations (eq. 23 mode of a free-tip link on a base spring K, the hub + link
mass matrix and the ZOH by the block exponential), independently of flexctrl's models; flexctrl only
supplies the first wave number alpha (certified elsewhere against mpmath).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.integrate
import scipy.linalg

import flexctrl

#: link length [m], EI [N m^2], rho [kg/m], hub inertia [kg m^2], modal damping [-]
L, EI, RHO, JH, ZETA = 0.5, 10.0, 1.0, 0.002, 0.01
#: PD gains [N m/rad], [N m s/rad] and period [s]: kd dt / J_h = 2.1 > 2, so a soft joint leaves the
#: sampled rate loop on the hub alone (unstable), a stiff one carries the link (stable)
KP, KD, DT = 5.0, 0.42, 0.01


def free_tip_mode(alpha, K):
    """Eq. 23 mode of a free-tip link on a base spring K, normalised to int Phi^2 = 1."""
    a = alpha
    F = np.array([[-2 * a * a, -K * a, -K * a],  # Phi''(0) - K Phi'(0) = 0
                  [-(math.cos(a) + math.cosh(a)), -math.sin(a), math.sinh(a)],  # Phi''(1) / a^2 = 0
                  [math.sin(a) - math.sinh(a), -math.cos(a), math.cosh(a)]])  # Phi'''(1) / a^3 = 0
    c1, c2, c4 = np.linalg.svd(F)[2][-1]

    def phi(X):
        return c1 * (math.cos(a * X) - math.cosh(a * X)) + c2 * math.sin(a * X) + c4 * math.sinh(a * X)

    norm = math.sqrt(scipy.integrate.quad(lambda X: phi(X) ** 2, 0, 1, epsabs=1e-14, epsrel=1e-13)[0])
    return lambda X: phi(X) / norm


def spectral_radius(sigma):
    """Spectral radius of the sampled PD loop on the one-mode link with joint stiffness sigma [N m/rad]."""
    K = sigma * L / EI
    alpha = float(flexctrl.wave_numbers(K, 0.0, 0.0, 0.0, n_modes=1)[0])
    omega = alpha**2 / (L**2 * math.sqrt(RHO / EI))
    phi = free_tip_mode(alpha, K)
    m = RHO * L  # modal mass of an eq. 30-normalised mode
    h = RHO * L**2 * scipy.integrate.quad(lambda X: X * phi(X), 0, 1, epsabs=1e-14, epsrel=1e-13)[0]
    M = np.array([[JH + RHO * L**3 / 3, h], [h, m]])
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ np.diag([0.0, m * omega**2]),
                                                  -Mi @ np.diag([0.0, 2 * ZETA * omega * m])]])
    E = np.zeros((5, 5))
    E[:4, :4], E[:4, 4] = A, np.concatenate([np.zeros(2), Mi @ [1.0, 0.0]])
    F = scipy.linalg.expm(E * DT)
    Acl = F[:4, :4] - F[:4, 4:] @ np.array([[KP, 0.0, KD, 0.0]])  # u = -kp theta - kd theta_dot (deviation)
    return float(np.max(np.abs(np.linalg.eigvals(Acl))))
