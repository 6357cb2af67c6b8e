"""Load a design file into the same validated objects the Python API uses, reporting every problem.

:func:`load_design` parses TOML with ``tomllib``, applies ``--set key=value`` overrides, checks the
schema (:mod:`.schema`) and then the cross-key rules (mode counts per link, sizes of angle and
gain lists, sensors that exist, a robustness range that contains the nominal, feasible torque
limits), and raises one :class:`DesignError` listing all of them, each with its key path.
Nothing is written anywhere: validation comes before any output.
"""

from __future__ import annotations

import copy
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..models.lumping import LumpingPolicy
from ..params import Arm, Link, Payload
from ..maneuver import Maneuver
from .schema import SCHEMA, Problem, Section, Table, validate
from .studies import RobustSpec, UncertaintySpec, robust_spec, uncertainty_spec

__all__ = ["Design", "ControllerSpec", "RobustnessSpec", "RobustSpec", "UncertaintySpec", "DesignError", "load_design",
           "resolve_design_path", "apply_overrides",
           "resolved"]


class DesignError(ParameterError):
    """A design file with problems; ``problems`` lists them (each has ``path`` and ``message``)."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source = source
        self.problems = problems
        lines = "\n".join(f"  {p}" for p in problems)
        super().__init__(f"{source}: {len(problems)} problem(s)\n{lines}")


@dataclass(frozen=True, kw_only=True)
class ControllerSpec:
    """One ``[[controllers]]`` entry, validated (see docs/design-files.md for the keys).

    ``delay`` [samples]: computation delay between sampling y[k] and applying u[k], used by the
    closed-loop run and every interval and sweep of this controller; ``options`` holds the other
    keys with their defaults (``anti_windup`` for lqi and ``preview`` for mpc default to true).
    """

    name: str
    type: str
    dt: float
    options: dict
    delay: int = 0


@dataclass(frozen=True, kw_only=True)
class RobustnessSpec:
    """The ``[robustness]`` section, validated; ``joint`` is 0-based here (1-based in files)."""

    joint: int
    kind: str
    range: tuple
    samples: int
    distribution: str
    spread: float
    seed: int
    executor: str
    workers: int
    simulate: bool
    interval: bool
    progress: bool = False


@dataclass(frozen=True, kw_only=True, eq=False)
class Design:
    """A validated design: flexctrl objects plus the resolved key-value tree (defaults filled in)."""

    name: str
    arm: Arm | None
    design_modes: tuple | None
    truth_modes: tuple | None
    configuration: tuple | None
    lumping: LumpingPolicy | None
    truth: str
    controllers: tuple
    maneuver: Maneuver | None
    t_final: float | None
    torque_limit: tuple | None
    robustness: RobustnessSpec | None
    seed_figures: dict | None
    source: str
    data: dict = field(repr=False)
    robust: RobustSpec | None = None
    uncertainty: UncertaintySpec | None = None


def _parse_value(text: str):
    """A ``--set`` value in TOML syntax; a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ValueError("nested too deeply") from None


def apply_overrides(data: dict, overrides) -> list[Problem]:
    """Apply ``key.path=value`` strings in place (value in TOML syntax; ``controllers[1].dt=0.001``).

    List entries are addressed 0-based, as in the parsed file (``arm.links[0]`` is the first link).
    """
    problems = []
    for item in overrides or ():
        if not isinstance(item, str) or "=" not in item:
            problems.append(Problem("--set", f"expected key=value, got {item!r}"))
            continue
        key, text = item.split("=", 1)
        key = key.strip()
        parts = key.replace("]", "").replace("[", ".").split(".")
        if not key or any(not part.strip() for part in parts):
            problems.append(Problem("--set", f"empty key path in {item!r}; expected key.path=value, e.g. "
                                             "maneuver.duration=2.0 or 'controllers[0].dt=0.001'"))
            continue
        try:
            value = _parse_value(text.strip())
        except ValueError as exc:
            problems.append(Problem(key, f"--set value {exc}"))
            continue
        node, reached = data, []
        try:
            for part in parts[:-1]:
                if isinstance(node, list):
                    node = node[int(part)]
                elif isinstance(node, dict):
                    node = node.setdefault(part, {})
                else:
                    raise TypeError
                reached.append(part)
            last = parts[-1]
            if isinstance(node, list):
                node[int(last)] = value
            elif isinstance(node, dict):
                node[last] = value
            else:
                raise TypeError
        except (KeyError, IndexError, ValueError, TypeError):
            where = ".".join(reached)
            what = f"; {where!r} is {_kind(node)}" if reached and not isinstance(node, (dict, list)) else ""
            problems.append(Problem(key, f"--set cannot reach this key in the design ({item!r}){what}"))
    return problems


