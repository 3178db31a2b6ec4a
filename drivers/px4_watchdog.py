"""The PX4 backend's own MAVLink link to the vehicle: router, telemetry, setpoint gate, watchdog.

Why threads with their own pymavlink link (issue 7): MAVSDK re-sends the last offboard setpoint
at 20 Hz for as long as the process lives, so PX4's own ``COM_OF_LOSS_T`` can never catch a
stalled control loop, and a watchdog living on the event loop stalls with it (a CPU-bound call
in a loop task blocks every coroutine). :class:`VehicleLink` owns the vehicle's link itself:

    vehicle (UDP / serial / TCP)  <->  router thread  <->  127.0.0.1 UDP  <->  MAVSDK
                                         watchdog thread (same link, own commands)

- Every vehicle frame is forwarded unchanged to MAVSDK, so MAVSDK discovers, commands and
  streams exactly as if it were connected directly (docs/px4.md#mavsdk-41-on-the-wire); every MAVSDK frame is
  forwarded to the vehicle, except SET_ATTITUDE_TARGET while the **setpoint gate** is closed.
- The router thread decodes the vehicle's telemetry (HEARTBEAT, ATTITUDE, HIGHRES_IMU,
  RC_CHANNELS, SYS_STATUS, LOCAL_POSITION_NED, EXTENDED_SYS_STATE, COMMAND_ACK, STATUSTEXT)
  straight into the backend's ``Latest`` mailboxes: one decode per frame, no FIFO queues, and it
  keeps working while the event loop is blocked.
- The **watchdog** has a thread of its own (one GIL hand-over per 5 ms wake-up, so a CPU-bound
  event loop cannot make it late the way it makes the busy router late): when the setpoints
  stop (no ``send_attitude`` call for ``timeout_s``) or go stale (the newest setpoint was
  computed more than ``timeout_s`` ago), it closes the gate and itself sends ``DO_SET_MODE``
  down the fallback chain (for the companion position source ALTCTL then LAND; for the vehicle
  source HOLD then LAND) until the heartbeat shows the vehicle out of OFFBOARD. With the gate
  closed PX4's own ``COM_OF_LOSS_T`` fires too, as a second line.
- The gate also closes the instant a heartbeat shows the vehicle left OFFBOARD (pilot switch,
  PX4 failsafe), on link loss and on ``release_control``: the stack stops commanding within one
  frame of noticing, without waiting for MAVSDK's own 3 s heartbeat watchdog.
- Optional MAVLink 2 signing (docs/protocols.md#mavlink-signing): MAVSDK 4.1 cannot sign, so
  with a key the router verifies the vehicle's signatures and re-signs every forwarded MAVSDK
  frame (keeping MAVSDK's system/component ids) and its own commands.

Pure parts (URL translation, :class:`SetpointWatchdog`, :class:`TimeMap`) are separate from the
thread so they are tested without sockets.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported anywhere through us

import concurrent.futures
import enum
import logging
import math
import select
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from drivers.mavlink_screen import (
    MAGIC_V1,
    MAGIC_V2,
    NAMES,
    OTHER_SYSTEM,
    frame_value_problem,
    screen_datagram,
)
from drivers.plausibility import (
    Rejections,
    TimeGuard,
    accel_problem,
    battery_problem,
    imu_problem,
    position_velocity_problem,
)
from drivers.px4_params import PILOT_MODES, Px4Mode, base_mode_for, mode_from_custom, mode_name
from flightstack.core.bus import Latest
from flightstack.core.errors import BackendUnreachable, ConfigError
from flightstack.core.types import BatterySample, ImuSample, LinkStatus, RcSample, StateEstimate

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- URLs and links


def mavsdk_url_to_pymavlink(url: str) -> tuple[str, int]:
    """Translate a MAVSDK connection URL into a pymavlink device string and baud rate.

    ``udpin://H:P`` -> ``udpin:H:P``; ``udpout://H:P`` -> ``udpout:H:P``; ``udp://H:P`` (deprecated
    in MAVSDK, means listen) -> ``udpin:H:P``; ``tcpout://H:P`` -> ``tcp:H:P``; ``tcpin://H:P`` ->
    ``tcpin:H:P``; ``serial:///dev/ttyX:BAUD`` and ``serial_flowcontrol://`` -> (``/dev/ttyX``, BAUD).
    An empty host means all interfaces (listen) or localhost (send).
    """
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise ConfigError(f"not a MAVSDK url (scheme://...): {url!r}", where="--backend")
    if scheme in ("udpin", "udpout", "udp", "tcpin", "tcpout"):
        host, _, port = rest.rpartition(":")
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(f"bad port in {url!r}", where="--backend")
        listen = scheme in ("udpin", "udp", "tcpin")
        host = host or ("0.0.0.0" if listen else "127.0.0.1")
        prefix = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcpin": "tcpin", "tcpout": "tcp"}[
            scheme
        ]
        return f"{prefix}:{host}:{port}", 0
    if scheme in ("serial", "serial_flowcontrol"):
        path, _, baud = rest.rpartition(":")
        if not path or not baud.isdigit():
            raise ConfigError(
                f"serial url needs a device and a baud rate, e.g. serial:///dev/ttyUSB0:57600: {url!r}",
                where="--backend",
            )
        return path, int(baud)
    raise ConfigError(f"unsupported MAVSDK url scheme {scheme!r} in {url!r}", where="--backend")


def pymavlink_device(url: str) -> tuple[str, int]:
    """Accept either a pymavlink device string or a MAVSDK URL; return (device, baud)."""
    if "://" in url:
        return mavsdk_url_to_pymavlink(url)
    device, _, baud = url.partition(",")
    if baud and not baud.isdigit():
        raise ConfigError(f"bad baud in {url!r}", where="url")
    return device, int(baud) if baud else 115200


def open_mavlink(url: str, *, source_system: int, source_component: int) -> Any:
    """Open a pymavlink connection that speaks MAVLink 2 with the ``common`` dialect.

    pymavlink's global dialect depends on import order and on the ``MAVLINK20`` variable, so the
    connection's codec is replaced by an explicit MAVLink 2 ``common`` instance and the automatic
    protocol switch is turned off. ``url`` is a pymavlink device (``udpout:127.0.0.1:14540``,
    ``udpin:0.0.0.0:14540``, ``tcp:H:P``, ``/dev/ttyUSB0,57600``) or a MAVSDK URL.

    Raises
    ------
    BackendUnreachable
        If the device cannot be opened (port taken, no such serial device).
    """
    device, baud = pymavlink_device(url)
    try:
        conn = mavutil.mavlink_connection(
            device,
            baud=baud,
            source_system=source_system,
            source_component=source_component,
            autoreconnect=False,
        )
    except (OSError, ValueError) as exc:
        raise BackendUnreachable(f"cannot open MAVLink link {url!r}: {exc}") from exc
    conn.mav = mavlink2.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    conn.first_byte = False
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    return conn


def link_fileno(conn: Any) -> int | None:
    """The selectable file descriptor of a pymavlink connection, if it has one."""
    port = getattr(conn, "port", None)
    if port is not None and hasattr(port, "fileno"):
        try:
            return int(port.fileno())
        except (OSError, ValueError):
            return None
    fd = getattr(conn, "fd", None)
    return fd if isinstance(fd, int) else None


# ----------------------------------------------------------------------------- pure parts


class SetpointWatchdog:
    """Decides when the backend's setpoints have stopped or gone stale (pure: times passed in).

    ``feed`` is called with every setpoint the control loop hands over: the monotonic time of
    the call and the age of the setpoint (flight clock now minus the setpoint's
    ``timestamp_s``). ``check`` says why the watchdog trips, or None. Stopped: no call for
    ``timeout_s``, which includes the event loop itself being blocked. Stale: the newest
    setpoint was computed more than ``timeout_s`` before now, i.e. the loop keeps re-sending an
    old command (a frozen estimator or controller upstream).
    """

    __slots__ = ("timeout_s", "_armed", "_last_call_s", "_last_sp_s")

    def __init__(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(
                f"watchdog timeout must be > 0 s, got {timeout_s!r}", where="watchdog_timeout_s"
            )
        self.timeout_s = timeout_s
        self._armed = False
        self._last_call_s = -math.inf
        self._last_sp_s = -math.inf

    @property
    def armed(self) -> bool:
        return self._armed

    def arm(self, now_s: float) -> None:
        """Start watching; the loop gets a full timeout from ``now_s`` for its first setpoint."""
        self._armed = True
        self._last_call_s = now_s
        self._last_sp_s = now_s

    def disarm(self) -> None:
        self._armed = False

    def feed(self, call_s: float, setpoint_time_s: float) -> None:
        """A setpoint was handed over at ``call_s``; it was computed for ``setpoint_time_s``.

        Both on the same clock as ``check``'s ``now_s`` (the backend converts the setpoint's
        flight-clock timestamp into it).
        """
        self._last_call_s = call_s
        self._last_sp_s = setpoint_time_s

    def check(self, now_s: float) -> str | None:
        if not self._armed:
            return None
        silent = now_s - self._last_call_s
        if silent > self.timeout_s:
            return f"setpoints stopped: none for {silent * 1e3:.0f} ms"
        age = now_s - self._last_sp_s
        if age > self.timeout_s:
            return f"setpoints stale: newest computed {age * 1e3:.0f} ms ago"
        return None


class TimeMap:
    """Maps the vehicle's boot clock onto the local clock, following its offset and its rate (pure).

    A SITL's clock can run a few per cent off wall time (PX4 v1.15 SIH ran at 0.977-0.983x) and a
    flight controller's crystal a few ppm; both must be followed or the mapped IMU times fall
    behind and the IMU is judged stale. The map is ``local = vehicle_s + offset`` with the offset
    predicted forward by the measured rate error:

    - The *lower envelope* of ``arrival - vehicle_time`` is the transport latency floor: a frame
      that arrives earlier than predicted moves the offset down at once.
    - The rate is the slope of the per-bin minima (bins of :data:`BIN_S` of vehicle time, the
      last :data:`BINS` of them), the rate bounded to 1 +- :data:`MAX_RATE_ERR`.
    - Between, the offset may creep up by :data:`CREEP` per second (MAX_RATE_ERR until a rate is
      known), so a rate underestimate is caught up with without following jitter.

    A vehicle reboot (its time going backwards by more than 1 s) restarts the map. The result is
    never later than the arrival time. ``rate`` is vehicle seconds per local second (0.98 for a
    SITL running 2 % slow); ``offset_s`` the current offset.
    """

    MAX_RATE_ERR = 0.06  # follow clocks up to 5 % off (with a margin): rate in [0.94, 1.06]
    CREEP = 2e-3  # s/s once the rate is known: above its residual, below transport jitter per second
    BIN_S = 1.0
    BINS = 10
    MIN_BINS = 3  # bins needed before the rate is trusted

    __slots__ = ("_offset_s", "_last_arrival_s", "_last_vehicle_s", "_rate_err", "_bins", "_bin")

    def __init__(self) -> None:
        self._offset_s: float | None = None
        self._last_arrival_s = 0.0
        self._last_vehicle_s = 0.0
        self._rate_err = 0.0  # d(offset)/d(vehicle time) = 1/rate - 1
        self._bins: deque[tuple[float, float]] = deque(maxlen=self.BINS)  # (vehicle_s, min offset)
        self._bin: list[float] | None = None  # [start vehicle_s, vehicle_s at min, min offset]

    @property
    def offset_s(self) -> float:
        return math.nan if self._offset_s is None else self._offset_s

    @property
    def rate(self) -> float:
        """Vehicle seconds per local second (1.0 until measured)."""
        return 1.0 / (1.0 + self._rate_err)

    @property
    def rate_known(self) -> bool:
        return len(self._bins) >= self.MIN_BINS

    def to_local(self, vehicle_s: float, arrival_s: float) -> float:
        off = arrival_s - vehicle_s
        if self._offset_s is None or vehicle_s < self._last_vehicle_s - 1.0:
            self._offset_s = off
            self._rate_err = 0.0
            self._bins.clear()
            self._bin = None
        else:
            dv = vehicle_s - self._last_vehicle_s
            pred = self._offset_s + self._rate_err * dv
            creep = self.CREEP if self.rate_known else self.MAX_RATE_ERR
            up = pred + creep * max(0.0, arrival_s - self._last_arrival_s)
            self._offset_s = off if off < up else up
        self._learn_rate(vehicle_s, off)
        self._last_arrival_s = arrival_s
        self._last_vehicle_s = vehicle_s
        t = vehicle_s + self._offset_s
        return t if t < arrival_s else arrival_s

    def _learn_rate(self, vehicle_s: float, off: float) -> None:
        b = self._bin
        if b is None or vehicle_s < b[0]:
            self._bin = [vehicle_s, vehicle_s, off]
            return
        if off < b[2]:
            b[1], b[2] = vehicle_s, off
        if vehicle_s - b[0] < self.BIN_S:
            return
        self._bins.append((b[1], b[2]))
        self._bin = [vehicle_s, vehicle_s, off]
        if len(self._bins) < 2:
            return
        n = len(self._bins)
        mv = sum(v for v, _ in self._bins) / n
        mo = sum(o for _, o in self._bins) / n
        sxx = sum((v - mv) ** 2 for v, _ in self._bins)
        if sxx <= 0.0:
            return
        slope = sum((v - mv) * (o - mo) for v, o in self._bins) / sxx
        # rate_err = 1/rate - 1: bounded so that the rate stays within 1 +- MAX_RATE_ERR
        hi = 1.0 / (1.0 - self.MAX_RATE_ERR) - 1.0
        lo = 1.0 / (1.0 + self.MAX_RATE_ERR) - 1.0
        self._rate_err = hi if slope > hi else lo if slope < lo else slope


# ----------------------------------------------------------------------------- the link thread

G_M_S2 = 9.80665
POLL_S = 0.005  # the router's select timeout (link-loss and status clock)
WATCHDOG_POLL_S = 0.005  # the watchdog thread's wake-up period: its resolution
MODE_RETRY_S = 0.1  # re-send an unanswered DO_SET_MODE this often (MAVSDK uses 0.5 s; we are in a hurry)
MODE_SENDS_PER_STEP = 4  # then the next mode of the fallback chain
MODE_REQUEST_TIMEOUT_S = 3.0  # give up a mode chain after this (the gate stays closed: PX4's own loss fires)
LINK_STATUS_PERIOD_S = 0.1
FRAMES_PER_PASS = 200  # per source per router pass: a flood on one side cannot starve the other
RATE_WINDOW_S = 1.0
HIGHRES_FRESH_S = 0.1  # older HIGHRES_IMU accel is not paired with an ATTITUDE sample
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_AUTOPILOT_INVALID = 8
UINT16_MAX = 65535
OFFBOARD_SWITCH_ON_PWM = 1750  # PX4's RC_OFFB_TH 0.75 of a 1000-2000 us channel
#: EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE) -> LinkStatus.landed_state; 0 (UNDEFINED) and
#: a vehicle that never sent one map to "" (unknown)
LANDED_STATE_NAMES = {1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}


class Gate(enum.Enum):
    """Whether MAVSDK's SET_ATTITUDE_TARGET frames reach the vehicle."""

    CLOSED = "closed"  # no setpoints pass
    PRESTREAM = "prestream"  # setpoints pass: streaming before OFFBOARD/arming, not yet flown on
    ENGAGED = "engaged"  # setpoints pass, the watchdog watches, leaving OFFBOARD closes the gate
    TRIPPED = "tripped"  # the watchdog fired; closed until the backend engages again


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The autopilot's heartbeat state as the link thread last saw it (replaced atomically)."""

    connected: bool = False
    armed: bool = False
    custom_mode: int = 0
    mode: Px4Mode | None = None
    mode_name: str = ""
    autopilot: int = 0
    system_status: int = 0
    landed_state: int = 0
    heartbeat_s: float = -math.inf  # monotonic
    rx_s: float = -math.inf  # monotonic, any frame
    heartbeats: int = 0


