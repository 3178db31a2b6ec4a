"""The vehicle model: one nominal description of the airframe that control, the mixer, the
estimator, the hardware backends and the simulator's nominal all read (docs/vehicle.md).

``model`` (pure data: :class:`VehicleModel`, the named models with their sources) and ``file``
(a mission's ``vehicle:`` key and vehicle files).
"""

from flightstack.vehicle.model import (
    BOUCEK,
    G_STANDARD_M_S2,
    HUMMINGBIRD,
    MODELS,
    ROTORPY,
    VehicleModel,
    named_model,
)

__all__ = ["BOUCEK", "G_STANDARD_M_S2", "HUMMINGBIRD", "MODELS", "ROTORPY", "VehicleModel", "named_model"]
