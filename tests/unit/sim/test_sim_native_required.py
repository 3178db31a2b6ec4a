"""CI cannot pass without the C kernel: with the kernel made unimportable, the C-vs-Python
equivalence tests fail under CI=true or FLIGHTSTACK_REQUIRE_NATIVE=1 and skip, with the reason,
for a user without a compiler."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
BLOCKER = """
import importlib.abc, sys
class _NoCKernel(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "sim_backend._cplant":
            raise ImportError("C kernel hidden by the test")
        return None
sys.meta_path.insert(0, _NoCKernel())
"""


def _run(tmp_path: Path, **env: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "sitecustomize.py").write_text(BLOCKER)
    base = {k: v for k, v in os.environ.items() if k not in ("CI", "FLIGHTSTACK_REQUIRE_NATIVE")}
    base["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(ROOT)])
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
           "tests/unit/sim/test_sim_native.py", "-k", "arguments_are_checked"]  # fmt: skip
    return subprocess.run(cmd, cwd=ROOT, env=base | env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("env", [{"CI": "true"}, {"FLIGHTSTACK_REQUIRE_NATIVE": "1"}])
def test_missing_kernel_fails_when_required(tmp_path: Path, env: dict[str, str]) -> None:
    r = _run(tmp_path, **env)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "C simulator kernel (sim_backend._cplant) is not built" in r.stdout


def test_missing_kernel_skips_with_its_reason_otherwise(tmp_path: Path) -> None:
    r = _run(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 skipped" in r.stdout and "C kernel not built (no C compiler at install?)" in r.stdout
