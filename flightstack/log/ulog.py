"""Write a flight log as ULog (PX4's log format), for pyulog, PX4 Flight Review and PlotJuggler.

Format (PX4 "ULog File Format" spec, little endian, packed structs):

- header, 16 bytes: magic ``55 4c 6f 67 01 12 35``, version byte 1, uint64 timestamp [us];
- definitions: a flag-bits message ``B`` first (8 compat + 8 incompat flag bytes, three uint64
  appended-data offsets, all zero here), info messages ``I`` (``uint8 key_len, "type name",
  value``), parameters ``P`` (same layout), formats ``F`` (``"name:type field;type field;"``);
- data: ``A`` add-logged (``uint8 multi_id, uint16 msg_id, name``), then ``D`` data
  (``uint16 msg_id`` + the packed struct, whose first field is ``uint64_t timestamp`` [us]) and
  ``L`` logged strings (``uint8 level, uint64 timestamp, text``), in time order.

Every message has a 3-byte header ``uint16 msg_size, uint8 msg_type`` (size excludes it).

Topics written:

- ``flightstack_log``: every numeric CSV column under its own name as ``float`` (NaN for an empty
  field), ``t_s`` (mission time) as ``double``, and ``mode`` as ``uint8`` (index into MODES,
  listed in the info message ``flightstack_modes``; 255 for an unknown mode);
- PX4-named topics with the subset of PX4 fields we have, so PX4 tools find the usual plots:
  ``vehicle_local_position`` (x, y, z, vx, vy, vz, heading: the estimate),
  ``vehicle_local_position_setpoint`` (x, y, z, yaw, and vx, vy, vz when logged),
  ``vehicle_attitude`` (``q[4]``, Hamilton [w, x, y, z], NED from FRD, from roll/pitch/yaw), and
  with truth ``vehicle_local_position_groundtruth`` and ``vehicle_attitude_groundtruth``.

Events (``LOG.events.csv``) become logged strings ``"event: detail"`` (failsafes and
emergencies at WARNING level, the rest INFO); ``mode`` changes and ``phase`` changes too.
ULog timestamps are microseconds from the earliest time in the log (row or event):
``timestamp_us = round((t_s - t0_s) * 1e6)``, with ``t0_s`` in the info message
``flightstack_t0_s``. Numeric leaves of the meta's ``parameters`` become ULog parameters named
by their dotted path.
"""

from __future__ import annotations

import csv
import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from flightstack.core.errors import ConfigError
from flightstack.core.rotation import euler_to_quat
from flightstack.log.columns import MODES, STRING_COLUMNS
from flightstack.log.writer import events_path, meta_path

ULOG_MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
ULOG_VERSION = 1
MAIN_TOPIC = "flightstack_log"
UNKNOWN_MODE = 255
LEVEL_WARNING = ord("4")
LEVEL_INFO = ord("6")
_WARNING_EVENTS = frozenset({"failsafe", "fault_on"})
MAX_MSG_SIZE = 0xFFFF  # msg_size is a uint16

_MODE_INDEX = {m: i for i, m in enumerate(MODES)}


def _msg(msg_type: str, payload: bytes) -> bytes:
    if len(payload) > MAX_MSG_SIZE:
        raise ValueError(f"ULog message {msg_type!r} too long ({len(payload)} bytes)")
    return struct.pack("<HB", len(payload), ord(msg_type)) + payload


def _info(key_type: str, key: str, value: bytes) -> bytes:
    type_key = f"{key_type} {key}".encode()
    return _msg("I", struct.pack("<B", len(type_key)) + type_key + value)


def _info_str(key: str, value: str) -> bytes:
    raw = value.encode("utf-8")[: MAX_MSG_SIZE - 300]
    return _info(f"char[{len(raw)}]", key, raw)


def _param(name: str, value: float | int) -> bytes | None:
    if isinstance(value, bool) or (isinstance(value, int) and -(2**31) <= value < 2**31):
        type_key = f"int32_t {name}".encode()
        raw = struct.pack("<i", int(value))
    else:
        type_key = f"float {name}".encode()
        raw = struct.pack("<f", float(value))
    if len(type_key) > 255:
        return None
    return _msg("P", struct.pack("<B", len(type_key)) + type_key + raw)


