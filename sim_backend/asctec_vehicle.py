"""The simulator as an AscTec AutoPilot on a serial port: LL scientific interface or ETH HL firmware.

``flightstack sim-vehicle --asctec [PORT] [--flow URL]`` runs this. Without a port it creates a
pseudo-terminal and prints the slave's path as the first line of standard output (flushed), so a
test or a user can point ``--backend asctec:PATH`` at it.

What it emulates (docs/protocols.md#asctec-ll; codecs in :mod:`drivers.asctec_ll` / :mod:`drivers.asctec_hl`):

- LL: answers ``>*>p`` polls with framed LL_STATUS, IMU_CALCDATA, RC_DATA and CONTROLLER_OUTPUT
  (CRC16, AscTec seed) in bit order, acknowledges ``>*>di`` commands with ``>a`` 0x17 ``a<`` and
  applies them per axis (ctrl bits) while the RC serial-enable switch allows it; a ``di`` keeps
  acting for ``LL_CMD_HOLD_S`` (the real LL's timeout is undocumented; docs/protocols.md#asctec-ll).
- HL (ETH firmware, ``asctec_hl_firmware/sdk.c``): autobaud byte, acknowledged packets,
  subscription periods, STATUS every 0.5 s, CONFIG axis-enable bits, CONTROL_LL with the
  firmware's validity counter (3 windows of 100 ms to engage, 3 to fall back), MOTORS start/stop
  by the stick sequence for at most 1.5 s (:mod:`sim_backend.asctec_hl_fw`).
- The LL itself on the simulated plant: the plant's own attitude controller
  (:meth:`sim_backend.sim.Simulation.command_attitude`) flies the stick-equivalent angles, yaw
  rate and collective (0..4095 -> 0..full nominal thrust, linear); motors toggle with thrust 0 +
  full yaw held ``toggle_hold_s``; RC loss -> emergency (serial disabled, controlled descent,
  motors off on the ground).
- A safety pilot on the RC: the serial-enable switch (scripted by ``pilot_script``, toggled by
  SIGUSR1), and, when in charge, a pilot who holds the height and damps drift (on truth, like a
  person watching the vehicle), flying any scripted stick deflections on top. Its sticks are what
  RC_DATA reports (:mod:`sim_backend.asctec_pilot`).
- Serial command timeout (the host stopped sending while it had control, in the air): the LL
  hands the vehicle to the RC pilot. With a pilot script the pilot holds height as above; with
  none (no pilot scripted, no switch ever moved) the emulated pilot lands it: level, heading
  held, ``EMERGENCY_DESCENT_M_S`` down while damping drift, motors off ``EMERGENCY_MOTORS_OFF_S``
  after touchdown; serial control is not accepted again until the motors are off (the pilot
  has the vehicle). The report's ``auto_land`` lists ``[start, motors off]`` (monotonic s).
- Link pacing: a pty ignores the baud rate, so bytes leave and are taken in no faster than the
  8N1 line rate (``baud / 10`` bytes/s, 16-byte FIFO bursts); the bandwidth limits are real
  (:mod:`sim_backend.paced_port`).
- With ``flow_url`` the simulated PX4FLOW goes out as MAVLink OPTICAL_FLOW_RAD + DISTANCE_SENSOR
  (cm) + a 1 Hz heartbeat from sysid 81 / compid 50, as the PX4 vehicle sends it
  (:mod:`sim_backend.px4flow_out`).

Pilot script: ``(t_s, action)`` pairs or objects with ``t_s``/``action`` (a mission's ``pilot:``
actions); ``t_s`` counts from the first motor start (so scripts line up with mission time).
Actions: ``serial_enable_off``/``serial_enable_on`` (aliases ``take_over``/``release``),
``serial_enable_toggle``, ``sticks[:roll,pitch,yaw,throttle]`` (throttle 0.5 = hold height),
``rc_loss``/``rc_restore`` (aliases ``rc_lost``/``rc_restored``), ``unplug`` (alias ``die``: the port
closes, as if the cable was pulled), ``start_switch_on``/``start_switch_off`` (the pilot's mission
start switch on ``start_switch_channel``, 7 by default, also flipped by ``--start-switch-file``:
:mod:`sim_backend.start_switch`). Parsing and the script's clock: :mod:`sim_backend.pilot_script`.

This module is the emulator's loop and the LL itself (motors, serial enable and timeout,
emergency, the attitude commands on the plant); the report is :mod:`sim_backend.asctec_report`.
The names that moved to those modules are importable from here too.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from flightstack.core.errors import BackendUnreachable, ConfigError
from flightstack.core.types import ImuSample
from sim_backend.asctec_hl_fw import HlFirmware, hl_default_imu_ms  # noqa: F401  (re-exported)
from sim_backend.asctec_ll_fw import (  # noqa: F401  (re-exported: the LL rules' public names)
    TOGGLE_HOLD_S,
    TOGGLE_THRUST_MAX,
    TOGGLE_YAW_MIN,
    TOGGLE_YAW_RELEASE,
    MotorToggle,
    heading_setpoint,
)
from sim_backend.asctec_pilot import (  # noqa: F401  (re-exported: the pilot's public names)
    EMERGENCY_DESCENT_M_S,
    PILOT_KD_1_S,
    PILOT_KI_1_S3,
    PILOT_KP_1_S2,
    PILOT_KV_1_S,
    PILOT_MAX_CLIMB_M_S,
    PILOT_MAX_TILT_RAD,
    PILOT_MAX_YAW_RATE_RAD_S,
    PILOT_TILT_LIMIT_RAD,
    LlSticks,
    SafetyPilot,
    thrust_cmd_to_n,
    thrust_n_to_cmd,
)
from sim_backend.asctec_report import EmulatorReport
from sim_backend.config import SimConfig, default_sim_config
from sim_backend.link_flood import FloodSpec, SerialFlood
from sim_backend.paced_port import FIFO_BURST_B, PacedPort  # noqa: F401  (re-exported)
from sim_backend.pilot_script import PilotStep, PilotVocabulary, ScriptedPilot, parse_pilot_script
from sim_backend.process import run_with_signals
from sim_backend.px4flow_out import (  # noqa: F401  (re-exported)
    FLOW_COMPID,
    FLOW_SENSOR_ID,
    FLOW_SYSID,
    HEARTBEAT_PERIOD_S,
    SimPx4Flow,
)
from sim_backend.sim import Simulation
from sim_backend.start_switch import DEFAULT_CHANNEL as DEFAULT_START_SWITCH_CHANNEL
from sim_backend.start_switch import SwitchFile, check_channel

log = logging.getLogger(__name__)

G_M_S2 = 9.80665
LL_CMD_HOLD_S = 0.5  # emulator's choice: the LL's own serial command timeout is not documented
SERIAL_ACTIVE_WINDOW_S = 0.1  # flightMode 0x40 while commands arrived this recently
EMERGENCY_MOTORS_OFF_S = 1.0  # on the ground this long in emergency -> motors off
LOOP_PERIOD_S = 0.001
CPU_LOAD_HZ = 1000  # LL_STATUS.cpu_load: controller cycles per second

PILOT_ACTIONS = (
    "serial_enable_off",
    "serial_enable_on",
    "serial_enable_toggle",
    "sticks",
    "rc_loss",
    "rc_restore",
    "unplug",
    "start_switch_on",
    "start_switch_off",
)
_ALIASES = {
    "take_over": "serial_enable_off",
    "release": "serial_enable_on",
    "rc_lost": "rc_loss",
    "rc_restored": "rc_restore",
    "die": "unplug",
}
PILOT_VOCABULARY = PilotVocabulary(PILOT_ACTIONS, _ALIASES, label="AscTec ")


def normalize_pilot_script(script: Iterable[Any] | None) -> tuple[PilotStep, ...]:
    """``(t_s, action)`` tuples or objects with ``t_s``/``action`` -> sorted steps (ConfigError on bad)."""
    return parse_pilot_script(script, PILOT_VOCABULARY)


def _imu_fields(imu: ImuSample, tr: Any) -> dict[str, float]:
    """An IMU sample (+ the truth's height) as the keyword fields both wire formats pack."""
    return {
        "roll_rad": imu.roll_rad,
        "pitch_rad": imu.pitch_rad,
        "yaw_rad": imu.yaw_rad,
        "rate_x_rad_s": imu.rate_x_rad_s,
        "rate_y_rad_s": imu.rate_y_rad_s,
        "rate_z_rad_s": imu.rate_z_rad_s,
        "acc_x_m_s2": imu.acc_x_m_s2,
        "acc_y_m_s2": imu.acc_y_m_s2,
        "acc_z_m_s2": imu.acc_z_m_s2,
        "height_m": -tr.pos_ned_m[2],
        "dheight_m_s": -tr.vel_ned_m_s[2],
    }


class AsctecVehicle:
    """The emulator. ``open()`` then ``run()`` (blocking); ``stop()``/``request()`` are thread-safe.

    Parameters
    ----------
    port : serial device, or None for a new pty (see :attr:`path` after ``open``)
    flow_url : pymavlink device for the simulated PX4FLOW (e.g. ``udpout:127.0.0.1:14560``), or None
    mode : "ll" or "hl"; baud : line rate the bytes are paced to
    report_path : write a JSON summary (commands, switch events, link counters) there on exit
    """

    def __init__(
        self,
        port: str | None = None,
        flow_url: str | None = None,
        *,
        mode: str = "ll",
        baud: int = 57600,
        seed: int = 0,
        vehicle: str = "hummingbird",
        sensors: str = "default",
        duration_s: float | None = None,
        pilot_script: Iterable[Any] | None = None,
        config: SimConfig | None = None,
        stick: ll.StickScaling | None = None,
        serial_enabled: bool = True,
        report_path: str | None = None,
        toggle_hold_s: float = TOGGLE_HOLD_S,
        start_switch_channel: int = DEFAULT_START_SWITCH_CHANNEL,
        start_switch_file: str | None = None,
        flood: str | None = None,
    ) -> None:
        if mode not in ("ll", "hl"):
            raise ConfigError(f"mode must be 'll' or 'hl', got {mode!r}", "--mode")
        if not isinstance(baud, int) or baud <= 0:
            raise ConfigError(f"baud must be a positive integer, got {baud!r}", "--baud")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"duration must be > 0, got {duration_s!r}", "--duration")
        self.port_name = port
        self.flow_url = flow_url
        self.mode = mode
        self.baud = baud
        self.duration_s = duration_s
        self.script = ScriptedPilot(normalize_pilot_script(pilot_script))
        self.config = config if config is not None else default_sim_config(vehicle, sensors)
        self.sim = Simulation(self.config, np.random.default_rng(seed))
        self.stick = stick if stick is not None else ll.StickScaling()
        self.report_path = report_path
        self._full_thrust_n = self.config.vehicle.max_total_thrust_n()
        self.pilot = SafetyPilot(
            mass_nom_kg=self.config.vehicle.mass_kg,
            hover_cmd_n=self._hover_cmd_n(),
            full_thrust_n=self._full_thrust_n,
            stick=self.stick,
        )
        self.path: str | None = None

        self._port: PacedPort | None = None
        self._flow: SimPx4Flow | None = None
        self._stop = threading.Event()

        # RC / pilot
        self.serial_switch_on = serial_enabled
        #: the pilot's mission start switch (sim_backend.start_switch): low at boot; channel 6 is
        #: the HL firmware's flight-mode channel, so 7 or 8
        self.start_switch_channel = check_channel(start_switch_channel, lo=7, hi=8)
        self.start_switch_on = False
        self._switch_file = SwitchFile(start_switch_file) if start_switch_file else None
        #: tests: a bounded flood of garbage and hostile frames on the line (sim_backend.link_flood)
        self._flood = SerialFlood(FloodSpec.parse(flood), mode, baud) if flood else None
        self.rc_present = True
        # a pilot who lands the vehicle when it is handed over by a serial timeout, unless scripted
        self._pilot_scripted = self.script.pending
        self._host_had_control = False
        self._serial_timed_out = False
        self._auto_land = False

        # LL state
        self.motors_on = False
        self._motors_first_on_s: float | None = None
        self._motors_on_since_s = 0.0
        self._toggle = MotorToggle(toggle_hold_s)
        self._emergency = False
        self._ground_since_s: float | None = None
        self._serial_cmd: ll.CtrlInput | None = None
        self._serial_cmd_t_s = -math.inf
        self._serial_active_t_s = -math.inf
        self._yaw_sp = self.config.yaw0_rad
        self._last_thrust_n = 0.0
        self._applied = LlSticks()

        self.hl_fw = HlFirmware()  # the HL firmware (mode "hl")
        self._ll_parser = ll.LlDeviceParser()
        self._imu: ImuSample | None = None
        self._battery_v = self.sim.battery_voltage_v
        self._t_s = 0.0
        self.report = EmulatorReport(mode, baud)
        self.rep = self.report.rep

    def _hover_cmd_n(self) -> float:
        """The command (in nominal newtons, as the plant's firmware takes it) that holds the true
        vehicle in hover: what an experienced pilot's throttle stick sits at."""
        nominal, true = self.config.vehicle, self.config.true_vehicle()
        return true.mass_kg * G_M_S2 * nominal.thrust_coeff_n_s2 / true.thrust_coeff_n_s2

    # -- names the tests and the report read (kept from before the split)
    @property
    def toggle_hold_s(self) -> float:
        """Thrust 0 + full yaw held this long toggles the motors."""
        return self._toggle.hold_s

    @property
    def _t0_mono(self) -> float:
        return self.report.t0_mono

    @property
    def _pilot_in_charge_thrust(self) -> bool:
        return self.pilot.in_charge_thrust

    @property
    def _motor_state(self) -> int:
        return self.hl_fw.motor_state

    @property
    def _hl_parser(self) -> hl.HlDeviceParser:
        return self.hl_fw.parser

    # ------------------------------------------------------------------ control (thread-safe)
    def stop(self) -> None:
        self._stop.set()

    def request(self, action: str) -> None:
        """Queue a pilot action (e.g. ``serial_enable_toggle`` from SIGUSR1)."""
        self.script.request(action)
        self._pilot_scripted = True  # someone is at the sticks

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> str:
        """Create/open the port (and the flow link); returns the device path."""
        self._port = PacedPort(self.port_name, self.baud)
        self.path = self._port.path
        if self.flow_url:
            try:
                self._flow = SimPx4Flow.open(self.flow_url)
            except BackendUnreachable as exc:
                raise ConfigError(str(exc), "--flow") from exc
        return self.path

    def run(self) -> int:
        """Serve until stop(), SIGINT/SIGTERM (via run_asctec_vehicle), ``duration_s`` or unplug."""
        if self._port is None:
            self.open()
        port = self._port
        assert port is not None
        t0 = time.monotonic()
        self.report.t0_mono = t0
        try:
            while not self._stop.is_set():
                now = time.monotonic() - t0
                if self.duration_s is not None and now >= self.duration_s:
                    break
                data = port.pump(LOOP_PERIOD_S)
                now = time.monotonic() - t0
                self._t_s = now
                if data:
                    self._on_bytes(data, now)
                self._step(now)
                if self.mode == "hl":
                    self._hl_emit(now)
                if self._flood is not None:
                    self._flood_step(now)
                if port.closed:
                    break
        finally:
            self.close()
        return 0

    def _flood_step(self, now: float) -> None:
        fl, port = self._flood, self._port
        assert fl is not None and port is not None
        first = self._motors_first_on_s
        if fl.active(None if first is None else now - first):
            data = fl.take(now, len(port.tx))
            if data:
                port.send(data)

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
        if self._flow is not None:
            self._flow.close()
            self._flow = None
        if self.report_path:
            self._write_report()

    def _write_report(self) -> None:
        port = self._port
        t0 = self._t0_mono
        rep = self.report.final(
            {
                "t_end_s": self._t_s,
                "rx_bytes": port.rx_bytes if port else 0,
                "tx_bytes": port.tx_bytes if port else 0,
                "max_tx_backlog_b": port.max_tx_backlog_b if port else 0,
                "parser": _stats_dict(self._ll_parser.stats if self.mode == "ll" else self._hl_parser.stats),
                "motors_first_on_mono_s": (
                    self._motors_first_on_s + t0 if self._motors_first_on_s is not None else None
                ),
                "t0_mono_s": t0,
                "truth_end": list(self.sim.truth().pos_ned_m),
                "flow_sent": self._flow.sent if self._flow else 0,
                "flood": self._flood.report() if self._flood is not None else None,
            }
        )
        with contextlib.suppress(OSError), open(self.report_path, "w") as f:  # type: ignore[arg-type]
            json.dump(rep, f)

    # ------------------------------------------------------------------ incoming bytes
    def _on_bytes(self, data: bytes, now: float) -> None:
        if self.mode == "ll":
            for m in self._ll_parser.feed(data):
                self._on_ll_message(m, now)
        else:
            for p in self._hl_parser.feed(data):
                self._on_hl_packet(p, now)

    def _note_command(self, ctrl: int, now: float, *, count_release: bool = True) -> None:
        enabled = self._serial_enabled()
        self.report.note_command(ctrl, now, serial_enabled=enabled, count_release=count_release)

    def _on_ll_message(self, m: ll.LlDeviceMessage, now: float) -> None:
        port = self._port
        assert port is not None
        if isinstance(m, ll.PollRequest):
            self.rep["polls"] += 1
            for bit, pd in ll.POLL_BIT_TO_PD:
                if m.mask & bit:
                    payload = self._ll_payload(pd)
                    if payload is not None:
                        frame = ll.encode_frame(pd, payload)
                        port.send(frame)
                        if self._flood is not None:
                            self._flood.observe_frame(frame)
        elif isinstance(m, ll.CtrlInputCommand):
            self._note_command(m.cmd.ctrl, now)
            self._serial_cmd = m.cmd
            self._serial_cmd_t_s = now
            port.send(ll.encode_ack(ll.PD_CTRLINPUT))
            self.rep["acks_sent"] += 1
        else:
            port.send(ll.encode_ack(0))

    def _ll_payload(self, pd: int) -> bytes | None:
        if pd == ll.PD_LLSTATUS:
            return ll.pack_ll_status(
                battery_voltage_v=self._battery_v,
                cpu_load_hz=CPU_LOAD_HZ,
                flying=self.motors_on and not self.sim.on_ground,
                motors_on=self.motors_on,
                flight_mode=self._flight_mode(),
                up_time_s=int(self._up_time_s()),
            )
        if pd == ll.PD_IMUCALCDATA:
            imu = self._imu
            tr = self.sim.truth()
            if imu is None:
                return ll.pack_imu_calcdata(
                    roll_rad=0.0,
                    pitch_rad=0.0,
                    yaw_rad=self.config.yaw0_rad,
                    rate_x_rad_s=0.0,
                    rate_y_rad_s=0.0,
                    rate_z_rad_s=0.0,
                    acc_x_m_s2=0.0,
                    acc_y_m_s2=0.0,
                    acc_z_m_s2=-G_M_S2,
                )
            return ll.pack_imu_calcdata(**_imu_fields(imu, tr))
        if pd == ll.PD_RCDATA:
            return ll.pack_rc_data(self._rc_channels(), self.rc_present)
        if pd == ll.PD_CTRLOUT:
            return ll.pack_ctrl_out(**self._ctrl_out())
        return None

    def _on_hl_packet(self, p: hl.HostPacket, now: float) -> None:
        port = self._port
        assert port is not None
        self.rep["hl_packets"] += 1
        res = self.hl_fw.on_packet(p, now)
        if res.command:
            self._note_command(self.hl_fw.axis_enable, now, count_release=False)
        if res.released:
            self.rep["releases"] += 1
        if res.ack is not None:
            port.send(res.ack)
            self.rep["acks_sent"] += 1

    # ------------------------------------------------------------------ vehicle state
    def _serial_enabled(self) -> bool:
        return self.serial_switch_on and self.rc_present and not self._emergency and not self._auto_land

    def _flight_mode(self) -> int:
        fm = ll.FM_ATTITUDE_CONTROL
        if self._serial_enabled():
            fm |= ll.FM_SERIAL_ENABLED
            if self._t_s - self._serial_active_t_s < SERIAL_ACTIVE_WINDOW_S:
                fm |= ll.FM_SERIAL_ACTIVE
        if self._emergency:
            fm |= ll.FM_EMERGENCY
        return fm

    def _up_time_s(self) -> float:
        return self._t_s - self._motors_on_since_s if self.motors_on else 0.0

    def _rc_channels(self) -> tuple[int, ...]:
        if not self.rc_present:
            return (0,) * 8
        p = self.pilot.sticks
        ch = [
            ll.RC_CENTER + p.pitch,
            ll.RC_CENTER + p.roll,
            p.thrust,
            ll.RC_CENTER + p.yaw,
            ll.RC_CHANNEL_MAX if self.serial_switch_on else 0,
            0,
            0,
            0,
        ]
        ch[self.start_switch_channel - 1] = ll.RC_CHANNEL_MAX if self.start_switch_on else 0
        return tuple(ch)

    def _ctrl_out(self) -> dict[str, float]:
        """Attitude controller outputs from the rotor thrusts (paper eq 2 layout), normalised."""
        kf = self.config.vehicle.thrust_coeff_n_s2
        w = self.sim.rotor_speed_rad_s
        f = [kf * wi * wi for wi in w]
        fmax = self._full_thrust_n / 4.0
        return {
            "nick_norm": (f[0] - f[2]) / fmax,
            "roll_norm": (f[3] - f[1]) / fmax,
            "yaw_norm": (f[1] + f[3] - f[0] - f[2]) / (2.0 * fmax),
            "thrust_norm": sum(f) / self._full_thrust_n,
        }

    def _thrust_cmd_to_n(self, cmd: int) -> float:
        return thrust_cmd_to_n(cmd, self._full_thrust_n)

    def _thrust_n_to_cmd(self, t_n: float) -> int:
        return thrust_n_to_cmd(t_n, self._full_thrust_n)

    # ------------------------------------------------------------------ pilot
    def _apply_action(self, step: PilotStep, now: float) -> None:
        a = step.action
        if a in ("serial_enable_off", "serial_enable_on", "serial_enable_toggle"):
            on = {"serial_enable_off": False, "serial_enable_on": True}.get(a, not self.serial_switch_on)
            self._set_switch(on, now)
        elif a == "sticks":
            self.pilot.sticks_script = step.sticks
        elif a == "rc_loss":
            self.rc_present = False
            self._emergency = True
            self.report.mark_off(now)
        elif a == "rc_restore":
            self.rc_present = True
            self._emergency = False
            if self._serial_enabled():
                self.report.mark_on(now)
        elif a in ("start_switch_on", "start_switch_off"):
            self.start_switch_on = a == "start_switch_on"
        elif a == "unplug":
            self.rep["unplugged"] = True
            if self._port is not None:
                self._port.close()

    def _set_switch(self, on: bool, now: float) -> None:
        self._pilot_scripted = True  # a pilot moved the switch: someone is at the sticks
        if on == self.serial_switch_on:
            return
        was = self._serial_enabled()
        self.serial_switch_on = on
        self.report.switch_event(now, on)
        if was and not self._serial_enabled():
            self.report.mark_off(now)
        elif not was and self._serial_enabled():
            self.report.mark_on(now)

    def _run_script(self, now: float) -> None:
        for r in self.script.take_requests():
            self._apply_action(normalize_pilot_script([(0.0, r)])[0], now)
        if self._switch_file is not None:
            pos = self._switch_file.poll(now)
            if pos is not None:
                self.start_switch_on = pos
        if self._motors_first_on_s is None:
            return
        for step in self.script.due(now - self._motors_first_on_s):
            self._apply_action(step, now)

    # ------------------------------------------------------------------ the LL
    def _serial_input(self, now: float) -> tuple[ll.CtrlInput | None, bool]:
        """(command the LL takes from the serial side, whether it counts as 'serial active')."""
        if self.mode == "ll":
            c = self._serial_cmd
            self._serial_timed_out = c is not None and now - self._serial_cmd_t_s > LL_CMD_HOLD_S
            if c is None or now - self._serial_cmd_t_s > LL_CMD_HOLD_S:
                return None, False
            return c, bool(c.ctrl & ll.CTRL_ALL_AXES)
        cmd, active, self._serial_timed_out = self.hl_fw.serial_input(now, self.motors_on)
        return cmd, active

    def _step(self, now: float) -> None:
        dt = max(0.0, now - self.sim.t_s) if self.sim.t_s > 0 else LOOP_PERIOD_S
        self._run_script(now)
        serial, active = self._serial_input(now)
        enabled = self._serial_enabled()
        bits = serial.ctrl if (serial is not None and enabled) else 0
        pl = self.pilot.step(
            self.sim.truth(),
            dt,
            in_charge_thrust=not bits & ll.CTRL_THRUST,
            motors_on=self.motors_on,
            emergency=self._emergency,
            auto_land=self._auto_land,
        )
        if active and enabled:
            self._serial_active_t_s = now
            self._host_had_control = True
        self._check_auto_land(now)
        s = serial if serial is not None else ll.RELEASE_ALL
        eff = LlSticks(
            pitch=s.pitch if bits & ll.CTRL_PITCH else pl.pitch,
            roll=s.roll if bits & ll.CTRL_ROLL else pl.roll,
            yaw=s.yaw if bits & ll.CTRL_YAW else pl.yaw,
            thrust=s.thrust if bits & ll.CTRL_THRUST else pl.thrust,
        )
        if self._emergency:
            eff = LlSticks(pitch=pl.pitch, roll=pl.roll, yaw=0, thrust=pl.thrust)
        self._applied = eff
        self._motor_toggle(eff, now)
        self._emergency_motors(now)
        self._apply_to_plant(eff, dt)
        self.sim.advance_to(now)
        batch = self.sim.take_samples()
        if batch.imu:
            self._imu = batch.imu[-1]
        if batch.battery:
            self._battery_v = batch.battery[-1].voltage_v
        if self._flow is not None:
            self._flow.emit(now, batch.flow, batch.range)

    def _check_auto_land(self, now: float) -> None:
        """Start the pilot-less landing on a serial command timeout in the air (see module doc);
        end it when the motors are off."""
        if not self.motors_on:
            if self._auto_land:
                self.report.auto_land_ended(now)
            self._auto_land = False
            self._host_had_control = False
            return
        if (
            not self._auto_land
            and not self._pilot_scripted
            and not self._emergency
            and self._host_had_control
            and self._serial_timed_out
            and not self.sim.on_ground
        ):
            self._auto_land = True
            self.report.mark_off(now)
            self.report.auto_land_started(now)
            log.warning("serial command timeout in the air, no pilot scripted: landing")

    def _motor_toggle(self, eff: LlSticks, now: float) -> None:
        if self._toggle.update(eff.yaw, eff.thrust, now, emergency=self._emergency):
            self._set_motors(not self.motors_on, now)

    def _set_motors(self, on: bool, now: float) -> None:
        if on == self.motors_on:
            return
        self.motors_on = on
        self.rep["motor_toggles"] += 1
        self.sim.set_armed(on)
        if on:
            self._motors_on_since_s = now
            if self._motors_first_on_s is None:
                self._motors_first_on_s = now
            self._yaw_sp = self._imu.yaw_rad if self._imu is not None else self.sim.truth().yaw_rad

    def _emergency_motors(self, now: float) -> None:
        if not ((self._emergency or self._auto_land) and self.motors_on):
            self._ground_since_s = None
            return
        if self.sim.on_ground:
            if self._ground_since_s is None:
                self._ground_since_s = now
            elif now - self._ground_since_s >= EMERGENCY_MOTORS_OFF_S:
                self._set_motors(False, now)
        else:
            self._ground_since_s = None

    def _apply_to_plant(self, eff: LlSticks, dt: float) -> None:
        if not self.motors_on:
            self._last_thrust_n = 0.0
            return
        roll, pitch, yaw_rate = self.stick.sticks_to_attitude(eff.pitch, eff.roll, eff.yaw)
        yaw_meas = self._imu.yaw_rad if self._imu is not None else self._yaw_sp
        self._yaw_sp = heading_setpoint(self._yaw_sp, yaw_rate, dt, yaw_meas)
        thrust_n = self._thrust_cmd_to_n(eff.thrust)
        self._last_thrust_n = thrust_n
        self.sim.command_attitude(roll, pitch, self._yaw_sp, thrust_n, yaw_rate_rad_s=yaw_rate)

    # ------------------------------------------------------------------ HL telemetry
    def _hl_emit(self, now: float) -> None:
        port = self._port
        assert port is not None
        fw = self.hl_fw
        ts = int(now * 1e6)
        if fw.imu_due(now):
            imu = self._imu
            if imu is not None:
                fields = _imu_fields(imu, self.sim.truth())
                port.send(
                    hl.encode_device_packet(hl.HLI_PACKET_ID_IMU, hl.pack_imu(timestamp_us=ts, **fields))
                )
        if fw.rc_due(now):
            port.send(
                hl.encode_device_packet(
                    hl.HLI_PACKET_ID_RC, hl.pack_rc(timestamp_us=ts, channels=self._rc_channels())
                )
            )
        if fw.status_due(now):
            status = hl.pack_status(
                timestamp_us=ts,
                battery_voltage_v=self._battery_v,
                flight_mode=self._flight_mode(),
                flight_time_s=int(self._up_time_s()),
                motors=fw.motors_field(self.motors_on),
                rx_packets=fw.rx_packets,
                rx_packets_good=fw.rx_good,
            )
            port.send(hl.encode_device_packet(hl.HLI_PACKET_ID_STATUS, status))


