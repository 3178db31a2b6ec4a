"""The companion daemon (``flightstack standby CONFIG``) and its control commands.

- :mod:`.config`: the one configuration file (TOML), validated with one-line errors.
- :mod:`.trigger`: the pilot's RC start switch as a pure state machine (time as an argument).
- :mod:`.protocol`: the UNIX-socket protocol (JSON lines) and the peer-credential check.
- :mod:`.daemon`: connects to the vehicle, reports status, runs pre-arm checks, never arms on its
  own; flies one mission at a time when the switch or ``flightstack submit`` asks.
- :mod:`.client`: ``submit``, ``status``, ``abort``, ``pilot``.
"""
