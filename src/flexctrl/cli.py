"""The ``flexctrl`` command line.

Sub-commands:

* ``flexctrl run [DESIGN] [--out DIR] [--set key=value ...] [--quiet]``: the main job. Runs a design
  file (the bundled two-link design by default) and writes DIR/report.md, summary.json, figures,
  CSV tables and the resolved design.
* ``flexctrl check DESIGN``: validation only (every problem, with its key path).
* ``flexctrl designs``: list the bundled designs.
* ``flexctrl modes [LINK.toml] [--n-modes N] [--out DIR]``: modal analysis of a link (the bundled
  laboratory link by default): a table of wave numbers and frequencies, and a plot of the modes.
* ``flexctrl seed-figures [--out DIR] [--figures 2 3 ...]``: the seed's Figures 2-11 as PNG files.
* ``flexctrl identify DATA [--design D.toml] [--out DIR]``: joint stiffness from measured frequencies
  or a torque/encoder record (report, figures, updated design file).

Exit codes: 0 success, 1 runtime failure, 2 invalid input (one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tomllib
from importlib import resources
from pathlib import Path

from .errors import ParameterError
from .io import atomic_write, png_bytes

__all__ = ["main", "load_link_file"]


def load_link_file(path: str | os.PathLike | None):
    """Read a link description (``[link]``, optional ``[payload]``, ``[modes]``) from TOML.

    Returns
    -------
    link : flexctrl.Link
    payload : flexctrl.Payload or None
    n_modes : int or None
    """
    from .params import Link, Payload

    if path is None:
        text = resources.files("flexctrl").joinpath("data/lab_link.toml").read_text()
        source = "bundled lab_link.toml"
    else:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ParameterError(f"cannot read link file {str(path)!r}: {exc.strerror}") from None
        source = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: not valid TOML: {exc}") from None
    unknown = set(data) - {"link", "payload", "modes"}
    if unknown:
        raise ParameterError(f"{source}: unknown section(s) {sorted(unknown)}; expected link, payload, modes")
    if "link" not in data:
        raise ParameterError(f"{source}: missing [link] section")
    try:
        link_data = dict(data["link"])
        if link_data.get("joint_stiffness") == "inf":
            link_data["joint_stiffness"] = math.inf
        link = Link(**link_data)
        payload = Payload(**data["payload"]) if "payload" in data else None
    except TypeError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    n_modes = data.get("modes", {}).get("n_modes")
    return link, payload, n_modes


def _cmd_modes(args) -> int:
    from .modal.shapes import mode_shapes
    from .params import TipBody, wave_number_to_hz, wave_number_to_rad_per_s
    from .plotting import plot_mode_shapes

    link, payload, n_file = load_link_file(args.link)
    n_modes = args.n_modes or n_file or 6
    if n_modes < 1:
        raise ParameterError(f"--n-modes must be >= 1, got {n_modes}")
    tip = payload.tip_body() if payload is not None else TipBody()
    g = link.groups(tip)
    modes = mode_shapes(g.K, g.Lambda, g.Gamma, g.mu, n_modes=n_modes)
    lines = [
        f"link: l = {link.length:g} m, EI = {link.flexural_rigidity:g} N m^2, rho = {link.linear_density:g} kg/m, "
        f"sigma = {link.joint_stiffness:g} N m/rad (shaft held still)",
        f"groups: K = {g.K:.6g}, Lambda = {g.Lambda:.6g}, Gamma = {g.Gamma:.6g}, mu = {g.mu:.6g}; "
        f"tau = {link.time_scale:.6g} s",
        "",
        f"{'mode':>4}  {'alpha':>18}  {'omega [rad/s]':>16}  {'f [Hz]':>14}",
    ]
    w = wave_number_to_rad_per_s(modes.alpha, link)
    f = wave_number_to_hz(modes.alpha, link)
    for j in range(n_modes):
        lines.append(f"{j + 1:>4}  {modes.alpha[j]:>18.14f}  {w[j]:>16.8g}  {f[j]:>14.8g}")
    table = "\n".join(lines)
    out = Path(args.out)
    fig = plot_mode_shapes(modes, length=link.length)
    atomic_write(out / "modes.png", png_bytes(fig, dpi=120))
    atomic_write(out / "modes.txt", table + "\n")
    if not args.quiet:
        print(table)
        print(f"\nwrote {out / 'modes.txt'} and {out / 'modes.png'}")
    return 0


def _cmd_seed_figures(args) -> int:
    from .plotting import plot_seed_figure
    from .seed import SEED_FIGURES, seed_figure

    numbers = args.figures or list(SEED_FIGURES)
    for n in numbers:
        if n not in SEED_FIGURES:
            raise ParameterError(f"--figures: {n} is not a seed figure; choose from {list(SEED_FIGURES)}")
    out = Path(args.out)
    for n in numbers:
        data = seed_figure(n, n_K=args.n_K)
        fig = plot_seed_figure(data)
        atomic_write(out / f"seed_figure_{n:02d}.png", png_bytes(fig, dpi=120))
        if not args.quiet:
            note = "" if all(data.admissible) else "  (includes an inadmissible, uncertified curve)"
            print(f"Figure {n}: {out / f'seed_figure_{n:02d}.png'}{note}")
    return 0


def _bundled(name: str) -> Path:
    path = Path(str(resources.files("flexctrl").joinpath("designs", name)))
    return path


def _resolve_design_path(arg: str | None) -> Path:
    if arg is None:
        return _bundled("two_link.toml")
    p = Path(arg)
    if not p.exists():
        bundled = _bundled(arg if arg.endswith(".toml") else arg + ".toml")
        if bundled.exists():
            return bundled
    return p


def _one_line(exc: Exception) -> str:
    from .design.loader import DesignError

    if isinstance(exc, DesignError):
        return f"{exc.source}: " + "; ".join(str(p) for p in exc.problems)
    return " ".join(str(exc).split())


def _cmd_run(args) -> int:
    from .design.loader import load_design
    from .report import run_design

    design = load_design(_resolve_design_path(args.design), overrides=args.set)  # validate before writing
    if design.robustness is not None and not args.quiet:
        import dataclasses

        design = dataclasses.replace(design, robustness=dataclasses.replace(design.robustness, progress=True))
    out = Path(args.out)
    summary = run_design(design, out, quiet=args.quiet, log=lambda *a: print(*a, file=sys.stderr))
    if not args.quiet:
        print(f"wrote {out / 'report.md'} ({summary['run_seconds']:.1f} s)")
    return 0


def _cmd_check(args) -> int:
    from .design.loader import load_design

    design = load_design(_resolve_design_path(args.design), overrides=args.set)
    if not args.quiet:
        parts = []
        if design.arm is not None:
            parts.append(f"{design.arm.n_links}-link arm")
        parts += [f"{len(design.controllers)} controller(s)"] if design.controllers else []
        parts += ["robustness study"] if design.robustness else []
        parts += ["seed figures"] if design.seed_figures else []
        print(f"{design.source}: valid ({', '.join(parts) or 'empty'})")
    return 0


def _cmd_designs(args) -> int:
    for p in sorted(Path(str(resources.files("flexctrl").joinpath("designs"))).glob("*.toml")):
        first = next((line[2:].strip() for line in p.read_text().splitlines() if line.startswith("# ")), "")
        print(f"{p.stem:<20} {first}")
    return 0


def _cmd_identify(args) -> int:
    """``flexctrl identify DATA``: measured frequencies or a record -> identification report."""
    from .identification.report import run_identify

    summary = run_identify(args.data, args.out, design=args.design, resolution_hz=args.resolution)
    if not args.quiet:
        for name, v in summary["unknowns"].items():
            lo, hi = v["interval"]
            print(f"{name}: {v['estimate']:.6g} (95 % [{lo:.6g}, {hi:.6g}])")
        print(f"wrote {Path(args.out) / 'report.md'}")
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flexctrl", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="run a design file and write its report (the main job)",
                       description="Run a design (default: the bundled two-link design) and write report.md, "
                                   "summary.json, figures and CSV tables. Exit 0 success, 1 runtime failure, "
                                   "2 invalid design or arguments.")
    r.add_argument("design", nargs="?", default=None,
                   help="design TOML file, or the name of a bundled design (see `flexctrl designs`)")
    r.add_argument("--out", default="flexctrl-out", help="output folder (default: flexctrl-out)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design key, e.g. --set maneuver.duration=2.0 --set 'controllers[0].dt=0.001'")
    r.add_argument("--quiet", action="store_true", help="print nothing on success")
    r.set_defaults(func=_cmd_run)
    c = sub.add_parser("check", help="validate a design file (every problem at once)",
                       description="Validate a design file; exit 2 listing every problem with its key path.")
    c.add_argument("design", help="design TOML file or bundled design name")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a key first")
    c.add_argument("--quiet", action="store_true", help="print nothing on success")
    c.set_defaults(func=_cmd_check)
    d = sub.add_parser("designs", help="list the bundled designs", description="List the bundled design files.")
    d.set_defaults(func=_cmd_designs)
    m = sub.add_parser("modes", help="modal analysis of one link (bundled lab link by default)",
                       description="Certified wave numbers, frequencies and eq. 30 mode shapes of a link.")
    m.add_argument("link", nargs="?", default=None, help="link TOML file ([link], [payload], [modes])")
    m.add_argument("--n-modes", type=int, default=None, help="number of modes (default: file's, else 6)")
    m.add_argument("--out", default="flexctrl-out", help="output folder (default: flexctrl-out)")
    m.add_argument("--quiet", action="store_true", help="print nothing on success")
    m.set_defaults(func=_cmd_modes)
    s = sub.add_parser("seed-figures", help="reproduce the seed paper's Figures 2-11",
                       description="First and second wave numbers against joint stiffness K (seed Figures 2-11).")
    s.add_argument("--out", default="flexctrl-out", help="output folder (default: flexctrl-out)")
    s.add_argument("--figures", type=int, nargs="+", default=None, help="figure numbers (default: all)")
    s.add_argument("--n-K", dest="n_K", type=int, default=400, help="K samples per curve (default 400)")
    s.add_argument("--quiet", action="store_true", help="print nothing on success")
    s.set_defaults(func=_cmd_seed_figures)
    i = sub.add_parser("identify", help="identify joint stiffness from measured frequencies or a record",
                       description="Measured natural frequencies (TOML/CSV) or a torque/encoder record (CSV) -> "
                                   "estimates with 95 % intervals, report.md, figures and an updated design file.")
    i.add_argument("data", help="frequency table (.toml/.csv) or record (.csv with t, tau1.., theta1..)")
    i.add_argument("--design", default=None, help="design with the known parameters (default: the data's, else two_link)")
    i.add_argument("--out", default="flexctrl-out", help="output folder (default: flexctrl-out)")
    i.add_argument("--resolution", type=float, default=0.5, help="FRF resolution of a record [Hz] (default 0.5)")
    i.add_argument("--quiet", action="store_true", help="print nothing on success")
    i.set_defaults(func=_cmd_identify)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexctrl`` console command; returns the exit code."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:  # ParameterError, DesignError and every other invalid-input error
        print(f"flexctrl: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexctrl: interrupted", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - a one-line reason, no traceback, exit 1
        print(f"flexctrl: runtime failure: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
