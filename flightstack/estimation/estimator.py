"""PX4FLOW position estimator: the paper's pipeline (``paper``) and an IMU-fused Kalman filter (``fused``).

``Estimator(params)`` (or :func:`make_estimator`) builds the pipeline ``params.mode`` names;
both implement :class:`~flightstack.estimation.interface.PositionEstimator`, the calls the
runtime makes. Pure code: every method takes the time; nothing reads a clock or does I/O.

Where each part lives
---------------------
- :mod:`~flightstack.estimation.base`: :class:`Estimator`, the shared half (sample checks and
  counters, health, the take-off/ground calls, the estimate) and the contract a pipeline fills
  in; the flow and sonar conventions.
- :mod:`~flightstack.estimation.paper`: :class:`PaperEstimator` (paper Sec. 5.1.1: integrated
  flow for x, y; the sonar for z, differentiated for z_dot; a thrust model through the sonar's
  dead zone).
- :mod:`~flightstack.estimation.fused`: :class:`FusedEstimator` (a Kalman filter per NED axis on
  the IMU, updated by flow velocity and sonar height).
- :mod:`~flightstack.estimation.attitude` (NED acceleration, the IMU-rate history, the flow-gyro
  bias), :mod:`~flightstack.estimation.vertical` (the sonar-gated vertical filter, the floor, the
  thrust model), :mod:`~flightstack.estimation.integrity` (the monitors),
  :mod:`~flightstack.estimation.health`, :mod:`~flightstack.estimation.kalman` (one filter axis),
  :mod:`~flightstack.estimation.interface` (the runtime's interface, reasons and event names).
"""

from __future__ import annotations

from dataclasses import fields

from flightstack.core.errors import ConfigError
from flightstack.estimation.base import Estimator
from flightstack.estimation.fused import FusedEstimator
from flightstack.estimation.interface import (
    EVENT_INTEGRITY,
    EVENT_RESET,
    INTEGRITY_REASONS,
    REASON_DEAD_ZONE_TIMEOUT,
    REASON_FLOW_LOST,
    REASON_FLOW_LOW_QUALITY,
    REASON_IMU_STALE,
    REASON_INTEGRITY_PREFIX,
    REASON_NO_HEIGHT,
    REASON_NO_IMU,
    REASON_RANGE_LOST,
    PositionEstimator,
)
from flightstack.estimation.kalman import kf_predict as _kf_predict
from flightstack.estimation.kalman import kf_update_p as _kf_update_p
from flightstack.estimation.kalman import kf_update_v as _kf_update_v
from flightstack.estimation.paper import PaperEstimator
from flightstack.estimation.params import EstimatorParams

#: the pipeline class of each ``EstimatorParams.mode``
PIPELINES: dict[str, type[Estimator]] = {"paper": PaperEstimator, "fused": FusedEstimator}


def make_estimator(mode: str, **overrides: object) -> Estimator:
    """Build an :class:`Estimator` for ``mode`` ("paper" or "fused") with parameter overrides.

    Parameters
    ----------
    mode : str
        Estimator mode.
    **overrides
        Any :class:`EstimatorParams` field (units in the names); unknown names raise ConfigError.

    Returns
    -------
    Estimator
        A :class:`PaperEstimator` or a :class:`FusedEstimator`.
    """
    known = {f.name for f in fields(EstimatorParams)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(f"unknown estimator parameter(s): {', '.join(unknown)}", "estimator")
    params = EstimatorParams(mode=mode, **overrides)  # type: ignore[arg-type]
    return PIPELINES[params.mode](params)


__all__ = [
    "EVENT_INTEGRITY",
    "EVENT_RESET",
    "INTEGRITY_REASONS",
    "PIPELINES",
    "REASON_DEAD_ZONE_TIMEOUT",
    "REASON_FLOW_LOST",
    "REASON_FLOW_LOW_QUALITY",
    "REASON_IMU_STALE",
    "REASON_INTEGRITY_PREFIX",
    "REASON_NO_HEIGHT",
    "REASON_NO_IMU",
    "REASON_RANGE_LOST",
    "Estimator",
    "EstimatorParams",
    "FusedEstimator",
    "PaperEstimator",
    "PositionEstimator",
    "_kf_predict",
    "_kf_update_p",
    "_kf_update_v",
    "make_estimator",
]
