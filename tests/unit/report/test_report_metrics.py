"""Report figures agree with an independent computation from the raw CSV columns to 1e-9.

The independent side uses only the csv module and plain Python math, following the written
definitions (docs/log-format.md "Report"), not flightstack's code.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.log.writer import FlightLog
from flightstack.report import metrics
from flightstack.report.metrics import load_log, summary

TOL = 1e-9
FLIGHT = {"takeoff", "mission", "hold", "land", "manual", "emergency"}
AXIS_OF_POINT = {
    "pitch_ref": "x",
    "tau_pitch": "x",
    "force_x": "x",
    "roll_ref": "y",
    "tau_roll": "y",
    "force_y": "y",
    "force_z": "z",
    "tau_yaw": "yaw",
}


# ------------------------------------------------------------------ the independent computation


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(cell: str) -> float:
    return float(cell) if cell != "" else math.nan


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def err(row: dict[str, str], axis: str, truth: bool = False) -> float:
    if axis in ("x", "y", "z"):
        return num(row[f"{axis}{'_true_m' if truth else '_m'}"]) - num(row[f"{axis}_ref_m"])
    if axis == "xy":
        return math.hypot(err(row, "x", truth), err(row, "y", truth))
    suffix = "_true_rad" if truth else "_rad"
    if axis == "yaw":
        return wrap(num(row["yaw" + suffix]) - num(row["yaw_ref_rad"]))
    return num(row[axis + suffix]) - num(row[f"{axis}_ref_rad"])


def stats(values: list[float]) -> tuple[float, float, float] | None:
    v = [e for e in values if not math.isnan(e)]
    if not v:
        return None
    rmse = math.sqrt(sum(e * e for e in v) / len(v))
    worst = max(v, key=abs)
    return rmse, abs(worst), worst


def selected(
    rows: list[dict[str, str]], window: tuple[float | None, float | None] | None
) -> list[dict[str, str]]:
    if window is None:
        return [r for r in rows if r["mode"] == "mission"]
    lo, hi = window
    return [
        r
        for r in rows
        if r["mode"] in FLIGHT
        and (lo is None or float(r["t_s"]) >= lo)
        and (hi is None or float(r["t_s"]) <= hi)
    ]


def ma_at(t: list[float], e: list[float], i: int) -> float:
    """Mean |e| over t_i - 1 < t_j <= t_i, by direct summation."""
    total, count, j = 0.0, 0, i
    while j >= 0 and t[j] > t[i] - 1.0:
        if not math.isnan(e[j]):
            total += abs(e[j])
            count += 1
        j -= 1
    return total / count if count else math.nan


def recovery(t: list[float], e: list[float], edge: float, until: float | None) -> float | None:
    exceeded = False
    for i in range(len(t)):
        if t[i] < edge or (until is not None and t[i] >= until):
            continue
        m = ma_at(t, e, i)
        assert math.isnan(m) or abs(m - 0.1) > 1e-12, "test data sits on the threshold"
        if m >= 0.1:
            exceeded = True
        elif exceeded and m < 0.1:
            return t[i] - edge
    return 0.0 if not exceeded else None


def independent_disturbances(rows: list[dict[str, str]], events: list[dict[str, str]]) -> list[dict]:
    pairs: list[tuple[str, dict[str, str], float, float | None]] = []
    open_: dict[str, tuple[float, dict[str, str]]] = {}
    for ev in sorted(events, key=lambda e: float(e["t_s"])):
        if ev["event"] not in ("disturbance_on", "disturbance_off"):
            continue
        toks = ev["detail"].split()
        name = next(tk for tk in toks if "=" not in tk)
        fields = dict(tk.split("=", 1) for tk in toks if "=" in tk)
        if ev["event"] == "disturbance_on":
            open_[name] = (float(ev["t_s"]), fields)
        elif name in open_:
            t0, f0 = open_.pop(name)
            pairs.append((name, f0, t0, float(ev["t_s"])))
    for name, (t0, f0) in open_.items():
        pairs.append((name, f0, t0, None))
    t = [float(r["t_s"]) for r in rows]

    def axis_of(fields: dict[str, str]) -> str:
        return fields.get("axis") or AXIS_OF_POINT.get(fields.get("point", ""), "xy")

    def next_edge(axis: str, after: float) -> float | None:
        same = [p for p in pairs if axis_of(p[1]) == axis or "xy" in (axis, axis_of(p[1]))]
        later = [x for p in same for x in (p[2], p[3]) if x is not None and x > after]
        return min(later) if later else None

    out = []
    for name, fields, start, end in sorted(pairs, key=lambda p: (p[2], p[0])):
        axis = axis_of(fields)
        e = [err(r, axis) for r in rows]
        hi = math.inf if end is None else end + 10.0
        peak = max(abs(x) for ti, x in zip(t, e, strict=True) if start <= ti <= hi and not math.isnan(x))
        on = [x for ti, x in zip(t, e, strict=True) if start <= ti and (end is None or ti < end)]
        edges = [
            {
                "edge": "on",
                "peak": max(on, key=abs),
                "recovery_s": recovery(t, e, start, next_edge(axis, start)),
            }
        ]
        if end is not None:
            off = [x for ti, x in zip(t, e, strict=True) if end <= ti <= end + 10.0]
            edges.append(
                {
                    "edge": "off",
                    "peak": max(off, key=abs),
                    "recovery_s": recovery(t, e, end, next_edge(axis, end)),
                }
            )
        recs: list[float | None] = [ed["recovery_s"] for ed in edges]  # type: ignore[misc]
        out.append(
            {
                "name": name,
                "axis": axis,
                "start_s": start,
                "end_s": end,
                "peak": peak,
                "recovery_s": None if None in recs else max(r for r in recs if r is not None),
                "edges": edges,
            }
        )
    return out


def close(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return abs(a - b) <= TOL


# ------------------------------------------------------------------ tests


@pytest.mark.parametrize("window", [None, (20.0, 30.0), (78.0, 90.0), (None, 5.0), (50.0, None)])
def test_table3_figures_match_the_independent_computation(synthetic_log: Path, window) -> None:
    rows = read_csv(synthetic_log)
    sel = selected(rows, window)
    got = summary(load_log(synthetic_log), window)
    assert got["n_samples"] == len(sel)
    assert got["window_s"] == [float(sel[0]["t_s"]), float(sel[-1]["t_s"])]
    assert got["selection"] == ("mode=mission" if window is None else "window")
    for axis in ("x", "y", "z"):
        for truth, suffix in ((False, "_m"), (True, "_true_m")):
            rmse, avme, worst = stats([err(r, axis, truth) for r in sel])  # type: ignore[misc]
            assert close(got[f"rmse{suffix}"][axis], rmse), (axis, truth)
            assert close(got[f"avme{suffix}"][axis], avme), (axis, truth)
            assert close(got[f"max_error{suffix}"][axis], worst), (axis, truth)
    for axis in ("roll", "pitch", "yaw"):
        rmse, avme, worst = stats([err(r, axis) for r in sel])  # type: ignore[misc]
        assert close(got["rmse_deg"][axis], math.degrees(rmse))
        assert close(got["avme_deg"][axis], math.degrees(avme))
        assert close(got["max_error_deg"][axis], math.degrees(worst))


def test_default_selection_is_mission_rows_and_window_excludes_ground_rows(synthetic_log: Path) -> None:
    log = load_log(synthetic_log)
    assert summary(log)["window_s"] == [3.0, 79.99]
    # a window over the landing keeps land rows and drops disarmed ones (85..88 s)
    s = summary(log, (78.0, 90.0))
    assert s["window_s"] == [78.0, 84.99]
    # a window over the start keeps take-off rows but not armed ones (t < 0)
    assert summary(log, (-5.0, 1.0))["window_s"] == [0.0, 1.0]


def test_yaw_error_is_wrapped(synthetic_log: Path) -> None:
    # yaw_ref = 3.1 rad, yaw about -3.1 rad: the real error is about 2 pi - 6.2 = 0.083 rad, not 6.2
    s = summary(load_log(synthetic_log))
    assert abs(s["avme_deg"]["yaw"] - math.degrees(2 * math.pi - 6.2)) < 0.1


def test_disturbance_peaks_and_recovery_match_the_independent_computation(
    make_log: Callable[..., Path],
) -> None:
    path = make_log(with_yaw_disturbance=False)
    rows = read_csv(path)
    events = read_csv(Path(str(path) + ".events.csv"))
    want = independent_disturbances(rows, events)
    got = summary(load_log(path))["disturbances"]
    assert [d["name"] for d in got] == [w["name"] for w in want] == ["case3a_x", "case3a_y"]
    for g, w in zip(got, want, strict=True):
        assert g["axis"] == w["axis"]
        assert g["start_s"] == w["start_s"] and g["end_s"] == w["end_s"]
        assert close(g["peak_m"], w["peak"])
        assert close(g["recovery_s"], w["recovery_s"])
        assert [e["edge"] for e in g["edges"]] == [e["edge"] for e in w["edges"]]
        for ge, we in zip(g["edges"], w["edges"], strict=True):
            assert close(ge["peak_m"], we["peak"])
            assert close(ge["recovery_s"], we["recovery_s"])
    # and the figures are the expected shapes: Case III(a)-like signed peaks per edge
    x_on, x_off = got[0]["edges"]
    assert x_on["peak_m"] < -0.5 and x_off["peak_m"] > 0.5
    assert 0.0 < x_on["recovery_s"] < 10.0


def _simple_log(
    path: Path,
    ex: Callable[[float], float],
    events: list[tuple[float, str, str]],
    t_end_s: float = 30.0,
    ey: Callable[[float], float] | None = None,
) -> Path:
    with FlightLog(path, truth=False, extra=False) as log:
        for t, ev, detail in events:
            log.event(t, ev, detail)
        n = int(t_end_s * 100) + 1
        for i in range(n):
            t = i / 100
            row: dict[str, float | str | None] = {c: 0.0 for c in log.columns}
            row["t_s"] = t
            row["mode"] = "mission"
            row["x_m"] = ex(t)
            row["y_m"] = -0.5 * ex(t) if ey is None else ey(t)
            log.write_mapping(row)
    return path


def test_recovery_is_zero_if_never_exceeded_and_null_if_never_back(tmp_path: Path) -> None:
    # given a small response on x (never above 0.1 m) and a permanent offset on y from 12 s
    path = _simple_log(
        tmp_path / "r.csv",
        lambda t: 0.05 if 5.0 <= t < 8.0 else 0.0,
        [
            (5.0, "disturbance_on", "small axis=x"),
            (8.0, "disturbance_off", "small axis=x"),
            (12.0, "disturbance_on", "stuck point=roll_ref"),  # never switched off
        ],
        ey=lambda t: 0.0 if t < 12.0 else -0.4,
    )
    d = {x["name"]: x for x in summary(load_log(path))["disturbances"]}
    assert d["small"]["recovery_s"] == 0.0 and d["small"]["peak_m"] == pytest.approx(0.05)
    assert d["stuck"]["end_s"] is None and d["stuck"]["axis"] == "y"
    assert d["stuck"]["recovery_s"] is None
    assert d["stuck"]["peak_m"] == pytest.approx(0.4)  # to the end of the log
    assert len(d["stuck"]["edges"]) == 1


def test_a_later_disturbance_on_the_same_axis_ends_the_recovery_scan(tmp_path: Path) -> None:
    # given a first x disturbance that has recovered when a second x disturbance starts
    def ex(t: float) -> float:
        return 0.52 if 2.0 <= t < 6.0 else (0.3 if t >= 15.0 else 0.0)

    path = _simple_log(
        tmp_path / "s.csv",
        ex,
        [
            (2.0, "disturbance_on", "first axis=x"),
            (4.0, "disturbance_off", "first axis=x"),
            (15.0, "disturbance_on", "second axis=x"),
            (14.0, "disturbance_on", "other_axis axis=z"),
        ],
        ey=lambda t: 0.0,
    )
    d = {x["name"]: x for x in summary(load_log(path))["disturbances"]}
    off = d["first"]["edges"][1]
    # then the first's off-edge recovery is judged up to 15 s, not spoiled by the second's lasting
    # error (the z event is ignored): the 1 s mean |e| first drops below 0.1 m at 6.80 s, when
    # 19 of its 100 samples (5.81 .. 5.99 s) still hold 0.52 m (0.0988 m)
    assert off["recovery_s"] == pytest.approx(6.80 - 4.0, abs=1e-9)
    assert d["second"]["recovery_s"] is None


def test_unpaired_off_event_is_a_warning_and_unknown_axis_uses_horizontal_distance(tmp_path: Path) -> None:
    path = _simple_log(
        tmp_path / "w.csv",
        lambda t: 0.3 if 2.0 <= t < 4.0 else 0.0,
        [
            (1.0, "disturbance_off", "ghost point=pitch_ref"),
            (2.0, "disturbance_on", "gust"),  # no axis, no point -> xy
            (4.0, "disturbance_off", "gust"),
        ],
    )
    s = summary(load_log(path))
    assert [d["name"] for d in s["disturbances"]] == ["gust"]
    assert s["disturbances"][0]["axis"] == "xy"
    assert s["disturbances"][0]["peak_m"] == pytest.approx(math.hypot(0.3, 0.15))
    assert any("ghost" in w for w in s["warnings"])


def test_empty_cells_are_left_out_of_an_axis(tmp_path: Path) -> None:
    path = tmp_path / "nan.csv"
    with FlightLog(path, truth=False, extra=False) as log:
        for i in range(100):
            row: dict[str, float | str | None] = {c: 0.0 for c in log.columns}
            row.update(t_s=i / 100, mode="mission", roll_rad=0.01 * i, roll_ref_rad=None if i % 2 else 0.0)
            log.write_mapping(row)
    rows = read_csv(path)
    want = stats([err(r, "roll") for r in rows])
    got = summary(load_log(path))
    assert got["n_samples"] == 100
    assert close(got["rmse_deg"]["roll"], math.degrees(want[0]))  # type: ignore[index]
    assert got["rmse_true_m"] is None and got["avme_true_m"] is None  # no truth in this log


def test_modes_are_seconds_per_mode(synthetic_log: Path) -> None:
    modes = summary(load_log(synthetic_log))["modes"]
    assert list(modes) == ["armed", "takeoff", "mission", "land", "disarmed"]
    assert modes["mission"] == pytest.approx(77.0, abs=1e-9)
    assert modes["takeoff"] == pytest.approx(3.0, abs=1e-9)


def test_ulog_copy_reports_the_same_figures_to_float32_precision(synthetic_log: Path, tmp_path: Path) -> None:
    from flightstack.log.ulog import csv_to_ulog

    ulg = csv_to_ulog(synthetic_log, tmp_path / "f.ulg")
    a = summary(load_log(synthetic_log))
    b = summary(load_log(ulg))
    assert b["n_samples"] == a["n_samples"]
    for key in ("rmse_m", "avme_m", "rmse_true_m", "rmse_deg"):
        for axis, v in a[key].items():
            assert b[key][axis] == pytest.approx(v, rel=1e-5, abs=1e-6), (key, axis)
    assert [d["name"] for d in b["disturbances"]] == [d["name"] for d in a["disturbances"]]


# ------------------------------------------------------------------ bad inputs


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_load_errors_are_one_line_config_errors(synthetic_log: Path, tmp_path: Path) -> None:
    header = synthetic_log.read_text().splitlines()[0]
    body = synthetic_log.read_text().splitlines()[1:4]
    cases = {
        "log file not found": tmp_path / "missing.csv",
        "not a file": tmp_path,
        "empty log": _write(tmp_path / "empty.csv", ""),
        "header but no rows": _write(tmp_path / "hdr.csv", header + "\n"),
        "missing columns: x_ref_m, range_m": _write(
            tmp_path / "cols.csv",
            ",".join(c for c in header.split(",") if c not in ("x_ref_m", "range_m")) + "\n",
        ),
        "line 3: column 'x_m' is not a number: 'abc'": _write(
            tmp_path / "num.csv",
            "\n".join([header, body[0], body[1].replace(body[1].split(",")[6], "abc", 1), body[2]]) + "\n",
        ),
        "line 3: t_s decreases": _write(tmp_path / "dec.csv", "\n".join([header, body[1], body[0]]) + "\n"),
    }
    for message, path in cases.items():
        with pytest.raises(ConfigError) as exc:
            load_log(path)
        text = str(exc.value)
        assert message in text and "\n" not in text and str(path) in text, (message, text)


def test_truncated_last_row_is_dropped_with_a_warning(synthetic_log: Path, tmp_path: Path) -> None:
    lines = synthetic_log.read_text().splitlines()
    cut = _write(tmp_path / "cut.csv", "\n".join(lines[:50]) + "\n" + lines[50][:40])
    log = load_log(cut)
    assert log.n_rows == 49
    assert any("incomplete last row" in w for w in log.warnings)


def test_malformed_sidecars_are_config_errors(make_log: Callable[..., Path]) -> None:
    synthetic_log = make_log("own.csv")
    meta = Path(str(synthetic_log) + ".meta.json")
    meta.write_text("{not json")
    with pytest.raises(ConfigError, match="malformed meta file"):
        load_log(synthetic_log)
    meta.unlink()
    events = Path(str(synthetic_log) + ".events.csv")
    events.write_text("time,what\n1,x\n")
    with pytest.raises(ConfigError, match="events file header"):
        load_log(synthetic_log)
    events.unlink()
    assert load_log(synthetic_log).events == () and load_log(synthetic_log).meta is None


def test_no_rows_selected_is_a_config_error(synthetic_log: Path) -> None:
    log = load_log(synthetic_log)
    with pytest.raises(ConfigError, match="no flight rows in window 200.0:300.0"):
        summary(log, (200.0, 300.0))


def _approx_equal(a: object, b: object, where: str = "") -> None:
    """Equal JSON-like structures, floats to 1e-9 relative (chunked sums round differently)."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert list(a) == list(b), f"{where}: keys {list(a)} vs {list(b)}"
        for k in a:
            _approx_equal(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple) and isinstance(b, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _approx_equal(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {a!r} vs {b!r}"
    else:
        assert a == b, f"{where}: {a!r} vs {b!r}"


@pytest.mark.parametrize("chunk_rows", [1, 7, 64, 100_000])
def test_streamed_file_summary_equals_the_in_memory_one_at_any_chunk_size(
    synthetic_log: Path, chunk_rows: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The post-flight evaluation reads the CSV as a stream of chunks (SUMMARY_COLUMNS only): every
    # figure, disturbance recoveries and mode seconds included, must not depend on where the
    # chunks break (moving averages and recovery scans carry across them).
    windows = [None, (2.0, 9.0), (None, 5.0)]
    full = load_log(synthetic_log)
    expected = {w: summary(full, w) for w in windows}
    monkeypatch.setattr(metrics, "CHUNK_ROWS", chunk_rows)
    streamed, events = metrics.summarize_file(synthetic_log, windows)
    assert events == full.events
    for w in windows:
        _approx_equal(streamed[w], expected[w], f"window {w}")
    assert any(d["recovery_s"] for d in expected[None]["disturbances"]), "fixture must exercise recoveries"
    # and the in-memory path chunked the same way
    for w in windows:
        _approx_equal(metrics.summaries(full, [w])[w], expected[w], f"in-memory window {w}")


def test_last_row_lasts_the_interval_before_it(tmp_path: Path) -> None:
    rows = [(0.0, "takeoff"), (0.5, "mission"), (0.6, "mission"), (2.0, "land"), (2.25, "land")]
    path = tmp_path / "modes.csv"
    with FlightLog(path, truth=False, extra=False) as log:
        for t, mode in rows:
            row: dict[str, float | str | None] = {c: 0.0 for c in log.columns}
            row["t_s"] = t
            row["mode"] = mode
            log.write_mapping(row)
    modes = summary(load_log(path), (None, None))["modes"]
    assert list(modes) == ["takeoff", "mission", "land"]
    assert modes["takeoff"] == pytest.approx(0.5)
    assert modes["mission"] == pytest.approx(1.5)
    assert modes["land"] == pytest.approx(0.25 + 0.25)
