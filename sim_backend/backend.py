"""The in-process simulator as a :class:`~flightstack.core.backend.VehicleBackend`.

Two command levels, like the two kinds of real vehicle:
- ``CommandLevel.MOTOR``: the stack's UDE attitude loop and mixer send rotor speeds (the
  AscTec-with-custom-firmware / paper setup);
- ``CommandLevel.ATTITUDE``: roll/pitch/yaw + thrust into the simulator's PX4-like attitude
  controller, so the PX4 path can be rehearsed in-process.

Time: in lockstep mode the backend registers an advance hook on the
:class:`~flightstack.runtime.clock.LockstepClock`, so the plant is stepped exactly up to each
instant the loop's clock jumps to, before any task wakes. In real-time mode ``run()`` steps the
plant to the monotonic clock every millisecond-ish and the attitude thread's commands are
handed over under a lock.

The scripted safety pilot and injected faults (mission ``pilot:`` and ``faults:``) live here:
the pilot publishes ``RcSample``s and, once control is released to it, flies the vehicle
through the simulator's attitude controller from its sticks.

The vehicle's own link-loss failsafe (like PX4's ``COM_OF_LOSS_T`` + ``COM_OBL_RC_ACT`` = land) also
lives here: once commands have flowed, ``link_loss_timeout_s`` without one while armed and not
handed to the pilot starts the vehicle's own descent (``AUTO_LAND``: level, heading held,
``FAILSAFE_DESCENT_M_S`` down, on the plant's truth: it is the vehicle's autopilot, not the
stack); its land detector disarms it ``LAND_DETECT_S`` after touchdown. Commands that arrive
again are ignored until it has disarmed (PX4 does not return to offboard by itself).
``LinkStatus.landed_state`` is the vehicle's own land detector (see :meth:`SimBackend.landed_state`).
"""

from __future__ import annotations

import asyncio
import math
import threading
from dataclasses import dataclass

import numpy as np

from flightstack.core.backend import SensorStreams
from flightstack.core.errors import CommandRejected, LinkLost
from flightstack.core.types import (
    AttitudeThrustCommand,
    CommandLevel,
    ImuSample,
    LinkStatus,
    MotorCommand,
    RcSample,
    TruthSample,
)
from flightstack.mission.spec import FAULT_NAMES as _SPEC_FAULT_NAMES
from sim_backend.config import SimConfig
from sim_backend.sim import FAULTS as SIM_FAULTS
from sim_backend.sim import Simulation

G_M_S2 = 9.80665
PILOT_MAX_TILT_RAD = math.radians(20.0)  # full stick deflection, like a typical attitude-mode RC setup
PILOT_MAX_YAW_RATE_RAD_S = math.radians(90.0)
PILOT_MAX_CLIMB_M_S = 0.5  # full throttle stick: climb rate the scripted pilot flies
PILOT_KP_N_S_PER_M = 3.0  # pilot's "feel" for vertical speed (N per m/s)
PILOT_KI_N_PER_M = 4.0  # how fast the pilot re-trims the throttle (N per m)
RC_RATE_HZ = 50.0  # RC receivers report at ~50 Hz
LINK_RATE_HZ = 10.0
# the mission file's fault kinds (one list: the schema validates them, the simulator injects them)
FAULT_NAMES = _SPEC_FAULT_NAMES
LINK_LOSS_TIMEOUT_S = 1.0  # PX4 COM_OF_LOSS_T default (offboard signal lost -> failsafe)
FAILSAFE_DESCENT_M_S = 0.5  # the vehicle's own descent on link loss (PX4 MPC_LAND_SPEED order)
FAILSAFE_KP_N_S_PER_M = 3.0  # its vertical-speed loop (N per m/s)
FAILSAFE_KI_N_PER_M = 4.0  # and the integrator that learns the hover thrust (N per m)
MOTOR_CMD_HOLD_S = 0.1  # motor level: rotor commands this old -> the firmware holds it level itself
FAILSAFE_RAMP_S = 1.0  # the descent speed setpoint ramps up over this long (no sag at the start)
LAND_DETECT_S = 1.0  # ground contact this long -> landed (PX4 LNDMC_TRIG_TIME 1 s) -> disarm
TAKEOFF_DETECT_S = 0.1  # off the ground this long -> in the air


