# The tuned set against the paper set on the robustness campaign's spread (docs/control.md):
#   nice -n 10 flightstack sweep missions/campaigns/tuned_vs_paper.yaml --out runs/tuned_vs_paper
#   flightstack sweep report runs/tuned_vs_paper
# Same parameter ranges and faults as robustness.yaml; the parameter set is a grid, so both sets
# fly exactly the same draws (vehicle, sensors, wind, faults, seed). UDE position loop only (the
# tracking PID shares the position controller's landing, so it is not a separate question here).
# Flights: 1 mission x 2 parameter sets x 96 Sobol draws = 192 (about 75 worker-minutes).
name: tuned_vs_paper
description: >
  paper vs tuned_hummingbird, UDE position loop, over the robustness campaign's Hummingbird
  spread, wind, sensors and faults.
missions:
  - ../default.yaml
base_seed: 2026
sampling: sobol
samples: 96
flight_margin_s: 20
keep_logs: {failures: true, worst: 5}
parameters:
  param_set: {grid: [paper, tuned_hummingbird]}
  position_law: {grid: [ude]}
  mass_frac: {uniform: [-0.2593, 0.0667]}
  inertia_frac: {uniform: [-0.4, 0.4]}
  thrust_constant_frac: {uniform: [-0.4, 0.4]}
  moment_constant_frac: {uniform: [-0.4, 0.4]}
  motor_tau_frac: {uniform: [-0.3, 1.0]}
  sensor_noise_scale: {log_uniform: [0.5, 2.0]}
  sensor_bias_scale: {log_uniform: [0.5, 2.0]}
  flow_latency_s: {uniform: [0.01, 0.04]}
  floor_texture_norm: {uniform: [0.3, 1.0]}
  wind_north_m_s: {normal: {mean: 0.0, sigma: 0.7, low: -2.0, high: 2.0}}
  wind_east_m_s: {normal: {mean: 0.0, sigma: 0.7, low: -2.0, high: 2.0}}
  gust_sigma_m_s: {uniform: [0.0, 0.4]}
  side_force_n: {uniform: [-0.5, 0.5]}
  side_force_start_s: {uniform: [4.0, 20.0]}
  side_force_duration_s: {uniform: [1.0, 6.0]}
  payload_mass_kg: {uniform: [-0.04, 0.08]}
  payload_t_s: {uniform: [4.0, 20.0]}
  fault:
    choice: [none, none, none, none, flow_loss, sonar_loss, imu_loss, link_loss, loop_freeze, rc_loss,
             sonar_stuck, sonar_spike, flow_quality_collapse, imu_frozen, imu_bias_jump, motor_efficiency,
             side_force, gusts]
  fault_start_s: {uniform: [4.0, 20.0]}
  fault_duration_s: {log_uniform: [0.2, 4.0]}
