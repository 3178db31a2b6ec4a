"""``flightstack run``: load, validate, fly, log, judge, report."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import re
import sys
from pathlib import Path
from typing import Any

from flightstack.core.errors import (
    BackendError,
    BackendUnreachable,
    ConfigError,
    LinkLost,
)
from flightstack.runtime.app import Flight, FlightOutcome
from flightstack.runtime.backends import BackendUri, parse_backend_uri
from flightstack.runtime.clock import LockstepEventLoop

EXIT_OK, EXIT_FAIL, EXIT_INPUT, EXIT_BACKEND = 0, 1, 2, 3
CONNECT_TIMEOUT_S = 15.0


def default_log_path(mission_name: str, root: str | Path = "runs") -> Path:
    """``ROOT/<UTC time>-<mission>/flight.csv`` in a directory created for this flight alone
    (exclusively: never an existing one). ConfigError naming the path if it cannot be created."""
    from flightstack.log.writer import create_flight_dir, flight_log_path

    return flight_log_path(create_flight_dir(root, mission_name))


def _law_overrides(spec: Any, args: argparse.Namespace) -> Any:
    """``run --estimator/--position-law/--attitude-law`` replace the mission's choices."""
    import dataclasses

    est = getattr(args, "estimator", None)
    pos = getattr(args, "position_law", None)
    att = getattr(args, "attitude_law", None)
    if est is not None:
        spec = dataclasses.replace(spec, estimator=dataclasses.replace(spec.estimator, mode=est))
    if pos is not None or att is not None:
        c = spec.controller
        spec = dataclasses.replace(
            spec,
            controller=dataclasses.replace(
                c,
                position=pos if pos is not None else c.position,
                attitude=att if att is not None else c.attitude,
            ),
        )
    return spec


def run_main(args: argparse.Namespace) -> int:
    from flightstack.mission.schema import load_mission

    spec = load_mission(args.mission)
    uri = parse_backend_uri(args.backend)
    if uri.kind != "sim" and args.realtime is False:
        pass  # hardware backends are always real time
    if args.flow is not None and uri.is_sim:
        raise ConfigError(
            "--flow names the PX4FLOW source of a hardware backend; the simulator has its own", "--flow"
        )
    if getattr(args, "rc", None) is not None:  # ``--rc`` overrides the mission's ``rc:``
        import dataclasses

        spec = dataclasses.replace(spec, rc=args.rc)
    spec = _law_overrides(spec, args)
    seed = args.seed if args.seed is not None else (getattr(spec, "seed", None) or 0)
    if getattr(args, "rt_priority", None) is not None or getattr(args, "lock_memory", False):
        from flightstack.runtime.attitude_thread import configure_realtime, lock_memory_now

        configure_realtime(args.rt_priority, bool(args.lock_memory))
        lock_memory_now()  # before the vehicle is contacted: it may take a few hundred ms
    log_path = Path(args.log) if args.log else default_log_path(spec.name)
    result = fly_mission(
        spec,
        mission_path=args.mission,
        uri=uri,
        flow_url=args.flow,
        log_path=log_path,
        seed=seed,
        realtime=bool(args.realtime) or not uri.is_sim,
        ulog=bool(getattr(args, "ulog", False)),
        max_duration_s=getattr(args, "max_duration", None),
        status=(not getattr(args, "quiet", False)) and sys.stderr.isatty(),
        **_link_options(args),
    )
    print(result.render())
    if args.report:
        from flightstack.report.cli import write_report

        write_report(str(log_path), args.report)
        print(f"report: {args.report}")
    return result.exit_code


