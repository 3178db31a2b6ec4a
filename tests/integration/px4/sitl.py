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
STARTED_TEXT = "Startup script returned successfully"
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
    for i in range(1, 200):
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
    _env: dict[str, str] = field(default_factory=dict)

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
        self._env = env
        self._launch(timeout_s)
        for name, value in self.params.items():
            self.param_set(name, value)
        if REBOOT_PARAMS & set(self.params):
            # EKF2 reads these at its start only: save them and boot again on the same ports
            self.shell("param", "save")
            self.stop()
            self._launch(timeout_s)

    def _launch(self, timeout_s: float) -> None:
        build = self.root / "build/px4_sitl_default"
        self.out_path = self.workdir / "px4.out"
        with open(self.out_path, "wb") as out:
            self.proc = subprocess.Popen(
                [str(build / "bin/px4"), "-d", "-i", str(self.instance), "-w", str(self.workdir), str(build / "etc")],
                cwd=self.workdir,
                env=self._env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"PX4 exited with {self.proc.returncode}: {self.output()[-2000:]}")
            out = self.output()
            if READY_TEXT in out:
                break
            # without GNSS (EKF2_GPS_CTRL 0) PX4 never reports ready for take-off in its boot mode
            # (HOLD needs a position); OFFBOARD needs none: ready once started and settled
            if not self.params.get("EKF2_GPS_CTRL", 7) and STARTED_TEXT in out:
                time.sleep(8.0)
                break
            time.sleep(0.2)
        else:
            self.stop()
            raise RuntimeError(f"PX4 not ready within {timeout_s:.0f} s: {self.output()[-2000:]}")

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
        for left in (f"/tmp/px4-sock-{self.instance}", f"/tmp/px4_lock-{self.instance}"):
            Path(left).unlink(missing_ok=True)  # this instance's own, left behind by a signal


#: parameters PX4 applies only at boot (EKF2's height reference and aiding sources)
REBOOT_PARAMS = frozenset({"EKF2_HGT_REF", "EKF2_GPS_CTRL", "EKF2_RNG_CTRL", "EKF2_BARO_CTRL"})
FLOAT_PARAMS = frozenset({"COM_OF_LOSS_T", "MPC_THR_HOVER", "EKF2_ANGERR_INIT", "MPC_LAND_SPEED", "EKF2_GND_EFF_DZ"})


@dataclass
class TruthSample:
    mono_s: float
    n_m: float
    e_m: float
    d_m: float
    yaw_rad: float
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # body -> NED (w, x, y, z)


class SihTruth:
    """HIL_STATE_QUATERNION from SIH, as local NED metres about the first sample (a thread)."""

    def __init__(self, port: int) -> None:
        self.conn = open_mavlink(f"udpin:127.0.0.1:{port}", source_system=246, source_component=198)
        self.samples: list[TruthSample] = []
        self._ref: tuple[float, float, float] | None = None
        self._arrivals: list[float] = []
        self._last_stamp: float | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="sih-truth", daemon=True)
        self._t.start()

    def _stamp(self, arrival_s: float) -> float:
        """The sample's time: the lower envelope of arrival times at PX4's own sending rate.

        PX4 streams HIL_STATE_QUATERNION at a fixed rate of its own clock but leaves its time 0.
        Stamping on arrival alone would put samples that this thread read late in one burst at
        one instant, and anything differentiating the truth (the flow sender) would see a
        velocity spike; so each sample is stamped no later than one measured period after the
        previous one (and no earlier than its arrival would allow).
        """
        arr = self._arrivals
        arr.append(arrival_s)
        if len(arr) > 400:
            del arr[:200]
        prev = self._last_stamp
        if prev is None:
            stamp = arrival_s
        else:
            n = min(len(arr) - 1, 200)
            period = (arr[-1] - arr[-1 - n]) / n if n >= 50 else 0.01
            # 10 % faster than the rate, so stamps that fell behind after a burst catch up in ~0.5 s
            stamp = max(min(arrival_s, prev + 1.1 * period), prev + 0.2 * period)
        self._last_stamp = stamp
        return stamp

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_msg()
            if msg is None:
                time.sleep(0.002)
                continue
            if msg.get_type() != "HIL_STATE_QUATERNION":
                continue
            stamp = self._stamp(time.monotonic())
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            if self._ref is None:
                self._ref = (lat, lon, alt)
            la0, lo0, al0 = self._ref
            n = math.radians(lat - la0) * EARTH_R_M
            e = math.radians(lon - lo0) * EARTH_R_M * math.cos(math.radians(la0))
            w, x, y, z = (float(v) for v in msg.attitude_quaternion)
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            self.samples.append(TruthSample(stamp, n, e, -(alt - al0), yaw, (w, x, y, z)))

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


