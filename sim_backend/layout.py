"""Index layout of the flat arrays the plant kernels share with :class:`sim_backend.sim.Simulation`.

The kernel keeps the whole simulator state in three arrays so one call can run
thousands of plant steps: ``S`` (float64 state), ``I`` (int64 state and counters) and ``P``
(float64 parameters, constant during a flight). The C port in ``_cplant.c`` repeats these
constants as ``#define``; :mod:`sim_backend.native` refuses a build whose constants differ.
Output rows (``OUT``) are one sample each: ``[kind, t_s, values...]``.
"""

from __future__ import annotations

# ----------------------------------------------------------------------------- S: float state
# Rigid body + rotors, the RK4 state vector: pos NED (3), vel NED (3), q_ned_frd (4), rate FRD (3),
# rotor speeds 1..4 (4).
X_POS = 0
X_VEL = 3
X_Q = 6
X_W = 10
X_ROTOR = 13
NX = 17

S_CMD = 17  # 4: rotor speed commands in motor mode (already clamped), rad/s
S_SP = 21  # 6: attitude mode setpoint roll, pitch, yaw, thrust_n, yaw_rate_ff, has_yaw_rate_ff
S_FC_OUT = 27  # 4: rotor speeds last commanded by the vehicle firmware
S_GUST = 31  # 3: gust velocity NED
S_BAT_USED_AH = 34
S_BAT_V = 35  # terminal voltage
S_BAT_GAIN = 36  # speed gain (V / V_full) ** exponent
S_TOUCHDOWN_SPEED = 37  # last touchdown vertical speed, m/s (nan before the first)
S_HARD_SPEED = 38  # touchdown speed of the (first) hard landing, nan if none
S_GYRO_BIAS = 39  # 3
S_ACC_BIAS = 42  # 3
S_ATT_ERR = 45  # 3: AHRS roll, pitch, yaw error on top of the turn-on error (walk / heading drift)
S_IMU = 48  # 9: latest IMU measurement roll, pitch, yaw, p, q, r, ax, ay, az (the firmware reads it)
S_FLOW_ACC = 57  # 5: integrated flow x, y and flow-gyro x, y, z since the last flow sample
S_FLOW_W2DT = 62  # integral of (p^2 + q^2) dt since the last flow sample
S_FLOW_T_LAST = 63  # time of the last flow sample
S_FLOW_GYRO_BIAS = 64  # 3
S_SONAR_LAST = 67  # latest sonar reading as reported (-1: none yet)
S_THRUST = 68  # total rotor thrust at the last step, N
S_DIST_EPOCH = 69  # sim time of disturbance time 0
S_MASS = 70  # current true mass (changes with the payload), kg
S_SPEC_FORCE = 71  # 3: specific force FRD at the last IMU sample (truth)
S_ATT_BIAS = 74  # 3: AHRS turn-on roll, pitch, yaw (heading) error
S_IMU_OUT = 80  # 9: the IMU sample last handed to the stack (imu_frozen repeats it)
NS = 96

# ----------------------------------------------------------------------------- I: int state
I_STEP = 0  # plant steps taken; sim time = I_STEP * dt
I_ON_GROUND = 1
I_HARD = 2
I_ARMED = 3
I_MODE = 4  # MODE_MOTOR | MODE_ATTITUDE
I_NRM = 5  # next unread index in the normal-noise buffer
I_FAULT_FLOW = 6
I_FAULT_SONAR = 7
I_FAULT_IMU = 8
I_TOUCHDOWNS = 9
I_FC_FORCE = 10  # run the firmware at the next step regardless of its schedule
I_DROPPED_NRM = 11  # kernel ran out of noise (must stay 0: the caller refills ahead)
I_FAULT_SONAR_STUCK = 12  # sonar repeats its last reading
I_FAULT_SONAR_SPIKE = 13  # burst of spikes far from the truth (P_SPIKE_BURST_PROB per reading)
I_FAULT_FLOW_DEGRADE = 14  # flow quality 0..50 and noisier flow
I_FAULT_IMU_FROZEN = 15  # the stack's IMU stream repeats one sample (fresh timestamps)
I_FAULT_IMU_BIAS = 16  # P_GYRO_JUMP / P_ACC_JUMP added to the IMU's rates / specific force
I_FAULT_MOTOR = 17  # 0: none; k (1..4): rotor k reaches only P_MOTOR_SPEED_SCALE of its speed
I_FAULT_SIDE_FORCE = 18  # P_SIDE_FORCE added to the external force
NI = 24

