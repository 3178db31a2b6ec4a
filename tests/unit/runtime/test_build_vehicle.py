"""Hardware backends get the nominal vehicle from the mission (a named model, a vehicle file or
inline values), and building a hardware flight never imports the simulator."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]

# What `flightstack run MISSION --backend URI` does before it connects: validate (preflight),
# build the components and open the backend; then report what got which mass and which
# sim_backend modules were imported on the way.
SCRIPT = r"""
import json, sys
import flightstack.runtime.app  # the flight loops, imported by every run
from flightstack.mission.schema import load_mission
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.build import open_backend
from flightstack.runtime.run import preflight

spec = load_mission(sys.argv[1])
out = {}
for uri in sys.argv[2:]:
    u = parse_backend_uri(uri)
    c = preflight(spec, u)
    b = open_backend(spec, u, seed=0, realtime=False)
    tm = getattr(b, "thrust_map", None)
    mass = tm.p.mass_kg if tm is not None else getattr(b, "mass_kg", None)
    out[u.kind] = {"components": c.mass_kg, "backend": mass, "arm": getattr(b, "arm_length_m", None)}
out["sim_modules"] = sorted(m for m in sys.modules if m.split(".")[0] == "sim_backend")
print(json.dumps(out))
"""

HARDWARE = ["px4:udpin://127.0.0.1:14997", "asctec:/dev/null"]


def _run(mission: Path, *uris: str) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(mission), *uris],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def _mission(tmp_path: Path, vehicle: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(
        "name: t\nrc: required\n"
        f"vehicle: {vehicle}\n"
        "segments:\n  - takeoff: {altitude_m: 0.7}\n  - hover: {duration_s: 1}\n  - land\n"
    )
    return p


def _dds_available() -> bool:
    try:
        import cyclonedds  # noqa: F401
    except ImportError:
        return False
    return True


def test_hardware_backends_take_the_vehicle_file_and_never_import_the_simulator(tmp_path: Path) -> None:
    uris = HARDWARE + (["px4dds:udp://127.0.0.1:8888?domain=0"] if _dds_available() else [])
    r = _run(_mission(tmp_path, str(ROOT / "vehicles" / "pelican.yaml")), *uris)
    assert r["sim_modules"] == []
    for kind in ("px4", "asctec", *(["px4dds"] if _dds_available() else [])):
        assert r[kind]["components"] == r[kind]["backend"] == 1.04, (kind, r[kind])  # type: ignore[index]
    if _dds_available():
        assert r["px4dds"]["arm"] == 0.21  # type: ignore[index]


def test_inline_values_reach_the_hardware_backend(tmp_path: Path) -> None:
    r = _run(_mission(tmp_path, "{base: hummingbird, mass_kg: 0.7}"), HARDWARE[0])
    assert r["px4"] == {"components": 0.7, "backend": 0.7, "arm": None}
    assert r["sim_modules"] == []


def test_the_import_tracking_sees_the_simulator_when_it_is_flown(tmp_path: Path) -> None:
    # the same script on the simulator does import sim_backend: the check above can fail
    r = _run(_mission(tmp_path, "hummingbird"), "sim")
    assert "sim_backend.config" in r["sim_modules"]  # type: ignore[operator]
    assert r["sim"]["components"] == pytest.approx(0.675)  # type: ignore[index]
