"""MAVLink 2 signing on the vehicle link (docs/protocols.md#mavlink-signing).

MAVSDK 4.1 cannot sign (docs/px4.md#mavsdk-41-on-the-wire), so a vehicle that only accepts signed commands cannot be
flown by MAVSDK alone. The backend's link thread verifies the vehicle's signatures and re-signs
every MAVSDK frame with the shared key, keeping MAVSDK's system and component ids.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
from px4_harness import VehicleProc

from drivers.px4_backend import Px4Backend
from flightstack.core.errors import BackendUnreachable, PreArmCheckFailed

pytestmark = pytest.mark.timeout(60)

KEY = bytes(range(32))


async def test_signed_vehicle_is_flown_through_the_signing_link(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(signing_key=KEY)
    b = backends(v, signing_key=KEY)
    await b.connect()
    await b.arm()  # parameter reads, OFFBOARD and arming: all commands reached the vehicle signed
    link = b.link.get()
    assert link is not None and link.armed and link.autonomy_accepted
    stats = b.link_stats()
    assert stats["signature_rejects"] == 0 and stats["errors"] == 0


async def test_unsigned_commands_are_dropped_by_a_signing_vehicle(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    # without our key the link still shows the vehicle (its frames are signed, not secret) ...
    v = vehicles(signing_key=KEY)
    b = backends(v, command_timeout_s=1.0)
    await b.connect()
    # ... but it ignores every request: the parameter reads time out and arming is refused
    with pytest.raises(PreArmCheckFailed, match="could not be read"):
        await b.arm()
    assert not [e for e in v.events("command") if e["command"] in (176, 400)]


async def test_a_vehicle_signing_with_another_key_is_not_trusted(
    vehicles: Callable[..., VehicleProc], backends: Callable[..., Px4Backend]
) -> None:
    v = vehicles(signing_key=bytes(32))
    b = backends(v, signing_key=KEY, connect_timeout_s=1.0)
    with pytest.raises(BackendUnreachable, match="no autopilot heartbeat"):
        await b.connect()
