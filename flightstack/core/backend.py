"""The vehicle backend interface that the simulator, PX4 and AscTec backends implement.

Lifecycle, driven by the runtime (``flightstack/runtime``):

    backend = open_backend("sim" | "px4:udpin://0.0.0.0:14540" | "asctec:/dev/ttyUSB0", ...)
    await backend.connect()          # raises BackendUnreachable
    async with asyncio.TaskGroup() as tg:
        tg.create_task(backend.run())    # the backend's own I/O loops; raises LinkLost
        ... await backend.arm(); send_*(); await backend.release_control(); await backend.disarm()
    await backend.close()            # idempotent, bounded

Streams are ``Latest`` mailboxes the runtime reads (newest value only). A backend fills the ones
it has; ``flow``/``range`` may instead be filled by a separate PX4FLOW source (``--flow``).

``command_level`` says which send method the runtime uses:
- ``CommandLevel.MOTOR``: ``send_motors`` (our UDE attitude loop and mixer run here);
- ``CommandLevel.ATTITUDE``: ``send_attitude`` (the vehicle's attitude loop is the inner loop).

``release_control`` stops autonomous commanding at once and hands the vehicle to the pilot
(PX4: leave offboard; AscTec: drop the serial ctrl bits; sim: the scripted pilot flies).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from flightstack.core.bus import Latest
from flightstack.core.types import (
    AttitudeThrustCommand,
    BatterySample,
    CommandLevel,
    FlowSample,
    ImuSample,
    LinkStatus,
    MotorCommand,
    RangeSample,
    RcSample,
    TruthSample,
)


class SensorStreams:
    """The six streams of :class:`VehicleBackend`, as fresh ``Latest`` mailboxes: a backend
    inherits this and calls ``self.open_streams()`` in its constructor."""

    def open_streams(self) -> None:
        self.imu: Latest[ImuSample] = Latest()
        self.flow: Latest[FlowSample] = Latest()
        self.range: Latest[RangeSample] = Latest()
        self.rc: Latest[RcSample] = Latest()
        self.battery: Latest[BatterySample] = Latest()
        self.link: Latest[LinkStatus] = Latest()


@runtime_checkable
class VehicleBackend(Protocol):
    name: str
    command_level: CommandLevel
    imu: Latest[ImuSample]
    flow: Latest[FlowSample]
    range: Latest[RangeSample]
    rc: Latest[RcSample]
    battery: Latest[BatterySample]
    link: Latest[LinkStatus]

    async def connect(self) -> None: ...

    async def run(self) -> None: ...

    async def arm(self) -> None: ...

    async def disarm(self) -> None: ...

    async def send_motors(self, cmd: MotorCommand) -> None: ...

    async def send_attitude(self, cmd: AttitudeThrustCommand) -> None: ...

    async def release_control(self) -> None: ...

    async def close(self) -> None: ...

    def truth(self) -> TruthSample | None: ...

    def link_stats(self) -> dict[str, float]:
        """Message rates (``rates_hz``-style, per message type), errors and dropped frames."""
        ...
