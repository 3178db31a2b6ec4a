"""What a mission may ask of the vehicle: the limits the schema enforces, and the defaults.

A mission file that asks for more than these is refused at load time (``flightstack check``),
so a typo such as ``speed_m_s: 30`` never reaches a vehicle. The numbers are for the paper's
platform (AscTec Hummingbird with a PX4FLOW, indoors, with a safety pilot), chosen with
margin below what the airframe and the sensors can do; each line says why. docs/missions.md
lists them for users.
"""

from __future__ import annotations

import math

G_M_S2 = 9.80665

# ----------------------------------------------------------------------------- vehicle motion
# PX4FLOW measures at most about 4 rad/s of image flow; at the 0.7 m the paper flies that is
# about 2.8 m/s over ground, beyond which the position estimate saturates.
MAX_SPEED_M_S = 3.0
# Climb/descent: the sonar (about 10 Hz) must follow the height; a faster descent also risks
# a hard touchdown and the rotor's own downwash (vortex ring) on a small quadrotor.
MAX_CLIMB_SPEED_M_S = 1.0
MAX_DESCENT_SPEED_M_S = 0.7
# Total reference acceleration: 5 m/s^2 horizontally needs 27 deg of tilt, inside MAX_TILT.
MAX_ACCEL_M_S2 = 5.0
# Tilt a reference trajectory may demand (atan of horizontal over vertical specific force);
# the controllers saturate at a larger tilt, so this leaves them room to reject disturbances.
MAX_TILT_DEG = 30.0
MAX_TILT_RAD = math.radians(MAX_TILT_DEG)
# Heading changes: the paper's yaw loop is slow (T = 0.02 s, b = 0.02); 90 deg/s is gentle.
MAX_YAW_RATE_DEG_S = 90.0
MAX_YAW_RATE_RAD_S = math.radians(MAX_YAW_RATE_DEG_S)
MAX_YAW_ACCEL_DEG_S2 = 180.0  # so that even a small turn is not a yaw-torque spike
MAX_YAW_ACCEL_RAD_S2 = math.radians(MAX_YAW_ACCEL_DEG_S2)
# Relative turns (segment `turn`): the default rate is a third of the limit, a gentle turn.
DEFAULT_TURN_RATE_DEG_S = 30.0
# Position steps (segment `step`): the reference jumps, so the whole step is tracking error at
# once and the controllers saturate; these keep that saturation short (docs/missions.md).
MAX_STEP_XY_M = 1.0
MAX_STEP_Z_M = 0.5

# ----------------------------------------------------------------------------- altitude
# The PX4FLOW sonar reads 0.3 to 5 m; below 0.3 m it reads nothing useful (the dead zone the
# take-off and landing pass through). Flight segments stay 0.1 m above the dead zone.
SONAR_MIN_RANGE_M = 0.3
MIN_FLIGHT_ALTITUDE_M = 0.4
# Flow is scaled by the sonar distance: above the sonar's 5 m there is no position estimate.
MAX_FLIGHT_ALTITUDE_M = 4.5

# ----------------------------------------------------------------------------- geofence
# The planned trajectory keeps this far inside the fence, so ordinary tracking error does not
# trip the supervisor's geofence rule.
GEOFENCE_MARGIN_M = 0.2
# Default fence: a typical indoor flight arena (6 m x 6 m, 2.5 m high) around the take-off point.
DEFAULT_FENCE_HALF_WIDTH_M = 3.0
DEFAULT_FENCE_MAX_ALTITUDE_M = 2.5
# The largest fence we accept (the position estimate drifts; the paper's Case II, docs/paper.md).
MAX_FENCE_EXTENT_M = 100.0
MAX_FENCE_ALTITUDE_M = 10.0

# ----------------------------------------------------------------------------- mission time
# AscTec Hummingbird endurance is about 20 min on its stock battery.
MAX_MISSION_DURATION_S = 1200.0
MAX_LAPS = 100.0

# ----------------------------------------------------------------------------- defaults
DEFAULT_SPEED_M_S = 0.5  # goto, waypoints, line and approach legs
DEFAULT_CLIMB_SPEED_M_S = 0.5  # take-off: 0.7 m in about 2.3 s
DEFAULT_DESCENT_SPEED_M_S = 0.3  # land: touches down at 0.3 m/s
DEFAULT_ACCEL_M_S2 = 1.0  # how hard every segment speeds up and slows down
MIN_ACCEL_M_S2 = 0.05

# ----------------------------------------------------------------------------- landing
# The landing reference keeps descending below the take-off ground level (z = 0) down to this
# depth, so that on contact the position loop's thrust falls and touchdown is detected; the
# ground stops the vehicle, not the reference.
LAND_REF_FLOOR_M = 1.0
# Touchdown: thrust below this fraction of the hover thrust and |vz| below the speed, for the
# dwell time, once the reference has reached the ground (paper-free, PX4 land-detector style).
TOUCHDOWN_THRUST_FRAC = 0.75
TOUCHDOWN_MAX_VZ_M_S = 0.15
TOUCHDOWN_DWELL_S = 0.5
TOUCHDOWN_REF_HEIGHT_M = 0.05  # the reference must be within this of the ground (or below)

# ----------------------------------------------------------------------------- hold / resume
HOLD_BLEND_MIN_S = 1.0  # shortest stop when a hold or land-now freezes the reference
HOLD_STOP_ACCEL_M_S2 = 1.0  # the deceleration a hold plans with
RESUME_BLEND_MIN_S = 2.0  # shortest blend back onto the mission
RESUME_SPEED_M_S = 0.5  # the speed a resume blend plans with
RESUME_ACCEL_M_S2 = 0.8
RESUME_MAX_ACCEL_M_S2 = 1.5  # a blend longer than needed is fine; a harsh one is not
BLEND_MAX_S = 60.0

# ----------------------------------------------------------------------------- disturbances
MAX_DIST_ANGLE_DEG = 30.0  # added to roll/pitch references; above this the vehicle cannot hover
# Paper Sec 5.3.3 (b): 0.225 N m is 40% of the maximum attitude torque, so the maximum is 0.5625.
MAX_DIST_TORQUE_NM = 0.5625
MAX_DIST_FORCE_N = 10.0  # about 1.5 times the Hummingbird's weight
MAX_DIST_FREQUENCY_HZ = 50.0  # half the position loop's 100 Hz

# ----------------------------------------------------------------------------- simulation
MAX_WIND_M_S = 10.0
MAX_MISMATCH_FRAC = 0.5  # +-50%: the spread between published Hummingbird models (docs/vehicle.md)
MAX_PAYLOAD_KG = 0.2  # paper Sec 1: the Hummingbird's payload limit is about 200 g
