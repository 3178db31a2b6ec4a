"""Backend URIs: the options each backend takes, and one-line errors for everything else."""

from __future__ import annotations

import pytest

from flightstack.core.errors import ConfigError
from flightstack.runtime.backends import parse_backend_uri
from flightstack.runtime.build import open_hardware_backend


def test_known_options_parse() -> None:
    u = parse_backend_uri("px4:udpin://0.0.0.0:14540?position=vehicle&watchdog_timeout_s=0.2&link_timeout_s=1")
    assert (u.kind, u.target) == ("px4", "udpin://0.0.0.0:14540")
    assert u.options == {"position": "vehicle", "watchdog_timeout_s": "0.2", "link_timeout_s": "1"}
    a = parse_backend_uri("asctec:/dev/ttyUSB0?mode=hl&baud=921600")
    assert a.options == {"mode": "hl", "baud": "921600"}
    assert parse_backend_uri("sim:attitude").options == {}


@pytest.mark.parametrize(
    ("uri", "needle"),
    [
        ("px4:udpin://0.0.0.0:14540?positon=vehicle", "unknown px4 backend option 'positon'"),
        ("px4:udpin://0.0.0.0:14540?position=gps", "companion or vehicle, not 'gps'"),
        ("px4:udpin://0.0.0.0:14540?watchdog_timeout_s=abc", "watchdog_timeout_s must be a number"),
        ("px4:udpin://0.0.0.0:14540?watchdog_timeout_s=0.01", "in [0.05, 2.0], not '0.01'"),
        ("px4:udpin://0.0.0.0:14540?link_timeout_s=nan", "link_timeout_s must be"),
        ("px4:udpin://0.0.0.0:14540?watchdog_timeout_s=", "not ''"),
        ("asctec:/dev/ttyUSB0?speed=3", "unknown asctec backend option 'speed' (known: mode, baud)"),
        ("asctec:/dev/ttyUSB0?baud=fast", "baud must be an integer"),
        ("sim:attitude?x=1", "unknown sim backend option 'x' (known: none)"),
    ],
)
def test_bad_options_are_one_line_errors(uri: str, needle: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_backend_uri(uri)
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg and msg.startswith("--backend: ")


def test_px4_timeouts_reach_the_backend_and_the_rest_keep_their_defaults() -> None:
    b = open_hardware_backend(parse_backend_uri("px4:udpin://127.0.0.1:14999?watchdog_timeout_s=0.15"), 0.7)
    assert b.watchdog_timeout_s == 0.15
    assert b.link_timeout_s == 0.5  # Px4Backend's default
    d = open_hardware_backend(parse_backend_uri("px4:udpin://127.0.0.1:14999"), 0.7)
    assert (d.watchdog_timeout_s, d.position_source) == (0.3, "companion")
