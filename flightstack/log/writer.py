"""Flight log writer: CSV rows as the flight goes, plus the events and meta sidecars.

For a log ``LOG`` (e.g. ``runs/x.csv``) three files are written:

- ``LOG``: CSV with a header (flightstack/log/columns.py), one row per position-loop tick.
  Floats are written with ``repr`` (shortest round-trip form), ``None`` as an empty field.
- ``LOG.events.csv``: ``t_s,event,detail``, one row per event, flushed at once (events are rare
  and are what one wants after a crash).
- ``LOG.meta.json``: software version and git commit, creation time, the column list and
  whatever the caller passes (backend, seed, mission hash, every parameter in force);
  rewritten atomically at ``write_meta`` and at ``close`` (which adds row count and times).

Durability: rows are buffered in memory and written to the OS when the flight clock (the row's
``t_s``) has advanced ``flush_interval_s`` since the last flush, when ``maybe_flush(wall_now_s)``
sees that much wall time pass, or when ``max_pending_rows`` rows are waiting. So a crash of the
process loses at most ``flush_interval_s`` (1 s by default) of rows. ``fsync=True`` also forces
them to the disk at each flush (survives power loss, costs a disk sync per second).

A write error (disk full, removed directory) never reaches the control loop: it is counted in
``write_errors``, the rows it concerned are dropped and counted in ``dropped_rows``, and one
warning is logged on the first error and one on recovery.

This module does I/O; it is for the runtime, not for pure code.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import enum
import hashlib
import json
import logging
import math
import os
import re
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from flightstack import __version__
from flightstack.core.errors import ConfigError
from flightstack.log.columns import log_columns

_log = logging.getLogger(__name__)

EVENTS_SUFFIX = ".events.csv"
META_SUFFIX = ".meta.json"
EVENTS_HEADER = ("t_s", "event", "detail")
DEFAULT_FLUSH_INTERVAL_S = 1.0  # issue 5: "a crash loses at most a second"
DEFAULT_MAX_PENDING_ROWS = 1000  # bounds memory if t_s stalls (10 s at 100 Hz)
GIT_TIMEOUT_S = 2.0  # best effort; a hung git must not delay a flight start for long

Cell = float | int | str | None


def events_path(log_path: str | Path) -> Path:
    """Path of the events sidecar of ``log_path`` (``LOG.events.csv``)."""
    p = Path(log_path)
    return p.with_name(p.name + EVENTS_SUFFIX)


def meta_path(log_path: str | Path) -> Path:
    """Path of the meta sidecar of ``log_path`` (``LOG.meta.json``)."""
    p = Path(log_path)
    return p.with_name(p.name + META_SUFFIX)


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (e.g. the mission file, for ``LOG.meta.json``)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def _git(*args: str) -> str | None:
    pkg_dir = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(pkg_dir), *args],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip()


def software_info() -> dict[str, Any]:
    """Version, git commit and dirty flag of the running flightstack (None where unknown)."""
    commit = _git("rev-parse", "HEAD")
    dirty: bool | None = None
    if commit is not None:
        status = _git("status", "--porcelain", "--untracked-files=no")
        dirty = None if status is None else bool(status)
    return {"software_version": __version__, "git_commit": commit or None, "git_dirty": dirty}


def jsonable(obj: Any) -> Any:
    """Convert parameters (dataclasses, enums, paths, tuples, numpy scalars) to plain JSON values.

    Non-finite floats become the strings ``"inf"``, ``"-inf"``, ``"nan"`` (JSON has no such
    numbers, and e.g. a disturbance's default ``end_s`` is infinite).
    """
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else repr(obj)
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    item = getattr(obj, "item", None)  # numpy scalar
    if callable(item):
        try:
            return jsonable(item())
        except (TypeError, ValueError):
            pass
    tolist = getattr(obj, "tolist", None)  # numpy array
    if callable(tolist):
        return jsonable(tolist())
    return repr(obj)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _quote(text: str) -> str:
    if "," in text or '"' in text or "\n" in text or "\r" in text:
        return '"' + text.replace('"', '""') + '"'
    return text


_float_repr = float.__repr__
_NUMBER = (float, int)  # isinstance check per row (a tuple, not a union built on every call)


def _cell(v: object) -> str:
    """Format one non-float cell (the float fast path is inline in write_row)."""
    if v is None:
        return ""
    if isinstance(v, str):
        return _quote(v)
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return int.__repr__(v)
    if isinstance(v, float):  # float subclasses, e.g. numpy.float64
        return _float_repr(v)
    try:
        return _float_repr(float(v))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return _quote(str(v))


class _AppendFile:
    """Unbuffered append-only file. A failed write (ENOSPC, EFBIG) is undone by truncating back
    to the last complete write, so the file never holds half a row and nothing stale is left in
    a Python buffer to be written later."""

    __slots__ = ("_f", "_size")

    def __init__(self, path: Path) -> None:
        # "x": created here or not at all; a flight log is never overwritten (issue 19 item 4)
        self._f = open(path, "xb", buffering=0)  # noqa: SIM115 (closed in close())
        self._size = 0

    def write(self, text: str, *, fsync: bool) -> None:
        data = memoryview(text.encode("utf-8"))
        off = 0
        try:
            while off < len(data):
                n = self._f.write(data[off:])
                if not n:
                    raise OSError(f"short write ({off} of {len(data)} bytes)")
                off += n
            if fsync:
                os.fsync(self._f.fileno())
        except OSError:
            if off:
                try:
                    os.ftruncate(self._f.fileno(), self._size)
                    self._f.seek(self._size)
                except OSError:
                    pass  # e.g. a device; the error is still reported by the caller
            raise
        self._size += len(data)

    def close(self) -> None:
        self._f.close()


def _log_path_error(path: Path, exc: OSError) -> ConfigError:
    """One line naming the log path and the OS's reason (issue 20 item 3: exit 2, before arming)."""
    reason = exc.strerror or str(exc)
    where = exc.filename if isinstance(exc.filename, str) else str(path)
    return ConfigError(f"cannot write the flight log here: {reason}", where)


def _sidecars(log: Path) -> list[Path]:
    return [log, events_path(log), meta_path(log), log.with_suffix(".ulg")]


def keep_previous(log_path: str | Path) -> Path | None:
    """If a log (or any sidecar) already exists at ``log_path``, move the whole set aside to the
    first free ``NAME~N.csv`` (sidecars alike) and return that path; the new flight then creates
    ``log_path`` afresh. Nothing is ever overwritten or deleted (issue 19 item 4)."""
    p = Path(log_path)
    if not any(q.exists() for q in _sidecars(p)):
        return None
    for k in range(1, 100_000):
        cand = p.with_name(f"{p.stem}~{k}{p.suffix}")
        if not any(q.exists() for q in _sidecars(cand)):
            for src, dst in zip(_sidecars(p), _sidecars(cand), strict=True):
                if src.exists():
                    os.rename(src, dst)
            _log.warning("flight log %s existed: kept as %s", p, cand)
            return cand
    raise FileExistsError(f"{p}: no free name to keep the previous log")


# ---------------------------------------------------------------------------- per-flight directories

#: the CSV inside a flight directory; its sidecars are ``flight.csv.events.csv``, ``.meta.json``
FLIGHT_LOG_NAME = "flight.csv"
_FLIGHT_DIR_RE = re.compile(r"^(\d{8}T\d{6}Z)-([A-Za-z0-9_-]+?)(?:-(\d+))?$")


def safe_name(text: str) -> str:
    """``text`` as a file-name part: letters, digits, ``-`` and ``_`` kept, the rest ``_``."""
    kept = "".join(ch if ch.isascii() and (ch.isalnum() or ch in "-_") else "_" for ch in text)
    return kept[:64] or "flight"


def create_flight_dir(root: str | Path, mission_name: str, utc: _dt.datetime | None = None) -> Path:
    """Create (exclusively: ``mkdir``, never reusing one) ``ROOT/YYYYMMDDTHHMMSSZ-MISSION/`` and
    return it; two flights in one second get ``-2``, ``-3``... OSError names the path."""
    root_p = Path(root)
    when = (utc or _dt.datetime.now(_dt.UTC)).astimezone(_dt.UTC)
    base = f"{when.strftime('%Y%m%dT%H%M%SZ')}-{safe_name(mission_name)}"
    try:
        root_p.mkdir(parents=True, exist_ok=True)
        for k in range(1, 1000):
            d = root_p / (base if k == 1 else f"{base}-{k}")
            try:
                d.mkdir()
            except FileExistsError:
                continue
            return d
    except OSError as exc:
        raise _log_path_error(root_p, exc) from None
    raise ConfigError("too many flights in one second", str(root_p))


def flight_log_path(flight_dir: str | Path) -> Path:
    """The CSV log path inside a flight directory."""
    return Path(flight_dir) / FLIGHT_LOG_NAME


@dataclasses.dataclass(frozen=True, slots=True)
class FlightEntry:
    """One flight directory, as ``flightstack logs`` lists it."""

    path: Path
    started_utc: str
    mission: str
    size_b: int
    rows: int | None
    outcome: str | None


def _dir_size_b(d: Path) -> int:
    total = 0
    for q in d.iterdir():
        with contextlib.suppress(OSError):
            if q.is_file():
                total += q.stat().st_size
    return total


def flight_dirs(root: str | Path) -> list[Path]:
    """Flight directories under ``root``, oldest first (by their UTC name)."""
    r = Path(root)
    if not r.is_dir():
        return []
    keyed: list[tuple[tuple[str, int], Path]] = []
    for d in r.iterdir():
        m = _FLIGHT_DIR_RE.match(d.name)
        if m is not None and d.is_dir():
            keyed.append(((m.group(1), int(m.group(3) or 1)), d))
    return [d for _, d in sorted(keyed)]


def list_flights(root: str | Path, last: int = 10) -> list[FlightEntry]:
    """The last ``last`` flights under ``root``, newest first, with size, rows and outcome."""
    out: list[FlightEntry] = []
    for d in reversed(flight_dirs(root)[-last:] if last > 0 else []):
        m = _FLIGHT_DIR_RE.match(d.name)
        assert m is not None
        rows: int | None = None
        outcome: str | None = None
        with contextlib.suppress(OSError, ValueError, AttributeError):
            doc = json.loads(meta_path(flight_log_path(d)).read_text(encoding="utf-8"))
            rows = doc.get("log", {}).get("rows")
            outcome = doc.get("outcome")
        started = _dt.datetime.strptime(m.group(1), "%Y%m%dT%H%M%SZ").replace(tzinfo=_dt.UTC)
        out.append(FlightEntry(d, started.isoformat(timespec="seconds"), m.group(2), _dir_size_b(d),
                               rows, outcome if isinstance(outcome, str) else None))
    return out


def apply_retention(
    root: str | Path, *, keep_flights: int, max_total_b: int | None, protect: Path | None = None
) -> list[Path]:
    """Delete the oldest flight directories under ``root`` until at most ``keep_flights`` remain
    and they take at most ``max_total_b`` bytes; ``protect`` (the flight about to fly or flying)
    and anything that is not a flight directory are never touched. Returns what was removed."""
    dirs = flight_dirs(root)
    sizes = {d: _dir_size_b(d) for d in dirs}
    total = sum(sizes.values())
    removed: list[Path] = []
    for d in dirs:
        over_count = len(dirs) - len(removed) > keep_flights
        over_size = max_total_b is not None and total > max_total_b
        if not (over_count or over_size):
            break
        if protect is not None and d.resolve() == Path(protect).resolve():
            continue
        try:
            shutil.rmtree(d)
        except OSError as exc:
            _log.warning("log retention: cannot remove %s: %s", d, exc)
            continue
        total -= sizes[d]
        removed.append(d)
    return removed


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=2, sort_keys=False, allow_nan=False)
        f.write("\n")
    os.replace(tmp, path)


