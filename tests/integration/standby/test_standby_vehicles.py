"""The standby daemon end to end against the simulated PX4 vehicle (real MAVSDK, real UDP, the
backend's own pymavlink link) and the AscTec emulator (LL serial on a pty), each a process of its
own, with the simulated PX4FLOW on UDP and the pilot's start switch on RC channel 7 flipped
through the vehicle's switch file (issue 19, Must show):

- the switch left high at boot starts nothing (must be seen low first), and the daemon with no
  trigger never arms the vehicle (the vehicle's own record: no arming; 60 s in the long test);
- the switch (low, then high for its hold time) starts the mission; a second submit during the
  flight is refused; a user outside the group is refused by the socket; the switch moved low
  during the flight lands it (OPERATOR_LAND, then disarmed on the ground);
- SIGINT (``systemctl stop``) during a flight lands before the daemon exits.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

from drivers.px4_watchdog import free_udp_port
from flightstack.standby.client import request

ROOT = Path(__file__).resolve().parents[3]
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
MISSION = "name: hover\nsegments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 30}\n  - land\n"
KINDS = ("px4", "asctec")


class Rig:
    """A simulated vehicle + the standby daemon on it, torn down whatever the test did."""

    def __init__(
        self, tmp: Path, kind: str, *, switch: str = "off", vehicle_args: tuple[str, ...] = (),
        cfg_extra: tuple[str, ...] = (),
    ) -> None:
        self.tmp, self.kind = tmp, kind
        self.switch_file = tmp / "switch"
        self.switch_file.write_text(switch + "\n")
        (tmp / "hover.yaml").write_text(MISSION)
        self.report = tmp / "vehicle-report.json"
        self.vehicle_events = tmp / "vehicle.jsonl"
        flow_port = free_udp_port()
        sw = ["--start-switch-file", str(self.switch_file), "--start-switch-channel", "7"]
        self.verr = open(tmp / "vehicle.stderr", "wb")  # noqa: SIM115 - closed in stop()
        if kind == "px4":
            port = free_udp_port()
            cmd = [sys.executable, "-m", "sim_backend.mavlink_vehicle", "--mavlink", f"udpout:127.0.0.1:{port}",
                   "--flow", f"udpout:127.0.0.1:{flow_port}", "--event-log", str(self.vehicle_events), *sw,
                   *vehicle_args]
            self.vehicle = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=self.verr)
            backend = f"px4:udpin://127.0.0.1:{port}"
        else:
            cmd = [sys.executable, "-m", "sim_backend.asctec_vehicle", "--flow", f"udpout:127.0.0.1:{flow_port}",
                   "--report", str(self.report), *sw]
            self.vehicle = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=self.verr)
            assert self.vehicle.stdout is not None
            pty = self.vehicle.stdout.readline().decode().strip()
            assert pty.startswith("/dev/"), pty
            backend = f"asctec:{pty}"
        # a socket directory others may enter: the socket's own mode and the peer check decide
        self.sock_dir = tempfile.mkdtemp(prefix="fs-sock-")
        os.chmod(self.sock_dir, 0o755)
        self.sock = os.path.join(self.sock_dir, "fs.sock")
        self.logs = tmp / "logs"
        cfg = "\n".join([
            "[vehicle]", f'backend = "{backend}"',
            "[flow]", f'source = "udpin:127.0.0.1:{flow_port}"', "system_id = 81", "component_id = 50",
            "[logs]", f'dir = "{self.logs}"',
            "[missions]", f'dir = "{tmp}"',
            "[socket]", f'path = "{self.sock}"', 'group = "root"',
            "[start_switch]", "channel = 7", "threshold = 0.75", "hold_s = 0.3", 'mission = "hover.yaml"',
            *cfg_extra,
        ])
        self.cfg = tmp / "flightstack.toml"
        self.cfg.write_text(cfg + "\n")
        self.derr = open(tmp / "daemon.stderr", "w+")  # noqa: SIM115 - closed in stop()
        self.daemon = subprocess.Popen([sys.executable, "-m", "flightstack.cli", "standby", str(self.cfg)],
                                       cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=self.derr)
        deadline = time.monotonic() + 30.0
        while not os.path.exists(self.sock):
            assert self.daemon.poll() is None, self.stderr()
            assert time.monotonic() < deadline, "daemon socket never appeared"
            time.sleep(0.05)

    # ------------------------------------------------------------------ helpers
    def stderr(self) -> str:
        self.derr.flush()
        return Path(self.derr.name).read_text()[-3000:]

    def ask(self, cmd: str, **kw: Any) -> dict[str, Any]:
        return request({"cmd": cmd, **kw}, self.sock)

    def wait_state(self, pred: Any, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            st = self.ask("status")
            if pred(st):
                return st
            time.sleep(0.1)
        raise AssertionError(f"state never reached; last {st}; daemon stderr {self.stderr()}")

    def set_switch(self, on: bool) -> None:
        self.switch_file.write_text("on\n" if on else "off\n")

    def wait_airborne(self, log: str, timeout_s: float = 30.0) -> None:
        """Until the flight's own events say it is airborne and in its mission."""
        deadline = time.monotonic() + timeout_s
        ev = Path(log + ".events.csv")
        while time.monotonic() < deadline:
            text = ev.read_text() if ev.exists() else ""
            if "takeoff_confirmed" in text:
                return
            time.sleep(0.1)
        raise AssertionError(f"never airborne: {ev.read_text() if ev.exists() else 'no events'}")

    def vehicle_armed_ever(self) -> bool:
        """The vehicle's own record (read after it stopped for the AscTec report)."""
        if self.kind == "px4":
            for line in self.vehicle_events.read_text().splitlines():
                e = json.loads(line)
                if e.get("event") == "armed" or e.get("armed") is True:
                    return True
            return False
        rep = json.loads(self.report.read_text())
        return bool(rep["motors_first_on_mono_s"] is not None or rep["motor_toggles"])

    def stop_vehicle(self) -> None:
        if self.vehicle.poll() is None:
            self.vehicle.send_signal(signal.SIGINT)
            try:
                self.vehicle.wait(10.0)
            except subprocess.TimeoutExpired:
                self.vehicle.kill()
                self.vehicle.wait(5.0)

    def stop(self) -> int | None:
        rc = None
        try:
            if self.daemon.poll() is None:
                self.daemon.send_signal(signal.SIGINT)
            rc = self.daemon.wait(60.0)
        except subprocess.TimeoutExpired:
            self.daemon.kill()
            self.daemon.wait(5.0)
        finally:
            self.stop_vehicle()
            self.derr.close()
            self.verr.close()
            import shutil

            shutil.rmtree(self.sock_dir, ignore_errors=True)
        return rc


