"""The real-time requests (issue 19 item 5): SCHED_FIFO for the attitude thread itself and
mlockall(MCL_CURRENT) before a flight (lock_memory_now) when configured; granted where the machine allows it (root here), and
refused cleanly (an event, the loop still ticking at normal priority) for an unprivileged user
with RLIMIT_RTPRIO 0 and a tiny RLIMIT_MEMLOCK, in a process of its own."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.runtime import attitude_thread as at
from flightstack.runtime.stats import LoopStats

ROOT = Path(__file__).resolve().parents[3]


def _fifo_allowed() -> bool:
    ok: list[bool] = []

    def probe() -> None:
        ok.append(at.request_fifo(1) is None)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return ok[0]


def _run_loop(seconds: float) -> tuple[at.RealtimeLoopThread, list[int]]:
    policies: list[int] = []
    stats = LoopStats("attitude", 0.002)
    th = at.RealtimeLoopThread("attitude", 0.002, lambda now: policies.append(os.sched_getscheduler(0)), stats)
    th.start()
    time.sleep(seconds)
    th.stop()
    return th, policies


def test_priority_is_validated() -> None:
    for bad in (0, 100, True, 5.0):
        with pytest.raises(ConfigError, match="1..99"):
            at.configure_realtime(bad)  # type: ignore[arg-type]
    assert at.configure_realtime() == at.RealtimeConfig()


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler") or not _fifo_allowed(), reason="SCHED_FIFO not allowed")
def test_granted_fifo_is_the_attitude_threads_own_and_memory_locked() -> None:
    at.take_realtime_events()
    at.configure_realtime(10, lock_memory=True)
    try:
        assert at.lock_memory_now()
        th, policies = _run_loop(0.1)
    finally:
        at.configure_realtime()
        if sys.platform.startswith("linux"):
            import ctypes

            ctypes.CDLL(None).munlockall()
    assert th.rt_status == {"fifo": True}
    assert policies and set(policies) == {os.SCHED_FIFO}  # inside the loop thread
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the caller's thread is untouched
    ev = at.take_realtime_events()
    assert any("SCHED_FIFO priority 10 granted" in d for _, d in ev), ev
    assert any("mlockall(MCL_CURRENT) granted" in d for _, d in ev), ev


def test_not_configured_requests_nothing() -> None:
    at.configure_realtime()
    at.take_realtime_events()
    assert not at.lock_memory_now()
    th, policies = _run_loop(0.05)
    assert th.rt_status == {"fifo": None}
    assert policies and set(policies) == {os.SCHED_OTHER} and at.take_realtime_events() == []


CHILD = """
import json, os, resource, time
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))
from flightstack.runtime import attitude_thread as at
from flightstack.runtime.stats import LoopStats
at.configure_realtime(50, lock_memory=True)
locked = at.lock_memory_now()
stats = LoopStats("attitude", 0.002)
pol = []
th = at.RealtimeLoopThread("attitude", 0.002, lambda now: pol.append(os.sched_getscheduler(0)), stats)
th.start(); time.sleep(0.2); th.stop()
print(json.dumps({"status": th.rt_status, "locked": locked, "events": at.take_realtime_events(), "ticks": len(pol),
                  "policies": sorted(set(pol))}))
"""


def test_refused_requests_are_events_and_the_loop_still_runs(tmp_path: Path) -> None:
    cmd = [sys.executable, "-c", CHILD]
    if os.getuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root without setpriv: cannot drop the capabilities that bypass the limits")
        cmd = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *cmd]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd="/", env=env)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["status"] == {"fifo": False} and res["locked"] is False, res
    assert res["ticks"] > 20 and res["policies"] == [os.SCHED_OTHER], res
    details = [d for _, d in res["events"]]
    assert any("SCHED_FIFO priority 50 refused" in d and "RLIMIT_RTPRIO" in d for d in details), details
    assert any("mlockall refused" in d for d in details), details
    assert "SCHED_FIFO priority 50 refused" in out.stderr  # and a warning on the log
