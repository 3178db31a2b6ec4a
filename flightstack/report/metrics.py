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

This module reads files (``load_log``) but the metric functions are pure.
"""

from __future__ import annotations

import csv
import json
import math
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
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

RECOVERY_THRESHOLD_M = 0.1  # paper-notes: "the 1 s moving average of |error| first falls below 0.1 m"
RECOVERY_WINDOW_S = 1.0
PEAK_TAIL_S = 10.0  # the off-edge peak (paper Case III: peaks "after the disturbances ... disabled")
POSITION_AXES = ("x", "y", "z")
ATTITUDE_AXES = ("roll", "pitch", "yaw")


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


def _parse_float_column(name: str, cells: tuple[str, ...], path: Path) -> FloatArray:
    try:
        return np.array([float(c) if c else math.nan for c in cells], dtype=np.float64)
    except ValueError:
        for i, c in enumerate(cells):
            try:
                float(c) if c else None
            except ValueError:
                raise ConfigError(
                    f"line {i + 2}: column {name!r} is not a number: {c!r}", where=str(path)
                ) from None
        raise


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



def _read_csv_columns(p: Path, warnings: list[str]) -> dict[str, np.ndarray]:
    """Stream the CSV into one float64 array per numeric column (and a list per text column).

    Streaming keeps memory at ~8 bytes per cell: a 10-minute flight log (60 000 rows x 60
    columns) costs ~30 MB here, where materialising every row as Python strings cost ~500 MB.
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
            num = [(i, name, array("d")) for i, name in enumerate(header) if name not in STRING_COLUMNS]
            txt: list[tuple[int, str, list[str]]] = [
                (i, name, []) for i, name in enumerate(header) if name in STRING_COLUMNS
            ]
            nan = math.nan
            pending: list[str] | None = None
            pending_line = 0
            blank_since: int | None = None
            line = 1
            rows = 0

            def consume(r: list[str], ln: int) -> None:
                if len(r) != n:
                    raise ConfigError(f"line {ln}: expected {n} fields, got {len(r)}", where=str(p))
                for i, name, arr in num:
                    c = r[i]
                    try:
                        arr.append(float(c) if c else nan)
                    except ValueError:
                        raise ConfigError(
                            f"line {ln}: column {name!r} is not a number: {c!r}", where=str(p)
                        ) from None
                for i, _name, lst in txt:
                    lst.append(r[i])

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
                    rows += 1
                pending, pending_line = row, line
            if pending is not None:
                if len(pending) != n or (blank_since is None and not ends_with_newline):
                    warnings.append(f"line {pending_line}: incomplete last row dropped")
                else:
                    consume(pending, pending_line)
                    rows += 1
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read log: {exc}", where=str(p)) from None
    except csv.Error as exc:
        raise ConfigError(f"malformed CSV: {exc}", where=str(p)) from None
    if rows == 0:
        raise ConfigError("log has a header but no rows", where=str(p))
    columns: dict[str, np.ndarray] = {}
    for _i, nm, arr in num:
        columns[nm] = np.frombuffer(arr, dtype=np.float64)  # shares the array's buffer: no copy
    for _i, nm, lst in txt:
        columns[nm] = np.array(lst, dtype=str)
    return {name: columns[name] for name in header}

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
    if not p.exists():
        raise ConfigError("log file not found", where=str(p))
    if not p.is_file():
        raise ConfigError("not a file", where=str(p))
    if p.suffix.lower() == ".ulg":
        return _load_ulog(p)
    warnings: list[str] = []
    columns = _read_csv_columns(p, warnings)
    t = columns["t_s"]
    if not np.isfinite(t).all():
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ConfigError(f"line {bad + 2}: t_s is empty or not finite", where=str(p))
    if t.size > 1 and (np.diff(t) < 0.0).any():
        bad = int(np.flatnonzero(np.diff(t) < 0.0)[0]) + 1
        raise ConfigError(f"line {bad + 2}: t_s decreases ({t[bad - 1]!r} -> {t[bad]!r})", where=str(p))
    return LogData(
        path=p,
        columns=columns,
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


def wrap_pi(angle_rad: FloatArray) -> FloatArray:
    """Wrap angles into [-pi, pi)."""
    return np.asarray((angle_rad + math.pi) % (2.0 * math.pi) - math.pi, dtype=np.float64)


def _stats(e: FloatArray) -> tuple[float | None, float | None, float | None]:
    """(RMSE, AVME, signed max error) of the finite samples of ``e``."""
    e = e[np.isfinite(e)]
    if e.size == 0:
        return None, None, None
    a = np.abs(e)
    i = int(np.argmax(a))
    return float(math.sqrt(float(np.mean(e * e)))), float(a[i]), float(e[i])


def position_errors(log: LogData, *, truth: bool = False) -> dict[str, FloatArray]:
    """Position error per axis over all rows [m]: estimate (or truth) minus reference, NED."""
    suffix = "_true_m" if truth else "_m"
    return {a: log[f"{a}{suffix}"] - log[f"{a}_ref_m"] for a in POSITION_AXES}


def attitude_errors(log: LogData, *, truth: bool = False) -> dict[str, FloatArray]:
    """Attitude error per axis over all rows [rad]; yaw wrapped into [-pi, pi)."""
    suffix = "_true_rad" if truth else "_rad"
    return {
        "roll": log[f"roll{suffix}"] - log["roll_ref_rad"],
        "pitch": log[f"pitch{suffix}"] - log["pitch_ref_rad"],
        "yaw": wrap_pi(log[f"yaw{suffix}"] - log["yaw_ref_rad"]),
    }


def select_rows(log: LogData, window_s: Window = None) -> np.ndarray:
    """Boolean mask of the rows the metrics use (module docstring: "Sample selection")."""
    mode = log["mode"]
    if window_s is None:
        return np.asarray(mode == MISSION_MODE)
    lo, hi = window_s
    t = log.t_s
    mask = np.isin(mode, sorted(FLIGHT_MODES))
    if lo is not None:
        mask &= t >= lo
    if hi is not None:
        mask &= t <= hi
    return np.asarray(mask)


def _axis_stats(
    errors: Mapping[str, FloatArray], sel: np.ndarray, scale: float = 1.0
) -> tuple[dict, dict, dict]:
    rmse: dict[str, float | None] = {}
    avme: dict[str, float | None] = {}
    mx: dict[str, float | None] = {}
    for axis, e in errors.items():
        r, a, m = _stats(e[sel])
        rmse[axis] = None if r is None else r * scale
        avme[axis] = None if a is None else a * scale
        mx[axis] = None if m is None else m * scale
    return rmse, avme, mx


def mode_seconds(log: LogData) -> dict[str, float]:
    """Seconds spent in each mode over the whole log (each row lasts until the next one; the
    last row lasts the median row interval)."""
    t = log.t_s
    if t.size == 0:
        return {}
    dt = np.diff(t)
    last = float(np.median(dt)) if dt.size else 0.0
    dur = np.append(dt, last)
    out: dict[str, float] = {}
    for m, d in zip(log["mode"].tolist(), dur.tolist(), strict=True):
        out[m] = out.get(m, 0.0) + d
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
    windows: list[DisturbanceWindow] = []
    warnings: list[str] = []
    open_: dict[str, tuple[float, dict[str, str]]] = {}
    for ev in sorted(log.events, key=lambda e: e.t_s):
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


def moving_abs_mean(t_s: FloatArray, e: FloatArray, window_s: float = RECOVERY_WINDOW_S) -> FloatArray:
    """Trailing moving average of ``|e|``: at sample i, the mean over the samples with
    ``t_i - window_s < t_j <= t_i`` (NaN samples left out; NaN where the window has none)."""
    finite = np.isfinite(e)
    a = np.where(finite, np.abs(e), 0.0)
    s = np.concatenate(([0.0], np.cumsum(a)))
    c = np.concatenate(([0], np.cumsum(finite.astype(np.int64))))
    idx = np.arange(t_s.size)
    lo = np.searchsorted(t_s, t_s - window_s, side="right")
    count = c[idx + 1] - c[lo]
    total = s[idx + 1] - s[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), math.nan)


