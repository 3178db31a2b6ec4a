"""FlightLog: columns, round-trip formatting, flushing, crash durability, sidecars."""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import hashlib
import json
import math
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import flightstack
from flightstack.log.columns import EXTRA_COLUMNS, REQUIRED_COLUMNS, TRUTH_COLUMNS, log_columns
from flightstack.log.writer import FlightLog, events_path, meta_path, sha256_file

# The contract (issue 5, docs/contracts.md#flight-log), spelled out independently of the module.
CONTRACT_REQUIRED = (
    "t_s, mode, x_ref_m, y_ref_m, z_ref_m, yaw_ref_rad, x_m, y_m, z_m, vx_m_s, vy_m_s, vz_m_s, "
    "roll_rad, pitch_rad, yaw_rad, roll_ref_rad, pitch_ref_rad, thrust_n, tau_roll_nm, tau_pitch_nm, "
    "tau_yaw_nm, ude_x_m_s2, ude_y_m_s2, ude_z_m_s2, ude_roll_rad_s2, ude_pitch_rad_s2, "
    "ude_yaw_rad_s2, flow_quality, range_m"
).split(", ")
CONTRACT_TRUTH = (
    "x_true_m, y_true_m, z_true_m, vx_true_m_s, vy_true_m_s, vz_true_m_s, roll_true_rad, "
    "pitch_true_rad, yaw_true_rad"
).split(", ")


def read_rows(path: Path) -> list[list[str]]:
    """An independent reader: what another process sees in the file right now."""
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.reader(f))


def row_for(log: FlightLog, t_s: float, fill: float = 0.5) -> list[float | str | None]:
    row: list[float | str | None] = [fill] * len(log.columns)
    row[0] = t_s
    row[log.index("mode")] = "mission"
    if "phase" in log.columns:
        row[log.index("phase")] = "hover"
    return row


def test_required_and_truth_columns_match_the_contract_in_order() -> None:
    assert list(REQUIRED_COLUMNS) == CONTRACT_REQUIRED
    assert list(TRUTH_COLUMNS) == CONTRACT_TRUTH
    assert log_columns(truth=True, extra=True) == REQUIRED_COLUMNS + TRUTH_COLUMNS + EXTRA_COLUMNS
    assert log_columns(truth=False, extra=False) == REQUIRED_COLUMNS
    assert len(set(log_columns(truth=True))) == len(log_columns(truth=True))


@pytest.mark.parametrize(("truth", "extra"), [(True, True), (False, True), (False, False), (True, False)])
def test_header_line_is_the_column_list(tmp_path: Path, truth: bool, extra: bool) -> None:
    with FlightLog(tmp_path / "a" / "b" / "log.csv", truth=truth, extra=extra) as log:
        assert log.columns == log_columns(truth=truth, extra=extra)
    assert read_rows(tmp_path / "a" / "b" / "log.csv")[0] == list(log.columns)


def test_floats_round_trip_exactly_and_cells_are_formatted(tmp_path: Path) -> None:
    # given random doubles over many magnitudes, including awkward ones
    rng = np.random.default_rng(1)
    path = tmp_path / "log.csv"
    log = FlightLog(path, truth=False, extra=True)
    n = len(log.columns)
    specials = [0.1, 1e-300, -2.5e300, 1 / 3, -0.0, 5e-324, 123456789.123456789]
    written: list[list[object]] = []
    for i in range(200):
        row: list[object] = list(rng.normal(size=n) * 10.0 ** rng.integers(-12, 12, size=n))
        row[0] = i * 0.01
        row[1] = "mission"
        row[2] = specials[i % len(specials)]
        row[log.index("phase")] = 'circle, "lap 2"'  # needs CSV quoting
        row[log.index("est_healthy")] = i % 2 == 0
        row[log.index("flow_quality")] = 255
        row[log.index("battery_v")] = None
        row[log.index("rate_x_rad_s")] = np.float64(0.25)  # numpy scalar: plain number text
        written.append(row)
        log.write_row(row)  # type: ignore[arg-type]
    log.close()
    # when read back by the csv module
    rows = read_rows(path)[1:]
    assert len(rows) == 200
    for got, want in zip(rows, written, strict=True):
        for cell, value in zip(got, want, strict=True):
            if value is None:
                assert cell == ""
            elif isinstance(value, bool):
                assert cell == ("1" if value else "0")
            elif isinstance(value, str):
                assert cell == value
            elif isinstance(value, int):
                assert cell == str(value)
            else:
                # then every float is the identical double (round-trip precision)
                assert float(cell) == float(value)  # type: ignore[arg-type]
                assert math.copysign(1.0, float(cell)) == math.copysign(1.0, float(value))  # type: ignore[arg-type]
    assert "np.float64" not in path.read_text()


