"""``flightstack report``: JSON contract, table, output directory, exit codes and messages."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.report.cli import parse_window, report_main, write_report
from flightstack.report.metrics import load_log, summary

# docs/contracts.md#json-outputs: "report --json: at least ..."
CONTRACT_KEYS = {
    "rmse_m",
    "avme_m",
    "rmse_true_m",
    "avme_true_m",
    "rmse_deg",
    "avme_deg",
    "window_s",
    "disturbances",
}
DISTURBANCE_KEYS = {"name", "start_s", "end_s", "peak_m", "recovery_s"}


def test_json_is_exactly_one_object_with_the_contract_keys(
    synthetic_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert report_main(str(synthetic_log), None, None, True) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert out.endswith("\n") and out.count("\n") == 1
    obj = json.loads(out)
    assert isinstance(obj, dict)
    assert CONTRACT_KEYS <= set(obj)
    assert {"max_error_m", "max_error_true_m", "n_samples", "duration_s", "modes"} <= set(obj)
    for key in ("rmse_m", "avme_m", "rmse_true_m", "avme_true_m", "max_error_m"):
        assert set(obj[key]) == {"x", "y", "z"}
    for key in ("rmse_deg", "avme_deg"):
        assert set(obj[key]) == {"roll", "pitch", "yaw"}
    assert len(obj["window_s"]) == 2
    assert len(obj["disturbances"]) == 2
    for d in obj["disturbances"]:
        assert DISTURBANCE_KEYS <= set(d)
    assert obj == json.loads(json.dumps(summary(load_log(synthetic_log))))


def test_window_is_applied_and_reported(synthetic_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert report_main(str(synthetic_log), None, "20:30", True) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["window_s"] == [20.0, 30.0] and obj["n_samples"] == 1001 and obj["selection"] == "window"


def test_the_table_shows_table3_and_disturbances(
    synthetic_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert report_main(str(synthetic_log), None, None, False) == 0
    text = capsys.readouterr().out
    s = summary(load_log(synthetic_log))
    assert f"{s['rmse_m']['x']:.4f}" in text and f"{s['avme_m']['y']:.4f}" in text
    assert f"{s['rmse_true_m']['z']:.4f}" in text and f"{s['rmse_deg']['roll']:.3f}" in text
    assert "case3a_x" in text and f"{s['disturbances'][0]['peak_m']:.3f}" in text
    assert "truth vs reference" in text and "time per mode" in text


def test_out_writes_figures_and_summary(
    make_log: Callable[..., Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = make_log("a.csv")
    b = make_log("b.csv", seed=2, scale=0.3, truth=False)
    out = tmp_path / "report"
    assert report_main(str(a), str(out), None, True, compare=str(b)) == 0
    obj = json.loads(capsys.readouterr().out)  # still one JSON object with --out
    assert obj["compare"]["log"] == str(b) and obj["compare"]["rmse_true_m"] is None
    assert json.loads((out / "summary.json").read_text()) == obj
    for name in ("positions", "velocities", "attitude", "controls", "track", "ude", "compare"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_write_report_for_run_report(synthetic_log: Path, tmp_path: Path) -> None:
    result = write_report(synthetic_log, tmp_path / "r")
    assert result == json.loads((tmp_path / "r" / "summary.json").read_text())
    assert (tmp_path / "r" / "track.png").is_file()


def test_stdout_of_the_real_command_is_one_json_object(synthetic_log: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightstack.report.cli",
            str(synthetic_log),
            "--json",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert isinstance(json.loads(proc.stdout), dict) and proc.stdout.count("\n") == 1


@pytest.mark.parametrize(
    ("window", "message"),
    [
        ("x:y", "'x' is not a number"),
        ("5", "expected A:B"),
        ("1:2:3", "expected A:B"),
        ("10:5", "start must be before end"),
        ("nan:3", "not finite"),
        ("200:300", "no flight rows in window"),
    ],
)
def test_bad_window_exits_2_with_one_line(
    synthetic_log: Path, capsys: pytest.CaptureFixture[str], window: str, message: str
) -> None:
    assert report_main(str(synthetic_log), None, window, True) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and message in err and err.startswith("flightstack report: error:")


def test_missing_log_and_missing_columns_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.csv"
    assert report_main(str(missing), None, None, False) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(missing) in err and "log file not found" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,mode,x_m\n0.0,mission,1.0\n")
    assert report_main(str(bad), None, None, True) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "missing columns: x_ref_m, y_ref_m" in err


def test_unwritable_out_exits_2(
    synthetic_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert report_main(str(synthetic_log), str(blocker / "sub"), None, False) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write report" in err


def test_parse_window_sides() -> None:
    assert parse_window("10:40") == (10.0, 40.0)
    assert parse_window(" 20 : ") == (20.0, None)
    assert parse_window(":30") == (None, 30.0)
    assert parse_window(":") == (None, None)
    assert parse_window("-2.5:1e1") == (-2.5, 10.0)
    with pytest.raises(ConfigError):
        parse_window("inf:")