@dataclass(frozen=True, slots=True)
class PilotAction:
    """A scripted pilot action at mission time ``t_s``: take_over | sticks | release."""

    t_s: float
    action: str
    roll_norm: float = 0.0
    pitch_norm: float = 0.0
    yaw_norm: float = 0.0
    throttle_norm: float = 0.5


@dataclass(frozen=True, slots=True)
class FaultWindow:
    """A fault from ``start_s`` to ``end_s`` (mission time) with its optional magnitudes (None:
    the simulator's default, :data:`sim_backend.sim.FAULT_DEFAULTS`)."""

    name: str
    start_s: float
    end_s: float
    value: float | None = None
    motor: int | None = None
    gyro_rad_s: float | None = None
    accel_m_s2: float | None = None

    @classmethod
    def from_spec(cls, f: object) -> FaultWindow:
        """From a mission's ``FaultSpec`` (or anything with its attributes)."""
        return cls(
            str(getattr(f, "name")),  # noqa: B009
            float(getattr(f, "start_s")),  # noqa: B009
            float(getattr(f, "end_s")),  # noqa: B009
            getattr(f, "value", None),
            getattr(f, "motor", None),
            getattr(f, "gyro_rad_s", None),
            getattr(f, "accel_m_s2", None),
        )

    def params(self) -> dict[str, float | int | None]:
        return {
            "value": self.value,
            "motor": self.motor,
            "gyro_rad_s": self.gyro_rad_s,
            "accel_m_s2": self.accel_m_s2,
        }


