"""Angles and rotations: the one copy of the angle-wrap and Euler/quaternion helpers.

Conventions (every layer): NED world, FRD body; the attitude quaternion ``q_ned_frd`` is the
Hamilton quaternion ``[w, x, y, z]`` that rotates FRD body vectors into NED; Euler angles are
ZYX (yaw about down, then pitch, then roll), in radians.

Wrapping is exact. :func:`wrap_pi` returns an angle already in ``[-pi, pi)`` unchanged, bit for
bit, and any other finite angle as ``a - n * TWO_PI`` computed without rounding (``math.fmod`` is
exact, and the one correction step that follows is exact by Sterbenz's lemma). The usual
``(a + pi) % (2 pi) - pi`` is not: adding pi rounds away the low bits of a small angle (about
``2e-16`` rad absolute, a relative error of ``2e-13`` at 1 mrad) and it can return ``+pi`` for an
input just below ``-pi``. Here ``pi`` is the float :data:`PI` (``math.pi``) and ``2 pi`` the
float :data:`TWO_PI`, so ``-PI`` is in range and ``PI`` is not. NaN and +-inf give NaN.

:func:`wrap_pi_upper` is the ``(-pi, pi]`` variant, for wire formats whose angle field uses that
range (the AscTec heading); everything else uses :func:`wrap_pi`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

PI = math.pi
TWO_PI = 2.0 * math.pi


def wrap_pi(a_rad: float) -> float:
    """``a_rad`` wrapped into ``[-pi, pi)`` [rad]; exact, in-range angles returned unchanged."""
    if -PI <= a_rad < PI:
        return a_rad
    if not math.isfinite(a_rad):
        return math.nan
    r = math.fmod(a_rad, TWO_PI)  # exact; |r| < TWO_PI, sign of a_rad
    if r >= PI:
        return r - TWO_PI
    if r < -PI:
        return r + TWO_PI
    return r


def wrap_pi_upper(a_rad: float) -> float:
    """``a_rad`` wrapped into ``(-pi, pi]`` [rad] (upper end included), exact like :func:`wrap_pi`."""
    r = wrap_pi(a_rad)
    return PI if r == -PI else r


def wrap_pi_array(a_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Element-wise :func:`wrap_pi` of an array (float64), same values bit for bit."""
    a = np.asarray(a_rad, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        r = np.where((a >= -PI) & (a < PI), a, np.fmod(a, TWO_PI))
        r = np.where(r >= PI, r - TWO_PI, np.where(r < -PI, r + TWO_PI, r))
    return np.asarray(r, dtype=np.float64)


def quat_to_dcm(
    qw: float, qx: float, qy: float, qz: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Rotation matrix R (FRD -> NED) of a unit quaternion, row-major (r00, r01, ..., r22)."""
    ww, xx, yy, zz = qw * qw, qx * qx, qy * qy, qz * qz
    return (
        ww + xx - yy - zz,
        2.0 * (qx * qy - qw * qz),
        2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz),
        ww - xx + yy - zz,
        2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy),
        2.0 * (qy * qz + qw * qx),
        ww - xx - yy + zz,
    )


def quat_to_euler(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of the unit quaternion ``q_ned_frd``.

    Not normalised here (see :func:`unit_quat`); the pitch sine is clamped to [-1, 1] so a
    quaternion a rounding step off unit length still gives +-pi/2 at the pole; NaN stays NaN.
    """
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    s = 1.0 if s > 1.0 else -1.0 if s < -1.0 else s
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """``q_ned_frd`` [w, x, y, z] of ZYX Euler angles [rad]."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def unit_quat(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """The quaternion scaled to unit length; ValueError when it is zero or not finite (a received
    quaternion, e.g. off a wire)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-9 or not math.isfinite(n):
        raise ValueError("quaternion is zero or not finite")
    return w / n, x / n, y / n, z / n
