"""The output folder of a run: writable first, locked while in use, one design per folder.

:class:`OutputFolder` is what :func:`flexctrl.run_design` writes through:

* **Writable, checked first** (:func:`check_writable`, no write): ``--out`` must be a folder or
  creatable as one (an existing file, or a parent that is a file or not writable, is refused).
* **Locked**: an exclusive ``fcntl.flock`` on ``DIR/.flexctrl.lock`` for the whole run; a second run
  into the folder is refused while the first holds it. The operating system drops the lock when
  the process ends, however it ends, so a killed run leaves no stale lock; the file is removed on
  release.
* **One design per folder**: ``DIR/.flexctrl-run.json`` names the design the folder's results belong
  to (:func:`design_identity`, a SHA-256 of its resolved data) and the files that run wrote. A run
  of another design into it, or into a folder holding flexctrl results of an unknown design, is
  refused unless ``force=True`` (``--force``), which first deletes the files of the other run (those
  its marker lists, and every ``robustness_*.jsonl``/``.csv`` and ``uncertainty_*.jsonl``/``.csv``) so nothing
  is mixed.
* **Nothing written by a refused run**: when the run inside the folder raises a
  :class:`~flexctrl.errors.ParameterError` (exit 2), every file it created is removed again (and the
  folder itself, if it created it). A runtime failure or an interrupt keeps what was written, which
  is what lets a robustness study resume.

The identity leaves out the ``executor`` and ``workers`` of ``[robustness]``, ``[robust]`` and
``[uncertainty]``: where the samples run does not change them, so a study can resume on another executor.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
from pathlib import Path

from .errors import ParameterError

__all__ = ["OutputFolder", "design_identity", "check_writable", "check_output_folder", "MARKER_NAME", "LOCK_NAME"]

MARKER_NAME = ".flexctrl-run.json"
LOCK_NAME = ".flexctrl.lock"
#: files a run writes, to recognise results of a run without a marker (older flexctrl)
_RESULT_GLOBS = ("report.md", "summary.json", "design.resolved.json", "robustness_*.jsonl", "uncertainty_*.jsonl")
#: files removed with --force besides those the other run's marker lists (the resumable ones)
_FORCE_GLOBS = ("robustness_*.jsonl", "robustness_*.csv", "uncertainty_*.jsonl", "uncertainty_*.csv")
_NOT_IDENTITY = {"robustness": ("executor", "workers", "progress"), "robust": ("executor", "workers"),
                 "uncertainty": ("executor", "workers")}


def design_identity(design) -> str:
    """SHA-256 (hex) of a design's resolved data, less the keys that do not change its results."""
    data = json.loads(json.dumps(design.data, default=str))
    for section, keys in _NOT_IDENTITY.items():
        for k in keys:
            if isinstance(data.get(section), dict):
                data[section].pop(k, None)
    text = json.dumps(data, sort_keys=True, allow_nan=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_writable(out) -> None:
    """Refuse an output folder that cannot be written (nothing is created).

    Raises
    ------
    ParameterError
        ``out`` is an existing file, or not writable, or cannot be created (a parent is a file or
        not writable).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {str(out)!r} exists and is not a folder; choose a folder")
    if out.is_dir():
        if not os.access(out, os.W_OK | os.X_OK):
            raise ParameterError(f"--out {str(out)!r} is not writable; choose a folder you can write to")
        return
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ParameterError(f"--out {str(out)!r} cannot be created: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f"--out {str(out)!r} cannot be created: {str(parent)!r} is not writable")


def _read_marker(out: Path):
    """The marker's data, ``{}`` when there is none, None when it is unreadable."""
    try:
        data = json.loads((out / MARKER_NAME).read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("design_sha256"), str) else None


def _other_results(out: Path) -> list[str]:
    return sorted({p.name for g in _RESULT_GLOBS for p in out.glob(g) if p.is_file()})


def _refusal(out: Path, identity: str, marker) -> str | None:
    """Why ``out`` must not take this design's results (None: it may)."""
    if not out.is_dir():
        return None
    fix = "use another --out, or --force to replace them"
    if marker is None:
        return f"--out {str(out)!r} has an unreadable {MARKER_NAME}; {fix}"
    if marker:
        if marker["design_sha256"] == identity:
            return None
        return (f"--out {str(out)!r} holds the results of another design or of other settings "
                f"({marker.get('name', '?')!r} from {marker.get('source', '?')}, identity "
                f"{marker['design_sha256'][:12]}, this one {identity[:12]}); {fix}")
    found = _other_results(out)
    if found:
        return f"--out {str(out)!r} holds flexctrl results of an unidentified design ({', '.join(found[:3])}); {fix}"
    return None


def _lock_holder(out: Path) -> str | None:
    """Who holds ``out``'s lock, without taking it or creating anything (None: nobody)."""
    import fcntl

    try:
        fd = os.open(out / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        pid = os.read(fd, 64).decode(errors="replace").strip()
        return f"process {pid}" if pid else "another process"
    finally:
        os.close(fd)
    return None


def _locked_message(out: Path, who: str) -> str:
    return (f"--out {str(out)!r} is locked by a flexctrl run in progress ({who}); wait for it to finish or use "
            "another --out")


def check_output_folder(out, identity: str, *, force: bool = False) -> None:
    """Everything :class:`OutputFolder` would refuse, checked without writing anything.

    Raises
    ------
    ParameterError
        Not writable, locked by a running flexctrl, or holding another design's results (unless
        ``force``).
    """
    out = Path(out)
    check_writable(out)
    if out.is_dir():
        who = _lock_holder(out)
        if who is not None:
            raise ParameterError(_locked_message(out, who))
        why = _refusal(out, identity, _read_marker(out))
        if why and not force:
            raise ParameterError(why)


def _snapshot(out: Path) -> dict:
    snap = {}
    for p in out.iterdir():
        try:
            st = p.stat()
        except OSError:
            continue
        snap[p.name] = (st.st_ino, st.st_mtime_ns, st.st_size)
    return snap


class OutputFolder:
    """The output folder of one run, as a context manager (see module docstring).

    Parameters
    ----------
    out : str or os.PathLike
        The folder.
    design : flexctrl.design.Design
        The design whose results go into it (its name, source and identity go into the marker).
    force : bool
        Replace another design's results instead of refusing.

    Raises
    ------
    ParameterError
        On entry: see :func:`check_output_folder`.
    """

    def __init__(self, out, design, *, force: bool = False):
        self.path = Path(out)
        self.identity = design_identity(design)
        self._meta = {"name": design.name, "source": design.source}
        self.force = bool(force)
        self._fd = None
        self._created: list[Path] = []
        self._before: dict = {}
        self._kept: list[str] = []
        self._old_marker: bytes | None = None

    # -- lock --------------------------------------------------------------------------------
    def _acquire(self) -> None:
        import fcntl

        lock = self.path / LOCK_NAME
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                who = os.read(fd, 64).decode(errors="replace").strip()
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise ParameterError(_locked_message(self.path, f"process {who}" if who else "another process"))
                raise
            try:  # the holder before us may have removed the file while we waited on its inode
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return
            os.close(fd)

    def _release(self) -> None:
        if self._fd is not None:
            try:
                os.unlink(self.path / LOCK_NAME)  # while holding it: a waiter re-checks the inode
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None

    # -- context -----------------------------------------------------------------------------
    def __enter__(self) -> "OutputFolder":
        check_output_folder(self.path, self.identity, force=self.force)
        missing = []
        p = self.path.absolute()
        while not p.exists():
            missing.append(p)
            p = p.parent
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ParameterError(f"--out {str(self.path)!r} cannot be created: {_why(exc)}") from None
        self._created = missing  # innermost first
        try:
            self._acquire()
            marker = _read_marker(self.path)
            why = _refusal(self.path, self.identity, marker)  # again, under the lock
            if why and not self.force:
                raise ParameterError(why)
            if why:
                self._clear(marker or {})
            elif marker:
                self._kept = [f for f in marker.get("files", []) if isinstance(f, str)]
            self._before = _snapshot(self.path)
            try:
                self._old_marker = (self.path / MARKER_NAME).read_bytes()
            except OSError:
                self._old_marker = None
            self._write_marker(complete=False, files=self._kept)
        except BaseException:
            self._release()
            self._remove_created_folders()
            raise
        return self

    def _clear(self, marker: dict) -> None:
        names = {f for f in marker.get("files", []) if isinstance(f, str) and "/" not in f and f not in ("", ".", "..")}
        names |= {p.name for g in _FORCE_GLOBS for p in self.path.glob(g)}
        names |= set(_other_results(self.path))
        for name in sorted(names):
            try:
                (self.path / name).unlink()
            except (FileNotFoundError, IsADirectoryError):
                pass

    def _write_marker(self, *, complete: bool, files=()) -> None:
        from .io import atomic_write

        data = {"design_sha256": self.identity, **self._meta, "complete": complete, "files": sorted(files)}
        atomic_write(self.path / MARKER_NAME, json.dumps(data, indent=2) + "\n")

    def _written(self) -> list[str]:
        now = _snapshot(self.path)
        return [n for n, st in now.items() if self._before.get(n) != st and n not in (MARKER_NAME, LOCK_NAME)]

    def _remove_created_folders(self) -> None:
        for d in self._created:
            try:
                d.rmdir()
            except OSError:
                break

    def __exit__(self, kind, exc, tb) -> None:
        try:
            if kind is None:
                self._write_marker(complete=True, files=set(self._kept) | set(self._written()))
            elif issubclass(kind, ParameterError):
                # a refused run leaves nothing: the files it created go, the marker as it was
                for name in self._written():
                    if name not in self._before:
                        try:
                            (self.path / name).unlink()
                        except OSError:
                            pass
                if self._old_marker is None:
                    try:
                        (self.path / MARKER_NAME).unlink()
                    except OSError:
                        pass
                else:
                    from .io import atomic_write

                    atomic_write(self.path / MARKER_NAME, self._old_marker)
        finally:
            self._release()
            if kind is not None and issubclass(kind, ParameterError):
                self._remove_created_folders()
