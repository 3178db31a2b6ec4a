# A 10-minute hover: what the memory benchmark flies (peak RSS must stay flat with flight
# length) and a soak test for the estimator's drift. Mission time 0 = take-off start.
name: long_hover
description: Take off to 0.7 m, hover for 10 minutes, land.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 600}
  - land: {}
expect:
  no_failsafe: true
  rmse_m: {x: 0.05, y: 0.05, z: 0.05}
