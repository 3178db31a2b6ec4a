"""Harness for flying the stack against a real PX4 v1.15 SITL (SIH quadrotor, no Gazebo).

``PX4_SITL_DIR`` points at a PX4 build tree (the directory holding ``build/px4_sitl_default``);
docs/px4.md says how to build one. Each :class:`Px4Sitl` runs its own PX4 instance in a working
directory of its own, on UDP ports of its own (never PX4's defaults, so two runs on one machine
cannot mix: PX4 adopts whichever client last sent to its offboard port as its partner). The
ports reach PX4's startup script through environment variables, which the build's
``px4-rc.mavlink`` must read (docs/px4.md, "A real PX4 SITL").

:class:`SihTruth` listens to SIH's HIL_STATE_QUATERNION (PX4 v1.15 leaves its ``time_usec`` 0, so
samples are stamped on arrival with ``time.monotonic``) and turns it into local NED metres. It is
test equipment for the report only: nothing the stack decides reads it.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.px4_watchdog import open_mavlink

SITL_ENV = "PX4_SITL_DIR"
READY_TEXT = "Ready for takeoff"
EARTH_R_M = 6_378_137.0


def sitl_dir() -> Path | None:
    d = os.environ.get(SITL_ENV)
    if not d:
        return None
    p = Path(d)
    return p if (p / "build/px4_sitl_default/bin/px4").exists() else None


def _free_udp_block(n: int) -> list[int]:
    socks, ports = [], []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
            ports.append(int(s.getsockname()[1]))
    finally:
        for s in socks:
            s.close()
    return ports


def _free_instance() -> int:
    for i in range(1, 64):
        if not Path(f"/tmp/px4_lock-{i}").exists() and not Path(f"/tmp/px4-sock-{i}").exists():
            return i
    raise RuntimeError("no free PX4 instance number")


@dataclass
class Px4Sitl:
    """One PX4 SITL process (see the module docstring). ``offboard_port``: where PX4 sends its
    onboard/API link (the stack listens there: ``px4:udpin://127.0.0.1:PORT``)."""

    root: Path
    workdir: Path
    params: dict[str, float] = field(default_factory=dict)
    proc: subprocess.Popen[bytes] | None = None
    instance: int = 0
    offboard_port: int = 0
    truth_port: int = 0
    out_path: Path | None = None

    def start(self, timeout_s: float = 90.0) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.instance = _free_instance()
        ports = _free_udp_block(10)
        self.offboard_port, self.truth_port = ports[0], ports[1]
        env = {
            **os.environ,
            "PX4_SIM_MODEL": "sihsim_quadx",
            "PX4_SIMULATOR": "sihsim",
            "PX4_OFFBOARD_PORT_REMOTE": str(ports[0]),
            "PX4_OFFBOARD_PORT_LOCAL": str(ports[2]),
            "PX4_SIH_PORT_REMOTE": str(ports[1]),
            "PX4_SIH_PORT_LOCAL": str(ports[3]),
            "PX4_GCS_PORT_LOCAL": str(ports[4]),
            "PX4_PAYLOAD_PORT_LOCAL": str(ports[5]),
            "PX4_PAYLOAD_PORT_REMOTE": str(ports[6]),
            "PX4_GIMBAL_PORT_LOCAL": str(ports[7]),
            "PX4_GIMBAL_PORT_REMOTE": str(ports[8]),
            "PX4_SIH_TRUTH_RATE": "100",
        }
        build = self.root / "build/px4_sitl_default"
        self.out_path = self.workdir / "px4.out"
        with open(self.out_path, "wb") as out:
            self.proc = subprocess.Popen(
                [str(build / "bin/px4"), "-d", "-i", str(self.instance), "-w", str(self.workdir), str(build / "etc")],
                cwd=self.workdir,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"PX4 exited with {self.proc.returncode}: {self.output()[-2000:]}")
            if READY_TEXT in self.output():
                break
            time.sleep(0.2)
        else:
            self.stop()
            raise RuntimeError(f"PX4 not ready within {timeout_s:.0f} s: {self.output()[-2000:]}")
        for name, value in self.params.items():
            self.param_set(name, value)

    def output(self) -> str:
        return self.out_path.read_text(errors="replace") if self.out_path and self.out_path.exists() else ""

    def shell(self, *args: str, timeout_s: float = 10.0) -> str:
        """A PX4 shell command on this instance (``param set X 1``, ``commander status``)."""
        build = self.root / "build/px4_sitl_default/bin"
        r = subprocess.run(
            [str(build / f"px4-{args[0]}"), "--instance", str(self.instance), *args[1:]],
            cwd=self.workdir,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
        return r.stdout + r.stderr

    def param_set(self, name: str, value: float) -> None:
        v = str(int(value)) if float(value).is_integer() and name not in FLOAT_PARAMS else repr(float(value))
        self.shell("param", "set", name, v)

    def stop(self) -> None:
        p = self.proc
        if p is None or p.poll() is not None:
            return
        os.killpg(p.pid, signal.SIGTERM)  # our own session: PX4 and nothing else
        try:
            p.wait(10.0)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5.0)


FLOAT_PARAMS = frozenset({"COM_OF_LOSS_T", "MPC_THR_HOVER", "EKF2_ANGERR_INIT", "MPC_LAND_SPEED"})


@dataclass
class TruthSample:
    mono_s: float
    n_m: float
    e_m: float
    d_m: float
    yaw_rad: float


class SihTruth:
    """HIL_STATE_QUATERNION from SIH, as local NED metres about the first sample (a thread)."""

    def __init__(self, port: int) -> None:
        self.conn = open_mavlink(f"udpin:127.0.0.1:{port}", source_system=246, source_component=198)
        self.samples: list[TruthSample] = []
        self._ref: tuple[float, float, float] | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="sih-truth", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_msg()
            if msg is None:
                time.sleep(0.002)
                continue
            if msg.get_type() != "HIL_STATE_QUATERNION":
                continue
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            if self._ref is None:
                self._ref = (lat, lon, alt)
            la0, lo0, al0 = self._ref
            n = math.radians(lat - la0) * EARTH_R_M
            e = math.radians(lon - lo0) * EARTH_R_M * math.cos(math.radians(la0))
            w, x, y, z = (float(v) for v in msg.attitude_quaternion)
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            self.samples.append(TruthSample(time.monotonic(), n, e, -(alt - al0), yaw))

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.conn.close()

    def at(self, mono_s: float) -> TruthSample | None:
        s = self.samples
        lo, hi = 0, len(s) - 1
        if hi < 0 or mono_s < s[0].mono_s or mono_s > s[-1].mono_s:
            return None
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if s[mid].mono_s <= mono_s:
                lo = mid
            else:
                hi = mid
        return s[lo]


def read_log(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="") as f:
        return [
            {k: (float(v) if v not in ("", None) and k != "mode" else v) for k, v in row.items()}
            for row in csv.DictReader(f)
        ]


def truth_rmse(
    rows: list[dict[str, Any]], truth: SihTruth, t0_mono_s: float, window: tuple[float, float]
) -> dict[str, float]:
    """Truth vs reference RMSE over a mission-time window, in the stack's frame at take-off.

    The log's mission time is mapped onto ``time.monotonic`` by ``t0_mono_s`` refined by the
    shift (+-2 s) that best lines the logged estimate's height up with SIH's (the take-off climb
    is the sharp feature). The truth is taken relative to where it was at mission time 0, rotated
    by the heading difference between the stack's estimate and SIH at that time (PX4's EKF2 yaw is
    some degrees off SIH's; the mission frame is the vehicle's own, so the rotation is not an error
    of the tracking).
    """
    import numpy as np

    tt = np.array([s.mono_s for s in truth.samples])
    td = np.array([s.d_m for s in truth.samples])
    sel = [r for r in rows if r["t_s"] <= 20.0]
    rt = np.array([r["t_s"] for r in sel])
    rz = np.array([r["z_m"] for r in sel])
    best = (math.inf, 0.0)
    for shift in np.arange(-8.0, 8.0, 0.01):
        q = t0_mono_s + shift + rt
        ok = (q >= tt[0]) & (q <= tt[-1])
        if ok.sum() < 50:
            continue
        z = np.interp(q[ok], tt, td)
        z0 = np.interp(t0_mono_s + shift, tt, td)
        err = float(np.mean((z - z0 - rz[ok]) ** 2))
        if err < best[0]:
            best = (err, float(shift))
    t0 = t0_mono_s + best[1]
    s0 = truth.at(t0)
    r0 = min(rows, key=lambda r: abs(r["t_s"]))
    if s0 is None:
        raise AssertionError("no SIH truth at mission time 0")
    dyaw = r0["yaw_rad"] - s0.yaw_rad
    c, sn = math.cos(dyaw), math.sin(dyaw)
    acc = {"x": 0.0, "y": 0.0, "z": 0.0}
    n = 0
    for r in rows:
        if not window[0] <= r["t_s"] <= window[1] or r["mode"] not in ("mission", "takeoff", "hold", "land"):
            continue
        s = truth.at(t0 + r["t_s"])
        if s is None:
            continue
        dn, de = s.n_m - s0.n_m, s.e_m - s0.e_m
        x = c * dn + sn * de  # true offset expressed in the stack's (rotated) frame
        y = -sn * dn + c * de
        acc["x"] += (x - r["x_ref_m"]) ** 2
        acc["y"] += (y - r["y_ref_m"]) ** 2
        acc["z"] += (s.d_m - s0.d_m - r["z_ref_m"]) ** 2
        n += 1
    if n == 0:
        raise AssertionError("no rows in the window with truth")
    out = {k: math.sqrt(v / n) for k, v in acc.items()}
    out["yaw_offset_deg"] = math.degrees(dyaw)
    out["time_shift_s"] = best[1]
    out["rows"] = float(n)
    return out
