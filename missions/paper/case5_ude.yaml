# Paper Sec 5.3.5, Case V: the UDE against the PID, hovering at 0.7 m under a sinusoidal
# disturbance of 5 deg at 0.1 Hz added to the x and y controllers' outputs (pitch and roll
# references) from 10 s on, for a flight of more than 130 s. Parameters: the Case V set
# (paper_case5: UDE k = 0.09, lambda = 0.7, T = 0.0118 s with the eq 49 filter; PID of
# Table 5). This file flies the UDE position loops with the eq 49 internal-model filter.
# The UDE with the eq 49 filter (w = 0.2 pi, Q = 1) cancels the sinusoid: RMSE over 60-140 s
# (after the slow 11 s transient) at most 0.10 m in x and y; the PID (case5_pid.yaml) keeps a
# periodic error of about 0.8 m peak (paper Fig 16; docs/paper.md#physics-checks).
# Timeline: take-off 0-2.3 s, hover 2.3-142.3 s (disturbed 10-142 s), land.
name: case5_ude
description: Paper Case V with the UDE position loops with the eq 49 internal-model filter, 5 deg 0.1 Hz sinusoid on x and y.
vehicle: hummingbird
sensors: default
controller: {position: ude, attitude: ude, params: paper_case5, feedforward: paper}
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
  rmse_m: {x: 0.10, y: 0.10}
