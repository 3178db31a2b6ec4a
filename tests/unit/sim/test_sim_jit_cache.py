"""The numba cache guard drops kernels compiled from other sources, and only ours."""

from __future__ import annotations

from pathlib import Path

from sim_backend import _jit


def _touch(d: Path, name: str) -> Path:
    p = d / name
    p.write_bytes(b"x")
    return p


def test_stale_kernels_removed_others_kept(tmp_path):
    # given: cached kernels of ours and of another module, a stamp from other sources
    ours = [
        _touch(tmp_path, "dynamics.rk4_step-222.py311.nbi"),
        _touch(tmp_path, "kernel.run_steps-1.py311.1.nbc"),
    ]
    theirs = _touch(tmp_path, "estimator.update-3.py311.nbi")
    (tmp_path / "sim_backend_kernels.stamp").write_text("old")
    # when
    _jit._refresh(tmp_path)
    # then
    assert not any(p.exists() for p in ours)
    assert theirs.exists()
    assert (tmp_path / "sim_backend_kernels.stamp").read_text() == _jit.sources_hash()


def test_fresh_cache_left_alone(tmp_path):
    (tmp_path / "sim_backend_kernels.stamp").write_text(_jit.sources_hash())
    kept = _touch(tmp_path, "sensors.imu_sample-9.py311.nbi")
    _jit._refresh(tmp_path)
    assert kept.exists()


def test_hash_covers_every_kernel_source():
    pkg = Path(_jit.__file__).parent
    for name in _jit.KERNEL_SOURCES:
        assert (pkg / name).is_file(), name
    # every module that defines @jit kernels is listed
    users = {p.name for p in pkg.glob("*.py") if "@jit" in p.read_text()}
    assert users <= set(_jit.KERNEL_SOURCES)
