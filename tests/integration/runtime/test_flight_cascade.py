"""The flight flies ``Cascade`` (issue 17): its attitude loop gets the position step's reference
rates when the mission asks for ``feedforward: full`` (issue 18), and exact zeros otherwise (so
``physical``/``paper`` flights stay bit-identical to before)."""

from __future__ import annotations

from pathlib import Path

import flightstack.runtime.app as app
from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

ROOT = Path(__file__).resolve().parents[3]
EIGHT = ROOT / "missions" / "examples" / "figure_eight.yaml"


def _rates_flown(tmp: Path, feedforward: str, flights: list[app.Flight]) -> list[tuple[float, ...]]:
    mission = tmp / f"eight_{feedforward}.yaml"
    mission.write_text(EIGHT.read_text().replace("feedforward: physical", f"feedforward: {feedforward}"))
    seen: list[tuple[float, ...]] = []

    def tick(mt: float) -> None:
        sp = flights[-1].cascade.setpoint  # this call's flight
        if sp is not None:
            seen.append((sp.roll_rate_rad_s, sp.pitch_rate_rad_s, sp.yaw_rate_rad_s))

    fly_mission(load_mission(mission), mission_path=str(mission), uri=parse_backend_uri("sim"), flow_url=None,
                log_path=tmp / f"{feedforward}.csv", seed=0, realtime=False, test_hooks={"position_tick": tick},
                max_duration_s=9.0)  # fmt: skip
    assert seen
    return seen


def test_full_feedforward_reaches_the_flights_attitude_loop(
    tmp_path: Path, flights: list[app.Flight]
) -> None:
    full = _rates_flown(tmp_path, "full", flights)
    assert max(abs(r[0]) + abs(r[1]) for r in full) > 1e-3  # the eight's jerk, as roll/pitch rates
    physical = _rates_flown(tmp_path, "physical", flights)
    assert all(r == (0.0, 0.0, 0.0) for r in physical)
