"""The AscTec emulator's report (``--report out.json``): what the host sent and when, for tests.

Counters (polls, commands, releases, ACKs, HL packets, motor toggles), the serial-switch events,
how long the host kept commanding after the switch went off (``command_times_after_off``: pairs
of [off, last command] in ``time.monotonic()`` seconds), its first command after the switch came
back (``first_command_after_on``), the pilot-less landings (``auto_land``: [start, motors off]).
Times given to the methods are the emulator's loop seconds; ``t0_mono`` turns them monotonic.
"""

from __future__ import annotations

import time
from typing import Any

from drivers import asctec_ll as ll


class EmulatorReport:
    def __init__(self, mode: str, baud: int) -> None:
        self.rep: dict[str, Any] = {
            "mode": mode,
            "baud": baud,
            "polls": 0,
            "commands": 0,
            "releases": 0,
            "acks_sent": 0,
            "hl_packets": 0,
            "motor_toggles": 0,
            "switch_events": [],
            "command_times_after_off": [],
            "first_command_after_on": [],
            "unplugged": False,
            "auto_land": [],
        }
        self.t0_mono = time.monotonic()
        self._off_since_s: float | None = None
        self._last_cmd_after_off_s: float | None = None
        self._first_cmd_after_on_pending: float | None = None

    def note_command(
        self, ctrl: int, now: float, *, serial_enabled: bool, count_release: bool = True
    ) -> None:
        """A serial command with these ctrl bits arrived (none set: a release)."""
        rep = self.rep
        if ctrl & ll.CTRL_ALL_AXES:
            rep["commands"] += 1
            mono = now + self.t0_mono
            if rep.get("command_first_mono_s") is None:
                rep["command_first_mono_s"] = mono
            rep["command_last_mono_s"] = mono
            if not serial_enabled:
                self._last_cmd_after_off_s = now + self.t0_mono
            elif self._first_cmd_after_on_pending is not None:
                rep["first_command_after_on"].append([self._first_cmd_after_on_pending, now + self.t0_mono])
                self._first_cmd_after_on_pending = None
        elif count_release:
            rep["releases"] += 1

    def mark_off(self, now: float) -> None:
        """Serial control went off (switch, RC loss, pilot-less landing)."""
        if self._off_since_s is not None:
            return
        self._off_since_s = now + self.t0_mono
        self._last_cmd_after_off_s = None

    def mark_on(self, now: float) -> None:
        if self._off_since_s is not None:
            self.rep["command_times_after_off"].append([self._off_since_s, self._last_cmd_after_off_s])
            self._off_since_s = None
        self._first_cmd_after_on_pending = now + self.t0_mono

    def switch_event(self, now: float, on: bool) -> None:
        self.rep["switch_events"].append([now + self.t0_mono, on])

    def auto_land_started(self, now: float) -> None:
        self.rep["auto_land"].append([now + self.t0_mono, None])

    def auto_land_ended(self, now: float) -> None:
        self.rep["auto_land"][-1][1] = now + self.t0_mono

    def final(self, extra: dict[str, Any]) -> dict[str, Any]:
        """The report as written on exit: the counters, ``extra`` and an off period still open."""
        rep = dict(self.rep)
        rep.update(extra)
        if self._off_since_s is not None:
            rep["command_times_after_off"] = [
                *rep["command_times_after_off"],
                [self._off_since_s, self._last_cmd_after_off_s],
            ]
        return rep
