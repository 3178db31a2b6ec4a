"""``flightstack probe BACKEND``: connect, command nothing, print what the vehicle reports.

The first thing to run on a new serial cable or radio: attitude (deg), rates, battery, RC,
status, flow and range where present, and link statistics (message rates, errors, dropped
frames). ``--json`` prints one object and nothing else on standard output.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
from typing import Any

from flightstack.core.errors import BackendError, BackendUnreachable
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.clock import LockstepEventLoop

CONNECT_TIMEOUT_S = 10.0


def _deg(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else round(math.degrees(x), 3)


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x


def probe_main(args: argparse.Namespace) -> int:
    from flightstack.runtime.build import open_backend_for_probe, open_flow_source

    uri = parse_backend_uri(args.backend)
    backend = open_backend_for_probe(uri)
    flow_source = open_flow_source(args.flow) if args.flow else None
    seconds = float(args.seconds)

    async def main() -> dict[str, Any]:
        try:
            async with asyncio.timeout(CONNECT_TIMEOUT_S):
                await backend.connect()
                if flow_source is not None:
                    await flow_source.connect()
        except TimeoutError:
            raise BackendUnreachable(
                f"no answer from {args.backend} within {CONNECT_TIMEOUT_S:.0f} s"
            ) from None
        except OSError as exc:
            raise BackendUnreachable(f"cannot open {args.backend}: {exc}") from None
        try:
            async with asyncio.TaskGroup() as tg:
                tasks = [tg.create_task(backend.run())]
                if flow_source is not None:
                    tasks.append(tg.create_task(flow_source.run()))
                await asyncio.sleep(seconds)
                for t in tasks:
                    t.cancel()
        finally:
            with contextlib.suppress(BackendError, OSError, TimeoutError):
                async with asyncio.timeout(2.0):
                    await backend.close()
        return _report(backend, flow_source, seconds)

    loop: asyncio.AbstractEventLoop = LockstepEventLoop() if uri.is_sim else asyncio.new_event_loop()
    try:
        out = loop.run_until_complete(main())
    finally:
        loop.close()
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        _print_table(out)
    return 0


def _report(backend: Any, flow_source: Any, seconds: float) -> dict[str, Any]:
    imu = backend.imu.get()
    bat = backend.battery.get()
    rc = backend.rc.get()
    link = backend.link.get()
    fs = flow_source if flow_source is not None else backend
    flow = fs.flow.get()
    rng = fs.range.get()
    stats = dict(backend.link_stats())
    if flow_source is not None:
        stats.update({f"flow_{k}": v for k, v in flow_source.stats().items()})
    rates = {k[:-3] if k.endswith("_hz") else k: round(v, 2) for k, v in stats.items() if k.endswith("_hz")}
    out: dict[str, Any] = {
        "backend": backend.name,
        "seconds": seconds,
        "roll_deg": _deg(imu.roll_rad) if imu else None,
        "pitch_deg": _deg(imu.pitch_rad) if imu else None,
        "yaw_deg": _deg(imu.yaw_rad) if imu else None,
        "rates_deg_s": [_deg(imu.rate_x_rad_s), _deg(imu.rate_y_rad_s), _deg(imu.rate_z_rad_s)]
        if imu
        else None,
        "acc_m_s2": [_num(imu.acc_x_m_s2), _num(imu.acc_y_m_s2), _num(imu.acc_z_m_s2)] if imu else None,
        "battery_v": _num(bat.voltage_v) if bat else None,
        "rc": None
        if rc is None
        else {
            "roll": rc.roll_norm,
            "pitch": rc.pitch_norm,
            "yaw": rc.yaw_norm,
            "throttle": rc.throttle_norm,
            "override": rc.override,
            "present": rc.present,
        },
        "status": None
        if link is None
        else {
            "connected": link.connected,
            "armed": link.armed,
            "autonomy_accepted": link.autonomy_accepted,
            "vehicle_mode": link.vehicle_mode,
            "emergency": link.emergency,
            "detail": link.detail,
        },
        "flow": None
        if flow is None
        else {
            "quality": flow.quality,
            "integration_time_s": flow.integration_time_s,
            "integrated_x_rad": flow.integrated_x_rad,
            "integrated_y_rad": flow.integrated_y_rad,
            "distance_m": flow.distance_m,
        },
        "range_m": _num(rng.distance_m) if rng else None,
        "rates_hz": rates,
        "link": {k: v for k, v in stats.items() if not k.endswith("_hz")},
    }
    return out


def _print_table(out: dict[str, Any]) -> None:
    def f(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.3f}"
        return str(v)

    print(f"backend   {out['backend']}  ({out['seconds']:.1f} s)")
    print(
        f"attitude  roll {f(out['roll_deg'])} deg  pitch {f(out['pitch_deg'])} deg  "
        f"yaw {f(out['yaw_deg'])} deg"
    )
    if out["rates_deg_s"]:
        print("rates     " + "  ".join(f(v) for v in out["rates_deg_s"]) + " deg/s")
    print(f"battery   {f(out['battery_v'])} V")
    if out["rc"]:
        rc = out["rc"]
        print(
            f"rc        roll {rc['roll']:+.2f} pitch {rc['pitch']:+.2f} yaw {rc['yaw']:+.2f} "
            f"throttle {rc['throttle']:.2f} override {rc['override']} present {rc['present']}"
        )
    if out["status"]:
        s = out["status"]
        print(
            f"status    connected {s['connected']} armed {s['armed']} autonomy {s['autonomy_accepted']} "
            f"mode {s['vehicle_mode'] or '-'} emergency {s['emergency']} {s['detail']}"
        )
    if out["flow"]:
        fl = out["flow"]
        print(f"flow      quality {fl['quality']} distance {f(fl['distance_m'])} m")
    print(f"range     {f(out['range_m'])} m")
    print("rates     " + "  ".join(f"{k} {v:.1f} Hz" for k, v in out["rates_hz"].items()))
    if out["link"]:
        print("link      " + "  ".join(f"{k} {f(v)}" for k, v in out["link"].items()))
