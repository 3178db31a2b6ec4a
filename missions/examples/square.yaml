# A 2 m square at 1 m altitude, facing along each side (yaw turns at the corners happen
# while the vehicle rests there, at most 90 deg/s). Uses the fused estimator and the
# physical feed-forward, the everyday choice for trajectories.
name: square
description: A 2 m square at 1 m, 0.5 m/s, heading along each side.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: physical}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 1.0}
  - hover: {duration_s: 2}
  - goto: {name: leg_north, x_m: 2.0, y_m: 0.0, speed_m_s: 0.5, yaw_deg: 0}
  - hover: {duration_s: 1, yaw_deg: 90}
  - goto: {name: leg_east, x_m: 2.0, y_m: 2.0, speed_m_s: 0.5}
  - hover: {duration_s: 1, yaw_deg: 180}
  - goto: {name: leg_south, x_m: 0.0, y_m: 2.0, speed_m_s: 0.5}
  - hover: {duration_s: 1, yaw_deg: -90}
  - goto: {name: leg_west, x_m: 0.0, y_m: 0.0, speed_m_s: 0.5}
  - hover: {duration_s: 2, yaw_deg: 0}
  - land: {descent_speed_m_s: 0.3}
geofence:
  x_m: [-1.5, 3.5]
  y_m: [-1.5, 3.5]
  max_altitude_m: 2.0
expect:
  no_failsafe: true
  rmse_m: {x: 0.10, y: 0.10, z: 0.05}
  max_error_m: {x: 0.30, y: 0.30, z: 0.15}
