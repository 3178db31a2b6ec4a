# Paper Sec 5.3.2, Case II: hover at x = y = 0, z = -0.7 m, yaw 0 for about 60 s.
# Paper (Table 3, estimate vs reference): RMSE x 0.030, y 0.038, z 0.017 m; AVME x 0.105,
# y 0.109, z 0.045 m; inside a 0.1 m circle. The RMSE limits are the paper's own figures
# (issue 4: no worse than the paper); AVME with a 50% margin; truth vs reference under
# 0.15 m (the flow-integration drift the paper could not see).
# Timeline (mission time): take-off 0-2.3 s, hover 2.3-62.3 s, land; measured 5-62 s.
name: case2_hover
description: Paper Case II, a 60 s hover at 0.7 m on the paper's estimator and UDE loops.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: paper}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 60}
  - land: {}
expect:
  no_failsafe: true
  window_s: [5, 62]
  rmse_m: {x: 0.030, y: 0.038, z: 0.017}
  max_error_m: {x: 0.16, y: 0.16, z: 0.07}
  rmse_true_m: {x: 0.15, y: 0.15, z: 0.15}
