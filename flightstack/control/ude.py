"""UDE block for one second-order channel (paper Sec 3: eqs 9-21, 24-28; filters eqs 45, 49).

Channel model (every channel of the paper, after its sign conventions): ``y_ddot = a + D`` where
``a`` is the channel acceleration the law asks for, ``u = b a`` the output (torque, tilt or
thrust change) and ``D`` the lumped uncertainty. With ``e = r - y``, ``e_dot = r_dot - y_dot``
(from the *measured* rate, never a differentiated error) and the filtered error
``eps = lambda e + e_dot`` (eq 12), eqs 14 and 20 give

    a   = lambda e_dot + r_ddot + k eps + u_d                                   (eq 14)
    u_d = L^-1[G/(1 - G)] * (eps_dot + k eps)                                   (eq 20)

(eqs 21/28 print ``k eps_dot + lambda eps`` in the braces: a typo, docs/paper.md#the-eq-2128-typo). The
implementable form needs only ``eps``: ``u_d = H1(s) (1 + k/s) eps`` with ``H1 = s G/(1 - G)``,
proper for a strictly proper ``G`` with ``G(0) = 1``. The ``1/s`` acts on
``eps = lambda e + e_dot``; its ``e_dot`` part integrates to ``e - e(0)``, so the block keeps
``I = int(e) dt`` as its integrating state and uses the measured ``e`` for ``int(e_dot)``
(drift-free, and exactly eq 46/47 with the first-order filter):

    u_d = H1(s) [ eps + k (lambda I + e) ],     I_dot = e.

With ``G = 1/(T s + 1)``, ``H1 = 1/T`` and the block *is* the PID of eq 46/47 (zero state =
eq 46/47 with a zero integral). The exact UDE of eq 20 started at t0 differs from that by a
constant, ``-(eps(t0) + k e(t0))/T`` (the closed form's ``-eps(0)/T``, plus the ``-k e(0)/T`` that
``int(e_dot) = e - e(0)`` brings): its estimate ``u_d`` starts at zero. ``engage`` sets the
integrating state to whatever constant makes the output continuous (``engage(None, ...)``
reproduces the exact UDE's start), so neither form jumps when a controller takes over.

Discretisation: once, at construction, Tustin (bilinear) at the loop's ``dt_s``, pre-warped at
the filter's frequency when it has one (so the eq 49 internal model sits exactly at
``exp(+-j omega dt)``). Tustin commutes with feedback, so the discrete block is the Tustin image
of the continuous law.

Anti-windup: when the output is limited, the state gets ``L (a_applied - a)``, with ``L``
placed (Ackermann) so that with the output held at a limit the state obeys the poles of
``G`` itself (Tustin-mapped). That is the UDE's own structure: ``u_d`` is then
``G * (eps_dot + k eps + u_d,applied)``, the estimate eq 17-18 forms from the control that was
actually applied, and a stable ``G`` keeps every state bounded, including the undamped
internal-model poles of eq 49 and the integrator of ``e``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.control.params import UdeAxisParams
from flightstack.core.errors import ConfigError, ControlInputError

# Inputs beyond this magnitude (SI) are not a state of a flying quadrotor; rejecting them keeps
# every product finite, so a limited output can never turn into inf/NaN.
INPUT_ABS_MAX = 1.0e6


@dataclass(frozen=True, slots=True)
class FilterTF:
    """A UDE filter ``G(s) = num(s)/den(s)`` (coefficients in descending powers of s).

    ``prewarp_rad_s``: frequency at which the Tustin discretisation is exact (``None``: plain
    Tustin).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    prewarp_rad_s: float | None = None


def first_order_filter(T_s: float) -> FilterTF:
    """Eq 45: ``G(s) = 1/(T s + 1)``; ``T_s`` > 0 [s]."""
    if not (math.isfinite(T_s) and T_s > 0.0):
        raise ConfigError(f"must be a finite number > 0, got {T_s!r}", where="T_s")
    return FilterTF(num=(1.0,), den=(T_s, 1.0))


