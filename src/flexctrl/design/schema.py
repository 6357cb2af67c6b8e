"""The design-file schema (``designs/*.toml``, schema_version 1): every key, its type, unit and default.

A schema is a tree of :class:`Section` (a TOML table), :class:`Table` lists (arrays of tables) and
:class:`Field` leaves. :func:`validate` walks a parsed file against it and returns *every*
problem at once, each with its key path, the value, what was expected and, for a misspelt key,
"did you mean". The reference page ``docs/design-files.md`` is generated from this tree
(:func:`schema_reference`), so the documentation cannot drift from the checks.
"""

from __future__ import annotations

import difflib
import math
import reprlib
from dataclasses import dataclass
from typing import Any

__all__ = ["Field", "Section", "Table", "SCHEMA", "SCHEMA_VERSION", "Problem", "validate", "schema_reference"]

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Field:
    """A leaf key: ``kind`` in {"float", "int", "bool", "str", "strs", "floats", "float_or_floats",
    "int_or_ints", "str_or_ints", "table", "ranges" ({name = [low, high]}), "tables" ({name = {...}})};
    bounds apply to every number; ``choices`` to strings."""

    kind: str
    doc: str
    unit: str = ""
    required: bool = False
    default: Any = None
    minimum: float | None = None
    exclusive_minimum: bool = False
    maximum: float | None = None
    exclusive_maximum: bool = False
    allow_inf: bool = False
    choices: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Section:
    """A TOML table with known keys."""

    doc: str
    keys: dict
    required: bool = False


@dataclass(frozen=True)
class Table:
    """An array of TOML tables (``[[name]]``), each a :class:`Section`."""

    doc: str
    item: Section
    required: bool = False
    min_items: int = 1


#: largest |joint angle| [rad] of start, goal and configuration (~160 turns; sin/cos stay exact to ~1e-13)
ANGLE_LIMIT = 1e3

_POS = dict(minimum=0.0, exclusive_minimum=True)
_ANGLE = dict(minimum=-ANGLE_LIMIT, maximum=ANGLE_LIMIT)
_NONNEG = dict(minimum=0.0)

LINK = Section("One flexible link and its actuator (SI units).", {
    "length": Field("float", "link length l", "m", required=True, **_POS),
    "flexural_rigidity": Field("float", "flexural rigidity EI", "N m^2", required=True, **_POS),
    "linear_density": Field("float", "linear density rho", "kg/m", required=True, **_POS),
    "joint_stiffness": Field("float", "rotational spring sigma between gearhead shaft and link (inf: rigid)",
                             "N m/rad", required=True, allow_inf=True, **_NONNEG),
    "hub_inertia": Field("float", "rotor + gearhead inertia reflected to the shaft", "kg m^2", required=True, **_POS),
    "hub_mass": Field("float", "actuator mass, carried at the previous link's tip", "kg", default=0.0, **_NONNEG),
    "damping_ratio": Field("float", "modal damping ratio of this link's modes", "-", default=0.0,
                           minimum=0.0, maximum=1.0, exclusive_maximum=True),
})

