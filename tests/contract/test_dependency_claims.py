"""pyproject.toml's scipy comment, checked where it makes a claim about run time: a flight imports
no scipy (the UDE filters' Tustin step is our own); `flightstack sweep` and `flightstack tune` are
its runtime users."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FLY = """
import sys
from flightstack.cli import main
rc = main(["run", "missions/examples/takeoff_land.yaml", "--seed", "0", "--quiet", "--log", sys.argv[1]])
print("RC", rc, "SCIPY", sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy.")))
"""


def test_a_flight_imports_no_scipy(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-c", FLY, str(tmp_path / "f.csv")], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert "RC 0 SCIPY []" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]

