"""Process glue shared by the simulated vehicles' blocking entry points."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Mapping
from typing import Any


def run_with_signals(run: Callable[[], int], handlers: Mapping[int, Callable[[], None]]) -> int:
    """``run()`` with ``handlers`` (signal number -> action) installed, the previous handlers
    restored afterwards. Off the main thread Python takes no signal handlers: ``run()`` alone."""
    installed: list[tuple[int, Any]] = []
    if threading.current_thread() is threading.main_thread():
        for sig, action in handlers.items():
            installed.append((sig, signal.signal(sig, lambda *_, act=action: act())))
    try:
        return run()
    finally:
        for sig, old in installed:
            signal.signal(sig, old)
