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

__all__ = ["build_controller", "explicit_shaper_modes", "robust_structure", "tuning_constraints", "tuned_options"]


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


def robust_structure(robust, spec, design):
    """The tuning structure ``[robust]`` describes: the named entry's family, its values the first start.

    Parameters
    ----------
    robust : RobustSpec
        The validated ``[robust]`` section.
    spec : ControllerSpec
        The entry it names (type pd, lqi or lqg).
    design : Design
        For the arm, the design model's mode count, configuration and lumping.

    Returns
    -------
    PDStructure, LQRStructure or LQGStructure
        pd: :class:`~flexctrl.robustness.structures.PDStructure` (kp, kd; its rate filter, design point
        and holding torque fixed); lqi: ``LQRStructure(integral=True)`` (Q and integral weights); lqg:
        ``LQGStructure(integral=False)`` (Q weights and Kalman noise levels). ``span`` only when given.
    """
    from ..robustness.structures import LQGStructure, LQRStructure, PDStructure

    o = spec.options
    span = {} if robust.span is None else {"span": float(robust.span)}
    n = design.arm.n_links
    if spec.type == "pd":
        from ..robustness.structures import design_model

        dm = design_model(design.arm, design.configuration, design.design_modes, design.lumping)
        return PDStructure(kp=o["kp"], kd=o["kd"], dt=spec.dt, n_joints=n, rate_filter=o.get("rate_filter"),
                           configuration=tuple(dm.configuration), holding_torque=tuple(np.ravel(dm.u0)), **span)
    if spec.type not in ("lqi", "lqg"):
        raise ParameterError(f"robust.controller: type {spec.type!r} has no tuning structure; use pd, lqi or lqg")
    cls = LQRStructure if spec.type == "lqi" else LQGStructure
    return cls(arm=design.arm, configuration=design.configuration, n_modes=design.design_modes,
               lumping=design.lumping, dt=spec.dt, sensors=tuple(o["sensors"]), Q=dict(o["Q"]), R=o["R"],
               integral=spec.type == "lqi", integral_weight=o.get("integral_weight", 1.0),
               process_noise=o["process_noise"], measurement_noise=o["measurement_noise"], **span)


def tuning_constraints(robust, design):
    """The :class:`~flexctrl.robustness.tuning.TuningConstraints` of ``[robust]`` (settling on the design's manoeuvre)."""
    from ..robustness.tuning import TuningConstraints

    settle = robust.max_settling_time
    return TuningConstraints(min_disk_margin=robust.min_disk_margin, max_settling_time=settle,
                             maneuver=design.maneuver if settle is not None else None,
                             t_final=design.t_final if settle is not None else None,
                             torque_limit=design.torque_limit if settle is not None else None)


def tuned_options(spec, parameters: dict) -> dict:
    """``spec.options`` with the tuned ``parameters`` (a tuning result's ``{name: value}``) in place, shaper removed.

    Names as the structures give them: ``kp<i>``, ``kd<i>``, ``Q.<output>``, ``integral_weight<i>``,
    ``process_noise<i>``, ``measurement_noise.<sensor>`` (i 1-based).
    """
    o = {k: v for k, v in spec.options.items() if not k.startswith("shaper")}
    per_joint: dict = {}
    for name, v in parameters.items():
        if name.startswith("Q."):
            o["Q"] = dict(o["Q"], **{name[2:]: float(v)})
        elif name.startswith("measurement_noise."):
            per_joint.setdefault("measurement_noise", {})[name.split(".", 1)[1]] = float(v)
        else:
            key = name.rstrip("0123456789")
            per_joint.setdefault(key, {})[int(name[len(key):]) - 1] = float(v)
    for key, vals in per_joint.items():
        if key == "measurement_noise":
            o[key] = [vals[s] for s in o["sensors"]]
        else:
            o[key] = [vals[i] for i in sorted(vals)]
    return o
