"""Sweep results: the resumable results file (JSON lines) and the :class:`SweepResult` object.

Results file
------------
One JSON document per line (Python's ``json``; undefined and unbounded metrics are written as the
``NaN`` and ``Infinity`` tokens Python reads back). The first line is the header::

    {"flexctrl_sweep": 2, "identity": "<sha256 of the sweep's arguments>", "kind": "1d", "arguments": {...}}

then one line per finished sample, in completion order, each holding the sample's ``index`` (its
position in the sweep's sample list), the Monte Carlo ``seed`` where there is one, the stiffnesses
``sigma<j>`` [N m/rad], the metrics, and last ``row_sha256``: the SHA-256 of the row's other fields
as canonical JSON (:func:`row_checksum`: sorted keys, no spaces). A row whose checksum does not
match (a value changed after it was written) is refused on resume and by :func:`read_results`, with
its line number; the checksum is not part of the rows a :class:`SweepResult` holds. Format version 1
(rows without checksums) is refused with a message saying so. A line is written with a single unbuffered ``os.write``
as soon as its sample is in (so a killed process loses nothing it finished), and the file is
``fsync``-ed after every completed task (a chunk of samples; ``chunk_size=1`` syncs every row).

On restart with the same arguments the rows present are kept and only the missing samples are
computed; a torn last line (a write cut short) is detected (no newline, or not JSON) and cut off.
A restart with different arguments (another identity) is refused. The final table is sorted by
``index``, so an interrupted-and-resumed sweep returns exactly the table of an uninterrupted one.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np
import scipy.stats

from ..errors import ParameterError
from ..io import atomic_write
from ..jsonio import canonical_dumps, compact_dumps

__all__ = ["SweepResult", "ResultsFile", "read_results", "row_checksum", "wilson_interval", "FORMAT_VERSION",
           "CHECKSUM_KEY", "FAILED"]

#: version 2: every row carries ``row_sha256``
FORMAT_VERSION = 2
#: the row field holding its checksum
CHECKSUM_KEY = "row_sha256"

_RESTART = "start afresh with another results file (flexctrl run: another --out, or --force) or delete the file"


def row_checksum(row: dict) -> str:
    """SHA-256 (hex) of a row without its ``row_sha256``, as canonical JSON (sorted keys, no spaces).

    Floats are written by ``repr`` (shortest round-trip), so a row read back hashes to the same value.
    """
    body = {k: v for k, v in row.items() if k != CHECKSUM_KEY}
    return hashlib.sha256(canonical_dumps(body).encode()).hexdigest()


def _check_header(head, path: str) -> None:
    """Refuse a header that is not this format's (raises ParameterError)."""
    if not isinstance(head, dict) or "flexctrl_sweep" not in head:
        raise ParameterError(f"results: {path!r} exists and is not a flexctrl sweep results file; {_RESTART}")
    if head["flexctrl_sweep"] != FORMAT_VERSION:
        raise ParameterError(f"results: {path!r} is in results format {head['flexctrl_sweep']!r}, this flexctrl reads "
                             f"format {FORMAT_VERSION} (rows with checksums); it cannot be resumed: {_RESTART}")


def _verified_row(line: bytes, lineno: int, path: str) -> dict:
    """A row line parsed and its checksum checked; ValueError if it is not a row at all."""
    row = json.loads(line)
    if not isinstance(row, dict) or "index" not in row:
        raise ValueError
    stored = row.pop(CHECKSUM_KEY, None)
    if stored != row_checksum(row):
        what = "has no checksum" if stored is None else "does not match its checksum"
        raise ParameterError(f"results: line {lineno} of {path!r} (sample index {row.get('index')!r}) {what}: it was "
                             f"changed after it was written; {_RESTART}")
    return row