def _stats_dict(s: ll.ParserStats) -> dict[str, int]:
    return {
        "frames": s.frames,
        "crc_errors": s.crc_errors,
        "bad_length": s.bad_length,
        "bad_stop": s.bad_stop,
        "bad_checksum": s.bad_checksum,
        "garbage_bytes": s.garbage_bytes,
    }


# import-compatible names of the pieces that moved out of this module
_PacedPort = PacedPort
_Sticks = LlSticks


# ----------------------------------------------------------------------------- entry points


def run_asctec_vehicle(
    port: str | None,
    flow_url: str | None,
    *,
    mode: str = "ll",
    baud: int = 57600,
    seed: int = 0,
    vehicle: str = "hummingbird",
    sensors: str = "default",
    duration_s: float | None = None,
    pilot_script: Iterable[Any] | None = None,
    serial_enabled: bool = True,
    report_path: str | None = None,
    config: SimConfig | None = None,
    start_switch_channel: int = DEFAULT_START_SWITCH_CHANNEL,
    start_switch_file: str | None = None,
    flood: str | None = None,
) -> int:
    """Run the AscTec vehicle emulator (blocking) until SIGINT/SIGTERM or ``duration_s``.

    With ``port=None`` a pty is created and its slave path printed as the first line of stdout.
    In the main thread: SIGINT/SIGTERM stop cleanly (the port closes, as an unplugged cable),
    SIGUSR1 toggles the RC serial-enable switch. Returns 0; raises ConfigError on bad arguments
    (the CLI turns that into exit code 2).
    """
    veh = AsctecVehicle(
        port,
        flow_url,
        mode=mode,
        baud=baud,
        seed=seed,
        vehicle=vehicle,
        sensors=sensors,
        duration_s=duration_s,
        pilot_script=pilot_script,
        serial_enabled=serial_enabled,
        report_path=report_path,
        config=config,
        start_switch_channel=start_switch_channel,
        start_switch_file=start_switch_file,
        flood=flood,
    )
    path = veh.open()
    if port is None:
        sys.stdout.write(path + "\n")
        sys.stdout.flush()
    return run_with_signals(
        veh.run,
        {
            signal.SIGINT: veh.stop,
            signal.SIGTERM: veh.stop,
            signal.SIGUSR1: lambda: veh.request("serial_enable_toggle"),
        },
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m sim_backend.asctec_vehicle [PORT] ...`` (tests and benches use this directly)."""
    ap = argparse.ArgumentParser(prog="asctec_vehicle", description=__doc__.split("\n")[0])
    ap.add_argument("port", nargs="?", default=None)
    ap.add_argument("--flow", default=None)
    ap.add_argument("--mode", choices=("ll", "hl"), default="ll")
    ap.add_argument("--baud", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vehicle", default="hummingbird")
    ap.add_argument("--sensors", default="default")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument(
        "--pilot", default="", help="comma-free list 't:action;t:action', e.g. '12:serial_enable_off'"
    )
    ap.add_argument("--serial-off", action="store_true", help="start with the serial-enable switch off")
    ap.add_argument("--report", default=None, help="write a JSON summary here on exit")
    ap.add_argument("--yaw0-deg", type=float, default=None, help="initial heading (NED), degrees")
    ap.add_argument("--start-switch-channel", type=int, default=DEFAULT_START_SWITCH_CHANNEL)
    ap.add_argument("--start-switch-file", default=None, metavar="FILE", help="on/off: the start switch")
    ap.add_argument("--flood", default=None, metavar="SPEC", help="after_motors_s=S,duration_s=S,fraction=F")
    a = ap.parse_args(argv)
    script = []
    for item in filter(None, (s.strip() for s in a.pilot.split(";"))):
        t, _, action = item.partition(":")
        script.append((float(t), action))
    baud = a.baud if a.baud is not None else (57600 if a.mode == "ll" else 921600)
    try:
        config = None
        if a.yaw0_deg is not None:
            config = default_sim_config(a.vehicle, a.sensors, yaw0_rad=math.radians(a.yaw0_deg))
        return run_asctec_vehicle(
            a.port,
            a.flow,
            mode=a.mode,
            baud=baud,
            seed=a.seed,
            vehicle=a.vehicle,
            sensors=a.sensors,
            duration_s=a.duration,
            pilot_script=script,
            serial_enabled=not a.serial_off,
            report_path=a.report,
            config=config,
            start_switch_channel=a.start_switch_channel,
            start_switch_file=a.start_switch_file,
            flood=a.flood,
        )
    except ConfigError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
