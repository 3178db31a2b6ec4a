# Paper Sec 5.3.4, Case IV: track a circle of 1.6 m diameter at z = -0.7 m, yaw 0.
# The paper does not give the period. We fly 15 s per lap: 0.34 m/s and 0.14 m/s^2
# centripetal (0.8 deg of tilt), well inside what the Hummingbird and the PX4FLOW (about
# 2.8 m/s at 0.7 m) allow, and the period of docs/paper.md's feed-forward check.
# Paper (Table 3): RMSE x 0.033, y 0.036, z 0.020 m; AVME x 0.119, y 0.116, z 0.067 m.
# Limits: RMSE about twice the paper's (the paper's feed-forward is weak: docs/paper.md#feed-forward),
# AVME 50% above; truth vs reference under 0.15 m.
# Timeline: take-off 0-2.3 s, hover to 5.3 s, approach to the circle's north point
# 5.3-8.1 s, three laps 8.1-53.7 s (full speed from 8.7 s to 53.1 s), hover to 56.7 s,
# land; measured 10-53 s.
name: case4_circle
description: Paper Case IV, three laps of a 1.6 m circle at 0.7 m, 15 s per lap.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: paper}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 3}
  - circle:
      name: circle
      centre: {x_m: 0.0, y_m: 0.0}
      diameter_m: 1.6
      period_s: 15
      laps: 3
      direction: ccw
      start_angle_deg: 0
      yaw_deg: 0
      approach_speed_m_s: 0.4
  - hover: {duration_s: 3}
  - land: {}
expect:
  no_failsafe: true
  window_s: [10, 53]
  rmse_m: {x: 0.070, y: 0.070, z: 0.030}
  max_error_m: {x: 0.18, y: 0.18, z: 0.10}
  rmse_true_m: {x: 0.15, y: 0.15, z: 0.15}
