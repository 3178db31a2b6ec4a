"""Every injected disturbance logs its edges (force points too) and a payload change is an
event, so ``expect.disturbances`` on a force disturbance is evaluated and figures can shade it."""

from __future__ import annotations

import csv
from pathlib import Path

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission

MISSION = """\
name: force_events
segments:
  - takeoff: {altitude_m: 1.0}
  - hover: {duration_s: 8}
  - land: {}
disturbances:
  - {name: push, point: force_y, kind: step, magnitude_n: 1.0, start_s: 4.0, end_s: 6.0}
sim: {payload_change: {t_s: 5.0, mass_kg: 0.1}}
expect:
  disturbances: [{name: push, max_peak_m: 1.5}]
"""


def test_force_disturbance_and_payload_are_events(tmp_path: Path) -> None:
    m = tmp_path / "m.yaml"
    m.write_text(MISSION)
    log = tmp_path / "f.csv"
    res = fly_mission(
        load_mission(m), mission_path=str(m), uri=parse_backend_uri("sim"), flow_url=None, log_path=log,
        seed=0, realtime=False,
    )  # fmt: skip
    with Path(str(log) + ".events.csv").open(newline="") as fh:
        ev = [(float(r["t_s"]), r["event"], r["detail"]) for r in csv.DictReader(fh)]
    assert (4.0, "disturbance_on", "push point=force_y kind=step") in ev
    assert (6.0, "disturbance_off", "push point=force_y kind=step") in ev
    assert (5.0, "payload", "0.1 kg added") in ev
    # the expectation on the force disturbance is evaluated (it failed always before)
    assert res.exit_code == 0, res.message
    assert res.summary is not None and [d["name"] for d in res.summary["disturbances"]] == ["push"]
