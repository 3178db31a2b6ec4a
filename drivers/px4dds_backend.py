"""PX4 thrust-and-torque offboard over uXRCE-DDS: ``--backend px4dds:<mavlink url>?domain=N``.

A torque-level backend (``CommandLevel.TORQUE``): the stack's own UDE attitude loop (eq 46) runs on
the companion and sends collective thrust [N] and body torques [N m]; this backend turns them
into PX4's normalised ``vehicle_thrust_setpoint`` / ``vehicle_torque_setpoint`` through PX4's
control-allocation parameters and the vehicle model (:mod:`drivers.px4dds_alloc`), with
``offboard_control_mode(thrust_and_torque)`` published *by the same call*, so a stalled attitude
loop stops PX4's offboard stream too. docs/px4-dds.md has the set-up, the figures and the risks.

- **Links.** DDS (:class:`drivers.px4dds_link.DdsLink`, cyclonedds) carries the setpoints, the
  mode/arm commands and PX4's state: ``vehicle_status``, ``vehicle_attitude``,
  ``vehicle_odometry``, ``vehicle_angular_velocity`` (when the PX4 build exports it),
  ``sensor_combined``, ``vehicle_land_detected``, ``vehicle_command_ack``,
  ``vehicle_local_position``, ``battery_status``. PX4 v1.15 has no parameter service on DDS, so the parameters
  (``CA_ROTOR*``, ``COM_OF_LOSS_T``, ``COM_OBL_RC_ACT``) are read once over the MAVLink URL the
  URI names, before arming.
- **Stale torque.** PX4 applies the last torque until ``offboard_control_mode`` is older than
  ``COM_OF_LOSS_T``. The backend's watchdog thread (independent of the event loop and of the
  attitude thread) stops the setpoints and commands the fallback modes over DDS when no setpoint
  came for ``watchdog_timeout_s`` (default 0.3 s) while the stack flies.
- **Imu.** ``vehicle_attitude`` (angles), body rates from ``vehicle_angular_velocity`` when
  exported, else ``vehicle_odometry.angular_velocity``, and the newest ``sensor_combined``
  specific force. Stamped with the flight clock on arrival (PX4's SITL clock drifts against wall
  time; docs/px4-dds.md).
- **Thrust.** ``T_max`` (one rotor, u = 1) starts from the vehicle model
  (``thrust_coeff x rotor_speed_max^2``) and the hover thrust is learned in flight by
  :class:`drivers.px4_backend.HoverThrustEstimator` (the MAVSDK backend's); the learned value
  is applied at the next ``arm()`` (``hover_thrust_online`` applies it at once), giving
  ``T_max = m g / (n h)``. Allocator saturation goes back through ``allocation_hook``.
"""

from __future__ import annotations

import collections
import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

from drivers import px4dds_msgs as m
from drivers.plausibility import (
    DEFAULT_MAX_RANGE_M,
    Rejections,
    TimeGuard,
    accel_problem,
    battery_problem,
    position_velocity_problem,
    quaternion_problem,
    range_problem,
    rates_problem,
)
from drivers.px4_backend import HoverThrustEstimator
from drivers.px4_params import Px4Mode
from drivers.px4dds_alloc import TorqueMap, param_names, rotors_from_params
from flightstack.core.backend import SensorStreams
from flightstack.core.bus import Latest
from flightstack.core.errors import BackendError, BackendUnreachable, CommandRejected, ConfigError, LinkLost
from flightstack.core.rotation import quat_to_euler
from flightstack.core.types import (
    AttitudeThrustCommand,
    BatterySample,
    CommandLevel,
    ImuSample,
    LinkStatus,
    MotorCommand,
    RcSample,
    StateEstimate,
    ThrustTorqueCommand,
    TruthSample,
)

log = logging.getLogger(__name__)

G_M_S2 = 9.80665
PRESTREAM_RATE_HZ = 50.0
#: offboard_control_mode goes out with a setpoint at most this often (PX4 needs > 2 Hz)
OCM_PERIOD_S = 0.01
STATUS_PERIOD_S = 0.1
WATCHDOG_PERIOD_S = 0.01
ACC_MAX_AGE_S = 0.1
RATE_WINDOW_S = 1.0
POSITION_SOURCES = ("companion", "vehicle")
#: where the stack hands the vehicle when it stops commanding (as the MAVSDK backend)
FALLBACK_CHAINS: dict[str, tuple[Px4Mode, ...]] = {
    "companion": (Px4Mode.ALTCTL, Px4Mode.LAND),
    "vehicle": (Px4Mode.HOLD, Px4Mode.LAND),
}
#: vehicle_status.nav_state of each fallback mode (PX4 LAND without a position flies DESCEND)
NAV_STATES: dict[Px4Mode, tuple[int, ...]] = {
    Px4Mode.ALTCTL: (m.NAVIGATION_STATE_ALTCTL,),
    Px4Mode.LAND: (m.NAVIGATION_STATE_AUTO_LAND, m.NAVIGATION_STATE_DESCEND),
    Px4Mode.HOLD: (m.NAVIGATION_STATE_AUTO_LOITER,),
    Px4Mode.OFFBOARD: (m.NAVIGATION_STATE_OFFBOARD,),
}
NAV_NAMES = {
    v: k.removeprefix("NAVIGATION_STATE_")
    for k, v in vars(m).items()
    if k.startswith("NAVIGATION_STATE_") and isinstance(v, int)
}
PILOT_NAV = (
    m.NAVIGATION_STATE_MANUAL,
    m.NAVIGATION_STATE_ALTCTL,
    m.NAVIGATION_STATE_POSCTL,
    m.NAVIGATION_STATE_ACRO,
    m.NAVIGATION_STATE_STAB,
)
_RESULT = "VEHICLE_CMD_RESULT_"
RESULT_NAMES = {v: k.removeprefix(_RESULT) for k, v in vars(m).items() if k.startswith(_RESULT)}
_M: Any = m  # the generated message classes, for constructing (their array fields type as lists)
PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER")
#: above this COM_OF_LOSS_T PX4 flies a stale torque too long when the whole companion dies
MAX_OF_LOSS_T_S = 0.5
#: topics whose own ``timestamp`` (PX4's boot clock, us) is checked for going back or leaping
TIMED_TOPICS = frozenset(
    ("vehicle_attitude", "vehicle_angular_velocity", "sensor_combined", "vehicle_local_position")
)