def internal_model_filter(T_s: float, omega_rad_s: float, Q: float) -> FilterTF:
    """Eq 49: ``G = 1 - s/(s + 1/T) (s^2 + w^2)/(s^2 + (w/Q) s + w^2)``.

    Parameters
    ----------
    T_s : float
        Time constant of the high-pass part [s].
    omega_rad_s : float
        Disturbance frequency ``w`` [rad/s]: ``G(j w) = 1`` exactly (internal model).
    Q : float
        Quality of the notch in ``1 - G`` (dimensionless); higher is narrower.

    Returns
    -------
    FilterTF
        ``num = (w/Q + 1/T) s^2 + (w/(Q T)) s + w^2/T``,
        ``den = (s + 1/T)(s^2 + (w/Q) s + w^2)``, pre-warped at ``omega_rad_s``.
    """
    for name, v in (("T_s", T_s), ("omega_rad_s", omega_rad_s), ("Q", Q)):
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f"must be a finite number > 0, got {v!r}", where=name)
    w, q, inv_t = omega_rad_s, Q, 1.0 / T_s
    num = (w / q + inv_t, w / (q * T_s), w * w * inv_t)
    den = tuple(float(c) for c in np.polymul([1.0, inv_t], [1.0, w / q, w * w]))
    return FilterTF(num=num, den=den, prewarp_rad_s=omega_rad_s)


def filter_for(p: UdeAxisParams) -> FilterTF:
    """The filter an axis's parameters name (eq 45 or eq 49)."""
    if p.filter == "internal_model":
        return internal_model_filter(p.T_s, p.omega_rad_s, p.Q)
    return first_order_filter(p.T_s)


# ----------------------------------------------------------------------------- design


