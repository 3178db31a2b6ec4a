"""The AscTec backend's telemetry: decoded LL/HL frames into the mailboxes, through the
plausibility limits of :mod:`drivers.plausibility` (a layer of
:class:`drivers.asctec_backend.AsctecBackend`; see :mod:`drivers.asctec_base`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from drivers import asctec_hl as hl
from drivers import asctec_ll as ll
from drivers.asctec_authority import AsctecAuthority
from drivers.plausibility import battery_problem, imu_problem
from flightstack.core.types import (
    BatterySample,
    ImuSample,
)

log = logging.getLogger("drivers.asctec_backend")


class AsctecTelemetry(AsctecAuthority):
    """A layer of :class:`drivers.asctec_backend.AsctecBackend` (see the module docstring)."""

    def _on_messages(self, msgs: list[Any], t_rx_mono: float, nbytes: int) -> None:
        if self._closed:
            return
        t_rx = t_rx_mono + self._offset_s
        self._last_rx_s = t_rx
        if self.mode == "ll":
            for m in msgs:
                self._on_ll(m, t_rx)
        else:
            for m in msgs:
                self._on_hl(m, t_rx)

    def _implausible(self, what: str, detail: str, t_s: float) -> None:
        """Drop one implausible sample or frame: counted, reported at most once a second."""
        line = self.rejections.note(what, detail, t_s)
        if line is not None:
            self._event("asctec_implausible", line, logging.WARNING)

    def _publish_imu(self, m: ll.ImuCalcData | hl.HlImu, t_s: float) -> None:
        values = (
            m.roll_rad, m.pitch_rad, m.yaw_rad,
            m.rate_x_rad_s, m.rate_y_rad_s, m.rate_z_rad_s,
            m.acc_x_m_s2, m.acc_y_m_s2, m.acc_z_m_s2,
        )  # fmt: skip
        bad = imu_problem(*values)
        if bad is not None:
            self._implausible(bad[0], f"IMU {bad[1]}", t_s)
            return
        if isinstance(m, hl.HlImu):
            why = self._hl_imu_time.check(m.timestamp_us / 1e6, t_s)
            if why is not None:
                self._implausible("time", f"HLI_IMU {why}", t_s)
                return
        self.imu.publish(ImuSample(t_s, *values))
        self._m["imu"].tick(t_s)
        self._have_imu = True
        prev = self._last_imu_t_s
        self._last_imu_t_s = t_s
        if prev is not None and self._commanding and self._seq is None:
            airborne = self._flying if self.mode == "ll" else self._hl_airborne(t_s)
            self.thrust_map.update(self._last_thrust_cmd, m.acc_z_m_s2, t_s - prev, airborne=airborne)

    def _hl_airborne(self, t_s: float) -> bool:
        # The HL status has no "flying" flag: take motors running and commanded for over 1 s; the
        # thrust map's near-hover window rejects the ground phase of a takeoff.
        return self._motors_on_since_s is not None and t_s - self._motors_on_since_s > 1.0

    def _on_ll(self, m: ll.LlMessage, t_rx: float) -> None:
        if isinstance(m, ll.ImuCalcData):
            # the LL fills the struct when the poll arrives and answers in bit order: the di ack,
            # LL_STATUS, then IMU_CALCDATA, so the sample is that many bytes older than its last byte
            self._publish_imu(m, t_rx - self._ll_imu_reply_b * self._byte_time_s)
        elif isinstance(m, ll.LlStatus):
            self._on_status(
                t_rx, "LL_STATUS", m.battery_voltage_1_v, m.motors_on, m.emergency, m.serial_enabled, m.flying
            )
        elif isinstance(m, ll.RcData):
            self._on_rc(t_rx, m.serial_switch_on, m.lock, m.sticks_norm(), m.channels_out)
        elif isinstance(m, ll.Ack):
            self._m["ack"].tick(t_rx)
        elif isinstance(m, ll.CtrlOut):
            self._m["ctrl_out"].tick(t_rx)
            self.ctrl_out = m

    def _on_rc(
        self, t_rx: float, switch_on: bool, present: bool, sticks: tuple[float, float, float, float],
        channels: Sequence[int],
    ) -> None:
        """An RC frame (LL RC_DATA or HL RC): the pilot's switch, lock and sticks."""
        self._m["rc"].tick(t_rx)
        self._have_rc = True
        self._rc_switch_on = switch_on
        self._rc_present = present
        self._last_sticks = sticks
        self.rc_channels_norm = tuple(min(1.0, max(0.0, c / ll.RC_CHANNEL_MAX)) for c in channels)
        self._update_authority(t_rx)
        self._publish_rc(t_rx)

    def _on_status(
        self, t_rx: float, frame: str, battery_v: float, motors_on: bool, emergency: bool,
        serial_enabled: bool, flying: bool | None,
    ) -> None:
        """A status frame (LL_STATUS or HLI_STATUS; only LL_STATUS says ``flying``)."""
        why = battery_problem(battery_v)
        if why is not None:  # the whole frame: its mode bits are no more trustworthy
            self._implausible("battery", f"{frame} {why}", t_rx)
            return
        self._m["status"].tick(t_rx)
        self._have_status = True
        self._set_motors(motors_on, t_rx)
        if flying is not None:
            self._flying = flying
        self._emergency = emergency
        changed = serial_enabled != self._status_serial_enabled
        self._status_serial_enabled = serial_enabled
        self.battery.publish(BatterySample(t_rx, battery_v))
        self._update_authority(t_rx)
        if changed and self._have_rc:
            self._publish_rc(t_rx)
        self._publish_link(t_rx, heartbeat=True)

    def _on_hl(self, m: hl.HlMessage, t_rx: float) -> None:
        if isinstance(m, hl.HlImu):
            self._publish_imu(m, t_rx - hl.device_frame_len(hl.HLI_PACKET_ID_IMU) * self._byte_time_s)
        elif isinstance(m, hl.HlRc):
            self._on_rc(t_rx, m.serial_switch_on, m.present, m.sticks_norm(), m.channels)
            self._publish_link(t_rx, heartbeat=True)  # STATUS is only 2 Hz on this path
        elif isinstance(m, hl.HlStatus):
            self._on_status(
                t_rx, "HLI_STATUS", m.battery_voltage_v, m.motors_running, m.emergency, m.serial_enabled, None
            )
        elif isinstance(m, hl.HlAck):
            self._m["ack"].tick(t_rx)
            self._hl_acks[m.packet_id] = t_rx
            if m.packet_id == hl.HLI_PACKET_ID_CONFIG:
                self._hl_axis_confirmed = self._hl_axis_wanted

    def _set_motors(self, on: bool, t_s: float) -> None:
        if on and not self._motors_on:
            self._motors_on_since_s = t_s
        elif not on:
            self._motors_on_since_s = None
        self._motors_on = on