def read_params_mavlink(url: str, names: tuple[str, ...], timeout_s: float = 8.0) -> dict[str, float]:
    """PX4 parameters over MAVLink (PARAM_REQUEST_READ), blocking. A name PX4 does not answer for
    within the timeout is left out. BackendUnreachable when no heartbeat comes."""
    from drivers.px4_params import decode_param_value
    from drivers.px4_watchdog import open_mavlink

    conn = open_mavlink(url, source_system=245, source_component=191)
    try:
        deadline = time.monotonic() + timeout_s
        hb = None
        # no heartbeat of ours: PX4 would count us as a ground station and its data-link-loss
        # failsafe would fire once we go quiet (observed on the SITL)
        while hb is None and time.monotonic() < deadline:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcComponent() != 1:
                hb = None
        if hb is None:
            raise BackendUnreachable(f"no PX4 heartbeat on {url} within {timeout_s:g} s (parameters)")
        sysid = hb.get_srcSystem()
        out: dict[str, float] = {}
        pending = list(names)
        while pending and time.monotonic() < deadline:
            for n in pending[:8]:
                conn.mav.param_request_read_send(sysid, 1, n.encode(), -1)
            t_end = time.monotonic() + 0.4
            while time.monotonic() < t_end:
                msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if msg is None:
                    continue
                pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                pid = pid.rstrip("\x00")
                if pid in pending:
                    out[pid] = decode_param_value(msg.param_value, msg.param_type)
                    pending.remove(pid)
                if not any(n in pending for n in pending[:8]):
                    break
        return out
    finally:
        conn.close()


