"""From a validated ``[[controllers]]`` entry to flexctrl objects: the controller and its shaper's modes.

:func:`build_controller` designs the controller an entry describes on the design model (the same
call a Python user makes); :func:`explicit_shaper_modes` resolves an explicit ``shaper_modes`` list
(1-based closed-loop mode numbers, ascending frequency) against the closed loop's modes. The
``"residual"`` choice needs a simulation of the unshaped loop and lives with the report
(:mod:`flexctrl.report.shapers`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = ["build_controller", "explicit_shaper_modes"]


def build_controller(spec, design_model, n_joints: int, torque_limit=None):
    """The flexctrl controller a ``[[controllers]]`` entry describes, designed on ``design_model``.

    Parameters
    ----------
    spec : ControllerSpec
        A validated entry (:func:`~flexctrl.design.load_design`).
    design_model : CoupledModel
        The linearised design model.
    n_joints : int
        Joints of the arm.
    torque_limit : sequence of float, optional
        Actuator limits [N m] (required by the MPCs).
    """
    from ..controllers.lqr import lqg, lqr_design
    from ..controllers.pd import joint_pd

    o = spec.options
    if spec.type == "pd":
        return joint_pd(o["kp"], o["kd"], dt=spec.dt, n_joints=n_joints, rate_filter=o.get("rate_filter"),
                        configuration=design_model.configuration, holding_torque=design_model.u0)
    if spec.type in ("lqg", "lqi"):
        d = lqr_design(design_model, o["Q"], o["R"], dt=spec.dt, integral=spec.type == "lqi",
                       integral_weight=o.get("integral_weight", 1.0))
        return lqg(d, sensors=o["sensors"], process_noise=o["process_noise"], measurement_noise=o["measurement_noise"],
                   anti_windup=bool(o.get("anti_windup", True)) if spec.type == "lqi" else True)
    if spec.type == "mpc":
        from ..controllers.mpc import linear_mpc

        return linear_mpc(design_model, dt=spec.dt, horizon=o["horizon"], Q=o["Q"], R=o["R"],
                          torque_limit=list(torque_limit), sensors=o.get("sensors"),
                          preview=bool(o.get("preview", True)))
    if spec.type == "nmpc":
        from ..controllers.nmpc import nonlinear_mpc
        from ..models.arm import arm_dynamics

        dyn = arm_dynamics(design_model.dynamics.arm, n_modes=design_model.dynamics.n_modes,
                           lumping=design_model.dynamics.lumping)
        return nonlinear_mpc(dyn, dt=spec.dt, horizon=o["horizon"], Q=o["Q"], R=o["R"],
                             torque_limit=list(torque_limit), configuration=design_model.configuration,
                             sensors=o.get("sensors"))
    raise ParameterError(f"unknown controller type {spec.type!r}")


def explicit_shaper_modes(numbers, wn, zeta, *, where: str = "shaper_modes") -> np.ndarray:
    """0-based indices of the closed-loop modes an explicit ``shaper_modes`` list names.

    Parameters
    ----------
    numbers : sequence of int
        1-based closed-loop mode numbers (ascending natural frequency, as
        :func:`~flexctrl.robustness.closed_loop.closed_loop_modes` orders them).
    wn, zeta : numpy.ndarray, shape (n_modes,)
        The closed loop's oscillatory modes: natural frequencies [rad/s] and damping ratios.
    where : str
        The key path named in the error.

    Raises
    ------
    ParameterError
        A number outside 1..n_modes, or a mode too damped to shape (zeta >= 1).
    """
    n = len(wn)
    idx = sorted(int(k) - 1 for k in numbers)
    bad = [k + 1 for k in idx if not 0 <= k < n]
    if bad:
        raise ParameterError(f"{where}: mode number(s) {bad} do not exist; the closed loop has {n} oscillatory "
                             f"mode(s), numbered 1..{n} in ascending frequency")
    over = [k + 1 for k in idx if not zeta[k] < 1.0]
    if over:
        raise ParameterError(f"{where}: mode(s) {over} are not oscillatory enough to shape (damping ratio >= 1)")
    return np.asarray(idx, int)
