/*
 * sim_backend._cplant: the simulator's inner loop in C (plant, motors, ground, battery, gusts,
 * force disturbances, the vehicle firmware and every sensor), one call per batch of plant steps.
 *
 * This is a line-by-line port of the pure-Python reference kernels in sim_backend/kernel.py,
 * dynamics.py, sensors.py and vehicle_fc.py: same operations in the same order, so with the same
 * libm the two agree to the last bit (tests/unit/sim/test_sim_native.py holds them together on
 * every code path). The Python files are the specification and carry the physics documentation;
 * change both together.
 *
 * Why C and not a JIT: the flight process must stay under 150 MB; a JIT (numba + LLVM) costs
 * ~120 MB of it. This module needs only the CPython headers, reads the numpy arrays through the
 * buffer protocol (no numpy headers) and holds the GIL, as the JIT did, so the state arrays are
 * never seen half-updated by another thread.
 *
 * Index constants must equal sim_backend/layout.py and vehicle_fc.py: layout() returns them and
 * sim_backend/native.py refuses to use the module if any differs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#ifndef CPLANT_SOURCE_SHA256
#define CPLANT_SOURCE_SHA256 "unknown"
#endif

/* ---------------------------------------------------------------- layout.py */
#define X_POS 0
#define X_VEL 3
#define X_Q 6
#define X_W 10
#define X_ROTOR 13
#define NX 17

#define S_CMD 17
#define S_SP 21
#define S_FC_OUT 27
#define S_GUST 31
#define S_BAT_USED_AH 34
#define S_BAT_V 35
#define S_BAT_GAIN 36
#define S_TOUCHDOWN_SPEED 37
#define S_HARD_SPEED 38
#define S_GYRO_BIAS 39
#define S_ACC_BIAS 42
#define S_ATT_ERR 45
#define S_IMU 48
#define S_FLOW_ACC 57
#define S_FLOW_W2DT 62
#define S_FLOW_T_LAST 63
#define S_FLOW_GYRO_BIAS 64
#define S_SONAR_LAST 67
#define S_THRUST 68
#define S_DIST_EPOCH 69
#define S_MASS 70
#define S_SPEC_FORCE 71
#define S_ATT_BIAS 74
#define S_IMU_OUT 80
#define NS 96

#define I_STEP 0
#define I_ON_GROUND 1
#define I_HARD 2
#define I_ARMED 3
#define I_MODE 4
#define I_NRM 5
#define I_FAULT_FLOW 6
#define I_FAULT_SONAR 7
#define I_FAULT_IMU 8
#define I_TOUCHDOWNS 9
#define I_FC_FORCE 10
#define I_DROPPED_NRM 11
#define I_FAULT_SONAR_STUCK 12
#define I_FAULT_SONAR_SPIKE 13
#define I_FAULT_FLOW_DEGRADE 14
#define I_FAULT_IMU_FROZEN 15
#define I_FAULT_IMU_BIAS 16
#define I_FAULT_MOTOR 17
#define I_FAULT_SIDE_FORCE 18
#define NI 24

#define MODE_MOTOR 0
#define MODE_ATTITUDE 1

#define P_DT 0
#define P_G 1
#define P_MASS0 2
#define P_IXX 3
#define P_IYY 4
#define P_IZZ 5
#define P_KF 6
#define P_KM 7
#define P_ARM 8
#define P_JROT 9
#define P_TAU_UP 10
#define P_TAU_DOWN 11
#define P_WMIN 12
#define P_WMAX 13
#define P_ROTOR_DRAG 14
#define P_CD_XY 15
#define P_CD_Z 16
#define P_HARD_SPEED 17
#define P_PAYLOAD_T 18
#define P_PAYLOAD_M 19
#define P_WIND 20
#define P_GUST_SIGMA 23
#define P_GUST_TAU 24
#define P_BAT_ENABLED 25
#define P_BAT_CELLS 26
#define P_BAT_CAP_AH 27
#define P_BAT_R 28
#define P_BAT_I_HOVER 29
#define P_BAT_I_IDLE 30
#define P_BAT_W3_HOVER 31
#define P_BAT_EXP 32
#define P_BAT_USED0_AH 33
#define P_R_IMU 34
#define P_R_FLOW 35
#define P_R_SONAR 36
#define P_R_BAT 37
#define P_R_FC 38
#define P_ATT_NOISE 39
#define P_ATT_WALK 40
#define P_ATT_TAU 41
#define P_RATE_NOISE 42
#define P_RATE_WALK 43
#define P_ACC_NOISE 44
#define P_ACC_WALK 45
#define P_HEADING 46
#define P_FLOW_NOISE 47
#define P_FLOW_HGAIN 48
#define P_FLOW_QGAIN 49
#define P_FLOW_GYRO_NOISE 50
#define P_FLOW_MIN_D 51
#define P_FLOW_QRATE 52
#define P_TEXTURE 53
#define P_LIGHTING 54
#define P_SONAR_NOISE 55
#define P_SONAR_SPIKE 56
#define P_SONAR_MIN 57
#define P_SONAR_MAX 58
#define P_SONAR_BELOW 59
#define P_BAT_NOISE 60
#define P_RATE 61
#define P_SPIKE_BURST_PROB 62
#define P_MOTOR_SPEED_SCALE 63
#define P_GYRO_JUMP 64
#define P_ACC_JUMP 67
#define P_SIDE_FORCE 70
#define NP 80

#define ND 8
#define KIND_STEP 0
#define KIND_SIN 1

#define OUT_IMU 0
#define OUT_FLOW 1
#define OUT_RANGE 2
#define OUT_BATTERY 3
#define OUT_WIDTH 11
#define OUT_ROWS_PER_STEP 4

/* ---------------------------------------------------------------- vehicle_fc.py */
#define FP_ATT_P 0
#define FP_YAW_W 3
#define FP_RATE_P 4
#define FP_RATE_I 7
#define FP_RATE_D 10
#define FP_INT_LIM 13
#define FP_RATE_MAX 16
#define FP_D_ALPHA 19
#define FP_INERTIA 20
#define FP_KF 23
#define FP_KM 24
#define FP_ARM 25
#define FP_WMIN 26
#define FP_WMAX 27
#define FP_INT_MIN_THRUST 28
#define FP_DT 29
#define FP_GYRO_ALPHA 30
#define FP_ATT_K 31
#define NFP 32

#define FS_INT 0
#define FS_PREV_RATE 3
#define FS_ACC_F 6
#define FS_HAVE_PREV 9
#define FS_GYRO_F 10
#define FS_Q 13
#define NFS 18

/* ---------------------------------------------------------------- sensors.py / kernel.py */
#define FLOW_BLOCKS 25
#define FLOW_MIN_MATCHED_BLOCKS 11
#define GROUND_VISIBLE_MIN_COS 0.5
#define FLOW_NOISE_MAX_DISTANCE_M 10.0
#define SONAR_SPIKE_MIN_OFFSET_M 1.0
#define FLOW_DEGRADE_MAX_QUALITY 50
#define FLOW_DEGRADE_NOISE_GAIN 4.0
#define SCHED_EPS 1e-9

static const double PI = 3.141592653589793;
/* 1 / math.sqrt(2.0), computed the same way as sensors.SQRT1_2 (set in module init). */
static double SQRT1_2;
/* math.radians(400.0) as vehicle_fc.I_FACTOR_RATE_RAD_S (set in module init). */
static double I_FACTOR_RATE_RAD_S;

