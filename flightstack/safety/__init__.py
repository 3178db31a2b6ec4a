"""Safety supervisor: flight modes, failsafe rules, pilot override and the re-engagement gate.

Pure code (time passed in). See docs/safety.md for the rule table and the transitions.
"""

from flightstack.safety.modes import AUTONOMOUS_MODES, TRANSITIONS, Event, Mode
from flightstack.safety.rules import DEFAULT_RULES, LINK_LOSS_ACTION, Action, ClearOn, Rule
from flightstack.safety.supervisor import Decision, Supervisor, SupervisorInputs, SupervisorParams

__all__ = [
    "AUTONOMOUS_MODES",
    "DEFAULT_RULES",
    "LINK_LOSS_ACTION",
    "TRANSITIONS",
    "Action",
    "ClearOn",
    "Decision",
    "Event",
    "Mode",
    "Rule",
    "Supervisor",
    "SupervisorInputs",
    "SupervisorParams",
]
