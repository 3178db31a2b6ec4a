"""deploy/: the install script run into a temporary root (twice: idempotent, the operator's config
kept), the unit verified by ``systemd-analyze verify`` when the machine has it, and the unit's
safety properties (no arming at boot is the daemon's: the unit runs ``standby``)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from flightstack.standby.config import load_config

ROOT = Path(__file__).resolve().parents[3]
DEPLOY = ROOT / "deploy"


def test_install_into_a_temporary_root_is_idempotent_and_keeps_the_config(tmp_path: Path) -> None:
    r = tmp_path / "root"
    cmd = ["bash", str(DEPLOY / "install.sh"), "--root", str(r), "--no-venv"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=60)
    cfg = r / "etc/flightstack/flightstack.toml"
    unit = (r / "etc/systemd/system/flightstack.service").read_text()
    assert "flightstack standby /etc/flightstack/flightstack.toml" in unit and "@" not in unit.split("[Unit]")[1]
    assert (r / "etc/udev/rules.d/99-flightstack.rules").exists()
    assert (r / "var/lib/flightstack/logs").is_dir() and (r / "etc/flightstack/missions/default.yaml").exists()
    load_config(cfg)  # the shipped example config is valid
    cfg.write_text(cfg.read_text() + "\n# operator edit\n")
    subprocess.run(cmd, check=True, capture_output=True, timeout=60)
    assert cfg.read_text().endswith("# operator edit\n")


def test_unit_is_hardened_and_stops_by_landing() -> None:
    unit = (DEPLOY / "flightstack.service").read_text()
    for line in ("NoNewPrivileges=yes", "ProtectSystem=strict", "KillSignal=SIGINT", "LimitRTPRIO=",
                 "ReadWritePaths=@LOGDIR@"):
        assert line in unit
    stop_s = int(unit.split("TimeoutStopSec=")[1].split()[0])
    assert stop_s >= 120  # longer than any landing
    assert "network-online" not in unit


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    (tmp_path / "venv/bin").mkdir(parents=True)
    exe = tmp_path / "venv/bin/flightstack"
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    (tmp_path / "logs").mkdir()
    text = (DEPLOY / "flightstack.service").read_text()
    for k, v in {"@PREFIX@": str(tmp_path), "@USER@": "root", "@CONFIG@": str(tmp_path / "c.toml"),
                 "@LOGDIR@": str(tmp_path / "logs")}.items():
        text = text.replace(k, v)
    unit = tmp_path / "flightstack.service"
    unit.write_text(text)
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and not out.stderr.strip(), out.stderr
