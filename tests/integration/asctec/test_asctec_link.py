"""AsctecBackend against the AscTec emulator over a real, paced pty (emulator in its own process).

One scenario per interface: LL at 57600 baud, ETH HL at 921600 baud.
connect -> probe values (attitude, battery, RC decoded right; SIGUSR1 flips the serial-enable
switch) -> arm (AscTec stick sequence / MOTORS packet) -> hover commands -> the pilot switches
serial-enable off mid-flight (commands stop within one poll cycle, manual reported, no resume
until resume_control) -> RC loss (emergency) -> the pty closes mid-flight (LinkLost).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

import pytest

from drivers.asctec_backend import AsctecBackend
from flightstack.core.errors import LinkLost
from flightstack.core.types import AttitudeThrustCommand
from sim_backend.config import default_sim_config

G = 9.80665
MASS_KG = 0.675
YAW0_DEG = 30.0
pytestmark = pytest.mark.timeout(90)


async def wait_for(cond: Callable[[], bool], timeout_s: float, what: str) -> float:
    """Poll ``cond`` every 2 ms; returns the monotonic time it became true."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return time.monotonic()
        await asyncio.sleep(0.002)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class HoverPilot:
    """Stand-in for the stack's position loop: take off, then hold a slow vertical speed on the
    IMU's specific force (enough to stay airborne; tracking is the runtime's business)."""

    def __init__(self, b: AsctecBackend) -> None:
        self.b = b
        self.vz_up = 0.0
        self._imu_seq = 0
        self._t_last: float | None = None
        self.sent = 0
        self.integral = 0.0

    async def run(self, stop: asyncio.Event) -> None:
        t0 = time.monotonic()
        while not stop.is_set():
            imu = self.b.imu.get()
            if imu is not None and self.b.imu.seq != self._imu_seq:
                self._imu_seq = self.b.imu.seq
                if self._t_last is not None:
                    dt = imu.timestamp_s - self._t_last
                    up_acc = -(imu.acc_z_m_s2 * math.cos(imu.roll_rad) * math.cos(imu.pitch_rad)) - G
                    self.vz_up += up_acc * min(dt, 0.1)
                self._t_last = imu.timestamp_s
            hover_n = self.b.thrust_map.cmd_to_thrust_n(round(self.b.hover_thrust_cmd))
            t = time.monotonic() - t0
            target_up = 0.5 if t < 3.0 else 0.0
            e = target_up - self.vz_up
            self.integral = max(-0.5, min(0.5, self.integral + 0.3 * e * 0.01))
            thrust = hover_n * (1.0 + 0.3 * e + self.integral)
            self.b.send_attitude_nowait(
                AttitudeThrustCommand(time.monotonic(), 0.0, 0.0, math.radians(YAW0_DEG), thrust)
            )
            self.sent += 1
            await asyncio.sleep(0.01)  # the runtime's position loop rate, 100 Hz


