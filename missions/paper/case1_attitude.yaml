# Paper Sec 5.3.1, Case I: attitude stabilisation (roll, pitch and yaw references 0).
# Flown as a hover at 0.7 m with the paper's UDE loops; the figures that matter are the
# attitude errors (Table 3: RMSE roll 0.197, pitch 0.145, yaw 0.088 deg; AVME 0.560,
# 0.430, 0.235 deg). Limits are twice the paper's RMSE and about twice its AVME (three times
# for yaw): the default sensor profile alone adds 0.1 deg of attitude noise.
# Timeline (mission time): take-off 0-2.3 s, hover 2.3-42.3 s, land; measured 10-40 s.
name: case1_attitude
description: Paper Case I, attitude stabilisation during a 40 s hover at 0.7 m.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: paper}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 40}
  - land: {}
expect:
  no_failsafe: true
  window_s: [10, 40]
  rmse_deg: {roll: 0.40, pitch: 0.30, yaw: 0.20}
  max_error_deg: {roll: 1.2, pitch: 0.9, yaw: 0.75}
