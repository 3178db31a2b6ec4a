"""Operator commands during a flight: keys on the live status line, or signals.

| key | signal | command |
|---|---|---|
| ``h`` | SIGUSR1 | hand over to the safety pilot (autonomy off; the gate decides when it may resume) |
| ``l`` | SIGINT (first) | land now |
| ``k`` then ``y`` | SIGUSR2 twice within 3 s | kill: disarm in the air (confirmed) |
| | SIGINT (second), SIGTERM | stop the flight through the safe path |

Keys are read only when standard input is a terminal (cbreak mode, restored on exit); the
commands go to the safety supervisor, which refuses what its transition table does not allow.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
from collections.abc import Callable, Iterator

KEY_COMMANDS = {
    "h": "OPERATOR_HAND_OVER",
    "l": "OPERATOR_LAND",
    "k": "OPERATOR_KILL",
    "y": "OPERATOR_KILL_CONFIRM",
}


@contextlib.contextmanager
def key_reader(loop: asyncio.AbstractEventLoop, on_command: Callable[[str], None]) -> Iterator[bool]:
    """Read single keys from a terminal stdin while the flight runs; yields whether it is active."""
    if not sys.stdin.isatty():
        yield False
        return
    try:
        import termios
        import tty
    except ImportError:  # not a POSIX terminal
        yield False
        return
    fd = sys.stdin.fileno()
    try:
        old = termios.tcgetattr(fd)
    except termios.error:
        yield False
        return

    def on_readable() -> None:
        try:
            data = os.read(fd, 32).decode("utf-8", "ignore").lower()
        except OSError:
            return
        for ch in data:
            cmd = KEY_COMMANDS.get(ch)
            if cmd is not None:
                on_command(cmd)

    try:
        tty.setcbreak(fd)
        loop.add_reader(fd, on_readable)
        yield True
    finally:
        with contextlib.suppress(Exception):
            loop.remove_reader(fd)
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