class Px4DdsBackend(SensorStreams):
    """:class:`~flightstack.core.backend.VehicleBackend` for PX4 offboard thrust-and-torque.

    Parameters
    ----------
    mavlink_url : PX4's onboard MAVLink link, for the parameter reads (``udpin://0.0.0.0:14540``)
    domain_id : DDS domain (PX4's ``UXRCE_DDS_DOM_ID``)
    namespace : PX4's DDS namespace (``uxrce_dds_client -n``; SITL instance N != 0: ``px4_N``)
    mass_kg, arm_length_m, thrust_coeff_n_s2, moment_coeff_nm_s2, rotor_speed_max_rad_s :
        the stack's nominal vehicle model
    position_source : ``companion`` or ``vehicle`` (``local_position`` from PX4's
        ``vehicle_local_position``)
    watchdog_timeout_s : no setpoint this long while flying -> stop and leave offboard
    link_timeout_s : no sample of any PX4 topic this long -> link lost
    params : parameter values to use instead of reading them (tests, a vehicle without MAVLink)
    allocation_hook : ``hook(tau_roll_nm, tau_pitch_nm, tau_yaw_nm)`` with the torques the
        allocator delivers when a command saturates it (the runtime's ``report_allocation``)
    """

    name = "px4dds"
    command_level = CommandLevel.TORQUE

    def __init__(
        self,
        mavlink_url: str,
        *,
        domain_id: int = 0,
        namespace: str = "",
        mass_kg: float,
        arm_length_m: float,
        thrust_coeff_n_s2: float,
        moment_coeff_nm_s2: float,
        rotor_speed_max_rad_s: float,
        position_source: str = "companion",
        clock: Callable[[], float] = time.monotonic,
        watchdog_timeout_s: float = 0.3,
        link_timeout_s: float = 0.5,
        connect_timeout_s: float = 15.0,
        confirm_timeout_s: float = 1.5,
        prestream_s: float = 1.0,
        params: dict[str, float] | None = None,
        hover_thrust_online: bool = False,
        allocation_hook: Callable[[float, float, float], None] | None = None,
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        if position_source not in POSITION_SOURCES:
            raise ConfigError(
                f"position source must be companion or vehicle, not {position_source!r}", "--backend px4dds"
            )
        if not 0 <= domain_id <= 232:
            raise ConfigError(f"DDS domain must be 0..232, not {domain_id!r}", "--backend px4dds:?domain=")
        for field, v in (
            ("mass_kg", mass_kg),
            ("arm_length_m", arm_length_m),
            ("thrust_coeff_n_s2", thrust_coeff_n_s2),
            ("moment_coeff_nm_s2", moment_coeff_nm_s2),
            ("rotor_speed_max_rad_s", rotor_speed_max_rad_s),
            ("watchdog_timeout_s", watchdog_timeout_s),
            ("link_timeout_s", link_timeout_s),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"must be > 0, got {v!r}", where=f"px4dds {field}")
        self.mavlink_url = mavlink_url
        self.domain_id = domain_id
        self.namespace = namespace
        self.mass_kg = mass_kg
        self.arm_length_m = arm_length_m
        self.yaw_moment_m = moment_coeff_nm_s2 / thrust_coeff_n_s2
        self.rotor_thrust_max_model_n = thrust_coeff_n_s2 * rotor_speed_max_rad_s**2
        self.position_source = position_source
        self.clock = clock
        self.watchdog_timeout_s = watchdog_timeout_s
        self.link_timeout_s = link_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.confirm_timeout_s = confirm_timeout_s
        self.prestream_s = prestream_s
        self.hover_thrust_online = hover_thrust_online
        self.allocation_hook = allocation_hook
        self.on_event = on_event
        self.fallback_chain = FALLBACK_CHAINS[position_source]
        self._given_params = dict(params) if params is not None else None

        self.open_streams()
        self.local_position: Latest[StateEstimate] = Latest()

        self.param_values: dict[str, float] = {}
        self.map: TorqueMap | None = None
        self.hover: HoverThrustEstimator | None = None
        self.hover_applied_norm = math.nan
        self.events: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=256)
        self._dds: Any = None
        self._lock = threading.RLock()
        # vehicle state (reader thread writes, others read whole values)
        self._status: Any = None
        self._status_s = math.nan
        self._rx_s = math.nan  # newest sample of any topic (vehicle_status comes at ~2 Hz only)
        self._att: tuple[float, float, float] | None = None
        self._rates: tuple[float, float, float] | None = None
        self._rates_src = ""
        self._acc: tuple[float, float, float] | None = None
        self._acc_s = -math.inf
        self._landed: bool | None = None
        self._acks: dict[int, tuple[int, float]] = {}
        self._echo: collections.deque[tuple[float, float]] = collections.deque(maxlen=4096)
        self._status_pub_s = -math.inf
        self._detail = ""
        #: samples dropped by the plausibility checks (drivers/plausibility.py), in link_stats()
        self.rejections = Rejections()
        self._time_guards: dict[str, TimeGuard] = {}
        # command side
        self._engaged = False  # the stack flies: only its setpoints go out, the watchdog watches
        self._idle_stream = False  # the backend streams idle until the stack's first setpoint
        self._last_sp_s = math.nan
        self._ocm_s = -math.inf
        self._was_offboard = False
        self._pilot_override = False
        self._closed = False
        self._errors: list[str] = []
        self._stop = threading.Event()
        self._wd_thread: threading.Thread | None = None
        self._n = {
            "setpoints_sent": 0,
            "setpoints_gated": 0,
            "setpoints_invalid": 0,
            "allocator_saturated": 0,
            "watchdog_trips": 0,
            "mode_commands": 0,
            "echo_matched": 0,
        }
        self._sp_times: collections.deque[float] = collections.deque(maxlen=4000)
        self._seq = 0
        self._sent_tag: collections.deque[tuple[float, float]] = collections.deque(maxlen=512)
        self._last_norm = (math.nan, math.nan, math.nan, math.nan)

    # ------------------------------------------------------------------ events
    def _event(self, kind: str, detail: str) -> None:
        self.events.append((self.clock(), kind, detail))
        lvl = logging.WARNING if kind in ("px4dds_link_lost", "px4dds_watchdog_trip") else logging.INFO
        log.log(lvl, "%s: %s", kind, detail)
        if self.on_event is not None:
            try:
                self.on_event(kind, detail)
            except Exception:  # an event sink must not stop the vehicle link
                log.exception("event sink failed")

    def _implausible(self, what: str, detail: str, now: float) -> None:
        """Drop one implausible sample: counted, reported at most once a second."""
        line = self.rejections.note(what, detail, now)
        if line is not None:
            log.warning("PX4 DDS link: %s", line)
            self._event("px4dds_implausible", line)

    def _screen(self, name: str, s: Any, now: float) -> bool:
        """The plausibility checks (drivers/plausibility.py) of one telemetry sample."""
        bad: tuple[str, str] | None = None
        if name == "vehicle_attitude":
            why = quaternion_problem(*(float(v) for v in s.q))
            bad = ("quaternion", why) if why is not None else None
        elif name == "vehicle_angular_velocity":
            why = rates_problem(*(float(v) for v in s.xyz))
            bad = ("rates", why) if why is not None else None
        elif name == "sensor_combined":
            why = accel_problem(*(float(v) for v in s.accelerometer_m_s2))
            bad = ("accel", why) if why is not None else None
        elif name == "vehicle_local_position":
            bad = position_velocity_problem(
                float(s.x), float(s.y), float(s.z), float(s.vx), float(s.vy), float(s.vz)
            )
            if bad is None and s.dist_bottom_valid:
                why = range_problem(float(s.dist_bottom), DEFAULT_MAX_RANGE_M)
                bad = ("range", why) if why is not None else None
        elif name == "battery_status":
            rem = float(s.remaining)
            why = battery_problem(float(s.voltage_v), rem if 0.0 <= rem <= 1.0 else None)
            bad = ("battery", why) if why is not None else None
        if bad is None and name in TIMED_TOPICS:
            guard = self._time_guards.get(name)
            if guard is None:
                guard = self._time_guards[name] = TimeGuard()
            why = guard.check(int(s.timestamp) / 1e6, now)
            bad = ("time", why) if why is not None else None
        if bad is not None:
            self._implausible(bad[0], f"{name} {bad[1]}", now)
            return False
        return True

    # ------------------------------------------------------------------ DDS samples (reader thread)
    def _on_sample(self, name: str, s: Any, now: float) -> None:
        self._rx_s = now
        if not self._screen(name, s, now):
            return
        if name == "vehicle_status":
            self._status, self._status_s = s, now
            self._on_status(s, now)
        elif name == "vehicle_attitude":
            self._att = quat_to_euler(*(float(v) for v in s.q))
            self._publish_imu(now)
        elif name == "vehicle_angular_velocity":
            self._rates, self._rates_src = (float(s.xyz[0]), float(s.xyz[1]), float(s.xyz[2])), name
            self._publish_imu(now)
        elif name == "vehicle_odometry":
            if self._rates_src != "vehicle_angular_velocity":
                av = [float(v) for v in s.angular_velocity]
                if rates_problem(*av) is None:
                    self._rates, self._rates_src = (av[0], av[1], av[2]), name
            if self._att is None and quaternion_problem(*(float(v) for v in s.q)) is None:
                self._att = quat_to_euler(*(float(v) for v in s.q))
            self._publish_imu(now)
        elif name == "sensor_combined":
            a = s.accelerometer_m_s2
            self._acc, self._acc_s = (float(a[0]), float(a[1]), float(a[2])), now
        elif name == "vehicle_land_detected":
            self._landed = bool(s.landed)
        elif name == "vehicle_command_ack":
            self._acks[int(s.command)] = (int(s.result), now)
        elif name == "vehicle_local_position":
            self._publish_local(s, now)
        elif name == "vehicle_torque_setpoint":
            self._match_echo(float(s.xyz[2]), now)
        elif name == "battery_status":
            rem = float(s.remaining)
            self.battery.publish_threadsafe(
                BatterySample(now, float(s.voltage_v), rem if 0.0 <= rem <= 1.0 else None)
            )

    def _publish_imu(self, now: float) -> None:
        att, rates = self._att, self._rates
        if att is None or rates is None:
            return
        acc = self._acc
        if acc is None or now - self._acc_s > ACC_MAX_AGE_S:
            r, p, _ = att  # unaccelerated specific force at this attitude
            acc = (
                G_M_S2 * math.sin(p),
                -G_M_S2 * math.sin(r) * math.cos(p),
                -G_M_S2 * math.cos(r) * math.cos(p),
            )
        self.imu.publish_threadsafe(
            ImuSample(now, att[0], att[1], att[2], rates[0], rates[1], rates[2], acc[0], acc[1], acc[2])
        )

    def _publish_local(self, s: Any, now: float) -> None:
        att = self._att or (0.0, 0.0, float(s.heading))
        rates = self._rates or (0.0, 0.0, 0.0)
        ok = bool(s.xy_valid and s.z_valid and s.v_xy_valid and s.v_z_valid)
        self.local_position.publish_threadsafe(
            StateEstimate(
                now,
                float(s.x),
                float(s.y),
                float(s.z),
                float(s.vx),
                float(s.vy),
                float(s.vz),
                att[0],
                att[1],
                att[2],
                rates[0],
                rates[1],
                rates[2],
                healthy=ok,
                reason="" if ok else "PX4 local position invalid",
                range_m=float(s.dist_bottom) if s.dist_bottom_valid else math.nan,
            )
        )

    def _on_status(self, s: Any, now: float) -> None:
        nav = int(s.nav_state)
        armed = int(s.arming_state) == m.ARMING_STATE_ARMED
        offboard = nav == m.NAVIGATION_STATE_OFFBOARD
        if self._engaged and (not offboard or not armed):
            # PX4 left offboard (pilot, failsafe, auto-disarm): stop commanding at once
            self._engaged = False
            self._idle_stream = False
            why = "disarmed" if not armed else NAV_NAMES.get(nav, str(nav))
            if armed and nav in PILOT_NAV:
                self._pilot_override = True
                self._detail = f"pilot took over: {why}"
            else:
                self._detail = f"vehicle left offboard: {why}"
            self._event("px4dds_left_offboard", self._detail)
            self._publish_status(now, force=True)
            return
        self._publish_status(now)

    def _publish_status(self, now: float, force: bool = False) -> None:
        s = self._status
        if s is None or (not force and now - self._status_pub_s < STATUS_PERIOD_S):
            return
        self._status_pub_s = now
        nav = int(s.nav_state)
        armed = int(s.arming_state) == m.ARMING_STATE_ARMED
        landed = self._landed
        self.link.publish_threadsafe(
            LinkStatus(
                now,
                connected=True,
                armed=armed,
                autonomy_accepted=armed and nav == m.NAVIGATION_STATE_OFFBOARD and self._engaged,
                vehicle_mode=NAV_NAMES.get(nav, str(nav)),
                emergency=nav == m.NAVIGATION_STATE_TERMINATION,
                detail=self._detail,
                landed_state="" if landed is None else ("on_ground" if landed else "in_air"),
            )
        )
        if self._pilot_override:
            self.rc.publish_threadsafe(RcSample(now, 0.0, 0.0, 0.0, 0.0, override=True, present=True))

    def _match_echo(self, z: float, now: float) -> None:
        for t_sent, tag in tuple(self._sent_tag):  # a snapshot: the attitude thread appends
            if tag == z:
                self._echo.append((t_sent, now))
                self._n["echo_matched"] += 1
                return

    # ------------------------------------------------------------------ lifecycle
    async def connect(self) -> None:
        """Start DDS, wait for PX4's vehicle_status, read the allocation parameters.

        BackendUnreachable: no vehicle_status within ``connect_timeout_s``, or the parameters
        cannot be read.
        """
        import asyncio

        if self._dds is not None:
            return
        from drivers.px4dds_link import DdsLink

        try:
            self._dds = DdsLink(self.domain_id, self.namespace, self._on_sample, self.clock)
        except Exception as exc:  # cyclonedds: DDSException on a bad domain / network config
            raise BackendUnreachable(f"cannot start DDS on domain {self.domain_id}: {exc}") from exc
        self._dds.start()
        deadline = time.monotonic() + self.connect_timeout_s
        while self._status is None:
            if time.monotonic() > deadline:
                raise BackendUnreachable(
                    f"no PX4 vehicle_status on DDS domain {self.domain_id} "
                    f"(namespace {self.namespace or 'none'}) within {self.connect_timeout_s:g} s: "
                    "is the Micro XRCE-DDS Agent running and PX4's uxrce_dds_client connected?"
                )
            await asyncio.sleep(0.02)
        if self._given_params is not None:
            values = dict(self._given_params)
        else:
            loop = asyncio.get_running_loop()
            first = await loop.run_in_executor(
                None, read_params_mavlink, self.mavlink_url, ("CA_ROTOR_COUNT",)
            )
            if "CA_ROTOR_COUNT" not in first:
                raise BackendUnreachable(f"PX4 did not report CA_ROTOR_COUNT on {self.mavlink_url}")
            names = param_names(int(first["CA_ROTOR_COUNT"])) + PARAMS
            values = await loop.run_in_executor(None, read_params_mavlink, self.mavlink_url, names)
        self.param_values = values
        self.map = TorqueMap(
            rotors_from_params(values),
            arm_length_m=self.arm_length_m,
            yaw_moment_m=self.yaw_moment_m,
            rotor_thrust_max_n=self.rotor_thrust_max_model_n,
        )
        prior = self.map.hover_norm(self.mass_kg)
        if not 0.05 <= prior <= 0.95:
            raise ConfigError(
                f"the vehicle model hovers at {prior:.3f} of full thrust: not a vehicle to fly", "vehicle"
            )
        self.hover = HoverThrustEstimator(prior)
        self.hover_applied_norm = prior
        loss = values.get("COM_OF_LOSS_T", math.nan)
        if not loss <= MAX_OF_LOSS_T_S:
            self._event(
                "px4dds_param_warning",
                f"COM_OF_LOSS_T {loss:g} s: a dead companion leaves PX4 on the last torque that long "
                f"(recommended <= {MAX_OF_LOSS_T_S:g} s, docs/px4-dds.md)",
            )
        self._wd_thread = threading.Thread(target=self._watchdog, name="px4dds-watchdog", daemon=True)
        self._wd_thread.start()
        s = self._status
        self._event(
            "px4dds_connected",
            f"domain {self.domain_id} ns {self.namespace or '-'}: system {int(s.system_id)}, "
            f"{NAV_NAMES.get(int(s.nav_state), '?')}, hover prior {prior:.3f}, "
            f"rotor T_max {self.rotor_thrust_max_model_n:.2f} N",
        )

    async def run(self) -> None:
        """Raises LinkLost when PX4 goes silent, BackendError when the DDS thread fails."""
        import asyncio

        if self._dds is None:
            raise BackendError("run() before connect()")
        while True:
            await asyncio.sleep(0.02)
            if self._dds.error is not None:
                raise BackendError(f"DDS reader failed: {self._dds.error}")
            if self._errors:
                raise BackendError(self._errors[0])
            silent = self.clock() - self._rx_s
            if silent > self.link_timeout_s:
                self._engaged = False
                self._detail = f"link lost: nothing from PX4 for {silent * 1e3:.0f} ms"
                self._event("px4dds_link_lost", self._detail)
                self.link.publish_threadsafe(
                    LinkStatus(self.clock(), False, False, False, "", detail=self._detail)
                )
                raise LinkLost(f"PX4 DDS link lost: {self._detail}")

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._engaged = False
        self._idle_stream = False
        self._stop.set()
        if self._wd_thread is not None:
            self._wd_thread.join(timeout=1.0)
        if self._dds is not None:
            self._dds.stop()

    # ------------------------------------------------------------------ commands
    def _command(self, command: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0) -> None:
        s = self._status
        sysid = int(s.system_id) if s is not None else 1
        self._n["mode_commands"] += 1
        self._dds.write(
            "vehicle_command",
            _M.VehicleCommand(
                timestamp=0,
                param1=p1,
                param2=p2,
                param3=p3,
                command=command,
                target_system=sysid,
                target_component=1,
                source_system=sysid,
                source_component=1,
                from_external=True,
            ),
        )

    def _set_mode_cmd(self, mode: Px4Mode) -> None:
        main, sub = mode.value
        self._command(m.VEHICLE_CMD_DO_SET_MODE, 1.0, float(main), float(sub))

    async def _await(self, pred: Callable[..., bool], timeout_s: float) -> bool:
        import asyncio

        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(0.005)
        return True

    def _refused(self, command: int, since: float) -> bool:
        """PX4 answered ``command`` (sent at ``since``) with anything but ACCEPTED/IN_PROGRESS."""
        a = self._acks.get(command)
        return a is not None and a[1] >= since and a[0] not in (0, 5)

    def _ack(self, command: int, since: float) -> str:
        a = self._acks.get(command)
        if a is None or a[1] < since:
            return "no ack"
        return RESULT_NAMES.get(a[0], str(a[0]))

    def _write_setpoint(self, thrust_z: float, torque: tuple[float, float, float]) -> None:
        """offboard_control_mode (at most every ``OCM_PERIOD_S``: each DDS write costs ~50 us of
        Python), then thrust, then torque, all from the caller's thread: the attitude loop's."""
        zero = 0
        now = time.monotonic()
        sp = (
            ("vehicle_thrust_setpoint", _M.VehicleThrustSetpoint(zero, zero, [0.0, 0.0, thrust_z])),
            ("vehicle_torque_setpoint", _M.VehicleTorqueSetpoint(zero, zero, list(torque))),
        )
        if now - self._ocm_s >= OCM_PERIOD_S:
            self._ocm_s = now
            ocm = _M.OffboardControlMode(timestamp=zero, thrust_and_torque=True)
            self._dds.write_many((("offboard_control_mode", ocm), *sp))
        else:
            self._dds.write_many(sp)

    def _idle_loop(self) -> None:
        period = 1.0 / PRESTREAM_RATE_HZ
        while self._idle_stream and not self._stop.is_set():
            self._write_setpoint(0.0, (0.0, 0.0, 0.0))
            time.sleep(period)

    def _start_idle(self) -> None:
        self._idle_stream = True
        threading.Thread(target=self._idle_loop, name="px4dds-idle", daemon=True).start()

    async def arm(self) -> None:
        """Stream idle, switch to OFFBOARD, arm in OFFBOARD; each step confirmed on vehicle_status.
        The idle stream goes on until the stack's first setpoint (no gap PX4 could time out on)."""
        if self._dds is None or self.map is None or self.hover is None:
            raise BackendError("px4dds backend is not connected")
        if self.hover.airborne_s >= 3.0:
            self._apply_hover(self.hover.value)
        self._pilot_override = False
        self._detail = ""
        self._start_idle()
        import asyncio

        await asyncio.sleep(self.prestream_s)
        try:
            t0 = self.clock()
            self._set_mode_cmd(Px4Mode.OFFBOARD)
            ok = await self._await(
                lambda: (
                    self._status is not None and int(self._status.nav_state) == m.NAVIGATION_STATE_OFFBOARD
                ),
                self.confirm_timeout_s,
            )
            if not ok:
                raise CommandRejected("offboard", self._ack(m.VEHICLE_CMD_DO_SET_MODE, t0), self._mode_name())
            t0 = self.clock()
            self._command(m.VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0)
            arm = m.VEHICLE_CMD_COMPONENT_ARM_DISARM
            ok = await self._await(lambda: self._armed() or self._refused(arm, t0), self.confirm_timeout_s)
            if not ok or not self._armed():
                raise CommandRejected(
                    "arm", self._ack(m.VEHICLE_CMD_COMPONENT_ARM_DISARM, t0), self._mode_name()
                )
        except BaseException:
            self._idle_stream = False
            raise
        self._last_sp_s = self.clock()
        self._engaged = True
        self._was_offboard = True
        self._publish_status(self.clock(), force=True)
        self._event("px4dds_armed", f"OFFBOARD thrust_and_torque, hover {self.hover_applied_norm:.3f}")

    def _nav(self) -> int:
        s = self._status
        return int(s.nav_state) if s is not None else -1

    def _mode_name(self) -> str:
        s = self._status
        return NAV_NAMES.get(int(s.nav_state), "?") if s is not None else "no status"

    async def disarm(self) -> None:
        """DISARM, confirmed on vehicle_status; CommandRejected as soon as PX4 refuses (in the air:
        ``Disarming denied: not landed``). The stack's setpoints keep flowing until PX4 is
        disarmed, so a refused disarm on the ground does not cut PX4's offboard stream."""
        if self._dds is None:
            raise BackendError("px4dds backend is not connected")
        cmd = m.VEHICLE_CMD_COMPONENT_ARM_DISARM
        t0 = self.clock()
        self._command(cmd, 0.0)
        ok = await self._await(
            lambda: self._armed() is False or self._refused(cmd, t0), self.confirm_timeout_s
        )
        if not ok or self._armed() is not False:
            raise CommandRejected("disarm", self._ack(cmd, t0), self._mode_name())
        self._engaged = False
        self._idle_stream = False
        self._publish_status(self.clock(), force=True)

    def _armed(self) -> bool | None:
        s = self._status
        return None if s is None else int(s.arming_state) == m.ARMING_STATE_ARMED

    async def send_motors(self, cmd: MotorCommand) -> None:
        raise BackendError("px4dds is a torque-level backend: it takes thrust and torques")

    async def send_attitude(self, cmd: AttitudeThrustCommand) -> None:
        raise BackendError("px4dds is a torque-level backend: it takes thrust and torques")

    async def send_thrust_torque(self, cmd: ThrustTorqueCommand) -> None:
        self.send_thrust_torque_nowait(cmd)

    def send_thrust_torque_nowait(self, cmd: ThrustTorqueCommand) -> None:
        """Thread-safe, non-blocking: one ``offboard_control_mode`` + thrust + torque write.

        Dropped (counted) while the stack does not fly the vehicle or for a non-finite command."""
        mp = self.map
        if not self._engaged or mp is None:
            self._n["setpoints_gated"] += 1
            return
        vals = (cmd.thrust_n, cmd.tau_roll_nm, cmd.tau_pitch_nm, cmd.tau_yaw_nm)
        if not all(math.isfinite(v) for v in vals):
            self._n["setpoints_invalid"] += 1
            return
        n = mp.to_normalized(cmd.thrust_n, (cmd.tau_roll_nm, cmd.tau_pitch_nm, cmd.tau_yaw_nm))
        yaw = n.torque[2]
        tagged = self._echo_on()
        if tagged:
            # a per-message offset of at most 1e-4 (0.04 mN m here) makes the echo identifiable
            self._seq = (self._seq + 1) % 1000
            yaw = struct.unpack("<f", struct.pack("<f", yaw + 1e-7 * self._seq))[0]
        self._idle_stream = False  # the stack's loop publishes from now on
        self._write_setpoint(n.thrust_z, (n.torque[0], n.torque[1], yaw))
        now = self.clock()
        if tagged:
            self._sent_tag.append((now, yaw))
        self._last_sp_s = now
        self._sp_times.append(now)
        self._n["setpoints_sent"] += 1
        self._last_norm = (n.thrust_z, n.torque[0], n.torque[1], n.torque[2])
        if n.saturated:
            self._n["allocator_saturated"] += 1
            hook = self.allocation_hook
            if hook is not None:
                hook(*n.achieved_nm)
        self._update_hover(-n.thrust_z, now)

    def _echo_on(self) -> bool:
        """PX4 echoes vehicle_torque_setpoint (a measurement build): tag the torques to time it."""
        d = self._dds
        return d is not None and d.counts.get("vehicle_torque_setpoint", 0) > 0

    def _update_hover(self, thrust_norm: float, now: float) -> None:
        est, imu = self.hover, self.imu.get()
        if est is None or imu is None:
            return
        in_air = self._in_air(thrust_norm)
        v = est.update(now, thrust_norm, imu.acc_z_m_s2, in_air)
        if self.hover_thrust_online and est.airborne_s >= 3.0:
            self._apply_hover(v)

    def _in_air(self, thrust_norm: float) -> bool:
        """PX4's land detector where the build exports it; a stock v1.15 build does not, so then:
        armed, flown by the stack, PX4 has recorded a take-off (``vehicle_status.takeoff_time``)
        and the thrust is at least half the hover thrust."""
        if not self._engaged:
            return False
        if self._landed is not None:
            return not self._landed
        s = self._status
        return (
            s is not None
            and int(s.takeoff_time) > 0
            and int(s.arming_state) == m.ARMING_STATE_ARMED
            and thrust_norm > 0.5 * self.hover_applied_norm
        )

    def _apply_hover(self, h: float) -> None:
        mp = self.map
        if mp is None or not 0.05 <= h <= 0.95:
            return
        mp.set_rotor_thrust_max(self.mass_kg * G_M_S2 / (mp.n * h))
        self.hover_applied_norm = h

    # ------------------------------------------------------------------ watchdog (own thread)
    def _watchdog(self) -> None:
        while not self._stop.wait(WATCHDOG_PERIOD_S):
            try:
                now = self.clock()
                if (
                    self._engaged
                    and now - self._last_sp_s > self.watchdog_timeout_s
                    and not self._idle_stream
                ):
                    self._engaged = False
                    self._n["watchdog_trips"] += 1
                    self._detail = f"watchdog: no setpoint for {(now - self._last_sp_s) * 1e3:.0f} ms"
                    self._event("px4dds_watchdog_trip", self._detail)
                    for mode in self.fallback_chain:
                        t0 = self.clock()
                        self._set_mode_cmd(mode)
                        t_end = time.monotonic() + 0.3
                        while time.monotonic() < t_end and not self._stop.is_set():
                            s = self._status
                            if s is not None and int(s.nav_state) in NAV_STATES[mode]:
                                break
                            if self._refused(m.VEHICLE_CMD_DO_SET_MODE, t0):
                                break  # refused at once (ALTCTL without RC): the next mode now
                            time.sleep(0.005)
                        s = self._status
                        if s is not None and int(s.nav_state) != m.NAVIGATION_STATE_OFFBOARD:
                            self._event("px4dds_watchdog_mode", NAV_NAMES.get(int(s.nav_state), "?"))
                            break
                    self._publish_status(self.clock(), force=True)
                elif self._status is not None:
                    self._publish_status(now)
            except Exception as exc:  # the run() task turns it into an error for the runtime
                self._errors.append(f"px4dds watchdog failed: {exc}")
                return

    async def release_control(self) -> None:
        """Stop commanding at once and leave OFFBOARD down the fallback chain (bounded)."""
        self._engaged = False
        self._idle_stream = False
        s = self._status
        if (
            s is None
            or int(s.arming_state) != m.ARMING_STATE_ARMED
            or int(s.nav_state) != m.NAVIGATION_STATE_OFFBOARD
        ):
            return
        for mode in self.fallback_chain:
            t0 = self.clock()
            self._set_mode_cmd(mode)
            states = NAV_STATES[mode]
            if (
                await self._await(
                    lambda states=states, t0=t0: (
                        self._nav() in states or self._refused(m.VEHICLE_CMD_DO_SET_MODE, t0)
                    ),
                    self.confirm_timeout_s / 2,
                )
                and self._nav() in states
            ):
                self._event("px4dds_released", f"vehicle now {self._mode_name()}")
                return
            self._event("px4dds_release_refused", f"{mode.name}: {self._ack(m.VEHICLE_CMD_DO_SET_MODE, t0)}")
        raise CommandRejected("release_control", "REFUSED", f"vehicle still {self._mode_name()}")

    async def resume_control(self) -> None:
        """Back into OFFBOARD after a release (not while the pilot holds a takeover)."""
        s = self._status
        if s is None or int(s.arming_state) != m.ARMING_STATE_ARMED:
            raise CommandRejected("resume_control", "NOT_ARMED", self._mode_name())
        if self._pilot_override:
            raise CommandRejected("resume_control", "PILOT_HAS_CONTROL", self._mode_name())
        h = self.hover_applied_norm
        self._idle_stream = False
        for _ in range(3):
            self._write_setpoint(-h, (0.0, 0.0, 0.0))
        t0 = self.clock()
        self._set_mode_cmd(Px4Mode.OFFBOARD)
        ok = await self._await(lambda: self._nav() == m.NAVIGATION_STATE_OFFBOARD, 0.08)
        if not ok:
            raise CommandRejected(
                "resume_control", self._ack(m.VEHICLE_CMD_DO_SET_MODE, t0), self._mode_name()
            )
        self._last_sp_s = self.clock()
        self._engaged = True
        self._event("px4dds_resumed", "OFFBOARD")

    def truth(self) -> TruthSample | None:
        return None

    def link_stats(self) -> dict[str, float]:
        now = self.clock()
        out: dict[str, float] = {k: float(v) for k, v in self._n.items()}
        out.update(self.rejections.stats())
        out["setpoint_hz"] = sum(1 for t in self._sp_times if now - t <= RATE_WINDOW_S) / RATE_WINDOW_S
        d = self._dds
        if d is not None:
            for k, v in d.counts.items():
                out[f"rx_{k}_n"] = float(v)
        out["hover_thrust_norm"] = self.hover.value if self.hover is not None else math.nan
        out["hover_thrust_prior_norm"] = self.hover.prior_norm if self.hover is not None else math.nan
        out["hover_thrust_applied_norm"] = self.hover_applied_norm
        out["rotor_thrust_max_n"] = self.map.rotor_thrust_max_n if self.map is not None else math.nan
        out["thrust_norm"] = -self._last_norm[0] if math.isfinite(self._last_norm[0]) else math.nan
        if self._echo:
            rtt = sorted((b - a) * 1e3 for a, b in self._echo)
            out["echo_rtt_p50_ms"] = rtt[len(rtt) // 2]
            out["echo_rtt_p90_ms"] = rtt[int(len(rtt) * 0.9)]
            out["echo_rtt_min_ms"] = rtt[0]
        return out

    def echo_rtts_s(self) -> list[float]:
        """Round trips (publish -> PX4 -> echo) of tagged torque setpoints [s] (measurement builds)."""
        return [b - a for a, b in self._echo]
