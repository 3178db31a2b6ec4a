"""The px4dds: backend URI (no DDS needed)."""

from __future__ import annotations

import pytest

from flightstack.core.errors import ConfigError
from flightstack.runtime.backends import parse_backend_uri


def test_px4dds_uri_parses_its_options() -> None:
    u = parse_backend_uri("px4dds:udpin://0.0.0.0:14540?domain=42&namespace=px4_7&position=vehicle&watchdog_timeout_s=0.2")
    assert (u.kind, u.target) == ("px4dds", "udpin://0.0.0.0:14540")
    assert u.options == {"domain": "42", "namespace": "px4_7", "position": "vehicle", "watchdog_timeout_s": "0.2"}


@pytest.mark.parametrize(("uri", "msg"), [
    ("px4dds:udpin://0.0.0.0:14540", r"needs \?domain"),
    ("px4dds:/dev/ttyUSB0?domain=1", "MAVLink url"),
    ("px4dds:udpin://0.0.0.0:1?domain=300", "0..232"),
    ("px4dds:udpin://0.0.0.0:1?domain=x", "0..232"),
    ("px4dds:udpin://0.0.0.0:1?domain=1&namespace=a/b", "namespace"),
    ("px4dds:udpin://0.0.0.0:1?domain=1&position=gps", "companion or vehicle"),
    ("px4dds:udpin://0.0.0.0:1?domain=1&watchdog_timeout_s=5", "watchdog_timeout_s"),
    ("px4dds:udpin://0.0.0.0:1?domain=1&rate=500", "unknown px4dds backend option 'rate'"),
])
def test_px4dds_uri_errors_are_one_line(uri: str, msg: str) -> None:
    with pytest.raises(ConfigError, match=msg) as ei:
        parse_backend_uri(uri)
    assert "\n" not in str(ei.value)