static const double OCV_SOC[9] = {0.00, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.00};
static const double OCV_V[9] = {3.30, 3.55, 3.65, 3.73, 3.80, 3.87, 3.97, 4.06, 4.20};

/* Python's min/max of two floats: the first argument unless the second is strictly smaller
 * (larger). Same result as builtins.min/max, NaN handling included. */
static inline double pmin(double a, double b) { return b < a ? b : a; }
static inline double pmax(double a, double b) { return b > a ? b : a; }
static inline double pmin4(double a, double b, double c, double d) { return pmin(pmin(pmin(a, b), c), d); }
static inline double pmax4(double a, double b, double c, double d) { return pmax(pmax(pmax(a, b), c), d); }

typedef struct {
    double *S, *P, *FP, *FS, *D, *NRM, *OUT;
    int64_t *I;
    Py_ssize_t nd, nrm_len, out_rows;
} Ctx;

/* ---------------------------------------------------------------- dynamics.py */

static inline void quat_to_dcm(double qw, double qx, double qy, double qz, double c[9])
{
    double ww = qw * qw, xx = qx * qx, yy = qy * qy, zz = qz * qz;
    c[0] = ww + xx - yy - zz;
    c[1] = 2.0 * (qx * qy - qw * qz);
    c[2] = 2.0 * (qx * qz + qw * qy);
    c[3] = 2.0 * (qx * qy + qw * qz);
    c[4] = ww - xx + yy - zz;
    c[5] = 2.0 * (qy * qz - qw * qx);
    c[6] = 2.0 * (qx * qz - qw * qy);
    c[7] = 2.0 * (qy * qz + qw * qx);
    c[8] = ww - xx - yy + zz;
}

static inline void quat_to_euler(double qw, double qx, double qy, double qz, double *roll, double *pitch,
                                 double *yaw)
{
    *roll = atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy));
    double s = 2.0 * (qw * qy - qz * qx);
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s); /* NaN stays NaN, as rotation.quat_to_euler */
    *pitch = asin(s);
    *yaw = atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz));
}

static inline void euler_to_quat(double roll, double pitch, double yaw, double q[4])
{
    double cr = cos(0.5 * roll), sr = sin(0.5 * roll);
    double cp = cos(0.5 * pitch), sp = sin(0.5 * pitch);
    double cy = cos(0.5 * yaw), sy = sin(0.5 * yaw);
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
}

/* flightstack/core/rotation.py wrap_pi: [-pi, pi), exact (in-range angles unchanged; fmod is exact
 * and the one correction step is exact by Sterbenz's lemma); NaN and +-inf give NaN. */
static inline double wrap_pi(double a)
{
    if (a >= -PI && a < PI)
        return a;
    if (!isfinite(a))
        return NAN;
    double r = fmod(a, 2.0 * PI);
    if (r >= PI)
        return r - 2.0 * PI;
    if (r < -PI)
        return r + 2.0 * PI;
    return r;
}

typedef struct {
    double mass, fn, fe, fd, wn, we, wd;
    const double *w_target;
} Inputs;

static double derivatives(const double *x, double *xdot, const double *P, const Inputs *u)
{
    double qw = x[X_Q], qx = x[X_Q + 1], qy = x[X_Q + 2], qz = x[X_Q + 3];
    double p = x[X_W], q = x[X_W + 1], r = x[X_W + 2];
    double w1 = x[X_ROTOR], w2 = x[X_ROTOR + 1], w3 = x[X_ROTOR + 2], w4 = x[X_ROTOR + 3];
    double kf = P[P_KF];
    double f1 = kf * w1 * w1, f2 = kf * w2 * w2, f3 = kf * w3 * w3, f4 = kf * w4 * w4;
    double thrust = f1 + f2 + f3 + f4;
    double c[9];
    quat_to_dcm(qw, qx, qy, qz, c);

    double van = x[X_VEL] - u->wn;
    double vae = x[X_VEL + 1] - u->we;
    double vad = x[X_VEL + 2] - u->wd;
    double vbx = c[0] * van + c[3] * vae + c[6] * vad;
    double vby = c[1] * van + c[4] * vae + c[7] * vad;
    double vbz = c[2] * van + c[5] * vae + c[8] * vad;
    double rd = P[P_ROTOR_DRAG] * (fabs(w1) + fabs(w2) + fabs(w3) + fabs(w4));
    double cxy = P[P_CD_XY];
    double fbx = -rd * vbx - cxy * fabs(vbx) * vbx;
    double fby = -rd * vby - cxy * fabs(vby) * vby;
    double fbz = -thrust - P[P_CD_Z] * fabs(vbz) * vbz;

    double inv_m = 1.0 / u->mass;
    xdot[X_POS] = x[X_VEL];
    xdot[X_POS + 1] = x[X_VEL + 1];
    xdot[X_POS + 2] = x[X_VEL + 2];
    xdot[X_VEL] = (c[0] * fbx + c[1] * fby + c[2] * fbz + u->fn) * inv_m;
    xdot[X_VEL + 1] = (c[3] * fbx + c[4] * fby + c[5] * fbz + u->fe) * inv_m;
    xdot[X_VEL + 2] = (c[6] * fbx + c[7] * fby + c[8] * fbz + u->fd) * inv_m + P[P_G];

    xdot[X_Q] = 0.5 * (-qx * p - qy * q - qz * r);
    xdot[X_Q + 1] = 0.5 * (qw * p + qy * r - qz * q);
    xdot[X_Q + 2] = 0.5 * (qw * q - qx * r + qz * p);
    xdot[X_Q + 3] = 0.5 * (qw * r + qx * q - qy * p);

    double tu = P[P_TAU_UP], td = P[P_TAU_DOWN];
    const double *wt = u->w_target;
    double d1 = wt[0] - w1;
    double d2 = wt[1] - w2;
    double d3 = wt[2] - w3;
    double d4 = wt[3] - w4;
    double wd1 = d1 / (d1 > 0.0 ? tu : td);
    double wd2 = d2 / (d2 > 0.0 ? tu : td);
    double wd3 = d3 / (d3 > 0.0 ? tu : td);
    double wd4 = d4 / (d4 > 0.0 ? tu : td);
    xdot[X_ROTOR] = wd1;
    xdot[X_ROTOR + 1] = wd2;
    xdot[X_ROTOR + 2] = wd3;
    xdot[X_ROTOR + 3] = wd4;

    double ixx = P[P_IXX], iyy = P[P_IYY], izz = P[P_IZZ], jr = P[P_JROT];
    double arm = P[P_ARM];
    double km = P[P_KM];
    double tau_x = arm * (f4 - f2);
    double tau_y = arm * (f1 - f3);
    double tau_z = km * (w2 * w2 + w4 * w4 - w1 * w1 - w3 * w3);
    double hz = jr * (w1 - w2 + w3 - w4);
    double hz_dot = jr * (wd1 - wd2 + wd3 - wd4);
    double lx = ixx * p;
    double ly = iyy * q;
    double lz = izz * r + hz;
    double cx = q * lz - r * ly;
    double cy = r * lx - p * lz;
    double cz = p * ly - q * lx;
    xdot[X_W] = (tau_x - cx) / ixx;
    xdot[X_W + 1] = (tau_y - cy) / iyy;
    xdot[X_W + 2] = (tau_z - cz - hz_dot) / izz;
    return thrust;
}

