"""Judging a flight against its mission's ``expect:`` section (pure: data in, messages out).

The runtime computes the report's summary (``flightstack report --json``'s object, see
flightstack/report/metrics.py) once per window the expectations use (``windows_needed``;
``None`` is the report's default selection, the rows in ``mission`` mode) and hands them here
with the events sidecar's rows. ``evaluate`` returns one message per failed expectation; an
empty list means every expectation held and ``flightstack run`` may exit 0.

What is checked (docs/missions.md "expect"):
- failsafes: the events named ``failsafe`` (detail starting with the failsafe's name). With
  ``failsafe: NAME`` that failsafe must happen and no other; otherwise, unless
  ``no_failsafe: false``, any failsafe fails;
- tracking limits per window: ``rmse_m`` and ``max_error_m`` (estimate vs reference, the
  paper's measure), ``rmse_true_m`` and ``max_error_true_m`` (simulator truth vs reference;
  skipped when the log has no truth), ``rmse_deg`` and ``max_error_deg`` (attitude); the
  maximum error is compared by magnitude (the report's ``avme_*``);
- disturbances: ``peak_m`` (by magnitude) within ``[min_peak_m, max_peak_m]`` and
  ``recovery_s`` at most ``max_recovery_s`` (a disturbance that never recovered fails);
- events: an event row with that name, whose detail contains the text as a whole word
  (``detail: "->hold"`` matches the mode change ``mission->hold: ...``), inside the window;
- whole flight (``whole_flight:``): the report's ``whole_flight`` figures over every row of
  the log (WHOLE_FLIGHT_FIGURES: limit key -> report key); the truth figures are skipped when
  the log has no truth (``whole_flight.truth`` false), like ``rmse_true_m``.
A figure the report does not have (null, NaN, missing) fails the limit that needs it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

from flightstack.mission.spec import (
    AttitudeLimits,
    AxisLimits,
    DisturbanceLimits,
    Expectations,
    WholeFlightLimits,
    Window,
)

WindowKey = Window | None

# ``expect: whole_flight:`` key -> (the report's ``whole_flight`` key, needs truth, "max" or "min",
# unit); flightstack/report/metrics.py defines the figures.
WHOLE_FLIGHT_FIGURES: dict[str, tuple[str, bool, str, str]] = {
    "max_excursion_true_m": ("max_excursion_true_m", True, "max", "m"),
    "max_excursion_m": ("max_excursion_m", False, "max", "m"),
    "max_outside_fence_true_m": ("max_outside_fence_true_m", True, "max", "m"),
    "max_altitude_true_m": ("max_altitude_true_m", True, "max", "m"),
    "max_touchdown_speed_m_s": ("touchdown_speed_true_m_s", True, "max", "m/s"),
    "max_divergence_m": ("max_divergence_m", True, "max", "m"),
    "min_airborne_s": ("time_airborne_true_s", True, "min", "s"),
}


def windows_needed(expect: Expectations) -> list[WindowKey]:
    """The summary windows ``evaluate`` needs, in first-use order (``None``: default selection).

    Parameters
    ----------
    expect : Expectations
        the mission's expectations

    Returns
    -------
    list of (start_s, end_s) or None
        mission-time windows [s]
    """
    out: list[WindowKey] = []
    for lim in expect.limits:
        if lim.window_s not in out:
            out.append(lim.window_s)
    if (expect.disturbances or expect.whole_flight is not None) and None not in out:
        out.append(None)
    return out


def _is_single_summary(summaries: Mapping[Any, Any]) -> bool:
    return any(isinstance(k, str) for k in summaries)


def _normalise(summaries: Mapping[Any, Any]) -> dict[WindowKey, Mapping[str, Any]]:
    if _is_single_summary(summaries):
        out: dict[WindowKey, Mapping[str, Any]] = {None: summaries}
        w = summaries.get("window_s")
        if isinstance(w, list | tuple) and len(w) == 2:
            out[(float(w[0]), float(w[1]))] = summaries
        return out
    norm: dict[WindowKey, Mapping[str, Any]] = {}
    for k, v in summaries.items():
        norm[None if k is None else (float(k[0]), float(k[1]))] = v
    return norm


def _fmt_window(w: WindowKey) -> str:
    return "the mission rows" if w is None else f"[{w[0]:g}, {w[1]:g}] s"


def _figure(summary: Mapping[str, Any], key: str, axis: str) -> float | None:
    block = summary.get(key)
    return _number(block.get(axis)) if isinstance(block, Mapping) else None


def _check_axes(
    out: list[str],
    summary: Mapping[str, Any],
    keys: tuple[str, ...],
    limits: AxisLimits | AttitudeLimits | None,
    label: str,
    where: str,
    *,
    degrees: bool,
) -> None:
    if limits is None:
        return
    unit = "deg" if degrees else "m"
    for axis, lim in limits.items():
        limit = math.degrees(lim) if degrees else lim
        value = None
        for key in keys:  # prefer the unsigned figure, else the signed one by magnitude
            value = _figure(summary, key, axis)
            if value is not None:
                value = abs(value)
                break
        if value is None:
            out.append(f"{label}.{axis}: not in the report over {where} (limit {limit:g} {unit})")
        elif value > limit:
            out.append(f"{label}.{axis} = {value:.4g} {unit} > {limit:g} {unit} over {where}")


def _number(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def _check_disturbance(out: list[str], dl: DisturbanceLimits, d: Mapping[str, Any]) -> None:
    name = f"disturbance {d.get('name', '?')!r}"
    if dl.min_peak_m is not None or dl.max_peak_m is not None:
        peak = _number(d.get("peak_m"))
        if peak is None:
            out.append(f"{name}: no peak_m in the report")
        else:
            p = abs(peak)
            if dl.min_peak_m is not None and p < dl.min_peak_m:
                out.append(f"{name}: peak {p:.3f} m < min_peak_m {dl.min_peak_m:g} m")
            if dl.max_peak_m is not None and p > dl.max_peak_m:
                out.append(f"{name}: peak {p:.3f} m > max_peak_m {dl.max_peak_m:g} m")
    if dl.max_recovery_s is not None:
        rec = _number(d.get("recovery_s"))
        if rec is None:
            out.append(f"{name}: never recovered (max_recovery_s {dl.max_recovery_s:g} s)")
        elif rec > dl.max_recovery_s:
            out.append(f"{name}: recovery {rec:.2f} s > max_recovery_s {dl.max_recovery_s:g} s")


def _check_whole_flight(out: list[str], wl: WholeFlightLimits, summary: Mapping[str, Any] | None) -> None:
    wf = summary.get("whole_flight") if summary is not None else None
    if not isinstance(wf, Mapping):
        out.append("whole_flight: the report has no whole-flight section")
        return
    has_truth = wf.get("truth") is True
    for key, limit in wl.items():
        report_key, needs_truth, kind, unit = WHOLE_FLIGHT_FIGURES[key]
        if needs_truth and not has_truth:
            continue  # hardware: no truth to judge (as rmse_true_m)
        value = _number(wf.get(report_key))
        if value is None:
            if report_key != "touchdown_speed_true_m_s":
                out.append(f"whole_flight.{key}: not in the report (limit {limit:g} {unit})")
            else:
                out.append(f"whole_flight.{key}: no touchdown in the log (limit {limit:g} {unit})")
        elif kind == "max" and value > limit:
            out.append(f"whole_flight.{key} = {value:.4g} {unit} > {limit:g} {unit} over the whole flight")
        elif kind == "min" and value < limit:
            out.append(f"whole_flight.{key} = {value:.4g} {unit} < {limit:g} {unit} over the whole flight")


def _failsafe_name(detail: str) -> str:
    first = detail.strip().split(maxsplit=1)
    return first[0].rstrip(":,;") if first else ""


def _word_in(word: str, text: str) -> bool:
    """``word`` occurs in ``text`` and is not part of a longer name (``manual`` is not in
    ``manual_hold``); ``->manual`` matches ``mission->manual: pilot``."""
    pre = r"(?<![A-Za-z0-9_])" if word[:1].isalnum() or word[:1] == "_" else ""
    post = r"(?![A-Za-z0-9_])" if word[-1:].isalnum() or word[-1:] == "_" else ""
    return re.search(pre + re.escape(word) + post, text) is not None


def evaluate(
    expect: Expectations,
    summaries: Mapping[Any, Any],
    events: Iterable[tuple[float, str, str]],
) -> list[str]:
    """Check a flight's report summaries and events against the expectations.

    Parameters
    ----------
    expect : Expectations
        the mission's ``expect:`` section
    summaries : mapping
        ``{window: summary}`` for every window of :func:`windows_needed` (window a
        ``(start_s, end_s)`` tuple in mission time, or None for the default selection);
        a single summary dict (the report's JSON object) is accepted too and serves None and
        its own ``window_s``
    events : iterable of (t_s, event, detail)
        the events sidecar's rows (mission time [s])

    Returns
    -------
    list of str
        one message per failed expectation; empty when all held
    """
    failures: list[str] = []
    rows = [(float(t), str(ev), str(detail)) for t, ev, detail in events]
    by_window = _normalise(summaries)

    # ---- failsafes
    seen: dict[str, float] = {}
    for t, ev, detail in rows:
        if ev == "failsafe":
            name = _failsafe_name(detail)
            seen.setdefault(name, t)
    if expect.failsafe is not None:
        if expect.failsafe not in seen:
            failures.append(f"expected failsafe {expect.failsafe!r} did not happen")
        for name, t in seen.items():
            if name != expect.failsafe:
                failures.append(f"unexpected failsafe {name!r} at {t:.2f} s (expected {expect.failsafe!r})")
    elif expect.no_failsafe:
        for name, t in seen.items():
            failures.append(f"failsafe {name!r} at {t:.2f} s (expect: no failsafe)")

    # ---- tracking limits
    for lim in expect.limits:
        s = by_window.get(lim.window_s)
        where = _fmt_window(lim.window_s)
        if s is None:
            failures.append(f"no report summary for {where} (the runtime must compute every windows_needed)")
            continue
        checks: list[tuple[tuple[str, ...], AxisLimits | AttitudeLimits | None, str, bool]] = [
            (("rmse_m",), lim.rmse_m, "rmse_m", False),
            (("avme_m", "max_error_m"), lim.max_error_m, "max_error_m", False),
            (("rmse_deg",), lim.rmse_att, "rmse_deg", True),
            (("avme_deg", "max_error_deg"), lim.max_error_att, "max_error_deg", True),
        ]
        if isinstance(s.get("rmse_true_m"), Mapping):  # truth only in simulation
            checks += [
                (("rmse_true_m",), lim.rmse_true_m, "rmse_true_m", False),
                (("avme_true_m", "max_error_true_m"), lim.max_error_true_m, "max_error_true_m", False),
            ]
        for keys, limits, label, degrees in checks:
            _check_axes(failures, s, keys, limits, label, where, degrees=degrees)

    # ---- disturbances
    if expect.disturbances:
        s = by_window.get(None)
        items = s.get("disturbances") if s is not None else None
        reported = [d for d in items if isinstance(d, Mapping)] if isinstance(items, list) else []
        for dl in expect.disturbances:
            matched = [d for d in reported if dl.name is None or d.get("name") == dl.name]
            if not matched:
                who = f"disturbance {dl.name!r}" if dl.name else "disturbances"
                failures.append(f"{who}: not in the report (no disturbance_on event logged?)")
            for d in matched:
                _check_disturbance(failures, dl, d)

    # ---- whole flight
    if expect.whole_flight is not None:
        _check_whole_flight(failures, expect.whole_flight, by_window.get(None))

    # ---- events
    for ee in expect.events:
        found = False
        for t, ev, detail in rows:
            if ev != ee.event:
                continue
            if ee.detail is not None and not _word_in(ee.detail, detail):
                continue
            if ee.window_s is not None and not (ee.window_s[0] <= t <= ee.window_s[1]):
                continue
            found = True
            break
        if not found:
            what = f"event {ee.event!r}" + (f" with {ee.detail!r}" if ee.detail else "")
            where = "" if ee.window_s is None else f" in {_fmt_window(ee.window_s)}"
            failures.append(f"{what}{where} did not happen")
    return failures
