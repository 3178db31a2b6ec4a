# AscTec Pelican as RotorS models it: one vehicle file is all another airframe needs
# (docs/vehicle.md: what each key is, its SI unit and where it is read).
#
# Source: ethz-asl/rotors_simulator, rotors_description/urdf/pelican.xacro (RotorS's own
# placeholder values, marked "update these params when identifying the model": measure yours).
# Idle speed: the AscTec Autopilot SDK's direct motor command range on the Hummingbird and
# Pelican, 1100..8600 rpm (sdkio.h); 1100 rpm = 115.19 rad/s.
#
# Use it from a mission with `vehicle: vehicles/pelican.yaml` (relative to the mission file).
name: pelican
layout: "+"                     # rotor 1 front, 2 right, 3 rear, 4 left; 1 and 3 clockwise
mass_kg: 1.04                   # xacro mass 1.0 (body) + 4 x mass_rotor 0.01
inertia_xx_kg_m2: 0.01          # xacro body_inertia ixx
inertia_yy_kg_m2: 0.01          # iyy
inertia_zz_kg_m2: 0.02          # izz
arm_length_m: 0.21              # arm_length
thrust_coeff_n_s2: 9.9865e-06   # motor_constant: rotor thrust = k_f w^2, N/(rad/s)^2
moment_coeff_nm_s2: 1.59784e-07 # moment_constant 0.016 m x motor_constant: drag torque = k_M w^2
rotor_speed_min_rad_s: 115.19   # idle while armed (AscTec SDK 1100 rpm)
rotor_speed_max_rad_s: 838.0    # max_rot_velocity
motor_tau_up_s: 0.0125          # time_constant_up
motor_tau_down_s: 0.025         # time_constant_down