@dataclass(slots=True)
class LinkSinks:
    """The backend's mailboxes the link thread publishes into."""

    imu: Latest[ImuSample]
    rc: Latest[RcSample]
    battery: Latest[BatterySample]
    link: Latest[LinkStatus]
    local_position: Latest[StateEstimate]


class _ModeRequest:
    __slots__ = (
        "chain", "idx", "sends", "next_send_s", "started_s", "reason", "future", "results", "accepted"
    )

    def __init__(self, chain: tuple[Px4Mode, ...], reason: str, now_s: float) -> None:
        self.chain = chain
        self.idx = 0
        self.sends = 0
        self.next_send_s = now_s
        self.started_s = now_s
        self.reason = reason
        self.future: concurrent.futures.Future[str] = concurrent.futures.Future()
        self.results: list[str] = []
        # a mode the vehicle ACKed as accepted: wait for its heartbeat (PX4 sends HEARTBEAT at
        # 1 Hz on its onboard link) instead of moving down the chain or giving up
        self.accepted: Px4Mode | None = None


def _text(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    return str(raw).split("\x00", 1)[0]


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody holds right now (bind to port 0, read it, release it)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, 0))
        return int(s.getsockname()[1])
    finally:
        s.close()


class VehicleLink:
    """The thread that owns the vehicle's MAVLink link (see the module docstring).

    Parameters
    ----------
    url : the vehicle's MAVSDK URL (``udpin://0.0.0.0:14540``, ``serial:///dev/ttyUSB0:921600``, ...)
    sinks : mailboxes to publish telemetry into
    clock : flight clock, callable from any thread (``time.monotonic`` in real time)
    watchdog_timeout_s : setpoint stop/stale limit
    link_timeout_s : no frame at all from the vehicle for this long = link lost
    fallback_chain : modes the watchdog switches to, in order, until one sticks
    on_event : ``on_event(kind, detail)`` called from this thread on state changes; kinds:
        ``connected``, ``link_lost``, ``link_restored``, ``mode``, ``armed``, ``disarmed``,
        ``left_offboard``, ``watchdog_trip``, ``mode_request``, ``error``
    signing_key : 32-byte MAVLink 2 signing key, or None
    offboard_switch_channel : RC channel of the pilot's offboard switch (PX4's RC_MAP_OFFB_SW);
        after a takeover, the switch back to "on" is the pilot handing back. None: no switch, a
        takeover holds until the next arming
    """

    def __init__(
        self,
        url: str,
        *,
        sinks: LinkSinks,
        clock: Callable[[], float],
        watchdog_timeout_s: float,
        link_timeout_s: float,
        fallback_chain: tuple[Px4Mode, ...],
        on_event: Callable[[str, str], None],
        signing_key: bytes | None = None,
        offboard_switch_channel: int | None = 5,
        source_system: int = 245,
        source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
    ) -> None:
        if not (math.isfinite(link_timeout_s) and link_timeout_s > 0):
            raise ConfigError(f"link timeout must be > 0 s, got {link_timeout_s!r}", where="link_timeout_s")
        if signing_key is not None and len(signing_key) != 32:
            raise ConfigError("MAVLink signing key must be 32 bytes", where="signing_key")
        if not fallback_chain:
            raise ConfigError("the watchdog needs at least one fallback mode", where="fallback_chain")
        self.url = url
        self.sinks = sinks
        self.clock = clock
        self.link_timeout_s = link_timeout_s
        self.fallback_chain = fallback_chain
        self.on_event = on_event
        self.signing_key = signing_key
        self.offboard_switch_channel = offboard_switch_channel
        self._offboard_switch_on = True
        #: every RC channel of the newest RC_CHANNELS in 0..1 ((raw - 1000) / 1000, clamped), in
        #: channel order, NaN for an unused one; () before any (the standby daemon's start switch)
        self.rc_channels_norm: tuple[float, ...] = ()
        self.source_system = source_system
        self.source_component = source_component
        self.watchdog = SetpointWatchdog(watchdog_timeout_s)
        self.mavsdk_port = 0
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wd_thread: threading.Thread | None = None
        self._wlock = threading.Lock()  # writes to the vehicle come from both threads
        self._vconn: Any = None
        self._msock: socket.socket | None = None
        self._mparser = mavlink2.MAVLink(None)
        self._mparser.robust_parsing = True
        self._state = VehicleState()
        self._target_system: int | None = None
        self._gate = Gate.CLOSED
        self._detail = ""
        self._pilot_override = False
        self._req: _ModeRequest | None = None
        self._tmap = TimeMap()
        self._acc: tuple[float, float, float] | None = None
        self._acc_s = -math.inf
        self._att: tuple[float, float, float, float, float, float] | None = None
        self._acks: dict[int, tuple[int, float]] = {}
        self._texts: deque[tuple[float, int, str]] = deque(maxlen=32)
        self._counts: dict[str, int] = {}
        self._rates: dict[str, float] = {}
        self._rate_base: tuple[float, dict[str, int]] = (time.monotonic(), {})
        self._next_status_s = 0.0
        self.n = {
            "errors": 0,
            "signature_rejects": 0,
            "bad_content": 0,
            "sp_forwarded": 0,
            "sp_dropped": 0,
            "to_vehicle": 0,
            "from_vehicle": 0,
            "watchdog_trips": 0,
            "link_losses": 0,
            "mode_commands": 0,
            "other_system": 0,  # frames from another system id than the autopilot's (not decoded)
        }
        self._last_hb_buf: bytes | None = None
        self._vehicle_addr: Any = None  # UDP: where the autopilot's heartbeats come from
        #: samples dropped by the plausibility checks (drivers/plausibility.py), in stats()
        self.rejections = Rejections()
        self._time_guards: dict[str, TimeGuard] = {}
        self._replay_hb = threading.Event()
        self.last_left_offboard_s = -math.inf  # monotonic time the gate closed on a heartbeat
        self.last_sp_forward_s = -math.inf  # monotonic time of the last setpoint let through

    # ------------------------------------------------------------------ lifecycle (caller's thread)
    def start(self) -> None:
        """Open the vehicle link and the MAVSDK leg, then start the thread.

        Raises BackendUnreachable when the vehicle device cannot be opened.
        """
        self._vconn = open_mavlink(
            self.url, source_system=self.source_system, source_component=self.source_component
        )
        if self.signing_key is not None:
            # The vehicle's frames must be signed with our key; MAVSDK's frames are re-signed here.
            self._vconn.setup_signing(self.signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        self._msock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._msock.bind(("127.0.0.1", 0))
        self._msock.setblocking(False)
        self.mavsdk_port = free_udp_port()
        self._thread = threading.Thread(target=self._main, name="px4-vehicle-link", daemon=True)
        self._wd_thread = threading.Thread(target=self._watchdog_main, name="px4-watchdog", daemon=True)
        self._thread.start()
        self._wd_thread.start()

    @property
    def mavsdk_url(self) -> str:
        """Where MAVSDK listens for the forwarded vehicle traffic."""
        return f"udpin://127.0.0.1:{self.mavsdk_port}"

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        for t in (self._wd_thread, self._thread):
            if t is not None and t is not threading.current_thread():
                t.join(timeout_s)

    # ------------------------------------------------------------------ control (any thread)
    @property
    def state(self) -> VehicleState:
        return self._state

    @property
    def gate(self) -> Gate:
        return self._gate

    @property
    def pilot_override(self) -> bool:
        """The pilot took the vehicle out of OFFBOARD and still has it (switch not back)."""
        return self._pilot_override and not (
            self.offboard_switch_channel is not None and self._offboard_switch_on
        )

    def prestream(self) -> None:
        """Let setpoints through (before OFFBOARD and arming); the watchdog does not watch yet."""
        with self._lock:
            self._gate = Gate.PRESTREAM
            self.watchdog.disarm()
            self._pilot_override = False
            self._detail = ""
        self._publish_status()

    def engage(self, now_s: float) -> None:
        """The vehicle flies our setpoints from now on: watch them, and watch for leaving OFFBOARD."""
        with self._lock:
            self._gate = Gate.ENGAGED
            self.watchdog.arm(now_s)
            self._detail = ""
        self._publish_status()

    def close_gate(self, reason: str) -> None:
        with self._lock:
            if self._gate is not Gate.TRIPPED:
                self._gate = Gate.CLOSED
            self.watchdog.disarm()
            self._detail = reason
        self._publish_status()

    def feed(self, call_s: float, setpoint_s: float) -> None:
        with self._lock:
            self.watchdog.feed(call_s, setpoint_s)

    def request_modes(self, chain: tuple[Px4Mode, ...], reason: str) -> concurrent.futures.Future[str]:
        """Switch the vehicle out of OFFBOARD down ``chain`` over our own link.

        The future resolves with the mode the heartbeat shows once it is no longer OFFBOARD (or
        the vehicle is disarmed), or fails with :class:`RuntimeError` when no mode stuck.
        """
        with self._lock:
            old = self._req
            req = _ModeRequest(chain, reason, time.monotonic())
            self._req = req
        if old is not None and not old.future.done():
            old.future.set_exception(RuntimeError(f"superseded by {reason}"))
        return req.future

    def replay_heartbeat(self) -> None:
        """Re-send the vehicle's last heartbeat to MAVSDK (right after MAVSDK binds its port).

        MAVSDK discovers a system on its next heartbeat, up to 1 s away; this makes discovery
        immediate without inventing anything the vehicle did not say.
        """
        self._replay_hb.set()

    def ack_since(self, command: int, since_s: float) -> int | None:
        """The vehicle's MAV_RESULT for ``command`` if an ACK came after ``since_s`` (monotonic)."""
        a = self._acks.get(command)
        return a[0] if a is not None and a[1] >= since_s else None

    def statustexts_since(self, since_s: float) -> list[str]:
        return [t for (ts, _, t) in list(self._texts) if ts >= since_s]

    def stats(self) -> dict[str, float]:
        out: dict[str, float] = {f"rx_{k}_hz": v for k, v in self._rates.items()}
        out.update({k: float(v) for k, v in self.n.items()})
        out.update(self.rejections.stats())
        # the vehicle clock as mapped: offset (local - vehicle) and rate (vehicle s per local s)
        out["clock_offset_s"] = self._tmap.offset_s
        out["clock_rate"] = self._tmap.rate
        out["clock_rate_known"] = 1.0 if self._tmap.rate_known else 0.0
        return out

    # ------------------------------------------------------------------ thread
    def _emit(self, kind: str, detail: str) -> None:
        try:
            self.on_event(kind, detail)
        except Exception:  # a broken sink must not kill the link thread
            log.exception("event sink failed for %s", kind)

    def _main(self) -> None:
        vfd = link_fileno(self._vconn)
        assert self._msock is not None
        fds = [self._msock] + ([vfd] if vfd is not None else [])
        try:
            while not self._stop.is_set():
                try:
                    select.select(fds, [], [], POLL_S)
                except (OSError, ValueError):
                    time.sleep(POLL_S)
                now = time.monotonic()
                self._read_vehicle(now)
                self._read_mavsdk(now)
                self._periodic(now)
        except BaseException as exc:  # report, close the gate, and end: the backend raises from run()
            self.error = exc
            self._gate = Gate.CLOSED
            log.exception("vehicle link thread failed")
            self._emit("error", f"{type(exc).__name__}: {exc}")
        finally:
            for closer in (getattr(self._vconn, "close", None), getattr(self._msock, "close", None)):
                if closer is not None:
                    try:
                        closer()
                    except OSError:
                        pass

    def _read_vehicle(self, now: float) -> None:
        if isinstance(self._vconn, mavutil.mavudp):
            self._read_vehicle_udp(now)
            return
        conn = self._vconn
        for _ in range(FRAMES_PER_PASS):
            try:
                msg = conn.recv_msg()
            except mavlink2.MAVError as exc:
                self._count_decode_error(exc)
                continue
            except OSError as exc:
                self.n["errors"] += 1
                log.debug("vehicle link read failed: %s", exc)
                return
            if msg is None:
                return
            self._on_frame(msg, now)

    def _read_vehicle_udp(self, now: float) -> None:
        """UDP: each datagram screened at C speed (:mod:`drivers.mavlink_screen`) before decoding;
        replies go only to the address the autopilot's heartbeats come from."""
        conn = self._vconn
        sock = conn.port
        mav = conn.mav
        # values checked from the raw payload before any decode (unsigned links only: a signed
        # link verifies the signature first, in pymavlink's decode)
        prescreen = self.signing_key is None and self._target_system is not None
        sys_at = {MAGIC_V2: 5, MAGIC_V1: 3}
        for _ in range(FRAMES_PER_PASS):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.n["errors"] += 1
                log.debug("vehicle link read failed: %s", exc)
                return
            verdict, spans = screen_datagram(data, self._target_system)
            if verdict != "ok":
                self.n["other_system" if verdict == OTHER_SYSTEM else "errors"] += 1
                continue
            for a, b in spans:
                if prescreen and data[a + sys_at[data[a]]] == self._target_system:
                    bad = frame_value_problem(data, a)
                    if bad is not None:
                        self._drop_own(bad, now)
                        continue
                try:
                    msg = mav.decode(bytearray(data[a:b]))
                except (mavlink2.MAVError, struct.error, ValueError, IndexError, TypeError) as exc:
                    self._count_decode_error(exc)
                    continue
                if msg is None:
                    self.n["errors"] += 1
                    continue
                if self._on_frame(msg, now) and addr != self._vehicle_addr:
                    self._vehicle_addr = addr
                    if conn.udp_server:  # pymavlink's udpin writes to every sender it has seen
                        conn.clients = {addr}
                        conn.clients_last_alive = {addr: time.time()}

    def _drop_own(self, bad: tuple[int, str, str], now: float) -> None:
        """An autopilot frame whose values failed the raw-payload check: counted like a decoded one."""
        msg_id, what, detail = bad
        mtype = NAMES[msg_id]
        self.n["from_vehicle"] += 1
        self._counts[mtype] = self._counts.get(mtype, 0) + 1
        self._state = VehicleState(**{**_state_dict(self._state), "rx_s": now})
        if what == "not_finite":
            self.n["bad_content"] += 1
        self._implausible(what, detail, now)

    def _count_decode_error(self, exc: Exception) -> None:
        if "signature" in str(exc).lower():
            self.n["signature_rejects"] += 1
        else:
            self.n["errors"] += 1
        log.debug("vehicle frame rejected: %s", exc)

    def _on_frame(self, msg: Any, now: float) -> bool:
        """One decoded vehicle frame: decode into the mailboxes, forward to MAVSDK. Returns
        whether it was the autopilot's own heartbeat (the UDP reader learns its address)."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")).lower():
                self.n["signature_rejects"] += 1
            else:
                self.n["errors"] += 1
            return False
        self.n["from_vehicle"] += 1
        self._counts[mtype] = self._counts.get(mtype, 0) + 1
        hb_before = self._state.heartbeats
        forward = True
        try:
            forward = self._dispatch(msg, mtype, now)
        except (ValueError, TypeError, AttributeError, KeyError, OverflowError) as exc:
            self.n["bad_content"] += 1
            forward = False
            log.debug("dropped %s: %s", mtype, exc)
        if self._target_system is None or msg.get_srcSystem() != self._target_system:
            return False  # another system's frames neither keep the link alive nor reach MAVSDK
        self._state = VehicleState(**{**_state_dict(self._state), "rx_s": now})
        if forward:  # what the stack dropped (implausible, not for us) MAVSDK does not need either
            msock = self._msock
            assert msock is not None
            try:
                msock.sendto(msg.get_msgbuf(), ("127.0.0.1", self.mavsdk_port))
            except OSError as exc:
                log.debug("forward to MAVSDK failed: %s", exc)
        return mtype == "HEARTBEAT" and self._state.heartbeats > hb_before

    def _read_mavsdk(self, now: float) -> None:
        msock = self._msock
        assert msock is not None
        for _ in range(FRAMES_PER_PASS):
            try:
                data, addr = msock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                log.debug("MAVSDK leg read failed: %s", exc)
                return
            if addr[0] != "127.0.0.1" or addr[1] != self.mavsdk_port:
                continue  # only MAVSDK's own socket may command the vehicle through us
            try:
                msgs = self._mparser.parse_buffer(data) or []
            except mavlink2.MAVError:
                self.n["errors"] += 1
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    continue
                if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                    if self._gate not in (Gate.PRESTREAM, Gate.ENGAGED) or not self._state.connected:
                        self.n["sp_dropped"] += 1
                        continue
                    self.n["sp_forwarded"] += 1
                    self.last_sp_forward_s = now
                self._to_vehicle(msg)

    def _to_vehicle(self, msg: Any) -> None:
        conn = self._vconn
        try:
            with self._wlock:
                if self.signing_key is None:
                    conn.write(msg.get_msgbuf())
                else:
                    mav = conn.mav
                    own = (mav.srcSystem, mav.srcComponent)
                    mav.srcSystem, mav.srcComponent = msg.get_srcSystem(), msg.get_srcComponent()
                    try:
                        buf = msg.pack(mav)
                    finally:
                        mav.srcSystem, mav.srcComponent = own
                    mav.seq = (mav.seq + 1) % 256
                    conn.write(buf)
            self.n["to_vehicle"] += 1
        except OSError as exc:
            self.n["errors"] += 1
            log.debug("write to vehicle failed: %s", exc)

    def _send_own(self, msg: Any) -> None:
        try:
            with self._wlock:
                self._vconn.mav.send(msg)
            self.n["to_vehicle"] += 1
        except OSError as exc:
            self.n["errors"] += 1
            log.debug("own command to vehicle failed: %s", exc)

    # ------------------------------------------------------------------ decoding
    def _dispatch(self, msg: Any, mtype: str, now: float) -> bool:
        """Decode one vehicle frame; returns whether to forward it to MAVSDK."""
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, now)
            return True
        if self._target_system is not None and msg.get_srcSystem() != self._target_system:
            self.n["other_system"] += 1
            return False  # another system on the link: not decoded, not forwarded
        if mtype == "ATTITUDE":
            return self._on_attitude(msg, now)
        elif mtype == "HIGHRES_IMU":
            if int(msg.fields_updated) & 0x7:
                acc = (float(msg.xacc), float(msg.yacc), float(msg.zacc))
                why = accel_problem(*acc)
                if why is not None:
                    return self._implausible("accel", f"HIGHRES_IMU {why}", now)
                why = self._time_problem("HIGHRES_IMU", int(msg.time_usec) / 1e6, now)
                if why is not None:
                    return self._implausible("time", f"HIGHRES_IMU {why}", now)
                self._acc = acc
                self._acc_s = now
        elif mtype == "RC_CHANNELS":
            self._on_rc(msg)
        elif mtype == "SYS_STATUS":
            v = int(msg.voltage_battery)
            if v != UINT16_MAX:
                rem = int(msg.battery_remaining)
                sample = BatterySample(self.clock(), v / 1000.0, rem / 100.0 if rem >= 0 else None)
                why = battery_problem(sample.voltage_v, sample.remaining_frac)
                if why is not None:
                    return self._implausible("battery", why, now)
                self.sinks.battery.publish_threadsafe(sample)
        elif mtype == "LOCAL_POSITION_NED":
            return self._on_local_position(msg, now)
        elif mtype == "EXTENDED_SYS_STATE":
            landed = int(msg.landed_state)
            changed = landed != self._state.landed_state
            self._state = VehicleState(**{**_state_dict(self._state), "landed_state": landed})
            if changed:  # the runtime waits on it at touchdown: publish at once
                self._publish_status()
                self._emit("landed_state", LANDED_STATE_NAMES.get(landed, f"unknown ({landed})"))
        elif mtype == "COMMAND_ACK":
            self._acks[int(msg.command)] = (int(msg.result), now)
            if (
                int(getattr(msg, "target_component", 0)) == self.source_component
                and int(getattr(msg, "target_system", 0)) == self.source_system
            ):
                self._on_own_ack(msg, now)
                return False
        elif mtype == "STATUSTEXT":
            self._texts.append((now, int(msg.severity), _text(msg.text)))
        return True

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if msg.get_srcComponent() != 1 or int(msg.autopilot) == MAV_AUTOPILOT_INVALID or int(msg.type) == 6:
            return  # not an autopilot (a GCS, a camera, MAVSDK's own heartbeat)
        if self._target_system is None:
            self._target_system = msg.get_srcSystem()
        elif msg.get_srcSystem() != self._target_system:
            self.n["other_system"] += 1
            return
        self._last_hb_buf = bytes(msg.get_msgbuf())
        old = self._state
        armed = bool(int(msg.base_mode) & 128)
        custom = int(msg.custom_mode)
        mode = mode_from_custom(custom)
        new = VehicleState(
            connected=True,
            armed=armed,
            custom_mode=custom,
            mode=mode,
            mode_name=mode_name(custom),
            autopilot=int(msg.autopilot),
            system_status=int(msg.system_status),
            landed_state=old.landed_state,
            heartbeat_s=now,
            rx_s=now,
            heartbeats=old.heartbeats + 1,
        )
        self._state = new
        with self._lock:
            if self._gate is Gate.ENGAGED and (not armed or mode is not Px4Mode.OFFBOARD):
                if not armed:
                    reason = f"vehicle disarmed ({new.mode_name})"
                elif mode in PILOT_MODES:
                    self._pilot_override = True
                    reason = f"pilot took over: {new.mode_name}"
                else:
                    reason = f"vehicle left offboard: {new.mode_name}"
                self._gate = Gate.CLOSED
                self.watchdog.disarm()
                self._detail = reason
                self.last_left_offboard_s = now
                left = reason
            else:
                left = ""
            req = self._req
        # publish before telling the event loop, so whoever reacts to an event reads the new status
        self._publish_status()
        if not old.connected:
            self._emit("connected" if old.heartbeats == 0 else "link_restored", new.mode_name)
        if old.heartbeats and old.custom_mode != custom:
            self._emit("mode", f"{old.mode_name}->{new.mode_name}")
        if old.armed != armed:
            self._emit("armed" if armed else "disarmed", new.mode_name)
        if left:
            self._emit("left_offboard", left)
        if req is not None and (mode is not Px4Mode.OFFBOARD or not armed):
            self._finish_request(req, new.mode_name)

    def _implausible(self, what: str, detail: str, now: float) -> bool:
        """Drop one implausible sample: counted, reported at most once a second; never forwarded."""
        line = self.rejections.note(what, detail, now)
        if line is not None:
            log.warning("PX4 vehicle link: %s", line)
            self._emit("implausible", line)
        return False

    def _time_problem(self, stream: str, vehicle_s: float, now: float) -> str | None:
        guard = self._time_guards.get(stream)
        if guard is None:
            guard = self._time_guards[stream] = TimeGuard()
        return guard.check(vehicle_s, now)

    def _on_attitude(self, msg: Any, now: float) -> bool:
        r, p, y = float(msg.roll), float(msg.pitch), float(msg.yaw)
        wx, wy, wz = float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed)
        if not _finite(r, p, y, wx, wy, wz):
            self.n["bad_content"] += 1
            return self._implausible("not_finite", "ATTITUDE", now)
        acc_fresh = self._acc is not None and time.monotonic() - self._acc_s <= HIGHRES_FRESH_S
        if acc_fresh:
            assert self._acc is not None
            ax, ay, az = self._acc
        else:
            # no fresh HIGHRES_IMU: specific force of an unaccelerated body at this attitude
            cp = math.cos(p)
            ax, ay, az = G_M_S2 * math.sin(p), -G_M_S2 * math.sin(r) * cp, -G_M_S2 * math.cos(r) * cp
        bad = imu_problem(r, p, y, wx, wy, wz, ax, ay, az)
        if bad is not None:
            return self._implausible(bad[0], f"ATTITUDE {bad[1]}", now)
        vehicle_s = int(msg.time_boot_ms) / 1000.0
        why = self._time_problem("ATTITUDE", vehicle_s, now)
        if why is not None:
            return self._implausible("time", f"ATTITUDE {why}", now)
        ts = self._tmap.to_local(vehicle_s, self.clock())
        self._att = (r, p, y, wx, wy, wz)
        self.sinks.imu.publish_threadsafe(ImuSample(ts, r, p, y, wx, wy, wz, ax, ay, az))
        return True

    def _on_rc(self, msg: Any) -> None:
        n = int(msg.chancount)
        present = n > 0

        def norm(v: int, lo: float, span: float) -> float:
            return 0.0 if v in (0, UINT16_MAX) else max(-1.0, min(1.0, (v - lo) / span))

        switch_on = True
        if present:
            roll = norm(int(msg.chan1_raw), 1500.0, 500.0)
            pitch = norm(int(msg.chan2_raw), 1500.0, 500.0)
            thr_raw = int(msg.chan3_raw)
            throttle = 0.5 if thr_raw in (0, UINT16_MAX) else max(0.0, min(1.0, (thr_raw - 1000.0) / 1000.0))
            yaw = norm(int(msg.chan4_raw), 1500.0, 500.0)
            ch = self.offboard_switch_channel
            if ch is not None and 1 <= ch <= min(n, 18):
                raw = int(getattr(msg, f"chan{ch}_raw"))
                switch_on = raw not in (0, UINT16_MAX) and raw >= OFFBOARD_SWITCH_ON_PWM
        else:
            roll = pitch = yaw = 0.0
            throttle = 0.5
        self._offboard_switch_on = switch_on
        self.rc_channels_norm = tuple(
            math.nan if raw in (0, UINT16_MAX) else max(0.0, min(1.0, (raw - 1000.0) / 1000.0))
            for raw in (int(getattr(msg, f"chan{i}_raw")) for i in range(1, min(n, 18) + 1))
        )
        # override: the pilot took the vehicle and has not flipped the offboard switch back yet
        override = self._pilot_override and not (self.offboard_switch_channel is not None and switch_on)
        self.sinks.rc.publish_threadsafe(
            RcSample(self.clock(), roll, pitch, yaw, throttle, override=override, present=present)
        )

    def _on_local_position(self, msg: Any, now: float) -> bool:
        vals = (float(msg.x), float(msg.y), float(msg.z), float(msg.vx), float(msg.vy), float(msg.vz))
        if not _finite(*vals):
            self.n["bad_content"] += 1
            return self._implausible("not_finite", "LOCAL_POSITION_NED", now)
        bad = position_velocity_problem(*vals)
        if bad is not None:
            return self._implausible(bad[0], f"LOCAL_POSITION_NED {bad[1]}", now)
        vehicle_s = int(msg.time_boot_ms) / 1000.0
        why = self._time_problem("LOCAL_POSITION_NED", vehicle_s, now)
        if why is not None:
            return self._implausible("time", f"LOCAL_POSITION_NED {why}", now)
        ts = self._tmap.to_local(vehicle_s, self.clock())
        att = self._att or (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.sinks.local_position.publish_threadsafe(StateEstimate(ts, *vals, *att, healthy=True))
        return True

    # ------------------------------------------------------------------ mode requests / watchdog
    def _on_own_ack(self, msg: Any, now: float) -> None:
        with self._lock:
            req = self._req
            if req is None or int(msg.command) != mavlink2.MAV_CMD_DO_SET_MODE or req.idx >= len(req.chain):
                return
            result = int(msg.result)
            mode = req.chain[req.idx]
            req.results.append(f"{mode.name}:{result}")
            if result in (mavlink2.MAV_RESULT_ACCEPTED, mavlink2.MAV_RESULT_IN_PROGRESS):
                req.accepted = mode
                return  # the heartbeat confirms it
            req.idx += 1  # refused: next mode of the chain, at once
            req.sends = 0
            req.next_send_s = now

    def _finish_request(self, req: _ModeRequest, mode: str) -> None:
        with self._lock:
            if self._req is not req:
                return  # finished by the other thread already
            self._req = None
        if not req.future.done():
            req.future.set_result(mode)
        self._emit("mode_request", f"{req.reason}: vehicle now {mode}")

    def _periodic(self, now: float) -> None:
        st = self._state
        # link loss
        if st.connected and now - st.rx_s > self.link_timeout_s:
            self._state = VehicleState(**{**_state_dict(st), "connected": False})
            self.n["link_losses"] += 1
            with self._lock:
                if self._gate in (Gate.PRESTREAM, Gate.ENGAGED):
                    self._gate = Gate.CLOSED
                self.watchdog.disarm()
                self._detail = f"link lost: no frame for {(now - st.rx_s) * 1e3:.0f} ms"
            self._publish_status()
            self._emit("link_lost", self._detail)
        if self._replay_hb.is_set() and self._last_hb_buf is not None and self._msock is not None:
            self._replay_hb.clear()
            try:
                self._msock.sendto(self._last_hb_buf, ("127.0.0.1", self.mavsdk_port))
            except OSError as exc:
                log.debug("heartbeat replay failed: %s", exc)
        # rates and status
        base_s, base = self._rate_base
        if now - base_s >= RATE_WINDOW_S:
            dt = now - base_s
            self._rates = {k: (v - base.get(k, 0)) / dt for k, v in self._counts.items()}
            self._rate_base = (now, dict(self._counts))
        if now >= self._next_status_s:
            self._publish_status()

    def _watchdog_main(self) -> None:
        """The watchdog's own thread: wakes every :data:`WATCHDOG_POLL_S` whatever the router is doing.

        Under a CPU-bound event loop every GIL hand-over costs up to the interpreter's switch
        interval (5 ms), and the router needs several per frame, so it falls behind; this thread
        needs one per wake-up, so the trip and the first DO_SET_MODE go out on time.
        """
        try:
            while not self._stop.wait(WATCHDOG_POLL_S):
                self._watch(time.monotonic())
        except BaseException as exc:
            self.error = exc
            log.exception("watchdog thread failed")
            self._emit("error", f"{type(exc).__name__}: {exc}")

    def _watch(self, now: float) -> None:
        st = self._state
        trip = None
        with self._lock:
            if self._gate is Gate.ENGAGED:
                trip = self.watchdog.check(now)
                if trip is not None:
                    self._gate = Gate.TRIPPED
                    self.watchdog.disarm()
                    self._detail = f"watchdog: {trip}"
                    self.n["watchdog_trips"] += 1
        if trip is not None:
            if st.armed and st.mode is Px4Mode.OFFBOARD:
                self.request_modes(self.fallback_chain, f"watchdog ({trip})")
            self._publish_status()
            self._emit("watchdog_trip", trip)
        req = self._req
        if req is not None:
            self._service_request(req, now)

    def _service_request(self, req: _ModeRequest, now: float) -> None:
        st = self._state
        if st.heartbeats and (st.mode is not Px4Mode.OFFBOARD or not st.armed):
            self._finish_request(req, st.mode_name)
            return
        if req.accepted is not None and now - req.started_s <= MODE_REQUEST_TIMEOUT_S:
            return  # accepted: the next heartbeat shows it (measured on PX4 v1.15 SITL: up to 1 s)
        if now - req.started_s > MODE_REQUEST_TIMEOUT_S or req.idx >= len(req.chain):
            with self._lock:
                if self._req is not req:
                    return
                self._req = None
            detail = f"{req.reason}: no fallback mode accepted ({', '.join(req.results) or 'no answer'})"
            if not req.future.done():
                req.future.set_exception(RuntimeError(detail))
            self._emit("mode_request", detail)
            return
        with self._lock:
            if now < req.next_send_s:
                return
            if req.sends >= MODE_SENDS_PER_STEP:
                req.idx += 1
                req.sends = 0
                if req.idx >= len(req.chain):
                    return
            mode = req.chain[req.idx]
            sends = req.sends
            req.sends += 1
            req.next_send_s = now + MODE_RETRY_S
        base = base_mode_for(mode, st.armed) & (1 | 128)
        target = self._target_system if self._target_system is not None else 1
        self._send_own(
            mavlink2.MAVLink_command_long_message(
                target,
                1,
                mavlink2.MAV_CMD_DO_SET_MODE,
                sends,
                float(base),
                float(mode.main),
                float(mode.sub),
                0.0,
                0.0,
                0.0,
                0.0,
            )
        )
        self.n["mode_commands"] += 1

    def _publish_status(self) -> None:
        self._next_status_s = time.monotonic() + LINK_STATUS_PERIOD_S
        st = self._state
        accepted = self._gate is Gate.ENGAGED and st.connected and st.armed and st.mode is Px4Mode.OFFBOARD
        emergency = st.mode is Px4Mode.TERMINATION or st.system_status == mavlink2.MAV_STATE_EMERGENCY
        self.sinks.link.publish_threadsafe(
            LinkStatus(
                self.clock(),
                st.connected,
                st.armed,
                accepted,
                vehicle_mode=st.mode_name,
                emergency=emergency,
                detail=self._detail,
                landed_state=LANDED_STATE_NAMES.get(st.landed_state, ""),
            )
        )


def _state_dict(st: VehicleState) -> dict[str, Any]:
    return {f: getattr(st, f) for f in VehicleState.__slots__}  # type: ignore[attr-defined]
