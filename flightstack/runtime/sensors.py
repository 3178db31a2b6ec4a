"""The flight's sensor side: the estimator feed (with frozen-IMU detection), the land detector's
and hover-thrust estimator's feed (with stuck-sonar detection), and the safety supervisor's
inputs. The IMU, sonar and land-detector state it keeps is read by the loops and the safe path."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any

from flightstack.core.types import StateEstimate
from flightstack.runtime.timing import (
    BLIND_IMU_FRESH_S,
    HOVER_LEARN_AFTER_S,
    IMU_FROZEN_REPEATS,
    SONAR_STUCK_MOVE_M,
    SONAR_STUCK_S,
)
from flightstack.safety.land_detector import LandState

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight


class SensorFeed:
    """Estimator feed, land detector feed and supervisor inputs of one :class:`Flight`."""

    def __init__(self, f: Flight) -> None:
        self.f = f
        self._imu_seq = 0
        self._flow_seq = 0
        self._range_seq = 0
        self._land_state = LandState.LANDED
        self.fresh_range = False
        self._imu_key: tuple[float, ...] = ()
        self._rng_t = -math.inf
        self._rng_d = math.nan
        self._rng_same_since = -math.inf
        self._rng_moved_m = 0.0
        self._land_t = math.nan
        self.sonar_stuck = False
        self.imu_changed_s = -math.inf
        self._imu_repeats = 0
        self.imu_dt_s = 0.002  # mean IMU sample spacing, learnt (the hold age scales with it)
        self.have_sonar = False
        self.sonar_rose = False

    async def estimator_loop(self) -> None:
        """Feeds every new IMU sample (and any new flow/range) to the estimator.

        With a motor-level backend in lockstep the attitude loop already wakes at the IMU rate,
        so it calls :meth:`estimator_feed` itself and this task only idles: one wake-up per
        sample instead of two.
        """
        imu_box = self.f.backend.imu
        while not self.f._estimator_inline:
            await imu_box.wait_newer(self._imu_seq)
            self.estimator_feed()
        await asyncio.Event().wait()

    def estimator_feed(self) -> None:
        b = self.f.backend
        imu_box = b.imu
        if imu_box.seq == self._imu_seq:
            return
        imu = imu_box.get()
        self._imu_seq = imu_box.seq
        if imu is None:
            return
        # a real IMU never repeats a sample exactly: repeats are a frozen sensor, and its age is
        # counted from the last sample that changed (the supervisor's imu_stale, the attitude
        # loop's hold and the blind descent all use it)
        key = (
            imu.rate_x_rad_s,
            imu.rate_y_rad_s,
            imu.rate_z_rad_s,
            imu.acc_x_m_s2,
            imu.acc_y_m_s2,
            imu.acc_z_m_s2,
        )
        if key != self._imu_key:
            self._imu_key = key
            gap = imu.timestamp_s - self.imu_changed_s
            if 0.0 < gap < 0.1:
                self.imu_dt_s += 0.05 * (gap - self.imu_dt_s)
            self.imu_changed_s = imu.timestamp_s
            self._imu_repeats = 0
        else:
            self._imu_repeats += 1
            if self._imu_repeats == IMU_FROZEN_REPEATS:
                self.f.event(
                    self.f._t_rel(),
                    "imu_frozen",
                    f"{IMU_FROZEN_REPEATS} identical IMU samples: treated as stale",
                )
        est = self.f.c.estimator
        flow_src = self.f.flow_source if self.f.flow_source is not None else b
        t = imu.timestamp_s
        if True:
            est.on_imu(imu)
            if flow_src.flow.seq != self._flow_seq:
                self._flow_seq = flow_src.flow.seq
                f = flow_src.flow.get()
                if f is not None:
                    est.on_flow(f)
            if flow_src.range.seq != self._range_seq:
                self._range_seq = flow_src.range.seq
                r = flow_src.range.get()
                if r is not None:
                    est.on_range(r)
            self.f.est_stats.tick(t, t, 0.0, 0.0)

    def land_update(self, now: float, mt: float, est: StateEstimate) -> None:
        """Feed the land detector and the hover-thrust estimator; log land-state changes."""
        b = self.f.backend
        fs = self.f.flow_source if self.f.flow_source is not None else b
        imu = b.imu.get()
        rng = fs.range.get()
        fresh = rng is not None and now - rng.timestamp_s <= 0.5
        self.fresh_range = fresh
        if rng is not None:
            self.have_sonar = True
            if fresh and rng.distance_m > rng.min_distance_m + self.f.land.p.sonar_rise_m:
                self.sonar_rose = True
            if rng.timestamp_s > self._rng_t:
                # a sonar is stuck when it holds one reading while the vehicle moves: the
                # accelerometer-tracked vertical speed (the blind descent's filter) integrated
                # since the reading last changed exceeds SONAR_STUCK_MOVE_M, for at least
                # SONAR_STUCK_S. A steady hover with a quantised sonar holds its reading too,
                # and a PX4FLOW repeats the last reading in every flow message: neither moves.
                self._rng_t = rng.timestamp_s
                if rng.distance_m != self._rng_d:
                    self._rng_d = rng.distance_m
                    self._rng_same_since = rng.timestamp_s
                    self._rng_moved_m = 0.0
                held = rng.timestamp_s - self._rng_same_since
                stuck = (
                    held >= SONAR_STUCK_S
                    and abs(self._rng_moved_m) > SONAR_STUCK_MOVE_M
                    and rng.distance_m > rng.min_distance_m + 0.05
                    and self.f.land.state is not LandState.LANDED
                )
                if stuck and not self.sonar_stuck:
                    self.f.event(
                        mt,
                        "sonar_stuck",
                        f"one reading of {rng.distance_m:.3f} m for {held:.2f} s while the vehicle "
                        f"moved {self._rng_moved_m:+.2f} m",
                    )
                self.sonar_stuck = stuck
        dt_land = min(max(now - self._land_t, 0.0), 0.05) if math.isfinite(self._land_t) else 0.0
        self._land_t = now
        self._rng_moved_m += self.f.blind.vz_m_s * dt_land
        trusted = est.healthy and not getattr(est, "integrity", "") and not self.f.blind.active
        commanding = self.f._autonomous and self.f._mode not in ("disarmed", "manual", "armed")
        thrust = self.f._thrust_n if commanding and self.f._thrust_n > 0.0 else math.nan
        link = b.link.get()
        st = self.f.land.update(
            now,
            imu=imu if now - self.imu_changed_s <= BLIND_IMU_FRESH_S else None,
            thrust_n=thrust,
            hover_thrust_n=self.f.hover.value_n,
            vz_m_s=est.vz_m_s if trusted else None,
            z_m=est.z_m if trusted else None,
            rng=rng,
            range_fresh=fresh,
            vehicle_landed=link.landed_state if link is not None else "",
        )
        if st.state is not self._land_state:
            self.f.event(mt, "land_detector", f"{self._land_state.value}->{st.state.value}: {st.detail}")
            if st.airborne and self.f.hover.samples == 0 and math.isfinite(thrust):
                self.f.hover.seed(thrust)  # the lift-off thrust: close to the hover thrust
            self._land_state = st.state
        imu_fresh = now - self.imu_changed_s <= BLIND_IMU_FRESH_S
        if imu is not None:
            # learn the hover thrust airborne, clear of the ground (not in the sonar's dead zone:
            # in ground contact the floor carries part of the weight) and only on fresh samples
            # (a stale accelerometer would feed the thrust back to itself)
            in_dead_zone = (
                self.f._mode == "land"
                and fresh
                and rng is not None
                and rng.distance_m <= rng.min_distance_m + 0.05
            )
            since = self.f.land.airborne_since_s
            settled = since is not None and now - since >= HOVER_LEARN_AFTER_S
            if st.airborne and settled and math.isfinite(thrust) and imu_fresh and not in_dead_zone:
                self.f.hover.update(now, thrust, imu)
            if not self.f.blind.active:
                self.f.blind.observe(imu)
                self.f.blind.track(now, imu, rng, fresh, imu_fresh)

    def height_hint(self) -> float | None:
        """Best guess of the height above the floor for bounding a blind descent: the sonar while
        it reads in range, else the fence ceiling (the estimate is not trusted here)."""
        fs = self.f.flow_source if self.f.flow_source is not None else self.f.backend
        rng = fs.range.get()
        if rng is not None and self.fresh_range and rng.min_distance_m < rng.distance_m < rng.max_distance_m:
            return rng.distance_m
        return float(self.f.c.supervisor_params.fence_alt_max_m)

    def supervisor_inputs(self, now_s: float, est: StateEstimate) -> Any:
        b = self.f.backend
        fs = self.f.flow_source if self.f.flow_source is not None else b
        flow = fs.flow.get()
        rng = fs.range.get()
        imu = b.imu.get()
        bat = b.battery.get()
        return self.f.c.make_inputs(
            now_s=self.f.mission_time(now_s) if not math.isnan(self.f._t0_s) else 0.0,
            estimate=est,
            flow_age_s=(now_s - flow.timestamp_s) if flow else math.inf,
            range_age_s=(now_s - rng.timestamp_s) if rng else math.inf,
            # from the last sample that changed: a frozen IMU repeating itself is a stale one
            imu_age_s=(now_s - self.imu_changed_s) if imu else math.inf,
            flow_quality=flow.quality if flow else 0,
            link=b.link.get(),
            rc=b.rc.get(),
            battery_v=bat.voltage_v if bat else math.nan,
            attitude_loop_age_s=((now_s - self.f.att_stats.last_tick_s) if self.f.att_stats.ticks else 0.0)
            if self.f._att_used
            else None,
            position_loop_age_s=(now_s - self.f.pos_stats.last_tick_s) if self.f.pos_stats.ticks else 0.0,
            armed=self.f._vehicle_reports_armed(now_s),
            # the land detector's state: the simulator's truth never decides anything
            on_ground=self.f.land.state is LandState.LANDED,
            sonar_stuck=self.sonar_stuck,
        )