def _link_options(args: argparse.Namespace) -> dict[str, Any]:
    """``run --flow-system-id/--flow-component-id/--signing-key/--flow-signing-key``: the flow
    source's sender filter and the MAVLink 2 signing keys (files of mode 0600) for the PX4 link
    and for the flow source (which then takes only frames signed with it)."""
    out: dict[str, Any] = {}
    sid, cid = getattr(args, "flow_system_id", None), getattr(args, "flow_component_id", None)
    key_file = getattr(args, "signing_key", None)
    flow_key_file = getattr(args, "flow_signing_key", None)
    if (sid is not None or cid is not None or flow_key_file is not None) and args.flow is None:
        raise ConfigError("--flow-system-id/--flow-component-id/--flow-signing-key need --flow", "--flow")
    if sid is not None:
        out["flow_system_id"] = sid
    if cid is not None:
        out["flow_component_id"] = cid
    if key_file is not None:
        from flightstack.standby.config import read_signing_key

        out["signing_key"] = read_signing_key(key_file)
    if flow_key_file is not None:
        from flightstack.standby.config import read_signing_key

        out["flow_signing_key"] = read_signing_key(flow_key_file)
    return out


class FlightResult:
    """What ``flightstack run`` prints and returns: the outcome line (``message``), the exit
    code, the report's summary and the failed expectations. ``warnings``: the report's
    whole-flight warnings (each ``name: text``, flightstack/report/metrics.py WARNING_NAMES),
    the failing ones (FAILING_WARNINGS) also named in ``message``."""

    def __init__(
        self,
        outcome: FlightOutcome,
        log_path: Path,
        summary: dict[str, Any] | None,
        failures: list[str],
        exit_code: int,
        message: str,
        warnings: list[str] | None = None,
    ) -> None:
        self.outcome = outcome
        self.log_path = log_path
        self.summary = summary
        self.failures = failures
        self.exit_code = exit_code
        self.message = message
        self.warnings = list(warnings or [])

    def render(self) -> str:
        lines = [self.message, f"log: {self.log_path}"]
        s = self.summary
        if s:
            r, a = s.get("rmse_m") or {}, s.get("avme_m") or {}
            if r and all(isinstance(r.get(k), float) for k in "xyz"):
                lines.append(
                    "estimate vs ref  RMSE x {x:.3f} y {y:.3f} z {z:.3f} m".format(**r)
                    + ("  AVME x {x:.3f} y {y:.3f} z {z:.3f} m".format(**a) if a else "")
                )
            rt = s.get("rmse_true_m")
            if rt and all(isinstance(rt.get(k), float) for k in "xyz"):
                lines.append("truth vs ref     RMSE x {x:.3f} y {y:.3f} z {z:.3f} m".format(**rt))
            wf = s.get("whole_flight")
            if isinstance(wf, dict):
                lines.append(_whole_flight_line(wf))
        for w in self.warnings:
            lines.append(f"warning: {w}")
        for f in self.failures:
            lines.append(f"expectation failed: {f}")
        return "\n".join(lines)


def _whole_flight_line(wf: dict[str, Any]) -> str:
    def f(key: str, unit: str, spec: str = ".2f") -> str:
        v = wf.get(key)
        return "n/a" if isinstance(v, bool) or not isinstance(v, int | float) else f"{v:{spec}} {unit}"

    if not wf.get("truth"):
        return (
            f"whole flight     (no truth) max excursion {f('max_excursion_m', 'm')}, "
            f"max altitude {f('max_altitude_m', 'm')}, rows dropped {wf.get('rows_dropped', 'n/a')}"
        )
    return (
        f"whole flight     max excursion {f('max_excursion_true_m', 'm')}, "
        f"outside fence {f('max_outside_fence_true_m', 'm')}, "
        f"max altitude {f('max_altitude_true_m', 'm')}, "
        f"touchdown {f('touchdown_speed_true_m_s', 'm/s')}, "
        f"airborne {f('time_airborne_true_s', 's', '.1f')}, "
        f"estimate vs truth {f('max_divergence_m', 'm')} (truth)"
    )