def recovery_time(
    t_s: FloatArray,
    ma: FloatArray,
    edge_s: float,
    until_s: float | None,
    threshold: float = RECOVERY_THRESHOLD_M,
) -> float | None:
    """Recovery time after an edge (module docstring): 0 if the moving average ``ma`` never
    reaches ``threshold`` in ``[edge_s, until_s)``, None if it never falls back below it."""
    mask = t_s >= edge_s
    if until_s is not None:
        mask &= t_s < until_s
    idx = np.flatnonzero(mask)
    m = ma[idx]
    above = np.flatnonzero(m >= threshold)
    if above.size == 0:
        return 0.0
    below = np.flatnonzero(m[above[0] :] < threshold)
    if below.size == 0:
        return None
    return float(t_s[idx[above[0] + below[0]]] - edge_s)


def _signed_peak(
    t_s: FloatArray, e: FloatArray, lo: float, hi: float | None, *, hi_inclusive: bool
) -> float | None:
    mask = t_s >= lo
    if hi is not None:
        mask &= (t_s <= hi) if hi_inclusive else (t_s < hi)
    v = e[mask]
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return float(v[int(np.argmax(np.abs(v)))])


def _axis_error(log: LogData, axis: str, *, truth: bool) -> tuple[FloatArray, float]:
    """Error series for a disturbance axis and the factor to its report unit (m, or deg for yaw)."""
    if axis in POSITION_AXES:
        return position_errors(log, truth=truth)[axis], 1.0
    if axis == "xy":
        pe = position_errors(log, truth=truth)
        return np.hypot(pe["x"], pe["y"]), 1.0
    return attitude_errors(log, truth=truth)["yaw"], math.degrees(1.0)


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


