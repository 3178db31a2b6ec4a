# Paper Sec 5.3.5, Case V: the UDE against the PID, hovering at 0.7 m under a sinusoidal
# disturbance of 5 deg at 0.1 Hz added to the x and y controllers' outputs (pitch and roll
# references) from 10 s on, for a flight of more than 130 s. Parameters: the Case V set
# (paper_case5: UDE k = 0.09, lambda = 0.7, T = 0.0118 s with the eq 49 filter; PID of
# Table 5). This file flies the Table 5 PID position loops.
# The PID keeps a periodic error of roughly 0.8 m peak (paper Fig 16; docs/paper.md#physics-checks): the
# limits only check that it stays stable (RMSE over 60-140 s under 1 m) and inside the fence;
# compare the log with case5_ude.yaml's (flightstack report --compare).
# Timeline: take-off 0-2.3 s, hover 2.3-142.3 s (disturbed 10-142 s), land.
name: case5_pid
description: Paper Case V with the Table 5 PID position loops, 5 deg 0.1 Hz sinusoid on x and y.
vehicle: hummingbird
sensors: default
controller: {position: pid, attitude: ude, params: paper_case5, feedforward: paper}
estimator: {mode: paper}
segments:
  - takeoff: {altitude_m: 0.7}
  - hover: {duration_s: 140}
  - land: {}
disturbances:
  - {name: case5_x, point: pitch_ref, kind: sinusoid, start_s: 10, end_s: 142, amplitude_deg: 5, frequency_hz: 0.1}
  - {name: case5_y, point: roll_ref, kind: sinusoid, start_s: 10, end_s: 142, amplitude_deg: 5, frequency_hz: 0.1}
expect:
  no_failsafe: true
  window_s: [60, 140]
  rmse_m: {x: 1.0, y: 1.0}
