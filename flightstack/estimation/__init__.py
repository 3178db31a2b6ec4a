"""PX4FLOW position estimation (pure code, time passed in): ``paper`` and ``fused`` pipelines."""

from flightstack.estimation.estimator import (
    Estimator,
    FusedEstimator,
    PaperEstimator,
    PositionEstimator,
    make_estimator,
)
from flightstack.estimation.params import EstimatorParams

__all__ = [
    "Estimator",
    "EstimatorParams",
    "FusedEstimator",
    "PaperEstimator",
    "PositionEstimator",
    "make_estimator",
]
