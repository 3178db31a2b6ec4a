# Safety scenario (issue 9): the safety pilot takes over in the middle of a circle, flies
# for 5 s, and hands back. The stack must stop commanding at once, wait while the pilot
# flies (the mission clock pauses), re-engage only when the gate passes (sticks centred,
# estimate healthy, inside the fence, attitude and speed within limits) and blend back onto
# the circle from wherever the pilot left the vehicle, without a jump.
# Pilot script (mission time; simulator backends, full stick = 20 deg of tilt): take over at
# 20 s while the circle carries the vehicle north-west at 0.34 m/s, brake (pitch up, roll
# right) for 1.5 s, push right for 1 s and stop it again for 1 s (about 0.3 m east), centre
# the sticks, release at 25 s.
# Timeline (nominal, before the pause): take-off 0-2.3 s, hover to 4.3 s, approach 4.3-7.1 s,
# three 15 s laps of a 1.6 m circle 7.1-52.7 s, hover, land.
name: override_circle
description: The pilot takes over mid-circle for 5 s and releases; the stack re-engages through the gate.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 2}
  - circle:
      name: circle
      diameter_m: 1.6
      period_s: 15
      laps: 3
      start_angle_deg: 0
      approach_speed_m_s: 0.4
  - hover: {duration_s: 3}
  - land: {}
geofence:
  x_m: [-4.0, 4.0]
  y_m: [-4.0, 4.0]
  max_altitude_m: 2.0
pilot:
  - {t_s: 20.0, action: take_over}
  - {t_s: 20.0, action: sticks, roll_norm: 0.04, pitch_norm: 0.06, throttle_norm: 0.52}
  - {t_s: 21.5, action: sticks, roll_norm: 0.10, throttle_norm: 0.52}
  - {t_s: 22.5, action: sticks, roll_norm: -0.10, throttle_norm: 0.52}
  - {t_s: 23.5, action: sticks, throttle_norm: 0.5}
  - {t_s: 25.0, action: release}
expect:
  no_failsafe: true
  events:
    - {event: mode, detail: "->manual", window_s: [20.0, 21.0]}
    - {event: mode, detail: "->mission", window_s: [25.0, 40.0]}
