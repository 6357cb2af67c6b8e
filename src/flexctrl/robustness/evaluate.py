"""Everything measured of one controller at one sample of joint stiffness (one row of a sweep).

Per sample: stability (spectral radius of the sampled loop), the spectral abscissa and the least
damping ratio of its poles mapped to the s-plane (s = ln z / dt), stability-gated loop margins
(each actuator loop broken in turn with the others closed: gain and phase margins, and the disk
margin, from python-control), and optionally, from a simulation of the design's manoeuvre on the
linear truth plant, settling time, residual vibration, peak torque and tracking error.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np

from ..controllers.base import LinearController
from ..simulate import metrics as run_metrics
from ..simulate import simulate
from .closed_loop import closed_loop_matrix
from .truth import TruthPlants

__all__ = ["evaluate_sample", "loop_at_input"]


def loop_at_input(controller: LinearController, Ad, Bd, Cs, i: int) -> control.StateSpace:
    """Loop transfer L_i(z) broken at actuator i (negative-feedback convention), others closed.

    A signal v injected at actuator i returns as the controller's command w_i; L_i = -w_i / v,
    so the loop is stable iff the Nyquist plot of L_i does not encircle -1 (with the other loops
    closed), and control.stability_margins(L_i) are the classical margins of that loop.
    """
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


def _margins(controller, Ad, Bd, Cs):
    out = {}
    for i in range(controller.n_joints):
        L = loop_at_input(controller, Ad, Bd, Cs, i)
        try:
            with warnings.catch_warnings():
                # python-control falls back from its polynomial to its frequency-response method
                # on high-order discrete loops and says so; the fallback is the accurate one here
                warnings.simplefilter("ignore", UserWarning)
                gm, pm, _, _, _, _ = control.stability_margins(L)
            dm = control.disk_margins(L, np.logspace(-2, math.log10(math.pi / controller.dt), 400))
            alpha = float(np.min(np.atleast_1d(dm[0]))) if isinstance(dm, tuple) else float(np.min(dm))
        except Exception:  # noqa: BLE001 - a margin python-control cannot compute is reported as NaN
            gm, pm, alpha = math.nan, math.nan, math.nan
        out[f"gain_margin_db{i + 1}"] = float(20 * math.log10(gm)) if gm and np.isfinite(gm) and gm > 0 else math.inf
        out[f"phase_margin_deg{i + 1}"] = float(pm) if np.isfinite(pm) else math.inf
        out[f"disk_margin{i + 1}"] = alpha
    return out


def evaluate_sample(controller: LinearController, plants: TruthPlants, stiffness: dict, *, margins: bool = True,
                    maneuver=None, t_final: float | None = None, torque_limit=None) -> dict:
    """Measure ``controller`` on the truth plant with joint stiffnesses ``stiffness`` {joint: sigma}.

    Returns
    -------
    dict
        ``sigma<j>`` [N m/rad] for each given joint; ``stable`` (bool); ``spectral_radius`` [-];
        ``spectral_abscissa`` [1/s] (max Re of ln(z)/dt); ``least_damping`` [-] (min damping ratio
        of the oscillatory poles); if ``margins`` and stable, ``gain_margin_db<i>``,
        ``phase_margin_deg<i>`` and ``disk_margin<i>`` per actuator loop (NaN when unstable); if
        ``maneuver`` and stable, ``settling_time<i>`` [s], ``residual_vibration`` [m],
        ``peak_torque<i>`` [N m], ``tip_error_rms`` [m] from a run of ``t_final`` seconds on the
        linear truth plant.
    """
    Ad, Bd, C = plants.discrete(stiffness, controller.dt)
    rows = [plants.output_names.index(s) for s in controller.sensors]
    Cs = C[rows]
    z = np.linalg.eigvals(closed_loop_matrix(controller, Ad, Bd, Cs))
    rho = float(np.max(np.abs(z)))
    s = np.log(z.astype(complex)) / controller.dt
    osc = s[np.abs(s.imag) > 1e-6]
    row = {f"sigma{j + 1}": float(v) for j, v in sorted(stiffness.items())}
    row.update(stable=bool(rho < 1.0), spectral_radius=rho, spectral_abscissa=float(np.max(s.real)),
               least_damping=float(np.min(-osc.real / np.abs(osc))) if osc.size else math.inf)
    n = controller.n_joints
    if margins:
        if row["stable"]:
            row.update(_margins(controller, Ad, Bd, Cs))
        else:
            for i in range(n):
                row.update({f"gain_margin_db{i + 1}": math.nan, f"phase_margin_deg{i + 1}": math.nan,
                            f"disk_margin{i + 1}": math.nan})
    if maneuver is not None:
        keys = [f"settling_time{i + 1}" for i in range(n)] + ["residual_vibration", "tip_error_rms"] + \
               [f"peak_torque{i + 1}" for i in range(n)]
        if row["stable"]:
            res = simulate(controller, plants.plant(stiffness), t_final=t_final or 3 * maneuver.duration + 1.0,
                           reference=maneuver, torque_limit=torque_limit)
            m = run_metrics(res, goal=maneuver.goal, t_move=maneuver.duration)
            vals = list(m.settling_time) + [m.residual_vibration, m.tip_error_rms] + list(m.peak_torque)
            row.update(dict(zip(keys, (float(v) for v in vals))))
        else:
            row.update({k: math.nan for k in keys})
    return row
