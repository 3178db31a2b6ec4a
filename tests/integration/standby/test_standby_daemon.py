"""The standby daemon end to end, as its own process on a real UNIX socket, on the simulator in
real time (a short mission): submit flies one mission, a second submit during the flight is
refused, abort lands it, SIGINT during a flight lands before the daemon exits, a user outside the
group is refused, the daemon with no trigger never starts a flight, and the telemetry receiver
(a separate pymavlink socket) decodes every named value, vector and STATUSTEXT."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.standby.client import request
from flightstack.telemetry import SCALARS, VECTORS

ROOT = Path(__file__).resolve().parents[3]
SHORT = "name: short\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: %s}\n  - land\n"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Daemon:
    def __init__(
        self, tmp: Path, telemetry_port: int | None = None, sock: str | None = None, realtime: bool = False
    ) -> None:
        self.sock = sock or str(tmp / "fs.sock")
        self.logs = tmp / "logs"
        cfg = [
            "[vehicle]", 'backend = "sim"',
            "[logs]", f'dir = "{self.logs}"', "keep_flights = 5",
            "[missions]", f'dir = "{tmp}"',
            "[socket]", f'path = "{self.sock}"', 'group = "root"',
        ]
        if realtime:  # the motor-level sim runs our 500 Hz attitude thread: it asks for real time
            cfg += ["[realtime]", "priority = 20", "lock_memory = true"]
        if telemetry_port is not None:
            cfg += ["[telemetry]", f'url = "udpout:127.0.0.1:{telemetry_port}"', "rate_hz = 20"]
        self.cfg = tmp / "flightstack.toml"
        self.cfg.write_text("\n".join(cfg) + "\n")
        self.err = open(tmp / "daemon.stderr", "w+")  # noqa: SIM115
        self.proc = subprocess.Popen([sys.executable, "-m", "flightstack.cli", "standby", str(self.cfg)],
                                     cwd=ROOT, stdout=subprocess.DEVNULL, stderr=self.err)
        deadline = time.monotonic() + 30.0
        while not os.path.exists(self.sock):
            assert self.proc.poll() is None, self.stderr()
            assert time.monotonic() < deadline, "daemon socket never appeared"
            time.sleep(0.05)

    def stderr(self) -> str:
        self.err.flush()
        return Path(self.err.name).read_text()

    def ask(self, cmd: str, **kw: Any) -> dict[str, Any]:
        return request({"cmd": cmd, **kw}, self.sock)

    def wait_state(self, pred: Any, timeout_s: float = 60.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.ask("status")
            if pred(st):
                return st
            time.sleep(0.1)
        raise AssertionError(f"state never reached; last {st}; stderr {self.stderr()}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(60.0)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self.err.close()


def _events(log: str) -> str:
    return Path(log + ".events.csv").read_text()


def test_submit_flies_once_refuses_a_second_submit_and_abort_lands(tmp_path: Path) -> None:
    d = Daemon(tmp_path)
    try:
        st = d.wait_state(lambda s: s["state"] == "ready", 20.0)
        assert st["flights"] == 0
        bad = d.ask("submit", name="bad.yaml", mission="name: x\nsegments: [{hover: {duration_s: -1}}]\n")
        assert not bad["ok"] and "invalid mission" in bad["error"]
        ok = d.ask("submit", name="short.yaml", mission=SHORT % 30)
        assert ok["ok"], ok
        second = d.ask("submit", name="short.yaml", mission=SHORT % 2)
        assert not second["ok"] and "one flight at a time" in second["error"]
        d.wait_state(lambda s: s["state"] == "flying" and s["current"])
        time.sleep(4.0)  # airborne
        assert d.ask("abort")["ok"]
        st = d.wait_state(lambda s: s["flights"] == 1 and s["state"] != "flying", 40.0)
        res = st["last_result"]
        ev = _events(res["log"])
        assert "OPERATOR_LAND" in ev and "land" in ev
        meta = json.loads(Path(res["log"] + ".meta.json").read_text())
        assert meta["started_by"] == "submit" and meta["outcome"] == res["message"]
        assert (Path(res["log"]).parent / "mission-short.yaml").exists()
        assert not d.ask("abort")["ok"]  # nothing to abort in standby
    finally:
        rc = d.stop()
    assert rc == 0, d.stderr()


def test_sigint_during_a_flight_lands_before_the_daemon_exits(tmp_path: Path) -> None:
    d = Daemon(tmp_path, realtime=True)
    try:
        d.wait_state(lambda s: s["state"] == "ready", 20.0)
        assert d.ask("submit", name="short.yaml", mission=SHORT % 30)["ok"]
        st = d.wait_state(lambda s: s["state"] == "flying" and s["current"])
        log = st["current"]["log"]
        time.sleep(4.0)
        d.proc.send_signal(signal.SIGINT)
        rc = d.proc.wait(60.0)
    finally:
        d.stop()
    assert rc == 0, d.stderr()
    ev = _events(log)
    assert "stop signal: landing, then exit" in ev
    meta = json.loads(Path(log + ".meta.json").read_text())
    assert meta["log"]["last_t_s"] < 30.0  # landed early, not the 30 s hover
    assert "->land" in ev and ("->disarmed" in ev or meta.get("exit_code") is not None)
    # the attitude thread's real-time requests, granted or refused, are in the flight's events
    assert "realtime,SCHED_FIFO priority 20 " in ev and "realtime,mlockall" in ev, ev
    if os.getuid() == 0:
        assert "SCHED_FIFO priority 20 granted" in ev and "mlockall(MCL_CURRENT) granted" in ev, ev


def test_no_trigger_no_flight(tmp_path: Path) -> None:
    """Started and left alone (a short wait here; tests/integration/standby long test: 60 s)."""
    d = Daemon(tmp_path)
    try:
        time.sleep(float(os.environ.get("FLIGHTSTACK_NO_TRIGGER_S", "3")))
        st = d.ask("status")
        assert st["flights"] == 0 and st["state"] == "ready" and st["current"] is None
        assert not d.logs.exists() or not any(d.logs.iterdir())
    finally:
        assert d.stop() == 0


def test_a_user_outside_the_group_is_refused(tmp_path: Path) -> None:
    if os.getuid() != 0:
        pytest.skip("needs root to run the client as another user")
    import tempfile

    sock_dir = tempfile.mkdtemp(prefix="fs-sock-")
    os.chmod(sock_dir, 0o755)  # others may reach the socket file; its own mode decides
    d = Daemon(tmp_path, sock=os.path.join(sock_dir, "fs.sock"))
    try:
        # the daemon may answer a refused peer before it has read the request: read first
        code = ("import socket;s=socket.socket(socket.AF_UNIX);"
                f"s.connect({d.sock!r});print(s.recv(999).decode())")
        out = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable,
                              "-c", code], capture_output=True, text=True, timeout=20)
        # the socket's mode 0660 refuses the connection itself
        assert out.returncode != 0 and "Permission denied" in out.stderr, out
        os.chmod(d.sock, 0o666)  # past the file mode, the peer-credential check still refuses
        out = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable,
                              "-c", code], capture_output=True, text=True, timeout=20)
        assert out.stdout.strip(), out.stderr
        ans = json.loads(out.stdout)
        assert ans["ok"] is False and "not in group" in ans["error"], out
        assert d.ask("status")["ok"]  # root still gets in
    finally:
        d.stop()
        import shutil

        shutil.rmtree(sock_dir, ignore_errors=True)


def test_telemetry_receiver_decodes_every_named_value_vector_and_statustext(tmp_path: Path) -> None:
    port = _free_udp_port()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", port))
    rx.settimeout(0.2)
    d = Daemon(tmp_path, telemetry_port=port)
    mav = mavlink2.MAVLink(None)
    names: set[str] = set()
    vectors: set[str] = set()
    texts: list[str] = []
    try:
        d.wait_state(lambda s: s["state"] == "ready", 20.0)
        assert d.ask("submit", name="short.yaml", mission=SHORT % 2)["ok"]
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not any(t.startswith("flight:") for t in texts):
            try:
                data = rx.recv(65535)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or []:
                t = m.get_type()
                if t == "NAMED_VALUE_FLOAT":
                    names.add(m.name)
                elif t == "DEBUG_VECT":
                    vectors.add(m.name)
                elif t == "STATUSTEXT":
                    texts.append(m.text)
    finally:
        d.stop()
        rx.close()
    assert set(SCALARS) | {"mode", "loop_dt", "t_s"} <= names
    assert set(VECTORS) | {"err"} <= vectors
    joined = "\n".join(texts)
    assert "standby: ready" in joined and "mode:" in joined and "flight:" in joined