def _disturbance_report(
    log: LogData, w: DisturbanceWindow, windows: list[DisturbanceWindow], *, truth: bool
) -> dict[str, Any]:
    t = log.t_s
    e, scale = _axis_error(log, w.axis, truth=truth)
    is_yaw = w.axis == "yaw"
    hi = None if w.end_s is None else w.end_s + PEAK_TAIL_S
    mask = t >= w.start_s
    if hi is not None:
        mask &= t <= hi
    v = np.abs(e[mask])
    v = v[np.isfinite(v)]
    peak = float(v.max()) * scale if v.size else None
    ma = None if is_yaw else moving_abs_mean(t, e)
    edges: list[dict[str, Any]] = []
    on_peak = _signed_peak(t, e, w.start_s, w.end_s, hi_inclusive=False)
    edges.append(
        {
            "edge": "on",
            "t_s": w.start_s,
            "peak": None if on_peak is None else on_peak * scale,
            "recovery_s": None
            if ma is None
            else recovery_time(t, ma, w.start_s, _next_edge(windows, w.axis, w.start_s)),
        }
    )
    if w.end_s is not None:
        off_peak = _signed_peak(t, e, w.end_s, w.end_s + PEAK_TAIL_S, hi_inclusive=True)
        edges.append(
            {
                "edge": "off",
                "t_s": w.end_s,
                "peak": None if off_peak is None else off_peak * scale,
                "recovery_s": None
                if ma is None
                else recovery_time(t, ma, w.end_s, _next_edge(windows, w.axis, w.end_s)),
            }
        )
    recs = [ed["recovery_s"] for ed in edges]
    recovery = None if ma is None or any(r is None for r in recs) else max(recs)
    return {"peak": peak, "recovery_s": recovery, "edges": edges}


def disturbance_summary(log: LogData) -> tuple[list[dict[str, Any]], list[str]]:
    """The ``disturbances`` list of the report (module docstring) and pairing warnings."""
    windows, warnings = disturbance_windows(log)
    truth = log.has_truth
    out: list[dict[str, Any]] = []
    for w in windows:
        est = _disturbance_report(log, w, windows, truth=False)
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
        if truth:
            tr = _disturbance_report(log, w, windows, truth=True)
            item[f"peak_true_{unit}"] = tr["peak"]
            item["recovery_true_s"] = tr["recovery_s"]
        out.append(item)
    return out, warnings


def summary(
    log: LogData,
    window_s: Window = None,
) -> dict[str, Any]:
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
    sel = select_rows(log, window_s)
    if not sel.any():
        if window_s is None:
            raise ConfigError(
                "no rows in mode 'mission'; pass a window (--window A:B) to choose rows", where=str(log.path)
            )
        lo, hi = window_s
        raise ConfigError(
            f"no flight rows in window {'' if lo is None else lo}:{'' if hi is None else hi}",
            where=str(log.path),
        )
    t = log.t_s[sel]
    rmse_m, avme_m, max_m = _axis_stats(position_errors(log), sel)
    deg = math.degrees(1.0)
    rmse_deg, avme_deg, max_deg = _axis_stats(attitude_errors(log), sel, deg)
    out: dict[str, Any] = {
        "log": str(log.path),
        "selection": "mode=mission" if window_s is None else "window",
        "window_s": [float(t[0]), float(t[-1])],
        "n_samples": int(sel.sum()),
        "duration_s": float(t[-1] - t[0]),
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
    if log.has_truth:
        out["rmse_true_m"], out["avme_true_m"], out["max_error_true_m"] = _axis_stats(
            position_errors(log, truth=True), sel
        )
        out["rmse_true_deg"], out["avme_true_deg"], out["max_error_true_deg"] = _axis_stats(
            attitude_errors(log, truth=True), sel, deg
        )
    disturbances, warnings = disturbance_summary(log)
    out["disturbances"] = disturbances
    out["modes"] = mode_seconds(log)
    out["log_duration_s"] = float(log.t_s[-1] - log.t_s[0])
    meta = log.meta or {}
    out["backend"] = meta.get("backend")
    out["seed"] = meta.get("seed")
    out["warnings"] = list(log.warnings) + warnings
    return out