static double rk4_step(double *x, const double *P, const Inputs *u, double dt)
{
    double k1[NX], k2[NX], k3[NX], k4[NX], xt[NX];
    int i;
    derivatives(x, k1, P, u);
    double h2 = 0.5 * dt;
    for (i = 0; i < NX; i++)
        xt[i] = x[i] + h2 * k1[i];
    derivatives(xt, k2, P, u);
    for (i = 0; i < NX; i++)
        xt[i] = x[i] + h2 * k2[i];
    derivatives(xt, k3, P, u);
    for (i = 0; i < NX; i++)
        xt[i] = x[i] + dt * k3[i];
    derivatives(xt, k4, P, u);
    double h6 = dt / 6.0;
    for (i = 0; i < NX; i++)
        x[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    double n = sqrt(pow(x[X_Q], 2.0) + pow(x[X_Q + 1], 2.0) + pow(x[X_Q + 2], 2.0) + pow(x[X_Q + 3], 2.0));
    for (i = 0; i < 4; i++)
        x[X_Q + i] /= n;
    double kf = P[P_KF];
    return kf * (pow(x[X_ROTOR], 2.0) + pow(x[X_ROTOR + 1], 2.0) + pow(x[X_ROTOR + 2], 2.0) +
                 pow(x[X_ROTOR + 3], 2.0));
}

static double lipo_ocv_cell_v(double soc)
{
    if (soc <= OCV_SOC[0])
        return OCV_V[0];
    for (int i = 1; i < 9; i++) {
        if (soc <= OCV_SOC[i]) {
            double a = (soc - OCV_SOC[i - 1]) / (OCV_SOC[i] - OCV_SOC[i - 1]);
            return OCV_V[i - 1] + a * (OCV_V[i] - OCV_V[i - 1]);
        }
    }
    return OCV_V[8];
}

static void battery_update(const double *P, double used_ah, double w_sum3, int armed, double dt,
                           double *out_used, double *out_v, double *out_gain)
{
    double cells = P[P_BAT_CELLS];
    double v_full = 4.2 * cells;
    if (P[P_BAT_ENABLED] == 0.0) {
        *out_used = used_ah;
        *out_v = v_full;
        *out_gain = 1.0;
        return;
    }
    double current = P[P_BAT_I_IDLE];
    if (armed && P[P_BAT_W3_HOVER] > 0.0)
        current += P[P_BAT_I_HOVER] * w_sum3 / P[P_BAT_W3_HOVER];
    used_ah += current * dt / 3600.0;
    double soc = 1.0 - used_ah / P[P_BAT_CAP_AH];
    soc = pmax(0.0, soc);
    double v = cells * lipo_ocv_cell_v(soc) - P[P_BAT_R] * current;
    v = pmax(0.0, v);
    *out_used = used_ah;
    *out_v = v;
    *out_gain = pow(v / v_full, P[P_BAT_EXP]);
}

/* ---------------------------------------------------------------- sensors.py */

static inline double next_normal(Ctx *c)
{
    int64_t k = c->I[I_NRM];
    if (k >= c->nrm_len) {
        c->I[I_DROPPED_NRM] += 1;
        return 0.0;
    }
    c->I[I_NRM] = k + 1;
    return c->NRM[k];
}

static inline double next_uniform(Ctx *c) { return 0.5 * erfc(-next_normal(c) * SQRT1_2); }

static inline double flow_match_probability(double texture, double lighting, double rate_rms,
                                            double rate_scale)
{
    double a = rate_rms / rate_scale;
    return pmin(1.0, pmax(0.0, texture * lighting / (1.0 + a * a)));
}

static inline int flow_quality_from_blocks(int n_matched)
{
    if (n_matched < FLOW_MIN_MATCHED_BLOCKS)
        return 0;
    int n = n_matched < FLOW_BLOCKS ? n_matched : FLOW_BLOCKS;
    return (n * 255) / FLOW_BLOCKS;
}

static inline double flow_noise_sigma(double base, double hgain, double qgain, double distance_m, int quality)
{
    double d = pmin(pmax(distance_m, 0.0), FLOW_NOISE_MAX_DISTANCE_M);
    return base * (1.0 + hgain * d) * (1.0 + qgain * (1.0 - quality / 255.0));
}

static inline double *out_row(Ctx *c, Py_ssize_t row) { return c->OUT + row * OUT_WIDTH; }

static Py_ssize_t imu_sample(Ctx *c, Py_ssize_t row, double t, double dt_s, double roll, double pitch,
                             double yaw, double p, double q, double r, double fx, double fy, double fz)
{
    double *S = c->S;
    const double *P = c->P;
    int i;
    double sq = sqrt(dt_s);
    double rw = P[P_RATE_WALK] * sq;
    double aw = P[P_ACC_WALK] * sq;
    for (i = 0; i < 3; i++)
        S[S_GYRO_BIAS + i] += rw * next_normal(c);
    for (i = 0; i < 3; i++)
        S[S_ACC_BIAS + i] += aw * next_normal(c);
    double leak = exp(-dt_s / P[P_ATT_TAU]);
    double ew = P[P_ATT_WALK] * sq;
    S[S_ATT_ERR] = leak * S[S_ATT_ERR] + ew * next_normal(c);
    S[S_ATT_ERR + 1] = leak * S[S_ATT_ERR + 1] + ew * next_normal(c);
    double n_yaw = next_normal(c);
    if (P[P_HEADING] != 0.0)
        S[S_ATT_ERR + 2] = leak * S[S_ATT_ERR + 2] + ew * n_yaw;
    else
        S[S_ATT_ERR + 2] += S[S_GYRO_BIAS + 2] * dt_s;

    double an = P[P_ATT_NOISE];
    double rn = P[P_RATE_NOISE];
    double cn = P[P_ACC_NOISE];
    double m_roll = wrap_pi(roll + S[S_ATT_BIAS] + S[S_ATT_ERR] + an * next_normal(c));
    double m_pitch = pitch + S[S_ATT_BIAS + 1] + S[S_ATT_ERR + 1] + an * next_normal(c);
    m_pitch = pmin(0.5 * PI, pmax(-0.5 * PI, m_pitch));
    double m_yaw = wrap_pi(yaw + S[S_ATT_BIAS + 2] + S[S_ATT_ERR + 2] + an * next_normal(c));
    double m_p = p + S[S_GYRO_BIAS] + rn * next_normal(c);
    double m_q = q + S[S_GYRO_BIAS + 1] + rn * next_normal(c);
    double m_r = r + S[S_GYRO_BIAS + 2] + rn * next_normal(c);
    double m_ax = fx + S[S_ACC_BIAS] + cn * next_normal(c);
    double m_ay = fy + S[S_ACC_BIAS + 1] + cn * next_normal(c);
    double m_az = fz + S[S_ACC_BIAS + 2] + cn * next_normal(c);
    if (c->I[I_FAULT_IMU_BIAS] != 0) {
        m_p = m_p + P[P_GYRO_JUMP];
        m_q = m_q + P[P_GYRO_JUMP + 1];
        m_r = m_r + P[P_GYRO_JUMP + 2];
        m_ax = m_ax + P[P_ACC_JUMP];
        m_ay = m_ay + P[P_ACC_JUMP + 1];
        m_az = m_az + P[P_ACC_JUMP + 2];
    }
    S[S_IMU] = m_roll;
    S[S_IMU + 1] = m_pitch;
    S[S_IMU + 2] = m_yaw;
    S[S_IMU + 3] = m_p;
    S[S_IMU + 4] = m_q;
    S[S_IMU + 5] = m_r;
    S[S_IMU + 6] = m_ax;
    S[S_IMU + 7] = m_ay;
    S[S_IMU + 8] = m_az;
    if (c->I[I_FAULT_IMU] != 0)
        return row;
    double *o = out_row(c, row);
    o[0] = OUT_IMU;
    o[1] = t;
    if (c->I[I_FAULT_IMU_FROZEN] != 0) {
        for (i = 0; i < 9; i++)
            o[2 + i] = S[S_IMU_OUT + i];
    } else {
        for (i = 0; i < 9; i++) {
            o[2 + i] = S[S_IMU + i];
            S[S_IMU_OUT + i] = S[S_IMU + i];
        }
    }
    return row + 1;
}

static inline void flow_accumulate(double *S, const double *P, double dt, double distance_m, double vbx,
                                   double vby, double p, double q, double r)
{
    double d = pmax(distance_m, P[P_FLOW_MIN_D]);
    S[S_FLOW_ACC] += (p - vby / d) * dt;
    S[S_FLOW_ACC + 1] += (q + vbx / d) * dt;
    S[S_FLOW_ACC + 2] += p * dt;
    S[S_FLOW_ACC + 3] += q * dt;
    S[S_FLOW_ACC + 4] += r * dt;
    S[S_FLOW_W2DT] += (p * p + q * q) * dt;
}

static Py_ssize_t flow_sample(Ctx *c, Py_ssize_t row, double t, double distance_m, int ground_visible)
{
    double *S = c->S;
    const double *P = c->P;
    double T = t - S[S_FLOW_T_LAST];
    if (T <= 0.0)
        return row;
    double rate_rms = sqrt(pmax(S[S_FLOW_W2DT], 0.0) / T);
    double pm = flow_match_probability(P[P_TEXTURE], P[P_LIGHTING], rate_rms, P[P_FLOW_QRATE]);
    double mean = FLOW_BLOCKS * pm;
    double spread = sqrt(mean * (1.0 - pm));
    /* Python: int(round(...)): round half to even, as rint in the default rounding mode. */
    double n_real = rint(mean + spread * next_normal(c));
    int n_blk;
    if (n_real >= FLOW_BLOCKS)
        n_blk = FLOW_BLOCKS;
    else if (n_real <= 0.0)
        n_blk = 0;
    else
        n_blk = (int)n_real;
    if (c->I[I_FAULT_FLOW] != 0 || !ground_visible)
        n_blk = 0;
    int quality = flow_quality_from_blocks(n_blk);
    if (c->I[I_FAULT_FLOW_DEGRADE] != 0)
        quality = (n_blk * FLOW_DEGRADE_MAX_QUALITY) / FLOW_BLOCKS;
    double d_eff = pmax(distance_m, P[P_FLOW_MIN_D]);
    double sigma = flow_noise_sigma(P[P_FLOW_NOISE], P[P_FLOW_HGAIN], P[P_FLOW_QGAIN], d_eff, quality);
    if (c->I[I_FAULT_FLOW_DEGRADE] != 0)
        sigma = sigma * FLOW_DEGRADE_NOISE_GAIN;
    double nx = next_normal(c);
    double ny = next_normal(c);
    double ix, iy;
    if (quality > 0) {
        ix = S[S_FLOW_ACC] + sigma * T * nx;
        iy = S[S_FLOW_ACC + 1] + sigma * T * ny;
    } else {
        ix = 0.0;
        iy = 0.0;
    }
    double gn = P[P_FLOW_GYRO_NOISE];
    double gx = S[S_FLOW_ACC + 2] + (S[S_FLOW_GYRO_BIAS] + gn * next_normal(c)) * T;
    double gy = S[S_FLOW_ACC + 3] + (S[S_FLOW_GYRO_BIAS + 1] + gn * next_normal(c)) * T;
    double gz = S[S_FLOW_ACC + 4] + (S[S_FLOW_GYRO_BIAS + 2] + gn * next_normal(c)) * T;
    for (int i = 0; i < 5; i++)
        S[S_FLOW_ACC + i] = 0.0;
    S[S_FLOW_W2DT] = 0.0;
    S[S_FLOW_T_LAST] = t;
    double *o = out_row(c, row);
    o[0] = OUT_FLOW;
    o[1] = t;
    o[2] = T;
    o[3] = ix;
    o[4] = iy;
    o[5] = gx;
    o[6] = gy;
    o[7] = gz;
    o[8] = S[S_SONAR_LAST];
    o[9] = quality;
    o[10] = 0.0;
    return row + 1;
}

static double spike_far_from(double distance_m, double lo, double hi, double u)
{
    double off = SONAR_SPIKE_MIN_OFFSET_M;
    double below = pmax(0.0, distance_m - off - lo);
    double above = pmax(0.0, hi - (distance_m + off));
    double total = below + above;
    if (!(total > 0.0))
        return distance_m - lo > hi - distance_m ? lo : hi;
    double x = u * total;
    if (x < below)
        return lo + x;
    return distance_m + off + (x - below);
}

static Py_ssize_t sonar_sample(Ctx *c, Py_ssize_t row, double t, double distance_m, int ground_visible)
{
    double *S = c->S;
    const double *P = c->P;
    double n = next_normal(c);
    double u_spike = next_uniform(c);
    double u_val = next_uniform(c);
    double lo = P[P_SONAR_MIN], hi = P[P_SONAR_MAX];
    double reading;
    if (c->I[I_FAULT_SONAR] != 0)
        reading = 0.0;
    else if (c->I[I_FAULT_SONAR_STUCK] != 0)
        reading = pmax(0.0, S[S_SONAR_LAST]);
    else if (!ground_visible || distance_m > hi)
        reading = 0.0;
    else if (distance_m < lo)
        reading = P[P_SONAR_BELOW];
    else if (c->I[I_FAULT_SONAR_SPIKE] != 0 && u_spike < P[P_SPIKE_BURST_PROB])
        reading = spike_far_from(distance_m, lo, hi, u_val);
    else if (u_spike < P[P_SONAR_SPIKE])
        reading = lo + (hi - lo) * u_val;
    else
        reading = pmax(0.0, distance_m + P[P_SONAR_NOISE] * n);
    S[S_SONAR_LAST] = reading;
    double *o = out_row(c, row);
    o[0] = OUT_RANGE;
    o[1] = t;
    o[2] = reading;
    return row + 1;
}

static Py_ssize_t battery_sample(Ctx *c, Py_ssize_t row, double t)
{
    double *S = c->S;
    const double *P = c->P;
    double v = S[S_BAT_V] + P[P_BAT_NOISE] * next_normal(c);
    double remaining;
    if (P[P_BAT_ENABLED] != 0.0)
        remaining = pmax(0.0, 1.0 - S[S_BAT_USED_AH] / P[P_BAT_CAP_AH]);
    else
        remaining = 1.0;
    double *o = out_row(c, row);
    o[0] = OUT_BATTERY;
    o[1] = t;
    o[2] = v;
    o[3] = remaining;
    return row + 1;
}

/* ---------------------------------------------------------------- vehicle_fc.py */

static inline void qmul(double aw, double ax, double ay, double az, double bw, double bx, double by, double bz,
                        double o[4])
{
    o[0] = aw * bw - ax * bx - ay * by - az * bz;
    o[1] = aw * bx + ax * bw + ay * bz - az * by;
    o[2] = aw * by - ax * bz + ay * bw + az * bx;
    o[3] = aw * bz + ax * by - ay * bx + az * bw;
}

static void attitude_rate_setpoint(const double *FP, double qw, double qx, double qy, double qz, double dw,
                                   double dx, double dy, double dz, double yaw_rate_ff, double sp[3])
{
    double c[9], cd[9], e[4], m[4], t[4], qe[4];
    quat_to_dcm(qw, qx, qy, qz, c);
    double e_x = c[2], e_y = c[5], e_z = c[8];
    quat_to_dcm(dw, dx, dy, dz, cd);
    double f_x = cd[2], f_y = cd[5], f_z = cd[8];
    double cr_x = e_y * f_z - e_z * f_y;
    double cr_y = e_z * f_x - e_x * f_z;
    double cr_z = e_x * f_y - e_y * f_x;
    double dot = e_x * f_x + e_y * f_y + e_z * f_z;
    double rw = 1.0 + dot, rx = cr_x, ry = cr_y, rz = cr_z;
    double n = sqrt(rw * rw + rx * rx + ry * ry + rz * rz);
    if (n < 1e-9) {
        rw = 0.0;
        rx = 1.0;
        ry = 0.0;
        rz = 0.0;
    } else {
        rw = rw / n;
        rx = rx / n;
        ry = ry / n;
        rz = rz / n;
    }
    if (fabs(rx) > 1.0 - 1e-5 || fabs(ry) > 1.0 - 1e-5) {
        e[0] = dw;
        e[1] = dx;
        e[2] = dy;
        e[3] = dz;
    } else {
        qmul(rw, rx, ry, rz, qw, qx, qy, qz, e);
    }
    qmul(e[0], -e[1], -e[2], -e[3], dw, dx, dy, dz, m);
    double mw = m[0], mz = m[3];
    if (mw < 0.0) {
        mw = -mw;
        mz = -mz;
    }
    mw = pmin(1.0, pmax(-1.0, mw));
    mz = pmin(1.0, pmax(-1.0, mz));
    double yw = FP[FP_YAW_W];
    double aw = cos(yw * acos(mw));
    double az = sin(yw * asin(mz));
    qmul(e[0], e[1], e[2], e[3], aw, 0.0, 0.0, az, t);
    qmul(qw, -qx, -qy, -qz, t[0], t[1], t[2], t[3], qe);
    double s = qe[0] >= 0.0 ? 2.0 : -2.0;
    double sp_x = s * qe[1] * FP[FP_ATT_P];
    double sp_y = s * qe[2] * FP[FP_ATT_P + 1];
    double sp_z = s * qe[3] * FP[FP_ATT_P + 2];
    sp_x += c[6] * yaw_rate_ff;
    sp_y += c[7] * yaw_rate_ff;
    sp_z += c[8] * yaw_rate_ff;
    sp[0] = pmin(FP[FP_RATE_MAX], pmax(-FP[FP_RATE_MAX], sp_x));
    sp[1] = pmin(FP[FP_RATE_MAX + 1], pmax(-FP[FP_RATE_MAX + 1], sp_y));
    sp[2] = pmin(FP[FP_RATE_MAX + 2], pmax(-FP[FP_RATE_MAX + 2], sp_z));
}

static void mix(const double *FP, double thrust_n, double tau_x, double tau_y, double tau_z, int airmode,
                double *out)
{
    double kf = FP[FP_KF];
    double arm = FP[FP_ARM];
    double c = FP[FP_KM] / kf;
    double fmin_ = kf * FP[FP_WMIN] * FP[FP_WMIN];
    double fmax_ = kf * FP[FP_WMAX] * FP[FP_WMAX];
    double base = 0.25 * thrust_n;
    double a1 = base + tau_y / (2.0 * arm);
    double a2 = base - tau_x / (2.0 * arm);
    double a3 = 2.0 * base - a1;
    double a4 = 2.0 * base - a2;
    double yz = tau_z / (4.0 * c);
    double hi = pmax4(a1, a2, a3, a4);
    double lo = pmin4(a1, a2, a3, a4);
    double f1, f2, f3, f4;
    if (hi <= fmax_ && lo >= fmin_) {
        double s = 1.0;
        if (yz > 0.0)
            s = pmin(pmin4(s, (fmax_ - a2) / yz, (fmax_ - a4) / yz, (a1 - fmin_) / yz), (a3 - fmin_) / yz);
        else if (yz < 0.0)
            s = pmin(pmin4(s, (fmin_ - a2) / yz, (fmin_ - a4) / yz, (a1 - fmax_) / yz), (a3 - fmax_) / yz);
        s = pmax(0.0, s);
        f1 = a1 - s * yz;
        f2 = a2 + s * yz;
        f3 = a3 - s * yz;
        f4 = a4 + s * yz;
    } else {
        double shift = 0.0;
        if (hi > fmax_)
            shift = fmax_ - hi;
        else if (lo < fmin_ && airmode)
            shift = fmin_ - lo;
        f1 = pmin(fmax_, pmax(fmin_, a1 + shift));
        f2 = pmin(fmax_, pmax(fmin_, a2 + shift));
        f3 = pmin(fmax_, pmax(fmin_, a3 + shift));
        f4 = pmin(fmax_, pmax(fmin_, a4 + shift));
    }
    out[0] = sqrt(f1 / kf);
    out[1] = sqrt(f2 / kf);
    out[2] = sqrt(f3 / kf);
    out[3] = sqrt(f4 / kf);
}

static double rate_axis(const double *FP, double *FS, int i, double sp, double rate, int flying, int have_prev,
                        double dt)
{
    if (have_prev) {
        double raw = (rate - FS[FS_PREV_RATE + i]) / dt;
        FS[FS_ACC_F + i] += FP[FP_D_ALPHA] * (raw - FS[FS_ACC_F + i]);
    }
    FS[FS_PREV_RATE + i] = rate;
    double err = sp - rate;
    double acc = FP[FP_RATE_P + i] * err + FS[FS_INT + i] - FP[FP_RATE_D + i] * FS[FS_ACC_F + i];
    if (flying) {
        double fe = err / I_FACTOR_RATE_RAD_S;
        double i_factor = pmax(0.0, 1.0 - fe * fe);
        double lim = FP[FP_INT_LIM + i];
        FS[FS_INT + i] = pmin(lim, pmax(-lim, FS[FS_INT + i] + i_factor * FP[FP_RATE_I + i] * err * dt));
    } else {
        FS[FS_INT + i] = 0.0;
    }
    return acc;
}

static void fc_update(const double *FP, double *FS, double *S, int armed)
{
    int i;
    if (!armed) {
        for (i = 0; i < 3; i++) {
            FS[FS_INT + i] = 0.0;
            FS[FS_ACC_F + i] = 0.0;
        }
        FS[FS_HAVE_PREV] = 0.0;
        for (i = 0; i < 4; i++)
            S[S_FC_OUT + i] = 0.0;
        return;
    }
    double dt = FP[FP_DT];
    int have_prev = FS[FS_HAVE_PREV] != 0.0;
    double gx = S[S_IMU + 3], gy = S[S_IMU + 4], gz = S[S_IMU + 5];
    double mq[4], qq[4];
    euler_to_quat(S[S_IMU], S[S_IMU + 1], S[S_IMU + 2], mq);
    double mw = mq[0], mx = mq[1], my = mq[2], mz = mq[3];
    double qw, qx, qy, qz;
    if (have_prev) {
        double ga = FP[FP_GYRO_ALPHA];
        FS[FS_GYRO_F] += ga * (gx - FS[FS_GYRO_F]);
        FS[FS_GYRO_F + 1] += ga * (gy - FS[FS_GYRO_F + 1]);
        FS[FS_GYRO_F + 2] += ga * (gz - FS[FS_GYRO_F + 2]);
        double h = 0.5 * dt;
        qmul(FS[FS_Q], FS[FS_Q + 1], FS[FS_Q + 2], FS[FS_Q + 3], 1.0, h * gx, h * gy, h * gz, qq);
        qw = qq[0];
        qx = qq[1];
        qy = qq[2];
        qz = qq[3];
        if (qw * mw + qx * mx + qy * my + qz * mz < 0.0) {
            mw = -mw;
            mx = -mx;
            my = -my;
            mz = -mz;
        }
        double k = FP[FP_ATT_K];
        qw += k * (mw - qw);
        qx += k * (mx - qx);
        qy += k * (my - qy);
        qz += k * (mz - qz);
        double n = sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
        qw = qw / n;
        qx = qx / n;
        qy = qy / n;
        qz = qz / n;
    } else {
        FS[FS_GYRO_F] = gx;
        FS[FS_GYRO_F + 1] = gy;
        FS[FS_GYRO_F + 2] = gz;
        qw = mw;
        qx = mx;
        qy = my;
        qz = mz;
    }
    FS[FS_Q] = qw;
    FS[FS_Q + 1] = qx;
    FS[FS_Q + 2] = qy;
    FS[FS_Q + 3] = qz;
    double rate_x = FS[FS_GYRO_F], rate_y = FS[FS_GYRO_F + 1], rate_z = FS[FS_GYRO_F + 2];
    double thrust_sp = pmax(0.0, S[S_SP + 3]);
    double ff = S[S_SP + 5] != 0.0 ? S[S_SP + 4] : 0.0;
    double dq[4], sp[3];
    euler_to_quat(S[S_SP], S[S_SP + 1], S[S_SP + 2], dq);
    attitude_rate_setpoint(FP, qw, qx, qy, qz, dq[0], dq[1], dq[2], dq[3], ff, sp);

    int flying = thrust_sp >= FP[FP_INT_MIN_THRUST];
    double acc_x = rate_axis(FP, FS, 0, sp[0], rate_x, flying, have_prev, dt);
    double acc_y = rate_axis(FP, FS, 1, sp[1], rate_y, flying, have_prev, dt);
    double acc_z = rate_axis(FP, FS, 2, sp[2], rate_z, flying, have_prev, dt);
    FS[FS_HAVE_PREV] = 1.0;
    double tau_x = FP[FP_INERTIA] * acc_x;
    double tau_y = FP[FP_INERTIA + 1] * acc_y;
    double tau_z = FP[FP_INERTIA + 2] * acc_z;
    mix(FP, thrust_sp, tau_x, tau_y, tau_z, flying, S + S_FC_OUT);
}

/* ---------------------------------------------------------------- kernel.py */

static inline int due(int64_t k, double samples_per_step)
{
    return floor((double)k * samples_per_step + SCHED_EPS) > floor((double)(k - 1) * samples_per_step + SCHED_EPS);
}

static void force_disturbance(const Ctx *c, double t_s, double *fn, double *fe, double *fd)
{
    *fn = 0.0;
    *fe = 0.0;
    *fd = 0.0;
    for (Py_ssize_t j = 0; j < c->nd; j++) {
        const double *d = c->D + j * ND;
        double start = d[2], end = d[3];
        if (t_s < start || t_s >= end)
            continue;
        double v;
        if (d[1] == KIND_STEP)
            v = d[4];
        else
            v = d[5] * sin(2.0 * PI * d[6] * (t_s - start) + d[7]);
        int axis = (int)d[0];
        if (axis == 0)
            *fn += v;
        else if (axis == 1)
            *fe += v;
        else
            *fd += v;
    }
}

static void specific_force_frd(Ctx *c, const Inputs *u, double *sx, double *sy, double *sz)
{
    double *x = c->S;
    const double *P = c->P;
    double d[9], xd[NX];
    quat_to_dcm(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], d);
    double g = P[P_G];
    double an, ae, ad;
    if (c->I[I_ON_GROUND] != 0) {
        an = 0.0;
        ae = 0.0;
        ad = 0.0;
    } else {
        Inputs v = *u;
        v.mass = c->S[S_MASS];
        derivatives(x, xd, P, &v);
        an = xd[X_VEL];
        ae = xd[X_VEL + 1];
        ad = xd[X_VEL + 2];
    }
    double sn = an, se = ae, sd = ad - g;
    *sx = d[0] * sn + d[3] * se + d[6] * sd;
    *sy = d[1] * sn + d[4] * se + d[7] * sd;
    *sz = d[2] * sn + d[5] * se + d[8] * sd;
}