def test_wrong_row_length_and_use_after_close_raise(tmp_path: Path) -> None:
    log = FlightLog(tmp_path / "log.csv", truth=False)
    with pytest.raises(ValueError, match="values for"):
        log.write_row([0.0, "mission"])
    log.close()
    log.close()  # idempotent
    assert log.closed
    with pytest.raises(ValueError, match="closed"):
        log.write_row(row_for(log, 0.0))
    with pytest.raises(ValueError, match="closed"):
        log.event(0.0, "mode", "land")


def test_rows_reach_the_file_after_one_second_of_flight_time(tmp_path: Path) -> None:
    # given a log at 100 Hz
    path = tmp_path / "log.csv"
    log = FlightLog(path, truth=True)
    # when 100 rows (0.00 .. 0.99 s) are written
    for i in range(100):
        log.write_row(row_for(log, i / 100))
    # then they are still buffered: an independent reader sees only the header
    assert len(read_rows(path)) == 1
    assert log.pending_rows == 100
    # when the flight clock reaches 1.0 s after the first flush point
    log.write_row(row_for(log, 1.0))
    # then every row is visible to an independent reader
    rows = read_rows(path)
    assert len(rows) == 1 + 101
    assert float(rows[-1][0]) == 1.0
    assert log.pending_rows == 0
    log.close()