def _cell(v: str | None) -> Any:
    if v in ("", None):
        return v
    try:
        return float(v)
    except ValueError:
        return v  # mode, phase


def read_log(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="") as f:
        return [{k: _cell(v) for k, v in row.items()} for row in csv.DictReader(f)]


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


# ---------------------------------------------------------------------------------------------
# A PX4FLOW made from SIH's truth (test equipment: SIH simulates no optical flow)


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qnorm(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(v * v for v in q)) or 1.0
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _qlerp(a: tuple[float, ...], b: tuple[float, ...], f: float) -> tuple[float, float, float, float]:
    if sum(x * y for x, y in zip(a, b, strict=True)) < 0.0:
        b = tuple(-v for v in b)
    return _qnorm(tuple(x + (y - x) * f for x, y in zip(a, b, strict=True)))


def _ned_to_body(q: tuple[float, ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """v (NED) in the body frame of attitude q (body -> NED): q* v q."""
    w, x, y, z = q
    qc = (w, -x, -y, -z)
    r = _qmul(_qmul(qc, (0.0, *v)), q)
    return r[1], r[2], r[3]


def _rotvec(q: tuple[float, ...]) -> tuple[float, float, float]:
    w, x, y, z = q if q[0] >= 0.0 else tuple(-v for v in q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    ang = 2.0 * math.atan2(s, w)
    return ang * x / s, ang * y / s, ang * z / s


@dataclass
class FlowCoverage:
    """What the sender did (for the test's figures)."""

    flow_sent: int = 0
    range_sent: int = 0
    integration_time_sum_s: float = 0.0
    spacing_sum_s: float = 0.0


class TruthFlowSender:
    """OPTICAL_FLOW_RAD + DISTANCE_SENSOR from SIH truth, sent to the stack's ``--flow`` port.

    A thread wakes at ``rate_hz`` (wall clock) and, as a PX4FLOW does, sends the flow integrated
    since its previous message: ``integration_time_us`` is the time since that message (a real
    PX4FLOW integrates every frame between two messages, ``flow.c``/``main.c``), the integrated
    angles are the truth's rotation and the body-frame ground displacement over that interval,
    ``integrated_x = gyro_x - dy_body / d``, ``integrated_y = gyro_y + dx_body / d`` with ``d`` the
    distance along the camera axis (the sign conventions of ``sim_backend/sensors.py``). Truth is
    taken ``delay_s`` behind the wall clock, interpolated between SIH samples, so every interval
    lies between two known samples; the sample times are that delayed time. Noise as the
    in-process simulator's defaults (flow rate noise 0.06 rad/s x (1 + 0.3 d) per sample, sonar
    6 mm), seeded; sonar 10 Hz reading 0.25 m below its 0.3 m minimum as the simulator's does.

    The sonar reading reaches the stack as the float ``distance`` of OPTICAL_FLOW_RAD (with
    ``time_delta_distance_us``), as the PX4FLOW firmware also sends it. ``distance_sensor=True``
    adds DISTANCE_SENSOR, whose whole centimetres then win: in a steady hover a 6 mm-noise sonar
    repeats one centimetre value four times within seconds, which the runtime's stuck-sonar rule
    (four identical readings) takes for a stuck sensor (seen on the SITL, Case IV at 6.6 s).

    ``coverage`` < 1 makes a faulty source whose integration time and angles cover only that
    fraction of the interval (the hypothesis of issue 15 item 7), for the estimator's test.
    """

    def __init__(self, truth: SihTruth, port: int, *, rate_hz: float = 100.0, delay_s: float = 0.02,
                 coverage: float = 1.0, seed: int = 0, noise: bool = True,
                 distance_sensor: bool = False) -> None:
        import random

        self.truth = truth
        self.rate_hz = rate_hz
        self.delay_s = delay_s
        self.coverage = coverage
        self.noise = noise
        self.distance_sensor = distance_sensor
        self.rng = random.Random(seed)
        self.stats = FlowCoverage()
        self.port = port
        self.conn = open_mavlink(f"udpout:127.0.0.1:{port}", source_system=81, source_component=50)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="truth-flow", daemon=True)
        self._t.start()

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.conn.close()

    def _state(self, t: float) -> tuple[float, float, float, tuple[float, float, float, float]] | None:
        s = self.truth.samples
        if len(s) < 2 or t > s[-1].mono_s or t < s[0].mono_s:
            return None
        lo, hi = 0, len(s) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if s[mid].mono_s <= t:
                lo = mid
            else:
                hi = mid
        a, b = s[lo], s[hi]
        span = b.mono_s - a.mono_s
        f = 0.0 if span <= 0.0 else min(max((t - a.mono_s) / span, 0.0), 1.0)
        return (a.n_m + (b.n_m - a.n_m) * f, a.e_m + (b.e_m - a.e_m) * f, a.d_m + (b.d_m - a.d_m) * f,
                _qlerp(a.q, b.q, f))

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        prev: tuple[float, tuple[float, float, float, tuple[float, float, float, float]]] | None = None
        ground_d: float | None = None
        sonar_m = -1.0
        next_sonar = 0.0
        next_hb = 0.0
        t_next = time.monotonic()
        mav = self.conn.mav
        while not self._stop.is_set():
            t_next += period
            pause = t_next - time.monotonic()
            if pause > 0.0:
                time.sleep(pause)
            else:
                t_next = time.monotonic()
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                mav.heartbeat_send(0, 8, 0, 0, 4)  # MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID
            t = now - self.delay_s
            st = self._state(t)
            if st is None:
                continue
            n, e, d, q = st
            if ground_d is None:
                ground_d = self.truth.samples[0].d_m
            r33 = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
            h = max(ground_d - d, 0.0)
            dist = h / r33 if r33 > 0.2 else 10.0
            if t >= next_sonar:
                next_sonar = t + 0.1
                reading = dist + (self.rng.gauss(0.0, 0.006) if self.noise else 0.0)
                sonar_m = reading if reading >= 0.3 else 0.25
                if self.distance_sensor:
                    mav.distance_sensor_send(int(t * 1000) & 0xFFFFFFFF, 30, 500, int(round(sonar_m * 100)),
                                             1, 0, 25, 255)  # ultrasound, downward (PITCH_270)
                self.stats.range_sent += 1
            if prev is None:
                prev = (t, (n, e, d, q))
                continue
            t0, (n0, e0, d0, q0) = prev
            prev = (t, (n, e, d, q))
            spacing = t - t0
            q_mid = _qlerp(q0, q, 0.5)
            dxb, dyb, _ = _ned_to_body(q_mid, (n - n0, e - e0, d - d0))
            gx, gy, gz = _rotvec(_qmul((q0[0], -q0[1], -q0[2], -q0[3]), q))
            dd = max(dist, 0.05)
            ix, iy = gx - dyb / dd, gy + dxb / dd
            if self.noise:
                sig = 0.06 * (1.0 + 0.3 * dd) * spacing
                ix += self.rng.gauss(0.0, sig)
                iy += self.rng.gauss(0.0, sig)
            c = self.coverage
            mav.optical_flow_rad_send(
                int(t * 1e6), 0, int(round(spacing * c * 1e6)), ix * c, iy * c, gx * c, gy * c, gz * c,
                2500, 255, int((t - (next_sonar - 0.1)) * 1e6), sonar_m,
            )
            self.stats.flow_sent += 1
            self.stats.integration_time_sum_s += spacing * c
            self.stats.spacing_sum_s += spacing
