# What `make run` flies (docs/missions.md explains every key).
# Timeline (mission time, 0 = take-off start): take-off 0-2.3 s, hover to 5.3 s, the square
# 5.3-22.3 s (four 1 m legs at 0.4 m/s, 1 s rest at each corner), hover to 25.3 s, land;
# the landing reference reaches the ground at about 28.0 s.
name: default
description: >
  Take off to 0.7 m, hover, fly a 1 m square at 0.4 m/s, hover, land. About 30 s.
vehicle: hummingbird
sensors: default
controller:
  position: ude
  attitude: ude
  params: paper
  feedforward: physical  # the paper's law feeds r_ddot forward 58x too weakly (docs/paper.md#feed-forward)
estimator:
  mode: fused
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 3}
  - waypoints:
      name: square
      speed_m_s: 0.4
      dwell_s: 1.0
      points:
        - {x_m: 1.0, y_m: 0.0}
        - {x_m: 1.0, y_m: 1.0}
        - {x_m: 0.0, y_m: 1.0}
        - {x_m: 0.0, y_m: 0.0}
  - hover: {duration_s: 3}
  - land: {}
geofence:
  x_m: [-2.0, 3.0]
  y_m: [-2.0, 3.0]
  max_altitude_m: 2.0
expect:
  no_failsafe: true
  # Over the hover and the square (the rows in mission mode), estimate vs reference.
  rmse_m: {x: 0.06, y: 0.06, z: 0.05}
  max_error_m: {x: 0.20, y: 0.20, z: 0.20}
  rmse_true_m: {x: 0.10, y: 0.10, z: 0.10}
