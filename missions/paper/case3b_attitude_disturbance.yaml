# Paper Sec 5.3.3 (b), Case III(b): step torques of 0.225 N m (40% of the maximum) added to
# the attitude controllers' outputs during an 80 s hover at 0.7 m: on pitch from 10 to 40 s,
# on roll from 25 to 55 s.
# Paper: peaks 0.442 m (10 s), -0.480 m (40 s) in x, 0.518 m (25 s), -0.547 m (55 s) in y.
# Signs: a negative pitch torque (nose down) pushes the vehicle to +x, a positive roll
# torque to +y, which gives the paper's signs.
# The paper's platform (ESCs, program units) makes these peaks; a faithful linear model of
# our cascade gives about 0.11 m (docs/paper.md#physics-checks), so only stability and recovery are
# checked: peaks at most 25% above the paper's largest, recovery within 5 s, steady-state
# RMSE over the paper's windows (Table 3) with a 50% margin.
# Mission time as in Case III(a): disturbance times are the paper's, take-off takes 2.3 s.
# Timeline: take-off 0-2.3 s, hover 2.3-80.3 s, land.
name: case3b_attitude_disturbance
description: Paper Case III(b), 0.225 N m torque steps on the pitch and roll attitude controllers.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: paper}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 78}
  - land: {}
disturbances:
  - {name: case3b_pitch, point: tau_pitch, kind: step, start_s: 10, end_s: 40, magnitude_nm: -0.225}
  - {name: case3b_roll, point: tau_roll, kind: step, start_s: 25, end_s: 55, magnitude_nm: 0.225}
expect:
  no_failsafe: true
  disturbances:
    - {max_peak_m: 0.69, max_recovery_s: 5.0}
  limits:
    - window_s: [20, 25]
      rmse_m: {x: 0.056}
      rmse_deg: {pitch: 0.76}
    - window_s: [35, 40]
      rmse_m: {y: 0.066}
      rmse_deg: {roll: 0.73}
    - window_s: [60, 80]
      rmse_m: {z: 0.033}
      rmse_deg: {yaw: 0.22}