def _trim(c: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(np.abs(c) > 0.0)
    return c[nz[0] :] if nz.size else np.zeros(1)


def _companion(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Controllable canonical realisation of the proper ``num/den`` (A, B, C, D)."""
    lead = den[0]
    den = den / lead
    m = den.size - 1
    num = np.concatenate([np.zeros(m + 1 - num.size), num]) / lead
    if m == 0:
        return np.zeros((0, 0)), np.zeros(0), np.zeros(0), float(num[0])
    d = float(num[0])
    rem = num[1:] - d * den[1:]
    a = np.zeros((m, m))
    a[0, :] = -den[1:]
    a[1:, :-1] = np.eye(m - 1)
    b = np.zeros(m)
    b[0] = 1.0
    return a, b, rem.copy(), d


@dataclass(frozen=True, slots=True)
class UdeDesign:
    """The discretised block (numbers only; shared by every channel with the same parameters).

    State ``w`` (n values); inputs ``e`` and ``eps``; anti-windup signal ``aw = a_applied - a``::

        u_d[n]   = cd . w[n] + dd_e e[n] + dd_eps eps[n]
        w[n+1]   = ad w[n] + bd_e e[n] + bd_eps eps[n] + l_aw aw[n]
    """

    n: int
    ad: tuple[tuple[float, ...], ...]
    bd_e: tuple[float, ...]
    bd_eps: tuple[float, ...]
    cd: tuple[float, ...]
    dd_e: float
    dd_eps: float
    l_aw: tuple[float, ...]
    v_int: tuple[float, ...]  # the integrator mode (eigenvalue 1 of ad), for engage
    cd_v_int: float
    saturated_poles: tuple[complex, ...]

    @staticmethod
    def build(lambda_per_s: float, k_per_s: float, tf: FilterTF, dt_s: float) -> UdeDesign:
        """Discretise the UDE law for ``tf`` at ``dt_s`` (see the module docstring).

        Raises
        ------
        ConfigError
            ``G`` not strictly proper, not stable, ``G(0) != 1``, a pre-warp frequency at or
            beyond Nyquist, or a non-positive gain or period.
        """
        for name, v in (("lambda_per_s", lambda_per_s), ("k_per_s", k_per_s), ("dt_s", dt_s)):
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"must be a finite number > 0, got {v!r}", where=name)
        num = _trim(np.asarray(tf.num, dtype=float))
        den = _trim(np.asarray(tf.den, dtype=float))
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ConfigError("filter coefficients must be finite", where="filter")
        if den.size < 2 or num.size >= den.size:
            raise ConfigError("G(s) must be strictly proper (deg num < deg den)", where="filter")
        poles = np.roots(den)
        if not np.all(poles.real < 0.0):
            raise ConfigError(f"G(s) must be stable; poles {poles}", where="filter")
        scale = float(np.max(np.abs(den)))
        diff = den - np.concatenate([np.zeros(den.size - num.size), num])
        if abs(diff[-1]) > 1e-9 * scale:
            raise ConfigError(
                f"G(0) must be 1 (unity gain at DC, Theorem 2); got {num[-1] / den[-1]:.6g}", where="filter"
            )
        # H1 = s G / (1 - G) = num / P with (den - num) = s P.
        p_poly = diff[:-1]
        a_h, b_h, c_h, d_h = _companion(num, p_poly)
        nh = a_h.shape[0]
        lam, k = lambda_per_s, k_per_s
        n = 1 + nh
        a = np.zeros((n, n))
        b = np.zeros((n, 2))  # inputs (e, eps)
        c = np.zeros(n)
        if nh:
            a[1:, 0] = k * lam * b_h
            a[1:, 1:] = a_h
            b[1:, 0] = k * b_h
            b[1:, 1] = b_h
            c[1:] = c_h
        b[0, 0] = 1.0
        c[0] = k * lam * d_h
        d = np.array([k * d_h, d_h])

        if tf.prewarp_rad_s is None:
            dtw = dt_s
        else:
            w = tf.prewarp_rad_s
            if not (math.isfinite(w) and 0.0 < w * dt_s < math.pi):
                raise ConfigError(f"pre-warp frequency must be in (0, pi/dt), got {w!r}", where="filter")
            dtw = 2.0 * math.tan(0.5 * w * dt_s) / w
        eye = np.eye(n)
        m = eye - 0.5 * dtw * a
        ad = np.linalg.solve(m, eye + 0.5 * dtw * a)
        bd = np.linalg.solve(m, b * dtw)
        cd = np.linalg.solve(m.T, c)
        dd = d + 0.5 * (c @ bd)

        # Anti-windup injection: eig(ad - l cd) = Tustin images of G's poles (Ackermann, observer
        # form; single output, so the gain is unique and handles repeated poles).
        zpoles = (1.0 + 0.5 * dtw * poles) / (1.0 - 0.5 * dtw * poles)
        obs = np.vstack([cd @ np.linalg.matrix_power(ad, i) for i in range(n)])
        if np.linalg.cond(obs) > 1e12:
            raise ConfigError("UDE realisation is not observable; check the filter", where="filter")
        coeffs = np.real(np.poly(zpoles))
        phi = sum(coeffs[i] * np.linalg.matrix_power(ad, n - i) for i in range(n + 1))
        en = np.zeros(n)
        en[-1] = 1.0
        l_aw = np.asarray(phi @ np.linalg.solve(obs, en), dtype=float)
        got = np.linalg.eigvals(ad - np.outer(l_aw, cd))
        if not np.all(np.abs(got) < 1.0):
            raise ConfigError("anti-windup placement failed (ill-conditioned filter)", where="filter")

        # Integrator mode: eigenvector of ad at eigenvalue 1 (s = 0 maps to z = 1).
        _, _, vh = np.linalg.svd(ad - eye)
        v_int = vh[-1]
        cd_v = float(cd @ v_int)
        if abs(cd_v) < 1e-12 * max(1.0, float(np.max(np.abs(cd)))):
            raise ConfigError("integrator mode not observable; check the filter", where="filter")

        return UdeDesign(
            n=n,
            ad=tuple(tuple(float(x) for x in row) for row in ad),
            bd_e=tuple(float(x) for x in bd[:, 0]),
            bd_eps=tuple(float(x) for x in bd[:, 1]),
            cd=tuple(float(x) for x in cd),
            dd_e=float(dd[0]),
            dd_eps=float(dd[1]),
            l_aw=tuple(float(x) for x in l_aw),
            v_int=tuple(float(x) for x in v_int),
            cd_v_int=cd_v,
            saturated_poles=tuple(complex(z) for z in got),
        )


def _check(name: str, v: float) -> None:
    if not (-INPUT_ABS_MAX <= v <= INPUT_ABS_MAX):  # False for NaN too
        raise ControlInputError(f"{name} must be finite and within +-{INPUT_ABS_MAX:g}, got {v!r}")


# ----------------------------------------------------------------------------- channel


class UdeChannel:
    """One UDE channel with its state; call once per tick of the loop it was discretised for.

    Two-phase use, so that a caller that limits several channels together (the tilt of x and y)
    can tell each what it actually applied: ``u = command(e, e_dot, r_ddot)`` then
    ``commit(u_applied)``. ``step`` does both for a box limit.

    Parameters
    ----------
    lambda_per_s, k_per_s : float
        Design parameters of eqs 12 and 15 [1/s].
    b : float
        Input gain: output unit per channel acceleration unit (see ``UdeAxisParams``).
    filter_tf : FilterTF
        ``G(s)``; strictly proper, stable, ``G(0) = 1``.
    dt_s : float
        The loop period the block is discretised for [s].
    """

    __slots__ = (
        "lambda_per_s",
        "k_per_s",
        "b",
        "dt_s",
        "design",
        "_inv_b",
        "_n1",
        "_n3",
        "_m3",
        "_w",
        "_w0",
        "_a0",
        "_be0",
        "_bs0",
        "_c0",
        "_l0",
        "_de",
        "_ds",
        "_ad",
        "_be",
        "_bs",
        "_cd",
        "_l",
        "_pending",
        "_pe",
        "_ps",
        "_pa",
        "_pu",
        "_ud",
        "_committed_u",
    )

    def __init__(
        self, *, lambda_per_s: float, k_per_s: float, b: float, filter_tf: FilterTF, dt_s: float
    ) -> None:
        if not (math.isfinite(b) and b > 0.0):
            raise ConfigError(f"must be a finite number > 0, got {b!r}", where="b")
        self.design = UdeDesign.build(lambda_per_s, k_per_s, filter_tf, dt_s)
        self.lambda_per_s = float(lambda_per_s)
        self.k_per_s = float(k_per_s)
        self.b = float(b)
        self.dt_s = float(dt_s)
        self._inv_b = 1.0 / self.b
        d = self.design
        self._n1 = d.n == 1
        self._n3 = d.n == 3
        self._m3 = tuple(x for i in range(d.n) for x in (*d.ad[i], d.bd_e[i], d.bd_eps[i], d.l_aw[i]))
        self._a0 = d.ad[0][0]
        self._be0 = d.bd_e[0]
        self._bs0 = d.bd_eps[0]
        self._c0 = d.cd[0]
        self._l0 = d.l_aw[0]
        self._de = d.dd_e
        self._ds = d.dd_eps
        self._ad = d.ad
        self._be = d.bd_e
        self._bs = d.bd_eps
        self._cd = d.cd
        self._l = d.l_aw
        self.reset()

    @classmethod
    def from_params(cls, p: UdeAxisParams, dt_s: float) -> UdeChannel:
        """A channel for one axis's ``UdeAxisParams`` at loop period ``dt_s`` [s]."""
        return cls(lambda_per_s=p.lambda_per_s, k_per_s=p.k_per_s, b=p.b, filter_tf=filter_for(p), dt_s=dt_s)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Zero state (as at t = 0 of the paper: the closed form eq 46/47 with zero integral)."""
        self._w: tuple[float, ...] = (0.0,) * self.design.n
        self._w0 = 0.0
        self._pending = False
        self._pe = self._ps = self._pa = self._pu = 0.0
        self._ud = 0.0
        self._committed_u = 0.0

    @property
    def state(self) -> tuple[float, ...]:
        """The discrete state ``w`` (for tests and logs)."""
        return (self._w0,) if self._n1 else tuple(self._w)

    @property
    def u_d(self) -> float:
        """The last compensation term ``u_d`` [channel acceleration unit]."""
        return self._ud

    @property
    def lumped_estimate(self) -> float:
        """``D_hat = -u_d``: the lumped uncertainty as the channel model ``y_ddot = a + D`` sees it."""
        return -self._ud

    # ------------------------------------------------------------------ per tick
    def command(self, e: float, e_dot: float, r_ddot: float = 0.0) -> float:
        """The output ``u = b a`` for this tick, before any limit; ``commit`` must follow.

        Parameters
        ----------
        e : float
            Tracking error ``r - y`` [channel unit: rad or m].
        e_dot : float
            ``r_dot - y_dot`` with ``y_dot`` measured [unit/s].
        r_ddot : float
            Reference acceleration fed forward inside the braces (eq 14) [unit/s^2].

        Raises
        ------
        ControlInputError
            A non-finite or absurdly large input; the state is left unchanged.
        """
        _check("e", e)
        _check("e_dot", e_dot)
        _check("r_ddot", r_ddot)
        return self._command(e, e_dot, 0.0, r_ddot)

    def commit(self, u_applied: float) -> None:
        """Advance the state, telling it the output actually applied (``u`` from ``command`` or
        the limited value) [output unit]."""
        _check("u_applied", u_applied)
        if not self._pending:
            raise RuntimeError("UdeChannel.commit() without a preceding command()")
        self._commit(u_applied)

    def step(
        self, e: float, e_dot: float, r_ddot: float = 0.0, u_min: float = -math.inf, u_max: float = math.inf
    ) -> float:
        """``command`` + clamp to ``[u_min, u_max]`` + ``commit``; returns the applied output."""
        u = self.command(e, e_dot, r_ddot)
        ua = u_min if u < u_min else (u_max if u > u_max else u)
        self._commit(ua)
        return ua

    def engage(self, u_now: float | None, e: float, e_dot: float, r_ddot: float = 0.0) -> None:
        """Bumpless start: set the state so that ``command(e, e_dot, r_ddot)`` returns ``u_now``.

        Only the integrator mode is set (no filter oscillation is started); the exact UDE's
        initial-condition constant ``-(eps(0) + k e(0))/T`` is part of what it absorbs.
        ``u_now=None`` starts the exact UDE of eq 20 from rest: the estimate ``u_d`` is zero at
        this instant.
        """
        _check("e", e)
        _check("e_dot", e_dot)
        _check("r_ddot", r_ddot)
        if u_now is not None:
            _check("u_now", u_now)
        self._engage(u_now, e, e_dot, 0.0, r_ddot)

    def report_achieved(self, u_achieved: float) -> None:
        """After ``commit``: a later stage (the mixer) delivered ``u_achieved`` instead of the
        committed value; correct the state as if that had been committed [output unit]."""
        _check("u_achieved", u_achieved)
        self._report(u_achieved)

    # ------------------------------------------------------------------ unchecked (hot path)
    def _command(self, e: float, e_dot: float, r_dot: float, r_ddot: float) -> float:
        lam = self.lambda_per_s
        eps = lam * e + e_dot
        if self._n1:
            ud = self._c0 * self._w0 + self._de * e + self._ds * eps
        elif self._n3:
            c0, c1, c2 = self._cd
            w0, w1, w2 = self._w
            ud = c0 * w0 + c1 * w1 + c2 * w2 + self._de * e + self._ds * eps
        else:
            ud = self._de * e + self._ds * eps
            for c, w in zip(self._cd, self._w, strict=True):
                ud += c * w
        a = lam * e_dot + r_ddot + self.k_per_s * eps + ud
        u = self.b * a
        self._pe = e
        self._ps = eps
        self._pa = a
        self._pu = u
        self._ud = ud
        self._pending = True
        return u

    def _commit(self, u_applied: float) -> None:
        aw = 0.0 if u_applied == self._pu else u_applied * self._inv_b - self._pa
        e = self._pe
        eps = self._ps
        if self._n1:
            self._w0 = self._a0 * self._w0 + self._be0 * e + self._bs0 * eps + self._l0 * aw
        elif self._n3:
            a00, a01, a02, b0, s0, l0, a10, a11, a12, b1, s1, l1, a20, a21, a22, b2, s2, l2 = self._m3
            w0, w1, w2 = self._w
            self._w = (
                a00 * w0 + a01 * w1 + a02 * w2 + b0 * e + s0 * eps + l0 * aw,
                a10 * w0 + a11 * w1 + a12 * w2 + b1 * e + s1 * eps + l1 * aw,
                a20 * w0 + a21 * w1 + a22 * w2 + b2 * e + s2 * eps + l2 * aw,
            )
        else:
            w = self._w
            self._w = tuple(
                sum(a_ij * w_j for a_ij, w_j in zip(row, w, strict=True)) + be * e + bs * eps + li * aw
                for row, be, bs, li in zip(self._ad, self._be, self._bs, self._l, strict=True)
            )
        self._committed_u = u_applied
        self._pending = False

    def _step_limited(
        self, e: float, e_dot: float, r_dot: float, r_ddot: float, lim: float
    ) -> tuple[float, bool]:
        """``_command``, clamp to ``[-lim, lim]``, ``_commit`` in one call (the attitude loop's
        hot path); returns ``(applied output, clamped)``. Same arithmetic, same state after."""
        if not self._n1:
            u = self._command(e, e_dot, r_dot, r_ddot)
            if u > lim:
                ua, sat = lim, True
            elif u < -lim:
                ua, sat = -lim, True
            else:
                ua, sat = u, False
            self._commit(ua)
            return ua, sat
        lam = self.lambda_per_s
        eps = lam * e + e_dot
        w0 = self._w0
        ud = self._c0 * w0 + self._de * e + self._ds * eps
        a = lam * e_dot + r_ddot + self.k_per_s * eps + ud
        u = self.b * a
        self._pe = e
        self._ps = eps
        self._pa = a
        self._pu = u
        self._ud = ud
        if u > lim:
            ua, sat = lim, True
        elif u < -lim:
            ua, sat = -lim, True
        else:
            ua, sat = u, False
        aw = 0.0 if ua == u else ua * self._inv_b - a
        self._w0 = self._a0 * w0 + self._be0 * e + self._bs0 * eps + self._l0 * aw
        self._committed_u = ua
        self._pending = False
        return ua, sat

    def _report(self, u_achieved: float) -> None:
        extra = (u_achieved - self._committed_u) * self._inv_b
        if extra == 0.0:
            return
        if self._n1:
            self._w0 += self._l0 * extra
        else:
            self._w = tuple(w + li * extra for w, li in zip(self._w, self._l, strict=True))
        self._committed_u = u_achieved

    def _engage(self, u_now: float | None, e: float, e_dot: float, r_dot: float, r_ddot: float) -> None:
        lam = self.lambda_per_s
        eps = lam * e + e_dot
        direct = self._de * e + self._ds * eps
        base = lam * e_dot + r_ddot + self.k_per_s * eps
        ud_target = (u_now * self._inv_b - base) if u_now is not None else 0.0
        alpha = (ud_target - direct) / self.design.cd_v_int
        v = self.design.v_int
        if self._n1:
            self._w0 = alpha * v[0]
        else:
            self._w = tuple(alpha * vi for vi in v)
        self._pending = False