def _events(log: str) -> str:
    return Path(log + ".events.csv").read_text()


def _refused_outside_group(sock: str) -> dict[str, Any]:
    code = f"import socket;s=socket.socket(socket.AF_UNIX);s.connect({sock!r});print(s.recv(999).decode())"
    out = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-c",
                          code], capture_output=True, text=True, timeout=20)
    assert out.returncode != 0 and "Permission denied" in out.stderr, out  # the socket's mode 0660
    os.chmod(sock, 0o666)  # past the file mode, the peer-credential check still refuses
    try:
        out = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable,
                              "-c", code], capture_output=True, text=True, timeout=20)
    finally:
        os.chmod(sock, 0o660)
    assert out.stdout.strip(), out.stderr
    return dict(json.loads(out.stdout))


@pytest.mark.parametrize("kind", KINDS)
def test_switch_starts_the_mission_and_moved_low_lands_it(tmp_path: Path, kind: str) -> None:
    rig = Rig(tmp_path, kind, switch="on")  # left high at boot
    try:
        rig.wait_state(lambda s: s["state"] == "ready", 30.0)
        time.sleep(float(os.environ.get("FLIGHTSTACK_NO_TRIGGER_S", "3")))
        st = rig.ask("status")
        assert st["flights"] == 0 and st["current"] is None and st["state"] == "ready", st
        rig.set_switch(False)
        time.sleep(0.5)  # seen low
        rig.set_switch(True)
        st = rig.wait_state(lambda s: s["state"] == "flying" and s["current"], 15.0)
        assert st["current"]["source"] == "switch"
        log = st["current"]["log"]
        second = rig.ask("submit", name="hover.yaml", mission=MISSION)
        assert not second["ok"] and "one flight at a time" in second["error"], second
        if os.getuid() == 0:
            ans = _refused_outside_group(rig.sock)
            assert ans["ok"] is False and "not in group" in ans["error"], ans
        rig.wait_airborne(log)
        time.sleep(0.5)
        rig.set_switch(False)
        st = rig.wait_state(lambda s: s["flights"] == 1 and s["state"] != "flying", 60.0)
        ev = _events(log)
        assert "OPERATOR_LAND start switch moved low" in ev, ev
        assert "->disarmed" in ev, ev
        meta = json.loads(Path(log + ".meta.json").read_text())
        assert meta["started_by"] == "switch" and meta["log"]["last_t_s"] < 30.0, meta
        res = st["last_result"]
        assert res["source"] == "switch" and "landed" in res["message"], res
        assert rig.daemon.poll() is None  # back in standby, not gone
    finally:
        rc = rig.stop()
    assert rc == 0, rig.stderr()