class FlightLog:
    """CSV flight log with events and meta sidecars (see the module docstring).

    Parameters
    ----------
    path : str | Path
        CSV file to create (parent directories are created; an existing log there is moved aside
        by ``keep_previous``, never overwritten); ConfigError naming the path if it cannot be
        written
    truth : bool
        add the simulator's ground-truth columns (TRUTH_COLUMNS)
    extra : bool
        add EXTRA_COLUMNS
    flush_interval_s : float
        flight (or wall) time between flushes [s]; a crash loses at most this much
    max_pending_rows : int
        flush when this many rows are waiting, whatever the clocks say
    fsync : bool
        also ``os.fsync`` at each flush
    ulog_path : str | Path, optional
        at ``close``, also convert the log to ULog at this path (flightstack/log/ulog.py)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        truth: bool,
        extra: bool = True,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        max_pending_rows: int = DEFAULT_MAX_PENDING_ROWS,
        fsync: bool = False,
        ulog_path: str | Path | None = None,
    ) -> None:
        if not (flush_interval_s > 0.0 and math.isfinite(flush_interval_s)):
            raise ValueError(f"flush_interval_s must be a positive number, got {flush_interval_s!r}")
        if max_pending_rows < 1:
            raise ValueError(f"max_pending_rows must be >= 1, got {max_pending_rows!r}")
        self._path = Path(path)
        self._events_path = events_path(self._path)
        self._meta_path = meta_path(self._path)
        self._ulog_path = Path(ulog_path) if ulog_path is not None else None
        self._truth = truth
        self._extra = extra
        self._columns = log_columns(truth=truth, extra=extra)
        self._n_columns = len(self._columns)
        self._index = {name: i for i, name in enumerate(self._columns)}
        self._flush_interval_s = float(flush_interval_s)
        self._max_pending = int(max_pending_rows)
        self._fsync = fsync
        self._pending: list[str] = []
        self._flush_t_s: float | None = None  # flight time of the last flush
        self._flush_wall_s: float | None = None
        self._rows = 0
        self._first_t_s: float | None = None
        self._last_t_s: float | None = None
        self._n_events = 0
        self._write_errors = 0
        self._dropped_rows = 0
        self._failing = False
        self._closed = False
        self._user_meta: dict[str, Any] = {}

        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            keep_previous(self._path)
            self._file = _AppendFile(self._path)
        except OSError as exc:
            raise _log_path_error(self._path, exc) from None
        try:
            self._file.write(",".join(self._columns) + "\n", fsync=fsync)
            self._events = _AppendFile(self._events_path)
            self._events.write(",".join(EVENTS_HEADER) + "\n", fsync=fsync)
        except OSError as exc:
            self._file.close()
            raise _log_path_error(self._path, exc) from None
        except BaseException:
            self._file.close()
            raise
        self._created_utc = _utc_now()
        self._software = software_info()
        self._write_meta_file()

    # ------------------------------------------------------------------ properties

    @property
    def path(self) -> Path:
        """The CSV log path."""
        return self._path

    @property
    def events_path(self) -> Path:
        """The events sidecar path (``LOG.events.csv``)."""
        return self._events_path

    @property
    def meta_path(self) -> Path:
        """The meta sidecar path (``LOG.meta.json``)."""
        return self._meta_path

    @property
    def columns(self) -> tuple[str, ...]:
        """Column names, in the order ``write_row`` takes values."""
        return self._columns

    @property
    def rows_written(self) -> int:
        """Rows accepted by ``write_row`` (including rows still buffered)."""
        return self._rows

    @property
    def pending_rows(self) -> int:
        """Rows buffered and not yet handed to the OS."""
        return len(self._pending)

    @property
    def write_errors(self) -> int:
        """Number of failed writes (rows or events)."""
        return self._write_errors

    @property
    def dropped_rows(self) -> int:
        """Rows lost to write errors."""
        return self._dropped_rows

    @property
    def closed(self) -> bool:
        """True after ``close``."""
        return self._closed

    def index(self, column: str) -> int:
        """Position of ``column`` in a row (raises KeyError for an unknown name)."""
        return self._index[column]

    # ------------------------------------------------------------------ rows

    def write_row(self, values: Sequence[Cell]) -> None:
        """Append one row, values in ``columns`` order (``t_s`` first).

        Parameters
        ----------
        values : Sequence[float | int | str | None]
            one value per column; ``None`` is written as an empty field, floats with ``repr``
            (round-trip precision), bools as 1/0, strings CSV-quoted when needed

        Raises
        ------
        ValueError
            wrong number of values, or the log is closed (a programming error, not a flight
            condition)
        """
        if self._closed:
            raise ValueError(f"{self._path}: write_row on a closed flight log")
        if len(values) != self._n_columns:
            raise ValueError(
                f"{self._path}: write_row got {len(values)} values for {self._n_columns} columns"
            )
        # Hot path (100 Hz in the event loop): one class check per cell; repr of an exact float
        # is its shortest round-trip text.
        self._pending.append(
            ",".join([repr(v) if v.__class__ is float else _cell(v) for v in values])
        )
        self._rows += 1
        t = values[0]
        if isinstance(t, _NUMBER):
            t_s = float(t)
            if self._first_t_s is None:
                self._first_t_s = t_s
            self._last_t_s = t_s
            if self._flush_t_s is None:
                self._flush_t_s = t_s
            elif t_s - self._flush_t_s >= self._flush_interval_s:
                self.flush()
                return
        if len(self._pending) >= self._max_pending:
            self.flush()

    def write_mapping(self, values: Mapping[str, Cell]) -> None:
        """Append one row given as ``{column: value}``; missing columns are empty.

        Convenience for tests and tools (slower than ``write_row``). Unknown names raise
        KeyError.
        """
        row: list[Cell] = [None] * self._n_columns
        for name, value in values.items():
            row[self._index[name]] = value
        self.write_row(row)

    def maybe_flush(self, wall_now_s: float) -> bool:
        """Flush if ``flush_interval_s`` of wall time has passed since the last flush.

        Parameters
        ----------
        wall_now_s : float
            the caller's monotonic wall clock [s] (the log reads no clock itself)

        Returns
        -------
        bool
            True if a flush happened
        """
        if self._flush_wall_s is None:
            self._flush_wall_s = wall_now_s
            return False
        if wall_now_s - self._flush_wall_s >= self._flush_interval_s:
            self.flush()
            self._flush_wall_s = wall_now_s
            return True
        return False

    def flush(self) -> None:
        """Hand every buffered row to the OS now (and fsync if asked)."""
        if self._closed:
            return
        if self._pending:
            n = len(self._pending)
            data = "\n".join(self._pending) + "\n"
            self._pending.clear()
            try:
                self._file.write(data, fsync=self._fsync)
            except OSError as exc:
                self._dropped_rows += n
                self._on_error(exc)
            else:
                self._on_ok()
        if self._last_t_s is not None:
            self._flush_t_s = self._last_t_s

    def _on_error(self, exc: OSError) -> None:
        self._write_errors += 1
        if not self._failing:
            self._failing = True
            _log.warning("flight log %s: write failed (%s); rows are being dropped", self._path, exc)

    def _on_ok(self) -> None:
        if self._failing:
            self._failing = False
            _log.warning("flight log %s: writing again after %d dropped rows", self._path, self._dropped_rows)

    # ------------------------------------------------------------------ events and meta

    def event(self, t_s: float, event: str, detail: str = "") -> None:
        """Append one event to ``LOG.events.csv`` and flush it at once.

        Parameters
        ----------
        t_s : float
            mission time of the event [s]
        event : str
            event name (flightstack/log/events.py: ``mode``, ``failsafe``,
            ``disturbance_on``, ...)
        detail : str
            ``"name key=value ..."`` (flightstack/log/events.py ``format_detail``)
        """
        if self._closed:
            raise ValueError(f"{self._path}: event on a closed flight log")
        line = f"{_cell(float(t_s))},{_quote(str(event))},{_quote(str(detail))}\n"
        try:
            self._events.write(line, fsync=self._fsync)
        except OSError as exc:
            self._on_error(exc)
        else:
            self._n_events += 1

    def write_meta(self, meta: Mapping[str, Any]) -> None:
        """Write ``LOG.meta.json``: the caller's ``meta`` plus software version, git commit and
        creation time (the caller's keys win on a clash).

        Parameters
        ----------
        meta : Mapping[str, Any]
            e.g. ``{"backend": "sim", "seed": 1, "mission_file": ..., "mission_sha256": ...,
            "parameters": {...}}``; dataclasses, enums, paths and tuples are converted
            (``jsonable``)
        """
        self._user_meta = dict(meta)
        self._write_meta_file()

    def _meta_document(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            **self._software,
            "created_utc": self._created_utc,
            "log": {
                "path": self._path.name,
                "columns": list(self._columns),
                "truth": self._truth,
                "extra": self._extra,
                "flush_interval_s": self._flush_interval_s,
            },
        }
        if self._closed:
            doc["log"].update(
                closed_utc=_utc_now(),
                rows=self._rows,
                events=self._n_events,
                first_t_s=self._first_t_s,
                last_t_s=self._last_t_s,
                write_errors=self._write_errors,
                dropped_rows=self._dropped_rows,
            )
        doc.update(jsonable(self._user_meta))
        return jsonable(doc)  # type: ignore[no-any-return]

    def _write_meta_file(self) -> None:
        try:
            _write_json_atomic(self._meta_path, self._meta_document())
        except OSError as exc:
            self._on_error(exc)

    # ------------------------------------------------------------------ closing

    def close(self) -> None:
        """Flush and close everything; rewrite the meta with row count and times; write the
        ULog copy if ``ulog_path`` was given. Calling it again does nothing."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        for f in (self._file, self._events):
            try:
                f.close()
            except OSError as exc:
                self._on_error(exc)
        self._write_meta_file()
        if self._ulog_path is not None:
            from flightstack.log.ulog import csv_to_ulog

            try:
                csv_to_ulog(self._path, self._ulog_path)
            except OSError as exc:
                self._on_error(exc)

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        # A log dropped without close() (a crashed runtime) still hands its rows to the OS.
        try:
            if not self._closed:
                self.flush()
        except (AttributeError, ValueError, OSError):
            pass
