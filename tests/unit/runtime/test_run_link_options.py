"""``flightstack run --flow URL --flow-system-id N --flow-component-id N --flow-signing-key FILE
--signing-key FILE`` reaches the flow source (only the named sender, only frames signed with the
flow key) and the PX4 backend's own link (signed with its key); bad ids and a key file others can
read are one-line errors (exit 2)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.cli import build_parser, main
from flightstack.core.errors import ConfigError
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.build import open_backend_for_probe, open_flow_source
from flightstack.runtime.run import _link_options

KEY = bytes(range(32))


def _key_file(tmp: Path, mode: int = 0o600) -> Path:
    p = tmp / "mavlink.key"
    p.write_text(KEY.hex() + "\n")
    os.chmod(p, mode)
    return p


def _rad(sysid: int, compid: int, key: bytes | None) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    msg = mav.optical_flow_rad_encode(
        time_usec=1, sensor_id=0, integration_time_us=10_000, integrated_x=0.01, integrated_y=0.0,
        integrated_xgyro=0.0, integrated_ygyro=0.0, integrated_zgyro=0.0, temperature=2500, quality=200,
        time_delta_distance_us=1000, distance=0.7,
    )
    return bytes(msg.pack(mav))


def _args(tmp: Path, *extra: str) -> Any:
    return build_parser().parse_args(
        ["run", "m.yaml", "--backend", "px4:udpin://127.0.0.1:14999", "--flow", "udpin:127.0.0.1:14998", *extra]
    )


def test_flow_filter_and_signing_reach_the_flow_source_and_the_px4_link(tmp_path: Path) -> None:
    key = _key_file(tmp_path)
    vkey = tmp_path / "vehicle.key"
    vkey.write_bytes(bytes(32 * [7]))
    os.chmod(vkey, 0o600)
    args = _args(tmp_path, "--flow-system-id", "81", "--flow-component-id", "50", "--flow-signing-key", str(key),
                 "--signing-key", str(vkey))
    opts = _link_options(args)
    assert opts == {"flow_system_id": 81, "flow_component_id": 50, "flow_signing_key": KEY,
                    "signing_key": bytes(32 * [7])}
    src = open_flow_source(
        args.flow,
        system_id=opts["flow_system_id"],
        component_id=opts["flow_component_id"],
        signing_key=opts["flow_signing_key"],
    )
    dec = src.decoder
    good = dec.feed(_rad(81, 50, KEY), 1.0)
    assert len(good) == 2  # the flow sample and the range inside OPTICAL_FLOW_RAD
    assert dec.feed(_rad(82, 50, KEY), 1.1) == []  # another system
    assert dec.feed(_rad(81, 51, KEY), 1.2) == []  # another component
    assert dec.feed(_rad(81, 50, None), 1.3) == []  # unsigned
    assert dec.feed(_rad(81, 50, bytes(32)), 1.4) == []  # signed with another key
    st = dec.stats()
    assert st["other_system"] >= 2 and st["bad_signature"] >= 1, st
    backend = open_backend_for_probe(parse_backend_uri(args.backend), signing_key=opts["signing_key"])
    assert backend.signing_key == bytes(32 * [7])  # Px4Backend hands it to its VehicleLink


def test_link_option_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    loose = _key_file(tmp_path, 0o644)
    with pytest.raises(ConfigError, match="mode 0600"):
        _link_options(_args(tmp_path, "--signing-key", str(loose)))
    no_flow = build_parser().parse_args(["run", "m.yaml", "--flow-system-id", "81"])
    with pytest.raises(ConfigError, match="need --flow"):
        _link_options(no_flow)
    mission = tmp_path / "m.yaml"
    mission.write_text("name: m\nsegments:\n  - takeoff: {altitude_m: 0.5}\n  - land\n")
    rc = main(["run", str(mission), "--backend", "px4:udpin://127.0.0.1:14999", "--flow",
               "udpin:127.0.0.1:14998", "--signing-key", str(loose)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "0600" in err, err
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", "m.yaml", "--flow", "udpin:127.0.0.1:1", "--flow-system-id", "0"])
    assert exc.value.code == 2
