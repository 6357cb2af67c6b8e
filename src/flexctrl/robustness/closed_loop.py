"""The linear closed loop of a sampled linear controller and a linear plant, as a python-control system.

Plant: the coupled model (any joint stiffness, any mode count) discretised with a zero-order hold
at the controller's period dt: x+ = Ad x + Bd u, y_s = C_s x on the controller's named sensors.
Controller (:class:`~flexctrl.controllers.base.LinearController`): xc+ = Ac xc + Bc_y y_s + Bc_r r,
u = Cc xc + Dc_y y_s + Dc_r r. Eliminating u gives the closed loop on [x; xc] with inputs r (the
joint references) and outputs the plant's outputs and the torques, all in deviation variables: its
eigenvalues (z-plane, |z| < 1 stable) are what stability intervals are about.

Computation delay (DESIGN 4.1): y[k] is sampled and u[k] computed at t_k; with ``delay = d`` the
plant receives u[k] at t_(k+d) (d whole samples, :func:`delay_augmented`); ``delay = 0`` is the
idealisation of an instantaneous controller. Every function here and in the robustness tools takes
``delay`` and applies it to the sampled plant before the loop is closed, so the analysis of an
uncompensated controller with a delay is exact.
"""

from __future__ import annotations

import control
import numpy as np
from scipy.linalg.lapack import dgeev as _dgeev

from ..controllers.base import LinearController, sensor_rows
from ..errors import ParameterError
from ..models.discretize import check_delay, delay_augmented, zoh  # noqa: F401 - re-exported
from ..models.linearize import CoupledModel

__all__ = ["closed_loop", "closed_loop_matrix", "closed_loop_poles", "closed_loop_modes", "delay_augmented"]




def closed_loop_matrix(controller: LinearController, Ad: np.ndarray, Bd: np.ndarray, Cs: np.ndarray, *,
                       delay: int = 0) -> np.ndarray:
    """The closed-loop state matrix on [x; b_1..b_d; xc] of the sampled plant (Ad, Bd, Cs) (sensor rows
    Cs) with ``delay`` samples of computation delay (the fast path of the robustness sweeps).

    [[Ad + Bd Dc_y Cs, Bd Cc], [Bc_y Cs, Ac]], assembled in place in Fortran order, so LAPACK's
    eigenvalue routines take it without a copy (measured: 258 us for matrix and dgeev at 40 states,
    266 us stacked in C order and copied by LAPACK's wrapper). Where
    the products overflow (gains of 1e308, say) the entries are inf or NaN, without a warning:
    eigenvalue routines refuse such a matrix (``_eigvals`` raises ``LinAlgError`` saying so).
    """
    Ad, Bd, Cs = delay_augmented(np.asarray(Ad), np.asarray(Bd), np.asarray(Cs), delay)
    n, nc, ny = Ad.shape[0], controller.Ac.shape[0], Cs.shape[0]
    Dcy = controller.Dc[:, :ny]
    out = np.empty((n + nc, n + nc), order="F")
    with np.errstate(over="ignore", invalid="ignore"):
        out[:n, :n] = Ad
        if Dcy.any():
            out[:n, :n] += Bd @ (Dcy @ Cs)
        out[:n, n:] = Bd @ controller.Cc
        out[n:, :n] = controller.Bc[:, :ny] @ Cs
    out[n:, n:] = controller.Ac
    return out


def _eigvals(A: np.ndarray) -> np.ndarray:
    """Eigenvalues by LAPACK dgeev directly (no eigenvectors; what numpy does, minus its overhead).

    Raises ``numpy.linalg.LinAlgError`` for a matrix with non-finite entries (an overflowed loop:
    LAPACK would print "illegal value" on stderr and return garbage).
    """
    if not np.isfinite(A).all():
        raise np.linalg.LinAlgError("the closed-loop matrix has non-finite entries (an overflow: are the "
                                    "controller's gains or the plant's parameters too large?)")
    wr, wi, _, _, info = _dgeev(A, compute_vl=0, compute_vr=0, overwrite_a=1)
    if info != 0:  # pragma: no cover - the QR algorithm failed to converge
        return np.linalg.eigvals(A).astype(complex)
    return wr + 1j * wi


