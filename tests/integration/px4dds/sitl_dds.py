"""Harness for flying the stack against PX4 v1.15 SITL over uXRCE-DDS (SIH quadrotor, no Gazebo).

``PX4DDS_SITL_DIR`` names a directory holding ``PX4-Autopilot`` (built as
``build/px4_sitl_dds`` with the DDS client) and ``Micro-XRCE-DDS-Agent/build/MicroXRCEAgent``
(docs/px4-dds.md says how to build both). ``PX4DDS_PX4_BIN`` may name another px4 binary of the
same tree (a build variant: angular velocity exported, faster out-topic poll). Every
:class:`Px4DdsSitl` runs its own agent on a free UDP port, its own PX4 instance (so its own DDS
namespace ``px4_<instance>``) on a DDS domain of its own and MAVLink ports of its own (the
build's ``px4-rc.mavlink`` reads them from the environment, as for the MAVSDK SITL tests).

The SIH vehicle is set to the mission vehicle's published figures (the hummingbird profile:
mass, inertia, rotor thrust and drag moment, arm) so that the in-process simulator and SIH fly
comparable airframes; see :data:`HUMMINGBIRD_SIH`.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "px4"))

from sitl import FLOAT_PARAMS, READY_TEXT, _free_instance, _free_udp_block  # noqa: E402

ENV_DIR = "PX4DDS_SITL_DIR"
ENV_BIN = "PX4DDS_PX4_BIN"
_KF = 8.54858e-06  # hummingbird rotor thrust coefficient (sim_backend/config.py)
_TMAX = _KF * 838.0**2
#: SIH set to the hummingbird profile; PX4's X layout puts the 0.17 m arms at 45 deg
HUMMINGBIRD_SIH: dict[str, float] = {
    "SIH_MASS": 0.675,
    "SIH_IXX": 0.007,
    "SIH_IYY": 0.007,
    "SIH_IZZ": 0.012,
    "SIH_T_MAX": _TMAX,
    "SIH_Q_MAX": 0.016 * _TMAX,
    "SIH_L_ROLL": 0.17 * math.sqrt(0.5),
    "SIH_L_PITCH": 0.17 * math.sqrt(0.5),
    "SIH_T_TAU": 0.02,
    "MPC_THR_HOVER": 0.675 * 9.80665 / (4 * _TMAX),
}
# PX4's own rate loop flies every fallback (LAND, DESCEND): its gains are per normalised torque, and
# the hummingbird turns a unit of it into 2.6x (roll, pitch) and 2.4x (yaw) the angular
# acceleration of the default SIH quad, so PX4's defaults are scaled by 1/2.6 and 1/2.4 (with
# the defaults it oscillated and flipped the vehicle on its landing)
_RP, _YW = 1 / 2.6, 1 / 2.4
HUMMINGBIRD_SIH.update({
    "MC_ROLLRATE_P": 0.15 * _RP, "MC_ROLLRATE_I": 0.2 * _RP, "MC_ROLLRATE_D": 0.003 * _RP,
    "MC_PITCHRATE_P": 0.15 * _RP, "MC_PITCHRATE_I": 0.2 * _RP, "MC_PITCHRATE_D": 0.003 * _RP,
    "MC_YAWRATE_P": 0.2 * _YW, "MC_YAWRATE_I": 0.1 * _YW,
})
#: what docs/px4-dds.md recommends on top of stock for the px4dds backend
DOC_PARAMS: dict[str, float] = {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4, "EKF2_ANGERR_INIT": 0.01}
DDS_FLOAT = FLOAT_PARAMS | {k for k in HUMMINGBIRD_SIH} | {"COM_OF_LOSS_T"}


def sitl_root() -> Path | None:
    d = os.environ.get(ENV_DIR)
    if not d:
        return None
    p = Path(d)
    ok = (p / "PX4-Autopilot/build/px4_sitl_dds/bin/px4").exists() and (
        p / "Micro-XRCE-DDS-Agent/build/MicroXRCEAgent"
    ).exists()
    return p if ok else None


def _killpg(p: subprocess.Popen[bytes] | None) -> None:
    if p is None or p.poll() is not None:
        return
    os.killpg(p.pid, signal.SIGTERM)  # our own session: that process and nothing else
    try:
        p.wait(10.0)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(5.0)


@dataclass
class Px4DdsSitl:
    root: Path
    workdir: Path
    params: dict[str, float] = field(default_factory=dict)
    px4_bin: Path | None = None
    domain: int = 0
    instance: int = 0
    offboard_port: int = 0
    truth_port: int = 0
    agent_port: int = 0
    proc: subprocess.Popen[bytes] | None = None
    agent: subprocess.Popen[bytes] | None = None

    @property
    def build(self) -> Path:
        return self.root / "PX4-Autopilot/build/px4_sitl_dds"

    @property
    def namespace(self) -> str:
        return f"px4_{self.instance}"

    def backend_uri(self, position: str = "companion", **opts: str) -> str:
        q = f"domain={self.domain}&namespace={self.namespace}"
        if position != "companion":
            q += f"&position={position}"
        for k, v in opts.items():
            q += f"&{k}={v}"
        return f"px4dds:udpin://127.0.0.1:{self.offboard_port}?{q}"

    def start(self, timeout_s: float = 120.0, param_cache: Path | None = None) -> None:
        """``param_cache``: a parameters.bson saved by an earlier start with the same ``params``
        (PX4 boots in ~4 s instead of ~37 s with EKF2_ANGERR_INIT saved); written after the start
        when it does not exist."""
        self.workdir.mkdir(parents=True, exist_ok=True)
        if param_cache is not None and param_cache.exists():
            (self.workdir / "parameters.bson").write_bytes(param_cache.read_bytes())
        self.instance = _free_instance()
        ports = _free_udp_block(11)
        self.offboard_port, self.truth_port, self.agent_port = ports[0], ports[1], ports[9]
        # a domain of our own: PX4 sets UXRCE_DDS_DOM_ID from ROS_DOMAIN_ID (rcS)
        self.domain = self.domain or 150 + (os.getpid() + self.instance) % 80
        agent = self.root / "Micro-XRCE-DDS-Agent/build/MicroXRCEAgent"
        self._agent_out = open(self.workdir / "agent.out", "wb")  # noqa: SIM115
        self.agent = subprocess.Popen(
            [str(agent), "udp4", "-p", str(self.agent_port), "-v", "3"],
            stdin=subprocess.DEVNULL, stdout=self._agent_out, stderr=subprocess.STDOUT, start_new_session=True,
        )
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
            "PX4_UXRCE_DDS_PORT": str(self.agent_port),
            "ROS_DOMAIN_ID": str(self.domain),
        }
        px4 = self.px4_bin or Path(os.environ.get(ENV_BIN) or self.build / "bin/px4")
        self.out_path = self.workdir / "px4.out"
        with open(self.out_path, "wb") as out:
            self.proc = subprocess.Popen(
                [str(px4), "-d", "-i", str(self.instance), "-w", str(self.workdir), str(self.build / "etc")],
                cwd=self.workdir, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self.stop()
                raise RuntimeError(f"PX4 exited with {self.proc.returncode}: {self.output()[-2000:]}")
            if READY_TEXT in self.output():
                break
            time.sleep(0.2)
        else:
            self.stop()
            raise RuntimeError(f"PX4 not ready within {timeout_s:.0f} s: {self.output()[-2000:]}")
        for name, value in self.params.items():
            self.param_set(name, value)
        if param_cache is not None and not param_cache.exists() and (self.workdir / "parameters.bson").exists():
            time.sleep(0.5)  # PX4 saves on a param set, from its own work queue
            param_cache.write_bytes((self.workdir / "parameters.bson").read_bytes())

    def output(self) -> str:
        return self.out_path.read_text(errors="replace") if self.out_path.exists() else ""

    def shell(self, *args: str, timeout_s: float = 10.0) -> str:
        r = subprocess.run(
            [str(self.build / f"bin/px4-{args[0]}"), "--instance", str(self.instance), *args[1:]],
            cwd=self.workdir, capture_output=True, text=True, timeout=timeout_s,
        )
        return r.stdout + r.stderr

    def param_set(self, name: str, value: float) -> None:
        v = str(int(value)) if float(value).is_integer() and name not in DDS_FLOAT else repr(float(value))
        self.shell("param", "set", name, v)

    def stop(self) -> None:
        _killpg(self.proc)
        _killpg(self.agent)
        f = getattr(self, "_agent_out", None)
        if f is not None:
            f.close()
