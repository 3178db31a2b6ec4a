"""Standby daemon parts: config validation (one-line errors), signing key file rules, the RC
start switch state machine (must-be-low, hold time, land on low in flight, no retry after a
flight), and the peer-credential check on a real UNIX socket pair."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.standby.config import load_config, read_signing_key
from flightstack.standby.protocol import Peer, allowed, decode_request, peer_credentials
from flightstack.standby.trigger import (
    StartSwitchState,
    SwitchAction,
    flight_ended,
    flight_started,
    switch_step,
)

GOOD = """
[vehicle]
backend = "px4:udpin://0.0.0.0:14540"
[flow]
source = "udpin:0.0.0.0:14560"
system_id = 81
[logs]
dir = "/var/lib/flightstack/logs"
keep_flights = 20
max_total_mb = 500
[start_switch]
channel = 7
threshold = 0.7
hold_s = 1.0
mission = "hover.yaml"
[telemetry]
url = "udpout:10.0.0.2:14550"
rate_hz = 5
[signing]
key_file = "/etc/flightstack/mavlink.key"
[realtime]
priority = 50
lock_memory = true
"""


def _cfg(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "flightstack.toml"
    p.write_text(text)
    return p


def test_good_config_loads(tmp_path: Path) -> None:
    c = load_config(_cfg(tmp_path, GOOD))
    assert c.start_switch is not None and c.start_switch.channel == 7 and c.start_switch.hold_s == 1.0
    assert c.flow_system_id == 81 and c.telemetry is not None and c.telemetry.rate_hz == 5.0
    assert c.mission_path("hover.yaml") == Path("/etc/flightstack/missions/hover.yaml")
    assert c.rt_priority == 50 and c.lock_memory is True
    assert c.signing_links == ("vehicle", "telemetry")  # not the PX4FLOW's, which cannot sign
    flow_too = load_config(_cfg(tmp_path, GOOD.replace("[signing]", '[signing]\nlinks = ["flow", "vehicle"]')))
    assert flow_too.signing_links == ("flow", "vehicle")
    plain = load_config(_cfg(tmp_path, GOOD.replace("[realtime]\npriority = 50\nlock_memory = true\n", "")))
    assert plain.rt_priority is None and plain.lock_memory is False


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (("keep_flights = 20", "keep_flights = 0"), "logs.keep_flights"),
        (("channel = 7", "channel = 40"), "start_switch.channel"),
        (("rate_hz = 5", 'rate_hz = "fast"'), "telemetry.rate_hz"),
        (("[signing]", "[signing]\nkey = 1"), "signing.key"),
        (("[flow]", "[flwo]"), "flwo"),
        (('backend = "px4:udpin://0.0.0.0:14540"', 'backend = "warp:1"'), "vehicle.backend"),
        (('mission = "hover.yaml"', ""), "start_switch.mission"),
        (("threshold = 0.7", "threshold = nan"), "start_switch.threshold"),
        (("[logs]", "[logs"), "not valid TOML"),
        (("priority = 50", "priority = 0"), "realtime.priority"),
        (("[signing]", '[signing]\nlinks = ["radio"]'), "signing.links"),
        (("[signing]", '[signing]\nlinks = "flow"'), "signing.links"),
        (("lock_memory = true", "lock_memory = 1"), "realtime.lock_memory"),
        (("keep_flights = 20", "keep_flights = true"), "logs.keep_flights"),
    ],
)
def test_bad_config_is_one_line_naming_the_key(tmp_path: Path, edit: tuple[str, str], where: str) -> None:
    with pytest.raises(ConfigError) as ei:
        load_config(_cfg(tmp_path, GOOD.replace(*edit)))
    msg = str(ei.value)
    assert where in msg and "\n" not in msg and str(tmp_path) in msg


def test_signing_key_refused_unless_mode_0600(tmp_path: Path) -> None:
    k = tmp_path / "k"
    k.write_text(bytes(range(32)).hex() + "\n")
    os.chmod(k, 0o644)
    with pytest.raises(ConfigError, match="mode 0600"):
        read_signing_key(k)
    os.chmod(k, 0o600)
    assert read_signing_key(k) == bytes(range(32))
    k.write_bytes(b"short")
    with pytest.raises(ConfigError, match="32 bytes"):
        read_signing_key(k)
    with pytest.raises(ConfigError, match="cannot read"):
        read_signing_key(tmp_path / "missing")


def _run(state: StartSwitchState, samples: list[tuple[float, float | None]]) -> list[tuple[float, SwitchAction]]:
    out = []
    for t, v in samples:
        a = switch_step(state, v, t, threshold=0.7, hold_s=0.5)
        if a is not SwitchAction.NONE:
            out.append((t, a))
    return out


def test_switch_high_at_start_never_starts_until_seen_low() -> None:
    s = StartSwitchState()
    assert _run(s, [(0.1 * k, 1.0) for k in range(100)]) == []
    got = _run(s, [(10.0, 0.0)] + [(10.1 + 0.1 * k, 1.0) for k in range(10)])
    assert got == [(pytest.approx(10.6), SwitchAction.START)]


def test_switch_needs_the_hold_time_and_a_glitch_restarts_it() -> None:
    s = StartSwitchState()
    seq = [(0.0, 0.0), (0.1, 1.0), (0.3, 1.0), (0.4, 0.2), (0.5, 1.0), (0.9, 1.0), (1.0, 1.0)]
    assert _run(s, seq) == [(1.0, SwitchAction.START)]
    s2 = StartSwitchState()
    assert _run(s2, [(0.0, 0.0), (0.1, 1.0), (0.3, None), (0.5, 1.0), (0.8, 1.0)]) == []  # RC lost: restart


def test_switch_low_in_flight_lands_once_and_must_be_low_again_after() -> None:
    s = StartSwitchState()
    _run(s, [(0.0, 0.0), (0.1, 1.0), (0.7, 1.0)])
    flight_started(s)
    assert _run(s, [(1.0, 1.0), (2.0, 0.0), (2.1, 0.0)]) == [(2.0, SwitchAction.LAND)]
    flight_ended(s)
    assert _run(s, [(3.0 + 0.1 * k, 1.0) for k in range(20)]) == []  # still high after: no restart


def test_a_submitted_flight_lands_only_when_the_switch_moves_from_high_to_low() -> None:
    s = StartSwitchState()
    flight_started(s)  # by submit, the switch low
    assert _run(s, [(0.1 * k, 0.0) for k in range(30)]) == []  # low all along: flies on
    assert _run(s, [(3.0, 1.0), (3.1, 0.0)]) == [(3.1, SwitchAction.LAND)]
    s2 = StartSwitchState()
    _run(s2, [(0.0, 0.0), (0.1, 1.0), (0.7, 1.0)])
    flight_started(s2, by_switch=True)  # the switch started it, then went low while connecting
    assert _run(s2, [(1.0, 0.0)]) == [(1.0, SwitchAction.LAND)]


def test_peer_credentials_on_a_real_socket_pair_and_the_rule() -> None:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        p = peer_credentials(a)
    finally:
        a.close()
        b.close()
    assert p.pid == os.getpid() and p.uid == os.getuid()
    assert allowed(p, group_gid=None)  # our own user
    stranger = Peer(pid=os.getpid(), uid=12345, gid=12345)
    assert not allowed(stranger, group_gid=None, daemon_uid=54321)
    assert not allowed(stranger, group_gid=999_999, daemon_uid=54321)
    assert allowed(Peer(pid=-1, uid=12345, gid=777), group_gid=777, daemon_uid=54321)


@pytest.mark.parametrize("line", [b"", b"nope", b'{"cmd": "arm"}', b'{"cmd": "submit"}', b"\xff\n"])
def test_malformed_requests_are_one_line_errors(line: bytes) -> None:
    with pytest.raises(ValueError) as ei:
        decode_request(line)
    assert "\n" not in str(ei.value)