def preflight(spec: Any, uri: BackendUri) -> Any:
    """Everything ``flightstack run`` validates before it opens the backend, with the errors
    located in the mission file (``FILE:LINE: key: problem``): the flight's components
    (controller parameters and overrides, estimator, supervisor parameters from the geofence,
    mission runner) for this backend and, on the simulator, its configuration (``sim:``).
    ``flightstack check`` runs the same function, so a mission it accepts is not refused by
    ``run`` before flying. Returns the components.

    Raises
    ------
    ConfigError
        the first problem, located in the mission file when it comes from a mission key
    """
    from flightstack.runtime.build import build_components, sim_config

    try:
        components = build_components(spec, uri)
        if uri.is_sim:
            sim_config(spec)
    except ConfigError as exc:
        raise _located(spec, exc) from None
    return components


_FILE_LINE = re.compile(r".*:\d+: ")
# Where a component's error names a place (``ConfigError.where``) that is not a mission key:
# the mission section that produced the value.
_WHERE_SECTION = (
    ("SupervisorParams", "geofence"),
    ("estimator", "estimator"),
    ("EstimatorParams", "estimator"),
    ("vehicle", "vehicle"),
    ("Mismatch", "sim.mismatch"),
    ("VehicleParams", "sim.mismatch"),
    ("Payload", "sim.payload_change"),
    ("Sim", "sim"),
    ("Wind", "sim"),
    ("Ground", "sim"),
    ("Battery", "sim"),
)


def _located(spec: Any, exc: ConfigError) -> ConfigError:
    where = exc.where or ""
    if _FILE_LINE.match(where + " ") or not getattr(spec, "source", ""):
        return exc
    text = str(exc)
    msg = text[len(where) + 2 :] if where and text.startswith(where + ": ") else text
    key = "controller"
    if where and spec.line_of(f"controller.overrides.{where}") is not None:
        key = f"controller.overrides.{where}"
    elif where and spec.line_of(where) is not None:
        key = where
    else:
        for prefix, section in _WHERE_SECTION:
            if where.startswith(prefix):
                key = section
                break
    detail = f"{where}: {msg}" if where and where != key and not key.endswith(where) else msg
    return ConfigError(detail, where=spec.where(key))


