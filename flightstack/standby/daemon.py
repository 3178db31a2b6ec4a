"""``flightstack standby CONFIG``: the daemon a companion computer runs at boot.

It never arms on its own. In standby it keeps a monitoring connection to the vehicle (hardware
backends), reports status (socket ``status``, telemetry STATUSTEXT on each change), and runs the
standby checks continuously: link up, vehicle disarmed, RC present, IMU fresh, flow fresh (when a
flow source is configured). A flight starts only on

- the pilot's RC start switch (``[start_switch]``: channel, threshold, hold time; it must have
  been seen low first, see :mod:`.trigger`), or
- ``flightstack submit MISSION`` through the UNIX socket (:mod:`.protocol`),

and only when every standby check passes; the flight's own pre-arm checks then run once: a
refusal is reported (status, log, telemetry) and never retried into an arm. One flight at a time:
a submit during a flight is refused. After the flight the daemon returns to standby (the switch
must go low again before it can start the next one).

During a flight: the switch moved low, ``flightstack abort`` or SIGINT/SIGTERM (``systemctl stop``)
ask the flight to land (``Flight.operator("OPERATOR_LAND")``); ``flightstack pilot`` hands over to
the pilot (``OPERATOR_HAND_OVER``). A stop signal during a flight makes the daemon exit once the
flight has ended (landed); in standby it exits at once. Each flight gets its own log directory
(``flightstack.log.writer.create_flight_dir``) with a copy of the mission it flew; retention runs
after every flight.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightstack.core.errors import BackendError, BackendUnreachable, ConfigError, LinkLost
from flightstack.standby import protocol
from flightstack.standby.config import StandbyConfig, read_signing_key
from flightstack.standby.trigger import (
    StartSwitchState,
    SwitchAction,
    flight_ended,
    flight_started,
    switch_step,
)

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 15.0
RECONNECT_DELAY_S = 3.0
MONITOR_PERIOD_S = 0.05  # RC switch sampling in standby and in flight (20 Hz)
IMU_FRESH_S = 0.5
FLOW_FRESH_S = 1.0
SOCKET_MODE = 0o660


def rc_channel_norm(backend: Any, channel: int) -> float | None:
    """The RC channel ``channel`` (1-based) in 0..1, or None when the backend has no RC or does not
    report raw channels. Backends offer raw channels as ``rc_channels_norm`` (a tuple, or a
    callable returning one); RC lost (``rc.present`` False) is None."""
    rc = backend.rc.get() if hasattr(backend, "rc") else None
    if rc is None or not rc.present:
        return None
    chans = getattr(backend, "rc_channels_norm", None)
    if callable(chans):
        chans = chans()
    if not chans or len(chans) < channel:
        return None
    v = float(chans[channel - 1])
    return v if math.isfinite(v) else None


class StandbyDaemon:
    """See the module docstring. ``switch_source`` replaces the backend's RC channel reading
    (tests on the in-process simulator, which has no RC channels)."""

    def __init__(
        self, cfg: StandbyConfig, *, switch_source: Callable[[], float | None] | None = None
    ) -> None:
        self.cfg = cfg
        self.signing_key = read_signing_key(cfg.signing_key_file) if cfg.signing_key_file else None
        #: the key per link, as ``[signing] links`` says (None: that link is not signed)
        self._keys = {
            k: self.signing_key if k in cfg.signing_links else None for k in ("vehicle", "telemetry", "flow")
        }
        self._switch_source = switch_source
        self.state = "starting"
        self.detail = ""
        self.checks_failed: list[str] = []
        self.flights = 0
        self.last_result: dict[str, Any] | None = None
        self.current: dict[str, Any] | None = None
        self._flight: Any = None
        self._stop = asyncio.Event()
        self._start_req: asyncio.Queue[tuple[str, str, str]] = asyncio.Queue(maxsize=1)
        self._exit_after_flight = False
        self._rt_pending: list[tuple[str, str]] = []  # memory lock outcome for the next flight's log
        self._stop_signals = 0  # during the current flight
        self._kill_signals = 0
        self._switch = StartSwitchState()
        self._monitor_backend: Any = None
        self._monitor_flow: Any = None
        self._telemetry: Any = None
        self._group_gid = protocol.group_id(cfg.socket_group)
        self.refused_peers = 0
        self._started_s = time.monotonic()

    # ------------------------------------------------------------------ status
    def _set_state(self, state: str, detail: str = "") -> None:
        if (state, detail) != (self.state, self.detail):
            self.state, self.detail = state, detail
            log.warning("standby: %s%s", state, f" ({detail})" if detail else "")
            if self._telemetry is not None:
                self._telemetry.text(f"standby: {state} {detail}".strip(), "info")

    def status(self) -> dict[str, Any]:
        return {
            "ok": True,
            "state": self.state,
            "detail": self.detail,
            "checks_failed": list(self.checks_failed),
            "flights": self.flights,
            "current": self.current,
            "last_result": self.last_result,
            "backend": self.cfg.backend,
            "log_dir": self.cfg.log_dir,
            "uptime_s": round(time.monotonic() - self._started_s, 1),
        }

    # ------------------------------------------------------------------ socket
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            sock = writer.get_extra_info("socket")
            peer = protocol.peer_credentials(sock)
            if not protocol.allowed(peer, group_gid=self._group_gid):
                self.refused_peers += 1
                log.warning("standby: refused uid %d (not in group %s)", peer.uid, self.cfg.socket_group)
                writer.write(
                    protocol.encode(
                        {"ok": False, "error": f"uid {peer.uid} is not in group {self.cfg.socket_group!r}"}
                    )
                )
                return
            try:
                async with asyncio.timeout(5.0):
                    line = await reader.readline()
            except (TimeoutError, ValueError):
                writer.write(protocol.encode({"ok": False, "error": "request too slow or too long"}))
                return
            try:
                req = protocol.decode_request(line)
            except ValueError as exc:
                writer.write(protocol.encode({"ok": False, "error": str(exc)}))
                return
            writer.write(protocol.encode(self._answer(req, peer.uid)))
        finally:
            with contextlib.suppress(OSError):
                await writer.drain()
                writer.close()

    def _answer(self, req: dict[str, Any], uid: int) -> dict[str, Any]:
        cmd = req["cmd"]
        if cmd == "status":
            return self.status()
        if cmd == "abort":
            if self._flight is None:
                return {"ok": False, "error": "no flight to abort"}
            self._operator("OPERATOR_LAND", f"abort by uid {uid}")
            return {"ok": True, "action": "landing"}
        if cmd == "pilot":
            if self._flight is None:
                return {"ok": False, "error": "no flight to hand over"}
            self._operator("OPERATOR_HAND_OVER", f"hand over by uid {uid}")
            return {"ok": True, "action": "hand_over"}
        # submit
        if self._flight is not None or self.state == "flying" or not self._start_req.empty():
            return {"ok": False, "error": "a flight is in progress: one flight at a time"}
        if len(req["mission"].encode("utf-8")) > protocol.MAX_REQUEST_B:
            return {"ok": False, "error": "mission above 1 MiB"}
        err = self._validate_mission_text(req["name"], req["mission"])
        if err:
            return {"ok": False, "error": err}
        if self.checks_failed:
            return {"ok": False, "error": "standby checks failed: " + ", ".join(self.checks_failed)}
        self._start_req.put_nowait(("submit", req["name"], req["mission"]))
        return {"ok": True, "action": "starting", "mission": req["name"]}

    def _validate_mission_text(self, name: str, text: str) -> str:
        import tempfile

        from flightstack.mission.schema import load_mission

        with tempfile.TemporaryDirectory() as td:
            p = Path(td) / (Path(name).name or "mission.yaml")
            p.write_text(text, encoding="utf-8")
            try:
                load_mission(p)
            except ConfigError as exc:
                return f"invalid mission: {exc}".replace(str(p), Path(name).name)
        return ""

    def _operator(self, command: str, why: str) -> None:
        f = self._flight
        if f is None:
            return
        log.warning("standby: %s (%s)", command, why)
        f.operator(command)
        f.event(f._t_rel() if hasattr(f, "_t_rel") else 0.0, "operator", f"{command} {why}")

    # ------------------------------------------------------------------ signals
    def _on_stop_signal(self) -> None:
        """SIGINT/SIGTERM (``systemctl stop``): in standby exit now; in a flight land, then exit; a
        second one during the same flight ends it at once through the flight's safe path."""
        f = self._flight
        if f is None:
            self._stop.set()
            return
        self._stop_signals += 1
        if self._stop_signals == 1:
            self._exit_after_flight = True
            self._operator("OPERATOR_LAND", "stop signal: landing, then exit")
        else:
            log.warning("standby: second stop signal: ending the flight through its safe path")
            f.request_stop("second stop signal")

    def _on_kill_signal(self) -> None:
        """SIGUSR2, as ``flightstack run``: once asks to kill the motors, again confirms."""
        if self._flight is None:
            return
        self._kill_signals += 1
        cmd = "OPERATOR_KILL" if self._kill_signals % 2 == 1 else "OPERATOR_KILL_CONFIRM"
        self._operator(cmd, "SIGUSR2")

    def _install_signals(self) -> None:
        """Once for the daemon's life: every flight runs with ``install_signals=False`` and gets
        the signals through :meth:`_operator` / ``Flight.request_stop``."""
        loop = asyncio.get_running_loop()
        for sig, handler in (
            (signal.SIGINT, self._on_stop_signal),
            (signal.SIGTERM, self._on_stop_signal),
            (signal.SIGUSR1, lambda: self._operator("OPERATOR_HAND_OVER", "SIGUSR1")),
            (signal.SIGUSR2, self._on_kill_signal),
        ):
            with contextlib.suppress(RuntimeError, ValueError):
                loop.add_signal_handler(sig, handler)

    # ------------------------------------------------------------------ main
    async def serve(self) -> int:
        from flightstack.runtime.attitude_thread import configure_realtime
        from flightstack.telemetry import TelemetryLink

        configure_realtime(self.cfg.rt_priority, self.cfg.lock_memory)
        self._lock_memory()

        if self.cfg.telemetry is not None:
            t = self.cfg.telemetry
            self._telemetry = TelemetryLink(
                t.url,
                rate_hz=t.rate_hz,
                system_id=t.system_id,
                component_id=t.component_id,
                signing_key=self._keys["telemetry"],
            )
        server = await self._open_socket()
        self._install_signals()
        self._set_state("standby", "no flight requested")
        try:
            while not self._stop.is_set():
                req = await self._standby_until_start()
                if req is None:
                    break
                await self._fly(*req)
                if self._exit_after_flight:
                    break
        finally:
            server.close()
            with contextlib.suppress(Exception):
                await server.wait_closed()
            await self._close_monitor()
            with contextlib.suppress(OSError):
                os.unlink(self.cfg.socket_path)
            if self._telemetry is not None:
                self._telemetry.text("standby: exiting")
                self._telemetry.close()
        return 0

    def _lock_memory(self) -> None:
        """mlockall(MCL_CURRENT) in standby (at start and after each flight: the pages a flight
        added), never as a flight begins; the outcome goes into the next flight's events."""
        from flightstack.runtime.attitude_thread import lock_memory_now, take_realtime_events

        lock_memory_now()
        self._rt_pending = take_realtime_events()

    async def _open_socket(self) -> asyncio.AbstractServer:
        p = Path(self.cfg.socket_path)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            if p.is_socket():
                p.unlink()  # a stale socket of a previous run
            server = await asyncio.start_unix_server(
                self._handle, path=str(p), limit=protocol.MAX_REQUEST_B + 2
            )
            os.chmod(p, SOCKET_MODE)
            if self._group_gid is not None:
                with contextlib.suppress(PermissionError):
                    os.chown(p, -1, self._group_gid)
        except OSError as exc:
            raise ConfigError(f"cannot open the control socket: {exc.strerror or exc}", str(p)) from None
        return server

    # ------------------------------------------------------------------ standby
    def _is_sim(self) -> bool:
        from flightstack.runtime.backends import parse_backend_uri

        return parse_backend_uri(self.cfg.backend).is_sim

    async def _open_monitor(self) -> None:
        from flightstack.runtime.backends import parse_backend_uri
        from flightstack.runtime.build import open_backend_for_probe

        uri = parse_backend_uri(self.cfg.backend)
        b = open_backend_for_probe(uri, signing_key=self._keys["vehicle"])
        flow = self._make_flow_source() if self.cfg.flow else None
        try:
            async with asyncio.timeout(CONNECT_TIMEOUT_S):
                await b.connect()
                if flow is not None:
                    await flow.connect()
        except (TimeoutError, OSError, BackendError) as exc:
            with contextlib.suppress(Exception):
                await b.close()
            if flow is not None:
                flow.close()
            raise BackendUnreachable(f"{self.cfg.backend}: {exc or type(exc).__name__}") from None
        self._monitor_backend = b
        self._monitor_flow = flow

    async def _close_monitor(self) -> None:
        b, self._monitor_backend = self._monitor_backend, None
        f, self._monitor_flow = self._monitor_flow, None
        if b is not None:
            with contextlib.suppress(Exception):
                async with asyncio.timeout(3.0):
                    await b.close()
        if f is not None:
            with contextlib.suppress(Exception):
                f.close()

    def _make_flow_source(self) -> Any:
        from drivers.px4flow_mavlink import Px4FlowMavlinkSource

        assert self.cfg.flow is not None
        loop = asyncio.get_running_loop()
        return Px4FlowMavlinkSource(
            self.cfg.flow,
            loop.time,
            system_id=self.cfg.flow_system_id,
            component_id=self.cfg.flow_component_id,
            signing_key=self._keys["flow"],
        )

    def _standby_checks(self, now_s: float) -> list[str]:
        b = self._monitor_backend
        if b is None:
            return [] if self._is_sim() else ["vehicle not connected"]
        failed: list[str] = []
        link = b.link.get()
        if link is None or not link.connected:
            failed.append("link down")
        elif link.armed:
            failed.append("vehicle already armed")
        rc = b.rc.get()
        if rc is None or not rc.present:
            failed.append("no RC")
        imu = b.imu.get()
        if imu is None or now_s - imu.timestamp_s > IMU_FRESH_S:
            failed.append("IMU not fresh")
        src = self._monitor_flow
        if src is not None:
            fl = src.flow.get()
            if fl is None or now_s - fl.timestamp_s > FLOW_FRESH_S:
                failed.append("flow not fresh")
        return failed

    def _switch_value(self, backend: Any) -> float | None:
        sw = self.cfg.start_switch
        if sw is None:
            return None
        if self._switch_source is not None:
            return self._switch_source()
        return rc_channel_norm(backend, sw.channel) if backend is not None else None

    async def _standby_until_start(self) -> tuple[str, str, str] | None:
        """Monitor until a start request (switch or submit) with all checks passing, or a stop."""
        loop = asyncio.get_running_loop()
        tasks: list[asyncio.Task[Any]] = []
        next_try = 0.0
        try:
            while not self._stop.is_set():
                now = loop.time()
                if self._monitor_backend is None and not self._is_sim() and now >= next_try:
                    # while connecting (up to CONNECT_TIMEOUT_S) status says so and submit is refused
                    self.checks_failed = ["vehicle not connected"]
                    self._set_state("standby", f"connecting to {self.cfg.backend}")
                    try:
                        await self._open_monitor()
                        mb: Any = self._monitor_backend
                        tasks = [loop.create_task(mb.run())]
                        if self._monitor_flow is not None:
                            tasks.append(loop.create_task(self._monitor_flow.run()))
                    except BackendUnreachable as exc:
                        self._set_state("standby", f"vehicle unreachable: {exc}")
                        next_try = now + RECONNECT_DELAY_S
                for t in list(tasks):
                    if t.done():
                        why = None if t.cancelled() else t.exception()
                        self._set_state("standby", f"link lost: {why}")
                        for u in tasks:
                            u.cancel()
                        tasks = []
                        await self._close_monitor()
                        next_try = now + RECONNECT_DELAY_S
                        break
                self.checks_failed = self._standby_checks(now)
                if self.checks_failed:
                    self._set_state("standby", "checks failed: " + ", ".join(self.checks_failed))
                else:
                    self._set_state("ready", "waiting for the start switch or a submit")
                if self._telemetry is not None:
                    self._telemetry.maybe_heartbeat()
                action = switch_step(
                    self._switch,
                    self._switch_value(self._monitor_backend),
                    now,
                    threshold=self.cfg.start_switch.threshold if self.cfg.start_switch else 1.0,
                    hold_s=self.cfg.start_switch.hold_s if self.cfg.start_switch else 0.0,
                )
                if action is SwitchAction.START and self.cfg.start_switch is not None:
                    if self.checks_failed:
                        self._set_state("standby", "start switch ignored: " + ", ".join(self.checks_failed))
                        flight_ended(self._switch)  # must go low again: never retried into an arm
                    else:
                        p = self.cfg.mission_path(self.cfg.start_switch.mission)
                        try:
                            return ("switch", p.name, p.read_text(encoding="utf-8"))
                        except OSError as exc:
                            self._set_state("standby", f"cannot read {p}: {exc.strerror}")
                            flight_ended(self._switch)
                with contextlib.suppress(asyncio.QueueEmpty):
                    return self._start_req.get_nowait()
                try:
                    async with asyncio.timeout(MONITOR_PERIOD_S):
                        await self._stop.wait()
                except TimeoutError:
                    pass
            return None
        finally:
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(BaseException):
                    await t
            await self._close_monitor()

    # ------------------------------------------------------------------ flight
    async def _fly(self, source: str, name: str, text: str) -> None:
        from flightstack.log.writer import (
            FlightLog,
            apply_retention,
            create_flight_dir,
            flight_log_path,
            safe_name,
            sha256_file,
        )
        from flightstack.mission.schema import load_mission
        from flightstack.runtime.app import Flight
        from flightstack.runtime.attitude_thread import take_realtime_events
        from flightstack.runtime.backends import parse_backend_uri
        from flightstack.runtime.build import build_components, open_backend
        from flightstack.runtime.run import judge
        from flightstack.telemetry import TappedLog

        loop = asyncio.get_running_loop()
        self.state = "flying"
        flight_started(self._switch, by_switch=source == "switch")
        fdir: Path | None = None
        try:
            fdir = create_flight_dir(self.cfg.log_dir, Path(name).stem)
            mpath = fdir / ("mission-" + safe_name(Path(name).stem) + ".yaml")
            mpath.write_text(text, encoding="utf-8")
            spec = load_mission(mpath)
            uri = parse_backend_uri(self.cfg.backend)
            components = build_components(spec, uri)
            backend = open_backend(spec, uri, seed=0, realtime=True, signing_key=self._keys["vehicle"])
            flow = self._make_flow_source() if self.cfg.flow else None
            log_path = flight_log_path(fdir)
            logw = FlightLog(log_path, truth=backend.truth() is not None)
        except (ConfigError, OSError) as exc:
            self.last_result = {
                "mission": name,
                "source": source,
                "exit_code": 2,
                "message": f"not flown: {exc}",
            }
            self._set_state("standby", f"flight not started: {exc}")
            flight_ended(self._switch)
            return
        meta: dict[str, Any] = {
            "backend": self.cfg.backend,
            "flow": self.cfg.flow,
            "seed": 0,
            "realtime": True,
            "mission_file": mpath.name,
            "mission_sha256": sha256_file(mpath),
            "mission": spec,
            "parameters": components.describe(),
            "started_by": source,
            "standby_config": self.cfg.path,
        }
        logw.write_meta(meta)
        writer: Any = TappedLog(logw, self._telemetry) if self._telemetry is not None else logw
        flight = Flight(
            backend=backend,
            components=components,
            log_writer=writer,
            flow_source=flow,
            realtime=True,
            status=False,
            install_signals=False,  # ours stay installed for the daemon's life
        )
        self.current = {"mission": name, "source": source, "log": str(log_path)}
        self._set_state("flying", f"{name} ({source})")
        connect_error: BaseException | None = None
        try:
            try:
                async with asyncio.timeout(CONNECT_TIMEOUT_S):
                    await backend.connect()
                    if flow is not None:
                        await flow.connect()
            except (TimeoutError, OSError, BackendError) as exc:
                raise BackendUnreachable(f"{self.cfg.backend}: {exc or type(exc).__name__}") from None
            if self._stop.is_set():  # a stop signal while connecting: never arm, just exit
                raise BackendUnreachable("stop signal before the flight started: not flown")
            self._flight = flight
            self._stop_signals = self._kill_signals = 0
            for kind, detail in self._rt_pending:  # the memory lock made in standby
                flight.event(0.0, kind, detail)
            task = loop.create_task(flight.run())
            while not task.done():
                for kind, detail in take_realtime_events():  # the attitude thread's requests
                    flight.event(flight._t_rel(), kind, detail)
                v = self._switch_value(backend)
                if (
                    switch_step(self._switch, v, loop.time(), threshold=self._threshold(), hold_s=0.0)
                    is SwitchAction.LAND
                ):
                    self._operator("OPERATOR_LAND", "start switch moved low")
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(MONITOR_PERIOD_S):
                        await asyncio.shield(task)
            outcome = task.result()
        except (BackendUnreachable, LinkLost) as exc:
            connect_error = exc
            outcome = flight.outcome
            outcome.error = exc
        finally:
            self._flight = None
            with contextlib.suppress(Exception):
                async with asyncio.timeout(3.0):
                    await backend.close()
            if flow is not None:
                with contextlib.suppress(Exception):
                    flow.close()
            logw.close()
        result = judge(spec, outcome, log_path, connect_error)
        self.flights += 1
        self.last_result = {
            "mission": name,
            "source": source,
            "exit_code": result.exit_code,
            "message": result.message,
            "log": str(log_path),
        }
        meta.update(outcome=result.message, exit_code=result.exit_code)
        logw.write_meta(meta)
        if self._telemetry is not None:
            self._telemetry.text(f"flight: {result.message}", "info" if result.exit_code == 0 else "warning")
        removed = apply_retention(
            self.cfg.log_dir,
            keep_flights=self.cfg.keep_flights,
            max_total_b=int(self.cfg.max_total_mb * 1e6) if self.cfg.max_total_mb else None,
            protect=fdir,
        )
        if removed:
            log.warning("log retention removed %d old flight(s)", len(removed))
        self.current = None
        if self.cfg.lock_memory:
            self._lock_memory()
        flight_ended(self._switch)
        self._set_state("standby", f"last flight: {result.message}")

    def _threshold(self) -> float:
        return self.cfg.start_switch.threshold if self.cfg.start_switch else 1.0


def standby_main(config_path: str) -> int:
    """``flightstack standby CONFIG``: exit 0 on a stop signal, 2 on an invalid config."""
    from flightstack.standby.config import load_config

    cfg = load_config(config_path)
    if not logging.getLogger().handlers or logging.getLogger().level > logging.WARNING:
        logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    loop = asyncio.new_event_loop()
    try:
        daemon = StandbyDaemon(cfg)
        try:
            return loop.run_until_complete(daemon.serve())
        except KeyboardInterrupt:
            # our handlers stay installed for the daemon's life; a SIGINT that still reaches
            # Python's default handler (before serve() installed them) is a plain stop
            return 0
    finally:
        with contextlib.suppress(Exception):
            loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()
