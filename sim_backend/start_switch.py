"""The pilot's mission start switch on the simulated vehicles (the standby daemon's trigger).

A real transmitter has a spare two-position switch on an RC channel (``[start_switch] channel`` in
the daemon's config); the simulated PX4 vehicle and the AscTec emulator report one on
``start_switch_channel`` (default 7): high (PX4 2000 us / AscTec 4095) when on, low (1000 us / 0)
when off. Tests flip it with a pilot action (``start_switch_on`` / ``start_switch_off``, timed
after the first arming like every scripted action) or, before any arming, through a **switch
file** (``--start-switch-file FILE``): the vehicle re-reads the file at most every
``POLL_S`` and sets the switch from its first word, ``on``/``high``/``1`` or ``off``/``low``/``0``
(a missing or unreadable file leaves the switch where it is).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

POLL_S = 0.05
DEFAULT_CHANNEL = 7
_ON = {"on", "high", "1"}
_OFF = {"off", "low", "0"}


def parse_switch_text(text: str) -> bool | None:
    """The switch position a switch file names, or None when it names none."""
    words = text.split()
    if not words:
        return None
    w = words[0].strip().lower()
    return True if w in _ON else False if w in _OFF else None


@dataclass(slots=True)
class SwitchFile:
    """Polls a switch file (see the module docstring); times are the caller's (seconds)."""

    path: str
    _next_s: float = 0.0
    _mtime_ns: int = field(default=-1)

    def poll(self, now_s: float) -> bool | None:
        """The position the file names when it changed since the last poll, else None."""
        if now_s < self._next_s:
            return None
        self._next_s = now_s + POLL_S
        try:
            st = os.stat(self.path)
            if st.st_mtime_ns == self._mtime_ns:
                return None
            with open(self.path, encoding="utf-8", errors="replace") as f:
                text = f.read(64)
        except OSError:
            return None
        self._mtime_ns = st.st_mtime_ns
        return parse_switch_text(text)


def check_channel(channel: int, *, lo: int, hi: int) -> int:
    from flightstack.core.errors import ConfigError

    if isinstance(channel, bool) or not isinstance(channel, int) or not lo <= channel <= hi:
        raise ConfigError(
            f"must be an RC channel from {lo} to {hi}, got {channel!r}", "--start-switch-channel"
        )
    return channel