def _flat_numeric(obj: Any, prefix: str = "") -> Iterator[tuple[str, float | int]]:
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flat_numeric(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _flat_numeric(v, f"{prefix}[{i}]")
    elif isinstance(obj, bool | int | float) and prefix:
        if isinstance(obj, float) and not math.isfinite(obj):
            return
        yield prefix, obj


class _Topic:
    """One ULog message format: name, packed struct (after the timestamp) and field list."""

    __slots__ = ("name", "msg_id", "fmt", "fields", "struct")

    def __init__(self, name: str, msg_id: int, fields: list[tuple[str, str]]) -> None:
        self.name = name
        self.msg_id = msg_id
        self.fields = fields  # (ulog type, name) after "uint64_t timestamp"
        codes = {"float": "f", "double": "d", "uint8_t": "B", "float[4]": "4f"}
        self.struct = struct.Struct("<HQ" + "".join(codes[t] for t, _ in fields))

    def format_message(self) -> bytes:
        body = "".join(f"{t} {n};" for t, n in [("uint64_t", "timestamp"), *self.fields])
        return _msg("F", f"{self.name}:{body}".encode())

    def add_logged(self) -> bytes:
        return _msg("A", struct.pack("<BH", 0, self.msg_id) + self.name.encode())

    def data(self, timestamp_us: int, values: list[float | int]) -> bytes:
        payload = self.struct.pack(self.msg_id, timestamp_us, *values)
        return struct.pack("<HB", len(payload), ord("D")) + payload


def _num(text: str) -> float:
    if text == "":
        return math.nan
    return float(text)


def _read_events(path: Path) -> list[tuple[float, str, str]]:
    if not path.is_file():
        return []
    out: list[tuple[float, str, str]] = []
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != ["t_s", "event", "detail"]:
            raise ConfigError("events file header is not 't_s,event,detail'", where=str(path))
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
            if math.isfinite(t):
                out.append((t, row[1], row[2]))
    out.sort(key=lambda e: e[0])
    return out


def csv_to_ulog(csv_path: str | Path, ulg_path: str | Path) -> Path:
    """Convert a flightstack CSV log (and its events/meta sidecars, if present) to ULog.

    Parameters
    ----------
    csv_path : str | Path
        the CSV flight log
    ulg_path : str | Path
        ULog file to write (parent directories are created)

    Returns
    -------
    Path
        ``ulg_path``

    Raises
    ------
    ConfigError
        the CSV is missing, empty, or has no ``t_s`` column or a non-numeric cell
    """
    src = Path(csv_path)
    dst = Path(ulg_path)
    if not src.is_file():
        raise ConfigError("log file not found", where=str(src))
    with open(src, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if not header:
            raise ConfigError("empty log (no header)", where=str(src))
        rows = [r for r in reader if r]
    if "t_s" not in header:
        raise ConfigError("missing column t_s", where=str(src))
    col = {name: i for i, name in enumerate(header)}
    n_fields = len(header)
    if rows and len(rows[-1]) != n_fields:
        rows.pop()  # a partial last line from a crash mid-write
    events = _read_events(events_path(src))
    meta: dict[str, Any] = {}
    mp = meta_path(src)
    if mp.is_file():
        try:
            meta = json.loads(mp.read_text(encoding="utf-8"))
        except (ValueError, OSError) as exc:
            raise ConfigError(f"malformed meta file: {exc}", where=str(mp)) from None

    numeric = [n for n in header if n != "t_s" and n not in STRING_COLUMNS]
    topics: list[_Topic] = []
    main = _Topic(
        MAIN_TOPIC,
        0,
        [
            ("double", "t_s"),
            *[("float", n) for n in numeric],
            *([("uint8_t", "mode")] if "mode" in col else []),
        ],
    )
    topics.append(main)

    def have(*names: str) -> bool:
        return all(n in col for n in names)

    px4: list[tuple[_Topic, Any]] = []

    def idx(*names: str) -> list[int]:
        return [col[n] for n in names]

    if have("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "yaw_rad"):
        ii = idx("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "yaw_rad")
        t = _Topic(
            "vehicle_local_position",
            len(topics),
            [("float", n) for n in ("x", "y", "z", "vx", "vy", "vz", "heading")],
        )
        topics.append(t)
        px4.append((t, lambda r, ii=ii: [_num(r[i]) for i in ii]))
    if have("x_ref_m", "y_ref_m", "z_ref_m", "yaw_ref_rad"):
        names = ["x_ref_m", "y_ref_m", "z_ref_m", "yaw_ref_rad"]
        fields = ["x", "y", "z", "yaw"]
        if have("vx_ref_m_s", "vy_ref_m_s", "vz_ref_m_s"):
            names += ["vx_ref_m_s", "vy_ref_m_s", "vz_ref_m_s"]
            fields += ["vx", "vy", "vz"]
        ii = idx(*names)
        t = _Topic("vehicle_local_position_setpoint", len(topics), [("float", n) for n in fields])
        topics.append(t)
        px4.append((t, lambda r, ii=ii: [_num(r[i]) for i in ii]))

    def q_of(r: list[str], ii: list[int]) -> list[float]:
        return list(euler_to_quat(_num(r[ii[0]]), _num(r[ii[1]]), _num(r[ii[2]])))

    if have("roll_rad", "pitch_rad", "yaw_rad"):
        ii = idx("roll_rad", "pitch_rad", "yaw_rad")
        t = _Topic("vehicle_attitude", len(topics), [("float[4]", "q")])
        topics.append(t)
        px4.append((t, lambda r, ii=ii: q_of(r, ii)))
    if have("x_true_m", "y_true_m", "z_true_m", "vx_true_m_s", "vy_true_m_s", "vz_true_m_s", "yaw_true_rad"):
        ii = idx(
            "x_true_m", "y_true_m", "z_true_m", "vx_true_m_s", "vy_true_m_s", "vz_true_m_s", "yaw_true_rad"
        )
        t = _Topic(
            "vehicle_local_position_groundtruth",
            len(topics),
            [("float", n) for n in ("x", "y", "z", "vx", "vy", "vz", "heading")],
        )
        topics.append(t)
        px4.append((t, lambda r, ii=ii: [_num(r[i]) for i in ii]))
    if have("roll_true_rad", "pitch_true_rad", "yaw_true_rad"):
        ii = idx("roll_true_rad", "pitch_true_rad", "yaw_true_rad")
        t = _Topic("vehicle_attitude_groundtruth", len(topics), [("float[4]", "q")])
        topics.append(t)
        px4.append((t, lambda r, ii=ii: q_of(r, ii)))

    # Parse every row first so that a bad cell fails before the output file is touched.
    i_t = col["t_s"]
    i_mode = col.get("mode")
    i_phase = col.get("phase")
    num_idx = [col[n] for n in numeric]
    parsed: list[tuple[float, list[float | int], list[str]]] = []
    for lineno, r in enumerate(rows, start=2):
        if len(r) != n_fields:
            raise ConfigError(f"line {lineno}: expected {n_fields} fields, got {len(r)}", where=str(src))
        try:
            t_s = _num(r[i_t])
            vals: list[float | int] = [t_s, *[_num(r[i]) for i in num_idx]]
        except ValueError:
            bad = next(
                n for n, i in zip(["t_s", *numeric], [i_t, *num_idx], strict=True) if not _is_num(r[i])
            )
            raise ConfigError(
                f"line {lineno}: column {bad!r} is not a number: {r[col[bad]]!r}", where=str(src)
            ) from None
        if not math.isfinite(t_s):
            continue
        if i_mode is not None:
            vals.append(_MODE_INDEX.get(r[i_mode], UNKNOWN_MODE))
        parsed.append((t_s, vals, r))

    times = [p[0] for p in parsed] + [e[0] for e in events]
    t0_s = min(times) if times else 0.0

    def us(t_s: float) -> int:
        return max(0, round((t_s - t0_s) * 1e6))

    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "wb") as out:
        _write_definitions(out, topics, meta, t0_s)
        for t in topics:
            out.write(t.add_logged())
        ev = 0
        # The runtime's own "mode" events carry the reason; only derive them when it wrote none.
        derive_modes = i_mode is not None and not any(e[1] == "mode" for e in events)
        mode_col = i_mode if i_mode is not None else 0
        last_mode: str | None = None
        last_phase: str | None = None
        for t_s, vals, r in parsed:
            ts = us(t_s)
            while ev < len(events) and events[ev][0] <= t_s:
                _write_event(out, us(events[ev][0]), events[ev][1], events[ev][2])
                ev += 1
            if derive_modes and r[mode_col] != last_mode:
                last_mode = r[mode_col]
                _write_log(out, LEVEL_INFO, ts, f"mode: {last_mode}")
            if i_phase is not None and r[i_phase] != last_phase:
                last_phase = r[i_phase]
                if last_phase:
                    _write_log(out, LEVEL_INFO, ts, f"phase: {last_phase}")
            out.write(main.data(ts, vals))
            for topic, fn in px4:
                out.write(topic.data(ts, fn(r)))
        for t_e, name, detail in events[ev:]:
            _write_event(out, us(t_e), name, detail)
    return dst


def _is_num(text: str) -> bool:
    try:
        _num(text)
    except ValueError:
        return False
    return True


def _write_definitions(out: BinaryIO, topics: list[_Topic], meta: dict[str, Any], t0_s: float) -> None:
    out.write(ULOG_MAGIC + struct.pack("<BQ", ULOG_VERSION, 0))
    out.write(_msg("B", bytes(8) + bytes(8) + struct.pack("<QQQ", 0, 0, 0)))
    out.write(_info_str("sys_name", "flightstack"))
    out.write(_info_str("ver_sw", str(meta.get("git_commit") or "unknown")))
    out.write(_info_str("ver_sw_release_str", str(meta.get("software_version") or "unknown")))
    out.write(_info_str("ver_hw", str(meta.get("backend") or "unknown")))
    out.write(_info_str("flightstack_modes", ",".join(MODES)))
    out.write(_info("double", "flightstack_t0_s", struct.pack("<d", t0_s)))
    for key in ("seed", "mission_sha256", "mission_file", "created_utc"):
        if meta.get(key) is not None:
            out.write(_info_str(f"flightstack_{key}", str(meta[key])))
    params = meta.get("parameters")
    if isinstance(params, dict):
        for name, value in _flat_numeric(params):
            msg = _param(name, value)
            if msg is not None:
                out.write(msg)
    for t in topics:
        out.write(t.format_message())


def _write_log(out: BinaryIO, level: int, timestamp_us: int, text: str) -> None:
    raw = text.encode("utf-8")[: MAX_MSG_SIZE - 9]
    out.write(_msg("L", struct.pack("<BQ", level, timestamp_us) + raw))


def _write_event(out: BinaryIO, timestamp_us: int, event: str, detail: str) -> None:
    level = LEVEL_WARNING if event in _WARNING_EVENTS or "emergency" in detail else LEVEL_INFO
    _write_log(out, level, timestamp_us, f"{event}: {detail}" if detail else event)
