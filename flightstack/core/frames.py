"""Small frame helpers shared by the pure core (NED world, FRD body)."""

from __future__ import annotations

import math

from flightstack.core.types import ImuSample


def upward_specific_force_m_s2(imu: ImuSample) -> float:
    """Upward (world -z, NED) specific force [m/s^2] from the FRD accelerometer and the attitude.

    At rest or in a steady hover it is ``g``; in free fall 0; with the thrust ``T`` of an
    airborne vehicle of mass ``m`` it is ``T cos(roll) cos(pitch) / m``.
    """
    sr, cr = math.sin(imu.roll_rad), math.cos(imu.roll_rad)
    sp, cp = math.sin(imu.pitch_rad), math.cos(imu.pitch_rad)
    f_ned_z = -sp * imu.acc_x_m_s2 + sr * cp * imu.acc_y_m_s2 + cr * cp * imu.acc_z_m_s2
    return -f_ned_z
