"""PX4FLOW position estimation (pure code, time passed in): ``paper`` and ``fused`` modes."""

from flightstack.estimation.estimator import Estimator, make_estimator
from flightstack.estimation.params import EstimatorParams

__all__ = ["Estimator", "EstimatorParams", "make_estimator"]
