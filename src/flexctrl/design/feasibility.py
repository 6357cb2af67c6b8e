"""Numerical feasibility of a design: what a run would fail on, found before it runs.

Two kinds of check, both cheap (no closed-loop run, no nonlinear model):

* :func:`check_scales` (arithmetic only): every derived scale of every link is a finite, non-zero
  float64 (mass rho l, inertia rho l^3 / 3, time scale tau = l^2 sqrt(rho / EI), K = sigma l / EI),
  the hub and the payload are within :data:`RATIO_LIMIT` of the link they sit on, the lumped tip
  bodies' groups Lambda, Gamma, mu are finite and at most :data:`GROUP_LIMIT`, and the robustness study's stiffness factors stay within
  1 / :data:`STIFFNESS_FACTOR_LIMIT` .. :data:`STIFFNESS_FACTOR_LIMIT` of the nominal.
* :func:`check_feasibility` (the design steps of a run): the linearised design and truth models,
  every controller designed on the design model exactly as the run designs it (the Riccati
  equations of LQG/LQI; an MPC's or NMPC's LQR on the same weights), the closed loop of every
  linear controller on the design model (finite poles: absurd gains are refused here), and every
  input shaper from the closed-loop modes lighter than ``shaper_max_damping``.

Each returns a list of :class:`~flexctrl.design.schema.Problem` naming the key to change (a
failing derived quantity names the input whose magnitude is the most extreme; messages name links
and joints 1-based, key paths keep the file's 0-based list indices).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import ParameterError
from .schema import Problem

__all__ = ["check_scales", "check_feasibility", "RATIO_LIMIT", "GROUP_LIMIT",
           "STIFFNESS_FACTOR_LIMIT", "SAMPLES_PER_RUN_MIN", "FREQUENCY_SCALE_LIMIT", "GRAVITY_LIMIT"]

#: hub inertia / link inertia and payload / link ratios allowed (either way)
RATIO_LIMIT = 1e6
#: the frequency scale 1 / tau of every link lies within [1 / this, this] rad/s
FREQUENCY_SCALE_LIMIT = 1e9
#: largest gravity [m/s^2]
GRAVITY_LIMIT = 1e4
#: largest tip-body group Lambda, Gamma, |mu| of a link's mode problem
GROUP_LIMIT = 1e8
#: robustness stiffness factors are within [1 / this, this] x nominal
STIFFNESS_FACTOR_LIMIT = 1e6
#: a closed-loop run has at least this many samples (t_final / dt)
SAMPLES_PER_RUN_MIN = 10
#: standard deviations of a log-normal draw that must stay within the factor limit
_LOGNORMAL_SIGMAS = 6.0

def _extreme(values: dict) -> str:
    """The key whose value is farthest from 1 in orders of magnitude (the likely culprit)."""
    finite = {k: abs(v) for k, v in values.items() if v != 0 and math.isfinite(v)}
    return max(finite, key=lambda k: abs(math.log10(finite[k]))) if finite else next(iter(values))


def _bad(v: float, *, zero_ok: bool = False) -> bool:
    return not math.isfinite(v) or (v == 0 and not zero_ok)


def _link_scales(i: int, link, out: list) -> bool:
    p = f"arm.links[{i}]"
    l, EI, rho = link.length, link.flexural_rigidity, link.linear_density
    with np.errstate(all="ignore"):
        f = np.float64
        scales = {
            "mass rho l [kg]": (f(rho) * f(l), ("length", "linear_density")),
            "inertia about the joint, rho l^3 / 3 [kg m^2],": (f(rho) * f(l) ** 3 / 3, ("length", "linear_density")),
            "time scale tau = l^2 sqrt(rho / EI) [s]": (f(l) ** 2 * np.sqrt(f(rho) / f(EI)),
                                                             ("length", "linear_density", "flexural_rigidity")),
            "frequency scale 1 / tau [rad/s]": (1 / (f(l) ** 2 * np.sqrt(f(rho) / f(EI))),
                                                    ("length", "linear_density", "flexural_rigidity")),
            "bending stiffness EI / l [N m/rad]": (f(EI) / f(l), ("length", "flexural_rigidity")),
        }
        if math.isfinite(link.joint_stiffness) and link.joint_stiffness > 0:
            scales["group K = sigma l / EI"] = (f(link.joint_stiffness) * f(l) / f(EI),
                                          ("joint_stiffness", "length", "flexural_rigidity"))
    ok = True
    for what, (v, keys) in scales.items():
        if _bad(float(v)):
            key = _extreme({k: getattr(link, k) for k in keys})
            out.append(Problem(f"{p}.{key}", f"{getattr(link, key)!r} makes the {what} of link {i + 1} "
                                             f"{'overflow' if not math.isfinite(v) else 'underflow to 0'} in float64 "
                                             f"({', '.join(f'{k} = {getattr(link, k):g}' for k in keys)}); give SI "
                                             "values of a physical link"))
            ok = False
            break
    if ok:
        w = 1 / (l**2 * math.sqrt(rho / EI))
        if not 1 / FREQUENCY_SCALE_LIMIT <= w <= FREQUENCY_SCALE_LIMIT:
            keys = ("length", "linear_density", "flexural_rigidity")
            key = _extreme({k: getattr(link, k) for k in keys})
            out.append(Problem(f"{p}.{key}", f"{getattr(link, key)!r} puts link {i + 1}'s frequency scale 1 / tau = "
                                             f"sqrt(EI / rho) / l^2 at {w:.3g} rad/s ({', '.join(f'{k} = {getattr(link, k):g}' for k in keys)}); "
                                             f"supported: {1 / FREQUENCY_SCALE_LIMIT:g}..{FREQUENCY_SCALE_LIMIT:g} rad/s"))
            return False
        inertia = rho * l**3 / 3
        r = link.hub_inertia / inertia
        if not 1 / RATIO_LIMIT <= r <= RATIO_LIMIT:
            out.append(Problem(f"{p}.hub_inertia", f"{link.hub_inertia:g} kg m^2 is {r:.3g} times link {i + 1}'s own "
                                                   f"inertia about its joint (rho l^3 / 3 = {inertia:.4g} kg m^2); "
                                                   f"supported ratios are {1 / RATIO_LIMIT:g}..{RATIO_LIMIT:g} (beyond "
                                                   "them the model's mass matrix is numerically singular)"))
            ok = False
    return ok


def _payload_scales(arm, out: list) -> bool:
    pl, last = arm.payload, arm.links[-1]
    m_link, j_link = last.linear_density * last.length, last.linear_density * last.length ** 3 / 3
    checks = (("mass", pl.mass / m_link, f"times the last link's mass ({m_link:.4g} kg)"),
              ("inertia", pl.inertia / j_link, f"times the last link's inertia about its joint ({j_link:.4g} kg m^2)"),
              ("offset", abs(pl.offset) / last.length, f"times the last link's length ({last.length:g} m), in size"))
    ok = True
    for key, ratio, what in checks:
        if not ratio <= RATIO_LIMIT:
            out.append(Problem(f"arm.payload.{key}", f"{getattr(pl, key):g} is {ratio:.3g} {what}; at most "
                                                     f"{RATIO_LIMIT:g} times is supported"))
            ok = False
    return ok


def _robustness(design, out: list) -> None:
    rb = design.robustness
    lo, hi = 1 / STIFFNESS_FACTOR_LIMIT, STIFFNESS_FACTOR_LIMIT
    if rb.kind == "sweep":
        if not (lo <= rb.range[0] and rb.range[1] <= hi):
            out.append(Problem("robustness.range", f"stiffness factors {list(rb.range)} of joint {rb.joint + 1}'s "
                                                   f"nominal; supported factors are {lo:g}..{hi:g}"))
        return
    if rb.distribution == "lognormal":
        top = math.log(hi) / _LOGNORMAL_SIGMAS
        if rb.spread > top:
            out.append(Problem("robustness.spread", f"a log-normal sigma of ln(K) of {rb.spread:g} draws stiffness "
                                                    f"factors beyond {lo:g}..{hi:g} of joint {rb.joint + 1}'s nominal "
                                                    f"(at {_LOGNORMAL_SIGMAS:g} sigma); expected spread <= {top:.3g}"))
    elif 1 + rb.spread > hi:
        out.append(Problem("robustness.spread", f"a uniform half-width factor of {rb.spread:g} spans stiffness factors "
                                                f"beyond {lo:g}..{hi:g} of joint {rb.joint + 1}'s nominal; expected "
                                                f"spread <= {hi - 1:g}"))


def _rigid_holding_torque(arm, angles) -> np.ndarray:
    """Gravity torque of the rigid arm at joint angles ``angles`` [rad] (a feasibility estimate) [N m].

    tau_i = g sum over the bodies beyond joint i of m_b (x_b - x_joint_i), from the one copy of the
    planar kinematics (:func:`flexctrl.models.arm.kinematics.rigid_chain`).
    """
    from ..models.arm.kinematics import rigid_chain

    chain = rigid_chain(arm.links, arm.payload, angles)
    return np.array([arm.gravity * sum(b.mass * (b.centre[0] - chain.pose.joints[i][0])
                                       for b in chain.bodies if b.link >= i) for i in range(arm.n_links)])


def _holding_torque(design, out: list) -> None:
    """The torque limit must hold the (rigid) arm against gravity at the start and the goal."""
    arm, man, limit = design.arm, design.maneuver, design.torque_limit
    if not (arm.gravity > 0 and man is not None and limit is not None):
        return
    for which in ("start", "goal"):
        hold = np.abs(_rigid_holding_torque(arm, getattr(man, which)))
        if np.any(hold > np.asarray(limit)):
            out.append(Problem("maneuver.torque_limit", f"infeasible: holding the arm at the {which} needs about "
                                                        f"{[float(f'{h:.4g}') for h in hold]} N m against gravity, "
                                                        f"more than the limit {list(limit)}"))


def _study_scales(design, out: list) -> None:
    """[robust] factors and [uncertainty] boxes (scaled to k_max for the margin) within the supported factors."""
    lo, hi = 1 / STIFFNESS_FACTOR_LIMIT, STIFFNESS_FACTOR_LIMIT
    rs, us = design.robust, design.uncertainty
    if rs is not None and not (lo <= rs.range[0] and rs.range[1] <= hi):
        out.append(Problem("robust.range", f"stiffness factors {list(rs.range)} of the nominal; supported factors are "
                                           f"{lo:g}..{hi:g}"))
    if us is None:
        return
    from ..robustness.uncertainty import parameter_value

    k = us.k_max if us.margin else 1.0
    last = design.arm.links[-1]
    scale_of = {"payload_mass": last.linear_density * last.length,
                "payload_inertia": last.linear_density * last.length ** 3 / 3, "payload_offset": last.length}
    for name, (a, b) in us.ranges.items():
        p0 = parameter_value(design.arm, name)
        top = p0 + k * (b - p0)
        bottom = p0 - k * (p0 - a)
        ref = scale_of.get(name, p0)
        kind = name.rstrip("0123456789")
        if kind == "damping_ratio":
            continue  # the box keeps damping ratios in [0, 1)
        if not (abs(top) <= hi * ref and abs(bottom) <= hi * ref):
            what = "the box of scale uncertainty.k_max = " + f"{k:g}" if us.margin else "the range"
            out.append(Problem(f"uncertainty.parameters.{name}", f"{what} reaches [{bottom:.3g}, {top:.3g}], beyond "
                                                                  f"{hi:g} x {ref:.4g} (the nominal, or the last "
                                                                  "link's own scale for the payload)"))
    for name, d in us.distributions.items():
        if d["kind"] == "lognormal" and d["log_std"] > math.log(hi) / _LOGNORMAL_SIGMAS:
            out.append(Problem(f"uncertainty.distributions.{name}.log_std",
                               f"{d['log_std']:g} draws factors beyond {lo:g}..{hi:g} of the median (at "
                               f"{_LOGNORMAL_SIGMAS:g} sigma); expected log_std <= "
                               f"{math.log(hi) / _LOGNORMAL_SIGMAS:.3g}"))


def check_scales(design) -> list[Problem]:
    """Arithmetic checks of a loaded design (see module docstring); no model is built."""
    out: list[Problem] = []
    arm = design.arm
    if arm is None:
        return out
    ok = all([_link_scales(i, link, out) for i, link in enumerate(arm.links)])
    if arm.payload is not None and ok:
        ok = _payload_scales(arm, out)
    if arm.gravity > GRAVITY_LIMIT:
        out.append(Problem("arm.gravity", f"expected at most {GRAVITY_LIMIT:g} m/s^2 (about 1000 g), got {arm.gravity:g}"))
        ok = False
    elif ok and arm.gravity > 0 and not all(math.isfinite(arm.gravity * link.linear_density * link.length * link.length)
                                          for link in arm.links):
        out.append(Problem("arm.gravity", f"{arm.gravity:g} m/s^2 makes the gravity torques overflow"))
        ok = False
    if ok:
        _groups(design, out)
    if ok and not out:  # on a physical scale only: beyond it the problems above name the key that is off
        _holding_torque(design, out)
    if design.robustness is not None:
        _robustness(design, out)
    _study_scales(design, out)
    if design.maneuver is not None:
        for i, spec in enumerate(design.controllers):
            if design.t_final / spec.dt < SAMPLES_PER_RUN_MIN:
                out.append(Problem(f"controllers[{i}].dt", f"{spec.dt:g} s gives fewer than {SAMPLES_PER_RUN_MIN} "
                                                           f"samples over maneuver.t_final = {design.t_final:g} s; "
                                                           f"expected dt <= {design.t_final / SAMPLES_PER_RUN_MIN:g} s"))
    return out


def _groups(design, out: list) -> None:
    from ..models.lumping import lumped_tip_bodies
    from ..params import dimensionless_groups

    try:
        with warnings.catch_warnings(), np.errstate(all="raise"):
            warnings.simplefilter("error", RuntimeWarning)
            tips = lumped_tip_bodies(design.arm, design.lumping)
            groups = [dimensionless_groups(link, tip) for link, tip in zip(design.arm.links, tips)]
    except Exception as exc:  # noqa: BLE001 - any failure here is the design's
        out.append(Problem("arm", f"the links' tip bodies cannot be computed: {' '.join(str(exc).split())}"))
        return
    for i, g in enumerate(groups):
        for name in ("Lambda", "Gamma", "mu"):
            v = getattr(g, name)
            if not abs(v) <= GROUP_LIMIT:
                beyond = "the payload" if i == design.arm.n_links - 1 else f"the links beyond link {i + 1}"
                out.append(Problem(f"arm.links[{i}]", f"the tip body of link {i + 1} ({beyond}) gives {name} = {v:.3g}; "
                                                      f"at most {GROUP_LIMIT:g} is supported (a tip body that heavy "
                                                      "leaves the link's modes numerically undefined)"))
                break


def _design_hint(design, model=None, dt=None) -> str:
    """Where a failed design most likely comes from: a zero joint stiffness, or modes far beyond 1 / dt."""
    zero = [i for i, link in enumerate(design.arm.links) if link.joint_stiffness == 0]
    if zero:
        return "; " + ", ".join(f"arm.links[{i}].joint_stiffness = 0 leaves link {i + 1} uncoupled from its motor "
                                "(uncontrollable)" for i in zero)
    if model is not None and dt is not None:
        w = np.asarray(model.natural_frequencies, float)
        if w.size and np.all(np.isfinite(w)) and float(w.max()) * dt > 100.0:
            i = int(np.argmax([1 / link.time_scale for link in design.arm.links]))
            link = design.arm.links[i]
            return (f"; the design model's fastest mode, {float(w.max()):.3g} rad/s, is {float(w.max()) * dt:.3g} "
                    f"radians per sample period: a much shorter dt, or check arm.links[{i}] (length = {link.length:g} "
                    f"m, flexural_rigidity = {link.flexural_rigidity:g} N m^2, linear_density = "
                    f"{link.linear_density:g} kg/m, hub_inertia = {link.hub_inertia:g} kg m^2)")
    return ""


def _one_line(exc: Exception) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}" if not str(exc).strip() == "" else type(exc).__name__


def _robust_feasibility(design) -> list[Problem]:
    """The [robust] structure built from its entry, and its first start (the entry's values) designed."""
    from .builders import robust_structure

    rs = design.robust
    spec = next(c for c in design.controllers if c.name == rs.controller)
    try:
        structure = robust_structure(rs, spec, design)
        structure.build(structure.initial)
    except Exception as exc:  # noqa: BLE001 - any failure here is the design's
        return [Problem("robust.controller", f"the tuning structure of {spec.name!r} cannot be built "
                                             f"({_one_line(exc)}); check the entry and robust.span")]
    return []


def check_feasibility(design) -> list[Problem]:
    """Build what a run designs first (models, controllers, shapers) and report what fails.

    Runs with RuntimeWarnings as errors: an overflow while designing is a failure of the design.
    """
    from ..controllers.lqr import lqr_design
    from ..controllers.shaping import input_shaper
    from ..models.linearize import coupled_model
    from .builders import build_controller, explicit_shaper_modes
    from ..robustness.closed_loop import closed_loop, closed_loop_modes

    out: list[Problem] = []
    if design.arm is None:
        return out
    arm = design.arm
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        models = {}
        for key, modes in (("models.design_modes", design.design_modes), ("models.truth_modes", design.truth_modes)):
            try:
                m = coupled_model(arm, design.configuration, n_modes=modes, lumping=design.lumping)
                if not (np.all(np.isfinite(m.ss.A)) and np.all(np.isfinite(m.ss.B))):
                    raise ArithmeticError("its state matrices are not finite")
                models[key] = m
            except Exception as exc:  # noqa: BLE001 - any failure of the model build is the design's
                out.append(Problem(key, f"the linearised model with {list(modes)} modes per link cannot be built "
                                        f"({_one_line(exc)}); check the arm's parameters{_design_hint(design)}"))
        dm = models.get("models.design_modes")
        if dm is None:
            return out
        if design.robust is not None:
            out += _robust_feasibility(design)
        for i, spec in enumerate(design.controllers):
            p = f"controllers[{i}]"
            o = spec.options
            try:
                if spec.type in ("pd", "lqg", "lqi"):
                    ctl = build_controller(spec, dm, arm.n_links, design.torque_limit)
                else:  # MPC/NMPC: their terminal weight is this LQR's Riccati solution
                    lqr_design(dm, o["Q"], o["R"], dt=spec.dt)
                    ctl = None
            except Exception as exc:  # noqa: BLE001
                out.append(Problem(p, f"{spec.type} design of {spec.name!r} fails on the design model "
                                      f"({_one_line(exc)}){_design_hint(design, dm, spec.dt)}"))
                continue
            if ctl is None:
                continue
            try:  # the robustness study and the report analyse this loop: it must be a finite system
                poles = closed_loop(ctl, dm).poles()
                if not np.all(np.isfinite(poles)):
                    raise ArithmeticError("its poles are not finite")
            except Exception as exc:  # noqa: BLE001
                out.append(Problem(p, f"the closed loop of {spec.name!r} on the design model cannot be analysed "
                                      f"({_one_line(exc)}); check its gains"))
                continue
            if o.get("shaper", "none") == "none":
                continue
            try:
                wn, zeta = closed_loop_modes(ctl, dm, delay=spec.delay)
            except Exception as exc:  # noqa: BLE001
                out.append(Problem(f"{p}.shaper", f"the closed-loop modes of {spec.name!r} cannot be computed "
                                                  f"({_one_line(exc)})"))
                continue
            modes = o.get("shaper_modes", "residual")
            if modes == "residual":  # the run picks among these; the shaper of all of them bounds the design
                sel = zeta < o["shaper_max_damping"]
            else:
                try:
                    sel = explicit_shaper_modes(modes, wn, zeta, where=f"{p}.shaper_modes")
                except ParameterError as exc:
                    out.append(Problem(f"{p}.shaper_modes", str(exc).split(": ", 1)[1]))
                    continue
            if modes == "residual" and not np.any(sel):
                lightest = f"; the lightest has damping ratio {float(np.min(zeta)):.3g}" if zeta.size else \
                    "; the closed loop has no oscillatory mode"
                out.append(Problem(f"{p}.shaper_max_damping", f"no closed-loop mode of {spec.name!r} is lighter than "
                                                              f"{o['shaper_max_damping']:g}{lightest}"))
                continue
            try:
                input_shaper(o["shaper"], omega=list(wn[sel]), zeta=list(zeta[sel]))
            except Exception as exc:  # noqa: BLE001
                out.append(Problem(f"{p}.shaper", f"the {o['shaper']!r} shaper of {spec.name!r} cannot be designed "
                                                  f"from its closed-loop modes ({_one_line(exc)})"))
    return out