def test_maybe_flush_bounds_loss_in_wall_time_when_flight_time_stalls(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    log = FlightLog(path, truth=False)
    for _ in range(10):  # t_s stuck (e.g. a paused lockstep clock)
        log.write_row(row_for(log, 5.0))
    assert log.maybe_flush(100.0) is False  # first call sets the baseline
    assert log.maybe_flush(100.5) is False
    assert len(read_rows(path)) == 1
    assert log.maybe_flush(101.0) is True
    assert len(read_rows(path)) == 11
    log.close()


def test_max_pending_rows_forces_a_flush(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    log = FlightLog(path, truth=False, max_pending_rows=5)
    for _ in range(4):
        log.write_row(row_for(log, 0.0))
    assert len(read_rows(path)) == 1
    log.write_row(row_for(log, 0.0))
    assert len(read_rows(path)) == 6
    log.close()


def test_a_crashed_process_loses_at_most_one_second(tmp_path: Path) -> None:
    # given a real process that logs 2.55 s of flight at 100 Hz and dies without closing
    path = tmp_path / "crash.csv"
    script = textwrap.dedent(f"""
        import os
        from flightstack.log.writer import FlightLog
        log = FlightLog({str(path)!r}, truth=False)
        log.event(0.5, "disturbance_on", "d point=pitch_ref")
        for i in range(256):
            row = [0.25] * len(log.columns)
            row[0] = i / 100
            row[1] = "mission"
            row[log.index("phase")] = "hover"
            log.write_row(row)
        os._exit(3)
    """)
    proc = subprocess.run([sys.executable, "-c", script], timeout=60, capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    # then the rows on disk reach within 1 s of the last row written (2.55 s)
    rows = read_rows(path)[1:]
    assert rows, "no rows survived"
    last_t = float(rows[-1][0])
    assert 2.55 - last_t <= 1.0
    assert [float(r[0]) for r in rows] == [i / 100 for i in range(len(rows))]
    # and the event written before the crash is there
    assert read_rows(events_path(path))[1] == ["0.5", "disturbance_on", "d point=pitch_ref"]


def test_events_sidecar_exists_and_each_event_is_visible_at_once(tmp_path: Path) -> None:
    path = tmp_path / "runs" / "x.csv"
    log = FlightLog(path, truth=False)
    ev = tmp_path / "runs" / "x.csv.events.csv"
    assert log.events_path == ev == events_path(path)
    assert read_rows(ev) == [["t_s", "event", "detail"]]
    log.event(12.5, "failsafe", "flow_lost action=hold, then land")
    assert read_rows(ev)[1] == ["12.5", "failsafe", "flow_lost action=hold, then land"]
    log.close()


@dataclasses.dataclass(frozen=True)
class _Gains:
    lambda_: float
    t_s: float
    end_s: float = math.inf


def _git_head() -> str | None:
    if shutil.which("git") is None:
        return None
    pkg = Path(flightstack.__file__).resolve().parent
    out = subprocess.run(["git", "-C", str(pkg), "rev-parse", "HEAD"], capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else None


def test_meta_sidecar_has_version_commit_time_and_caller_parameters(tmp_path: Path) -> None:
    mission = tmp_path / "m.yaml"
    mission.write_bytes(b"name: hover\n")
    path = tmp_path / "x.csv"
    log = FlightLog(path, truth=True)
    mp = tmp_path / "x.csv.meta.json"
    assert log.meta_path == mp == meta_path(path)
    assert json.loads(mp.read_text())["software_version"] == flightstack.__version__  # exists at open
    log.write_meta(
        {
            "backend": "sim",
            "seed": 42,
            "mission_file": mission,
            "mission_sha256": sha256_file(mission),
            "parameters": {"ude_x": _Gains(lambda_=1.0, t_s=0.013), "rates_hz": (500, 100)},
        }
    )
    meta = json.loads(mp.read_text())
    assert meta["software_version"] == flightstack.__version__
    assert meta["git_commit"] == _git_head()
    assert dt.datetime.fromisoformat(meta["created_utc"]).tzinfo is not None
    assert meta["backend"] == "sim" and meta["seed"] == 42
    assert meta["mission_file"] == str(mission)
    assert meta["mission_sha256"] == hashlib.sha256(b"name: hover\n").hexdigest()
    assert meta["parameters"] == {
        "ude_x": {"lambda_": 1.0, "t_s": 0.013, "end_s": "inf"},
        "rates_hz": [500, 100],
    }
    assert meta["log"]["columns"] == list(log.columns)
    for i in range(3):
        log.write_row(row_for(log, i * 0.01))
    log.close()
    meta = json.loads(mp.read_text())
    assert meta["log"]["rows"] == 3 and meta["log"]["last_t_s"] == 0.02
    assert meta["seed"] == 42  # caller's meta kept at close


def test_a_full_disk_is_counted_not_raised_and_leaves_only_whole_rows(tmp_path: Path) -> None:
    # given a real process whose file-size limit (RLIMIT_FSIZE) stands in for a full disk
    path = tmp_path / "full.csv"
    limit = 150_000  # about 2.5 flushes of 100 rows
    script = textwrap.dedent(f"""
        import json, resource, signal
        from flightstack.log.writer import FlightLog
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get EFBIG instead of being killed
        log = FlightLog({str(path)!r}, truth=False)
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        for i in range(1000):  # 10 s at 100 Hz, far more than the limit allows
            row = [0.123456789] * len(log.columns)
            row[0] = i / 100
            row[1] = "mission"
            row[log.index("phase")] = "hover"
            log.write_row(row)
        log.close()
        print(json.dumps({{"errors": log.write_errors, "dropped": log.dropped_rows,
                          "rows": log.rows_written}}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], timeout=60, capture_output=True, text=True)
    # then nothing raised, the failures are counted
    assert proc.returncode == 0, proc.stderr
    stats = json.loads(proc.stdout)
    assert stats["rows"] == 1000
    assert stats["errors"] >= 1 and 0 < stats["dropped"] < 1000
    # and the file holds whole rows only (a failed flush was truncated away), within the limit
    rows = read_rows(path)
    assert path.stat().st_size <= limit
    assert all(len(r) == len(rows[0]) for r in rows)
    kept = len(rows) - 1
    assert kept + stats["dropped"] == 1000
    assert [float(r[0]) for r in rows[1:]] == [i / 100 for i in range(kept)]


def test_write_mapping_fills_missing_columns_with_empty_fields(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    with FlightLog(path, truth=False, extra=False) as log:
        log.write_mapping({"t_s": 0.0, "mode": "armed", "x_m": 1.5})
        with pytest.raises(KeyError):
            log.write_mapping({"t_s": 0.0, "nonexistent_m": 1.0})
    rows = read_rows(path)
    got = dict(zip(rows[0], rows[1], strict=True))
    assert got["x_m"] == "1.5" and got["mode"] == "armed" and got["y_m"] == ""
