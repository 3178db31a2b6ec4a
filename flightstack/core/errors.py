"""Error hierarchy. Pure code raises these; the CLI turns them into one-line messages."""

from __future__ import annotations


class FlightStackError(Exception):
    """Base of every error the stack raises on purpose."""


class ConfigError(FlightStackError, ValueError):
    """Invalid parameters, mission file or CLI argument (exit code 2).

    ``where`` names the place (``file:line: key``) when known.
    """

    def __init__(self, message: str, where: str | None = None) -> None:
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)


class ControlInputError(FlightStackError, ValueError):
    """A control law was handed a non-finite or otherwise invalid input."""


class BackendError(FlightStackError):
    """The vehicle backend failed."""


class BackendUnreachable(BackendError):
    """Could not connect to the vehicle (exit code 3)."""


class LinkLost(BackendError):
    """The link to the vehicle was lost mid-flight (exit code 3)."""


class CommandRejected(BackendError):
    """The vehicle refused a command; ``result`` carries the vehicle's own answer (exit code 1)."""

    def __init__(self, command: str, result: str, detail: str = "") -> None:
        self.command = command
        self.result = result
        self.detail = detail
        super().__init__(f"{command} refused by vehicle: {result}" + (f" ({detail})" if detail else ""))


class PreArmCheckFailed(FlightStackError):
    """A pre-arm check failed; ``check`` names it (exit code 1)."""

    def __init__(self, check: str, detail: str = "") -> None:
        self.check = check
        self.detail = detail
        super().__init__(f"pre-arm check '{check}' failed" + (f": {detail}" if detail else ""))
