# Smoke campaign: about 50 short flights that `make test` flies (tests/integration/sweep).
# It exercises every part of `flightstack sweep` cheaply: two base missions, a grid (the two
# estimators), Sobol draws over the true vehicle, wind, sensors and faults, and a simulator
# override no mission key names (motor time constant).
# Flights: 2 missions x 2 estimators x 12 draws = 48.
name: smoke
description: Quick spread over mass, inertia, thrust constant, wind, sensor noise and faults.
missions:
  - ../examples/takeoff_land.yaml
  - ../default.yaml
base_seed: 7
sampling: sobol
samples: 12
flight_margin_s: 15
keep_logs: {failures: true, worst: 3}
parameters:
  estimator: {grid: [paper, fused]}
  mass_frac: {uniform: [-0.26, 0.07]}        # 0.50 .. 0.72 kg on the 0.675 kg nominal
  inertia_frac: {uniform: [-0.4, 0.4]}
  thrust_constant_frac: {uniform: [-0.2, 0.2]}
  motor_tau_frac: {uniform: [0.0, 1.0]}
  wind_north_m_s: {normal: {mean: 0.0, sigma: 0.5, low: -1.5, high: 1.5}}
  sensor_noise_scale: {log_uniform: [0.5, 2.0]}
  fault: {choice: [none, none, flow_loss, sonar_loss]}
  fault_start_s: {uniform: [4.0, 6.0]}
  fault_duration_s: {uniform: [0.5, 2.0]}
