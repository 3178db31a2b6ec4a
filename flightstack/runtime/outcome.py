"""How a flight ended (:class:`FlightOutcome`) and the exceptions that end it."""

from __future__ import annotations

from dataclasses import dataclass, field


class StopFlight(Exception):
    """Raised inside the TaskGroup to end the flight (normal end or stop request)."""


class _LoopFailed(Exception):
    """A loop task failed; carries the original exception (the director runs the safe path)."""


@dataclass
class FlightOutcome:
    completed: bool = False
    failsafes: list[str] = field(default_factory=list)
    error: BaseException | None = None
    refused: str | None = None  # pre-arm / arm refusal reason
    link_lost: bool = False
    aborted: str | None = None  # signal / crash / timeout
    stats: dict[str, dict[str, float]] = field(default_factory=dict)
    end_mode: str = "disarmed"
    #: "take-off failed: <reason>" when the vehicle never left the ground (disarmed on it)
    takeoff_failed: str | None = None
    #: the operator ended the flight: "land_now" (SIGINT / key) or "stop" (second signal / SIGTERM)
    operator_stop: str | None = None
    #: the safe path and last-resort actions taken, in order (e.g. "blind_descent", "hand_over")
    safe_actions: list[str] = field(default_factory=list)
    #: the flight ended with the vehicle on the ground (land detector) and disarmed
    landed_disarmed: bool = False
