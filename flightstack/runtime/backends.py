"""Backends chosen by URI (cflib / MAVSDK style).

- ``sim``                  in-process simulator, stack's UDE attitude loop + mixer (motor level)
- ``sim:attitude``         in-process simulator with its PX4-like attitude loop (attitude level)
- ``px4:<mavsdk url>[?position=companion|vehicle&watchdog_timeout_s=S&link_timeout_s=S]``
  PX4 offboard through MAVSDK, e.g. ``px4:udpin://0.0.0.0:14540``
- ``asctec:<port>[?mode=ll|hl&baud=N]``  AscTec serial, e.g. ``asctec:/dev/ttyUSB0``
- ``px4dds:<mavlink url>?domain=N[&namespace=NS&position=companion|vehicle&watchdog_timeout_s=S&...]``
  PX4 offboard thrust-and-torque over uXRCE-DDS (our UDE attitude loop on the companion, torque
  level); the MAVLink url is for PX4's parameters, e.g. ``px4dds:udpin://0.0.0.0:14540?domain=42``

An option a backend does not know is an error (a misspelt option must not fly on a default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from urllib.parse import parse_qs

from flightstack.core.errors import ConfigError

BACKEND_KINDS = ("sim", "px4", "asctec", "px4dds")
OPTIONS = {
    "sim": (),
    "px4": ("position", "watchdog_timeout_s", "link_timeout_s"),
    "asctec": ("mode", "baud"),
    "px4dds": ("domain", "namespace", "position", "watchdog_timeout_s", "link_timeout_s"),
}
# Bounds of the PX4 timeouts (s): below ~2 setpoint periods the watchdog trips on scheduling
# jitter; beyond 2 s a stalled loop flies its last setpoint too long for a safety pilot.
PX4_TIMEOUT_RANGE_S = (0.05, 2.0)


@dataclass(frozen=True, slots=True)
class BackendUri:
    kind: str
    target: str
    options: dict[str, str]

    @property
    def is_sim(self) -> bool:
        return self.kind == "sim"


def parse_backend_uri(uri: str) -> BackendUri:
    """Parse a backend name; ConfigError (one line) on anything unknown."""
    uri = uri.strip()
    if not uri:
        raise ConfigError("empty backend name", where="--backend")
    kind, _, rest = uri.partition(":")
    if kind not in BACKEND_KINDS:
        raise ConfigError(
            f"unknown backend {uri!r}; use sim, sim:attitude, px4:<url> (e.g. px4:udpin://0.0.0.0:14540), "
            "px4dds:<url>?domain=N or asctec:<serial port>",
            where="--backend",
        )
    target, _, query = rest.partition("?")
    opts = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()} if query else {}
    unknown = sorted(set(opts) - set(OPTIONS[kind]))
    if unknown:
        known = ", ".join(OPTIONS[kind]) or "none"
        raise ConfigError(f"unknown {kind} backend option {unknown[0]!r} (known: {known})", "--backend")
    if kind == "sim":
        if target not in ("", "motor", "attitude"):
            raise ConfigError(f"sim backend level must be 'motor' or 'attitude', not {target!r}", "--backend")
    elif kind == "px4":
        if "://" not in target:
            raise ConfigError(
                f"px4 backend needs a MAVSDK url like udpin://0.0.0.0:14540, got {target!r}", "--backend"
            )
        if opts.get("position", "companion") not in ("companion", "vehicle"):
            raise ConfigError(
                f"px4 position source must be companion or vehicle, not {opts['position']!r}", "--backend"
            )
        lo, hi = PX4_TIMEOUT_RANGE_S
        for name in ("watchdog_timeout_s", "link_timeout_s"):
            if name in opts:
                try:
                    v = float(opts[name])
                except ValueError:
                    v = math.nan
                if not lo <= v <= hi:
                    raise ConfigError(
                        f"px4 {name} must be a number of seconds in [{lo}, {hi}], not {opts[name]!r}",
                        "--backend",
                    )
    elif kind == "px4dds":
        _check_px4dds(target, opts)
    elif kind == "asctec":
        if not target:
            raise ConfigError("asctec backend needs a serial port, e.g. asctec:/dev/ttyUSB0", "--backend")
        mode = opts.get("mode", "ll")
        if mode not in ("ll", "hl"):
            raise ConfigError(f"asctec mode must be ll or hl, not {mode!r}", "--backend")
        if "baud" in opts and not opts["baud"].isdigit():
            raise ConfigError(f"asctec baud must be an integer, not {opts['baud']!r}", "--backend")
    return BackendUri(kind, target, opts)


def _check_px4dds(target: str, opts: dict[str, str]) -> None:
    if "://" not in target:
        raise ConfigError(
            f"px4dds backend needs PX4's MAVLink url (for its parameters) like udpin://0.0.0.0:14540, "
            f"got {target!r}",
            "--backend",
        )
    if "domain" not in opts:
        raise ConfigError("px4dds backend needs ?domain=N (PX4's UXRCE_DDS_DOM_ID)", "--backend")
    if not opts["domain"].isdigit() or not 0 <= int(opts["domain"]) <= 232:
        raise ConfigError(f"px4dds domain must be an integer 0..232, not {opts['domain']!r}", "--backend")
    ns = opts.get("namespace", "")
    if ns and not all(c.isalnum() or c == "_" for c in ns):
        raise ConfigError(f"px4dds namespace must be letters, digits and _, not {ns!r}", "--backend")
    if opts.get("position", "companion") not in ("companion", "vehicle"):
        raise ConfigError(
            f"px4dds position source must be companion or vehicle, not {opts['position']!r}", "--backend"
        )
    lo, hi = PX4_TIMEOUT_RANGE_S
    for name in ("watchdog_timeout_s", "link_timeout_s"):
        if name in opts:
            try:
                v = float(opts[name])
            except ValueError:
                v = math.nan
            if not lo <= v <= hi:
                raise ConfigError(
                    f"px4dds {name} must be a number of seconds in [{lo}, {hi}], not {opts[name]!r}",
                    "--backend",
                )
