# A lawn-mower survey of a 3 m x 2 m area at 1.2 m: three 3 m passes 1 m apart, resting
# 2 s at every waypoint (take a picture there), then home. Waypoints stop at each point.
name: waypoint_survey
description: Lawn-mower survey of a 3 m x 2 m area at 1.2 m with a 2 s dwell at each waypoint.
controller: {position: ude, attitude: ude, params: paper, feedforward: physical}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 1.2}
  - waypoints:
      name: survey
      speed_m_s: 0.6
      dwell_s: 2.0
      points:
        - {x_m: 0.0, y_m: 0.0}
        - {x_m: 3.0, y_m: 0.0}
        - {x_m: 3.0, y_m: 1.0}
        - {x_m: 0.0, y_m: 1.0}
        - {x_m: 0.0, y_m: 2.0}
        - {x_m: 3.0, y_m: 2.0}
        - {x_m: 0.0, y_m: 0.0, altitude_m: 0.8}
  - hover: {duration_s: 2}
  - land: {}
geofence:
  x_m: [-1.0, 4.0]
  y_m: [-1.0, 3.0]
  max_altitude_m: 2.0
expect:
  no_failsafe: true
  rmse_m: {x: 0.12, y: 0.12, z: 0.06}
