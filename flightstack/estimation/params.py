"""Parameters of the PX4FLOW position estimator (frozen, validated at construction).

Two modes share one parameter set:

- ``"paper"`` (paper.py): the paper's pipeline (Sec. 5.1.1): PX4FLOW body velocity (flow scaled
  by distance, gyro compensated, tilt compensated) rotated by heading and integrated into x, y; z
  from the sonar with outlier rejection; z_dot by filtered differentiation of the sonar.
- ``"fused"`` (fused.py): a Kalman filter per NED axis (position, velocity, accelerometer bias)
  predicting with the IMU and updating with flow velocity and sonar height, with innovation gating
  and EKF2-style quality-dependent flow noise (docs/protocols.md#px4flow-in-px4-ekf2; flow.py).

Defaults cite their source where one exists (PX4 EKF2 ``module.yaml``, PX4 ``px4flow.cpp``,
PX4-Flow firmware); the rest are our tuning against the simulator's default sensor profile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.errors import ConfigError

MODES = ("paper", "fused")
GYRO_BIAS_REFS = ("none", "highpass", "attitude", "imu_rate")
FLOW_GYRO_SOURCES = ("sensor", "imu")

# Standard gravity; the simulator and the controllers use the same value.
G_M_S2 = 9.80665


@dataclass(frozen=True, slots=True, kw_only=True)
class EstimatorParams:
    """Estimator settings. SI units; times on the flight clock (seconds).

    Parameters
    ----------
    mode : str
        ``"paper"`` or ``"fused"`` (see module docstring).
    min_flow_quality : int
        Flow samples below this quality (0..255) are rejected and counted. PX4FLOW quality is
        0 or >= 112 (``flow.c``: quality = matched blocks * 255 / 25, zero below 11 blocks), so
        100 accepts every frame the camera itself calls valid; EKF2_OF_QMIN defaults to 1.
    flow_stale_s, range_stale_s, imu_stale_s : float
        A sample whose timestamp is older than the newest IMU time by more than this is
        rejected as stale (as is any sample not newer than the last accepted one of its kind).
    flow_timeout_s, range_timeout_s, imu_timeout_s : float
        No accepted sample of that kind for this long makes the estimate unhealthy (in flight;
        on the ground and inside the sonar dead zone flow and range are not required).
    range_min_m, range_max_m : float
        Valid sonar band. 0.3/5.0 m as PX4's PX4FLOW driver (PX4FLOW_MIN/MAX_DISTANCE); the
        band of a RangeSample is intersected with it. A reading at or beyond ``range_max_m``
        is the Maxbotix "no echo" value and is invalid.
    range_noise_m : float
        1-sigma sonar noise assumed by the filter (fused) and by the confidence (paper).
    range_gate_sd : float
        Fused: sonar innovation gate in standard deviations.
    range_gate_m : float
        Paper: a sonar height further than this from the predicted height is an outlier.
    range_reset_count : int
        This many consecutive outliers that agree with each other (within the gate) are taken
        as a real step (terrain, a filter that lost track) and the height is re-initialised.
    flow_max_rate_rad_s : float
        Flow rate magnitude above which a sample is rejected (PX4 SENS_FLOW_MAXR 2.5 rad/s).
    max_tilt_rad : float
        Flow and sonar are rejected beyond this tilt (EKF2 uses cos(tilt) > 0.7071).
    flow_min_height_m : float
        Below this estimated height flow is not used (lens out of focus, height too uncertain
        to scale it).
    flow_min_interval_s, flow_max_interval_s : float
        Accepted integration time of one flow sample.
    flow_noise_best_rad_s, flow_noise_worst_rad_s : float
        Flow-rate noise (1 sigma) of one sample integrated over ``flow_noise_ref_interval_s``
        at quality 255 and at ``min_flow_quality``; linearly interpolated by quality as EKF2's
        ``calcOptFlowMeasVar`` does, and scaled by sqrt(ref_interval / integration time).
    flow_gate_sd : float
        Fused: flow innovation gate in standard deviations (EKF2_OF_GATE 3).
    flow_reset_count : int
        Fused: this many consecutive gated-out flow samples re-initialise the velocity from flow.
    flow_gyro_source : str
        ``"sensor"``: compensate rotation with the flow camera's own gyro (PX4FLOW);
        ``"imu"``: with the vehicle IMU rates (a flow sensor without a gyro).
    flow_gyro_bias_ref : str or None
        How the flow-gyro bias is tracked: ``"none"``; ``"highpass"`` (the camera firmware's own
        "offset elimination", PX4-Flow ``gyro.c``: the gyro's long-term mean is taken as its
        offset, i.e. the mean body rate is assumed zero); ``"attitude"`` (against the increments
        of the vehicle's drift-free roll/pitch estimate, which holds in any manoeuvre and is
        robust to a biased IMU gyro); ``"imu_rate"`` (against the IMU rates, as EKF2's 0.99/0.01
        filter). On the ground the gyro's mean is its bias in every case except ``"none"``.
        None: ``"highpass"`` in ``paper`` mode (what the paper's camera did), ``"attitude"`` in
        ``fused``.
    flow_gyro_bias_tau_s : float
        Time constant of the flow-gyro bias tracking filter.
    acc_noise_m_s2 : float
        Fused: white acceleration noise (1 sigma over 1 s) driving the velocity; covers the
        accelerometer noise and the attitude noise projected through gravity.
    acc_bias_noise_m_s3 : float
        Fused: random-walk rate of the accelerometer-bias states.
    acc_bias_init_m_s2 : float
        Fused: 1-sigma initial accelerometer bias.
    ground_bias_tau_s : float
        Fused: time constant with which the accelerometer bias is learnt while on the ground.
    imu_dt_max_s : float
        Longest IMU step integrated in one go; longer gaps are clamped and counted.
    paper_vel_lpf_hz : float
        Paper: low-pass on the reported horizontal velocity (the camera's BFLOW_LP_FIL
        equivalent); position integrates the unfiltered per-sample velocity.
    paper_vz_lpf_hz : float
        Paper: cut-off of the filtered differentiation of the sonar height.
    dead_zone_margin_m : float
        Sonar readings below its minimum are expected (not a fault) while the estimated height
        is below ``range_min_m + dead_zone_margin_m``: take-off and landing through the dead
        zone are bridged (fused: accelerometer; paper: thrust command).
    dead_zone_max_s : float
        Longest bridging in the dead zone before the estimate turns unhealthy.
    dead_zone_exit_gate_m : float
        Paper: on leaving the dead zone the first valid sonar height may differ this much from
        the thrust model and is still accepted (the model is open loop).
    history_len : int
        IMU-rate history kept for delayed-measurement fusion (samples carry the time they were
        taken; flow arrives ~10-20 ms late). 256 covers 0.25 s at 1 kHz.
    initially_on_ground : bool
        The vehicle starts on the ground (z = 0 known) until ``set_on_ground(t, False)``.
    range_from_flow : bool
        Also treat each FlowSample's ``distance_m`` as a sonar reading (for links that carry
        distance only inside the flow message). Off by default: drivers publish RangeSamples.
    range_fusion_timeout_s : float
        Both modes: no accepted sonar reading for this long while valid-looking readings keep
        arriving resets the height to the median innovation of the last three readings, with
        inflated variance (EKF2's height fusion timeout, ``_time_last_hgt_fuse`` /
        ``resetHeightToLastKnown``; EKF2 waits seconds, a 10 Hz sonar under a 0.7 m hover
        cannot). 0.5 s is five readings, so one spike or two never trigger it.
    integrity_nis_window : int
        Innovation monitor: normalised squared innovations kept for the sonar (10 readings are
        1 s); fused flow keeps four times as many samples (0.4 s at 100 Hz). A reading that
        triggers a reset clears the window instead (the step is taken, not an innovation).
    integrity_nis_cap : float
        Each normalised squared innovation enters the window capped at this (a gated-out spike
        counts 25, a 5-sigma value, not its real 1e4).
    integrity_nis_max : float
        Innovation monitor trips when the window's mean, with its largest entry left out, exceeds
        this. A right noise model gives a mean near 1 (chi-square, 1 dof); three capped spikes in
        ten readings give 7.8; measured on the shipped missions the sonar mean stays below 2
        and the flow mean below 3 (docs/estimation.md), so 9 leaves a factor of 3.
    integrity_flow_tau_s : float
        flow_vs_imu: time constant with which the IMU-propagated horizontal velocity is pulled
        towards flow (a constant accelerometer/attitude error e shows as e * tau).
    integrity_flow_vel_m_s : float
        flow_vs_imu trips when the low-passed (0.2 s) flow-minus-IMU velocity exceeds this. A
        1 deg attitude error is 0.17 m/s^2 (0.17 m/s here); measured peaks stay below 0.3 m/s.
    integrity_sonar_bw_rad_s : float
        sonar_vs_thrust: bandwidth (triple pole) of the vertical tracker driven by the thrust
        model ``g - k T cos(roll) cos(pitch) / m`` plus a learnt acceleration offset, corrected by
        the sonar. A steady model error (the simulator's plant is 20 % off nominal) is absorbed;
        a step of a in unexplained acceleration peaks at 0.27 a / bw^2 (0.12 a at 1.5 rad/s).
    integrity_sonar_m : float
        sonar_vs_thrust trips when the median of the last three residuals exceeds this: 0.3 m
        is a sudden 2.5 m/s^2 (a quarter of g) neither thrust nor its learnt offset explain, or a
        sonar that stops following the vehicle by 0.3 m.
    integrity_thrust_stale_s : float
        Thrust-based monitors pause when the last commanded thrust is older (manual flight).
    integrity_max_pos_std_m, integrity_max_vel_std_m_s, integrity_max_z_std_m : float
        variance_growth: 1-sigma horizontal position, horizontal velocity and height limits.
        PX4 commander's COM_VEL_FS_EVH is 1 m/s; its COM_POS_FS_EPH (5 m) is for outdoor GNSS,
        our fence is 6 m across: 2 m. A 3 s flow loss reaches 1.5 m (paper) and 0.2 m (fused).
    integrity_kin_tau_s : float
        kinematics: time constant of the IMU-propagated velocity pulled towards the estimate.
    integrity_kin_vel_m_s : float
        kinematics trips when the estimate's velocity leaves the IMU-propagated one by more than
        this (horizontal, and vertical outside the dead zone). Measured below 0.35 m/s.
    integrity_kin_acc_m_s2 : float
        kinematics trips when the estimate's horizontal acceleration (0.5 s low-pass) differs by
        more than this from what the commanded thrust at the measured tilt produces. Drag and
        gusts of the shipped missions stay below 1.5 m/s^2; 10 N on the 0.675 kg vehicle is 15.
    integrity_kin_max_speed_m_s, integrity_kin_max_vz_m_s : float
        kinematics trips beyond these estimated speeds: twice the mission schema's 3 m/s limit
        and 3x the 1 m/s climb limit.
    integrity_max_resets : int
        lockout: this many estimator resets within ``integrity_reset_window_s`` trip it (a reset
        that does not hold is a filter that has lost the sensor).
    integrity_reset_window_s : float
        See ``integrity_max_resets``.
    g_m_s2 : float
        Gravity.
    """

    mode: str = "fused"
    min_flow_quality: int = 100
    flow_stale_s: float = 0.15
    range_stale_s: float = 0.2
    imu_stale_s: float = 0.05
    flow_timeout_s: float = 0.5
    range_timeout_s: float = 0.3  # 3 readings of the 10 Hz sonar: a frozen height is flown meanwhile
    imu_timeout_s: float = 0.1
    range_min_m: float = 0.3
    range_max_m: float = 5.0
    range_noise_m: float = 0.01
    range_gate_sd: float = 4.0
    range_gate_m: float = 0.1
    range_reset_count: int = 5
    flow_max_rate_rad_s: float = 2.5
    max_tilt_rad: float = math.radians(45.0)
    flow_min_height_m: float = 0.1
    flow_min_interval_s: float = 0.001
    flow_max_interval_s: float = 0.5
    flow_noise_best_rad_s: float = 0.07
    flow_noise_worst_rad_s: float = 0.3
    flow_noise_ref_interval_s: float = 0.01
    flow_gate_sd: float = 3.0
    flow_reset_count: int = 10
    flow_gyro_source: str = "sensor"
    flow_gyro_bias_ref: str | None = None
    flow_gyro_bias_tau_s: float = 5.0
    acc_noise_m_s2: float = 0.1
    acc_bias_noise_m_s3: float = 0.01
    acc_bias_init_m_s2: float = 0.2
    ground_bias_tau_s: float = 1.0
    imu_dt_max_s: float = 0.05
    paper_vel_lpf_hz: float = 5.0
    paper_vz_lpf_hz: float = 1.5
    dead_zone_margin_m: float = 0.1
    dead_zone_max_s: float = 10.0
    dead_zone_exit_gate_m: float = 0.25
    history_len: int = 256
    initially_on_ground: bool = True
    range_from_flow: bool = False
    g_m_s2: float = G_M_S2
    range_fusion_timeout_s: float = 0.5
    integrity_nis_window: int = 10
    integrity_nis_cap: float = 25.0
    integrity_nis_max: float = 9.0
    integrity_flow_tau_s: float = 1.0
    integrity_flow_vel_m_s: float = 0.75
    integrity_sonar_bw_rad_s: float = 1.5
    integrity_sonar_m: float = 0.3
    integrity_thrust_stale_s: float = 0.2
    integrity_max_pos_std_m: float = 2.0
    integrity_max_vel_std_m_s: float = 1.0
    integrity_max_z_std_m: float = 1.0
    integrity_kin_tau_s: float = 1.0
    integrity_kin_vel_m_s: float = 1.0
    integrity_kin_acc_m_s2: float = 4.0
    integrity_kin_max_speed_m_s: float = 6.0
    integrity_kin_max_vz_m_s: float = 3.0
    integrity_max_resets: int = 3
    integrity_reset_window_s: float = 10.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"must be one of {MODES}, got {self.mode!r}", "estimator.mode")
        if self.flow_gyro_source not in FLOW_GYRO_SOURCES:
            raise ConfigError(
                f"must be one of {FLOW_GYRO_SOURCES}, got {self.flow_gyro_source!r}",
                "estimator.flow_gyro_source",
            )
        if self.flow_gyro_bias_ref is None:
            # frozen dataclass: resolve the mode default once, so the field reads back resolved
            object.__setattr__(self, "flow_gyro_bias_ref", "highpass" if self.mode == "paper" else "attitude")
        elif self.flow_gyro_bias_ref not in GYRO_BIAS_REFS:
            raise ConfigError(
                f"must be one of {GYRO_BIAS_REFS} or None, got {self.flow_gyro_bias_ref!r}",
                "estimator.flow_gyro_bias_ref",
            )
        if not isinstance(self.min_flow_quality, int) or not 0 <= self.min_flow_quality <= 255:
            raise ConfigError(f"must be an int in 0..255, got {self.min_flow_quality!r}",
                              "estimator.min_flow_quality")
        positive = (
            "flow_stale_s", "range_stale_s", "imu_stale_s", "flow_timeout_s", "range_timeout_s",
            "imu_timeout_s", "range_min_m", "range_max_m", "range_noise_m", "range_gate_sd",
            "range_gate_m", "flow_max_rate_rad_s", "max_tilt_rad", "flow_min_interval_s",
            "flow_max_interval_s", "flow_noise_best_rad_s", "flow_noise_worst_rad_s",
            "flow_noise_ref_interval_s", "flow_gate_sd", "flow_gyro_bias_tau_s", "acc_noise_m_s2",
            "acc_bias_noise_m_s3", "acc_bias_init_m_s2", "ground_bias_tau_s", "imu_dt_max_s",
            "paper_vel_lpf_hz", "paper_vz_lpf_hz", "dead_zone_max_s", "dead_zone_exit_gate_m", "g_m_s2",
            "range_fusion_timeout_s", "integrity_nis_cap", "integrity_nis_max", "integrity_flow_tau_s",
            "integrity_flow_vel_m_s", "integrity_sonar_bw_rad_s", "integrity_sonar_m",
            "integrity_thrust_stale_s", "integrity_max_pos_std_m", "integrity_max_vel_std_m_s",
            "integrity_max_z_std_m", "integrity_kin_tau_s", "integrity_kin_vel_m_s", "integrity_kin_acc_m_s2",
            "integrity_kin_max_speed_m_s", "integrity_kin_max_vz_m_s", "integrity_reset_window_s",
        )
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
                raise ConfigError(f"must be a finite number > 0, got {v!r}", f"estimator.{name}")
        for name in ("flow_min_height_m", "dead_zone_margin_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
                raise ConfigError(f"must be a finite number >= 0, got {v!r}", f"estimator.{name}")
        for name in ("range_reset_count", "flow_reset_count", "integrity_max_resets"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"must be an int >= 1, got {v!r}", f"estimator.{name}")
        nw = self.integrity_nis_window
        if isinstance(nw, bool) or not isinstance(nw, int) or nw < 3:
            raise ConfigError(f"must be an int >= 3, got {nw!r}", "estimator.integrity_nis_window")
        hl = self.history_len
        if isinstance(hl, bool) or not isinstance(hl, int) or hl < 8:
            raise ConfigError(f"must be an int >= 8, got {self.history_len!r}", "estimator.history_len")
        if self.range_max_m <= self.range_min_m:
            raise ConfigError(
                f"must exceed range_min_m ({self.range_min_m}), got {self.range_max_m}",
                "estimator.range_max_m",
            )
        if self.flow_max_interval_s <= self.flow_min_interval_s:
            raise ConfigError(
                f"must exceed flow_min_interval_s ({self.flow_min_interval_s}), "
                f"got {self.flow_max_interval_s}",
                "estimator.flow_max_interval_s",
            )
        if self.flow_noise_worst_rad_s < self.flow_noise_best_rad_s:
            raise ConfigError(
                f"must be >= flow_noise_best_rad_s ({self.flow_noise_best_rad_s})",
                "estimator.flow_noise_worst_rad_s",
            )
        if self.max_tilt_rad >= math.pi / 2:
            raise ConfigError(f"must be below pi/2, got {self.max_tilt_rad}", "estimator.max_tilt_rad")
        for name in ("initially_on_ground", "range_from_flow"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"must be true or false, got {getattr(self, name)!r}", f"estimator.{name}")
