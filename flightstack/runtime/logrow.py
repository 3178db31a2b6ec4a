"""The flight log's row builder: one CSV row per position tick, in the log's column order
(docs/log-format.md). Truth enters the row for the log only; it decides nothing."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from flightstack.core.types import Reference, StateEstimate
from flightstack.log.columns import EXTRA_COLUMNS, REQUIRED_COLUMNS, TRUTH_COLUMNS
from flightstack.runtime.timing import NONE3, NONE9

if TYPE_CHECKING:
    from flightstack.runtime.app import Flight


class LogRowBuilder:
    """Builds and writes the rows of one flight's log.

    Reads from ``flight`` its log writer (whose columns must be the runtime's layout: required,
    truth when the log has them, extra; else ``RuntimeError``), backend (battery voltage),
    injected disturbances, loop statistics and, for every row, its mode, phase, thrust and the
    attitude loop's last torques and UDE estimates.
    """

    __slots__ = ("f", "logw", "backend", "dist", "forces", "att_stats", "pos_stats", "att_used", "log_truth")

    def __init__(self, flight: Flight) -> None:
        log_writer = flight.logw
        self.f = flight
        self.logw = log_writer
        self.backend = flight.backend
        self.dist = flight.dist
        self.forces = flight.c.force_disturbances
        self.att_stats = flight.att_stats
        self.pos_stats = flight.pos_stats
        self.att_used = flight._att_used
        self.log_truth = "x_true_m" in log_writer.columns
        expected = len(REQUIRED_COLUMNS) + (len(TRUTH_COLUMNS) if self.log_truth else 0) + len(EXTRA_COLUMNS)
        if (
            tuple(log_writer.columns[: len(REQUIRED_COLUMNS)]) != REQUIRED_COLUMNS
            or len(log_writer.columns) != expected
        ):
            raise RuntimeError("flight log columns do not match the runtime's row layout")

    def write_log_row(
        self,
        mt: float,
        ref: Reference,
        est: StateEstimate,
        truth: Any,
        roll_ref: float,
        pitch_ref: float,
        ude: tuple[float, float, float],
        autonomous: bool,
    ) -> None:
        """One CSV row, built directly in the log's column order (this runs at 100 Hz).

        Commands and UDE estimates the stack did not produce this tick (not autonomous, or an
        attitude-level backend without our attitude loop) are empty cells, not NaN."""
        f = self.f
        mode, phase, thrust_n = f._mode, f._phase, f._thrust_n
        motor = autonomous and self.att_used
        tau: tuple[float | None, ...] = f.att_loop.last_tau if motor else NONE3
        aude: tuple[float | None, ...] = f.att_loop.last_att_ude if motor else NONE3
        ude_out: tuple[float | None, ...] = ude if autonomous else NONE3
        rr = roll_ref if autonomous else None
        pr = pitch_ref if autonomous else None
        d = self.dist
        bat = self.backend.battery.get()
        row: list[Any] = [
            mt, mode, ref.x_m, ref.y_m, ref.z_m, ref.yaw_rad,
            est.x_m, est.y_m, est.z_m, est.vx_m_s, est.vy_m_s, est.vz_m_s,
            est.roll_rad, est.pitch_rad, est.yaw_rad, rr, pr,
            thrust_n if autonomous else None, tau[0], tau[1], tau[2],
            ude_out[0], ude_out[1], ude_out[2], aude[0], aude[1], aude[2],
            est.flow_quality, est.range_m if est.range_m == est.range_m else None,
        ]  # fmt: skip
        if self.log_truth:
            if truth is not None:
                p, v = truth.pos_ned_m, truth.vel_ned_m_s
                row += (p[0], p[1], p[2], v[0], v[1], v[2], truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
            else:
                row += NONE9
        row += (
            ref.vx_m_s, ref.vy_m_s, ref.vz_m_s, ref.ax_m_s2, ref.ay_m_s2, ref.az_m_s2,
            phase, 1 if est.healthy else 0,
            est.rate_x_rad_s, est.rate_y_rad_s, est.rate_z_rad_s,
            d.at("roll_ref", mt), d.at("pitch_ref", mt), d.at("tau_roll", mt), d.at("tau_pitch", mt),
            d.at("tau_yaw", mt), self._force_at("force_x", mt), self._force_at("force_y", mt),
            self._force_at("force_z", mt),
            self.att_stats.rate_hz() if self.att_used else None, self.pos_stats.rate_hz(),
            bat.voltage_v if bat else None,
        )  # fmt: skip
        self.logw.write_row(row)
        self.logw.maybe_flush(time.monotonic())

    def _force_at(self, point: str, mt: float) -> float:
        forces = self.forces
        return forces.at(point, mt) if forces.has(point) else 0.0