def _kind(v) -> str:
    return f"a {type(v).__name__} value, not a table" if not isinstance(v, (dict, list)) else "a table"


def _fill(data: dict, node: Section) -> dict:
    out = dict(data)
    for key, spec in node.keys.items():
        if isinstance(spec, Section):
            if key in out:
                out[key] = _fill(out[key], spec)
        elif isinstance(spec, Table):
            if key in out:
                out[key] = [_fill(v, spec.item) for v in out[key]]
        elif key not in out and spec.default is not None:
            out[key] = copy.deepcopy(spec.default)
    return out


def resolved(data: dict) -> dict:
    """The design with every default filled in (what was actually run)."""
    return _fill(data, SCHEMA)


def _per_link(name, value, n, problems, kind=float):
    if isinstance(value, list):
        if len(value) != n:
            problems.append(Problem(name, f"expected {n} values (one per link), got {len(value)}"))
            return None
        return tuple(kind(v) for v in value)
    return tuple(kind(value) for _ in range(n))


def _output_names(n: int) -> list[str]:
    from ..models.arm.layout import output_names  # numpy only: checking a design stays CasADi-free

    return list(output_names(n))


def _arm(data: dict, problems: list[Problem]) -> Arm | None:
    """The [arm] section as an Arm (None if a link or the payload is invalid: each problem recorded)."""
    links = []
    for i, ld in enumerate(data["arm"]["links"]):
        try:
            links.append(Link(**ld))
        except (ParameterError, TypeError) as exc:
            problems.append(Problem(f"arm.links[{i}]", str(exc)))
    payload = None
    if "payload" in data["arm"]:
        try:
            payload = Payload(**data["arm"]["payload"])
        except (ParameterError, TypeError) as exc:
            problems.append(Problem("arm.payload", str(exc)))
    if len(links) != len(data["arm"]["links"]):
        return None
    return Arm(links=links, payload=payload, gravity=data["arm"].get("gravity", 0.0))


def _required_sections(data: dict, problems: list[Problem]) -> list[str]:
    """The sections that need [arm] (returned) and the cross-section requirements (recorded)."""
    needs_arm = [k for k in ("models", "controllers", "maneuver", "robustness", "robust", "uncertainty") if k in data]
    if needs_arm and "arm" not in data:
        problems.append(Problem("arm", f"missing required section (needed by {', '.join(needs_arm)})"))
    if "controllers" in data and "maneuver" not in data:
        problems.append(Problem("maneuver", "missing required section (the controllers need a manoeuvre)"))
    for key, what in (("robustness", "the robustness study"), ("robust", "[robust]"), ("uncertainty", "[uncertainty]")):
        if key in data and "controllers" not in data:
            problems.append(Problem("controllers", f"missing required section ({what} needs controllers)"))
    return needs_arm


def _mode_counts(models: dict, n: int, problems: list[Problem]):
    dm = _per_link("models.design_modes", models["design_modes"], n, problems, int)
    tm = _per_link("models.truth_modes", models["truth_modes"], n, problems, int)
    if dm and tm and any(t < d for d, t in zip(dm, tm)):
        problems.append(Problem("models.truth_modes", f"expected >= design_modes on every link (models.design_modes = "
                                                      f"{list(dm)}: the truth plant has more modes than the design), "
                                                      f"got {list(tm)}"))
    return dm, tm


def _maneuver(data: dict, n: int, problems: list[Problem]):
    """(Maneuver, t_final [s], torque_limit [N m]) of the [maneuver] section (each None if absent/invalid)."""
    maneuver = t_final = limit = None
    if "maneuver" not in data:
        return maneuver, t_final, limit
    m = data["maneuver"]
    for key in ("start", "goal"):
        if len(m[key]) != n:
            problems.append(Problem(f"maneuver.{key}", f"expected {n} joint angles [rad], got {len(m[key])}"))
    if len(m["start"]) == n and len(m["goal"]) == n:
        maneuver = Maneuver(start=tuple(m["start"]), goal=tuple(m["goal"]), duration=m["duration"])
        t_final = float(m["t_final"])
        if t_final < m["duration"]:
            problems.append(Problem("maneuver.t_final", f"expected >= maneuver.duration = {m['duration']:g} s, "
                                                           f"got {t_final:g}"))
    if "torque_limit" in m:
        limit = _per_link("maneuver.torque_limit", m["torque_limit"], n, problems)
    return maneuver, t_final, limit


