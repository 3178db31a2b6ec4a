"""Flight log: CSV rows per position-loop tick, events and meta sidecars, ULog export.

See docs/log-format.md. Public API: ``FlightLog`` (writer.py), the column tuples (columns.py),
event names and detail helpers (events.py), ``csv_to_ulog`` (ulog.py).
"""

from flightstack.log.columns import (
    EXTRA_COLUMNS,
    MODES,
    REQUIRED_COLUMNS,
    STRING_COLUMNS,
    TRUTH_COLUMNS,
    log_columns,
)
from flightstack.log.writer import FlightLog, events_path, meta_path, sha256_file

__all__ = [
    "EXTRA_COLUMNS",
    "MODES",
    "REQUIRED_COLUMNS",
    "STRING_COLUMNS",
    "TRUTH_COLUMNS",
    "FlightLog",
    "events_path",
    "log_columns",
    "meta_path",
    "sha256_file",
]
