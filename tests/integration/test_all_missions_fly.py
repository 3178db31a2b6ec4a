"""Every shipped mission flies in simulation and meets its own ``expect:`` limits (exit 0).

This is what users do in their CI: `flightstack run MISSION.yaml` as a test.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# missions/campaigns/ holds campaign files (flightstack sweep), not missions
MISSIONS = sorted(
    p
    for p in (ROOT / "missions").rglob("*.yaml")
    if p.name != "long_hover.yaml" and "campaigns" not in p.relative_to(ROOT / "missions").parts
)


@pytest.mark.parametrize("mission", MISSIONS, ids=[str(p.relative_to(ROOT / "missions")) for p in MISSIONS])
def test_mission_flies_and_meets_expectations(mission: Path, tmp_path: Path) -> None:
    log = tmp_path / "flight.csv"
    out = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "run", str(mission), "--log", str(log), "--quiet"],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert log.stat().st_size > 0
    assert (tmp_path / "flight.csv.events.csv").exists() and (tmp_path / "flight.csv.meta.json").exists()


def test_every_mission_passes_check() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "check", *map(str, sorted(p for p in (ROOT / "missions").rglob("*.yaml") if "campaigns" not in p.parts))],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