def _controller_keys(c: dict, p: str, n: int, outputs: list[str], problems: list[Problem]) -> None:
    """Checks of one [[controllers]] entry that the schema cannot express (type-dependent keys, names)."""
    t = c["type"]
    need = {"pd": ("kp", "kd"), "lqg": ("Q",), "lqi": ("Q",), "mpc": ("Q",), "nmpc": ("Q",)}[t]
    for key in need:
        if key not in c:
            problems.append(Problem(f"{p}.{key}", f"missing (required by type {t!r})"))
    for key in ("kp", "kd", "R", "integral_weight"):
        if key in c and isinstance(c[key], list) and len(c[key]) != n:
            problems.append(Problem(f"{p}.{key}", f"expected one value or {n} (one per joint), got {len(c[key])}"))
    for name in c.get("Q", {}):
        if name not in outputs:
            problems.append(Problem(f"{p}.Q.{name}", f"not an output of the arm; outputs are {outputs}"))
    for s in c.get("sensors", []):
        if s not in outputs:
            problems.append(Problem(f"{p}.sensors", f"{s!r} is not an output of the arm; outputs are {outputs}"))
    if "rate_filter" in c and t != "pd":
        problems.append(Problem(f"{p}.rate_filter", f"applies to type 'pd' only, this controller is {t!r}; "
                                                     "remove the key"))
    for key, types in (("anti_windup", ("lqi",)), ("preview", ("mpc",))):
        if key in c and t not in types:
            problems.append(Problem(f"{p}.{key}", f"applies to type {' or '.join(map(repr, types))} only, this "
                                                  f"controller is {t!r}; remove the key"))
    if t in ("mpc", "nmpc") and c.get("shaper", "none") != "none":
        problems.append(Problem(f"{p}.shaper", "shapers apply to linear controllers (pd, lqg, lqi) only"))
    if "shaper_modes" in c and c.get("shaper", "none") == "none":
        problems.append(Problem(f"{p}.shaper_modes", "applies only with a shaper; set shaper (e.g. \"zv\") or "
                                                      "remove the key"))


def _controllers(data: dict, n: int, limit, problems: list[Problem]) -> list[ControllerSpec]:
    outputs = _output_names(n)
    entries = data.get("controllers", [])
    if len({c["name"] for c in entries}) != len(entries):
        problems.append(Problem("controllers", "controller names must be unique"))
    ctrls = []
    for i, c in enumerate(entries):
        p, t = f"controllers[{i}]", c["type"]
        _controller_keys(c, p, n, outputs, problems)
        if t in ("lqg", "lqi") and "sensors" not in c:
            c["sensors"] = [f"theta{j + 1}" for j in range(n)]
        for key, types in (("anti_windup", ("lqi",)), ("preview", ("mpc",))):
            if t in types:
                c.setdefault(key, True)
        if t in ("mpc", "nmpc") and limit is None:
            problems.append(Problem("maneuver.torque_limit", f"required by {p} (type {t!r}): MPC needs torque limits"))
        options = {k: v for k, v in c.items() if k not in ("name", "type", "dt", "delay")}
        ctrls.append(ControllerSpec(name=c["name"], type=t, dt=float(c["dt"]), options=options,
                                    delay=int(c.get("delay", 0))))
    return ctrls


def _robustness(r: dict, arm: Arm, problems: list[Problem]) -> RobustnessSpec:
    n = arm.n_links
    if not 1 <= r["joint"] <= n:
        problems.append(Problem("robustness.joint", f"expected a joint number in 1..{n}, got {r['joint']}"))
    rng = r["range"]
    if len(rng) != 2 or not (0 < rng[0] < 1 < rng[1] < math.inf):
        problems.append(Problem("robustness.range", f"expected [low, high] factors with 0 < low < 1 < high (the "
                                                    f"range must contain the nominal stiffness), got {rng}"))
    elif 1 <= r["joint"] <= n and not (0 < arm.links[r["joint"] - 1].joint_stiffness < math.inf):
        problems.append(Problem("robustness.joint", "the nominal joint_stiffness of this joint must be finite and "
                                                    "> 0 to study its uncertainty"))
    return RobustnessSpec(joint=r["joint"] - 1, kind=r["kind"], range=tuple(rng), samples=r["samples"],
                          distribution=r["distribution"], spread=r["spread"], seed=r["seed"],
                          executor=r["executor"], workers=r["workers"], simulate=r["simulate"],
                          interval=r["interval"])


