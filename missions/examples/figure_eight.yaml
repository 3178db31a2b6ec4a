# Two figure eights, 2.4 m long and 1.2 m wide, 20 s each, at 0.8 m: up to 0.53 m/s and
# 0.25 m/s^2. The eight starts and ends at its centre (the crossing point).
name: figure_eight
description: Two 2.4 m x 1.2 m figure eights at 0.8 m, 20 s each.
controller: {position: ude, attitude: ude, params: paper, feedforward: physical}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 0.8}
  - hover: {duration_s: 2}
  - figure_eight:
      name: eight
      centre: {x_m: 0.0, y_m: 0.0}
      length_m: 2.4
      width_m: 1.2
      axis_deg: 0
      period_s: 20
      laps: 2
  - hover: {duration_s: 2}
  - land: {}
expect:
  no_failsafe: true
  rmse_m: {x: 0.10, y: 0.10, z: 0.05}
