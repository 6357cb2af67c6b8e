"""Reading identification data: measured-frequency tables (TOML/CSV) and torque/encoder records (CSV).

Frequency TOML::

    [model]                       # optional
    design = "two_link"           # bundled design name or path (``--design`` overrides)
    unknowns = ["joint_stiffness1", "joint_stiffness2"]
    n_modes = 6                   # coupled-model modes per link
    [[frequency]]
    hz = 10.39                    # measured frequency
    std_hz = 0.05                 # its standard deviation
    mode = 1                      # 1-based mode number
    link = 2                      # a clamped-shaft link mode ...
    # configuration = [0.0, 0.0]  # ... or a coupled-arm mode at these joint angles [rad]
    # rotors = "free"             # "free" (default) or "locked"

Frequency CSV: a header with ``hz, std_hz, mode`` and ``link`` (a link number, or ``arm`` for a
coupled-arm mode; then optional ``rotors`` and ``q1 .. qn`` columns, default free rotors at zero).

Record CSV: a header naming the columns; ``t`` [s], the torques ``tau1 .. taun`` [N m] and one or more
model outputs (``theta1``, ``joint_deflection2``, ...). Every value must be finite.
"""

from __future__ import annotations

import csv
import io
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from .frequencies import ClampedLinkMode, CoupledArmMode, MeasuredFrequency

__all__ = ["FrequencyData", "Record", "load_identification_data"]

_OUTPUT_KINDS = ("theta", "theta_dot", "joint_deflection", "base_curvature", "tip_deflection")


@dataclass(frozen=True, kw_only=True)
class FrequencyData:
    """Measured frequencies and the options a data file may carry."""

    measured: tuple[MeasuredFrequency, ...]
    design: str | None = None
    unknowns: tuple[str, ...] | None = None
    n_modes: int | None = None
    source: str = ""


@dataclass(frozen=True, kw_only=True, eq=False)
class Record:
    """A torque/encoder record: t (N,), u (N, n_links), y (N, n_y) named ``outputs``."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    outputs: tuple[str, ...]
    source: str = ""


def _frequency(entry: dict, where: str) -> MeasuredFrequency:
    try:
        if "link" in entry and str(entry["link"]).strip() not in ("arm", ""):
            mode = ClampedLinkMode(link=int(entry["link"]), mode=int(entry["mode"]))
        else:
            mode = CoupledArmMode(mode=int(entry["mode"]), configuration=tuple(entry["configuration"]),
                                  rotors=entry.get("rotors", "free") or "free")
        return MeasuredFrequency(frequency_hz=float(entry["hz"]), std_hz=float(entry["std_hz"]), mode=mode)
    except KeyError as exc:
        raise ParameterError(f"{where}: missing {exc.args[0]!r} (need hz, std_hz, mode and link or configuration)") from None
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{where}: {exc}") from None


def _load_toml(text: str, source: str) -> FrequencyData:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: not valid TOML: {exc}") from None
    unknown = set(data) - {"model", "frequency"}
    if unknown:
        raise ParameterError(f"{source}: unknown section(s) {sorted(unknown)}; expected [model] and [[frequency]]")
    rows = data.get("frequency", [])
    if not rows:
        raise ParameterError(f"{source}: no [[frequency]] entries")
    measured = tuple(_frequency(r, f"{source}: frequency[{k}]") for k, r in enumerate(rows))
    model = data.get("model", {})
    unk = model.get("unknowns")
    return FrequencyData(measured=measured, design=model.get("design"), source=source,
                         unknowns=tuple(unk) if unk is not None else None, n_modes=model.get("n_modes"))


def _load_csv(text: str, source: str):
    reader = csv.reader(io.StringIO(text))
    rows = [r for r in reader if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise ParameterError(f"{source}: a CSV needs a header line and at least one data row")
    header = [h.strip() for h in rows[0]]
    if "t" in header:
        return _record(header, rows[1:], source)
    if not {"hz", "std_hz", "mode", "link"} <= set(header):
        raise ParameterError(f"{source}: missing columns: a frequency table needs hz, std_hz, mode, link; a record "
                             f"needs t, tau1.. and output columns; got {header}")
    measured = []
    for k, r in enumerate(rows[1:]):
        entry = dict(zip(header, (v.strip() for v in r)))
        qs = sorted((h for h in header if h.startswith("q") and h[1:].isdigit()), key=lambda h: int(h[1:]))
        if entry.get("link", "") in ("arm", ""):
            entry["configuration"] = [float(entry[q]) for q in qs] if qs else None
        measured.append(entry)
    return measured, header


def _record(header, rows, source) -> Record:
    try:
        table = np.array([[float(v) for v in r] for r in rows])
    except ValueError as exc:
        raise ParameterError(f"{source}: a record must be numbers only: {exc}") from None
    if table.ndim != 2 or table.shape[1] != len(header):
        raise ParameterError(f"{source}: every row needs {len(header)} values")
    if not np.all(np.isfinite(table)):
        i, j = np.argwhere(~np.isfinite(table))[0]
        raise ParameterError(f"{source}: non-finite value in column {header[j]!r}, row {i + 2}")
    taus = sorted((h for h in header if h.startswith("tau") and h[3:].isdigit()), key=lambda h: int(h[3:]))
    if not taus or [int(h[3:]) for h in taus] != list(range(1, len(taus) + 1)):
        raise ParameterError(f"{source}: missing columns: a record needs the torques tau1..tauN, got {header}")
    outs = [h for h in header if h not in ("t", *taus)]
    bad = [h for h in outs if not (h.rstrip("0123456789") in _OUTPUT_KINDS and h[len(h.rstrip("0123456789")):])
           and h not in ("ee_x", "ee_y")]
    if bad or not outs:
        raise ParameterError(f"{source}: missing or unknown output columns {bad or '(none)'}: name model outputs, "
                             "e.g. theta1, joint_deflection2, tip_deflection1")
    col = {h: k for k, h in enumerate(header)}
    return Record(t=table[:, col["t"]], u=table[:, [col[h] for h in taus]], y=table[:, [col[h] for h in outs]],
                  outputs=tuple(outs), source=source)


def load_identification_data(path) -> FrequencyData | Record:
    """Read a frequency table (TOML or CSV) or a record (CSV with a ``t`` column) from ``path``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"cannot read data file {str(path)!r}: {exc.strerror}") from None
    source = str(path)
    if path.suffix.lower() == ".toml":
        return _load_toml(text, source)
    if path.suffix.lower() != ".csv":
        raise ParameterError(f"{source}: data must be a .toml or .csv file")
    loaded = _load_csv(text, source)
    if isinstance(loaded, Record):
        return loaded
    entries, _ = loaded
    measured = []
    for k, e in enumerate(entries):
        if e.get("link", "") in ("arm", "") and e.get("configuration") is None:
            raise ParameterError(f"{source}: row {k + 2}: a coupled-arm mode needs configuration columns q1..qn")
        measured.append(_frequency(e, f"{source}: row {k + 2}"))
    return FrequencyData(measured=tuple(measured), source=source)