class ResultsFile:
    """Append-only, resumable JSON-lines results file of one sweep (see module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        File to create or resume.
    identity : str
        The sweep's identity (hash of its arguments).
    header : dict
        Header fields (``kind``, ``arguments``); ``flexctrl_sweep`` and ``identity`` are added.

    Raises
    ------
    ParameterError
        The file belongs to a sweep with other arguments, is not a flexctrl results file, is
        corrupt before its last line, or is being written by another process.
    """

    def __init__(self, path, identity: str, header: dict):
        self.path = os.fspath(path)
        self.identity = identity
        self._fd = None
        self.rows: list[dict] = []
        self.discarded_torn_line = False
        header = {"flexctrl_sweep": FORMAT_VERSION, "identity": identity, **header}
        d = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(d):
            raise ParameterError(f"results: directory {d!r} does not exist; create it or choose another path")
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            self._lock(fd)
            data = b""
            while True:
                chunk = os.read(fd, 1 << 20)
                if not chunk:
                    break
                data += chunk
            good_end = self._parse(data)
            if good_end < len(data):
                os.ftruncate(fd, good_end)
                self.discarded_torn_line = True
            if good_end == 0:
                os.lseek(fd, 0, os.SEEK_SET)
                os.write(fd, (compact_dumps(header) + "\n").encode())
                os.fsync(fd)
            os.lseek(fd, 0, os.SEEK_END)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd

    @staticmethod
    def _lock(fd):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no advisory lock
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ParameterError(
                "results: the file is being written by another running sweep; wait for it to finish or use "
                "another path"
            ) from None

    def _parse(self, data: bytes) -> int:
        """Read header and rows; return the byte offset where valid content ends."""
        lines = data.split(b"\n")
        tail = lines.pop()  # bytes after the last newline: empty, or a torn line
        if not lines:
            return 0  # empty file, or only a torn header: start afresh
        try:
            head = json.loads(lines[0])
        except ValueError:
            head = None
        _check_header(head, self.path)
        if head.get("identity") != self.identity:
            raise ParameterError(
                f"results: {self.path!r} was written by a sweep with different arguments (identity "
                f"{str(head.get('identity'))[:16]}..., these arguments give {self.identity[:16]}...); resume it "
                f"with its original arguments, or {_RESTART}"
            )
        end = len(lines[0]) + 1
        rows = []
        for k, line in enumerate(lines[1:], start=2):
            try:
                row = _verified_row(line, k, self.path)
            except ParameterError:
                raise
            except ValueError:
                if k == len(lines) and not tail:
                    # the last line is unreadable although complete: a row and its newline are
                    # one write, so this is not expected from a crash, but it is the last line:
                    # discard it like a torn one
                    self.rows = rows
                    return end
                raise ParameterError(
                    f"results: line {k} of {self.path!r} is not a result row (the file is corrupt before its "
                    f"last line, which a crash cannot cause); {_RESTART}"
                ) from None
            rows.append(row)
            end += len(line) + 1
        self.rows = rows
        return end

    def append(self, rows) -> None:
        """Write rows with their checksums, one ``os.write`` each (unbuffered: in the OS as soon as written)."""
        for row in rows:
            row = {k: v for k, v in row.items() if k != CHECKSUM_KEY}
            os.write(self._fd, (compact_dumps({**row, CHECKSUM_KEY: row_checksum(row)}) + "\n").encode())

    def sync(self) -> None:
        """fsync the file (after each completed task)."""
        os.fsync(self._fd)

    def close(self) -> None:
        """Sync and close (idempotent)."""
        if self._fd is not None:
            try:
                os.fsync(self._fd)
            finally:
                os.close(self._fd)
                self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_results(path) -> tuple[dict, list[dict]]:
    """The header and the rows (sorted by ``index``, checksums checked and removed) of a results file.

    A torn last line is ignored; a row failing its checksum raises ParameterError with its line.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    lines.pop()
    if not lines:
        raise ParameterError(f"{path!r} holds no complete header line")
    try:
        head = json.loads(lines[0])
    except ValueError:
        head = None
    _check_header(head, path)
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        try:
            rows.append(_verified_row(line, k, path))
        except ParameterError:
            raise
        except ValueError:
            break
    rows.sort(key=lambda r: r["index"])
    return head, rows


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n (no continuity correction).

    ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``; (nan, nan) for n = 0.
    """
    if n == 0:
        return (math.nan, math.nan)
    ci = scipy.stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


#: the ``status`` of a row whose computation failed (it has ``reason`` and no metrics)
FAILED = "failed"
_NOT_METRICS = ("index", "seed", "stable", "delay", "status", "reason", "margins_failed")
_FLAGS = ("stable", "margins_failed")
_TEXT = {"status": "ok", "reason": ""}  # text columns and their value in rows without them


