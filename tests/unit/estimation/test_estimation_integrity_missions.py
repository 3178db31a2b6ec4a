"""No false trips: every shipped mission, both estimators, both position laws, two seeds (long).

Flies each mission in lockstep through the real runtime and asserts that from take-off to the
landing's touchdown the estimator neither reset a state nor failed an integrity monitor. Prints
each monitor's largest value / limit (the margins docs/estimation.md quotes); run with ``-s``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.mission.schema import load_mission
from tests.unit.estimation.integrity_flights import fly

MISSIONS = Path(__file__).resolve().parents[3] / "missions"


def _shipped() -> list[Path]:
    out = []
    for p in sorted(MISSIONS.rglob("*.yaml")):
        try:
            load_mission(p)
        except ConfigError:
            continue  # campaign files and other non-mission YAML
        out.append(p)
    return out


@pytest.mark.long
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("law", ["ude", "pid"])
@pytest.mark.parametrize("mode", ["paper", "fused"])
@pytest.mark.parametrize("mission", _shipped(), ids=lambda p: p.stem)
def test_shipped_mission_flies_without_integrity_trip_or_reset(mission: Path, mode: str, law: str, seed: int,
                                                               tmp_path: Path) -> None:
    r = fly(mission, tmp_path / "f.csv", mode=mode, law=law, seed=seed)
    margins = " ".join(f"{k} {v:.2f}" for k, v in r.peaks.items())
    print(f"\n[{mission.stem} {mode} {law} seed {seed}] touchdown {r.touchdown_mission_s:.1f} s; {margins}")
    assert r.in_flight() == [], r.in_flight()
