"""Column names of the flight log (a contract: users' scripts and the report read them).

One CSV row per position-loop tick. SI units, world frame NED, body frame FRD, angles in
radians; the unit is the name's suffix. ``t_s`` is 0 at mission start and is the clock every
mission-file time and every report ``--window`` uses.

Order in the file: ``REQUIRED_COLUMNS``, then ``TRUTH_COLUMNS`` (simulator only, when the log is
opened with ``truth=True``), then ``EXTRA_COLUMNS`` (``extra=True``, the default).
See docs/log-format.md for the meaning of every column.
"""

from __future__ import annotations

REQUIRED_COLUMNS: tuple[str, ...] = (
    "t_s",
    "mode",
    "x_ref_m",
    "y_ref_m",
    "z_ref_m",
    "yaw_ref_rad",
    "x_m",
    "y_m",
    "z_m",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "roll_ref_rad",
    "pitch_ref_rad",
    "thrust_n",
    "tau_roll_nm",
    "tau_pitch_nm",
    "tau_yaw_nm",
    "ude_x_m_s2",
    "ude_y_m_s2",
    "ude_z_m_s2",
    "ude_roll_rad_s2",
    "ude_pitch_rad_s2",
    "ude_yaw_rad_s2",
    "flow_quality",
    "range_m",
)

# Ground truth from the simulator's plant (NED, radians): what the vehicle really did, as
# opposed to x_m... which is the estimate the controllers flew on.
TRUTH_COLUMNS: tuple[str, ...] = (
    "x_true_m",
    "y_true_m",
    "z_true_m",
    "vx_true_m_s",
    "vy_true_m_s",
    "vz_true_m_s",
    "roll_true_rad",
    "pitch_true_rad",
    "yaw_true_rad",
)

EXTRA_COLUMNS: tuple[str, ...] = (
    # trajectory velocity and acceleration references (NED): the feed-forward the loops got
    "vx_ref_m_s",
    "vy_ref_m_s",
    "vz_ref_m_s",
    "ax_ref_m_s2",
    "ay_ref_m_s2",
    "az_ref_m_s2",
    # mission segment name (string) and estimator health (1 healthy, 0 not)
    "phase",
    "est_healthy",
    # body rates, FRD
    "rate_x_rad_s",
    "rate_y_rad_s",
    "rate_z_rad_s",
    # injected disturbance values at their injection points (core/disturbances.py)
    "dist_roll_ref_rad",
    "dist_pitch_ref_rad",
    "dist_tau_roll_nm",
    "dist_tau_pitch_nm",
    "dist_tau_yaw_nm",
    "dist_force_x_n",
    "dist_force_y_n",
    "dist_force_z_n",
    # measured loop rates over the last second, and battery voltage
    "att_loop_hz",
    "pos_loop_hz",
    "battery_v",
)

# Columns holding text; every other column is a number (an empty field means "not available").
STRING_COLUMNS: frozenset[str] = frozenset({"mode", "phase"})

# Values of ``mode`` (issue 5). The report's default selection uses MISSION_MODE.
MODES: tuple[str, ...] = ("disarmed", "armed", "takeoff", "mission", "hold", "land", "manual", "emergency")
MISSION_MODE = "mission"
# Modes in which the vehicle is (or may be) airborne: a report window selects among these.
FLIGHT_MODES: frozenset[str] = frozenset({"takeoff", "mission", "hold", "land", "manual", "emergency"})


def log_columns(*, truth: bool, extra: bool = True) -> tuple[str, ...]:
    """Column order of a log opened with these options.

    Parameters
    ----------
    truth : bool
        include TRUTH_COLUMNS (simulator ground truth)
    extra : bool
        include EXTRA_COLUMNS
    """
    return REQUIRED_COLUMNS + (TRUTH_COLUMNS if truth else ()) + (EXTRA_COLUMNS if extra else ())
