"""``flightstack report LOG [--out DIR] [--window A:B] [--json] [--compare LOG2]``.

Prints the paper's Table 3 figures (RMSE, AVME per axis; estimate vs reference and, with
simulator truth, truth vs reference), the disturbance peaks and recovery times, and the time per
mode. With ``--json``: exactly one JSON object on standard output and nothing else. With
``--out DIR``: the figures (flightstack/report/figures.py) and ``summary.json`` in DIR.

Exit codes: 0 done; 2 invalid input (missing or malformed log, bad window, unwritable output
directory), with a one-line message on standard error.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, TextIO

from flightstack.core.errors import ConfigError
from flightstack.report.metrics import LogData, Window, load_log, summary

EXIT_OK = 0
EXIT_INVALID = 2
SUMMARY_FILE = "summary.json"
COMPARE_FILE = "compare.png"


def parse_window(text: str) -> tuple[float | None, float | None]:
    """Parse ``"A:B"`` (mission time [s], either side may be empty) into ``(A, B)``.

    Raises
    ------
    ConfigError
        not of the form A:B, a side not a finite number, or A >= B
    """
    usage = "expected A:B in seconds of mission time, either side may be empty (e.g. 10:40, 20:, :30)"
    if text.count(":") != 1:
        raise ConfigError(f"--window {text!r}: {usage}")
    sides: list[float | None] = []
    for part in text.split(":"):
        part = part.strip()
        if not part:
            sides.append(None)
            continue
        try:
            v = float(part)
        except ValueError:
            raise ConfigError(f"--window {text!r}: {part!r} is not a number; {usage}") from None
        if not math.isfinite(v):
            raise ConfigError(f"--window {text!r}: {part!r} is not finite")
        sides.append(v)
    lo, hi = sides
    if lo is not None and hi is not None and not lo < hi:
        raise ConfigError(f"--window {text!r}: start must be before end")
    return lo, hi


def _dump(obj: Any) -> str:
    return json.dumps(obj, allow_nan=False)


def write_report(
    log_path: str | Path,
    out_dir: str | Path,
    *,
    window_s: Window = None,
) -> dict[str, Any]:
    """Load a log, write its figures and ``summary.json`` into ``out_dir``; return the summary.

    For ``flightstack run --report DIR`` (called after the log is closed).

    Raises
    ------
    ConfigError
        bad log or window, or ``out_dir`` cannot be written
    """
    log = load_log(log_path)
    result = summary(log, window_s)
    _write_outputs(log, result, Path(out_dir), window_s)
    return result


def _write_outputs(
    log: LogData,
    result: dict[str, Any],
    out: Path,
    window_s: Window,
    other: LogData | None = None,
) -> list[Path]:
    from flightstack.report.figures import compare, render_all  # matplotlib only when drawing

    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = render_all(log, out, window_s=window_s)
        if other is not None:
            paths.append(compare(log, other, out / COMPARE_FILE, window_s=window_s))
        summary_path = out / SUMMARY_FILE
        summary_path.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        paths.append(summary_path)
    except OSError as exc:
        raise ConfigError(f"cannot write report: {exc.strerror or exc}", where=str(out)) from None
    return paths


def _f(v: float | None, spec: str = "8.4f") -> str:
    if v is None:
        width = spec.split(".")[0]
        return "-".rjust(int(width) if width else 1)
    return format(v, spec)


def _rec(v: float | None, axis: str, suffix: str = "") -> str:
    if axis == "yaw":
        return "n/a"  # the 0.1 m recovery threshold is for position axes
    return "never" if v is None else format(v, ".2f") + suffix


def format_table(result: dict[str, Any]) -> str:
    """Human-readable report text."""
    lines: list[str] = []
    lines.append(
        f"flight log {result['log']}"
        + (f"  (backend {result['backend']}, seed {result['seed']})" if result.get("backend") else "")
    )
    if result.get("window_s"):
        w0, w1 = result["window_s"]
        lines.append(
            f"rows: {result['selection']}, t = {w0:.2f} .. {w1:.2f} s, "
            f"{result['n_samples']} samples, {result['duration_s']:.2f} s"
        )
    else:
        lines.append(f"rows: {result['selection']}, none (tracking figures null)")
    truth = result.get("rmse_true_m") is not None
    lines.append("")
    head = f"{'position':<9}{'RMSE [m]':>10}{'AVME [m]':>10}{'max [m]':>10}"
    if truth:
        head += f"   |{'true RMSE':>10}{'true AVME':>10}{'true max':>10}"
    lines.append(head + "     (estimate vs reference" + (" | truth vs reference)" if truth else ")"))
    for a in ("x", "y", "z"):
        row = (
            f"{a:<9}{_f(result['rmse_m'][a], '10.4f')}{_f(result['avme_m'][a], '10.4f')}"
            f"{_f(result['max_error_m'][a], '10.4f')}"
        )
        if truth:
            row += (
                f"   |{_f(result['rmse_true_m'][a], '10.4f')}{_f(result['avme_true_m'][a], '10.4f')}"
                f"{_f(result['max_error_true_m'][a], '10.4f')}"
            )
        lines.append(row)
    lines.append("")
    lines.append(f"{'attitude':<9}{'RMSE [°]':>10}{'AVME [°]':>10}{'max [°]':>10}")
    for a in ("roll", "pitch", "yaw"):
        lines.append(
            f"{a:<9}{_f(result['rmse_deg'][a], '10.3f')}{_f(result['avme_deg'][a], '10.3f')}"
            f"{_f(result['max_error_deg'][a], '10.3f')}"
        )
    dist = result.get("disturbances") or []
    lines.append("")
    if dist:
        lines.append(
            "disturbances (peak = max |error| from on to off + 10 s; recovery: 1 s mean |error| < 0.1 m)"
        )
        lines.append(
            f"  {'name':<22}{'axis':<5}{'on [s]':>8}{'off [s]':>8}{'peak':>10}{'recovery [s]':>14}"
            "   per edge: signed peak, recovery"
        )
        for d in dist:
            unit = "deg" if d["axis"] == "yaw" else "m"
            peak = d.get("peak_m") if unit == "m" else d.get("peak_deg")
            edges = "; ".join(
                f"{e['edge']} {_f(e.get('peak_' + unit), '.3f').strip()} {unit}, "
                f"{_rec(e['recovery_s'], d['axis'], ' s')}"
                for e in d["edges"]
            )
            lines.append(
                f"  {d['name']:<22}{d['axis']:<5}{_f(d['start_s'], '8.2f')}{_f(d['end_s'], '8.2f')}"
                f"{_f(peak, '8.3f')} {unit:<3}"
                f"{_rec(d['recovery_s'], d['axis']):>12}"
                f"   {edges}"
            )
    else:
        lines.append("disturbances: none in the events file")
    modes = result.get("modes") or {}
    if modes:
        lines.append("")
        lines.append("time per mode: " + ", ".join(f"{m} {s:.1f} s" for m, s in modes.items()))
    wf = result.get("whole_flight")
    if isinstance(wf, dict):
        lines.append("")
        lines.extend(format_whole_flight(wf))
    for w in result.get("warnings") or []:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _v(v: Any, spec: str, unit: str, t_s: Any = None) -> str:
    if not isinstance(v, int | float) or isinstance(v, bool):
        return "n/a"
    return f"{v:{spec}} {unit}" + (f" (t = {t_s:.2f} s)" if isinstance(t_s, int | float) else "")


def format_whole_flight(wf: dict[str, Any]) -> list[str]:
    """The whole-flight section of the printed report (every row, any mode)."""
    lines = ["whole flight (every row; truth = simulator ground truth)"]
    if wf.get("truth_note"):
        lines.append(f"  {wf['truth_note']}")
    if wf.get("fence_note"):
        lines.append(f"  {wf['fence_note']}")

    def fig(key: str, spec: str, unit: str, at: str | None = None) -> str:
        return _v(wf.get(key), spec, unit, wf.get(at) if at else None)

    contacts = wf.get("touchdowns_true")
    rows = [
        (
            "max excursion from reference, truth",
            fig("max_excursion_true_m", ".3f", "m", "max_excursion_true_t_s"),
        ),
        ("max excursion from reference, estimate", fig("max_excursion_m", ".3f", "m", "max_excursion_t_s")),
        ("max distance outside the geofence, truth", fig("max_outside_fence_true_m", ".3f", "m")),
        ("max distance outside the geofence, estimate", fig("max_outside_fence_m", ".3f", "m")),
        ("max altitude, truth", fig("max_altitude_true_m", ".3f", "m", "max_altitude_true_t_s")),
        ("max altitude, estimate", fig("max_altitude_m", ".3f", "m")),
        (
            "touchdown vertical speed, truth",
            fig("touchdown_speed_true_m_s", ".2f", "m/s", "touchdown_true_t_s")
            + (f", {contacts} ground contact(s)" if isinstance(contacts, int) else ""),
        ),
        ("time airborne, truth", fig("time_airborne_true_s", ".2f", "s")),
        ("estimate vs truth, max 3-D", fig("max_divergence_m", ".3f", "m", "max_divergence_t_s")),
        ("log rows dropped", str(wf["rows_dropped"]) if isinstance(wf.get("rows_dropped"), int) else "n/a"),
    ]
    width = max(len(k) for k, _ in rows)
    lines.extend(f"  {k:<{width}}  {v}" for k, v in rows)
    if wf.get("ended_on_ground_true") is False:
        lines.append("  the log ends with the vehicle in the air (truth)")
    names = wf.get("warnings") or []
    lines.append("  warnings: " + (", ".join(names) if names else "none"))
    return lines


def report_main(
    log: str,
    out: str | None,
    window: str | None,
    as_json: bool,
    compare: str | None = None,
    *,
    stdout: TextIO | None = None,
    stderr: TextIO | None = None,
) -> int:
    """Run ``flightstack report`` (module docstring); returns the exit code.

    Parameters
    ----------
    log : str
        the flight log (CSV, or a flightstack ``.ulg``)
    out : str, optional
        directory for the figures and ``summary.json``
    window : str, optional
        ``"A:B"`` mission-time window [s]
    as_json : bool
        print one JSON object instead of the table
    compare : str, optional
        a second log: its summary goes under ``"compare"`` and, with ``out``, ``compare.png``
        shows the two side by side
    """
    so = stdout if stdout is not None else sys.stdout
    se = stderr if stderr is not None else sys.stderr
    try:
        window_s = parse_window(window) if window is not None else None
        data = load_log(log)
        result = summary(data, window_s)
        other = None
        if compare is not None:
            other = load_log(compare)
            result["compare"] = summary(other, window_s)
        written: list[Path] = []
        if out is not None:
            written = _write_outputs(data, result, Path(out), window_s, other)
    except ConfigError as exc:
        print(f"flightstack report: error: {exc}", file=se)
        return EXIT_INVALID
    if as_json:
        print(_dump(result), file=so)
        return EXIT_OK
    print(format_table(result), file=so)
    if other is not None:
        print("\n--- compared with ---", file=so)
        print(format_table(result["compare"]), file=so)
    if written:
        print(f"\nwrote {len(written)} files to {out}: " + ", ".join(p.name for p in written), file=so)
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m flightstack.report.cli``); the ``flightstack`` CLI calls
    ``report_main`` directly."""
    import argparse

    ap = argparse.ArgumentParser(prog="flightstack report", description=__doc__.split("\n\n")[1])
    ap.add_argument("log")
    ap.add_argument("--out")
    ap.add_argument("--window")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--compare")
    try:
        ns = ap.parse_args(argv)
    except SystemExit as exc:
        return EXIT_INVALID if exc.code else EXIT_OK
    return report_main(ns.log, ns.out, ns.window, ns.json, ns.compare)


if __name__ == "__main__":
    raise SystemExit(main())