def _build(data: dict, source: str, problems: list[Problem]) -> Design | None:
    """The Design of a schema-valid ``data``, section by section; every problem found is recorded."""
    arm = _arm(data, problems) if "arm" in data else None
    needs_arm = _required_sections(data, problems)
    if arm is None:
        return None if needs_arm else Design(
            name=data["name"], arm=None, design_modes=None, truth_modes=None, configuration=None, lumping=None,
            truth="nonlinear", controllers=(), maneuver=None, t_final=None, torque_limit=None, robustness=None,
            seed_figures=data.get("seed_figures"), source=source, data=data)
    n = arm.n_links
    models = data.get("models", {})
    dm, tm = _mode_counts(models, n, problems)
    maneuver, t_final, limit = _maneuver(data, n, problems)
    cfg = models.get("configuration")
    if cfg is not None and len(cfg) != n:
        problems.append(Problem("models.configuration", f"expected {n} joint angles [rad], got {len(cfg)}"))
    configuration = tuple(cfg) if cfg is not None else (maneuver.start if maneuver else tuple([0.0] * n))
    ctrls = _controllers(data, n, limit, problems)
    rob = _robustness(data["robustness"], arm, problems) if "robustness" in data else None
    robust = robust_spec(data["robust"], arm, ctrls, problems) if "robust" in data else None
    if robust is not None and robust.max_settling_time is not None and maneuver is None:
        problems.append(Problem("robust.max_settling_time", "needs the design's [maneuver]"))
    unc = uncertainty_spec(data["uncertainty"], arm, problems) if "uncertainty" in data else None
    return Design(name=data["name"], arm=arm, design_modes=dm, truth_modes=tm, configuration=configuration,
                  lumping=LumpingPolicy(include_first_moment=models["include_first_moment"],
                                        configuration=configuration),
                  truth=models["truth"], controllers=tuple(ctrls), maneuver=maneuver, t_final=t_final,
                  torque_limit=limit, robustness=rob, seed_figures=data.get("seed_figures"), source=source, data=data,
                  robust=robust, uncertainty=unc)


def _bundled(name: str) -> Path:
    from importlib import resources

    return Path(str(resources.files("flexctrl").joinpath("designs", name)))


def resolve_design_path(arg: str | os.PathLike | None) -> Path:
    """The design file ``arg`` names: an existing path, else a bundled design's name (``two_link`` or
    ``two_link.toml``); None is the bundled two-link design. A name that is neither comes back as the
    path, for :func:`load_design` to report."""
    if arg is None:
        return _bundled("two_link.toml")
    p = Path(arg)
    if not p.exists():
        name = str(arg)
        bundled = _bundled(name if name.endswith(".toml") else name + ".toml")
        if bundled.exists():
            return bundled
    return p


def _read_text(path, source: str) -> str:
    try:
        raw = Path(path).read_bytes()
    except IsADirectoryError:
        raise DesignError(source, [Problem("<file>", "cannot read: it is a folder, not a design file")]) from None
    except OSError as exc:
        raise DesignError(source, [Problem("<file>", f"cannot read: {exc.strerror}")]) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignError(source, [Problem("<file>", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                                                     f"{exc.start}); design files are UTF-8 TOML")]) from None


def load_design(path, *, overrides=None, text: str | None = None) -> Design:
    """Read, override, validate and build a design.

    Parameters
    ----------
    path : str or Path or None
        The TOML file (``None`` with ``text``).
    overrides : sequence of str
        ``key.path=value`` strings (TOML values), applied before validation.
    text : str, optional
        TOML text instead of a file.

    Raises
    ------
    DesignError
        With every problem found (key path, value, expectation, did-you-mean).
    ParameterError
        ``path`` and ``text`` both missing, or ``text`` not a str.
    """
    if text is not None and not isinstance(text, str):
        raise ParameterError(f"text must be a str of TOML, got {type(text).__name__}"
                             + ("; decode it first, e.g. text=data.decode('utf-8')" if isinstance(text, bytes) else ""))
    if text is None and path is None:
        raise ParameterError("load_design needs a path, or path=None with text='...TOML...'")
    if text is None and not isinstance(path, (str, os.PathLike)):
        raise ParameterError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    if isinstance(overrides, (str, bytes)):
        raise ParameterError(f"overrides must be a list of 'key=value' strings, got the single string {overrides!r}")
    source = "<text>" if path is None else str(path)
    if text is None:
        text = _read_text(path, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(source, [Problem("<file>", f"not valid TOML: {exc}")]) from None
    except RecursionError:
        raise DesignError(source, [Problem("<file>", "not a design: arrays or tables nested too deeply to "
                                                     "parse")]) from None
    try:
        problems = apply_overrides(data, overrides)
        problems += validate(data)
    except RecursionError:
        raise DesignError(source, [Problem("<file>", "not a design: arrays or tables nested too deeply")]) from None
    if problems:
        raise DesignError(source, problems)
    data = resolved(data)
    design = _build(data, source, problems)
    if problems or design is None:
        raise DesignError(source, problems)
    return design