class SimBackend(SensorStreams):
    """Simulator backend. ``realtime=False`` requires a :class:`LockstepEventLoop`."""

    name = "sim"

    def __init__(
        self,
        config: SimConfig,
        *,
        seed: int = 0,
        command_level: CommandLevel = CommandLevel.MOTOR,
        realtime: bool = False,
        link_loss_timeout_s: float = LINK_LOSS_TIMEOUT_S,
    ) -> None:
        if not (math.isfinite(link_loss_timeout_s) and link_loss_timeout_s > 0.0):
            raise ValueError(f"link_loss_timeout_s must be > 0, got {link_loss_timeout_s!r}")
        self.config = config
        self.link_loss_timeout_s = link_loss_timeout_s
        self.seed = seed
        self.command_level = command_level
        self.realtime = realtime
        self.lockstep_pacing = True
        self._script_changed = False
        self._rc_dirty = False
        self.sim = Simulation(config, np.random.default_rng(seed))
        self.open_streams()
        self._lock = threading.Lock()
        self._armed = False
        self._released = False  # control handed to the (scripted) pilot
        self._connected = False
        self._closed = False
        self._pilot: tuple[PilotAction, ...] = ()
        self._faults: tuple[FaultWindow, ...] = ()
        self._mission_t0_s: float | None = None
        self._pilot_idx = 0
        self._stick = PilotAction(0.0, "release")
        self._override = False
        self._active_faults: set[str] = set()
        self._active_windows: dict[str, FaultWindow] = {}
        # the vehicle's own link-loss failsafe and land detector (sim time)
        self._last_cmd_sim_s: float | None = None  # None: no command since arming
        self._failsafe = False
        self._failsafe_yaw_rad = 0.0
        self._failsafe_trim_n = 0.0
        self._failsafe_t_s = 0.0
        self._failsafe_start_s = 0.0
        self._holding = False  # motor level: the firmware holds the vehicle level (commands stale)
        self._failsafe_events: list[tuple[float, str]] = []
        self._contact_since_s: float | None = 0.0
        self._airborne_since_s: float | None = None
        self._landed_state = "on_ground"
        m = config.mismatch
        self.mismatch_fracs = {
            "mass_frac": m.mass_scale - 1.0,
            "inertia_frac": m.inertia_scale - 1.0,
            "thrust_constant_frac": m.thrust_coeff_scale - 1.0,
        }
        self._next_rc_s = 0.0
        self._next_link_s = 0.0
        #: spare RC channels (6..8, 0..1) a test moves with set_rc_channel: the start switch
        self._rc_extra = [0.0, 0.0, 0.0]
        self._counts = {"imu": 0, "flow": 0, "range": 0, "battery": 0, "rc": 0, "motor_cmd": 0, "att_cmd": 0}
        self._t_start_s = 0.0
        self._hover_thrust_n = config.vehicle.mass_kg * G_M_S2
        self._pilot_trim_n = self._hover_thrust_n
        self._pilot_t_s = 0.0

    # ------------------------------------------------------------------ scripting
    def set_rc_channel(self, channel: int, value_norm: float) -> None:
        """Move a spare RC channel (6..8) to ``value_norm`` in 0..1: the pilot's start switch
        for the standby daemon (thread-safe enough: one float store)."""
        if not 6 <= channel <= 8 or not math.isfinite(value_norm):
            raise ValueError(f"spare RC channels are 6..8 with a finite value, got {channel}, {value_norm!r}")
        self._rc_extra[channel - 6] = min(1.0, max(0.0, float(value_norm)))

    def rc_channels_norm(self) -> tuple[float, ...]:
        """The simulated receiver's 8 channels in 0..1, in channel order: roll, pitch, throttle,
        yaw, the offboard switch (1: the stack flies, 0: the pilot took over), then the spare
        channels 6..8; () with the RC lost."""
        if "rc_loss" in self._active_faults:
            return ()
        s = self._stick
        return (
            (s.roll_norm + 1.0) / 2.0,
            (s.pitch_norm + 1.0) / 2.0,
            s.throttle_norm,
            (s.yaw_norm + 1.0) / 2.0,
            0.0 if self._override else 1.0,
            *self._rc_extra,
        )

    def load_script(self, pilot: tuple[PilotAction, ...] = (), faults: tuple[FaultWindow, ...] = ()) -> None:
        for f in faults:
            if f.name not in FAULT_NAMES:
                raise ValueError(f"unknown fault {f.name!r}")
        self._pilot = tuple(sorted(pilot, key=lambda a: a.t_s))
        self._faults = tuple(faults)

    def start_mission_clock(self, t0_s: float) -> None:
        """Scripts use mission time; the runtime tells us when mission time 0 is."""
        self._mission_t0_s = t0_s

    def fault_active(self, name: str) -> bool:
        return name in self._active_faults

    # ------------------------------------------------------------------ lifecycle
    async def connect(self) -> None:
        loop = asyncio.get_running_loop()
        clock = getattr(loop, "lockstep_clock", None)
        if not self.realtime:
            if clock is None:
                raise RuntimeError("lockstep simulation needs a LockstepEventLoop")
            clock.add_advance_hook(self._advance_hook)
            self._t_start_s = clock.now_s
        else:
            self._t_start_s = loop.time()
        self._connected = True
        self._publish(self._t_start_s)

    def _sim_time(self, flight_t_s: float) -> float:
        return flight_t_s - self._t_start_s

    def _flight_time(self, sim_t_s: float) -> float:
        return sim_t_s + self._t_start_s

    async def run(self) -> None:
        """Lockstep: nothing to do (the clock hook steps the plant); real time: pace the plant."""
        if not self.realtime:
            # Lockstep time jumps straight to the next timer: wake at the IMU rate so samples
            # are published (and the estimator runs) at sensor rate even when no fast loop runs.
            # A runtime whose own fast loop already ticks at that rate turns this off.
            loop = asyncio.get_running_loop()
            period = 1.0 / self.config.sensors.imu_rate_hz
            k = 0
            t0 = loop.time()
            while not self._closed:
                if not self.lockstep_pacing:
                    await asyncio.Event().wait()
                k += 1
                delay = t0 + k * period - loop.time()
                await asyncio.sleep(delay if delay > 0 else 0)
            return
        loop = asyncio.get_running_loop()
        while not self._closed:
            now = loop.time()
            with self._lock:
                self._step_to(now)
            await asyncio.sleep(0.001)

    def _advance_hook(self, flight_t_s: float) -> None:
        self._step_to(flight_t_s)

    def _step_to(self, flight_t_s: float) -> None:
        self._update_scripts(flight_t_s)
        self._vehicle_failsafe()
        self.sim.advance_to(self._sim_time(flight_t_s))
        self._land_detector()
        self._publish(flight_t_s)

    def _update_scripts(self, flight_t_s: float) -> None:
        t0 = self._mission_t0_s
        if t0 is None:
            return
        mt = flight_t_s - t0
        pilot = self._pilot
        while self._pilot_idx < len(pilot) and pilot[self._pilot_idx].t_s <= mt:
            act = self._pilot[self._pilot_idx]
            self._pilot_idx += 1
            self._script_changed = True
            self._rc_dirty = True  # the pilot moved a switch/stick: the receiver reports it now
            if act.action == "take_over":
                self._override = True
            elif act.action == "release":
                self._override = False
                self._stick = PilotAction(act.t_s, "release")
            elif act.action == "sticks":
                self._stick = act
        if not self._faults and not self._active_windows:
            # no fault scripted (the common flight): nothing to open or close
            if self._released:
                self._fly_pilot()
            return
        windows = {f.name: f for f in self._faults if f.start_s <= mt < f.end_s}
        if windows != self._active_windows:
            self._script_changed = True
            for name in SIM_FAULTS:
                now_w, was_w = windows.get(name), self._active_windows.get(name)
                if now_w != was_w:
                    if now_w is None:
                        self.sim.set_fault(name, False)
                    else:
                        self.sim.set_fault(name, True, **now_w.params())  # type: ignore[arg-type]
            self._active_windows = windows
            self._active_faults = set(windows)
        if self._released:
            self._fly_pilot()

    def _fly_pilot(self) -> None:
        """The scripted pilot flies attitude mode and, like a person, holds height by feel:
        throttle = trim + a PI on vertical speed (the trim is learned, as a pilot re-trims for a
        heavier plant or a sagging battery); stick throttle above/below centre climbs/sinks."""
        s = self._stick
        truth = self.sim.truth()
        t = self.sim.t_s
        dt = min(max(t - self._pilot_t_s, 0.0), 0.05)
        self._pilot_t_s = t
        vz = truth.vel_ned_m_s[2]
        climb_cmd_m_s = -(s.throttle_norm - 0.5) * PILOT_MAX_CLIMB_M_S if s.action == "sticks" else 0.0
        err = vz - climb_cmd_m_s  # NED: positive = sinking faster than wanted -> more thrust
        self._pilot_trim_n += PILOT_KI_N_PER_M * err * dt
        thrust = self._pilot_trim_n + PILOT_KP_N_S_PER_M * err
        self.sim.command_attitude(
            s.roll_norm * PILOT_MAX_TILT_RAD,
            s.pitch_norm * PILOT_MAX_TILT_RAD,
            truth.yaw_rad,
            thrust,
            s.yaw_norm * PILOT_MAX_YAW_RATE_RAD_S,
        )

    def _publish(self, flight_t_s: float) -> None:
        b_imu, b_flow, b_range, b_bat = self.sim.take_sample_lists()
        off = self._t_start_s
        if b_imu:
            self.imu.publish(_shift_imu(b_imu[-1], off))
            self._counts["imu"] += len(b_imu)
        if b_flow:
            for f in b_flow:
                self.flow.publish(_shift(f, off))
            self._counts["flow"] += len(b_flow)
        if b_range:
            for r in b_range:
                self.range.publish(_shift(r, off))
            self._counts["range"] += len(b_range)
        if b_bat:
            self.battery.publish(_shift(b_bat[-1], off))
            self._counts["battery"] += len(b_bat)
        if flight_t_s >= self._next_rc_s or self._rc_dirty:
            self._rc_dirty = False
            self._next_rc_s = flight_t_s + 1.0 / RC_RATE_HZ
            s = self._stick
            self.rc.publish(
                RcSample(
                    timestamp_s=flight_t_s,
                    roll_norm=s.roll_norm,
                    pitch_norm=s.pitch_norm,
                    yaw_norm=s.yaw_norm,
                    throttle_norm=s.throttle_norm,
                    override=self._override,
                    present="rc_loss" not in self._active_faults,
                )
            )
            self._counts["rc"] += 1
        if flight_t_s >= self._next_link_s or (self._script_changed and self._link_changed()):
            self._script_changed = False
            self._next_link_s = flight_t_s + 1.0 / LINK_RATE_HZ
            connected = "link_loss" not in self._active_faults
            self.link.publish(
                LinkStatus(
                    timestamp_s=flight_t_s,
                    connected=connected,
                    armed=self._armed,
                    autonomy_accepted=self._autonomy_accepted(connected),
                    vehicle_mode=self.vehicle_mode,
                    detail=self._failsafe_events[-1][1] if self._failsafe_events else "",
                    landed_state=self.landed_state,
                )
            )

    def _autonomy_accepted(self, connected: bool) -> bool:
        return connected and not self._override and not self._released and not self._failsafe

    @property
    def vehicle_mode(self) -> str:
        """The vehicle's own mode: DISARMED, EXTERNAL (flying our commands), MANUAL (the pilot),
        AUTO_LAND (its link-loss failsafe)."""
        if not self._armed:
            return "DISARMED"
        if self._failsafe:
            return "AUTO_LAND"
        return "MANUAL" if self._released else "EXTERNAL"

    @property
    def landed_state(self) -> str:
        """The vehicle's own land detector, one of ``LANDED_STATES``: ``on_ground`` when disarmed
        or after ``LAND_DETECT_S`` of ground contact, ``landing`` during its failsafe descent,
        else ``in_air`` once off the ground for ``TAKEOFF_DETECT_S``."""
        if not self._armed:
            return "on_ground"
        if self._failsafe and self._landed_state == "in_air":
            return "landing"
        return self._landed_state

    @property
    def failsafe_events(self) -> tuple[tuple[float, str], ...]:
        """What the vehicle's own failsafe did: (sim time s, text), oldest first."""
        return tuple(self._failsafe_events)

    def _link_changed(self) -> bool:
        last = self.link.get()
        if last is None:
            return True
        connected = "link_loss" not in self._active_faults
        return (
            last.connected != connected
            or last.autonomy_accepted != self._autonomy_accepted(connected)
            or last.vehicle_mode != self.vehicle_mode
            or last.landed_state != self.landed_state
        )

    # ------------------------------------------------------------------ the vehicle's own failsafe
    def _vehicle_failsafe(self) -> None:
        """Before each plant advance: start or fly the link-loss descent (see the module doc).

        Motor level only: rotor speeds held without an attitude loop do not keep a vehicle
        upright, so after ``MOTOR_CMD_HOLD_S`` without a rotor command the firmware's own attitude
        loop holds it level at zero vertical speed (as the AscTec LL falls back to its attitude
        controller) until commands return or the link-loss timeout starts the landing."""
        if not self._armed or self._released:
            self._failsafe = False
            self._holding = False
            return
        t = self.sim.t_s
        if not self._failsafe:
            last = self._last_cmd_sim_s
            idle = math.inf if last is None else t - last
            if last is None or idle <= self.link_loss_timeout_s:
                hold = (
                    self.command_level is CommandLevel.MOTOR
                    and idle > MOTOR_CMD_HOLD_S
                    and not self.sim.on_ground
                )
                if not hold:
                    self._holding = False
                    return
                if not self._holding:
                    self._holding = True
                    self._start_own_flight(t)
                self._fly_own(t, 0.0)
                return
            assert last is not None
            self._failsafe = True
            self._script_changed = True
            if not self._holding:
                self._start_own_flight(t)
            self._holding = False
            self._failsafe_start_s = t
            what = "landed: disarming" if self.sim.on_ground else "descending"
            self._failsafe_events.append(
                (t, f"link-loss failsafe: no command for {t - last:.2f} s, AUTO_LAND ({what})")
            )
        ramp = min(1.0, (t - self._failsafe_start_s) / FAILSAFE_RAMP_S)
        self._fly_own(t, FAILSAFE_DESCENT_M_S * ramp)

    def _start_own_flight(self, t: float) -> None:
        self._failsafe_yaw_rad = self.sim.truth().yaw_rad
        self._failsafe_t_s = t
        # the vehicle's learned hover thrust (PX4's hover thrust estimate), in the nominal newtons
        # its firmware takes: the command whose rotor speeds carry the plant now
        w_hover = self.sim.hover_rotor_speed_rad_s()
        self._failsafe_trim_n = 4.0 * self.config.vehicle.thrust_coeff_n_s2 * w_hover * w_hover

    def _fly_own(self, t: float, vz_sp_m_s: float) -> None:
        """The vehicle's own flight: level, heading held, a PI on its vertical speed (NED, + down)."""
        truth = self.sim.truth()
        dt = min(max(t - self._failsafe_t_s, 0.0), 0.05)
        self._failsafe_t_s = t
        if truth.on_ground:
            thrust = 0.0  # on the ground: idle until the land detector disarms
        else:
            err = truth.vel_ned_m_s[2] - vz_sp_m_s  # + = sinking faster than wanted
            self._failsafe_trim_n += FAILSAFE_KI_N_PER_M * err * dt
            thrust = max(0.0, self._failsafe_trim_n + FAILSAFE_KP_N_S_PER_M * err)
        self.sim.command_attitude(0.0, 0.0, self._failsafe_yaw_rad, thrust, 0.0)

    def _land_detector(self) -> None:
        """After each plant advance: the vehicle's landed state with hysteresis; disarms at the
        end of its failsafe descent."""
        t = self.sim.t_s
        if self.sim.on_ground:
            self._airborne_since_s = None
            if self._contact_since_s is None:
                self._contact_since_s = t
            if self._landed_state != "on_ground" and t - self._contact_since_s >= LAND_DETECT_S:
                self._landed_state = "on_ground"
                self._script_changed = True
        else:
            self._contact_since_s = None
            if self._airborne_since_s is None:
                self._airborne_since_s = t
            if self._landed_state != "in_air" and t - self._airborne_since_s >= TAKEOFF_DETECT_S:
                self._landed_state = "in_air"
                self._script_changed = True
        if self._failsafe and self._armed and self._landed_state == "on_ground":
            # (called from _step_to, which in real time already holds self._lock)
            self.sim.set_armed(False)
            self._armed = False
            self._failsafe = False
            self._failsafe_events.append((t, "link-loss failsafe: landed, disarmed"))
            self._publish_link_now()

    async def arm(self) -> None:
        if self._closed or not self._connected:
            raise CommandRejected("arm", "NOT_CONNECTED")
        with self._lock:
            self.sim.set_armed(True)
            self._armed = True
            self._released = False
            self._last_cmd_sim_s = None
            self._failsafe = False
        self._publish_link_now()

    async def disarm(self) -> None:
        with self._lock:
            self.sim.set_armed(False)
            self._armed = False
        self._publish_link_now()

    def _publish_link_now(self) -> None:
        self._next_link_s = -math.inf

    async def send_motors(self, cmd: MotorCommand) -> None:
        self.send_motors_nowait(cmd)

    def send_motors_nowait(self, cmd: MotorCommand) -> None:
        """Thread-safe (the real-time attitude thread calls this)."""
        if "link_loss" in self._active_faults:
            raise LinkLost("simulated link lost")
        if self._released or self._failsafe:
            return  # the pilot (or the vehicle's failsafe) has the vehicle: commands are ignored
        with self._lock:
            self.sim.command_motors(cmd.rotor_speed_rad_s)
            self._last_cmd_sim_s = self.sim.t_s
        self._counts["motor_cmd"] += 1

    async def send_attitude(self, cmd: AttitudeThrustCommand) -> None:
        if "link_loss" in self._active_faults:
            raise LinkLost("simulated link lost")
        if self._released or self._failsafe:
            return
        with self._lock:
            self.sim.command_attitude(
                cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n, cmd.yaw_rate_rad_s
            )
            self._last_cmd_sim_s = self.sim.t_s
        self._counts["att_cmd"] += 1

    async def release_control(self) -> None:
        """Hand the vehicle to the pilot: sticks fly it through the sim's attitude controller."""
        with self._lock:
            if not self._released:
                self._pilot_t_s = self.sim.t_s
                thrust_now = self.sim.total_thrust_n
                self._pilot_trim_n = thrust_now if thrust_now > 0 else self._hover_thrust_n
            self._released = True
            self._fly_pilot()
        self._publish_link_now()

    async def resume_control(self) -> None:
        """The stack takes the vehicle back (after the safety gate)."""
        self._released = False
        self._last_cmd_sim_s = self.sim.t_s  # the command timeout counts from the hand-back
        self._publish_link_now()

    async def close(self) -> None:
        self._closed = True

    def truth(self) -> TruthSample | None:
        t = self.sim.truth()
        return _shift(t, self._t_start_s)

    def link_stats(self) -> dict[str, float]:
        elapsed = max(self.sim.t_s, 1e-9)
        stats: dict[str, float] = {f"{k}_hz": v / elapsed for k, v in self._counts.items()}
        stats["errors"] = 0.0
        stats["dropped_frames"] = 0.0
        return stats


def _shift(sample, offset_s: float):  # type: ignore[no-untyped-def]
    """Sim samples are stamped in sim time (0 at connect); the runtime uses flight time."""
    if offset_s == 0.0:
        return sample
    from dataclasses import replace

    return replace(sample, timestamp_s=sample.timestamp_s + offset_s)


def _shift_imu(sample: ImuSample, offset_s: float) -> ImuSample:
    return _shift(sample, offset_s)  # type: ignore[no-any-return]
