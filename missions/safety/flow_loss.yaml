# Safety scenario (issue 9): the PX4FLOW's flow quality drops to 0 for 3 s in the middle of
# a hover (poor texture, lights off). The estimator reports unhealthy, the supervisor's
# estimator_unhealthy failsafe holds and then lands; the vehicle lands inside the fence.
# `expect: failsafe:` names that failsafe, so `flightstack run` exits 0 when it happens
# (and no other), 1 otherwise.
# Timeline: take-off 0-2.3 s, hover 2.3-32.3 s (flow lost 15-18 s), land (not reached:
# the failsafe lands first).
name: flow_loss
description: Flow quality lost for 3 s mid-flight; expects the estimator_unhealthy failsafe to hold, then land.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 30}
  - land: {}
geofence:
  x_m: [-2.0, 2.0]
  y_m: [-2.0, 2.0]
  max_altitude_m: 2.0
faults:
  - {name: flow_loss, start_s: 15.0, end_s: 18.0}
expect:
  failsafe: estimator_unhealthy
  events:
    - {event: mode, detail: "->hold", window_s: [15.0, 19.0]}
    - {event: mode, detail: "->land", window_s: [15.0, 30.0]}