def fly_mission(
    spec: Any,
    *,
    mission_path: str,
    uri: BackendUri,
    flow_url: str | None,
    log_path: Path,
    seed: int,
    realtime: bool,
    ulog: bool = False,
    max_duration_s: float | None = None,
    status: bool = False,
    test_hooks: dict[str, Any] | None = None,
    sim_config_hook: Any | None = None,
    backend_out: list[Any] | None = None,
    flow_system_id: int | None = None,
    flow_component_id: int | None = None,
    signing_key: bytes | None = None,
    flow_signing_key: bytes | None = None,
) -> FlightResult:
    """Fly ``spec`` and judge it. ``sim_config_hook`` (``SimConfig -> SimConfig``) adjusts the
    simulator's configuration (``flightstack sweep``); ``backend_out``, when given, receives the
    backend so a campaign's report can read what the simulator recorded after the flight."""
    from flightstack.log.writer import FlightLog, sha256_file
    from flightstack.runtime.build import open_backend, open_flow_source

    components = preflight(spec, uri)
    backend = open_backend(
        spec, uri, seed=seed, realtime=realtime, sim_config_hook=sim_config_hook, signing_key=signing_key
    )
    components.bind_backend(backend)  # position=vehicle: the estimator reads PX4's local position
    if backend_out is not None:
        backend_out.append(backend)
    flow_source = (
        open_flow_source(
            flow_url, system_id=flow_system_id, component_id=flow_component_id, signing_key=flow_signing_key
        )
        if flow_url
        else None
    )
    has_truth = backend.truth() is not None
    logw = FlightLog(log_path, truth=has_truth, ulog_path=log_path.with_suffix(".ulg") if ulog else None)
    meta: dict[str, Any] = {
        "backend": uri.kind + (":" + uri.target if uri.target else ""),
        "flow": flow_url,
        "seed": seed,
        "realtime": realtime,
        "mission_file": str(mission_path),
        "mission_sha256": sha256_file(mission_path),
        "mission": spec,
        "parameters": components.describe(),
        "sim_mismatch": getattr(backend, "mismatch_fracs", None),  # effective plant mismatch (sim only)
    }
    logw.write_meta(meta)
    for kind, detail in getattr(components, "startup_events", ()):
        logw.event(0.0, kind, detail)  # e.g. rc_optional: a warning that stays with the log
    flight = Flight(
        backend=backend,
        components=components,
        log_writer=logw,
        flow_source=flow_source,
        realtime=realtime,
        status=status,
        max_duration_s=max_duration_s,
        test_hooks=test_hooks,
    )

    async def main() -> FlightOutcome:
        try:
            try:
                async with asyncio.timeout(CONNECT_TIMEOUT_S):
                    await backend.connect()
                    if flow_source is not None:
                        await flow_source.connect()
            except TimeoutError:
                raise BackendUnreachable(
                    f"no answer from {uri.kind}:{uri.target} within {CONNECT_TIMEOUT_S:.0f} s"
                ) from None
            except OSError as exc:
                raise BackendUnreachable(f"cannot open {uri.kind}:{uri.target}: {exc}") from None
            return await flight.run()
        finally:
            with contextlib.suppress(BackendError, OSError, TimeoutError):
                async with asyncio.timeout(2.0):
                    await backend.close()
            if flow_source is not None:
                with contextlib.suppress(Exception):
                    res = flow_source.close()
                    if asyncio.iscoroutine(res):
                        await res

    loop: asyncio.AbstractEventLoop = (
        LockstepEventLoop() if (uri.is_sim and not realtime) else asyncio.new_event_loop()
    )
    outcome: FlightOutcome
    connect_error: BaseException | None = None
    try:
        outcome = loop.run_until_complete(main())
    except (BackendUnreachable, LinkLost) as exc:
        connect_error = exc
        outcome = flight.outcome
        outcome.error = exc
    finally:
        with contextlib.suppress(Exception):
            loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()
        with contextlib.suppress(Exception):  # the link's figures (clock offset and rate, rates)
            meta["link_stats"] = dict(backend.link_stats())
            logw.write_meta(meta)
        from flightstack.runtime.attitude_thread import realtime_config, take_realtime_events

        rt = realtime_config()
        if rt.priority is not None or rt.lock_memory:  # what the attitude thread asked and got
            meta["realtime_requests"] = {
                "priority": rt.priority,
                "lock_memory": rt.lock_memory,
                "outcomes": [d for _, d in take_realtime_events()],
            }
            with contextlib.suppress(Exception):
                logw.write_meta(meta)
        logw.close()
    return judge(spec, outcome, log_path, connect_error, rows_dropped=logw.dropped_rows)


