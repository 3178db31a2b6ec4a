"""Truth is for logs and reports only (issue 14, Deliver 1): nothing outside ``sim_backend/`` and
``flightstack/report/`` may read the simulator's truth to decide anything.

Two checks:

- behaviour: the same flights, same seed, once with the real truth and once with a poisoned one
  (every position 50 m off, on-ground and hard-landing flags inverted): every column of the log
  that is not a truth column, and every event, must be identical. A decision that read truth would
  change (the old safe path disarmed when ``truth().on_ground`` said so).
- inventory: the only places outside ``sim_backend/``, ``flightstack/report/`` and
  ``flightstack/log/`` that call ``truth()`` pass it to the flight log (or ask whether the
  backend has one at all, to choose the log's columns).
"""

from __future__ import annotations

import csv
import dataclasses
import re
from pathlib import Path

import pytest

from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.run import fly_mission
from sim_backend.backend import SimBackend

REPO = Path(__file__).resolve().parents[3]


def _fly(
    mission: Path, log: Path, faults: list[str] | None = None
) -> tuple[list[dict[str, str]], list[dict[str, str]]]:
    spec = load_mission(mission)
    fly_mission(
        spec, mission_path=str(mission), uri=parse_backend_uri("sim"), flow_url=None, log_path=log,
        seed=2, realtime=False,
    )  # fmt: skip
    with log.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    with Path(str(log) + ".events.csv").open(newline="") as fh:
        events = list(csv.DictReader(fh))
    return rows, events


def _poisoned(self: SimBackend):  # type: ignore[no-untyped-def]
    t = _real_truth(self)
    p = t.pos_ned_m
    return dataclasses.replace(
        t,
        pos_ned_m=(p[0] + 50.0, p[1] - 50.0, p[2] - 50.0),
        on_ground=not t.on_ground,
        hard_landing=not t.hard_landing,
    )


_real_truth = SimBackend.truth


@pytest.mark.parametrize(
    "mission",
    ["missions/default.yaml", "missions/safety/flow_loss.yaml", "missions/safety/loop_freeze.yaml"],
)
def test_poisoned_truth_changes_nothing_but_the_truth_columns(
    mission: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows_a, ev_a = _fly(REPO / mission, tmp_path / "a.csv")
    monkeypatch.setattr(SimBackend, "truth", _poisoned)
    rows_b, ev_b = _fly(REPO / mission, tmp_path / "b.csv")
    assert len(rows_a) == len(rows_b)
    cols = [c for c in rows_a[0] if "_true_" not in c]
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert [ra[c] for c in cols] == [rb[c] for c in cols], ra["t_s"]
    # and the truth columns did see the poison (the test would be empty otherwise)
    assert float(rows_b[len(rows_b) // 2]["x_true_m"]) > 40.0
    assert [(e["t_s"], e["event"], e["detail"]) for e in ev_a] == [
        (e["t_s"], e["event"], e["detail"]) for e in ev_b
    ]


ALLOWED = re.compile(r"_log_row\(|# for the log only|truth\(\) is not None")


def test_truth_is_read_only_for_the_log_outside_the_simulator_and_report() -> None:
    offenders = []
    for root in ("flightstack", "drivers"):
        for path in (REPO / root).rglob("*.py"):
            rel = path.relative_to(REPO).as_posix()
            if rel.startswith(("flightstack/report/", "flightstack/log/")):
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if re.search(r"\btruth\(\)", line) and not line.lstrip().startswith(("#", '"', "'")):
                    if not ALLOWED.search(line):
                        offenders.append(f"{rel}:{n}: {line.strip()}")
    assert not offenders, "truth() read outside the log/report:\n" + "\n".join(offenders)
