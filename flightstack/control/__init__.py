"""Control laws of the paper, pure and clock-free: UDE attitude and position loops, the PID
baseline, the mixer and their parameter sets (see ``params`` for the SI reading of Table 2).

Modules: ``ude`` (the UDE block), ``pid``, ``attitude``, ``position``, ``mixer``, ``cascade``,
``params``, ``bench`` (timing helper; the only module that measures time).
"""

from flightstack.control.attitude import AttitudeController, AttitudeOutput
from flightstack.control.cascade import Cascade
from flightstack.control.mixer import Mixer
from flightstack.control.params import (
    NOMINAL_HUMMINGBIRD,
    PARAM_SETS,
    AxisParams,
    ControlParams,
    NominalVehicle,
    PidAxisParams,
    UdeAxisParams,
    get_params,
)
from flightstack.control.pid import PidChannel
from flightstack.control.position import PositionController, PositionOutput
from flightstack.control.ude import UdeChannel, first_order_filter, internal_model_filter

__all__ = [
    "NOMINAL_HUMMINGBIRD",
    "PARAM_SETS",
    "AttitudeController",
    "AttitudeOutput",
    "AxisParams",
    "Cascade",
    "ControlParams",
    "Mixer",
    "NominalVehicle",
    "PidAxisParams",
    "PidChannel",
    "PositionController",
    "PositionOutput",
    "UdeAxisParams",
    "UdeChannel",
    "first_order_filter",
    "get_params",
    "internal_model_filter",
]
