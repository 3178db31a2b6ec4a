"""The scripted safety pilot both simulated vehicles fly with (RC sticks and switches, by time).

A script is ``(t_s, "action")`` pairs or objects with ``t_s``/``action`` and optional stick
fields ``roll_norm``/``pitch_norm``/``yaw_norm``/``throttle_norm`` (a mission's ``pilot:``
actions). Each vehicle names its own actions (:class:`PilotVocabulary`: the PX4 vehicle's
``take_over``/``release``/``mode:NAME``/..., the AscTec emulator's ``serial_enable_off``/...
with aliases); parsing, stick clamping and the clock are shared here. Times count from the
vehicle's own start of the mission clock (first arming + spool-up on PX4, first motor start on
the AscTec); :class:`ScriptedPilot` hands out the steps whose time has come, and takes actions
from signal handlers or other threads (``request``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from drivers.px4_params import Px4Mode
from flightstack.core.errors import ConfigError

#: sticks centred, throttle at mid (hold height)
CENTRED_STICKS = (0.0, 0.0, 0.0, 0.5)


@dataclass(frozen=True, slots=True)
class PilotStep:
    """One scripted pilot action, ``t_s`` seconds after the vehicle's mission-clock start.

    ``kind`` is one of the vehicle's :attr:`PilotVocabulary.kinds` (``action`` is the same
    name); ``mode`` is set for ``mode:NAME`` steps, ``sticks`` (roll, pitch, yaw -1..1,
    throttle 0..1) for ``sticks`` steps.
    """

    t_s: float
    kind: str
    mode: Px4Mode | None = None
    sticks: tuple[float, float, float, float] = CENTRED_STICKS

    @property
    def action(self) -> str:
        return self.kind


@dataclass(frozen=True, slots=True)
class PilotVocabulary:
    """The actions one vehicle's pilot knows: ``kinds``, ``aliases`` (other name -> kind);
    ``label`` names the vehicle in the error text (e.g. ``"AscTec "``)."""

    kinds: tuple[str, ...]
    aliases: Mapping[str, str] = field(default_factory=dict)
    label: str = ""


def clamp_sticks(s: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Roll, pitch, yaw into -1..1 and throttle into 0..1; not finite -> centred."""
    c = [min(1.0, max(-1.0, v)) if math.isfinite(v) else 0.0 for v in s[:3]]
    thr = min(1.0, max(0.0, s[3])) if math.isfinite(s[3]) else 0.5
    return (c[0], c[1], c[2], thr)


def parse_pilot_script(script: Iterable[Any] | None, vocabulary: PilotVocabulary) -> tuple[PilotStep, ...]:
    """The script as :class:`PilotStep` sorted by time (ConfigError on an unknown action, a time
    that is not finite or a ``sticks:`` without four values).

    String actions: a kind of ``vocabulary`` (or an alias), ``mode:NAME`` when ``mode`` is one of
    its kinds, ``sticks:roll,pitch,yaw,throttle`` (or ``sticks`` with the object's stick fields).
    """
    steps: list[PilotStep] = []
    for item in script or ():
        if isinstance(item, PilotStep):
            steps.append(item)
            continue
        if isinstance(item, tuple | list) and len(item) == 2:
            t_s, action = float(item[0]), str(item[1])
            sticks_attr: tuple[float, float, float, float] | None = None
        else:
            t_s, action = float(item.t_s), str(item.action)
            sticks_attr = (
                float(getattr(item, "roll_norm", 0.0)),
                float(getattr(item, "pitch_norm", 0.0)),
                float(getattr(item, "yaw_norm", 0.0)),
                float(getattr(item, "throttle_norm", 0.5)),
            )
        if not math.isfinite(t_s):
            raise ConfigError(f"pilot action time must be finite, got {t_s!r}", where="pilot")
        steps.append(_step(t_s, action, sticks_attr, vocabulary))
    return tuple(sorted(steps, key=lambda s: s.t_s))


def _step(
    t_s: float,
    action: str,
    sticks_attr: tuple[float, float, float, float] | None,
    vocabulary: PilotVocabulary,
) -> PilotStep:
    kind, _, arg = action.partition(":")
    kind = kind.strip().lower()
    kind = vocabulary.aliases.get(kind, kind)
    if kind not in vocabulary.kinds:
        raise ConfigError(
            f"unknown {vocabulary.label}pilot action {action!r}; one of {', '.join(vocabulary.kinds)}",
            where="pilot",
        )
    if kind == "mode":
        return PilotStep(t_s, "mode", mode=Px4Mode.from_name(arg))
    if kind != "sticks":
        return PilotStep(t_s, kind)
    if arg:
        parts = [float(v) for v in arg.split(",")]
        if len(parts) != 4:
            raise ConfigError(f"sticks needs roll,pitch,yaw,throttle: {action!r}", where="pilot")
        sticks = (parts[0], parts[1], parts[2], parts[3])
    else:
        sticks = sticks_attr if sticks_attr is not None else CENTRED_STICKS
    return PilotStep(t_s, "sticks", sticks=clamp_sticks(sticks))


class ScriptedPilot:
    """The script's clock and the actions asked for from outside the vehicle's loop.

    ``due(script_t_s)`` returns the steps whose time has come (each once, in order);
    ``request(action)`` is safe from a signal handler or another thread (a deque append, no
    lock that the interrupted loop could be holding); ``take_requests()`` empties that queue.
    """

    def __init__(self, steps: Iterable[PilotStep]) -> None:
        self.steps = tuple(steps)
        self._next = 0
        self._requests: deque[str] = deque()

    @property
    def pending(self) -> bool:
        """Scripted steps are still to come."""
        return self._next < len(self.steps)

    def due(self, script_t_s: float) -> list[PilotStep]:
        out: list[PilotStep] = []
        while self._next < len(self.steps) and self.steps[self._next].t_s <= script_t_s:
            out.append(self.steps[self._next])
            self._next += 1
        return out

    def request(self, action: str) -> None:
        self._requests.append(action)

    def take_requests(self) -> list[str]:
        out: list[str] = []
        while self._requests:
            out.append(self._requests.popleft())
        return out