@pytest.mark.parametrize("kind", KINDS)
def test_sigint_during_a_flight_lands_before_the_daemon_exits(tmp_path: Path, kind: str) -> None:
    rig = Rig(tmp_path, kind)
    try:
        rig.wait_state(lambda s: s["state"] == "ready", 30.0)
        assert rig.ask("submit", name="hover.yaml", mission=MISSION)["ok"]
        st = rig.wait_state(lambda s: s["state"] == "flying" and s["current"], 15.0)
        log = st["current"]["log"]
        rig.wait_airborne(log)
        rig.daemon.send_signal(signal.SIGINT)
        rc = rig.daemon.wait(60.0)
    finally:
        rig.stop()
    assert rc == 0, rig.stderr()
    ev = _events(log)
    assert "stop signal: landing, then exit" in ev and "->disarmed" in ev, ev
    meta = json.loads(Path(log + ".meta.json").read_text())
    assert meta["exit_code"] is not None and meta["log"]["last_t_s"] < 30.0, meta


@pytest.mark.long
@pytest.mark.parametrize("kind", KINDS)
def test_no_trigger_no_arm_for_60_s(tmp_path: Path, kind: str) -> None:
    """Started with the switch high at boot and left alone for 60 s: no flight, and the vehicle's
    own record shows it never armed (PX4: no arming event; AscTec: the motors never started)."""
    rig = Rig(tmp_path, kind, switch="on")
    try:
        rig.wait_state(lambda s: s["state"] == "ready", 30.0)
        t_end = time.monotonic() + 60.0
        while time.monotonic() < t_end:
            st = rig.ask("status")
            assert st["flights"] == 0 and st["current"] is None and st["state"] != "flying", st
            time.sleep(1.0)
        assert not rig.logs.exists() or not any(rig.logs.iterdir())
    finally:
        rc = rig.stop()
    assert rc == 0, rig.stderr()
    assert not rig.vehicle_armed_ever()


def test_no_trigger_no_arm_short(tmp_path: Path) -> None:
    """The short version for make test, against the simulated PX4 vehicle's own record."""
    rig = Rig(tmp_path, "px4", switch="on")
    try:
        rig.wait_state(lambda s: s["state"] == "ready", 30.0)
        time.sleep(3.0)
        st = rig.ask("status")
        assert st["flights"] == 0 and st["current"] is None, st
    finally:
        rc = rig.stop()
    assert rc == 0, rig.stderr()
    assert not rig.vehicle_armed_ever()


def test_signing_key_from_the_config_reaches_the_px4_link(tmp_path: Path) -> None:
    """A vehicle that signs and accepts only signed frames (PX4 with signing on): the daemon with
    the right ``[signing] key_file`` connects and is ready; with another key it never is."""
    key = bytes(range(32))
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(key.hex() + "\n")
    os.chmod(key_file, 0o600)
    for name, daemon_key, ready in (("right", key, True), ("wrong", bytes(32), False)):
        d = tmp_path / name
        d.mkdir()
        kf = d / "mavlink.key"
        kf.write_text(daemon_key.hex() + "\n")
        os.chmod(kf, 0o600)
        rig = Rig(d, "px4", vehicle_args=("--signing-key", key.hex()), cfg_extra=("[signing]", f'key_file = "{kf}"'))
        try:
            if ready:
                st = rig.wait_state(lambda s: s["state"] == "ready", 30.0)
                assert st["checks_failed"] == [], st
            else:
                time.sleep(8.0)
                st = rig.ask("status")
                assert st["state"] != "ready" and st["checks_failed"], st
                assert not rig.ask("submit", name="hover.yaml", mission=MISSION)["ok"]
        finally:
            assert rig.stop() == 0, rig.stderr()
