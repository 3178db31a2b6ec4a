"""Harness for the PX4 integration tests: the simulated PX4 vehicle as its own process on real
loopback UDP, and a small hover controller that stands in for the stack's position loop.

The controller is test equipment, not the stack's UDE controller: it closes altitude (and, with
the vehicle's own position estimate, horizontal position) around the backend's streams so the
backend can be exercised in flight. ``time.monotonic`` is shared by processes on one machine, so
the vehicle's event log (every setpoint it received, every mode change) is on the test's clock.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.px4_backend import Px4Backend
from drivers.px4_watchdog import free_udp_port, open_mavlink
from flightstack.core.errors import CommandRejected
from flightstack.core.types import AttitudeThrustCommand

REPO = Path(__file__).resolve().parents[3]
START_TIMEOUT_S = 60.0  # a fresh clone compiles the plant kernel on the first start
G = 9.80665
MASS_KG = 0.675  # nominal Hummingbird (sim_backend.config "hummingbird"); the plant is 10 % heavier
LOOP_HZ = 50.0


@dataclass
class VehicleProc:
    proc: subprocess.Popen[bytes]
    port: int
    flow_port: int | None
    log_path: Path
    stderr_path: Path

    @property
    def url(self) -> str:
        """The backend's MAVSDK URL for this vehicle."""
        return f"udpin://127.0.0.1:{self.port}"

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        if not self.log_path.exists():
            return out
        for line in self.log_path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # the last line may be half written
            if kind is None or rec.get("event") == kind:
                out.append(rec)
        return out

    def mode_changes(self) -> list[dict[str, Any]]:
        return [e for e in self.events("mode")]

    def take_over(self) -> None:
        """The RC pilot flips the mode switch (SIGUSR1)."""
        self.proc.send_signal(signal.SIGUSR1)

    def hand_back(self) -> None:
        """The RC pilot flips the offboard switch back on (SIGUSR2)."""
        self.proc.send_signal(signal.SIGUSR2)

    def kill(self) -> None:
        """The vehicle process dies on the spot: no goodbye on the link."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5.0)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.kill()


def spawn_vehicle(
    tmp_path: Path,
    *,
    params: dict[str, float] | None = None,
    position_estimate: bool = False,
    rc: bool = True,
    flow: bool = False,
    pilot: Sequence[str] = (),
    seed: int = 0,
    signing_key: bytes | None = None,
    extra: Sequence[str] = (),
) -> VehicleProc:
    port = free_udp_port()
    flow_port = free_udp_port() if flow else None
    log_path = tmp_path / f"vehicle-{port}.jsonl"
    err_path = tmp_path / f"vehicle-{port}.stderr"
    cmd = [
        sys.executable,
        "-m",
        "sim_backend.mavlink_vehicle",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--event-log",
        str(log_path),
        "--seed",
        str(seed),
    ]
    if flow_port is not None:
        cmd += ["--flow", f"udpout:127.0.0.1:{flow_port}"]
    for name, value in (params or {}).items():
        cmd += ["--param", f"{name}={value}"]
    for p in pilot:
        cmd += ["--pilot", p]
    if position_estimate:
        cmd.append("--position-estimate")
    if signing_key is not None:
        cmd += ["--signing-key", signing_key.hex()]
    if not rc:
        cmd.append("--no-rc")
    cmd += list(extra)
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=err)
    v = VehicleProc(proc, port, flow_port, log_path, err_path)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"vehicle exited with {proc.returncode}: {err_path.read_text()[-2000:]}")
        if v.events("start"):
            return v
        time.sleep(0.05)
    v.kill()
    raise RuntimeError("vehicle did not start")


# ----------------------------------------------------------------------------- height sources


class SonarHeight:
    """Height from the simulated PX4FLOW's DISTANCE_SENSOR (the companion setup: PX4 has no
    position). Polled without blocking; vertical speed by a low-passed finite difference."""

    def __init__(self, flow_port: int) -> None:
        self.conn = open_mavlink(f"udpin:127.0.0.1:{flow_port}", source_system=245, source_component=197)
        self.z_m: float | None = None
        self.vz_m_s = 0.0
        self._t = 0.0

    def poll(self) -> None:
        while True:
            msg = self.conn.recv_msg()
            if msg is None:
                return
            if msg.get_type() != "DISTANCE_SENSOR":
                continue
            d = msg.current_distance / 100.0
            t = time.monotonic()
            z = -d
            if self.z_m is not None and t > self._t:
                v = (z - self.z_m) / (t - self._t)
                self.vz_m_s += 0.5 * (max(-3.0, min(3.0, v)) - self.vz_m_s)
            self.z_m, self._t = z, t

    def state(self) -> tuple[float, float, float, float, float, float] | None:
        self.poll()
        if self.z_m is None:
            return None
        return (0.0, 0.0, self.z_m, 0.0, 0.0, self.vz_m_s)  # level: no horizontal control

    def close(self) -> None:
        self.conn.close()


def vehicle_position(
    backend: Px4Backend,
) -> Callable[[], tuple[float, float, float, float, float, float] | None]:
    """Position from PX4's own estimate (LOCAL_POSITION_NED through ``backend.local_position``)."""

    def read() -> tuple[float, float, float, float, float, float] | None:
        s = backend.local_position.get()
        return None if s is None else (s.x_m, s.y_m, s.z_m, s.vx_m_s, s.vy_m_s, s.vz_m_s)

    return read


