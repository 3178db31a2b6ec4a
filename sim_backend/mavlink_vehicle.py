"""The simulator as a PX4-like vehicle over MAVLink 2 (``flightstack sim-vehicle --mavlink URL``).

What it does, and why, is in docs/px4.md: the wire facts come from MAVLink common.xml, what
MAVSDK 4.1 needs and what a real PX4 v1.15 SITL did (measured there). In short:

- HEARTBEAT at 1 Hz from system 1 / component 1, autopilot PX4, quadrotor, PX4 custom-mode
  encoding; one more heartbeat right after every accepted arm or mode change (as PX4 does).
- COMMAND_ACK for ARM_DISARM, DO_SET_MODE, NAV_LAND, REQUEST_MESSAGE (answered with
  AUTOPILOT_VERSION / HOME_POSITION), REQUEST_AUTOPILOT_CAPABILITIES and SET_MESSAGE_INTERVAL;
  UNSUPPORTED for anything else. Refusals come with PX4's STATUSTEXT.
- A PX4-commander model (:class:`sim_backend.px4_commander.Px4Commander`, pure, time passed
  in): OFFBOARD only with a
  setpoint stream that has been live for :data:`OFFBOARD_SETTLE_S` (50 ms); arming refused without the
  mode's requirements (setpoints in OFFBOARD, a position estimate for POSCTL/HOLD, the pilot's
  RC unless ``COM_RC_IN_MODE`` = 4); ``COM_OF_LOSS_T`` offboard loss -> ``COM_OBL_RC_ACT``;
  RC loss -> ``NAV_RCL_ACT`` unless ``COM_RCL_EXCEPT`` bit 2 in offboard; stick override with
  ``COM_RC_OVERRIDE`` bit 1; spool-up, pre-flight and landed auto-disarm; and after a disarm the
  vehicle returns to the last user-selected mode, OFFBOARD included (docs/px4.md, quirk 1). Without a
  vehicle position estimate (the paper's setup: the companion has the PX4FLOW, PX4 has none)
  HOLD, POSCTL and RETURN cannot run: failsafes degrade to Altitude with RC, else descend.
- Telemetry at PX4-like onboard-link rates: ATTITUDE 250 Hz, HIGHRES_IMU 250 Hz,
  ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED 50 Hz (only with a vehicle position estimate,
  as PX4 sends it only when valid; it is the simulator's truth standing in for PX4's EKF2),
  RC_CHANNELS 20 Hz, EXTENDED_SYS_STATE and SYS_STATUS 5 Hz, BATTERY_STATUS 2 Hz; PARAM_VALUE for
  the parameters in :data:`drivers.px4_params.PX4_PARAMS` (PARAM_REQUEST_READ/LIST, PARAM_SET;
  INT32 bytewise, as PX4).
- SET_ATTITUDE_TARGET (quaternion + normalised thrust, or body rates + thrust) is flown by the
  simulator's PX4-like attitude loop; normalised thrust maps to newtons by the vehicle's nominal
  maximum thrust (linear, like PX4's SIH). Manual, altitude, position, hold, land, descend and
  return behaviours run a small PX4-style cascade on the vehicle's own state
  (:mod:`sim_backend.px4_modes`).
- With ``flow_url`` the simulated PX4FLOW goes out as OPTICAL_FLOW_RAD and DISTANCE_SENSOR
  (system 81, component 50, like the camera's defaults) on a second link
  (:mod:`sim_backend.px4flow_out`).
- A scripted RC pilot (``pilot_script``, :mod:`sim_backend.pilot_script`; times are seconds
  after the vehicle's first arming plus ``COM_SPOOLUP_TIME``, which is where the stack's mission
  clock starts), plus SIGUSR1 = "pilot
  takes over" and SIGUSR2 = "pilot flips the offboard switch back" for tests that drive a
  vehicle process from outside.

The plant is stepped in real time at the simulator's 1 kHz; the loop here ticks every 1 ms.
This module is the real-time shell (sockets, clock, event log) around the commander
(:mod:`sim_backend.px4_commander`), the flight modes (:mod:`sim_backend.px4_modes`) and the
MAVLink messages it builds and reads (:mod:`sim_backend.px4_wire`); their public names are
importable from here too.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import argparse
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from drivers.px4_params import PX4_PARAMS, Px4Mode, decode_param_value, validate_param
from drivers.px4_watchdog import mavlink2, open_mavlink
from flightstack.core.errors import BackendUnreachable, ConfigError
from flightstack.core.rotation import euler_to_quat, quat_to_euler, unit_quat, wrap_pi
from sim_backend import px4_wire as wire
from sim_backend.pilot_script import PilotStep, PilotVocabulary, ScriptedPilot, parse_pilot_script
from sim_backend.process import run_with_signals
from sim_backend.px4_commander import (  # noqa: F401  (re-exported: the commander's public names)
    ALTCTL_B,
    DESCEND_B,
    HOLD_B,
    IDLE,
    LAND_B,
    LAND_DETECT_S,
    LNDMC_ROT_MAX_RAD_S,
    LNDMC_TRIG_TIME_S,
    LNDMC_Z_VEL_MAX_M_S,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MPC_MANTHR_MIN,
    MPC_THR_MIN,
    OFFBOARD_B,
    OFFBOARD_SETTLE_S,
    POSCTL_B,
    RTL_B,
    STAB_B,
    Outcome,
    Px4Commander,
    Px4LandDetector,
)
from sim_backend.px4_modes import (  # noqa: F401  (re-exported: the flight modes' public names)
    G_M_S2,
    HTE_TAU_S,
    LAND_THRUST_RAMP_1_S,
    MAN_TILT_MAX_RAD,
    MAN_YAW_RATE_MAX_RAD_S,
    RTL_ARRIVE_M,
    STICK_DEADBAND,
    TILT_MAX_RAD,
    XY_P,
    XY_VEL_I,
    XY_VEL_MANUAL_M_S,
    XY_VEL_P,
    Z_P,
    Z_VEL_I,
    Z_VEL_MAX_DN_M_S,
    Z_VEL_MAX_UP_M_S,
    Z_VEL_P,
    ModeController,
    OffboardSetpoint,
    Px4Flight,
    clamp,
)
from sim_backend.px4_wire import (  # noqa: F401  (re-exported: the wire's public names)
    COMPID,
    FLIGHT_SW_VERSION,
    HEARTBEAT_PERIOD_S,
    SITL_STREAM_HZ,
    STREAMS,
    SYSID,
    UNSIGNED_ALLOWED_IDS,
)
from sim_backend.px4flow_out import FLOW_COMPID, FLOW_SENSOR_ID, FLOW_SYSID, SimPx4Flow  # noqa: F401
from sim_backend.start_switch import DEFAULT_CHANNEL as DEFAULT_START_SWITCH_CHANNEL
from sim_backend.start_switch import SwitchFile, check_channel

log = logging.getLogger(__name__)

TICK_S = 0.001  # the loop's period; the plant itself steps at the simulator's 1 kHz
TRUTH_LOG_PERIOD_S = 0.1  # test event log only
# The backend's arm() returns a few ms after the spool-up (heartbeat and polling latency): the
# pilot's clock starts this much later, so a scripted action never comes before the mission
# time it names.
PILOT_CLOCK_LAG_S = 0.03


# ----------------------------------------------------------------------------- pilot script

PILOT_KINDS = (
    "take_over",
    "release",
    "mode",
    "sticks",
    "rc_lost",
    "rc_restored",
    "die",
    "start_switch_on",
    "start_switch_off",
)
#: the PX4 vehicle's pilot: ``take_over`` (mode switch to POSCTL, or ALTCTL without a position
#: estimate), ``release`` (switch back to OFFBOARD), ``mode:NAME``, ``sticks``, ``rc_lost``,
#: ``rc_restored``, ``die`` (the vehicle stops dead: no more frames, as if killed), and the
#: mission start switch
PILOT_VOCABULARY = PilotVocabulary(PILOT_KINDS)


def normalize_pilot_script(script: Iterable[Any] | None) -> tuple[PilotStep, ...]:
    """Accept ``(t_s, "action")`` tuples or objects with ``t_s``/``action`` (and stick fields,
    like the mission ``pilot:`` section's actions); return them sorted as :class:`PilotStep`.

    String actions: ``take_over``, ``release``, ``mode:NAME``, ``sticks:roll,pitch,yaw,throttle``,
    ``rc_lost``, ``rc_restored``, ``die``, ``start_switch_on``, ``start_switch_off``.
    """
    return parse_pilot_script(script, PILOT_VOCABULARY)


# ----------------------------------------------------------------------------- the vehicle


class MavlinkVehicle:
    """The simulated PX4 vehicle: a real-time loop around the commander, the flight modes, the
    MAVLink wire and the simulator.

    Each tick (1 ms): read the link, run the pilot, let the commander decide (land detector,
    failsafes), fly the behaviour (:class:`Px4Flight`), step the plant, send what is due.

    Parameters
    ----------
    url : pymavlink device of the main (offboard API) link, e.g. ``udpout:127.0.0.1:14540``
    flow_url : pymavlink device for the simulated PX4FLOW, or None
    seed : simulator seed (``numpy.random.default_rng(seed)``)
    vehicle, sensors : profile names for :func:`sim_backend.config.default_sim_config`
    params : PX4 parameter overrides (names of :data:`drivers.px4_params.PX4_PARAMS`)
    duration_s : stop after this many seconds (None: run until stopped)
    pilot_script : scripted RC pilot (see :func:`normalize_pilot_script`)
    position_estimate : the vehicle has its own local position estimate (EKF2 with flow/vision/
        GPS); False is the paper's setup, where only the companion has one
    rc : the safety pilot's RC link is present at start
    signing_key : 32-byte MAVLink 2 signing key: sign everything, accept only signed frames (and
        PX4's unsigned allow-list), as PX4 with signing enabled; None: no signing
    preflight_failure : make one of PX4's health checks fail: arming is refused with this text
        (e.g. ``"Preflight Fail: Accel Sensor 0 missing"``), to test refusal handling
    event_log : JSON-lines file for tests: every received setpoint, command, mode change and
        failsafe, stamped with ``time.monotonic()`` (shared by processes on one machine)
    simulation : a ready simulator object with the :class:`sim_backend.sim.Simulation` API
        (default: built from ``vehicle``/``sensors``/``seed``)
    start_switch_channel, start_switch_file : the pilot's mission start switch on this RC
        channel (6-18, low at boot), flipped by ``start_switch_on``/``start_switch_off`` pilot
        actions or the switch file (:mod:`sim_backend.start_switch`)
    """

    def __init__(
        self,
        url: str,
        flow_url: str | None = None,
        *,
        seed: int = 0,
        vehicle: str = "hummingbird",
        sensors: str = "default",
        params: Mapping[str, float] | None = None,
        duration_s: float | None = None,
        pilot_script: Iterable[Any] | None = None,
        position_estimate: bool = False,
        rc: bool = True,
        event_log: str | None = None,
        signing_key: bytes | None = None,
        preflight_failure: str | None = None,
        simulation: Any | None = None,
        clock_skew: float = 1.0,
        yaw_offset_rad: float = 0.0,
        sitl_profile: bool = False,
        start_switch_channel: int = DEFAULT_START_SWITCH_CHANNEL,
        start_switch_file: str | None = None,
        land_detector: bool | None = None,
        yaw_offset_local_frame: bool = False,
    ) -> None:
        if not (math.isfinite(clock_skew) and 0.9 <= clock_skew <= 1.1):
            raise ConfigError(f"clock skew must be within 0.9-1.1, got {clock_skew!r}", where="--clock-skew")
        if not math.isfinite(yaw_offset_rad):
            raise ConfigError("yaw offset must be finite", where="--yaw-offset-deg")
        #: the autopilot's clock runs at this many vehicle seconds per wall second (PX4 SITL: 0.98)
        self.clock_skew = clock_skew
        #: the vehicle's heading estimate minus the true heading (PX4 EKF2 on SIH: about 6 deg)
        self.yaw_offset_rad = yaw_offset_rad
        #: the offset rotates LOCAL_POSITION_NED too (an EKF2 on flow or vision, whose local frame
        #: follows its heading); False: only the attitude (EKF2 on GNSS, as SIH: the position is
        #: true NED while the heading is off)
        self.yaw_offset_local_frame = yaw_offset_local_frame
        #: what a stock PX4 v1.15 SITL did (px4 SITL observations in docs/px4.md): boots in HOLD,
        #: its onboard-link stream rates, no RC_CHANNELS without an RC, STATUSTEXT ending in a tab
        self.sitl_profile = sitl_profile
        #: PX4's land detector (thrust near idle, |vz| and rates small, about 1 s) instead of the
        #: plant's ground contact; default: with the SITL profile
        use_ld = sitl_profile if land_detector is None else land_detector
        self.px4_land = Px4LandDetector() if use_ld else None
        self.url = url
        self.flow_url = flow_url
        self.duration_s = duration_s
        self.pilot = normalize_pilot_script(pilot_script)
        self.sim = simulation if simulation is not None else _default_simulation(vehicle, sensors, seed)
        self.mass_kg = float(self.sim.config.vehicle.mass_kg)
        self.max_thrust_n, hover_norm = self._nominal_thrust(sitl_profile)
        merged: dict[str, float] = {"MPC_THR_HOVER": hover_norm}  # a tuned airframe's value (nominal model)
        merged.update(params or {})
        self.cmd = Px4Commander(merged, has_position=position_estimate, rc_present=rc)
        self.cmd.preflight_failure = preflight_failure
        if self.px4_land is not None:
            self.cmd.land_detect_s = 0.0
        if sitl_profile:
            self.cmd.user_mode = self.cmd.mode_after_disarm = Px4Mode.HOLD  # PX4 boots in HOLD
            self.cmd.manual_control_by_mode = True
        self.ctrl = ModeController(
            mass_kg=self.mass_kg, max_thrust_n=self.max_thrust_n, hover_norm=self.cmd.p["MPC_THR_HOVER"]
        )
        self.flight = Px4Flight(self.ctrl, land_detector=self.px4_land)
        self.signing_key = signing_key
        self._event_log_path = event_log
        self._event_file: Any = None
        self._stop = threading.Event()
        self._pilot = ScriptedPilot(self.pilot)  # + "take_over" / "release" from signal handlers
        self._sticks = (0.0, 0.0, 0.0, 0.5)
        self._offboard_switch = True  # the pilot's offboard switch (RC channel 5): "let the companion fly"
        self._first_arm_s: float | None = None
        self._home = (0.0, 0.0, 0.0)
        self._streams = wire.StreamSchedule(
            SITL_STREAM_HZ if sitl_profile else {name: hz for name, (_, hz) in STREAMS.items()}
        )
        self._next_hb_s = 0.0
        self._imu: Any = None
        self._flow_pending: list[Any] = []
        self._range_pending: list[Any] = []
        self._battery_v = float(getattr(self.sim, "battery_voltage_v", 12.4))
        self._battery_frac: float | None = None
        self._died = False
        self._next_truth_log_s = 0.0
        self._t_s = 0.0
        self.counts: dict[str, int] = {"rx": 0, "tx": 0, "setpoints": 0, "bad": 0}
        self._conn: Any = None
        self._flow: SimPx4Flow | None = None
        #: the pilot's mission start switch (sim_backend.start_switch): low at boot
        self.start_switch_channel = check_channel(start_switch_channel, lo=6, hi=18)
        self.start_switch_on = False
        self._switch_file = SwitchFile(start_switch_file) if start_switch_file else None

    def _nominal_thrust(self, sitl_profile: bool) -> tuple[float, float]:
        """(maximum thrust [N], MPC_THR_HOVER): what the firmware is told, the nominal model."""
        max_thrust_n = float(self.sim.config.vehicle.max_total_thrust_n())
        if sitl_profile:
            # SIH's quadrotor hovers at MPC_THR_HOVER 0.5 (learned 0.47-0.51 in flight): its
            # normalised thrust spans twice the weight
            return self.mass_kg * G_M_S2 / 0.5, 0.5
        return max_thrust_n, round(self.mass_kg * G_M_S2 / max_thrust_n, 2)

    # ------------------------------------------------------------------ control from outside
    def stop(self) -> None:
        """Ask the loop to end (thread-safe; also what SIGINT/SIGTERM do)."""
        self._stop.set()

    def pilot_request(self, action: str) -> None:
        """Thread/signal-safe pilot action: ``take_over`` or ``release``."""
        self._pilot.request(action)

    # ------------------------------------------------------------------ main loop
    def run(self) -> int:
        """Run in real time until stopped or ``duration_s``; returns the exit code."""
        try:
            self._conn = open_mavlink(self.url, source_system=SYSID, source_component=COMPID)
            if self.flow_url:
                self._flow = SimPx4Flow.open(self.flow_url)
        except BackendUnreachable as exc:
            log.error("%s", exc)
            return 3
        if self.signing_key is not None:
            # As PX4 with a signing key (docs/protocols.md#mavlink-signing): everything out is
            # signed; in, only correctly signed frames, plus PX4's unsigned allow-list. MAVSDK 4.1
            # cannot sign, so only a companion that signs for it (the backend's link thread) can
            # command us.
            self._conn.setup_signing(
                self.signing_key, sign_outgoing=True, allow_unsigned_callback=wire.px4_unsigned_allowed
            )
        if self._event_log_path:
            self._event_file = open(self._event_log_path, "a", buffering=1 << 16)  # noqa: SIM115
        self._event("start", url=self.url, flow=self.flow_url or "")
        try:
            self._loop()
        finally:
            self._event("stop", died=self._died)
            for c in (self._conn, self._flow):
                if c is not None:
                    try:
                        c.close()
                    except OSError:
                        pass
            if self._event_file is not None:
                self._event_file.close()
        return 0

    def _loop(self) -> None:
        t0 = time.monotonic()
        next_tick = t0
        while not self._stop.is_set():
            t = time.monotonic() - t0
            if self.duration_s is not None and t >= self.duration_s:
                break
            self._tick(t)
            if self._died:
                break
            next_tick += TICK_S
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:
                next_tick = time.monotonic()  # fell far behind (machine busy): do not burst

    def _tick(self, t: float) -> None:
        dt = t - self._t_s
        self._t_s = t
        self._receive(t)
        self._run_pilot(t)
        self._poll_start_switch(t)
        truth = self.sim.truth()
        cmd = self.cmd
        cmd.update(t, on_ground=self._on_ground(t, truth), sticks=self._sticks)
        if cmd.armed and self._first_arm_s is None:
            # the pilot's clock: mission time 0 is when the backend's arm() returns, which is
            # when PX4's spool-up after the first arming ends (docs/px4.md)
            self._first_arm_s = t + cmd.p["COM_SPOOLUP_TIME"] + PILOT_CLOCK_LAG_S
        self._drain_events(t)
        self._fly(t, dt, truth)
        self.sim.advance_to(t)
        self._collect()
        self._emit(t)
        if self._event_file is not None and t >= self._next_truth_log_s:
            self._next_truth_log_s = t + TRUTH_LOG_PERIOD_S
            self._event(
                "truth",
                pos=list(truth.pos_ned_m),
                vel=list(truth.vel_ned_m_s),
                on_ground=truth.on_ground,
                mode=cmd.mode.name,
                armed=cmd.armed,
                behaviour=cmd.behaviour(t),
            )

    def _on_ground(self, t: float, truth: Any) -> bool:
        """Landed as the vehicle's own land detector says (or the plant's ground contact)."""
        ld = self.px4_land
        if ld is None:
            return bool(truth.on_ground)
        imu = self._imu
        rate = math.sqrt(imu.rate_x_rad_s ** 2 + imu.rate_y_rad_s ** 2) if imu is not None else 0.0
        ld.update(t, armed=self.cmd.armed, thrust_norm=self.flight.thrust_norm_cmd,
                  hover_norm=self.ctrl.hover_thrust_n / self.max_thrust_n, vz_m_s=float(truth.vel_ned_m_s[2]),
                  rate_rad_s=rate)
        return ld.landed

    # ------------------------------------------------------------------ flying
    def _fly(self, t: float, dt: float, truth: Any) -> None:
        cmd = self.cmd
        self.sim.set_armed(cmd.armed)
        if not cmd.armed:
            return
        imu = self._imu
        att = (truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
        if imu is not None:
            att = (imu.roll_rad, imu.pitch_rad, imu.yaw_rad)
        home_xy = (self._home[0], self._home[1])
        roll, pitch, yaw, thrust, yaw_rate = self.flight.command(
            cmd.behaviour(t), dt, truth, att, self._sticks, home_xy, cmd.p["MPC_LAND_SPEED"]
        )
        self.sim.command_attitude(roll, pitch, yaw, thrust, yaw_rate_rad_s=yaw_rate)
        if imu is not None:
            self.ctrl.observe(thrust, imu.acc_z_m_s2, dt, in_air=not truth.on_ground)

    # ------------------------------------------------------------------ pilot
    def _poll_start_switch(self, t: float) -> None:
        """The switch file (tests flip the start switch through it before any arming)."""
        if self._switch_file is None:
            return
        pos = self._switch_file.poll(t)
        if pos is not None and pos != self.start_switch_on:
            self.start_switch_on = pos
            self._event("start_switch", on=pos)

    def _run_pilot(self, t: float) -> None:
        for action in self._pilot.take_requests():
            self._pilot_action(t, PilotStep(t, action))
        if self._first_arm_s is None:
            return
        for step in self._pilot.due(t - self._first_arm_s):
            self._pilot_action(t, step)

    def _pilot_action(self, t: float, step: PilotStep) -> None:
        cmd = self.cmd
        self._event("pilot", action=step.kind, mode=step.mode.name if step.mode else "")
        if step.kind == "take_over":
            target = Px4Mode.POSCTL if cmd.has_position else Px4Mode.ALTCTL
            self._pilot_mode(t, target)
        elif step.kind == "release":
            self._sticks = (0.0, 0.0, 0.0, 0.5)
            self._pilot_mode(t, Px4Mode.OFFBOARD)
        elif step.kind == "mode" and step.mode is not None:
            self._pilot_mode(t, step.mode)
        elif step.kind == "sticks":
            self._sticks = step.sticks
        elif step.kind == "rc_lost":
            cmd.set_rc(t, False)
        elif step.kind == "rc_restored":
            cmd.set_rc(t, True)
        elif step.kind == "die":
            self._died = True
        elif step.kind in ("start_switch_on", "start_switch_off"):
            self.start_switch_on = step.kind == "start_switch_on"

    def _pilot_mode(self, t: float, mode: Px4Mode) -> None:
        if not self.cmd.rc_present:
            return  # a pilot without a link cannot switch anything
        # the switch moves whatever PX4 then makes of it (RC_MAP_OFFB_SW on channel 5)
        self._offboard_switch = mode is Px4Mode.OFFBOARD
        out = self.cmd.request_mode(t, mode, source="rc")
        if out.result != MAV_RESULT_ACCEPTED:
            self._statustext(out.text)
            self._event("pilot_refused", mode=mode.name, text=out.text)

    # ------------------------------------------------------------------ receiving
    def _receive(self, t: float) -> None:
        conn = self._conn
        for _ in range(200):  # bounded per tick: a flood cannot starve the plant
            try:
                msg = conn.recv_msg()
            except (OSError, ValueError) as exc:
                self.counts["bad"] += 1
                log.debug("recv error: %s", exc)
                return
            if msg is None:
                return
            self.counts["rx"] += 1
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self.counts["bad"] += 1
                continue
            try:
                self._handle(t, msg, mtype)
            except (ValueError, TypeError, KeyError) as exc:  # malformed content: drop and count
                self.counts["bad"] += 1
                log.debug("dropped %s: %s", mtype, exc)

    def _handle(self, t: float, msg: Any, mtype: str) -> None:
        if mtype == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, SYSID) or msg.target_component not in (0, COMPID):
                return
            self._on_setpoint(t, msg)
        elif mtype == "COMMAND_LONG":
            if msg.target_system not in (0, SYSID) or msg.target_component not in (0, COMPID):
                return
            self._on_command(t, msg)
        elif mtype == "COMMAND_INT":
            self._ack(msg, MAV_RESULT_UNSUPPORTED)
        elif mtype == "PARAM_REQUEST_READ":
            self._on_param_read(msg)
        elif mtype == "PARAM_REQUEST_LIST":
            for i, name in enumerate(PX4_PARAMS):
                self._send_param(name, i)
        elif mtype == "PARAM_SET":
            self._on_param_set(msg)
        elif mtype == "TIMESYNC":
            if msg.tc1 == 0:
                self._conn.mav.timesync_send(int(time.monotonic() * 1e9), msg.ts1)

    def _on_setpoint(self, t: float, msg: Any) -> None:
        mask = int(msg.type_mask)
        self.counts["setpoints"] += 1
        self._event("setpoint", thrust=float(msg.thrust), mask=mask, q=[float(v) for v in msg.q])
        if not math.isfinite(msg.thrust) or not all(math.isfinite(v) for v in msg.q):
            self.counts["bad"] += 1
            return  # PX4 drops non-finite setpoints (and they are not proof of life)
        self.cmd.on_setpoint(t)
        prev = self.flight.sp
        thrust = prev.thrust_norm if (mask & 64 and prev is not None) else clamp(float(msg.thrust), 0.0, 1.0)
        if not mask & 128:
            roll, pitch, yaw = quat_to_euler(*unit_quat(*(float(v) for v in msg.q)))
            yaw_rate = None if mask & 4 else float(msg.body_yaw_rate)
            self.flight.sp = OffboardSetpoint(t, roll, pitch, yaw, thrust, yaw_rate, None)
        elif not mask & 7:
            rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
            if prev is None or prev.rates_frd_rad_s is None:
                tr = self.sim.truth()
                prev = OffboardSetpoint(t, tr.roll_rad, tr.pitch_rad, tr.yaw_rad, thrust, None, rates)
            self.flight.sp = OffboardSetpoint(
                t, prev.roll_rad, prev.pitch_rad, prev.yaw_rad, thrust, rates[2], rates
            )

    def _on_command(self, t: float, msg: Any) -> None:
        c = int(msg.command)
        handler = self._command_handlers().get(c)
        out = handler(t, msg) if handler is not None else Outcome(MAV_RESULT_UNSUPPORTED)
        if out is None:
            return  # answered (ACK and the message asked for) by the handler
        if out.text:
            self._statustext(out.text)  # PX4 prints the reason as it refuses; it goes out before the ACK
        self._ack(msg, out.result)
        self._event(
            "command",
            command=c,
            result=out.result,
            text=out.text,
            p1=float(msg.param1),
            p2=float(msg.param2),
            p3=float(msg.param3),
        )
        self._drain_events(t)

    def _command_handlers(self) -> dict[int, Callable[[float, Any], Outcome | None]]:
        return {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink2.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink2.MAV_CMD_NAV_LAND: lambda t, _msg: self.cmd.request_mode(t, Px4Mode.LAND),
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
        }

    def _cmd_arm_disarm(self, t: float, msg: Any) -> Outcome:
        forced = wire.iparam(msg.param2) == 21196
        action = wire.iparam(msg.param1)
        if action == 1:
            out = self.cmd.request_arm(t)
            if out.result == MAV_RESULT_ACCEPTED:
                self._home = self.sim.truth().pos_ned_m  # PX4 sets home at arming
            return out
        if action == 0:
            return self.cmd.request_disarm(t, forced=forced, landed=self._landed_now())
        return Outcome(MAV_RESULT_DENIED, "Unsupported ARM_DISARM param")

    def _cmd_set_mode(self, t: float, msg: Any) -> Outcome:
        p1, p2, p3 = wire.iparam(msg.param1), wire.iparam(msg.param2), wire.iparam(msg.param3)
        mode = wire.mode_from_command(p1, p2, p3)
        if mode is None:
            return Outcome(MAV_RESULT_DENIED, "Unsupported mode")
        return self.cmd.request_mode(t, mode)

    def _cmd_request_message(self, _t: float, msg: Any) -> Outcome | None:
        mid = wire.iparam(msg.param1)
        if mid == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._ack(msg, MAV_RESULT_ACCEPTED)
            self._send(wire.autopilot_version_msg())
        elif mid == mavlink2.MAVLINK_MSG_ID_HOME_POSITION:
            self._ack(msg, MAV_RESULT_ACCEPTED)
            self._send(wire.home_position_msg(self._home, self._t_s))
        elif self._streams.send_now(mid):
            self._ack(msg, MAV_RESULT_ACCEPTED)
        else:
            return Outcome(MAV_RESULT_UNSUPPORTED)
        return None

    def _cmd_capabilities(self, _t: float, msg: Any) -> None:
        self._ack(msg, MAV_RESULT_ACCEPTED)
        self._send(wire.autopilot_version_msg())

    def _cmd_message_interval(self, _t: float, msg: Any) -> Outcome:
        ok = self._streams.set_interval(wire.iparam(msg.param1), msg.param2)
        return Outcome(MAV_RESULT_ACCEPTED if ok else MAV_RESULT_UNSUPPORTED)

    def _on_param_read(self, msg: Any) -> None:
        pid = wire.param_id(msg.param_id)
        idx = int(msg.param_index)
        names = list(PX4_PARAMS)
        if idx >= 0:
            if idx < len(names):
                self._send_param(names[idx], idx)
            return
        if pid in PX4_PARAMS:
            self._send_param(pid, names.index(pid))
        # an unknown name gets no answer, as on PX4 (the client times out)

    def _on_param_set(self, msg: Any) -> None:
        pid = wire.param_id(msg.param_id)
        spec = PX4_PARAMS.get(pid)
        if spec is None:
            return
        value = decode_param_value(float(msg.param_value), spec.mav_type)
        try:
            self.cmd.p[pid] = validate_param(pid, value)
        except ConfigError as exc:
            self._statustext(f"param {pid}: {exc}"[:50])
        if pid == "MPC_THR_HOVER":
            self.ctrl.hover_norm = self.cmd.p[pid]
        self._event("param_set", name=pid, value=self.cmd.p[pid])
        self._send_param(pid, list(PX4_PARAMS).index(pid))

    # ------------------------------------------------------------------ sending
    def _send(self, msg: Any) -> None:
        try:
            self._conn.mav.send(msg)
            self.counts["tx"] += 1
        except OSError as exc:  # nobody listening yet (ECONNREFUSED on loopback): try again next time
            log.debug("send failed: %s", exc)

    def _ack(self, msg: Any, result: int) -> None:
        self._send(wire.ack_msg(msg, result))

    def _statustext(self, text: str) -> None:
        if text:
            self._send(wire.statustext_msg(text, sitl_profile=self.sitl_profile))

    def _send_param(self, name: str, index: int) -> None:
        self._send(wire.param_value_msg(name, index, self.cmd.p[name]))

    def _heartbeat(self) -> None:
        cmd = self.cmd
        self._send(wire.heartbeat_msg(cmd.mode, armed=cmd.armed, failsafe=bool(cmd.failsafe)))

    def _drain_events(self, t: float) -> None:
        cmd = self.cmd
        if cmd.events:
            for kind, detail in cmd.events:
                self._event(kind, detail=detail, mode=cmd.mode.name, armed=cmd.armed)
                if kind in ("failsafe", "disarmed", "override"):
                    log.info("t=%.2f %s: %s", t, kind, detail)
            cmd.events.clear()
        if cmd.changed:
            cmd.changed = False
            if not self.sitl_profile:
                # right after the change, as MAVSDK's probe vehicle does; PX4 v1.15 SITL's onboard
                # link does not: the mode shows on its next 1 Hz heartbeat (up to 1 s later)
                self._heartbeat()
                self._next_hb_s = t + HEARTBEAT_PERIOD_S

    def _collect(self) -> None:
        batch = self.sim.take_samples()
        if batch.imu:
            self._imu = batch.imu[-1]
        if batch.flow:
            self._flow_pending.extend(batch.flow)
        if batch.range:
            self._range_pending.extend(batch.range)
        if batch.battery:
            b = batch.battery[-1]
            self._battery_v = float(b.voltage_v)
            self._battery_frac = b.remaining_frac

    def _emit(self, t: float) -> None:
        if t >= self._next_hb_s:
            self._next_hb_s = t + HEARTBEAT_PERIOD_S
            self._heartbeat()
        boot_ms = int(t * self.clock_skew * 1000.0) & 0xFFFFFFFF
        for name in self._streams.due(t):
            if name == "RC_CHANNELS":
                self._send_rc(boot_ms)
                continue
            msg = self._stream_msg(name, boot_ms)
            if msg is not None:
                self._send(msg)
        if self._flow is not None:
            self._flow.emit(t, self._flow_pending, self._range_pending)
        self._flow_pending.clear()
        self._range_pending.clear()

    def _stream_msg(self, name: str, boot_ms: int) -> Any:
        """The stream's message now (None: nothing to send, e.g. no IMU sample yet)."""
        imu = self._imu
        if name == "ATTITUDE" and imu is not None:
            return wire.attitude_msg(boot_ms, imu, wrap_pi(imu.yaw_rad + self.yaw_offset_rad))
        if name == "ATTITUDE_QUATERNION" and imu is not None:
            q = euler_to_quat(imu.roll_rad, imu.pitch_rad, imu.yaw_rad)
            return wire.attitude_quaternion_msg(boot_ms, q, imu)
        if name == "HIGHRES_IMU" and imu is not None:
            return wire.highres_imu_msg(imu, self.clock_skew)
        if name == "LOCAL_POSITION_NED" and self.cmd.has_position:
            tr = self.sim.truth()
            frame_yaw = self.yaw_offset_rad if self.yaw_offset_local_frame else 0.0
            return wire.local_position_msg(boot_ms, tr.pos_ned_m, tr.vel_ned_m_s, frame_yaw)
        if name == "EXTENDED_SYS_STATE":
            return wire.extended_sys_state_msg(self._landed_state())
        if name == "SYS_STATUS":
            valid = self.cmd.attitude_valid
            return wire.sys_status_msg(self._battery_v, self._battery_frac, attitude_valid=valid)
        if name == "BATTERY_STATUS":
            return wire.battery_status_msg(self._battery_v, self._battery_frac)
        return None

    def _send_rc(self, boot_ms: int) -> None:
        if not self.cmd.rc_present and self.sitl_profile and not self.cmd.rc_ever:
            return  # PX4 without an RC sends no RC_CHANNELS at all
        self._send(
            wire.rc_channels_msg(
                boot_ms,
                self._sticks if self.cmd.rc_present else None,
                offboard_switch=self._offboard_switch,
                start_switch_channel=self.start_switch_channel,
                start_switch_on=self.start_switch_on,
            )
        )

    def _landed_now(self) -> bool:
        return self.px4_land.landed if self.px4_land is not None else bool(self.sim.truth().on_ground)

    def _landed_state(self) -> int:
        cmd = self.cmd
        if not cmd.armed:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        on_ground = self._landed_now()
        if on_ground:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        b = cmd.behaviour(self._t_s)
        return (
            mavlink2.MAV_LANDED_STATE_LANDING
            if b in (LAND_B, DESCEND_B)
            else mavlink2.MAV_LANDED_STATE_IN_AIR
        )

    # ------------------------------------------------------------------ test log
    def _event(self, kind: str, **fields: Any) -> None:
        f = self._event_file
        if f is None:
            return
        rec = {"mono_s": time.monotonic(), "t_s": self._t_s, "event": kind, **fields}
        f.write(json.dumps(rec) + "\n")
        if kind != "setpoint":
            f.flush()


def _default_simulation(vehicle: str, sensors: str, seed: int) -> Any:
    from sim_backend.config import default_sim_config
    from sim_backend.sim import Simulation

    return Simulation(default_sim_config(vehicle=vehicle, sensors=sensors), np.random.default_rng(seed))


# import-compatible names of the pieces that moved to sim_backend.px4_wire
_OffboardSetpoint = OffboardSetpoint
_STREAM_BY_ID = wire.STREAM_BY_ID
_px4_unsigned_allowed = wire.px4_unsigned_allowed
_iparam = wire.iparam
_param_id = wire.param_id
_mode_from_command = wire.mode_from_command


# ----------------------------------------------------------------------------- entry points


def run_mavlink_vehicle(
    url: str,
    flow_url: str | None = None,
    *,
    seed: int = 0,
    vehicle: str = "hummingbird",
    sensors: str = "default",
    params: Mapping[str, float] | None = None,
    duration_s: float | None = None,
    pilot_script: Iterable[Any] | None = None,
    position_estimate: bool = False,
    rc: bool = True,
    event_log: str | None = None,
    signing_key: bytes | None = None,
    preflight_failure: str | None = None,
    clock_skew: float = 1.0,
    yaw_offset_rad: float = 0.0,
    sitl_profile: bool = False,
    start_switch_channel: int = DEFAULT_START_SWITCH_CHANNEL,
    start_switch_file: str | None = None,
    land_detector: bool | None = None,
    yaw_offset_local_frame: bool = False,
) -> int:
    """Run the simulated PX4 vehicle until SIGINT/SIGTERM or ``duration_s`` (blocking).

    Returns 0 on a clean stop, 3 when a link cannot be opened. Raises ConfigError for bad
    parameters or pilot scripts (the CLI turns that into exit code 2). In the main thread,
    SIGINT/SIGTERM stop it cleanly, SIGUSR1 makes the pilot take over, SIGUSR2 hands back.
    """
    veh = MavlinkVehicle(
        url,
        flow_url,
        seed=seed,
        vehicle=vehicle,
        sensors=sensors,
        params=params,
        duration_s=duration_s,
        pilot_script=pilot_script,
        position_estimate=position_estimate,
        rc=rc,
        event_log=event_log,
        signing_key=signing_key,
        preflight_failure=preflight_failure,
        clock_skew=clock_skew,
        yaw_offset_rad=yaw_offset_rad,
        sitl_profile=sitl_profile,
        start_switch_channel=start_switch_channel,
        start_switch_file=start_switch_file,
        land_detector=land_detector,
        yaw_offset_local_frame=yaw_offset_local_frame,
    )
    return run_with_signals(
        veh.run,
        {
            signal.SIGINT: veh.stop,
            signal.SIGTERM: veh.stop,
            signal.SIGUSR1: lambda: veh.pilot_request("take_over"),
            signal.SIGUSR2: lambda: veh.pilot_request("release"),
        },
    )


def _parse_params(items: Sequence[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--param needs NAME=VALUE, got {item!r}", where="--param")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--param {name}: not a number: {value!r}", where="--param") from None
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim_backend.mavlink_vehicle --mavlink URL [...]`` (tests and manual runs)."""
    ap = argparse.ArgumentParser(prog="python -m sim_backend.mavlink_vehicle")
    ap.add_argument("--mavlink", required=True)
    ap.add_argument("--flow", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vehicle", default="hummingbird")
    ap.add_argument("--sensors", default="default")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument(
        "--pilot",
        action="append",
        default=[],
        metavar="T_S:ACTION",
        help="pilot action at T_S seconds after first arming, e.g. 3:take_over",
    )
    ap.add_argument("--position-estimate", action="store_true")
    ap.add_argument("--no-rc", action="store_true")
    ap.add_argument("--event-log", default=None)
    ap.add_argument("--preflight-fail", default=None, metavar="TEXT", help="refuse arming with this text")
    ap.add_argument("--signing-key", default=None, metavar="HEX", help="32-byte MAVLink 2 key, hex")
    ap.add_argument("--clock-skew", type=float, default=1.0, help="autopilot clock rate vs wall time")
    ap.add_argument("--yaw-offset-deg", type=float, default=0.0, help="EKF heading error")
    ap.add_argument("--sitl-profile", action="store_true", help="behave like a stock PX4 v1.15 SITL")
    ap.add_argument("--yaw-offset-local-frame", action="store_true",
                    help="the yaw offset rotates LOCAL_POSITION_NED too (EKF2 without GNSS)")
    ld = ap.add_mutually_exclusive_group()
    ld.add_argument("--px4-land-detector", dest="land_detector", action="store_true", default=None,
                    help="PX4's land detector timing (default with --sitl-profile)")
    ld.add_argument("--plant-land-detector", dest="land_detector", action="store_false",
                    help="landed = the plant's ground contact for 0.5 s")
    ap.add_argument("--start-switch-channel", type=int, default=DEFAULT_START_SWITCH_CHANNEL)
    ap.add_argument("--start-switch-file", default=None, metavar="FILE", help="on/off: the start switch")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        pilot = [(float(p.split(":", 1)[0]), p.split(":", 1)[1]) for p in args.pilot]
        return run_mavlink_vehicle(
            args.mavlink,
            args.flow,
            seed=args.seed,
            vehicle=args.vehicle,
            sensors=args.sensors,
            params=_parse_params(args.param),
            duration_s=args.duration,
            pilot_script=pilot,
            position_estimate=args.position_estimate,
            rc=not args.no_rc,
            event_log=args.event_log,
            preflight_failure=args.preflight_fail,
            signing_key=bytes.fromhex(args.signing_key) if args.signing_key else None,
            clock_skew=args.clock_skew,
            yaw_offset_rad=math.radians(args.yaw_offset_deg),
            sitl_profile=args.sitl_profile,
            start_switch_channel=args.start_switch_channel,
            start_switch_file=args.start_switch_file,
            land_detector=args.land_detector,
            yaw_offset_local_frame=args.yaw_offset_local_frame,
        )
    except (ConfigError, ValueError, IndexError) as exc:
        sys.stderr.write(f"sim-vehicle: error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
