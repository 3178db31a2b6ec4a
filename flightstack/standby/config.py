"""The standby daemon's configuration: one TOML file, validated with one-line errors.

Default location ``/etc/flightstack/flightstack.toml`` (docs/deploy.md shows a full example).
Every error is a :class:`ConfigError` ``FILE: section.key: problem`` (exit 2). Unknown sections or
keys are errors, so a typo never silently keeps a default.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightstack.core.errors import ConfigError
from flightstack.runtime.backends import parse_backend_uri

DEFAULT_CONFIG_PATH = "/etc/flightstack/flightstack.toml"
DEFAULT_SOCKET_PATH = "/run/flightstack/flightstack.sock"
MAX_CONFIG_B = 1 << 20
SIGNING_KEY_B = 32  # MAVLink 2 signing: a 32-byte secret key


@dataclass(frozen=True, slots=True, kw_only=True)
class StartSwitch:
    """RC start switch: ``channel`` (1-based), on above ``threshold`` (0..1 of the channel's
    range) for ``hold_s``; it must have been seen low since standby began (or since the last
    flight) before it can start one. ``mission`` is the file the switch flies."""

    channel: int
    threshold: float = 0.75
    hold_s: float = 0.5
    mission: str


@dataclass(frozen=True, slots=True, kw_only=True)
class Telemetry:
    url: str
    rate_hz: float = 10.0
    system_id: int = 1
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER


@dataclass(frozen=True, slots=True, kw_only=True)
class StandbyConfig:
    path: str
    backend: str
    vehicle_model: str = "hummingbird"
    flow: str | None = None
    flow_system_id: int | None = None
    flow_component_id: int | None = None
    log_dir: str = "/var/lib/flightstack/logs"
    keep_flights: int = 100
    max_total_mb: float | None = 2000.0
    missions_dir: str = "/etc/flightstack/missions"
    socket_path: str = DEFAULT_SOCKET_PATH
    socket_group: str = "flightstack"
    start_switch: StartSwitch | None = None
    telemetry: Telemetry | None = None
    signing_key_file: str | None = None
    status_period_s: float = 1.0
    extra: dict[str, Any] = field(default_factory=dict)
    #: ``[realtime]``: SCHED_FIFO priority for the attitude thread (None: normal scheduling) and
    #: mlockall(MCL_CURRENT) at each flight's start (flightstack.runtime.attitude_thread)
    rt_priority: int | None = None
    lock_memory: bool = False
    #: ``[signing] links``: which links the key signs / must verify (SIGNING_LINKS)
    signing_links: tuple[str, ...] = ("vehicle", "telemetry")

    def mission_path(self, name: str) -> Path:
        """A mission named in the config or by ``submit``: relative names are in missions_dir."""
        p = Path(name)
        return p if p.is_absolute() else Path(self.missions_dir) / p


_SCHEMA: dict[str, dict[str, type | tuple[type, ...]]] = {
    "vehicle": {"backend": str, "model": str},
    "flow": {"source": str, "system_id": int, "component_id": int},
    "logs": {"dir": str, "keep_flights": int, "max_total_mb": (int, float)},
    "missions": {"dir": str},
    "socket": {"path": str, "group": str},
    "start_switch": {"channel": int, "threshold": (int, float), "hold_s": (int, float), "mission": str},
    "telemetry": {"url": str, "rate_hz": (int, float), "system_id": int, "component_id": int},
    "signing": {"key_file": str, "links": list},
    "status": {"period_s": (int, float)},
    "realtime": {"priority": int, "lock_memory": bool},
}
_REQUIRED = {"vehicle": ("backend",), "start_switch": ("channel", "mission"), "telemetry": ("url",)}


def load_config(path: str | Path) -> StandbyConfig:
    """Read and validate the config file. Raises ConfigError ``FILE: key: problem``."""
    p = Path(path)
    where = str(p)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read the config: {exc.strerror or exc}", where) from None
    if len(raw) > MAX_CONFIG_B:
        raise ConfigError(f"config above {MAX_CONFIG_B} bytes", where)
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"not valid TOML: {exc}", where) from None
    return parse_config(doc, where)


def _num(v: Any, key: str, where: str, *, lo: float, hi: float) -> float:
    f = float(v)
    if not math.isfinite(f) or not lo <= f <= hi:
        raise ConfigError(f"must be between {lo:g} and {hi:g}, got {v!r}", f"{where}: {key}")
    return f


def _int(v: Any, key: str, where: str, *, lo: int, hi: int) -> int:
    if not lo <= v <= hi:
        raise ConfigError(f"must be an integer from {lo} to {hi}, got {v!r}", f"{where}: {key}")
    return int(v)


def _opt_int(sec: dict[str, Any], key: str, name: str, where: str, *, lo: int) -> int | None:
    return _int(sec[key], f"{name}.{key}", where, lo=lo, hi=255) if key in sec else None


def parse_config(doc: dict[str, Any], where: str = "config") -> StandbyConfig:
    """Validate a parsed TOML document (see :func:`load_config`)."""
    for sec, body in doc.items():
        if sec not in _SCHEMA:
            raise ConfigError(f"unknown section (known: {', '.join(sorted(_SCHEMA))})", f"{where}: {sec}")
        if not isinstance(body, dict):
            raise ConfigError("must be a table ([section])", f"{where}: {sec}")
        for key, v in body.items():
            want = _SCHEMA[sec].get(key)
            if want is None:
                known = ", ".join(sorted(_SCHEMA[sec]))
                raise ConfigError(f"unknown key (known: {known})", f"{where}: {sec}.{key}")
            if (isinstance(v, bool) and want is not bool) or not isinstance(v, want):
                names = want.__name__ if isinstance(want, type) else " or ".join(t.__name__ for t in want)
                raise ConfigError(f"must be {names}, got {v!r}", f"{where}: {sec}.{key}")
    for sec, keys in _REQUIRED.items():
        if sec == "vehicle" or sec in doc:
            for key in keys:
                if key not in doc.get(sec, {}):
                    raise ConfigError("required", f"{where}: {sec}.{key}")
    veh = doc["vehicle"]
    try:
        uri = parse_backend_uri(veh["backend"])
    except ConfigError as exc:
        raise ConfigError(str(exc), f"{where}: vehicle.backend") from None
    del uri
    flow = doc.get("flow", {})
    logs = doc.get("logs", {})
    sw = doc.get("start_switch")
    tel = doc.get("telemetry")
    start = None
    if sw is not None:
        start = StartSwitch(
            channel=_int(sw["channel"], "start_switch.channel", where, lo=1, hi=18),
            threshold=_num(sw.get("threshold", 0.75), "start_switch.threshold", where, lo=0.05, hi=0.95),
            hold_s=_num(sw.get("hold_s", 0.5), "start_switch.hold_s", where, lo=0.0, hi=10.0),
            mission=sw["mission"],
        )
    telemetry = None
    if tel is not None:
        telemetry = Telemetry(
            url=tel["url"],
            rate_hz=_num(tel.get("rate_hz", 10.0), "telemetry.rate_hz", where, lo=0.1, hi=100.0),
            system_id=_int(tel.get("system_id", 1), "telemetry.system_id", where, lo=1, hi=255),
            component_id=_int(tel.get("component_id", 191), "telemetry.component_id", where, lo=1, hi=255),
        )
    max_mb = logs.get("max_total_mb", 2000.0)
    cfg = StandbyConfig(
        path=where,
        backend=veh["backend"],
        vehicle_model=veh.get("model", "hummingbird"),
        flow=flow.get("source"),
        flow_system_id=_int(flow["system_id"], "flow.system_id", where, lo=1, hi=255)
        if "system_id" in flow
        else None,
        flow_component_id=(
            _int(flow["component_id"], "flow.component_id", where, lo=0, hi=255)
            if "component_id" in flow
            else None
        ),
        log_dir=logs.get("dir", "/var/lib/flightstack/logs"),
        keep_flights=_int(logs.get("keep_flights", 100), "logs.keep_flights", where, lo=1, hi=1_000_000),
        max_total_mb=_num(max_mb, "logs.max_total_mb", where, lo=1.0, hi=1e7),
        missions_dir=doc.get("missions", {}).get("dir", "/etc/flightstack/missions"),
        socket_path=doc.get("socket", {}).get("path", DEFAULT_SOCKET_PATH),
        socket_group=doc.get("socket", {}).get("group", "flightstack"),
        start_switch=start,
        telemetry=telemetry,
        signing_key_file=doc.get("signing", {}).get("key_file"),
        status_period_s=_num(
            doc.get("status", {}).get("period_s", 1.0), "status.period_s", where, lo=0.05, hi=60.0
        ),
        rt_priority=(
            _int(doc["realtime"]["priority"], "realtime.priority", where, lo=1, hi=99)
            if "priority" in doc.get("realtime", {})
            else None
        ),
        lock_memory=bool(doc.get("realtime", {}).get("lock_memory", False)),
        signing_links=_signing_links(doc.get("signing", {}), where),
    )
    if cfg.flow is not None and parse_backend_uri(cfg.backend).is_sim:
        raise ConfigError("the simulator has its own flow sensor; remove [flow]", f"{where}: flow.source")
    return cfg


#: links a MAVLink 2 key can sign: the PX4 backend's own link to the vehicle, the telemetry out,
#: and the PX4FLOW in (off by default: the PX4FLOW firmware sends unsigned frames, so a flow
#: source that demands signatures would take nothing from it)
SIGNING_LINKS = ("vehicle", "telemetry", "flow")


def _signing_links(sec: dict[str, Any], where: str) -> tuple[str, ...]:
    links = sec.get("links", ["vehicle", "telemetry"])
    if not all(isinstance(x, str) and x in SIGNING_LINKS for x in links) or len(set(links)) != len(links):
        raise ConfigError(
            f"must list distinct links of {', '.join(SIGNING_LINKS)}: {links!r}", f"{where}: signing.links"
        )
    return tuple(links)


def read_signing_key(path: str | Path) -> bytes:
    """A MAVLink 2 signing key file: refused unless a regular file of mode 0600 (or stricter,
    owner only). Content: 32 raw bytes, or 64 hex digits (a trailing newline allowed)."""
    p = Path(path)
    where = str(p)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise ConfigError(f"cannot read the signing key: {exc.strerror or exc}", where) from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError("signing key is not a regular file", where)
    if st.st_mode & 0o077:
        raise ConfigError(
            f"signing key must be readable by its owner only (mode 0600), is {stat.S_IMODE(st.st_mode):04o}",
            where,
        )
    data = p.read_bytes()
    text = data.strip()
    if len(text) == 2 * SIGNING_KEY_B:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(data) == SIGNING_KEY_B:
        return data
    raise ConfigError(f"signing key must be {SIGNING_KEY_B} bytes or {2 * SIGNING_KEY_B} hex digits", where)
