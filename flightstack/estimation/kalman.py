"""One axis of the position Kalman filter, written out in scalars (both pipelines use it).

State (position, velocity, accelerometer bias) and its covariance live in one list of nine
floats, ``[p, v, b, Ppp, Ppv, Ppb, Pvv, Pvb, Pbb]``: the ``fused`` pipeline keeps one per NED
axis as its estimate, the ``paper`` pipeline keeps the vertical one as a shadow filter that
gates the sonar. Scalars, not matrices, because this runs on every IMU sample; the test
``test_kalman_algebra_matches_the_matrix_form`` checks it against ``F P F' + Q`` and the
textbook update.
"""

from __future__ import annotations

# Covariance held while the vehicle sits on the ground (z and velocity known to be zero).
GROUND_VAR = 1e-6
GROUND_BIAS_VAR_M2_S4 = 0.05**2


def initial_axes(acc_bias_init_m_s2: float, on_ground: bool) -> tuple[list[float], list[float], list[float]]:
    """The (x, y, z) axes at start: at rest on the floor, or (``on_ground`` False) with the
    height and velocity unknown until the sensors speak; the bias to its initial 1-sigma."""
    b0 = acc_bias_init_m_s2 * acc_bias_init_m_s2
    kx = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, GROUND_VAR, 0.0, b0]
    ky = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, GROUND_VAR, 0.0, b0]
    kz = [0.0, 0.0, 0.0, GROUND_VAR, 0.0, 0.0, GROUND_VAR, 0.0, b0]
    if not on_ground:
        kz[3] = 25.0
        kx[6] = ky[6] = kz[6] = 1.0
    return kx, ky, kz


def kf_predict(k: list[float], a: float, h: float, qa: float, qb: float) -> None:
    """Constant-acceleration step of one axis: p += v h + (a - b) h^2/2, v += (a - b) h.

    ``qa`` is the white-acceleration variance rate ((m/s^2)^2 s), ``qb`` the bias random-walk
    variance rate; the discrete Q is the exact one for white acceleration noise.
    """
    p, v, b, pp, pv, pb, vv, vb, bb = k
    ae = a - b
    hh = h * h
    c = -0.5 * hh
    k[0] = p + v * h + 0.5 * ae * hh
    k[1] = v + ae * h
    r00 = pp + h * pv + c * pb
    r01 = pv + h * vv + c * vb
    r02 = pb + h * vb + c * bb
    r11 = vv - h * vb
    r12 = vb - h * bb
    k[3] = r00 + h * r01 + c * r02 + qa * hh * h / 3.0
    k[4] = r01 - h * r02 + qa * hh * 0.5
    k[5] = r02
    k[6] = r11 - h * r12 + qa * h
    k[7] = r12
    k[8] = bb + qb * h


def kf_update_v(k: list[float], nu: float, s: float) -> tuple[float, float]:
    """Velocity measurement (H = [0 1 0]) with innovation ``nu`` and innovation variance ``s``.

    Returns the (position, velocity) corrections applied.
    """
    pp, pv, pb, vv, vb, bb = k[3], k[4], k[5], k[6], k[7], k[8]
    k0 = pv / s
    k1 = vv / s
    k2 = vb / s
    dp = k0 * nu
    dv = k1 * nu
    k[0] += dp
    k[1] += dv
    k[2] += k2 * nu
    k[3] = pp - k0 * pv
    k[4] = pv - k0 * vv
    k[5] = pb - k0 * vb
    k[6] = vv - k1 * vv
    k[7] = vb - k1 * vb
    k[8] = bb - k2 * vb
    return dp, dv


def kf_update_p(k: list[float], nu: float, s: float) -> tuple[float, float]:
    """Position measurement (H = [1 0 0]); returns the (position, velocity) corrections."""
    pp, pv, pb, vv, vb, bb = k[3], k[4], k[5], k[6], k[7], k[8]
    k0 = pp / s
    k1 = pv / s
    k2 = pb / s
    dp = k0 * nu
    dv = k1 * nu
    k[0] += dp
    k[1] += dv
    k[2] += k2 * nu
    k[3] = pp - k0 * pp
    k[4] = pv - k0 * pv
    k[5] = pb - k0 * pb
    k[6] = vv - k1 * pv
    k[7] = vb - k1 * pb
    k[8] = bb - k2 * pb
    return dp, dv


def set_ground(k: list[float], with_position: bool) -> None:
    """On the ground: at rest (velocity known), the bias variance reset; ``with_position``:
    the position is known too (z = 0 on the floor; x, y stay where they are)."""
    if with_position:
        k[0] = 0.0
        k[3] = GROUND_VAR
        k[4] = k[5] = 0.0
    k[1] = 0.0
    k[4] = k[7] = 0.0
    k[6] = GROUND_VAR
    k[8] = GROUND_BIAS_VAR_M2_S4
