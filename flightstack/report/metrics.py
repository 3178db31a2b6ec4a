"""Flight-log metrics: the paper's Table 3 figures and disturbance peaks and recovery times.

Definitions (paper Sec 5.3 and Table 3; docs/log-format.md "Report"):

- error per sample: ``e = value - reference`` (position ``x_m - x_ref_m``..., attitude
  ``roll_rad - roll_ref_rad``, ``pitch_rad - pitch_ref_rad``, and for yaw
  ``wrap(yaw_rad - yaw_ref_rad)`` into [-pi, pi)); with truth also ``x_true_m - x_ref_m``...
- RMSE: ``sqrt(mean(e^2))`` over the selected samples.
- AVME: the paper's "absolute value of the maximum tracking error", ``max |e|``.
- max error: the signed error at the sample where ``|e|`` is largest (AVME with its sign).
- Samples whose value or reference is empty (NaN) are left out of that axis's figures; an axis
  with no samples reports null.

Sample selection: by default the rows whose ``mode`` is ``mission`` (take-off and landing are
not tracking); with a window ``(A, B)`` the rows with ``A <= t_s <= B`` in any flight mode
(FLIGHT_MODES: not ``disarmed``/``armed``); either side of the window may be None (open).

Disturbances come from the events sidecar: ``disturbance_on``/``disturbance_off`` events whose
detail starts with the disturbance name (flightstack/log/events.py); on and off pair by name.
The affected axis is ``axis=`` in the detail, else derived from ``point=`` (pitch_ref,
tau_pitch, force_x -> x; roll_ref, tau_roll, force_y -> y; force_z -> z; tau_yaw -> yaw), else
``xy`` (horizontal distance error ``hypot(ex, ey)``). Over all rows of the log (the window does
not apply):

- ``peak_m``: ``max |e|`` on the axis for ``start_s <= t_s <= end_s + PEAK_TAIL_S`` (10 s; to
  the end of the log if the disturbance never ends);
- per edge (on at ``start_s``, off at ``end_s``): the signed peak (the error of largest
  magnitude) from the edge to the next edge (on) or for PEAK_TAIL_S (off), and the recovery
  time: with ``m(t_i)`` the mean of ``|e_j|`` over the samples ``t_i - 1 s < t_j <= t_i``
  (a trailing 1 s moving average, which may reach back before the edge), scan the samples from
  the edge up to the next disturbance edge on the same axis (its own off edge, or another
  disturbance's edge on that axis; ``xy`` overlaps x and y), or the end of the log; recovery is
  ``t_i - t_edge`` at the first sample with ``m < 0.1 m`` after one with ``m >= 0.1 m``, 0 if
  ``m`` never reaches 0.1 m, and null if it never comes back below;
- ``recovery_s``: the longest edge recovery (null if any edge never recovers).

Whole flight (``whole_flight``; every row of the log, whatever the window or mode selection; the
thresholds are the constants below, docs/log-format.md "Whole flight"). The truth columns are in
the same take-off-relative NED frame as the reference (the simulator starts the vehicle at the
origin, ground at z = 0), so height is ``-z_true_m``:

- ``max_excursion_true_m``: max 3-D ``|truth - reference|`` over the rows in an autonomous mode
  (``takeoff``, ``mission``, ``hold``, ``land``: where a reference is flown; a pilot in
  ``manual`` flies no reference), the reference's z clipped at the ground (the landing reference
  runs on below it); ``max_excursion_m`` the same for the estimate;
- ``max_outside_fence_true_m``: max Euclidean distance from the truth to the geofence volume over
  every row (0 inside; the fence from the meta's ``mission.geofence``); ``max_outside_fence_m``
  the same for the estimate;
- ``max_altitude_true_m``: max ``-z_true_m`` over every row (``max_altitude_m``: the estimate);
- ``touchdown_speed_true_m_s``: the largest downward ``vz_true_m_s`` on the row just before a
  ground contact (height <= CONTACT_HEIGHT_M after having been above AIRBORNE_HEIGHT_M; the
  simulated gear zeroes the velocity on contact, so the contact row itself reads 0; unknown when
  that row is more than TOUCHDOWN_MAX_GAP_S older: rows were dropped);
- ``time_airborne_true_s``: the time from each row whose height is above AIRBORNE_HEIGHT_M to
  the next row;
- ``max_divergence_m``: max 3-D ``|estimate - truth|`` over the rows in a flight mode.

Without truth (hardware) the truth figures are null and ``truth_note`` says why; whether the
vehicle got airborne then comes from the sonar (``range_m`` rising SONAR_RISE_M above its
lowest reading). Warnings (``whole_flight.warnings`` names; the report's ``warnings`` strings
start with the name): ``fly_away`` (truth outside the fence, or an excursion above
FLY_AWAY_EXCURSION_M), ``hard_landing`` (touchdown above HARD_LANDING_M_S), ``never_airborne``
(rows in ``takeoff`` mode but never airborne), ``estimate_divergence`` (above
ESTIMATE_DIVERGENCE_M), ``rows_dropped`` (the log writer's ``dropped_rows`` in the meta).
:data:`FAILING_WARNINGS` are the ones that make ``flightstack run`` exit 1.

This module reads files (``load_log``) but the metric functions are pure.
"""

from __future__ import annotations

import csv
import json
import math
from array import array
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.core.rotation import wrap_pi_array
from flightstack.log.columns import (
    FLIGHT_MODES,
    MISSION_MODE,
    MODES,
    REQUIRED_COLUMNS,
    STRING_COLUMNS,
    TRUTH_COLUMNS,
)
from flightstack.log.events import EVENT_DISTURBANCE_OFF, EVENT_DISTURBANCE_ON, disturbance_axis, parse_detail
from flightstack.log.writer import EVENTS_HEADER, events_path, meta_path

FloatArray = npt.NDArray[np.float64]
# (start_s, end_s) in mission time, either side None for open; None for the default selection
Window = tuple[float | None, float | None] | None

# docs/paper.md#recovery: "the 1 s moving average of |error| first falls below 0.1 m"
RECOVERY_THRESHOLD_M = 0.1
RECOVERY_WINDOW_S = 1.0
PEAK_TAIL_S = 10.0  # the off-edge peak (paper Case III: peaks "after the disturbances ... disabled")
POSITION_AXES = ("x", "y", "z")
ATTITUDE_AXES = ("roll", "pitch", "yaw")