static Py_ssize_t run_steps_impl(Ctx *c, Py_ssize_t n_steps)
{
    double *S = c->S;
    int64_t *I = c->I;
    const double *P = c->P;
    double dt = P[P_DT];
    double rate_hz = P[P_RATE];
    double g = P[P_G];
    double *x = S;
    double rest[X_ROTOR];
    double w_target[4];
    double dc[9];
    Py_ssize_t row = 0;
    int i;
    double gust_a = exp(-dt / P[P_GUST_TAU]);
    double gust_b = P[P_GUST_SIGMA] * sqrt(pmax(0.0, 1.0 - gust_a * gust_a));
    for (Py_ssize_t step = 0; step < n_steps; step++) {
        int64_t k = I[I_STEP];
        double t = (double)k / rate_hz;
        int armed = I[I_ARMED] != 0;
        double mass = P[P_MASS0] + (t >= P[P_PAYLOAD_T] ? P[P_PAYLOAD_M] : 0.0);
        S[S_MASS] = mass;

        if (I[I_MODE] == MODE_ATTITUDE && (k == 0 || I[I_FC_FORCE] != 0 || due(k, P[P_R_FC]))) {
            fc_update(c->FP, c->FS, S, armed);
            I[I_FC_FORCE] = 0;
        }

        double gain = S[S_BAT_GAIN];
        int src = I[I_MODE] == MODE_ATTITUDE ? S_FC_OUT : S_CMD;
        for (i = 0; i < 4; i++) {
            if (armed)
                w_target[i] = pmin(P[P_WMAX], pmax(P[P_WMIN], S[src + i])) * gain;
            else
                w_target[i] = 0.0;
        }
        if (I[I_FAULT_MOTOR] != 0) {
            int m = (int)I[I_FAULT_MOTOR] - 1;
            w_target[m] = w_target[m] * P[P_MOTOR_SPEED_SCALE];
        }

        if (gust_b > 0.0) {
            for (i = 0; i < 3; i++)
                S[S_GUST + i] = gust_a * S[S_GUST + i] + gust_b * next_normal(c);
        } else if (S[S_GUST] != 0.0 || S[S_GUST + 1] != 0.0 || S[S_GUST + 2] != 0.0) {
            for (i = 0; i < 3; i++)
                S[S_GUST + i] = gust_a * S[S_GUST + i];
        }
        Inputs u;
        u.mass = mass;
        u.w_target = w_target;
        u.wn = P[P_WIND] + S[S_GUST];
        u.we = P[P_WIND + 1] + S[S_GUST + 1];
        u.wd = P[P_WIND + 2] + S[S_GUST + 2];
        force_disturbance(c, t - S[S_DIST_EPOCH], &u.fn, &u.fe, &u.fd);
        if (I[I_FAULT_SIDE_FORCE] != 0) {
            u.fn = u.fn + P[P_SIDE_FORCE];
            u.fe = u.fe + P[P_SIDE_FORCE + 1];
            u.fd = u.fd + P[P_SIDE_FORCE + 2];
        }

        int on_ground = I[I_ON_GROUND] != 0;
        if (on_ground) {
            quat_to_dcm(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], dc);
            double f_down = -dc[8] * S[S_THRUST] + mass * g + u.fd;
            if (f_down < 0.0) {
                on_ground = 0;
                I[I_ON_GROUND] = 0;
            } else {
                for (i = 0; i < X_ROTOR; i++)
                    rest[i] = x[i];
            }
        }
        double thrust = rk4_step(x, P, &u, dt);
        S[S_THRUST] = thrust;
        if (on_ground) {
            for (i = 0; i < X_ROTOR; i++)
                x[i] = rest[i];
        } else if (x[X_POS + 2] > 0.0) {
            double vz = x[X_VEL + 2];
            S[S_TOUCHDOWN_SPEED] = vz;
            I[I_TOUCHDOWNS] += 1;
            if (vz > P[P_HARD_SPEED] && I[I_HARD] == 0) {
                I[I_HARD] = 1;
                S[S_HARD_SPEED] = vz;
            }
            double er, ep, ey, q[4];
            quat_to_euler(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], &er, &ep, &ey);
            euler_to_quat(0.0, 0.0, ey, q);
            x[X_POS + 2] = 0.0;
            for (i = 0; i < 3; i++) {
                x[X_VEL + i] = 0.0;
                x[X_W + i] = 0.0;
            }
            x[X_Q] = q[0];
            x[X_Q + 1] = q[1];
            x[X_Q + 2] = q[2];
            x[X_Q + 3] = q[3];
            I[I_ON_GROUND] = 1;
        }

        double w3 = 0.0;
        for (i = 0; i < 4; i++)
            w3 += pow(fabs(x[X_ROTOR + i]), 3.0);
        double used, volt, bgain;
        battery_update(P, S[S_BAT_USED_AH], w3, armed, dt, &used, &volt, &bgain);
        S[S_BAT_USED_AH] = used;
        S[S_BAT_V] = volt;
        S[S_BAT_GAIN] = bgain;

        int64_t k1 = k + 1;
        I[I_STEP] = k1;
        double t1 = (double)k1 / rate_hz;

        quat_to_dcm(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], dc);
        double height = -x[X_POS + 2];
        double cos_tilt = dc[8];
        int visible = cos_tilt > GROUND_VISIBLE_MIN_COS;
        double dist = visible ? height / cos_tilt : 1e9;
        double vn = x[X_VEL], ve = x[X_VEL + 1], vd = x[X_VEL + 2];
        double vbx = dc[0] * vn + dc[3] * ve + dc[6] * vd;
        double vby = dc[1] * vn + dc[4] * ve + dc[7] * vd;
        double p = x[X_W], q = x[X_W + 1], r = x[X_W + 2];
        flow_accumulate(S, P, dt, dist, vbx, vby, p, q, r);

        if (due(k1, P[P_R_IMU])) {
            double sfx, sfy, sfz, roll, pitch, yaw;
            specific_force_frd(c, &u, &sfx, &sfy, &sfz);
            S[S_SPEC_FORCE] = sfx;
            S[S_SPEC_FORCE + 1] = sfy;
            S[S_SPEC_FORCE + 2] = sfz;
            quat_to_euler(x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3], &roll, &pitch, &yaw);
            row = imu_sample(c, row, t1, dt / P[P_R_IMU], roll, pitch, yaw, p, q, r, sfx, sfy, sfz);
        }
        if (due(k1, P[P_R_SONAR]))
            row = sonar_sample(c, row, t1, dist, visible);
        if (due(k1, P[P_R_FLOW]))
            row = flow_sample(c, row, t1, dist, visible);
        if (due(k1, P[P_R_BAT]))
            row = battery_sample(c, row, t1);
    }
    return row;
}