MODE_MOTOR = 0
MODE_ATTITUDE = 1

# ----------------------------------------------------------------------------- P: parameters
P_DT = 0
P_G = 1
P_MASS0 = 2  # true mass before any payload change
P_IXX = 3
P_IYY = 4
P_IZZ = 5
P_KF = 6
P_KM = 7
P_ARM = 8
P_JROT = 9
P_TAU_UP = 10
P_TAU_DOWN = 11
P_WMIN = 12
P_WMAX = 13
P_ROTOR_DRAG = 14
P_CD_XY = 15
P_CD_Z = 16
P_HARD_SPEED = 17
P_PAYLOAD_T = 18  # inf: none
P_PAYLOAD_M = 19
P_WIND = 20  # 3
P_GUST_SIGMA = 23
P_GUST_TAU = 24
P_BAT_ENABLED = 25
P_BAT_CELLS = 26
P_BAT_CAP_AH = 27
P_BAT_R = 28
P_BAT_I_HOVER = 29
P_BAT_I_IDLE = 30
P_BAT_W3_HOVER = 31  # sum of w^3 at true hover (current scaling reference)
P_BAT_EXP = 32
P_BAT_USED0_AH = 33
P_R_IMU = 34  # samples per plant step (rate * dt)
P_R_FLOW = 35
P_R_SONAR = 36
P_R_BAT = 37
P_R_FC = 38
P_ATT_NOISE = 39
P_ATT_WALK = 40
P_ATT_TAU = 41
P_RATE_NOISE = 42
P_RATE_WALK = 43
P_ACC_NOISE = 44
P_ACC_WALK = 45
P_HEADING = 46
P_FLOW_NOISE = 47
P_FLOW_HGAIN = 48
P_FLOW_QGAIN = 49
P_FLOW_GYRO_NOISE = 50
P_FLOW_MIN_D = 51
P_FLOW_QRATE = 52
P_TEXTURE = 53
P_LIGHTING = 54
P_SONAR_NOISE = 55
P_SONAR_SPIKE = 56
P_SONAR_MIN = 57
P_SONAR_MAX = 58
P_SONAR_BELOW = 59
P_BAT_NOISE = 60
P_RATE = 61  # plant steps per second (1 / P_DT); sim time = I_STEP / P_RATE
P_SPIKE_BURST_PROB = 62  # sonar_spike fault: share of in-range readings that are spikes
P_MOTOR_SPEED_SCALE = 63  # motor_efficiency fault: sqrt(thrust fraction) on the faulted rotor
P_GYRO_JUMP = 64  # 3: imu_bias_jump fault, gyro bias step FRD, rad/s
P_ACC_JUMP = 67  # 3: imu_bias_jump fault, accelerometer bias step FRD, m/s^2
P_SIDE_FORCE = 70  # 3: side_force fault, external force NED, N (0 when inactive)
NP = 80

# ----------------------------------------------------------------------------- D: force disturbances
# One row per force disturbance: axis (0 N, 1 E, 2 D), kind (0 step, 1 sinusoid), start_s, end_s,
# magnitude_n, amplitude_n, frequency_hz, phase_rad.
ND = 8
KIND_STEP = 0
KIND_SIN = 1

# ----------------------------------------------------------------------------- OUT: samples
OUT_IMU = 0  # t, roll, pitch, yaw, p, q, r, ax, ay, az
OUT_FLOW = 1  # t, integration_time, ix, iy, gx, gy, gz, distance, quality
OUT_RANGE = 2  # t, distance
OUT_BATTERY = 3  # t, voltage, remaining_frac
OUT_WIDTH = 11
OUT_ROWS_PER_STEP = 4  # at most one sample of each kind per plant step

# Upper bound on normal draws per plant step (gust 3, IMU 9 + bias walks 9, flow 6, sonar 3,
# battery 1 = 31); the caller keeps at least this many per step in the buffer.
NRM_PER_STEP = 32
