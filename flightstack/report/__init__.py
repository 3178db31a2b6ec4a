"""Flight reports: the paper's Table 3 figures, disturbance peaks and recovery, and figures.

Public API: ``load_log``, ``summary`` (metrics.py), ``report_main``, ``write_report``
(cli.py), ``render_all``, ``compare`` (figures.py; imports matplotlib).
"""

from flightstack.report.cli import parse_window, report_main, write_report
from flightstack.report.metrics import LogData, load_log, summary

__all__ = ["LogData", "load_log", "parse_window", "report_main", "summary", "write_report"]