/* ---------------------------------------------------------------- Python glue */

/* Get a writable C-contiguous buffer of 8-byte items of the given kind ('f' float64, 'i' int64). */
static int get_buf(PyObject *obj, Py_buffer *view, const char *name, char kind, int ndim, Py_ssize_t min_len,
                   Py_ssize_t width)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "run_steps: %s must be a writable C-contiguous array", name);
        return -1;
    }
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    int ok_fmt = view->itemsize == 8 &&
                 (kind == 'f' ? strcmp(f, "d") == 0 : (strcmp(f, "q") == 0 || strcmp(f, "l") == 0));
    if (!ok_fmt || view->ndim != ndim || (ndim == 2 && view->shape[1] != width)) {
        PyErr_Format(PyExc_TypeError, "run_steps: %s must be a %d-D %s array%s", name, ndim,
                     kind == 'f' ? "float64" : "int64", ndim == 2 ? " of the layout's row width" : "");
        PyBuffer_Release(view);
        return -1;
    }
    if (view->shape[0] < min_len) {
        PyErr_Format(PyExc_ValueError, "run_steps: %s has %zd rows/items, needs at least %zd", name,
                     view->shape[0], min_len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(run_steps_doc,
             "run_steps(n_steps, S, I, P, FP, FS, D, NRM, OUT) -> int\n\n"
             "Advance n_steps plant steps in place; return the number of sample rows written to OUT.\n"
             "Same semantics as sim_backend.kernel.run_steps (which also takes a scratch array).");

static PyObject *py_run_steps(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t n_steps;
    PyObject *oS, *oI, *oP, *oFP, *oFS, *oD, *oNRM, *oOUT;
    if (!PyArg_ParseTuple(args, "nOOOOOOOO:run_steps", &n_steps, &oS, &oI, &oP, &oFP, &oFS, &oD, &oNRM, &oOUT))
        return NULL;
    if (n_steps < 0) {
        PyErr_SetString(PyExc_ValueError, "run_steps: n_steps must be >= 0");
        return NULL;
    }
    Py_buffer b[8];
    int got = 0;
    PyObject *result = NULL;
    struct {
        PyObject *o;
        const char *name;
        char kind;
        int ndim;
        Py_ssize_t min_len, width;
    } spec[8] = {
        {oS, "S", 'f', 1, NS, 0},       {oI, "I", 'i', 1, NI, 0},   {oP, "P", 'f', 1, NP, 0},
        {oFP, "FP", 'f', 1, NFP, 0},    {oFS, "FS", 'f', 1, NFS, 0}, {oD, "D", 'f', 2, 0, ND},
        {oNRM, "NRM", 'f', 1, 0, 0},    {oOUT, "OUT", 'f', 2, 0, OUT_WIDTH},
    };
    spec[7].min_len = OUT_ROWS_PER_STEP * n_steps;
    for (got = 0; got < 8; got++) {
        if (get_buf(spec[got].o, &b[got], spec[got].name, spec[got].kind, spec[got].ndim, spec[got].min_len,
                    spec[got].width) != 0)
            goto done;
    }
    {
        Ctx c;
        c.S = (double *)b[0].buf;
        c.I = (int64_t *)b[1].buf;
        c.P = (double *)b[2].buf;
        c.FP = (double *)b[3].buf;
        c.FS = (double *)b[4].buf;
        c.D = (double *)b[5].buf;
        c.nd = b[5].shape[0];
        c.NRM = (double *)b[6].buf;
        c.nrm_len = b[6].shape[0];
        c.OUT = (double *)b[7].buf;
        c.out_rows = b[7].shape[0];
        result = PyLong_FromSsize_t(run_steps_impl(&c, n_steps));
    }
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    return result;
}

static int add_int(PyObject *d, const char *name, long v)
{
    PyObject *o = PyLong_FromLong(v);
    if (!o)
        return -1;
    int rc = PyDict_SetItemString(d, name, o);
    Py_DECREF(o);
    return rc;
}

PyDoc_STRVAR(layout_doc, "layout() -> dict: the index constants this module was compiled with.");

static PyObject *py_layout(PyObject *self, PyObject *noargs)
{
    (void)self;
    (void)noargs;
    PyObject *d = PyDict_New();
    if (!d)
        return NULL;
#define ADD(name)                        \
    if (add_int(d, #name, name) != 0) {  \
        Py_DECREF(d);                    \
        return NULL;                     \
    }
    ADD(X_POS) ADD(X_VEL) ADD(X_Q) ADD(X_W) ADD(X_ROTOR) ADD(NX)
    ADD(S_CMD) ADD(S_SP) ADD(S_FC_OUT) ADD(S_GUST) ADD(S_BAT_USED_AH) ADD(S_BAT_V) ADD(S_BAT_GAIN)
    ADD(S_TOUCHDOWN_SPEED) ADD(S_HARD_SPEED) ADD(S_GYRO_BIAS) ADD(S_ACC_BIAS) ADD(S_ATT_ERR) ADD(S_IMU)
    ADD(S_FLOW_ACC) ADD(S_FLOW_W2DT) ADD(S_FLOW_T_LAST) ADD(S_FLOW_GYRO_BIAS) ADD(S_SONAR_LAST) ADD(S_THRUST)
    ADD(S_DIST_EPOCH) ADD(S_MASS) ADD(S_SPEC_FORCE) ADD(S_ATT_BIAS) ADD(S_IMU_OUT) ADD(NS)
    ADD(I_STEP) ADD(I_ON_GROUND) ADD(I_HARD) ADD(I_ARMED) ADD(I_MODE) ADD(I_NRM) ADD(I_FAULT_FLOW)
    ADD(I_FAULT_SONAR) ADD(I_FAULT_IMU) ADD(I_TOUCHDOWNS) ADD(I_FC_FORCE) ADD(I_DROPPED_NRM)
    ADD(I_FAULT_SONAR_STUCK) ADD(I_FAULT_SONAR_SPIKE) ADD(I_FAULT_FLOW_DEGRADE) ADD(I_FAULT_IMU_FROZEN)
    ADD(I_FAULT_IMU_BIAS) ADD(I_FAULT_MOTOR) ADD(I_FAULT_SIDE_FORCE) ADD(NI)
    ADD(MODE_MOTOR) ADD(MODE_ATTITUDE)
    ADD(P_DT) ADD(P_G) ADD(P_MASS0) ADD(P_IXX) ADD(P_IYY) ADD(P_IZZ) ADD(P_KF) ADD(P_KM) ADD(P_ARM) ADD(P_JROT)
    ADD(P_TAU_UP) ADD(P_TAU_DOWN) ADD(P_WMIN) ADD(P_WMAX) ADD(P_ROTOR_DRAG) ADD(P_CD_XY) ADD(P_CD_Z)
    ADD(P_HARD_SPEED) ADD(P_PAYLOAD_T) ADD(P_PAYLOAD_M) ADD(P_WIND) ADD(P_GUST_SIGMA) ADD(P_GUST_TAU)
    ADD(P_BAT_ENABLED) ADD(P_BAT_CELLS) ADD(P_BAT_CAP_AH) ADD(P_BAT_R) ADD(P_BAT_I_HOVER) ADD(P_BAT_I_IDLE)
    ADD(P_BAT_W3_HOVER) ADD(P_BAT_EXP) ADD(P_BAT_USED0_AH) ADD(P_R_IMU) ADD(P_R_FLOW) ADD(P_R_SONAR)
    ADD(P_R_BAT) ADD(P_R_FC) ADD(P_ATT_NOISE) ADD(P_ATT_WALK) ADD(P_ATT_TAU) ADD(P_RATE_NOISE)
    ADD(P_RATE_WALK) ADD(P_ACC_NOISE) ADD(P_ACC_WALK) ADD(P_HEADING) ADD(P_FLOW_NOISE) ADD(P_FLOW_HGAIN)
    ADD(P_FLOW_QGAIN) ADD(P_FLOW_GYRO_NOISE) ADD(P_FLOW_MIN_D) ADD(P_FLOW_QRATE) ADD(P_TEXTURE)
    ADD(P_LIGHTING) ADD(P_SONAR_NOISE) ADD(P_SONAR_SPIKE) ADD(P_SONAR_MIN) ADD(P_SONAR_MAX)
    ADD(P_SONAR_BELOW) ADD(P_BAT_NOISE) ADD(P_RATE) ADD(P_SPIKE_BURST_PROB) ADD(P_MOTOR_SPEED_SCALE)
    ADD(P_GYRO_JUMP) ADD(P_ACC_JUMP) ADD(P_SIDE_FORCE) ADD(NP)
    ADD(ND) ADD(KIND_STEP) ADD(KIND_SIN)
    ADD(OUT_IMU) ADD(OUT_FLOW) ADD(OUT_RANGE) ADD(OUT_BATTERY) ADD(OUT_WIDTH) ADD(OUT_ROWS_PER_STEP)
    ADD(FP_ATT_P) ADD(FP_YAW_W) ADD(FP_RATE_P) ADD(FP_RATE_I) ADD(FP_RATE_D) ADD(FP_INT_LIM) ADD(FP_RATE_MAX)
    ADD(FP_D_ALPHA) ADD(FP_INERTIA) ADD(FP_KF) ADD(FP_KM) ADD(FP_ARM) ADD(FP_WMIN) ADD(FP_WMAX)
    ADD(FP_INT_MIN_THRUST) ADD(FP_DT) ADD(FP_GYRO_ALPHA) ADD(FP_ATT_K) ADD(NFP)
    ADD(FS_INT) ADD(FS_PREV_RATE) ADD(FS_ACC_F) ADD(FS_HAVE_PREV) ADD(FS_GYRO_F) ADD(FS_Q) ADD(NFS)
    ADD(FLOW_BLOCKS) ADD(FLOW_MIN_MATCHED_BLOCKS) ADD(FLOW_DEGRADE_MAX_QUALITY)
#undef ADD
    return d;
}

static PyMethodDef methods[] = {
    {"run_steps", py_run_steps, METH_VARARGS, run_steps_doc},
    {"layout", py_layout, METH_NOARGS, layout_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_cplant",
    "The simulator's inner loop in C (see sim_backend/native.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__cplant(void)
{
    SQRT1_2 = 1.0 / sqrt(2.0);
    I_FACTOR_RATE_RAD_S = 400.0 * (PI / 180.0); /* math.radians: x * (pi / 180) */
    PyObject *m = PyModule_Create(&module);
    if (!m)
        return NULL;
    if (PyModule_AddStringConstant(m, "SOURCE_SHA256", CPLANT_SOURCE_SHA256) != 0 ||
        PyModule_AddObject(m, "SCALAR_CONSTANTS",
                           Py_BuildValue("{s:d,s:d,s:d,s:d,s:d,s:d}", "GROUND_VISIBLE_MIN_COS", GROUND_VISIBLE_MIN_COS,
                                         "FLOW_NOISE_MAX_DISTANCE_M", FLOW_NOISE_MAX_DISTANCE_M, "SCHED_EPS",
                                         SCHED_EPS, "I_FACTOR_RATE_RAD_S", I_FACTOR_RATE_RAD_S,
                                         "SONAR_SPIKE_MIN_OFFSET_M", SONAR_SPIKE_MIN_OFFSET_M,
                                         "FLOW_DEGRADE_NOISE_GAIN", FLOW_DEGRADE_NOISE_GAIN)) != 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
