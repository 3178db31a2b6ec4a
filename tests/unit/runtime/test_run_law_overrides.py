"""``run --estimator/--position-law/--attitude-law`` override the mission's choices; a bad value is
a one-line argument error (exit 2)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from flightstack.mission.schema import load_mission
from flightstack.runtime.run import _law_overrides

REPO = Path(__file__).resolve().parents[3]


def test_overrides_replace_only_what_is_given() -> None:
    spec = load_mission(REPO / "missions" / "default.yaml")
    same = _law_overrides(spec, argparse.Namespace(estimator=None, position_law=None, attitude_law=None))
    assert same == spec
    new = _law_overrides(spec, argparse.Namespace(estimator="paper", position_law="pid", attitude_law=None))
    assert new.estimator.mode == "paper" and new.controller.position == "pid"
    assert new.controller.attitude == spec.controller.attitude
    assert new.controller.params == spec.controller.params and new.segments == spec.segments


def test_a_bad_law_is_an_argument_error() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "flightstack.cli", "run", "missions/default.yaml", "--position-law", "lqr"],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    assert "--position-law" in r.stderr and "Traceback" not in r.stderr
