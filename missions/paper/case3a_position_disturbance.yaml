# Paper Sec 5.3.3 (a), Case III(a): step input disturbances added to the position
# controllers' outputs during an 80 s hover at 0.7 m: 8 deg on the x controller's output
# (the pitch reference) from 10 to 40 s, and on the y controller's output (the roll
# reference) from 25 to 55 s.
# Paper: peaks -0.566 m (10 s), 0.634 m (40 s) in x, 0.670 m (25 s), -0.634 m (55 s) in y;
# recovery within 5 s. Signs: +8 deg pitch (nose up) pushes the vehicle to -x, +8 deg roll
# to +y, which gives the paper's signs. Limits: peaks within 25% of 0.566-0.670 m, recovery
# (1 s moving average of |error| back under 0.1 m) within 5 s of each edge; steady-state
# RMSE over the paper's windows (Table 3) with a 50% margin.
# Mission time is 0 at take-off start and the disturbance times are the paper's: take-off
# takes 2.3 s, so the vehicle has hovered 7.7 s when the first step comes.
# Timeline: take-off 0-2.3 s, hover 2.3-80.3 s, land.
name: case3a_position_disturbance
description: Paper Case III(a), 8 deg steps on the x and y position controllers' outputs.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: paper}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 78}
  - land: {}
disturbances:
  - {name: case3a_x, point: pitch_ref, kind: step, start_s: 10, end_s: 40, magnitude_deg: 8}
  - {name: case3a_y, point: roll_ref, kind: step, start_s: 25, end_s: 55, magnitude_deg: 8}
expect:
  no_failsafe: true
  disturbances:
    - {min_peak_m: 0.42, max_peak_m: 0.84, max_recovery_s: 5.0}
  limits:
    - window_s: [20, 25]
      rmse_m: {x: 0.066}
      rmse_deg: {pitch: 0.60}
    - window_s: [35, 40]
      rmse_m: {y: 0.070}
      rmse_deg: {roll: 0.72}
    - window_s: [60, 80]
      rmse_m: {z: 0.036}
      rmse_deg: {yaw: 0.36}