def judge(
    spec: Any,
    outcome: FlightOutcome,
    log_path: Path,
    connect_error: BaseException | None,
    *,
    rows_dropped: int | None = None,
) -> FlightResult:
    """The outcome line and exit code of a flight: 2 input > 3 backend > 1 > 0.

    Exit 3: backend unreachable, link lost. Exit 1: take-off failed, refused, stopped by the
    operator (land now or stop: "stopped by operator: landed" when it ended landed and
    disarmed), aborted, an unexpected failsafe, a mission that did not complete, a failed
    expectation, and a flight the report finds lost or incomplete (its failing whole-flight
    warnings: truth outside the geofence or far from the reference, never airborne, log rows
    dropped; flightstack/report/metrics.py FAILING_WARNINGS). Exit 0 only when none of these.
    The judgement reads the report's summary, never the backend's truth (house rule: truth is
    for logs and reports).

    ``rows_dropped``: the log writer's own count, used when LOG.meta.json does not name dropped
    rows (a full disk may also have kept the meta from being rewritten).
    """
    from flightstack.report.metrics import FAILING_WARNINGS

    if connect_error is not None:
        return FlightResult(
            outcome, log_path, None, [], EXIT_BACKEND, f"backend unreachable: {connect_error}"
        )
    summary: dict[str, Any] | None = None
    failures: list[str] = []
    try:
        summary, failures = evaluate_log(spec, str(log_path))
    except ConfigError as exc:
        failures = [f"could not evaluate the log: {exc}"]
    warnings: list[str] = []
    if summary is not None:
        wf = summary.get("whole_flight") or {}
        warnings = [str(w) for w in wf.get("warning_text") or []]
    if rows_dropped and not any(w.startswith("rows_dropped:") for w in warnings):
        warnings.append(f"rows_dropped: {rows_dropped} log rows could not be written (log writer)")
    problems = [w for w in warnings if w.split(":", 1)[0] in FAILING_WARNINGS]

    def result(code: int, message: str) -> FlightResult:
        if problems:
            message += "; " + "; ".join(problems)
            if code == EXIT_OK:
                code = EXIT_FAIL
        return FlightResult(outcome, log_path, summary, failures, code, message, warnings)

    expected_failsafe = getattr(spec.expect, "failsafe", None)
    if outcome.link_lost or isinstance(outcome.error, LinkLost):
        return result(EXIT_BACKEND, f"link lost: {outcome.error}")
    takeoff_failed = getattr(outcome, "takeoff_failed", None)
    if takeoff_failed:
        text = str(takeoff_failed)
        return result(EXIT_FAIL, text if text.startswith("take-off failed") else f"take-off failed: {text}")
    if outcome.refused:
        return result(EXIT_FAIL, f"refused: {outcome.refused}")
    operator_stop = getattr(outcome, "operator_stop", None)
    if operator_stop in ("land_now", "stop"):
        if getattr(outcome, "landed_disarmed", False):
            return result(EXIT_FAIL, "stopped by operator: landed")
        actions = ", ".join(getattr(outcome, "safe_actions", None) or []) or "none"
        return result(
            EXIT_FAIL,
            f"stopped by operator: {operator_stop.replace('_', ' ')}, not landed and disarmed "
            f"(ended in {outcome.end_mode}; safe path: {actions})",
        )
    if outcome.aborted:
        return result(EXIT_FAIL, f"aborted: {outcome.aborted}")
    unexpected = [f for f in outcome.failsafes if f != expected_failsafe]
    if expected_failsafe and expected_failsafe not in outcome.failsafes:
        failures.append(f"expected failsafe {expected_failsafe!r} did not happen")
    if unexpected:
        return result(EXIT_FAIL, "failsafe: " + ", ".join(unexpected))
    if not outcome.completed and not expected_failsafe:
        return result(EXIT_FAIL, f"mission did not complete (ended in {outcome.end_mode})")
    if failures:
        return result(EXIT_FAIL, "mission flown; expectations failed")
    if problems:
        return result(EXIT_FAIL, "mission flown, but the flight failed")
    msg = "mission completed; expectations held"
    if expected_failsafe:
        msg = f"expected failsafe {expected_failsafe!r} happened; expectations held"
    rates = outcome.stats.get("position", {}).get("rate_hz", math.nan)
    return result(EXIT_OK, msg + f" (position loop {rates:.0f} Hz)")


def evaluate_log(spec: Any, log_path: str) -> tuple[dict[str, Any] | None, list[str]]:
    """The report's summary of the flight plus the mission's expectations judged on it."""
    from flightstack.mission.expect import evaluate, windows_needed
    from flightstack.report.metrics import summarize_file

    # One streaming pass over the log for every window the expectations name (memory does not
    # grow with the flight's length).
    windows = [None, *windows_needed(spec.expect)]
    summaries, log_events = summarize_file(log_path, windows)
    events = [(e.t_s, e.event, e.detail) for e in log_events]
    return summaries[None], evaluate(spec.expect, summaries, events)
