"""The stack against a real PX4 v1.15 SITL (SIH quadrotor): issue 15's "Must show".

Marked ``px4_sitl``: they run when ``PX4_SITL_DIR`` points at a PX4 build (docs/px4.md) and
skip with a clear message otherwise, so CI runs without one (``make test-px4-sitl`` runs them).
Each test starts its own PX4 instance on ports of its own, with stock parameters plus those
docs/px4.md names, and flies ``flightstack run`` as a user would (``rc: optional``: SITL has no
RC). Truth is SIH's own HIL_STATE_QUATERNION, for the figures only.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl import Px4Sitl, SihTruth, read_log, sitl_dir, truth_rmse  # noqa: E402

from drivers.px4_watchdog import open_mavlink  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
FLIGHTSTACK = str(Path(sys.executable).with_name("flightstack"))
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
#: the parameter set docs/px4.md recommends for flying the stack on PX4 v1.15 (on top of stock)
DOC_PARAMS: dict[str, float] = {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4, "EKF2_ANGERR_INIT": 0.01}

pytestmark = [
    pytest.mark.px4_sitl,
    pytest.mark.skipif(
        sitl_dir() is None,
        reason="PX4_SITL_DIR is not set to a PX4 v1.15 SITL build (docs/px4.md: 'A real PX4 SITL')",
    ),
]


@pytest.fixture
def px4(tmp_path: Path) -> Any:
    root = sitl_dir()
    assert root is not None
    sitl = Px4Sitl(root, tmp_path / "px4", params=dict(DOC_PARAMS))
    sitl.start()
    truth = SihTruth(sitl.truth_port)
    yield sitl, truth
    truth.close()
    sitl.stop()


def _run(tmp: Path, sitl: Px4Sitl, mission: str, *extra: str, timeout_s: float = 300.0) -> tuple[Any, Path, float]:
    log = tmp / "flight.csv"
    t0 = time.monotonic()
    r = subprocess.run(
        [FLIGHTSTACK, "run", mission, "--backend", f"px4:udpin://127.0.0.1:{sitl.offboard_port}?position=vehicle",
         "--rc", "optional", "--log", str(log), "--quiet", *extra],
        cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout_s,
    )
    return r, log, t0


@pytest.mark.parametrize(
    ("mission", "window"),
    [("missions/paper/case2_hover.yaml", (5.0, 62.0)), ("missions/paper/case4_circle.yaml", (10.0, 53.0)),
     ("missions/default.yaml", (5.0, 30.0))],
)
def test_mission_on_sitl_with_position_vehicle(px4: Any, tmp_path: Path, mission: str, window: tuple[float, float]) -> None:
    sitl, truth = px4
    r, log, t0 = _run(tmp_path, sitl, mission)
    events = Path(str(log) + ".events.csv").read_text()
    rows = read_log(log)
    got = truth_rmse(rows, truth, t0 + 3.0, window)
    print(f"{mission}: exit {r.returncode}; truth RMSE {json.dumps(got)}\n{r.stdout}")
    assert "px4_vehicle_armed" in events and "px4_vehicle_disarmed" in events
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]


def test_sigkill_of_the_stack_in_flight_lands_and_disarms(px4: Any, tmp_path: Path) -> None:
    sitl, truth = px4
    log = tmp_path / "kill.csv"
    proc = subprocess.Popen(
        [FLIGHTSTACK, "run", "missions/paper/case2_hover.yaml", "--backend",
         f"px4:udpin://127.0.0.1:{sitl.offboard_port}?position=vehicle", "--rc", "optional", "--log", str(log),
         "--quiet"], cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # in the mission phase at 1 m
        if log.with_name(log.name + ".events.csv").exists() and "takeoff_done" in log.with_name(
            log.name + ".events.csv").read_text():
            break
        time.sleep(0.2)
    time.sleep(5.0)
    z_kill = truth.samples[-1].d_m
    proc.send_signal(signal.SIGKILL)
    proc.wait(5.0)
    t_kill = time.monotonic()
    # listen where the stack listened: PX4 keeps sending its onboard link there
    conn = open_mavlink(f"udpin:127.0.0.1:{sitl.offboard_port}", source_system=247, source_component=199)
    modes: list[tuple[float, str, bool]] = []
    landed_t = disarmed_t = None
    from drivers.px4_params import mode_name

    while time.monotonic() - t_kill < 60.0 and disarmed_t is None:
        m = conn.recv_msg()
        if m is None:
            time.sleep(0.005)
            continue
        now = time.monotonic() - t_kill
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            name, armed = mode_name(int(m.custom_mode)), bool(m.base_mode & 128)
            if not modes or modes[-1][1:] != (name, armed):
                modes.append((now, name, armed))
            if not armed:
                disarmed_t = now
        elif m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == 1 and landed_t is None:
            landed_t = now
    conn.close()
    after = [s for s in truth.samples if s.mono_s >= t_kill]
    z_min = min(s.d_m for s in after) - truth.samples[0].d_m
    print(f"SIGKILL at z {z_kill - truth.samples[0].d_m:.2f} m; modes {modes}; landed {landed_t}; "
          f"disarmed {disarmed_t}; highest after kill {-z_min:.2f} m")
    assert disarmed_t is not None and landed_t is not None
    assert -z_min < 1.5  # never climbed away
