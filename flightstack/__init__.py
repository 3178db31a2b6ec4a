"""flightstack: GPS-denied quadrotor flight stack with UDE control.

Method: "Uncertainty and Disturbance Estimator-Based Robust Trajectory Tracking Control for a
Quadrotor in a GPS-Denied Environment" (see docs/paper.md). SI units, NED world, FRD body.
"""

__version__ = "0.1.0"