# ----------------------------------------------------------------------------- controller


@dataclass
class HoverController:
    """PD + I on height, PD on horizontal position (when the source has one); NED, yaw 0."""

    source: Callable[[], tuple[float, float, float, float, float, float] | None]
    horizontal: bool = True
    mass_kg: float = MASS_KG
    kz: float = 6.0
    kvz: float = 4.0
    # small: the backends here map thrust with the online hover estimate (conftest), which removes
    # most of the steady error by itself
    kiz: float = 1.5
    kxy: float = 1.2
    kvxy: float = 1.8
    iz: float = 0.0
    log: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, z

    def command(self, now_s: float, z_ref: float, dt_s: float) -> AttitudeThrustCommand:
        st = self.source()
        if st is None:
            return AttitudeThrustCommand(now_s, 0.0, 0.0, 0.0, 0.0)
        x, y, z, vx, vy, vz = st
        self.log.append((now_s, x, y, z))
        ez = z_ref - z
        if z < -0.3 and abs(ez) < 0.5:  # airborne and near the setpoint only (anti-windup)
            self.iz = max(-2.0, min(2.0, self.iz + self.kiz * ez * dt_s))
        az = self.kz * ez - self.kvz * vz + self.iz  # NED: negative = up
        roll = pitch = 0.0
        if self.horizontal:
            ax = -self.kxy * x - self.kvxy * vx
            ay = -self.kxy * y - self.kvxy * vy
            pitch = max(-0.3, min(0.3, -ax / G))
            roll = max(-0.3, min(0.3, ay / G))
        thrust = self.mass_kg * (G - az) / (math.cos(roll) * math.cos(pitch))
        return AttitudeThrustCommand(now_s, roll, pitch, 0.0, max(0.0, thrust))


async def fly(
    backend: Px4Backend,
    ctrl: HoverController,
    seconds: float,
    z_ref: Callable[[float], float],
    *,
    stop: Callable[[], bool] | None = None,
) -> None:
    """Stream setpoints at :data:`LOOP_HZ` for ``seconds`` (``z_ref`` of time since start)."""
    t0 = time.monotonic()
    period = 1.0 / LOOP_HZ
    k = 0
    while True:
        now = time.monotonic()
        if now - t0 >= seconds or (stop is not None and stop()):
            return
        await backend.send_attitude(ctrl.command(now, z_ref(now - t0), period))
        k += 1
        delay = t0 + k * period - time.monotonic()
        await asyncio.sleep(max(0.0, delay))


def takeoff_profile(z_final: float, ramp_s: float = 2.0) -> Callable[[float], float]:
    """A height ramp; the backend's ``arm()`` has already waited out PX4's spool-up."""
    return lambda t: z_final * min(1.0, t / ramp_s)


async def land_and_disarm(backend: Px4Backend, ctrl: HoverController, *, timeout_s: float = 12.0) -> None:
    """Descend at 0.4 m/s past the ground, idle on it, then disarm (retrying until PX4 agrees)."""
    st = ctrl.source()
    z0 = st[2] if st is not None else 0.0
    t0 = time.monotonic()

    def on_ground() -> bool:
        s = ctrl.source()
        return s is not None and s[2] > -0.04 and abs(s[5]) < 0.15

    await fly(backend, ctrl, timeout_s, lambda t: min(0.3, z0 + 0.4 * t), stop=on_ground)
    t_idle = time.monotonic()
    while time.monotonic() - t0 < timeout_s + 5.0:
        await backend.send_attitude(AttitudeThrustCommand(time.monotonic(), 0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(1.0 / LOOP_HZ)
        if time.monotonic() - t_idle > 0.4:
            try:
                await backend.disarm()
                return
            except CommandRejected:
                continue
    raise TimeoutError("vehicle did not land and disarm")


async def wait_for(pred: Callable[[], bool], timeout_s: float, poll_s: float = 0.005) -> float:
    """Wait until ``pred()``; returns the monotonic time it became true, TimeoutError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return time.monotonic()
        await asyncio.sleep(poll_s)
    raise TimeoutError("condition not met in time")