def closed_loop_poles(controller: LinearController, Ad: np.ndarray, Bd: np.ndarray, Cs: np.ndarray, *,
                      delay: int = 0) -> np.ndarray:
    """Eigenvalues z (complex, shape (n + d m + n_c,)) of :func:`closed_loop_matrix`: the sampled loop's poles.

    Raises ``numpy.linalg.LinAlgError`` if the loop matrix has non-finite entries (an overflow).
    """
    return _eigvals(closed_loop_matrix(controller, Ad, Bd, Cs, delay=delay))


def closed_loop(controller: LinearController, plant: CoupledModel, *, delay: int = 0) -> control.StateSpace:
    """Sampled linear closed loop of ``controller`` on ``plant`` (see module docstring).

    Parameters
    ----------
    controller : LinearController
        A linear flexctrl controller (joint PD, LQR/LQI/LQG), sample period ``dt``.
    plant : CoupledModel
        The (truth) plant; its outputs must include ``controller.sensors``.
    delay : int
        Whole samples of computation delay between sampling y[k] and applying u[k] (>= 0).

    Returns
    -------
    control.StateSpace
        Discrete (dt = controller.dt); states: the plant's, then the delay buffers
        ``u_delay<j>_<i>`` (torque i computed j samples ago), then ``xc<i>``; inputs ``r<i>``
        [rad]; outputs: the plant's outputs, then ``tau<i>`` [N m], the torques the controller
        commands now (applied ``delay`` samples later) (deviation variables).
    """
    d_samples = check_delay(delay)
    if not isinstance(controller, LinearController):
        raise ParameterError(
            f"closed_loop needs a linear controller (joint PD, LQR/LQI/LQG), got {type(controller).__name__}"
        )
    if not isinstance(plant, CoupledModel):
        raise ParameterError(f"plant must be a CoupledModel, got {type(plant).__name__}")
    ss = plant.ss
    if ss.ninputs != controller.n_joints:
        raise ParameterError(f"controller drives {controller.n_joints} joints, the plant has {ss.ninputs}")
    rows = sensor_rows(ss, controller.sensors)
    d = zoh(ss, controller.dt)
    Ad, Bd, C = delay_augmented(np.asarray(d.A), np.asarray(d.B), np.asarray(ss.C), d_samples)
    Cs = C[rows]
    ny = len(rows)
    A = closed_loop_matrix(controller, Ad, Bd, Cs)
    Bcr, Dcr = controller.Bc[:, ny:], controller.Dc[:, ny:]
    Dcy = controller.Dc[:, :ny]
    B = np.vstack([Bd @ Dcr, Bcr])
    Cu = np.hstack([Dcy @ Cs, controller.Cc])
    Cout = np.vstack([np.hstack([C, np.zeros((C.shape[0], controller.Ac.shape[0]))]), Cu])
    Dout = np.vstack([np.zeros((C.shape[0], controller.n_joints)), Dcr])
    buffers = [f"u_delay{j}_{i + 1}" for j in range(1, d_samples + 1) for i in range(controller.n_joints)]
    states = list(ss.state_labels) + buffers + [f"xc{i}" for i in range(controller.Ac.shape[0])]
    return control.ss(A, B, Cout, Dout, controller.dt, states=states,
                      inputs=[f"r{i + 1}" for i in range(controller.n_joints)],
                      outputs=list(ss.output_labels) + [f"tau{i + 1}" for i in range(controller.n_joints)],
                      name="closed_loop")


def closed_loop_modes(controller: LinearController, plant: CoupledModel, *, min_frequency: float = 1e-3,
                      delay: int = 0):
    """Natural frequencies [rad/s] and damping ratios of the closed loop's oscillatory poles.

    Each z-plane pole maps to s = ln(z) / dt; complex pairs with |Im s| > ``min_frequency`` give
    (omega_n = |s|, zeta = -Re s / |s|), one per pair, ascending in omega_n. These are what input
    shapers are designed from (the closed-loop modes of the feedback loop they shape). ``delay``:
    samples of computation delay, as in :func:`closed_loop`. The (omega_n, zeta) of each pole are
    python-control's ``damp`` (its s = ln z / dt); the pairs are picked by Im s = arg z / dt.
    """
    wn, zeta, z = closed_loop(controller, plant, delay=delay).damp()
    keep = np.angle(z.astype(complex)) / controller.dt > min_frequency
    wn, zeta = wn[keep], zeta[keep]
    order = np.argsort(wn)
    return wn[order], zeta[order]