SCHEMA = Section("A flexctrl design.", {
    "schema_version": Field("int", f"design-file format version (this is version {SCHEMA_VERSION})", required=True),
    "name": Field("str", "a title for the report", default="flexctrl design"),
    "arm": Section("The arm.", {
        "gravity": Field("float", "gravity along -y in the arm's plane (0: horizontal plane)", "m/s^2", default=0.0,
                         **_NONNEG),
        "links": Table("The links, base first.", LINK, required=True),
        "payload": Section("Rigid payload at the last link's tip.", {
            "mass": Field("float", "payload mass", "kg", required=True, **_NONNEG),
            "inertia": Field("float", "inertia about its own centre of mass", "kg m^2", required=True, **_NONNEG),
            "offset": Field("float", "centre of mass beyond the tip, along the tip tangent (negative: inboard "
                            "of the tip; any finite value is admissible)", "m", default=0.0),
        }),
    }),
    "models": Section("Mode counts, operating point and lumping policy.", {
        "design_modes": Field("int_or_ints", "modes per link of the design model (one int, or one per link)",
                              default=2, minimum=1),
        "truth_modes": Field("int_or_ints", "modes per link of the truth plant (>= design_modes)", default=4,
                             minimum=1),
        "configuration": Field("floats", f"joint angles of the linearisation, within +/-{ANGLE_LIMIT:g} (default: "
                                                 "maneuver start)", "rad",
                               **_ANGLE),
        "include_first_moment": Field("bool", "lumping: keep MD of the distal structure in each link's tip body",
                                      default=True),
        "truth": Field("str", "truth plant of the closed-loop runs", default="nonlinear",
                       choices=("nonlinear", "linear")),
    }),
    "controllers": Table("Controllers to design and compare.", Section("One controller.", {
        "name": Field("str", "label in the report", required=True),
        "type": Field("str", "controller type", required=True, choices=("pd", "lqg", "lqi", "mpc", "nmpc")),
        "dt": Field("float", "sample period", "s", required=True, **_POS),
        # the bound keeps the sampled loop's matrices finite (kp = 1e308 overflowed them); 1e15 is
        # far beyond any actuator and still lets a design force a divergence on purpose
        "kp": Field("float_or_floats", "pd: proportional gains (at most 1e15)", "N m/rad", **_NONNEG,
                    maximum=1e15),
        "kd": Field("float_or_floats", "pd: derivative gains (at most 1e15)", "N m s/rad", **_NONNEG,
                    maximum=1e15),
        "rate_filter": Field("float", "pd: cut-off of a first-order low-pass on each measured joint rate "
                             "(absent: unfiltered)", "rad/s", **_POS),
        "Q": Field("table", "lqg/lqi/mpc: output weights {output name = weight}"),
        "R": Field("float_or_floats", "lqg/lqi/mpc: torque weights", "1/(N m)^2", default=1.0, **_POS),
        "integral_weight": Field("float_or_floats", "lqi: weight of the integral states", default=1.0, **_NONNEG),
        "sensors": Field("strs", "lqg/lqi/mpc: plant outputs the observer reads"),
        "process_noise": Field("float", "lqg/lqi: torque disturbance covariance", "(N m)^2", default=1e-2, **_POS),
        "measurement_noise": Field("float", "lqg/lqi: sensor noise covariance", "unit^2", default=1e-6, **_POS),
        "horizon": Field("int", "mpc/nmpc: prediction horizon (steps)", default=20, minimum=1),
        "delay": Field("int", "computation delay: u[k] is applied this many samples after y[k] is sampled (0: the "
                       "idealisation of no delay, 1: what a real-time loop usually has); used by the closed-loop run "
                       "and by every stability interval and sweep of this controller", "samples", default=0,
                       minimum=0),
        "anti_windup": Field("bool", "lqi: back-calculation anti-windup of the integrators when the torque limit "
                             "clips the command (default true; the observer always sees the applied torque)"),
        "preview": Field("bool", "mpc: use the manoeuvre's reference over the horizon, so the MPC does not lag a "
                         "reference it knows (default true)"),
        "shaper": Field("str", "input shaper on the reference, designed from the closed-loop modes",
                        default="none", choices=("none", "zv", "zvd", "zvdd", "ei", "ei2", "ei3")),
        "shaper_max_damping": Field("float", "shape only closed-loop modes with damping ratio below this", "-",
                                    default=0.3, **_POS),
        "shaper_modes": Field("str_or_ints", "closed-loop modes the shaper targets: \"residual\" (the default: "
                              "those of the modes lighter than shaper_max_damping that carry the residual vibration "
                              "of the unshaped run on the truth plant, found from its spectrum), or a list of "
                              "1-based closed-loop mode numbers in ascending frequency, as the report's shaper table "
                              "numbers them (shaper_max_damping then does not apply)", choices=("residual",),
                              minimum=1),
    })),
    "maneuver": Section("The rest-to-rest move every controller performs.", {
        "start": Field("floats", f"initial joint angles, within +/-{ANGLE_LIMIT:g}", "rad", required=True, **_ANGLE),
        "goal": Field("floats", f"final joint angles, within +/-{ANGLE_LIMIT:g}", "rad", required=True, **_ANGLE),
        "duration": Field("float", "move duration (quintic profile; 0: step)", "s", required=True, **_NONNEG),
        "t_final": Field("float", "simulated time", "s", required=True, **_POS),
        "torque_limit": Field("float_or_floats", "actuator saturation |tau_i| <= limit", "N m", **_POS),
    }),
    "robustness": Section("The robustness study against one joint's stiffness.", {
        "joint": Field("int", "joint (1-based) whose stiffness is uncertain", required=True, minimum=1),
        "kind": Field("str", "study", default="sweep", choices=("sweep", "monte_carlo")),
        "range": Field("floats", "sweep: stiffness factors [low, high] of the nominal (must contain 1)",
                       default=[0.25, 4.0]),
        "samples": Field("int", "number of samples", default=25, minimum=1),
        "distribution": Field("str", "monte_carlo: stiffness distribution", default="lognormal",
                              choices=("lognormal", "uniform")),
        "spread": Field("float", "monte_carlo: log-normal sigma of ln(K), or uniform half-width factor", default=0.3,
                        **_POS),
        "seed": Field("int", "random seed (monte_carlo)", default=0, minimum=0),
        "executor": Field("str", "where samples run", default="serial", choices=("serial", "process", "dask")),
        "workers": Field("int", "process/dask workers", default=2, minimum=1),
        "simulate": Field("bool", "also simulate the manoeuvre at every sample (slower)", default=False),
        "interval": Field("bool", "compute each linear controller's exact stability interval", default=True),
    }),
    "robust": Section("Robust tuning (flexctrl.robustness.tuning.robust_tune) of one controller's free parameters for "
                      "the best worst case over a joint-stiffness range; the tuned controller joins the comparison as "
                      "\"<controller> (robust)\".", {
        "controller": Field("str", "name of the [[controllers]] entry to tune (type pd, lqi or lqg; its gains or "
                            "weights are the first start, its dt, sensors and other keys are kept; a shaper is not "
                            "part of the feedback law and is left out). Structures: pd -> kp, kd per joint; lqi -> the "
                            "Q weights and integral weights; lqg -> the Q weights and the Kalman noise levels",
                            required=True),
        "joints": Field("int_or_ints", "joints (1-based) whose stiffness is uncertain", default=[1], minimum=1),
        "range": Field("floats", "stiffness factors [low, high] of each tuned joint's nominal (must contain 1)",
                       default=[0.25, 4.0]),
        "objective": Field("str", "the worst case maximised: least damping ratio or least decay rate (continuous "
                           "equivalent, s = ln z / dt)", default="damping", choices=("damping", "decay")),
        "min_disk_margin": Field("float", "constraint: least disk margin of the actuator loops at the nominal",
                                 "-", minimum=0.0, exclusive_minimum=True, maximum=2.0, exclusive_maximum=True),
        "max_settling_time": Field("float", "constraint: largest joint settling time of the design's [maneuver] on "
                                   "the linear nominal truth plant (simulated for maneuver.t_final)", "s", **_POS),
        "n_starts": Field("int", "local searches: the named controller plus n_starts - 1 seeded Latin-hypercube "
                          "starts", default=4, minimum=1),
        "max_evaluations": Field("int", "candidate evaluations per start", default=300, minimum=10),
        "n_grid": Field("int", "log-spaced stiffness grid points per joint range (refined at the worst point)",
                        default=17, minimum=3),
        "span": Field("float", "bounds of every parameter: initial / span .. initial x span (absent: 10 for pd, "
                      "100 for lqi and lqg)", "-", minimum=1.0, exclusive_minimum=True),
        "seed": Field("int", "seed of the Latin-hypercube starts", default=0, minimum=0),
        "executor": Field("str", "where the starts run", default="serial", choices=("serial", "process", "dask")),
        "workers": Field("int", "process/dask workers", default=2, minimum=1),
    }),
    "uncertainty": Section("Uncertainty in several arm parameters: Monte Carlo, worst case and robust stability "
                           "margin of every linear loop (the nominal designs and the robust one).", {
        "parameters": Field("ranges", "{name = [low, high]} in SI units; names joint_stiffness<j> [N m/rad], "
                            "flexural_rigidity<j> [N m^2], linear_density<j> [kg/m], hub_inertia<j> [kg m^2], "
                            "damping_ratio<j> [-] (j: 1-based link), payload_mass [kg], payload_inertia [kg m^2], "
                            "payload_offset [m, signed]; each range must contain the nominal value",
                            required=True),
        "distributions": Field("tables", "Monte Carlo draws per parameter: {name = {kind = \"lognormal\", log_std = "
                               "0.3}} (median: the nominal) or {kind = \"uniform\"} (on its range, the default of a "
                               "parameter not listed)"),
        "samples": Field("int", "Monte Carlo samples per loop", default=200, minimum=1),
        "seed": Field("int", "random seed of the Monte Carlo and of the worst-case searches", default=0, minimum=0),
        "worst_case": Field("bool", "search the worst case in the stated box", default=True),
        "margin": Field("bool", "compute the robust stability margin k (bisection on the box scale)", default=True),
        "k_max": Field("float", "largest box scale the margin searches", "-", default=4.0, **_POS),
        "margin_rtol": Field("float", "relative width of the margin's final bracket", "-", default=1e-6,
                             minimum=0.0, exclusive_minimum=True, maximum=0.1),
        "starts": Field("int", "local optimisations of each worst-case search (from its worst samples)", default=3,
                        minimum=0),
        "search_samples": Field("int", "uniform draws of each worst-case search (plus the box's vertices and the "
                                "nominal)", default=64, minimum=0),
        "max_evaluations": Field("int", "evaluations per local optimisation", default=200, minimum=1),
        "executor": Field("str", "where the Monte Carlo samples run", default="serial",
                          choices=("serial", "process", "dask")),
        "workers": Field("int", "process/dask workers", default=2, minimum=1),
        "simulate": Field("bool", "also simulate the manoeuvre at every Monte Carlo sample (slower)", default=False),
    }),
    "seed_figures": Section("The seed paper's dimensionless study (Figures 2-11).", {
        "figures": Field("int_or_ints", "figure numbers (2..11)", default=[2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
                         minimum=2, maximum=11),
        "samples": Field("int", "K samples per curve", default=200, minimum=2),
    }),
})


@dataclass(frozen=True)
class Problem:
    """One problem of a design file."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 8, 6, 80, 80, 40


def _show(v) -> str:
    """``repr`` of a value for a message: bounded in depth and length (a file can hold anything)."""
    return _REPR.repr(v)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_number(path, v, f: Field, integer: bool, out: list):
    if integer and not (isinstance(v, int) and not isinstance(v, bool)):
        out.append(Problem(path, f"expected an integer, got {_show(v)}"))
        return
    if not _is_number(v):
        out.append(Problem(path, f"expected a number{' [' + f.unit + ']' if f.unit else ''}, got {_show(v)}"))
        return
    if isinstance(v, float) and math.isnan(v):
        out.append(Problem(path, "expected a number, got nan"))
        return
    if isinstance(v, float) and math.isinf(v) and not (f.allow_inf and v > 0):
        out.append(Problem(path, f"expected a finite number, got {_show(v)}"))
        return
    if f.minimum is not None and (v < f.minimum or (f.exclusive_minimum and v == f.minimum)):
        op = ">" if f.exclusive_minimum else ">="
        out.append(Problem(path, f"expected {op} {f.minimum:g}{' ' + f.unit if f.unit else ''}, got {_show(v)}"))
    if f.maximum is not None and (v > f.maximum or (f.exclusive_maximum and v == f.maximum)):
        op = "<" if f.exclusive_maximum else "<="
        out.append(Problem(path, f"expected {op} {f.maximum:g}, got {_show(v)}"))


def _check_field(path, v, f: Field, out: list):
    k = f.kind
    if k in ("float", "int"):
        _check_number(path, v, f, k == "int", out)
    elif k == "bool":
        if not isinstance(v, bool):
            out.append(Problem(path, f"expected true or false, got {_show(v)}"))
    elif k == "str":
        if not isinstance(v, str):
            out.append(Problem(path, f"expected a string, got {_show(v)}"))
        elif f.choices and v not in f.choices:
            near = difflib.get_close_matches(v, f.choices, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            out.append(Problem(path, f"expected one of {list(f.choices)}, got {_show(v)}{hint}"))
    elif k == "strs":
        if not (isinstance(v, list) and all(isinstance(s, str) for s in v) and v):
            out.append(Problem(path, f"expected a non-empty list of strings, got {_show(v)}"))
    elif k == "str_or_ints":
        if isinstance(v, str):
            _check_field(path, v, Field("str", f.doc, choices=f.choices), out)
        elif isinstance(v, list) and v:
            for i, w in enumerate(v):
                _check_number(f"{path}[{i}]", w, f, True, out)
            if len(set(map(repr, v))) != len(v):
                out.append(Problem(path, f"expected distinct mode numbers, got {_show(v)}"))
        else:
            out.append(Problem(path, f"expected one of {list(f.choices or ())} or a non-empty list of integers, got "
                                     f"{_show(v)}"))
    elif k == "table":
        if not isinstance(v, dict):
            out.append(Problem(path, f"expected a table {{name = value, ...}}, got {_show(v)}"))
        else:
            for name, w in v.items():
                _check_number(f"{path}.{name}", w, Field("float", "", minimum=0.0), False, out)
    elif k == "ranges":
        if not isinstance(v, dict) or not v:
            out.append(Problem(path, f"expected a non-empty table {{name = [low, high], ...}}, got {_show(v)}"))
            return
        for name, w in v.items():
            if not (isinstance(w, list) and len(w) == 2):
                out.append(Problem(f"{path}.{name}", f"expected [low, high], got {_show(w)}"))
                continue
            bad = len(out)
            for i, x in enumerate(w):
                _check_number(f"{path}.{name}[{i}]", x, Field("float", ""), False, out)
            if len(out) == bad and not w[0] < w[1]:
                out.append(Problem(f"{path}.{name}", f"expected low < high, got {_show(w)}"))
    elif k == "tables":
        if not isinstance(v, dict):
            out.append(Problem(path, f"expected a table {{name = {{...}}, ...}}, got {_show(v)}"))
            return
        for name, w in v.items():
            if not isinstance(w, dict):
                out.append(Problem(f"{path}.{name}", f"expected a table {{kind = ...}}, got {_show(w)}"))
    elif k in ("floats", "float_or_floats", "int_or_ints"):
        scalar_ok = k != "floats"
        integer = k == "int_or_ints"
        if isinstance(v, list):
            if not v:
                out.append(Problem(path, "expected a non-empty list"))
            for i, w in enumerate(v):
                _check_number(f"{path}[{i}]", w, f, integer, out)
        elif scalar_ok:
            _check_number(path, v, f, integer, out)
        else:
            out.append(Problem(path, f"expected a list of numbers{' [' + f.unit + ']' if f.unit else ''}, got {_show(v)}"))


def _walk(path: str, data, node: Section, out: list):
    if not isinstance(data, dict):
        out.append(Problem(path or "<file>", f"expected a table, got {_show(data)}"))
        return
    for key, value in data.items():
        sub = f"{path}.{key}" if path else key
        if key not in node.keys:
            near = difflib.get_close_matches(key, list(node.keys), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f"; known keys: {', '.join(node.keys)}"
            out.append(Problem(sub, f"unknown key{hint}"))
            continue
        spec = node.keys[key]
        if isinstance(spec, Section):
            _walk(sub, value, spec, out)
        elif isinstance(spec, Table):
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                out.append(Problem(sub, f"expected an array of tables ([[{sub}]]), got {_show(value)}"))
            elif len(value) < spec.min_items:
                out.append(Problem(sub, f"expected at least {spec.min_items} entry"))
            else:
                for i, item in enumerate(value):
                    _walk(f"{sub}[{i}]", item, spec.item, out)
        else:
            _check_field(sub, value, spec, out)
    for key, spec in node.keys.items():
        if getattr(spec, "required", False) and key not in data:
            sub = f"{path}.{key}" if path else key
            what = "section" if isinstance(spec, (Section, Table)) else "key"
            out.append(Problem(sub, f"missing required {what}"))


def validate(data: dict) -> list[Problem]:
    """Every schema problem of a parsed design (types, ranges, unknown and missing keys)."""
    out: list[Problem] = []
    _walk("", data, SCHEMA, out)
    if "schema_version" in data and data["schema_version"] != SCHEMA_VERSION and \
            not any(p.path == "schema_version" for p in out):
        out.append(Problem("schema_version", f"this flexctrl reads version {SCHEMA_VERSION}, got "
                                             f"{_show(data['schema_version'])}"))
    return out


def schema_reference() -> str:
    """The schema as a markdown reference (every key, type, unit, default, and what it means)."""
    lines = [f"# Design-file reference (schema_version {SCHEMA_VERSION})", "",
             "Design files are TOML. Units are SI; angles in radians. Keys not listed are rejected.", ""]

    def emit(prefix, node: Section):
        rows = []
        subs = []
        for key, spec in node.keys.items():
            path = f"{prefix}.{key}" if prefix else key
            if isinstance(spec, Section):
                subs.append((f"[{path}]", path, spec))
            elif isinstance(spec, Table):
                subs.append((f"[[{path}]]", path, spec.item))
            else:
                req = "required" if spec.required else (f"default `{spec.default!r}`" if spec.default is not None
                                                         else "optional")
                extra = f" One of {', '.join(spec.choices)}." if spec.choices else ""
                rows.append(f"| `{key}` | {spec.kind} | {spec.unit or '-'} | {req} | {spec.doc}.{extra} |")
        if rows:
            lines.extend(["| key | type | unit | default | meaning |", "| --- | --- | --- | --- | --- |", *rows, ""])
        for title, path, spec in subs:
            lines.extend([f"## `{title}`", "", spec.doc if isinstance(spec, Section) else "", ""])
            emit(path, spec)

    lines.extend(["## Top level", ""])
    emit("", SCHEMA)
    return "\n".join(lines)