async def scenario(emulator, mode: str, baud: int) -> None:
    # script times count from the first motor start
    emu = emulator(
        mode,
        baud,
        pilot="4:serial_enable_off;6:serial_enable_on;9:rc_loss",
        extra=("--yaw0-deg", str(YAW0_DEG)),
    )
    b = AsctecBackend(emu.path, mode=mode, baud=baud, mass_kg=MASS_KG)
    async with asyncio.timeout(5.0):
        await b.connect()
    run = asyncio.ensure_future(b.run())
    stop = asyncio.Event()
    pilot = HoverPilot(b)
    fly: asyncio.Future[None] | None = None
    try:
        # ---- probe: values decoded right
        await asyncio.sleep(1.5)
        imu, bat, rc, link = b.imu.get(), b.battery.get(), b.rc.get(), b.link.get()
        assert imu is not None and bat is not None and rc is not None and link is not None
        assert math.degrees(imu.yaw_rad) == pytest.approx(YAW0_DEG, abs=2.0)
        assert abs(math.degrees(imu.roll_rad)) < 2.0 and abs(math.degrees(imu.pitch_rad)) < 2.0
        assert imu.acc_z_m_s2 == pytest.approx(-G, abs=0.6)  # level on the ground: specific force -g
        assert bat.voltage_v == pytest.approx(default_sim_config().battery.full_voltage_v, abs=0.1)
        assert rc.present and not rc.override and rc.throttle_norm == pytest.approx(0.0, abs=0.01)
        assert link.connected and not link.armed and link.autonomy_accepted
        st = b.link_stats()
        assert st["crc_errors"] == 0 and st["dropped_frames"] == 0
        if mode == "ll":
            assert st["poll_hz"] == pytest.approx(b.ll_schedule.cycle_hz, rel=0.1)
            assert st["imu_hz"] == pytest.approx(b.ll_schedule.cycle_hz, rel=0.15)
            assert st["status_hz"] == pytest.approx(b.ll_schedule.cycle_hz, rel=0.15)
            assert st["rc_hz"] == pytest.approx(b.ll_schedule.cycle_hz / b.ll_schedule.rc_every, rel=0.3)
        else:
            assert st["imu_hz"] == pytest.approx(b.hl_schedule.imu_hz, rel=0.15)
            assert st["rc_hz"] == pytest.approx(b.hl_schedule.rc_hz, rel=0.15)
        # SIGUSR1 flips the RC serial-enable switch: seen as pilot override, then back
        emu.toggle_serial_enable()
        await wait_for(lambda: b.rc.get().override and not b.link.get().autonomy_accepted, 1.0, "override")
        emu.toggle_serial_enable()
        await wait_for(lambda: not b.rc.get().override, 1.5, "switch back")
        # released by the pilot: the vehicle allows serial control again, but the backend stays
        # latched (not flying our commands) until the runtime's safety gate resumes control
        assert not b.link.get().autonomy_accepted
        await b.resume_control()
        await wait_for(lambda: b.link.get().autonomy_accepted, 1.5, "resumed")

        # ---- arm the AscTec way and hover
        async with asyncio.timeout(4.0):
            await b.arm()
        t_armed = time.monotonic()
        assert b.link.get().armed
        fly = asyncio.ensure_future(pilot.run(stop))
        await wait_for(lambda: b.link.get().vehicle_mode == "serial", 0.5, "serial commanding")
        await asyncio.sleep(1.5)
        st = b.link_stats()
        if mode == "hl":
            assert st["command_hz"] >= 100.0
        else:
            assert st["command_hz"] == pytest.approx(b.ll_schedule.cycle_hz, rel=0.1)
            assert st["ack_hz"] == pytest.approx(b.ll_schedule.cycle_hz, rel=0.15)

        # ---- pilot flips serial-enable off mid-flight (t = 4 s after motor start)
        t_off = await wait_for(lambda: not b.link.get().autonomy_accepted, 6.0, "serial-enable off")
        assert 3.5 < t_off - t_armed < 5.0
        link = b.link.get()
        assert link.vehicle_mode == "manual" and "serial-enable" in link.detail
        assert b.rc.get().override
        # the stack keeps sending (as a runtime that has not reacted yet would): all suppressed
        sup0 = b.commands_suppressed
        t_on = await wait_for(lambda: not b.rc.get().override, 3.0, "serial-enable back on")
        await asyncio.sleep(0.5)
        assert b.link.get().vehicle_mode == "manual"  # no resume until the safety gate says so
        assert not b.link.get().autonomy_accepted  # latched: not flying our commands yet
        assert b.commands_suppressed > sup0 + 100
        t_resume = time.monotonic()
        await b.resume_control()
        await wait_for(lambda: b.link.get().vehicle_mode == "serial", 0.5, "resumed commanding")
        assert b.link.get().autonomy_accepted
        assert t_resume - t_on > 0.4

        # ---- RC lost (t = 9 s): LL emergency, serial disabled
        await wait_for(lambda: b.link.get().emergency, 4.0, "emergency")
        link, rc = b.link.get(), b.rc.get()
        assert link.vehicle_mode == "emergency" and not link.autonomy_accepted
        assert not rc.present
        await asyncio.sleep(0.3)

        # ---- the pty closes mid-flight: LinkLost, promptly
        t_unplug = time.monotonic()
        emu.unplug()
        with pytest.raises(LinkLost):
            await asyncio.wait_for(run, 3.0)
        t_lost = time.monotonic() - t_unplug
        assert t_lost < 1.5
        assert not b.link.get().connected

        # ---- what the vehicle saw
        rep = emu.report()
        assert rep["parser"]["bad_checksum"] == 0 and rep["parser"]["crc_errors"] == 0
        # the mid-flight switch-off (the first one was the SIGUSR1 probe before arming)
        (off_mono, last_cmd), *_ = [e for e in rep["command_times_after_off"] if e[0] > t_armed]
        cycle_s = 1.0 / b.ll_schedule.cycle_hz if mode == "ll" else 1.0 / b.hl_schedule.rc_hz
        lag = 0.0 if last_cmd is None else last_cmd - off_mono  # None: no command after the switch
        print(
            f"\n{mode} {baud}: last command {lag * 1e3:.1f} ms after serial-enable off (cycle "
            f"{cycle_s * 1e3:.1f} ms); commands {rep['commands']}; LinkLost {t_lost * 1e3:.0f} ms after the pty closed"
        )
        assert lag <= cycle_s + 0.015, "commands continued beyond one poll cycle after the switch went off"
        (on_mono, first_cmd), *_ = [e for e in rep["first_command_after_on"] if e[0] > t_armed]
        assert first_cmd >= t_resume - 0.002, "a command reached the vehicle before resume_control"
        span = rep["command_last_mono_s"] - rep["command_first_mono_s"]
        if mode == "hl":
            assert rep["commands"] / span >= 100.0
        assert rep["truth_end"][2] < -0.3, "the vehicle should have been airborne"
    finally:
        stop.set()
        if fly is not None:
            await asyncio.gather(fly, return_exceptions=True)
        run.cancel()
        await asyncio.gather(run, return_exceptions=True)
        await b.close()


async def test_ll_57600_over_pty(emulator):
    await scenario(emulator, "ll", 57600)


async def test_hl_921600_over_pty(emulator):
    await scenario(emulator, "hl", 921600)


async def test_connect_to_silent_port_is_unreachable(emulator):
    # an HL backend on an LL vehicle: nothing it understands comes back
    from flightstack.core.errors import BackendUnreachable

    emu = emulator("ll", 57600)
    b = AsctecBackend(emu.path, mode="hl", baud=57600)
    t0 = time.monotonic()
    with pytest.raises(BackendUnreachable, match="did not acknowledge"):
        await b.connect()
    assert time.monotonic() - t0 < 4.5
    await b.close()


async def test_missing_port_is_unreachable(tmp_path):
    from flightstack.core.errors import BackendUnreachable

    b = AsctecBackend(str(tmp_path / "no-such-tty"), mode="ll", baud=57600)
    with pytest.raises(BackendUnreachable, match="cannot open"):
        await b.connect()