# Whole-flight thresholds (module docstring; docs/log-format.md "Whole flight").
AIRBORNE_HEIGHT_M = 0.05  # truth height above which the vehicle is in the air (a few cm over gear bounce)
CONTACT_HEIGHT_M = 0.02  # at or below this height after being airborne: ground contact (sim ground: z = 0)
TOUCHDOWN_MAX_GAP_S = 0.1  # the row before a contact must be this recent to give its speed (10 rows)
SONAR_RISE_M = 0.10  # without truth: airborne if the sonar rose this far above its lowest reading
HARD_LANDING_M_S = 1.0  # issue 14: a touchdown above 1 m/s is a hard landing
ESTIMATE_DIVERGENCE_M = 0.5  # issue 14: estimate vs truth beyond 0.5 m (3-D)
# A fly-away when truth is this far from the reference (3-D) even inside the fence: the default
# fence half width, over 4x the paper's largest disturbance peak (Case III(a), 0.67 m).
FLY_AWAY_EXCURSION_M = 3.0
AUTONOMOUS_MODES = frozenset({"takeoff", "mission", "hold", "land"})
TAKEOFF_MODE = "takeoff"
WARNING_NAMES = ("fly_away", "hard_landing", "never_airborne", "estimate_divergence", "rows_dropped")
# Warnings that fail a flight (``flightstack run`` exits 1): the vehicle was lost or never flew,
# or the log is incomplete. The others are printed and can be made limits in ``expect:``.
FAILING_WARNINGS = frozenset({"fly_away", "never_airborne", "rows_dropped"})


@dataclass(frozen=True, slots=True, kw_only=True)
class Event:
    """One row of the events sidecar."""

    t_s: float
    event: str
    detail: str


@dataclass(frozen=True, slots=True, kw_only=True)
class LogData:
    """A flight log in memory: one numpy array per column (float64, NaN for empty fields;
    ``mode``/``phase`` as str arrays), the events and the meta (None if there is no sidecar)."""

    path: Path
    columns: dict[str, np.ndarray]
    events: tuple[Event, ...] = ()
    meta: dict[str, Any] | None = None
    warnings: tuple[str, ...] = field(default=())

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def has(self, *names: str) -> bool:
        """True if every named column is present."""
        return all(n in self.columns for n in names)

    @property
    def t_s(self) -> FloatArray:
        """Mission time of each row [s]."""
        return self.columns["t_s"]

    @property
    def n_rows(self) -> int:
        """Number of rows."""
        return int(self.columns["t_s"].shape[0])

    @property
    def has_truth(self) -> bool:
        """True if the log has every truth column with at least one value."""
        return self.has(*TRUTH_COLUMNS) and bool(np.isfinite(self.columns["x_true_m"]).any())


# ---------------------------------------------------------------------------------------- loading


def _load_events(path: Path) -> tuple[Event, ...]:
    if not path.is_file():
        return ()
    out: list[Event] = []
    try:
        with open(path, encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None or tuple(header) != EVENTS_HEADER:
                raise ConfigError(f"events file header must be {','.join(EVENTS_HEADER)}", where=str(path))
            for lineno, row in enumerate(reader, start=2):
                if not row:
                    continue
                if len(row) != 3:
                    raise ConfigError(f"line {lineno}: expected 3 fields, got {len(row)}", where=str(path))
                try:
                    t = float(row[0])
                except ValueError:
                    raise ConfigError(
                        f"line {lineno}: t_s is not a number: {row[0]!r}", where=str(path)
                    ) from None
                out.append(Event(t_s=t, event=row[1], detail=row[2]))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"cannot read events file: {exc}", where=str(path)) from None
    return tuple(out)


def _load_meta(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"malformed meta file: {exc}", where=str(path)) from None
    if not isinstance(meta, dict):
        raise ConfigError("meta file is not a JSON object", where=str(path))
    return meta


# What :func:`summarize_file` reads of a CSV log (a third of a simulator log's columns).
SUMMARY_COLUMNS: frozenset[str] = frozenset(
    ["t_s", "mode", "range_m", *TRUTH_COLUMNS]
    + [f"{a}{s}" for a in POSITION_AXES for s in ("_m", "_ref_m")]
    + [f"{a}{s}" for a in ATTITUDE_AXES for s in ("_rad", "_ref_rad")]
)
CHUNK_ROWS = 4096  # rows per chunk when a log is summarised as a stream (bounded memory)


