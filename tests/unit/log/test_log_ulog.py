"""ULog export, checked by reading it back with pyulog (the reader Flight Review uses)."""

from __future__ import annotations

import csv
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from flightstack.core.errors import ConfigError
from flightstack.log.columns import MODES, STRING_COLUMNS
from flightstack.log.ulog import csv_to_ulog
from flightstack.log.writer import FlightLog

N_ROWS = 300


def _write_log(path: Path, ulg: Path | None) -> FlightLog:
    rng = np.random.default_rng(3)
    log = FlightLog(path, truth=True, ulog_path=ulg)
    log.write_meta(
        {"backend": "sim", "seed": 5, "parameters": {"ude_x": {"T_s": 0.013, "k": 1}, "name": "x"}}
    )
    log.event(-0.5, "mode", "armed reason=pilot")
    log.event(0.7, "disturbance_on", "d1 point=pitch_ref kind=step axis=x")
    log.event(1.9, "failsafe", "flow_lost action=hold")
    modes = ["armed"] * 50 + ["mission"] * 200 + ["weird"] * 50  # "weird" is not a valid mode
    for i in range(N_ROWS):
        t = -0.5 + i * 0.01
        row: list[float | str | None] = list(rng.normal(size=len(log.columns)) * 0.3)
        row[0] = t
        row[log.index("mode")] = modes[i]
        row[log.index("phase")] = "hover" if i > 100 else "climb"
        row[log.index("roll_rad")] = 0.3 * math.sin(t)
        row[log.index("pitch_rad")] = -0.2 * math.cos(t)
        row[log.index("yaw_rad")] = 2.5 * math.sin(0.5 * t)
        if i % 7 == 0:
            row[log.index("tau_yaw_nm")] = None
        log.write_row(row)
    log.close()
    return log


@pytest.fixture
def written(tmp_path: Path) -> tuple[Path, Path]:
    csv_path = tmp_path / "runs" / "f.csv"
    ulg = tmp_path / "runs" / "f.ulg"
    _write_log(csv_path, ulg)
    return csv_path, ulg


def _csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_header_bytes_follow_the_spec(written: tuple[Path, Path]) -> None:
    _, ulg = written
    head = ulg.read_bytes()[:19]
    assert head[:7] == bytes([0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35])
    assert head[7] == 1  # version
    size, msg_type = struct.unpack("<HB", head[16:19])
    assert chr(msg_type) == "B" and size == 40  # flag bits first: 8 + 8 + 3 * 8 bytes


def test_pyulog_reads_every_value_of_the_csv(written: tuple[Path, Path]) -> None:
    csv_path, ulg = written
    header, rows = _csv(csv_path)
    u = ULog(str(ulg))
    assert not u.file_corruption
    assert u.msg_info_dict["sys_name"] == "flightstack"
    assert u.msg_info_dict["ver_hw"] == "sim"
    d = u.get_dataset("flightstack_log").data
    assert len(d["timestamp"]) == N_ROWS
    t = np.array([float(r[0]) for r in rows])
    # t_s is a double: exact; timestamps are microseconds from the earliest time (-0.5 s)
    assert np.array_equal(d["t_s"], t)
    assert np.array_equal(d["timestamp"], np.array([round((x - -0.5) * 1e6) for x in t], dtype=np.uint64))
    assert u.msg_info_dict["flightstack_t0_s"] == -0.5
    # every numeric column as float32, NaN where the CSV cell is empty
    for j, name in enumerate(header):
        if name in STRING_COLUMNS or name == "t_s":
            continue
        want = np.array([np.float32(float(r[j])) if r[j] else np.nan for r in rows], dtype=np.float32)
        assert d[name].dtype == np.float32
        assert np.array_equal(d[name], want, equal_nan=True), name
    assert np.isnan(d["tau_yaw_nm"][0]) and not np.isnan(d["tau_yaw_nm"][1])
    # mode as an index into the advertised list; an unknown mode is 255
    modes = u.msg_info_dict["flightstack_modes"].split(",")
    assert modes == list(MODES)
    i_mode = header.index("mode")
    want_mode = [modes.index(r[i_mode]) if r[i_mode] in modes else 255 for r in rows]
    assert d["mode"].tolist() == want_mode


def test_px4_topics_carry_position_setpoint_and_attitude(written: tuple[Path, Path]) -> None:
    csv_path, ulg = written
    header, rows = _csv(csv_path)
    col = {n: i for i, n in enumerate(header)}
    u = ULog(str(ulg))
    names = {d.name for d in u.data_list}
    assert {
        "vehicle_local_position",
        "vehicle_local_position_setpoint",
        "vehicle_attitude",
        "vehicle_local_position_groundtruth",
        "vehicle_attitude_groundtruth",
    } <= names
    lp = u.get_dataset("vehicle_local_position").data
    for field, column in (("x", "x_m"), ("y", "y_m"), ("z", "z_m"), ("vx", "vx_m_s"), ("heading", "yaw_rad")):
        assert np.array_equal(lp[field], np.array([float(r[col[column]]) for r in rows], dtype=np.float32))
    sp = u.get_dataset("vehicle_local_position_setpoint").data
    assert np.array_equal(sp["z"], np.array([float(r[col["z_ref_m"]]) for r in rows], dtype=np.float32))
    # q back to Euler ZYX with the textbook formulas
    att = u.get_dataset("vehicle_attitude").data
    w, x, y, z = (att[f"q[{k}]"].astype(np.float64) for k in range(4))
    assert np.allclose(w * w + x * x + y * y + z * z, 1.0, atol=1e-6)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    for got, column in ((roll, "roll_rad"), (pitch, "pitch_rad"), (yaw, "yaw_rad")):
        assert np.allclose(got, [float(r[col[column]]) for r in rows], atol=1e-6)


def test_events_and_parameters_are_in_the_ulog(written: tuple[Path, Path]) -> None:
    _, ulg = written
    u = ULog(str(ulg))
    msgs = [(m.timestamp, m.message, m.log_level_str()) for m in u.logged_messages]
    assert (1_200_000, "disturbance_on: d1 point=pitch_ref kind=step axis=x", "INFO") in msgs
    assert (2_400_000, "failsafe: flow_lost action=hold", "WARNING") in msgs
    assert (0, "mode: armed reason=pilot", "INFO") in msgs
    assert any(m == "phase: hover" for _, m, _ in msgs)
    assert [ts for ts, _, _ in msgs] == sorted(ts for ts, _, _ in msgs)
    assert u.initial_parameters["ude_x.k"] == 1
    assert u.initial_parameters["ude_x.T_s"] == pytest.approx(0.013, rel=1e-7)
    assert "name" not in u.initial_parameters  # text is not a parameter


def test_conversion_alone_matches_the_flightlog_copy(written: tuple[Path, Path], tmp_path: Path) -> None:
    csv_path, ulg = written
    again = csv_to_ulog(csv_path, tmp_path / "other" / "again.ulg")
    assert again.read_bytes() == ulg.read_bytes()


def test_conversion_errors_are_one_line_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="log file not found"):
        csv_to_ulog(tmp_path / "none.csv", tmp_path / "x.ulg")
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,mode,x_m\n0.0,mission,abc\n")
    with pytest.raises(ConfigError, match=r"line 2: column 'x_m' is not a number: 'abc'"):
        csv_to_ulog(bad, tmp_path / "bad.ulg")
    assert not (tmp_path / "bad.ulg").exists()
