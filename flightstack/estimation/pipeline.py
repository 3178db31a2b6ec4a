"""What a position pipeline supplies to the shared estimator (the ``paper`` and ``fused`` contract).

:class:`flightstack.estimation.base.Estimator` does everything both pipelines share (sample
checks, attitude and IMU history, the sonar-gated vertical filter, integrity, health, the
ground and take-off calls) and calls these methods where the pipelines differ.
:class:`~flightstack.estimation.paper.PaperEstimator` and
:class:`~flightstack.estimation.fused.FusedEstimator` implement every one of them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from flightstack.estimation.attitude import HistEntry

#: A pipeline's estimate: position, velocity (NED) and their 1-sigma confidences.
PipelineState = tuple[
    float, float, float, float, float, float, tuple[float, float, float], tuple[float, float, float]
]


class PipelineContract(ABC):
    """The methods a pipeline implements (called by the shared estimator, in flight-clock time)."""

    # ---- IMU (predict)

    @abstractmethod
    def _predict_air(self, dt: float, an: float, ae: float, ad: float, roll: float, pitch: float) -> None:
        """One IMU step in the air, after the vertical filter's prediction (mean NED
        acceleration over the step ``an, ae, ad``; attitude at its end)."""

    # ---- flow

    @abstractmethod
    def _flow_height(self, e_mid: HistEntry) -> float:
        """The height that scales a flow sample whose interval is centred on history entry ``e_mid``."""

    @abstractmethod
    def _flow_update(self, t: float, dt: float, e_mid: HistEntry, cr: float, sr: float, cp: float,
                     sp: float, vbx: float, vby: float, sig_v: float, h: float) -> tuple[bool, float, float]:
        """Take one gyro-compensated flow body velocity ``(vbx, vby)`` (1-sigma ``sig_v``) at
        height ``h`` (``cr, sr, cp, sp``: cos/sin of roll and pitch at ``e_mid``); returns
        (accepted, the measured NED velocity north, east)."""

    @abstractmethod
    def _flow_low_quality(self, dt: float) -> None:
        """A flow sample below ``min_flow_quality`` (integration time ``dt``) was rejected."""

    # ---- sonar

    @abstractmethod
    def _range_taken(self, t: float, h: float, reset: bool) -> None:
        """The vertical filter took sonar height ``h`` (``reset``: re-initialised to it)."""

    @abstractmethod
    def _dead_zone_entered(self) -> None:
        """The sonar has just read below its minimum near the floor (take-off, landing)."""

    @abstractmethod
    def _below_min_reading(self, lo_m: float) -> None:
        """A dead-zone reading: the sonar says the height is below ``lo_m``."""

    # ---- ground, take-off

    @abstractmethod
    def _ground_state(self) -> None:
        """On the ground: z = 0, at rest; x, y where they are."""

    @abstractmethod
    def _take_off(self, t_s: float) -> None:
        """The runtime's take-off call, after the ground state."""

    @abstractmethod
    def _reset_xy(self) -> None:
        """x, y = 0 now."""

    # ---- estimate out

    @abstractmethod
    def _height(self) -> float:
        """The estimated height above the floor now, m."""

    @abstractmethod
    def _velocity(self) -> tuple[float, float, float]:
        """The estimated NED velocity now, m/s."""

    @abstractmethod
    def _state(self, t_s: float) -> PipelineState:
        """Position, velocity and their 1-sigma confidences at ``t_s``."""

    @abstractmethod
    def _sigmas(self, t: float) -> tuple[float, float, float]:
        """1-sigma horizontal position, horizontal velocity and height (variance_growth)."""
