"""``flightstack run``: load, validate, fly, log, judge, report."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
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
    seed = args.seed if args.seed is not None else (getattr(spec, "seed", None) or 0)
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
    )
    print(result.render())
    if args.report:
        from flightstack.report.cli import write_report

        write_report(str(log_path), args.report)
        print(f"report: {args.report}")
    return result.exit_code


class FlightResult:
    def __init__(
        self,
        outcome: FlightOutcome,
        log_path: Path,
        summary: dict[str, Any] | None,
        failures: list[str],
        exit_code: int,
        message: str,
    ) -> None:
        self.outcome = outcome
        self.log_path = log_path
        self.summary = summary
        self.failures = failures
        self.exit_code = exit_code
        self.message = message

    def render(self) -> str:
        lines = [self.message, f"log: {self.log_path}"]
        s = self.summary
        if s:
            r, a = s.get("rmse_m") or {}, s.get("avme_m") or {}
            if r:
                lines.append(
                    "estimate vs ref  RMSE x {x:.3f} y {y:.3f} z {z:.3f} m".format(**r)
                    + ("  AVME x {x:.3f} y {y:.3f} z {z:.3f} m".format(**a) if a else "")
                )
            rt = s.get("rmse_true_m")
            if rt:
                lines.append("truth vs ref     RMSE x {x:.3f} y {y:.3f} z {z:.3f} m".format(**rt))
        for f in self.failures:
            lines.append(f"expectation failed: {f}")
        return "\n".join(lines)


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
) -> FlightResult:
    """Fly ``spec`` and judge it. ``sim_config_hook`` (``SimConfig -> SimConfig``) adjusts the
    simulator's configuration (``flightstack sweep``); ``backend_out``, when given, receives the
    backend so a campaign's report can read what the simulator recorded after the flight."""
    from flightstack.log.writer import FlightLog, sha256_file
    from flightstack.runtime.build import build_components, open_backend, open_flow_source

    components = build_components(spec, uri)
    backend = open_backend(spec, uri, seed=seed, realtime=realtime, sim_config_hook=sim_config_hook)
    components.bind_backend(backend)  # position=vehicle: the estimator reads PX4's local position
    if backend_out is not None:
        backend_out.append(backend)
    flow_source = open_flow_source(flow_url) if flow_url else None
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
        logw.close()
    return judge(spec, outcome, log_path, connect_error)


def judge(
    spec: Any, outcome: FlightOutcome, log_path: Path, connect_error: BaseException | None
) -> FlightResult:
    """Exit code: 2 input > 3 backend > 1 failsafe/refusal/expectation > 0."""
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
    expected_failsafe = getattr(spec.expect, "failsafe", None)
    if outcome.link_lost or isinstance(outcome.error, LinkLost):
        return FlightResult(outcome, log_path, summary, failures, EXIT_BACKEND, f"link lost: {outcome.error}")
    if outcome.refused:
        return FlightResult(outcome, log_path, summary, failures, EXIT_FAIL, f"refused: {outcome.refused}")
    if outcome.aborted:
        return FlightResult(outcome, log_path, summary, failures, EXIT_FAIL, f"aborted: {outcome.aborted}")
    unexpected = [f for f in outcome.failsafes if f != expected_failsafe]
    if expected_failsafe and expected_failsafe not in outcome.failsafes:
        failures.append(f"expected failsafe {expected_failsafe!r} did not happen")
    if unexpected:
        return FlightResult(
            outcome, log_path, summary, failures, EXIT_FAIL, "failsafe: " + ", ".join(unexpected)
        )
    if not outcome.completed and not expected_failsafe:
        return FlightResult(
            outcome,
            log_path,
            summary,
            failures,
            EXIT_FAIL,
            f"mission did not complete (ended in {outcome.end_mode})",
        )
    if failures:
        return FlightResult(
            outcome, log_path, summary, failures, EXIT_FAIL, "mission flown; expectations failed"
        )
    msg = "mission completed; expectations held"
    if expected_failsafe:
        msg = f"expected failsafe {expected_failsafe!r} happened; expectations held"
    rates = outcome.stats.get("position", {}).get("rate_hz", math.nan)
    return FlightResult(
        outcome, log_path, summary, failures, EXIT_OK, msg + f" (position loop {rates:.0f} Hz)"
    )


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