def _csv_chunks(
    p: Path, warnings: list[str], only: frozenset[str] | None, *, chunk_rows: int | None
) -> Iterator[dict[str, np.ndarray]]:
    """Stream the CSV as chunks of ``chunk_rows`` rows (None: one chunk), each a dict of one
    float64 array per numeric column (NaN for empty fields) and a str array per text column.

    Checks every kept cell, the field count of every row and ``t_s`` (finite, never decreasing,
    across chunks too); errors are one-line ConfigErrors naming the line. A truncated last row (a
    crash mid-write) is dropped with a warning. ``only``: keep just these columns (the others are
    neither converted nor checked). Memory: ~8 bytes per kept cell of one chunk, where
    materialising every row as Python strings cost ~500 MB for a 10-minute log.
    """
    try:
        size = p.stat().st_size
        with open(p, "rb") as fb:
            if size:
                fb.seek(size - 1)
            ends_with_newline = size > 0 and fb.read(1) == b"\n"
        with open(p, encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            header_row = next(reader, None)
            if not header_row:
                raise ConfigError("empty log (no header)", where=str(p))
            header = [h.strip() for h in header_row]
            dupes = sorted({h for h in header if header.count(h) > 1})
            if dupes:
                raise ConfigError(f"duplicate columns: {', '.join(dupes)}", where=str(p))
            missing = [c for c in REQUIRED_COLUMNS if c not in header]
            if missing:
                raise ConfigError(f"missing columns: {', '.join(missing)}", where=str(p))
            n = len(header)
            keep = [(i, name) for i, name in enumerate(header) if only is None or name in only]
            num_spec = [(i, name) for i, name in keep if name not in STRING_COLUMNS]
            txt_spec = [(i, name) for i, name in keep if name in STRING_COLUMNS]
            t_index = header.index("t_s")
            interned: dict[str, str] = {}  # a mode column holds a handful of distinct strings
            nan = math.nan
            num: list[array[float]] = []
            txt: list[list[str]] = []
            t_prev = -math.inf
            state = {"rows": 0}

            def fresh() -> None:
                num[:] = [array("d") for _ in num_spec]
                txt[:] = [[] for _ in txt_spec]

            def flush() -> dict[str, np.ndarray]:
                cols: dict[str, np.ndarray] = {}
                for (_i, nm), arr in zip(num_spec, num, strict=True):
                    cols[nm] = np.frombuffer(arr, dtype=np.float64)  # shares the buffer: no copy
                for (_i, nm), lst in zip(txt_spec, txt, strict=True):
                    cols[nm] = np.array(lst, dtype=str)
                fresh()
                return {name: cols[name] for name in header if name in cols}

            def consume(r: list[str], ln: int) -> None:
                nonlocal t_prev
                if len(r) != n:
                    raise ConfigError(f"line {ln}: expected {n} fields, got {len(r)}", where=str(p))
                row_no = state["rows"] + 2  # the file line of this row if no blank lines precede it
                try:
                    t = float(r[t_index])
                except ValueError:
                    t = nan
                if not math.isfinite(t):
                    cell = r[t_index]
                    if cell and not _is_float(cell):
                        raise ConfigError(f"line {ln}: column 't_s' is not a number: {cell!r}", where=str(p))
                    raise ConfigError(f"line {row_no}: t_s is empty or not finite", where=str(p))
                if t < t_prev:
                    raise ConfigError(f"line {row_no}: t_s decreases ({t_prev!r} -> {t!r})", where=str(p))
                t_prev = t
                for (i, name), arr in zip(num_spec, num, strict=True):
                    c = r[i]
                    try:
                        arr.append(float(c) if c else nan)
                    except ValueError:
                        raise ConfigError(
                            f"line {ln}: column {name!r} is not a number: {c!r}", where=str(p)
                        ) from None
                for (i, _name), lst in zip(txt_spec, txt, strict=True):
                    c = r[i]
                    lst.append(interned.setdefault(c, c))
                state["rows"] += 1

            fresh()
            pending: list[str] | None = None
            pending_line = 0
            blank_since: int | None = None
            line = 1
            in_chunk = 0
            for row in reader:
                line += 1
                if not row:
                    if blank_since is None:
                        blank_since = line
                    continue
                if blank_since is not None:
                    raise ConfigError(f"line {blank_since}: expected {n} fields, got 0", where=str(p))
                if pending is not None:
                    consume(pending, pending_line)
                    in_chunk += 1
                    if chunk_rows is not None and in_chunk >= chunk_rows:
                        yield flush()
                        in_chunk = 0
                pending, pending_line = row, line
            if pending is not None:
                if len(pending) != n or (blank_since is None and not ends_with_newline):
                    warnings.append(f"line {pending_line}: incomplete last row dropped")
                else:
                    consume(pending, pending_line)
                    in_chunk += 1
            if state["rows"] == 0:
                raise ConfigError("log has a header but no rows", where=str(p))
            if in_chunk:
                yield flush()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read log: {exc}", where=str(p)) from None
    except csv.Error as exc:
        raise ConfigError(f"malformed CSV: {exc}", where=str(p)) from None


def _is_float(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _check_path(p: Path) -> None:
    if not p.exists():
        raise ConfigError("log file not found", where=str(p))
    if not p.is_file():
        raise ConfigError("not a file", where=str(p))


def load_log(path: str | Path) -> LogData:
    """Read a flight log (CSV, or ULog ``.ulg`` written by flightstack) and its sidecars.

    Parameters
    ----------
    path : str | Path
        the CSV log; ``LOG.events.csv`` and ``LOG.meta.json`` beside it are read if present

    Raises
    ------
    ConfigError
        one-line message naming the file: missing or unreadable file, empty log, missing
        required columns, a bad number (with its line and column), decreasing ``t_s``, a
        malformed sidecar. A truncated last line (a crash mid-write) is dropped with a warning.
    """
    p = Path(path)
    _check_path(p)
    if p.suffix.lower() == ".ulg":
        return _load_ulog(p)
    warnings: list[str] = []
    (cols,) = tuple(_csv_chunks(p, warnings, None, chunk_rows=None))
    return LogData(
        path=p,
        columns=cols,
        events=_load_events(events_path(p)),
        meta=_load_meta(meta_path(p)),
        warnings=tuple(warnings),
    )


def _load_ulog(p: Path) -> LogData:
    import struct

    from pyulog import ULog  # imported here: only .ulg reports need it
    from pyulog.exceptions import ULogException

    from flightstack.log.ulog import MAIN_TOPIC

    try:
        ulog = ULog(str(p), [MAIN_TOPIC])
        data = ulog.get_dataset(MAIN_TOPIC).data
    except (ULogException, IndexError, KeyError, ValueError, struct.error, OSError) as exc:
        raise ConfigError(f"not a flightstack ULog ({exc})", where=str(p)) from None
    modes = str(ulog.msg_info_dict.get("flightstack_modes", ",".join(MODES))).split(",")
    columns: dict[str, np.ndarray] = {}
    for name, values in data.items():
        if name == "timestamp":
            continue
        if name == "mode":
            columns["mode"] = np.array(
                [modes[int(v)] if int(v) < len(modes) else "" for v in values], dtype=str
            )
        else:
            columns[name] = np.asarray(values, dtype=np.float64)
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise ConfigError(f"missing columns: {', '.join(missing)}", where=str(p))
    t0 = float(ulog.msg_info_dict.get("flightstack_t0_s", 0.0))
    events: list[Event] = []
    for m in ulog.logged_messages:
        name, sep, detail = m.message.partition(": ")
        if name in ("mode", "phase") and not sep:
            continue
        events.append(Event(t_s=t0 + m.timestamp * 1e-6, event=name, detail=detail))
    return LogData(path=p, columns=columns, events=tuple(events), meta=None)


# ---------------------------------------------------------------------------------------- metrics
#
# One implementation, fed in chunks: :func:`summary` feeds it a LogData's arrays, and
# :func:`summarize_file` the CSV log straight from disk, so a post-flight evaluation holds one
# chunk of the log (plus a 1 s trailing window per disturbance axis), whatever the flight's length.


class _Stat:
    """RMSE, AVME and signed max error of the finite samples seen so far; of samples with equal
    ``|e|`` the first one gives the sign."""

    __slots__ = ("n", "sumsq", "best_abs", "best")

    def __init__(self) -> None:
        self.n = 0
        self.sumsq = 0.0
        self.best_abs = -1.0
        self.best = 0.0

    def add(self, e: FloatArray) -> None:
        f = e[np.isfinite(e)]
        if f.size == 0:
            return
        self.n += int(f.size)
        self.sumsq += float(np.dot(f, f))
        a = np.abs(f)
        i = int(np.argmax(a))
        if a[i] > self.best_abs:
            self.best_abs = float(a[i])
            self.best = float(f[i])

    def result(self, scale: float = 1.0) -> tuple[float | None, float | None, float | None]:
        if self.n == 0:
            return None, None, None
        return math.sqrt(self.sumsq / self.n) * scale, self.best_abs * scale, self.best * scale

    @property
    def peak_abs(self) -> float | None:
        return self.best_abs if self.n else None

    @property
    def peak_signed(self) -> float | None:
        return self.best if self.n else None


def _in_span(t: FloatArray, lo: float, hi: float | None, *, hi_inclusive: bool) -> np.ndarray:
    mask = t >= lo
    if hi is not None:
        mask &= (t <= hi) if hi_inclusive else (t < hi)
    return mask


class _Chunk:
    """One chunk of rows with its error series, computed once and shared by every consumer."""

    def __init__(self, cols: Mapping[str, np.ndarray], truth: bool) -> None:
        self.t: FloatArray = np.asarray(cols["t_s"], dtype=np.float64)
        self.mode = cols["mode"]
        self.pos = {a: cols[f"{a}_m"] - cols[f"{a}_ref_m"] for a in POSITION_AXES}
        self.att = _attitude_errors(cols, "_rad")
        self.pos_true: dict[str, FloatArray] = {}
        self.att_true: dict[str, FloatArray] = {}
        if truth:
            self.pos_true = {a: cols[f"{a}_true_m"] - cols[f"{a}_ref_m"] for a in POSITION_AXES}
            self.att_true = _attitude_errors(cols, "_true_rad")

    def axis_error(self, axis: str, truth: bool) -> FloatArray:
        """Error series for a disturbance axis: position (m), horizontal distance for ``xy``,
        else yaw (rad)."""
        pos = self.pos_true if truth else self.pos
        if axis in POSITION_AXES:
            return pos[axis]
        if axis == "xy":
            return np.asarray(np.hypot(pos["x"], pos["y"]), dtype=np.float64)
        return (self.att_true if truth else self.att)["yaw"]


def _axis_scale(axis: str) -> float:
    """Factor from :meth:`_Chunk.axis_error`'s unit to the report's (m, or deg for yaw)."""
    return 1.0 if axis in POSITION_AXES or axis == "xy" else math.degrees(1.0)


def _attitude_errors(cols: Mapping[str, np.ndarray], suffix: str) -> dict[str, FloatArray]:
    return {
        "roll": cols[f"roll{suffix}"] - cols["roll_ref_rad"],
        "pitch": cols[f"pitch{suffix}"] - cols["pitch_ref_rad"],
        "yaw": wrap_pi_array(cols[f"yaw{suffix}"] - cols["yaw_ref_rad"]),
    }


class _WindowStats:
    """Table 3 figures over the rows one window selects (module docstring: "Sample selection")."""

    def __init__(self, window: Window) -> None:
        self.window = window
        self.n = 0
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.stats = {
            key: {a: _Stat() for a in axes}
            for key, axes in (
                ("pos", POSITION_AXES),
                ("att", ATTITUDE_AXES),
                ("pos_true", POSITION_AXES),
                ("att_true", ATTITUDE_AXES),
            )
        }

    def select(self, c: _Chunk) -> np.ndarray:
        if self.window is None:
            return np.asarray(c.mode == MISSION_MODE)
        lo, hi = self.window
        mask = np.isin(c.mode, sorted(FLIGHT_MODES))
        if lo is not None:
            mask &= c.t >= lo
        if hi is not None:
            mask &= c.t <= hi
        return np.asarray(mask)

    def add(self, c: _Chunk) -> None:
        sel = self.select(c)
        k = int(np.count_nonzero(sel))
        if k == 0:
            return
        ts = c.t[sel]
        if self.t_first is None:
            self.t_first = float(ts[0])
        self.t_last = float(ts[-1])
        self.n += k
        for key, series in (
            ("pos", c.pos),
            ("att", c.att),
            ("pos_true", c.pos_true),
            ("att_true", c.att_true),
        ):
            for axis, e in series.items():
                self.stats[key][axis].add(e[sel])

    def figures(self, key: str, scale: float = 1.0) -> tuple[dict, dict, dict]:
        rmse: dict[str, float | None] = {}
        avme: dict[str, float | None] = {}
        mx: dict[str, float | None] = {}
        for axis, st in self.stats[key].items():
            rmse[axis], avme[axis], mx[axis] = st.result(scale)
        return rmse, avme, mx


class _ModeTime:
    """Seconds per mode: each row lasts until the next one; the last row lasts as long as the
    interval before it (0 for a one-row log)."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self.last_t: float | None = None
        self.last_mode: str | None = None
        self.last_dt = 0.0

    def add(self, t: FloatArray, mode: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.last_t is not None:
            t = np.concatenate(([self.last_t], t))
            mode = np.concatenate((np.array([self.last_mode]), mode))  # widest string dtype wins
        dur = np.diff(t)
        if dur.size:
            head = mode[:-1]
            _, first = np.unique(head, return_index=True)
            for m in head[np.sort(first)].tolist():
                self.totals[m] = self.totals.get(m, 0.0) + float(np.sum(dur[head == m]))
            self.last_dt = float(dur[-1])
        self.last_t = float(t[-1])
        self.last_mode = str(mode[-1])

    def result(self) -> dict[str, float]:
        out = dict(self.totals)
        if self.last_mode is not None:
            out[self.last_mode] = out.get(self.last_mode, 0.0) + self.last_dt
        return out


class _MovingAbsMean:
    """Trailing moving average of ``|e|``: at sample i, the mean over the samples with
    ``t_i - window_s < t_j <= t_i`` (NaN samples left out; NaN where the window has none),
    computed chunk by chunk with the last ``window_s`` of rows carried over."""

    def __init__(self, window_s: float = RECOVERY_WINDOW_S) -> None:
        self.window_s = window_s
        self.t = np.empty(0)
        self.a = np.empty(0)
        self.f = np.empty(0, dtype=np.int64)

    def add(self, t: FloatArray, e: FloatArray) -> FloatArray:
        finite = np.isfinite(e)
        k = self.t.size
        tt = np.concatenate((self.t, t))
        aa = np.concatenate((self.a, np.where(finite, np.abs(e), 0.0)))
        ff = np.concatenate((self.f, finite.astype(np.int64)))
        s = np.concatenate(([0.0], np.cumsum(aa)))
        c = np.concatenate(([0], np.cumsum(ff)))
        idx = np.arange(k, tt.size)
        lo = np.searchsorted(tt, tt[idx] - self.window_s, side="right")
        count = c[idx + 1] - c[lo]
        total = s[idx + 1] - s[lo]
        keep = int(np.searchsorted(tt, tt[-1] - self.window_s, side="right")) if tt.size else 0
        self.t, self.a, self.f = tt[keep:], aa[keep:], ff[keep:]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.asarray(np.where(count > 0, total / np.maximum(count, 1), math.nan), dtype=np.float64)


class _Recovery:
    """Recovery time after an edge (module docstring): 0 if the moving average never reaches the
    threshold in ``[edge_s, until_s)``, None if it never falls back below it."""

    def __init__(self, edge_s: float, until_s: float | None, threshold: float = RECOVERY_THRESHOLD_M) -> None:
        self.edge_s = edge_s
        self.until_s = until_s
        self.threshold = threshold
        self.above = False
        self.value: float | None = None
        self.done = False

    def add(self, t: FloatArray, ma: FloatArray) -> None:
        if self.done:
            return
        idx = np.flatnonzero(_in_span(t, self.edge_s, self.until_s, hi_inclusive=False))
        if idx.size == 0:
            return
        m = ma[idx]
        if not self.above:
            above = np.flatnonzero(m >= self.threshold)
            if above.size == 0:
                return
            self.above = True
            idx, m = idx[above[0] :], m[above[0] :]
        below = np.flatnonzero(m < self.threshold)
        if below.size:
            self.value = float(t[idx[below[0]]] - self.edge_s)
            self.done = True

    def result(self) -> float | None:
        if self.done:
            return self.value
        return None if self.above else 0.0


def _axes_overlap(a: str, b: str) -> bool:
    return a == b or (a == "xy" and b in ("x", "y")) or (b == "xy" and a in ("x", "y"))


def _next_edge(windows: list[DisturbanceWindow], axis: str, after_s: float) -> float | None:
    """The first disturbance edge (on or off, any disturbance driving an overlapping axis)
    strictly after ``after_s``: where a recovery scan must stop."""
    times = [
        t
        for o in windows
        if _axes_overlap(o.axis, axis)
        for t in (o.start_s, o.end_s)
        if t is not None and t > after_s
    ]
    return min(times) if times else None


class _DisturbanceTrack:
    """Peak, per-edge signed peaks and recoveries of one disturbance window, on the estimate or
    on the truth. Over all rows of the log (the window selection does not apply)."""

    def __init__(self, w: DisturbanceWindow, windows: list[DisturbanceWindow], truth: bool) -> None:
        self.w = w
        self.truth = truth
        self.peak_hi = None if w.end_s is None else w.end_s + PEAK_TAIL_S
        self.peak = _Stat()
        self.on_peak = _Stat()
        self.off_peak = _Stat() if w.end_s is not None else None
        self.has_ma = w.axis != "yaw"
        self.rec_on = _Recovery(w.start_s, _next_edge(windows, w.axis, w.start_s)) if self.has_ma else None
        self.rec_off = (
            _Recovery(w.end_s, _next_edge(windows, w.axis, w.end_s))
            if self.has_ma and w.end_s is not None
            else None
        )
        self.scale = _axis_scale(w.axis)

    def add(self, t: FloatArray, e: FloatArray, ma: FloatArray | None) -> None:
        w = self.w
        self.peak.add(e[_in_span(t, w.start_s, self.peak_hi, hi_inclusive=True)])
        self.on_peak.add(e[_in_span(t, w.start_s, w.end_s, hi_inclusive=False)])
        if self.off_peak is not None and w.end_s is not None:
            self.off_peak.add(e[_in_span(t, w.end_s, w.end_s + PEAK_TAIL_S, hi_inclusive=True)])
        if ma is not None:
            for rec in (self.rec_on, self.rec_off):
                if rec is not None:
                    rec.add(t, ma)

    def report(self) -> dict[str, Any]:
        def scaled(v: float | None) -> float | None:
            return None if v is None else v * self.scale

        edges: list[dict[str, Any]] = [
            {
                "edge": "on",
                "t_s": self.w.start_s,
                "peak": scaled(self.on_peak.peak_signed),
                "recovery_s": None if self.rec_on is None else self.rec_on.result(),
            }
        ]
        if self.off_peak is not None:
            edges.append(
                {
                    "edge": "off",
                    "t_s": self.w.end_s,
                    "peak": scaled(self.off_peak.peak_signed),
                    "recovery_s": None if self.rec_off is None else self.rec_off.result(),
                }
            )
        recs = [ed["recovery_s"] for ed in edges]
        recovery = None if not self.has_ma or any(r is None for r in recs) else max(recs)
        return {"peak": scaled(self.peak.peak_abs), "recovery_s": recovery, "edges": edges}


# ---------------------------------------------------------------------------------- whole flight


@dataclass(frozen=True, slots=True, kw_only=True)
class FenceVolume:
    """The mission's geofence as the report sees it (take-off relative, NED): a box or a
    cylinder of ``radius_m``, up to ``max_altitude_m`` above the ground (the ground is the floor)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    radius_m: float | None
    max_altitude_m: float

    def outside_m(self, x_m: FloatArray, y_m: FloatArray, z_m: FloatArray) -> FloatArray:
        """Euclidean distance from each point to the fence volume (0 inside; NaN in, NaN out)."""
        above = np.maximum(-z_m - self.max_altitude_m, 0.0)
        if self.radius_m is not None:
            side = np.maximum(np.hypot(x_m, y_m) - self.radius_m, 0.0)
        else:
            dx = np.maximum(np.maximum(self.x_min_m - x_m, x_m - self.x_max_m), 0.0)
            dy = np.maximum(np.maximum(self.y_min_m - y_m, y_m - self.y_max_m), 0.0)
            side = np.hypot(dx, dy)
        return np.asarray(np.hypot(side, above), dtype=np.float64)

    def as_dict(self) -> dict[str, float | None]:
        return {
            "x_min_m": self.x_min_m,
            "x_max_m": self.x_max_m,
            "y_min_m": self.y_min_m,
            "y_max_m": self.y_max_m,
            "radius_m": self.radius_m,
            "max_altitude_m": self.max_altitude_m,
        }


def fence_from_meta(meta: Mapping[str, Any] | None) -> tuple[FenceVolume | None, str | None]:
    """The geofence the flight flew with (``LOG.meta.json`` ``mission.geofence``, written by
    ``flightstack run``), or None and why not."""
    mission = meta.get("mission") if isinstance(meta, Mapping) else None
    g = mission.get("geofence") if isinstance(mission, Mapping) else None
    if not isinstance(g, Mapping):
        why = "no LOG.meta.json" if meta is None else "no mission.geofence in LOG.meta.json"
        return None, why + ": fence figures are null"

    def num(key: str) -> float:
        v = g.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(key)
        return float(v)

    try:
        radius = None if g.get("radius_m") is None else num("radius_m")
        fence = FenceVolume(
            x_min_m=num("x_min_m"),
            x_max_m=num("x_max_m"),
            y_min_m=num("y_min_m"),
            y_max_m=num("y_max_m"),
            radius_m=radius,
            max_altitude_m=num("max_altitude_m"),
        )
    except ValueError as exc:
        return None, f"mission.geofence.{exc} in LOG.meta.json is not a finite number: fence figures are null"
    return fence, None


def _norm3(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(a * a + b * b + c * c), dtype=np.float64)


class _MaxAt:
    """Largest finite value seen so far and the ``t_s`` of its first occurrence."""

    __slots__ = ("value", "t_s")

    def __init__(self) -> None:
        self.value: float | None = None
        self.t_s: float | None = None

    def add(self, v: FloatArray, t: FloatArray) -> None:
        finite = np.isfinite(v)
        if not finite.any():
            return
        vv = np.where(finite, v, -np.inf)
        i = int(np.argmax(vv))
        if self.value is None or vv[i] > self.value:
            self.value = float(vv[i])
            self.t_s = float(t[i])


_FLIGHT_MODES_SORTED = sorted(FLIGHT_MODES)
_AUTONOMOUS_SORTED = sorted(AUTONOMOUS_MODES)


class _WholeFlight:
    """The ``whole_flight`` section (module docstring), accumulated chunk by chunk with one row
    of state carried across chunks (airborne time, touchdown detection)."""

    def __init__(self, truth_columns: bool, fence: FenceVolume | None) -> None:
        self.truth_columns = truth_columns
        self.fence = fence
        self.n = 0
        self.takeoff_commanded = False
        self.exc_est = _MaxAt()
        self.exc_true = _MaxAt()
        self.alt_est = _MaxAt()
        self.alt_true = _MaxAt()
        self.out_est = _MaxAt()
        self.out_true = _MaxAt()
        self.first_out_true_s: float | None = None
        self.div = _MaxAt()
        self.range_min = math.inf
        self.range_max = -math.inf
        self.airborne_true = False
        self.airborne_s = 0.0
        self.touchdowns = 0
        self.touchdown = _MaxAt()
        # carried across chunks
        self.prev_t: float | None = None
        self.prev_air = False
        self.prev_vz = math.nan
        self.state = 0  # last definite truth state: +1 airborne, -1 ground contact, 0 none yet
        self.last_height = math.nan

    def add(self, cols: Mapping[str, np.ndarray], t: FloatArray, mode: np.ndarray) -> None:
        n = int(t.size)
        self.n += n
        if not self.takeoff_commanded and bool(np.any(mode == TAKEOFF_MODE)):
            self.takeoff_commanded = True
        flight = np.isin(mode, _FLIGHT_MODES_SORTED)
        auto = np.isin(mode, _AUTONOMOUS_SORTED)
        nan = math.nan
        x, y, z = (np.asarray(cols[f"{a}_m"], dtype=np.float64) for a in POSITION_AXES)
        rx, ry, rz = (np.asarray(cols[f"{a}_ref_m"], dtype=np.float64) for a in POSITION_AXES)
        # the landing reference runs on below the ground (docs/missions.md): the vehicle cannot
        rz = np.minimum(rz, 0.0)
        self.exc_est.add(np.where(auto, _norm3(x - rx, y - ry, z - rz), nan), t)
        self.alt_est.add(-z, t)
        if self.fence is not None:
            self.out_est.add(self.fence.outside_m(x, y, z), t)
        rng = cols.get("range_m")
        if rng is not None:
            r = np.asarray(rng, dtype=np.float64)
            r = r[np.isfinite(r)]
            if r.size:
                self.range_min = min(self.range_min, float(r.min()))
                self.range_max = max(self.range_max, float(r.max()))
        if not self.truth_columns:
            return
        xt, yt, zt = (np.asarray(cols[f"{a}_true_m"], dtype=np.float64) for a in POSITION_AXES)
        vzt = np.asarray(cols["vz_true_m_s"], dtype=np.float64)
        self.exc_true.add(np.where(auto, _norm3(xt - rx, yt - ry, zt - rz), nan), t)
        self.div.add(np.where(flight, _norm3(x - xt, y - yt, z - zt), nan), t)
        self.alt_true.add(-zt, t)
        if self.fence is not None:
            out = self.fence.outside_m(xt, yt, zt)
            self.out_true.add(out, t)
            if self.first_out_true_s is None:
                idx = np.flatnonzero(out > 0.0)
                if idx.size:
                    self.first_out_true_s = float(t[idx[0]])
        h = -zt
        finite = np.isfinite(h)
        air = finite & (h > AIRBORNE_HEIGHT_M)
        s = np.where(air, 1, np.where(finite & (h <= CONTACT_HEIGHT_M), -1, 0))
        if air.any():
            self.airborne_true = True
        # airborne time: each airborne row lasts until the next row (the carried one included)
        if self.prev_t is not None:
            tt = np.concatenate(([self.prev_t], t))
            aa = np.concatenate(([self.prev_air], air))
        else:
            tt, aa = t, air
        if tt.size > 1:
            self.airborne_s += float(np.sum(np.diff(tt)[aa[:-1]]))
        # touchdowns: a contact row whose last definite state before it was airborne
        pos = np.where(s != 0, np.arange(n), -1)
        last = np.maximum.accumulate(pos) if n else pos
        filled = np.where(last >= 0, s[np.maximum(last, 0)], self.state)
        before = np.concatenate(([self.state], filled[:-1]))
        td = np.flatnonzero((s == -1) & (before == 1))
        if td.size:
            vz_before = np.concatenate(([self.prev_vz], vzt[:-1]))
            t_before = np.concatenate(([math.nan if self.prev_t is None else self.prev_t], t[:-1]))
            # rows missing before the contact (dropped by the writer): its speed is unknown
            gap = ~(t[td] - t_before[td] <= TOUCHDOWN_MAX_GAP_S)
            self.touchdowns += int(td.size)
            self.touchdown.add(np.where(gap, math.nan, np.maximum(vz_before[td], 0.0)), t[td])
        if n:
            self.prev_t = float(t[-1])
            self.prev_air = bool(air[-1])
            self.prev_vz = float(vzt[-1])
            self.state = int(filled[-1])
            fin = np.flatnonzero(finite)
            if fin.size:
                self.last_height = float(h[fin[-1]])

    def result(
        self, has_truth: bool, meta: Mapping[str, Any] | None, fence_note: str | None
    ) -> dict[str, Any]:
        truth_note = None
        if not has_truth:
            truth_note = (
                "the log has no truth columns (hardware backend): truth figures are null"
                if not self.truth_columns
                else "the truth columns are empty: truth figures are null"
            )
        airborne: bool | None
        if has_truth:
            airborne, source = self.airborne_true, "truth"
        elif math.isfinite(self.range_min):
            airborne, source = self.range_max - self.range_min > SONAR_RISE_M, "sonar"
        else:
            airborne, source = None, None
        dropped, dropped_note = _dropped_rows(meta)
        t_ = has_truth
        ended_on_ground = (
            bool(self.last_height <= AIRBORNE_HEIGHT_M) if t_ and math.isfinite(self.last_height) else None
        )
        out: dict[str, Any] = {
            "rows": self.n,
            "truth": has_truth,
            "truth_note": truth_note,
            "fence": None if self.fence is None else self.fence.as_dict(),
            "fence_note": fence_note,
            "max_excursion_m": self.exc_est.value,
            "max_excursion_t_s": self.exc_est.t_s,
            "max_excursion_true_m": self.exc_true.value if t_ else None,
            "max_excursion_true_t_s": self.exc_true.t_s if t_ else None,
            "max_outside_fence_m": self.out_est.value,
            "max_outside_fence_true_m": self.out_true.value if t_ else None,
            "max_outside_fence_true_t_s": self.out_true.t_s if t_ else None,
            "first_outside_fence_true_t_s": self.first_out_true_s if t_ else None,
            "max_altitude_m": self.alt_est.value,
            "max_altitude_true_m": self.alt_true.value if t_ else None,
            "max_altitude_true_t_s": self.alt_true.t_s if t_ else None,
            "touchdowns_true": self.touchdowns if t_ else None,
            "touchdown_speed_true_m_s": self.touchdown.value if t_ else None,
            "touchdown_true_t_s": self.touchdown.t_s if t_ else None,
            "ended_on_ground_true": ended_on_ground,
            "time_airborne_true_s": self.airborne_s if t_ else None,
            "max_divergence_m": self.div.value if t_ else None,
            "max_divergence_t_s": self.div.t_s if t_ else None,
            "takeoff_commanded": self.takeoff_commanded,
            "airborne": airborne,
            "airborne_source": source,
            "rows_dropped": dropped,
            "rows_dropped_note": dropped_note,
        }
        texts = whole_flight_warnings(out)
        out["warnings"] = [w.split(":", 1)[0] for w in texts]
        out["warning_text"] = texts
        return out


def _dropped_rows(meta: Mapping[str, Any] | None) -> tuple[int | None, str | None]:
    log = meta.get("log") if isinstance(meta, Mapping) else None
    v = log.get("dropped_rows") if isinstance(log, Mapping) else None
    if isinstance(v, bool) or not isinstance(v, int):
        why = "no LOG.meta.json" if meta is None else "LOG.meta.json has no log.dropped_rows (not closed)"
        return None, why
    return v, None


def whole_flight_warnings(wf: Mapping[str, Any]) -> list[str]:
    """The whole-flight warnings of a ``whole_flight`` section, one line each, starting with the
    warning's name (WARNING_NAMES)."""
    out: list[str] = []

    def num(key: str) -> float | None:
        return _finite_or_none(wf.get(key))

    outside = num("max_outside_fence_true_m")
    exc = num("max_excursion_true_m")
    if outside is not None and outside > 0.0:
        first = num("first_outside_fence_true_t_s")
        at = num("max_outside_fence_true_t_s")
        out.append(
            f"fly_away: truth left the geofence by up to {outside:.2f} m"
            + (
                f" (first outside at t = {first:.2f} s, farthest at {at:.2f} s)"
                if first is not None and at is not None
                else ""
            )
        )
    elif exc is not None and exc > FLY_AWAY_EXCURSION_M:
        at = num("max_excursion_true_t_s")
        out.append(
            f"fly_away: truth {exc:.2f} m from the reference"
            + (f" at t = {at:.2f} s" if at is not None else "")
            + f" (limit {FLY_AWAY_EXCURSION_M:g} m)"
        )
    td = num("touchdown_speed_true_m_s")
    if td is not None and td > HARD_LANDING_M_S:
        at = num("touchdown_true_t_s")
        out.append(
            f"hard_landing: touchdown at {td:.2f} m/s"
            + (f" (t = {at:.2f} s)" if at is not None else "")
            + f" > {HARD_LANDING_M_S:g} m/s"
        )
    if wf.get("takeoff_commanded") and wf.get("airborne") is False:
        src = wf.get("airborne_source")
        what = (
            f"truth never rose above {AIRBORNE_HEIGHT_M:g} m"
            if src == "truth"
            else f"the sonar never rose {SONAR_RISE_M:g} m above its lowest reading"
        )
        out.append(f"never_airborne: take-off was commanded but {what}")
    div = num("max_divergence_m")
    if div is not None and div > ESTIMATE_DIVERGENCE_M:
        at = num("max_divergence_t_s")
        out.append(
            f"estimate_divergence: estimate {div:.2f} m from truth"
            + (f" at t = {at:.2f} s" if at is not None else "")
            + f" (limit {ESTIMATE_DIVERGENCE_M:g} m)"
        )
    dropped = wf.get("rows_dropped")
    if isinstance(dropped, int) and not isinstance(dropped, bool) and dropped > 0:
        out.append(f"rows_dropped: {dropped} log rows could not be written (LOG.meta.json log.dropped_rows)")
    return out


def _finite_or_none(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def failing_warnings(summary: Mapping[str, Any]) -> list[str]:
    """The whole-flight warnings of a report summary that fail a flight (FAILING_WARNINGS), as
    their one-line texts; what ``flightstack run`` turns into exit 1."""
    wf = summary.get("whole_flight")
    if not isinstance(wf, Mapping):
        return []
    texts = wf.get("warning_text")
    if not isinstance(texts, list):
        return []
    return [str(w) for w in texts if str(w).split(":", 1)[0] in FAILING_WARNINGS]


class Summarizer:
    """Accumulates the report of one log over its rows, fed chunk by chunk (:meth:`add`), for
    any number of row selections at once (``windows``; None is the default selection)."""

    def __init__(
        self,
        path: Path,
        columns: Iterable[str],
        windows: Iterable[Window],
        events: tuple[Event, ...],
        *,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        self.path = path
        names = set(columns)
        self.truth_columns = all(c in names for c in TRUTH_COLUMNS)
        fence, self.fence_note = fence_from_meta(meta)
        self.whole = _WholeFlight(self.truth_columns, fence)
        self.any_truth = False
        self.windows = {w: _WindowStats(w) for w in dict.fromkeys(windows)}
        self.modes = _ModeTime()
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.dwindows, self.pair_warnings = disturbance_windows_from(events)
        self.tracks: list[tuple[_DisturbanceTrack, _DisturbanceTrack | None]] = [
            (
                _DisturbanceTrack(w, self.dwindows, truth=False),
                _DisturbanceTrack(w, self.dwindows, truth=True) if self.truth_columns else None,
            )
            for w in self.dwindows
        ]
        self.mas: dict[tuple[str, bool], _MovingAbsMean] = {}
        self.series_keys: set[tuple[str, bool]] = set()
        for est, tru in self.tracks:
            for tr in (est, tru):
                if tr is not None:
                    self.series_keys.add((tr.w.axis, tr.truth))
                    if tr.has_ma:
                        self.mas.setdefault((tr.w.axis, tr.truth), _MovingAbsMean())

    def add(self, cols: Mapping[str, np.ndarray]) -> None:
        """Feed the next rows (in log order), one array per column."""
        c = _Chunk(cols, self.truth_columns)
        if c.t.size == 0:
            return
        if self.t_first is None:
            self.t_first = float(c.t[0])
        self.t_last = float(c.t[-1])
        if self.truth_columns and not self.any_truth:
            self.any_truth = bool(np.isfinite(cols["x_true_m"]).any())
        for ws in self.windows.values():
            ws.add(c)
        self.modes.add(c.t, c.mode)
        self.whole.add(cols, c.t, c.mode)
        series = {key: c.axis_error(*key) for key in self.series_keys}
        ma = {key: m.add(c.t, series[key]) for key, m in self.mas.items()}
        for est, tru in self.tracks:
            for tr in (est, tru):
                if tr is not None:
                    key = (tr.w.axis, tr.truth)
                    tr.add(c.t, series[key], ma.get(key))

    @property
    def has_truth(self) -> bool:
        return self.truth_columns and self.any_truth

    def _disturbances(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for est_track, tru_track in self.tracks:
            w = est_track.w
            est = est_track.report()
            unit = "deg" if w.axis == "yaw" else "m"
            item: dict[str, Any] = {
                "name": w.name,
                "axis": w.axis,
                "point": w.point,
                "start_s": w.start_s,
                "end_s": w.end_s,
                "peak_m": est["peak"] if unit == "m" else None,
                "recovery_s": est["recovery_s"],
            }
            if unit == "deg":
                item["peak_deg"] = est["peak"]
            item["edges"] = [
                {**{k: v for k, v in ed.items() if k != "peak"}, f"peak_{unit}": ed["peak"]}
                for ed in est["edges"]
            ]
            if self.has_truth and tru_track is not None:
                tr = tru_track.report()
                item[f"peak_true_{unit}"] = tr["peak"]
                item["recovery_true_s"] = tr["recovery_s"]
            out.append(item)
        return out

    def result(
        self, window: Window = None, *, meta: dict[str, Any] | None = None, warnings: Iterable[str] = ()
    ) -> dict[str, Any]:
        """The report of the rows ``window`` selects (it must be one of the constructor's).

        The default selection without any ``mission`` row (a take-off that failed, a flight
        stopped before its mission) gives null tracking figures and a warning, so the
        whole-flight section is still reported; an explicit window without rows is an error."""
        ws = self.windows[window]
        extra_warnings: list[str] = []
        if ws.n == 0 or ws.t_first is None or ws.t_last is None:
            if window is None:
                extra_warnings.append(
                    "no rows in mode 'mission': the tracking figures are null "
                    "(pass a window, --window A:B, to choose rows)"
                )
                return self._result_rows(ws, None, meta, [*warnings, *extra_warnings])
            lo, hi = window
            raise ConfigError(
                f"no flight rows in window {'' if lo is None else lo}:{'' if hi is None else hi}",
                where=str(self.path),
            )
        return self._result_rows(ws, window, meta, list(warnings))

    def _result_rows(
        self, ws: _WindowStats, window: Window, meta: dict[str, Any] | None, warnings: list[str]
    ) -> dict[str, Any]:
        rmse_m, avme_m, max_m = ws.figures("pos")
        deg = math.degrees(1.0)
        rmse_deg, avme_deg, max_deg = ws.figures("att", deg)
        out: dict[str, Any] = {
            "log": str(self.path),
            "selection": "mode=mission" if window is None else "window",
            "window_s": None if ws.t_first is None or ws.t_last is None else [ws.t_first, ws.t_last],
            "n_samples": ws.n,
            "duration_s": None if ws.t_first is None or ws.t_last is None else ws.t_last - ws.t_first,
            "rmse_m": rmse_m,
            "avme_m": avme_m,
            "max_error_m": max_m,
            "rmse_true_m": None,
            "avme_true_m": None,
            "max_error_true_m": None,
            "rmse_deg": rmse_deg,
            "avme_deg": avme_deg,
            "max_error_deg": max_deg,
        }
        if self.has_truth:
            out["rmse_true_m"], out["avme_true_m"], out["max_error_true_m"] = ws.figures("pos_true")
            out["rmse_true_deg"], out["avme_true_deg"], out["max_error_true_deg"] = ws.figures(
                "att_true", deg
            )
        out["disturbances"] = self._disturbances()
        out["modes"] = self.modes.result()
        out["log_duration_s"] = (self.t_last or 0.0) - (self.t_first or 0.0)
        meta = meta or {}
        out["backend"] = meta.get("backend")
        out["seed"] = meta.get("seed")
        whole = self.whole.result(self.has_truth, meta or None, self.fence_note)
        out["whole_flight"] = whole
        out["warnings"] = list(warnings) + list(self.pair_warnings) + list(whole["warning_text"])
        return out


@dataclass(frozen=True, slots=True, kw_only=True)
class DisturbanceWindow:
    """A ``disturbance_on``/``disturbance_off`` pair from the events (end None: never off)."""

    name: str
    axis: str
    point: str | None
    start_s: float
    end_s: float | None


def disturbance_windows(log: LogData) -> tuple[list[DisturbanceWindow], list[str]]:
    """Pair the log's disturbance events by name; returns the windows and warnings (an off
    without an on, a second on while one is open)."""
    return disturbance_windows_from(log.events)


def disturbance_windows_from(events: Iterable[Event]) -> tuple[list[DisturbanceWindow], list[str]]:
    """:func:`disturbance_windows` of an events sequence."""
    windows: list[DisturbanceWindow] = []
    warnings: list[str] = []
    open_: dict[str, tuple[float, dict[str, str]]] = {}
    for ev in sorted(events, key=lambda e: e.t_s):
        if ev.event not in (EVENT_DISTURBANCE_ON, EVENT_DISTURBANCE_OFF):
            continue
        name, fields = parse_detail(ev.detail)
        if ev.event == EVENT_DISTURBANCE_ON:
            if name in open_:
                warnings.append(f"disturbance {name!r} on again at {ev.t_s!r} s while on; earlier on closed")
                t0, f0 = open_.pop(name)
                windows.append(_window(name, f0, t0, ev.t_s))
            open_[name] = (ev.t_s, fields)
        else:
            if name not in open_:
                warnings.append(f"disturbance {name!r} off at {ev.t_s!r} s without an on event; ignored")
                continue
            t0, f0 = open_.pop(name)
            windows.append(_window(name, {**fields, **f0}, t0, ev.t_s))
    for name, (t0, f0) in open_.items():
        windows.append(_window(name, f0, t0, None))
    windows.sort(key=lambda w: (w.start_s, w.name))
    return windows, warnings


def _window(name: str, fields: dict[str, str], start_s: float, end_s: float | None) -> DisturbanceWindow:
    return DisturbanceWindow(
        name=name, axis=disturbance_axis(fields), point=fields.get("point"), start_s=start_s, end_s=end_s
    )


def summaries(log: LogData, windows: Iterable[Window]) -> dict[Window, dict[str, Any]]:
    """The report (:func:`summary`) of ``log`` for each of ``windows`` in one pass."""
    wins = list(dict.fromkeys(windows))
    acc = Summarizer(log.path, log.columns.keys(), wins, log.events, meta=log.meta)
    n = log.n_rows
    for i in range(0, n, CHUNK_ROWS):
        acc.add({k: v[i : i + CHUNK_ROWS] for k, v in log.columns.items()})
    return {w: acc.result(w, meta=log.meta, warnings=log.warnings) for w in wins}


def summary(log: LogData, window_s: Window = None) -> dict[str, Any]:
    """The report as a JSON-ready dict (docs/log-format.md "Report"; module docstring).

    Parameters
    ----------
    log : LogData
        from ``load_log``
    window_s : tuple[float | None, float | None], optional
        ``(start, end)`` in mission time [s], either side None for open; default: the rows in
        ``mission`` mode

    Raises
    ------
    ConfigError
        no rows selected (names the window)
    """
    return summaries(log, [window_s])[window_s]


def summarize_file(
    path: str | Path, windows: Iterable[Window] = (None,)
) -> tuple[dict[Window, dict[str, Any]], tuple[Event, ...]]:
    """:func:`summaries` of a log file read as a stream (a CSV log is never in memory whole:
    one chunk of :data:`SUMMARY_COLUMNS` at a time); also returns the log's events.

    Raises the same ConfigErrors as :func:`load_log` and :func:`summary`."""
    p = Path(path)
    _check_path(p)
    wins = list(dict.fromkeys(windows))
    if p.suffix.lower() == ".ulg":
        log = _load_ulog(p)
        return summaries(log, wins), log.events
    events = _load_events(events_path(p))
    meta = _load_meta(meta_path(p))
    warnings: list[str] = []
    acc: Summarizer | None = None
    for chunk in _csv_chunks(p, warnings, SUMMARY_COLUMNS, chunk_rows=CHUNK_ROWS):
        if acc is None:
            acc = Summarizer(p, chunk.keys(), wins, events, meta=meta)
        acc.add(chunk)
    assert acc is not None  # _csv_chunks raises on a log without rows
    return {w: acc.result(w, meta=meta, warnings=warnings) for w in wins}, events
