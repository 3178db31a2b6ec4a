"""Logs never lost (issue 19 item 4, issue 20 item 3): one directory per flight created
exclusively, an existing log moved aside rather than overwritten, retention by count and size that
touches only flight directories, the listing ``flightstack logs`` prints, and a log directory that
cannot be written reported in one line with exit 2 before any vehicle is contacted."""

from __future__ import annotations

import datetime as dt
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.log.writer import (
    FlightLog,
    apply_retention,
    create_flight_dir,
    flight_dirs,
    flight_log_path,
    keep_previous,
    list_flights,
)

ROOT = Path(__file__).resolve().parents[3]
T0 = dt.datetime(2025, 3, 4, 5, 6, 7, tzinfo=dt.UTC)


def _write_log(path: Path, rows: int = 3) -> None:
    with FlightLog(path, truth=False, extra=False) as log:
        for k in range(rows):
            log.write_mapping({"t_s": 0.01 * k, "mode": "mission"})


def test_flight_dirs_are_exclusive_and_named_by_utc_time_and_mission(tmp_path: Path) -> None:
    a = create_flight_dir(tmp_path, "case2 hover/../x", T0)
    b = create_flight_dir(tmp_path, "case2 hover/../x", T0)
    assert a.name == "20250304T050607Z-case2_hover____x" and b.name == a.name + "-2"
    assert flight_dirs(tmp_path) == [a, b]


def test_an_existing_log_is_moved_aside_never_overwritten(tmp_path: Path) -> None:
    p = tmp_path / "x.csv"
    _write_log(p, rows=5)
    first = p.read_text()
    _write_log(p, rows=2)  # FlightLog keeps the previous set as x~1.csv
    kept = tmp_path / "x~1.csv"
    assert kept.read_text() == first
    assert (tmp_path / "x~1.csv.events.csv").exists() and (tmp_path / "x~1.csv.meta.json").exists()
    assert len(p.read_text().splitlines()) == 3
    assert keep_previous(tmp_path / "nothing.csv") is None


def test_retention_by_count_and_size_keeps_the_protected_and_foreign_dirs(tmp_path: Path) -> None:
    dirs = [create_flight_dir(tmp_path, "m", T0 + dt.timedelta(minutes=k)) for k in range(6)]
    for d in dirs:
        _write_log(flight_log_path(d), rows=50)
    (tmp_path / "notes").mkdir()  # not a flight directory: never touched
    removed = apply_retention(tmp_path, keep_flights=4, max_total_b=None)
    assert removed == dirs[:2]
    size_one = sum(q.stat().st_size for q in dirs[5].iterdir())
    removed = apply_retention(tmp_path, keep_flights=100, max_total_b=int(2.5 * size_one), protect=dirs[2])
    assert dirs[2].exists() and dirs[5].exists() and not dirs[3].exists()
    assert (tmp_path / "notes").is_dir()


def test_list_flights_newest_first_with_rows(tmp_path: Path) -> None:
    for k in range(3):
        _write_log(flight_log_path(create_flight_dir(tmp_path, f"m{k}", T0 + dt.timedelta(hours=k))), rows=k + 1)
    got = list_flights(tmp_path, last=2)
    assert [(e.mission, e.rows) for e in got] == [("m2", 3), ("m1", 2)]
    assert got[0].started_utc == "2025-03-04T07:06:07+00:00" and got[0].size_b > 0


def test_unwritable_log_dir_is_a_config_error_naming_the_path(tmp_path: Path) -> None:
    f = tmp_path / "plain-file"
    f.write_text("")
    with pytest.raises(ConfigError, match="plain-file"):
        FlightLog(f / "x.csv", truth=False)
    with pytest.raises(ConfigError, match="cannot write the flight log"):
        create_flight_dir("/sys/flightstack-cannot-write", "m")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("log", ["/sys/flightstack-ro/flight.csv", "FILE/flight.csv"])
def test_run_with_an_unwritable_log_exits_2_in_one_line_before_contacting_the_vehicle(
    tmp_path: Path, log: str
) -> None:
    """Against a PX4 URL with no vehicle: the log error comes first (exit 2 at once), so nothing
    was connected, let alone armed (otherwise: exit 3 after the 15 s connect timeout)."""
    if log.startswith("FILE"):
        (tmp_path / "f").write_text("")
        log = str(tmp_path / "f" / "flight.csv")
    port = _free_udp_port()
    out = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "run", str(ROOT / "missions/default.yaml"), "--backend",
         f"px4:udpin://127.0.0.1:{port}", "--log", log],
        capture_output=True, text=True, timeout=10.0, cwd=ROOT,
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot write the flight log" in lines[0], out.stderr
    assert str(Path(log).parent) in lines[0] or log in lines[0]
    assert "Traceback" not in out.stderr


def test_meta_has_no_outcome_until_the_caller_writes_it(tmp_path: Path) -> None:
    p = flight_log_path(create_flight_dir(tmp_path, "m", T0))
    _write_log(p)
    assert "outcome" not in json.loads(p.with_name(p.name + ".meta.json").read_text())
