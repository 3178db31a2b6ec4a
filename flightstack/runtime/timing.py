"""Rates, timeouts and thresholds of the flight runtime (``flightstack.runtime.app`` re-exports
them)."""

from __future__ import annotations

import math

NONE3: tuple[None, None, None] = (None, None, None)
NONE9 = (None,) * 9
NAN3 = (math.nan, math.nan, math.nan)

G_M_S2 = 9.80665
ATTITUDE_RATE_HZ = 500.0
POSITION_RATE_HZ = 100.0
WATCHDOG_RATE_HZ = 50.0
PREARM_WAIT_S = 3.0  # how long we wait for fresh sensors before refusing to arm
ARM_CONFIRM_TIMEOUT_S = 3.0  # the vehicle must report armed within this
SAFE_STOP_TIMEOUT_S = 2.0  # bound on the safe path's backend calls (hand-over, disarm)
#: bound on a safe-path blind descent (from the fence ceiling at 0.3 m/s plus margin)
SAFE_DESCENT_TIMEOUT_S = 30.0
#: bound on watching the vehicle's own link-loss landing after the link to it was lost
LINK_LOSS_WATCH_S = 30.0
MAX_FLIGHT_MARGIN_S = 120.0  # a mission that overruns its nominal duration by this is aborted
STATUS_PERIOD_S = 0.5
#: a position loop silent this long ends the flight through the safe path (the watchdog)
POSITION_STALL_END_S = 1.0
#: a stop (signal, time limit) the position loop has not acted on within this is enforced by the
#: watchdog, which then cancels the loop
STOP_ENFORCE_S = 0.2
#: take-off confirmation: the land detector must report airborne and the sonar must rise within
#: this of the start of the take-off
TAKEOFF_CONFIRM_S = 5.0
#: after touchdown: how long to wait for the vehicle's own land detector, and to retry a refused
#: disarm (PX4 refuses a disarm until its land detector says landed)
DISARM_RETRY_S = 0.5
DISARM_WAIT_S = 15.0
#: while waiting to disarm on the ground: thrust ramped down at this fraction of hover per second
#: to this fraction of hover (never before the land detector says landed)
TOUCHDOWN_RAMP_FRAC_S = 1.0
#: a link status younger than this is the vehicle's word on its armed state [s]
LINK_FRESH_S = 2.5
#: the hover-thrust estimator learns from this long after the land detector said airborne [s]
HOVER_LEARN_AFTER_S = 0.3
#: one sonar reading held exactly this long in the air marks the sonar stuck [s] (5 periods of
#: a 10 Hz sonar)
SONAR_STUCK_S = 0.5
#: ... while the tracked vertical motion since the reading last changed exceeds this [m] (several
#: 1 cm quantisation steps)
SONAR_STUCK_MOVE_M = 0.08
#: identical consecutive IMU samples that mark the IMU as frozen
IMU_FROZEN_REPEATS = 5
#: the blind descent integrates only IMU samples at most this old [s]
BLIND_IMU_FRESH_S = 0.05
#: an IMU sample older than this (5 attitude periods) is no feedback: the attitude loop stops
#: correcting (torque-free rotor speeds at the commanded thrust) until samples return
IMU_HOLD_AGE_S = 0.01
#: ... or this many of the IMU's own sample periods, for a slower IMU stream (PX4 over DDS: 100 Hz)
IMU_HOLD_PERIODS = 2.5
TOUCHDOWN_IDLE_FRAC = 0.1