@dataclass(frozen=True, eq=False)
class SweepResult:
    """The table of a robustness sweep and what it was computed from.

    Attributes
    ----------
    kind : str
        ``"1d"``, ``"2d"``, ``"monte_carlo"``, ``"shaper"`` or ``"uncertainty"``
        (:func:`~flexctrl.robustness.uncertain_analysis.uncertainty_monte_carlo`).
    rows : tuple of dict
        One row per sample, sorted by ``index`` (the columns are described in
        :func:`~flexctrl.robustness.evaluate_sample`; sweeps add ``index``, ``seed`` and the
        shaper columns ``shaper_<name>``, ``shaper_<name>_V<k>``, ``shaper_<name>_omega<k>``).
    joints : tuple of int or of str
        0-based indices of the joints whose stiffness varies (columns ``sigma<j>``); for
        ``kind="uncertainty"`` the names of the uncertain parameters (columns of those names).
    nominal : tuple of float
        Their design values (stiffnesses sigma_0 [N m/rad], or the parameters' nominal values).
    stiffness : numpy.ndarray, shape (n_samples, len(joints))
        The samples (N m/rad, or the parameters' SI units), row k is sample ``index`` k.
    identity : str
        SHA-256 of the sweep's arguments (the results file's header holds it).
    arguments : dict
        The JSON description the identity hashes.
    grid_shape : tuple of int or None
        (n_1, n_2) of a 2-D sweep (sample index = i_1 n_2 + i_2), else None.
    interval : StabilityInterval or None
        Exact stability interval of a 1-D sweep (None if not requested).
    controller_name : str
    path : str or None
        Results file.
    n_computed, n_resumed : int
        Samples computed by this call, and found already done in the results file.
    """

    kind: str
    rows: tuple
    joints: tuple
    nominal: tuple
    stiffness: np.ndarray
    identity: str
    arguments: dict = field(repr=False)
    grid_shape: tuple | None = None
    interval: object = None
    controller_name: str = ""
    path: str | None = None
    n_computed: int = 0
    n_resumed: int = 0

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return len(self.rows)

    @property
    def column_names(self) -> tuple[str, ...]:
        """Columns in order of first appearance."""
        names: dict[str, None] = {}
        for r in self.rows:
            for k in r:
                names.setdefault(k, None)
        return tuple(names)

    def column(self, name: str) -> np.ndarray:
        """One column as an array: float, NaN where a row lacks it; bool for ``stable`` and
        ``margins_failed`` (False where missing); str for ``status`` ("ok" where missing) and ``reason``."""
        if name not in self.column_names:
            raise ParameterError(f"no column {name!r}; columns are {list(self.column_names)}")
        if name in _FLAGS:
            return np.array([bool(r.get(name, False)) for r in self.rows])
        if name in _TEXT:
            return np.array([str(r.get(name, _TEXT[name])) for r in self.rows])
        if name in ("index", "seed"):
            return np.array([int(r[name]) for r in self.rows])
        return np.array([float(r.get(name, math.nan)) for r in self.rows])

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """All columns as arrays (see :meth:`column`)."""
        return {k: self.column(k) for k in self.column_names}

    @property
    def failed(self) -> np.ndarray:
        """Whether each sample's computation failed (its row has ``status = "failed"`` and a ``reason``)."""
        return np.array([r.get("status") == FAILED for r in self.rows], bool)

    @property
    def stable(self) -> np.ndarray:
        """Stability flag of each sample."""
        return self.column("stable") if "stable" in self.column_names else np.zeros(self.n_samples, bool)

    def grid(self, name: str) -> np.ndarray:
        """Column ``name`` of a 2-D sweep as an array of shape ``grid_shape``."""
        if self.grid_shape is None:
            raise ParameterError(f"grid() needs a 2-D sweep, this is a {self.kind!r} sweep")
        return self.column(name).reshape(self.grid_shape)

    def summary(self, percentiles=(5.0, 50.0, 95.0)) -> dict:
        """Fraction stable (with a 95 % Wilson interval) and percentiles of every metric.

        Failed samples (``status = "failed"``: their computation failed, so they are neither stable
        nor unstable) are counted apart in ``n_failed``; ``fraction_stable`` and its interval are
        over the ``n_samples - n_failed`` samples evaluated. Metric percentiles are over the stable
        samples' finite values (an unstable loop has no settling time or margins); ``n`` counts
        them; ``n_margins_failed`` counts stable samples whose margins could not be computed.
        Stiffness percentiles are over all samples.
        """
        pct = tuple(float(p) for p in percentiles)
        if not all(0.0 <= p <= 100.0 for p in pct):
            raise ParameterError(f"percentiles must lie in [0, 100], got {percentiles!r}")
        n = self.n_samples
        failed = self.failed
        n_eval = n - int(failed.sum())
        out: dict = {"kind": self.kind, "controller": self.controller_name, "n_samples": n,
                     "n_failed": n - n_eval}
        if "stable" in self.column_names or (self.controller_name and failed.any()):  # a loop was analysed
            st = self.stable
            k = int(st.sum())
            out.update(n_stable=k, fraction_stable=(k / n_eval) if n_eval else math.nan,
                       fraction_stable_ci95=wilson_interval(k, n_eval))
        else:
            st = ~failed
        if "margins_failed" in self.column_names:
            out["n_margins_failed"] = int(np.sum(self.column("margins_failed") & st))
        if self.interval is not None:
            out["stability_interval"] = {"lower": self.interval.lower, "upper": self.interval.upper}
        metrics = {}
        for name in self.column_names:
            if name in _NOT_METRICS:
                continue
            v = self.column(name)
            sel = v if name.startswith("sigma") else v[st]
            sel = sel[np.isfinite(sel)]
            entry = {"n": int(sel.size)}
            if sel.size:
                entry.update({f"p{p:g}": float(np.percentile(sel, p)) for p in pct})
                entry.update(min=float(sel.min()), max=float(sel.max()), mean=float(sel.mean()))
            metrics[name] = entry
        out["metrics"] = metrics
        return out

    def to_csv(self, path) -> None:
        """Write the table as CSV, atomically (:func:`flexctrl.io.atomic_write`: the usual file mode)."""
        names = self.column_names
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(names)
        for r in self.rows:
            w.writerow(["" if k not in r else (repr(float(r[k])) if isinstance(r[k], float) else r[k])
                        for k in names])
        atomic_write(path, buf.getvalue())
