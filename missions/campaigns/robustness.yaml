# Robustness campaign (docs/robustness.md is generated from its results):
#   flightstack sweep missions/campaigns/robustness.yaml --workers 2 --out runs/robustness
#   flightstack sweep report runs/robustness --markdown docs/robustness.md
# The true vehicle is spread over the AscTec Hummingbird range published in the literature the
# docs cite (mass 0.50-0.72 kg: RotorPy's 0.500 kg Hummingbird to the paper's 0.675 kg with
# sensors plus a small payload; inertia and rotor thrust constant +-40 % around the RotorS
# values), with every fault kind, both estimators and both position laws.
# Flights: 1 mission x 2 estimators x 2 position laws x 512 Sobol draws = 2048.
name: robustness
description: >
  Hummingbird parameter spread (mass, inertia, thrust and moment constants, motor lag), wind,
  side force, payload change, sensor noise/bias/latency, floor texture and every fault kind;
  paper and fused estimators x UDE and PID position loops.
missions:
  - ../default.yaml
base_seed: 2026
sampling: sobol
samples: 512
flight_margin_s: 20
keep_logs: {failures: true, worst: 20}
parameters:
  estimator: {grid: [paper, fused]}
  position_law: {grid: [ude, pid]}
  attitude_law: {choice: [ude, ude, ude, pid]}
  # the true vehicle vs the 0.675 kg nominal model the controllers use
  mass_frac: {uniform: [-0.2593, 0.0667]}       # 0.50 .. 0.72 kg
  inertia_frac: {uniform: [-0.4, 0.4]}
  thrust_constant_frac: {uniform: [-0.4, 0.4]}
  moment_constant_frac: {uniform: [-0.4, 0.4]}
  motor_tau_frac: {uniform: [-0.3, 1.0]}
  # sensors
  sensor_noise_scale: {log_uniform: [0.5, 2.0]}
  sensor_bias_scale: {log_uniform: [0.5, 2.0]}
  flow_latency_s: {uniform: [0.01, 0.04]}
  floor_texture_norm: {uniform: [0.3, 1.0]}
  # environment
  wind_north_m_s: {normal: {mean: 0.0, sigma: 0.7, low: -2.0, high: 2.0}}
  wind_east_m_s: {normal: {mean: 0.0, sigma: 0.7, low: -2.0, high: 2.0}}
  gust_sigma_m_s: {uniform: [0.0, 0.4]}
  side_force_n: {uniform: [-0.5, 0.5]}
  side_force_start_s: {uniform: [4.0, 20.0]}
  side_force_duration_s: {uniform: [1.0, 6.0]}
  payload_mass_kg: {uniform: [-0.04, 0.08]}
  payload_t_s: {uniform: [4.0, 20.0]}
  # faults: every kind the mission schema has (each with its default magnitude), about a fifth of
  # the flights fault-free
  fault:
    choice: [none, none, none, none, flow_loss, sonar_loss, imu_loss, link_loss, loop_freeze, rc_loss,
             sonar_stuck, sonar_spike, flow_quality_collapse, imu_frozen, imu_bias_jump, motor_efficiency,
             side_force, gusts]
  fault_start_s: {uniform: [4.0, 20.0]}
  fault_duration_s: {log_uniform: [0.2, 4.0]}
