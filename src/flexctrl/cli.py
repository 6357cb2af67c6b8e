"""The ``flexctrl`` command line.

Sub-commands:

* ``flexctrl run [DESIGN] [--out DIR] [--set key=value ...] [--allow-large] [--force] [--dry-run]
  [--quiet]``: the main job. Validates the design fully, then runs it (the bundled two-link design
  by default) and writes DIR/report.md, summary.json, figures, CSV tables and the resolved design.
* ``flexctrl check DESIGN [--set key=value ...] [--allow-large]``: full validation only (every
  problem, with its key path; the work the design implies against the documented limits).
* ``flexctrl designs``: list the bundled designs.
* ``flexctrl modes [LINK.toml] [--n-modes N] [--out DIR]``: modal analysis of a link (the bundled
  laboratory link by default): a table of wave numbers and frequencies, and a plot of the modes.
* ``flexctrl seed-figures [--out DIR] [--figures 2 3 ...]``: the seed's Figures 2-11 as PNG files.
* ``flexctrl identify DATA [--design D.toml] [--out DIR]``: joint stiffness from measured frequencies
  or a torque/encoder record (report, figures, updated design file).

Exit codes: 0 success; 2 anything the user can fix in the design or on the command line (an invalid
or too large design, an unwritable, locked or foreign output folder, a bad argument); 1 a genuine
runtime failure. Either way one line on stderr, no traceback; warnings are one line each.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tomllib
import warnings
from importlib import resources
from pathlib import Path

from .errors import ParameterError
from .io import atomic_write, png_bytes
from .design.loader import resolve_design_path
from .output import check_writable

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
            raw = Path(path).read_bytes()
        except OSError as exc:
            raise ParameterError(f"cannot read link file {str(path)!r}: {exc.strerror}") from None
        source = str(path)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ParameterError(f"{source}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                                 "link files are UTF-8 TOML") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ParameterError(f"{source}: not a link file: arrays or tables nested too deeply") from None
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
    except (TypeError, AttributeError) as exc:
        raise ParameterError(f"{source}: {exc}") from None
    n_modes = data["modes"].get("n_modes") if isinstance(data.get("modes"), dict) else None
    if n_modes is not None and (isinstance(n_modes, bool) or not isinstance(n_modes, int)):
        raise ParameterError(f"{source}: modes.n_modes must be an integer, got {n_modes!r}")
    return link, payload, n_modes


#: largest --n-modes of `flexctrl modes` (a table and a plot of every mode)
MAX_PLOT_MODES = 200
#: largest --n-K of `flexctrl seed-figures`
MAX_SEED_K = 100_000


def _cmd_modes(args) -> int:
    from .modal.shapes import mode_shapes
    from .params import TipBody, wave_number_to_hz, wave_number_to_rad_per_s
    from .plotting import plot_mode_shapes

    link, payload, n_file = load_link_file(args.link)
    n_modes = args.n_modes or n_file or 6
    if not 1 <= n_modes <= MAX_PLOT_MODES:
        raise ParameterError(f"--n-modes (or the link file's modes.n_modes) must be in 1..{MAX_PLOT_MODES}, got "
                             f"{n_modes}")
    check_writable(args.out)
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
    if not 2 <= args.n_K <= MAX_SEED_K:
        raise ParameterError(f"--n-K must be in 2..{MAX_SEED_K}, got {args.n_K}")
    check_writable(args.out)
    out = Path(args.out)
    for n in numbers:
        data = seed_figure(n, n_K=args.n_K)
        fig = plot_seed_figure(data)
        atomic_write(out / f"seed_figure_{n:02d}.png", png_bytes(fig, dpi=120))
        if not args.quiet:
            note = "" if all(data.admissible) else "  (includes an inadmissible, uncertified curve)"
            print(f"Figure {n}: {out / f'seed_figure_{n:02d}.png'}{note}")
    return 0


def _source_label(arg: str | None) -> str:
    """The design file as the user named it: their path, or "NAME (bundled)" for a bundled design."""
    path = resolve_design_path(arg)
    if arg is not None and Path(arg).exists():
        return arg
    return f"{path.stem} (bundled)"


def _one_line(exc: Exception) -> str:
    from .design.loader import DesignError

    if isinstance(exc, DesignError):
        text = f"{exc.source}: " + "; ".join(str(p) for p in exc.problems)
    else:
        text = str(exc)
    return " ".join(text.split()) or type(exc).__name__


def _describe(design) -> str:
    parts = []
    if design.arm is not None:
        parts.append(f"{design.arm.n_links}-link arm")
    parts += [f"{len(design.controllers)} controller(s)"] if design.controllers else []
    parts += ["robustness study"] if design.robustness else []
    parts += [f"robust tuning of {design.robust.controller!r}"] if design.robust else []
    parts += [f"uncertainty in {len(design.uncertainty.ranges)} parameter(s)"] if design.uncertainty else []
    parts += ["seed figures"] if design.seed_figures else []
    return ", ".join(parts) or "empty"


def _load_and_validate(args):
    from .design.loader import load_design
    from .design.validation import validate_design

    design = load_design(resolve_design_path(args.design), overrides=args.set)
    return design, validate_design(design, allow_large=args.allow_large)


def _cmd_run(args) -> int:
    from .design.loader import load_design
    from .report import run_design

    if args.dry_run:
        return _dry_run(args)
    design = load_design(resolve_design_path(args.design), overrides=args.set)
    if design.robustness is not None and not args.quiet:
        import dataclasses

        design = dataclasses.replace(design, robustness=dataclasses.replace(design.robustness, progress=True))
    out = Path(args.out)
    t0 = time.perf_counter()
    summary = run_design(design, out, quiet=args.quiet, log=lambda *a: print(*a, file=sys.stderr),
                         allow_large=args.allow_large, force=args.force, source_label=_source_label(args.design))
    if not args.quiet:
        print(f"wrote {out / 'report.md'} (computed in {summary['run_seconds']:.1f} s, "
              f"{time.perf_counter() - t0:.1f} s with validation and figures)")
    return 0


def _dry_run(args) -> int:
    from .output import MARKER_NAME, check_output_folder, design_identity

    design, estimate = _load_and_validate(args)
    out = Path(args.out)
    check_output_folder(out, design_identity(design), force=args.force)
    if not args.quiet:
        if not out.exists():
            where = "would be created"
        elif (out / MARKER_NAME).exists():
            same = design_identity(design) in (out / MARKER_NAME).read_text()
            where = "holds this design's results (a run resumes them)" if same else \
                "holds another design's results (--force: they would be replaced)"
        else:
            where = "exists"
        print(f"{design.source}: valid ({_describe(design)})")
        for line in estimate.lines():
            print(f"  {line}")
        print(f"  output: {out} {where}")
        print("dry run: nothing computed or written")
    return 0


def _cmd_check(args) -> int:
    design, estimate = _load_and_validate(args)
    if not args.quiet:
        print(f"{design.source}: valid ({_describe(design)})")
        for line in estimate.lines():
            print(f"  {line}")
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


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``flexctrl: error: ...; see flexctrl COMMAND --help``), exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}; see {self.prog} --help\n")


_ALLOW_LARGE = ("raise the work limits on purpose (states, RK4 substeps, samples, memory, robustness samples; "
                "see docs/howto/cli.md)")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flexctrl", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    r = sub.add_parser("run", help="run a design file and write its report (the main job)",
                       description="Validate a design fully (default: the bundled two-link design), then run it and "
                                   "write report.md, summary.json, figures and CSV tables into --out. Exit 0 success, "
                                   "1 runtime failure, 2 invalid or too large design, unusable output folder or bad "
                                   "arguments (one line on stderr; nothing written).")
    r.add_argument("design", nargs="?", default=None,
                   help="design TOML file, or the name of a bundled design (see `flexctrl designs`)")
    r.add_argument("--out", default="flexctrl-out", help="output folder (default: flexctrl-out)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design key, e.g. --set maneuver.duration=2.0 --set 'controllers[0].dt=0.001'")
    r.add_argument("--allow-large", action="store_true", help=_ALLOW_LARGE)
    r.add_argument("--force", action="store_true",
                   help="--out holds another design's results: delete them and write this design's (default: refuse)")
    r.add_argument("--dry-run", action="store_true",
                   help="validate fully, check --out and print the work estimate; compute and write nothing")
    r.add_argument("--quiet", action="store_true", help="print nothing on success")
    r.set_defaults(func=_cmd_run)
    c = sub.add_parser("check", help="validate a design file (every problem at once)",
                       description="Validate a design file fully, as `run` does before it computes anything: schema, "
                                   "scales, the work estimate against the limits, models, controllers and shapers. "
                                   "Exit 2 listing every problem with its key path.")
    c.add_argument("design", help="design TOML file or bundled design name")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a key first")
    c.add_argument("--allow-large", action="store_true", help=_ALLOW_LARGE)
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


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """One line per warning (Python's default adds the source line below it)."""
    where = f"{Path(str(filename)).name}:{lineno}"
    print(f"flexctrl: warning: {category.__name__}: {' '.join(str(message).split())} ({where})",
          file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexctrl`` console command; returns the exit code.

    2: a :class:`~flexctrl.errors.ParameterError` (the design, the command line or the output
    folder; the user can fix it); 1: any other failure (a runtime failure). One line on stderr.
    """
    os.environ.setdefault("MPLBACKEND", "Agg")
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            args = _parser().parse_args(argv)
        except SystemExit as exc:
            return exc.code if isinstance(exc.code, int) else 2
        try:
            return args.func(args)
        except ParameterError as exc:  # DesignError and every invalid-input error of flexctrl
            print(f"flexctrl: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("flexctrl: interrupted", file=sys.stderr)
            return 1
        except MemoryError:
            print("flexctrl: runtime failure: out of memory", file=sys.stderr)
            return 1
        except Exception as exc:  # noqa: BLE001 - a one-line reason, no traceback, exit 1
            print(f"flexctrl: runtime failure: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
            return 1


if __name__ == "__main__":
    sys.exit(main())
