# The position loop freezes for 0.8 s mid-hover (fault `loop_freeze`: the loop stops ticking).
# (A loop silent for 1 s or more ends the flight through the safe path: see docs/safety.md.)
# The watchdog, which runs the safety supervisor independently of that loop, must drop
# autonomy within the supervisor's position_loop_timeout_s (0.1 s) and hand the vehicle to the
# pilot (in the simulator: the scripted pilot holding height with centred sticks). The pilot
# then cycles the switch (take over, release) so the gate can re-engage; the mission lands.
name: loop_freeze
description: Position loop frozen for 0.8 s; autonomy dropped, pilot hands back, mission completes.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper, feedforward: paper}
estimator: {mode: fused}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 20}
  - land: {}
geofence:
  x_m: [-2.0, 2.0]
  y_m: [-2.0, 2.0]
  max_altitude_m: 2.0
faults:
  - {name: loop_freeze, start_s: 10.0, end_s: 10.8}
pilot:
  - {t_s: 12.0, action: take_over}
  - {t_s: 14.0, action: release}
expect:
  failsafe: loop_stalled
  events:
    - {event: mode, detail: "->manual", window_s: [10.0, 10.2]}
