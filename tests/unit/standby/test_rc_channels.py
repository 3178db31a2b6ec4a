"""Raw RC channels for the standby daemon's start switch (issue 19 item 1): every backend offers
``rc_channels_norm`` (0..1 per channel, channel order), the simulated vehicles put the pilot's
start switch on a channel of its own, and the daemon's reader turns it into a switch value."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers.asctec_backend import AsctecBackend
from drivers.px4_params import Px4Mode
from drivers.px4_watchdog import LinkSinks, VehicleLink
from flightstack.core.bus import Latest
from flightstack.core.errors import ConfigError
from flightstack.core.types import RcSample
from flightstack.standby.daemon import rc_channel_norm
from sim_backend.asctec_vehicle import AsctecVehicle
from sim_backend.backend import SimBackend
from sim_backend.config import default_sim_config
from sim_backend.mavlink_vehicle import MavlinkVehicle, PilotStep
from sim_backend.start_switch import SwitchFile, parse_switch_text


def _rc_msg(chans: list[int], n: int) -> Any:
    raw = (chans + [0] * 18)[:18]
    mav = mavlink2.MAVLink(None)
    buf = mavlink2.MAVLink_rc_channels_message(1000, n, *raw, 200).pack(mav)
    return mav.decode(bytearray(buf))


def test_px4_link_scales_every_channel_and_marks_unused_ones() -> None:
    sinks = LinkSinks(Latest(), Latest(), Latest(), Latest(), Latest())
    link = VehicleLink(
        "udpin://127.0.0.1:1",
        sinks=sinks,
        clock=time.monotonic,
        watchdog_timeout_s=0.3,
        link_timeout_s=0.5,
        fallback_chain=(Px4Mode.ALTCTL,),
        on_event=lambda k, d: None,
    )
    assert link.rc_channels_norm == ()
    link._on_rc(_rc_msg([1500, 1500, 1000, 1500, 2000, 1500, 2000, 0, 2500], 9))
    ch = link.rc_channels_norm
    assert len(ch) == 9 and ch[:7] == (0.5, 0.5, 0.0, 0.5, 1.0, 0.5, 1.0)
    assert ch[7] != ch[7] and ch[8] == 1.0  # unused (0) is NaN; beyond 2000 us clamps to 1
    rc = sinks.rc.get()
    assert rc is not None and rc.present
    link._on_rc(_rc_msg([], 0))  # RC lost: no channels
    assert link.rc_channels_norm == ()


def test_asctec_backend_scales_ll_and_hl_channels() -> None:
    b = AsctecBackend("/dev/null", mode="ll")
    out = (2047, 2047, 0, 2047, 4095, 0, 4095, 0)
    b._on_ll(ll.decode_rc_data(ll.pack_rc_data(out, True)), 1.0)
    assert b.rc_channels_norm[6] == 1.0 and b.rc_channels_norm[5] == 0.0 and len(b.rc_channels_norm) == 8
    assert rc_channel_norm(b, 7) == 1.0
    h = AsctecBackend("/dev/null", mode="hl", baud=921600)
    h._on_hl(hl.decode_rc(hl.pack_rc(timestamp_us=5, channels=(2047, 2047, 0, 2047, 4095, 0, 0, 4095))), 1.0)
    assert h.rc_channels_norm[7] == 1.0 and h.rc_channels_norm[6] == 0.0
    assert rc_channel_norm(h, 8) == 1.0 and rc_channel_norm(h, 7) == 0.0


def test_sim_backend_spare_channels_move_for_tests() -> None:
    b = SimBackend(default_sim_config(), seed=0)
    ch = b.rc_channels_norm()
    assert len(ch) == 8 and ch[4] == 1.0 and ch[5:] == (0.0, 0.0, 0.0)
    b.set_rc_channel(7, 1.0)
    assert b.rc_channels_norm()[6] == 1.0
    b.rc.publish(RcSample(0.0, 0.0, 0.0, 0.0, 0.5, override=False, present=True))
    assert rc_channel_norm(b, 7) == 1.0 and rc_channel_norm(b, 6) == 0.0
    assert rc_channel_norm(b, 9) is None  # no such channel
    b.rc.publish(RcSample(0.1, 0.0, 0.0, 0.0, 0.5, override=False, present=False))
    assert rc_channel_norm(b, 7) is None  # RC lost: no switch value
    with pytest.raises(ValueError):
        b.set_rc_channel(3, 1.0)


def test_switch_file_reads_changes_only(tmp_path: Path) -> None:
    assert parse_switch_text("on\n") is True and parse_switch_text("LOW") is False
    assert parse_switch_text("") is None and parse_switch_text("maybe") is None
    f = tmp_path / "sw"
    sw = SwitchFile(str(f))
    assert sw.poll(0.0) is None  # no file: nothing changes
    f.write_text("on\n")
    assert sw.poll(0.1) is True
    assert sw.poll(0.2) is None  # unchanged since the last read
    f.write_text("off\n")
    os.utime(f, ns=(time.time_ns(), time.time_ns() + 1_000_000))
    assert sw.poll(0.21) is None  # within the poll period
    assert sw.poll(0.3) is False


def test_simulated_vehicles_report_the_start_switch_on_its_channel(tmp_path: Path) -> None:
    sent: list[Any] = []
    v = MavlinkVehicle("udpout:127.0.0.1:9", start_switch_file=str(tmp_path / "sw"))
    v._send = sent.append  # type: ignore[method-assign]  # capture the frame _send_rc builds
    v._send_rc(0)
    assert sent[-1].chan7_raw == 1000 and sent[-1].chancount == 8
    (tmp_path / "sw").write_text("high")
    v._poll_start_switch(0.1)
    assert v.start_switch_on
    v._send_rc(0)
    assert sent[-1].chan7_raw == 2000
    v._pilot_action(0.2, PilotStep(0.2, "start_switch_off"))
    assert not v.start_switch_on
    with pytest.raises(ConfigError):
        MavlinkVehicle("udpout:127.0.0.1:9", start_switch_channel=5)  # the offboard switch

    a = AsctecVehicle(None, start_switch_channel=8)
    assert a._rc_channels()[7] == 0
    a.request("start_switch_on")
    a._run_script(0.0)
    assert a._rc_channels()[7] == ll.RC_CHANNEL_MAX and a._rc_channels()[4] == ll.RC_CHANNEL_MAX
    with pytest.raises(ConfigError):
        AsctecVehicle(None, start_switch_channel=6)  # the HL flight-mode channel
