"""Write the chosen set into ``flightstack/control/tuned_sets.py`` with its provenance."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

TUNED_SETS_PATH = Path(__file__).resolve().parent.parent / "control" / "tuned_sets.py"

_HEADER = '''"""Parameter sets chosen by ``flightstack tune`` (generated: edit by re-tuning, not by hand).

Each entry: ``values`` (the overrides over the ``paper`` set that make it; each axis's PID is the
tracking PID of its UDE channel, see ``flightstack.control.params.params_from_values``) and
``provenance`` (the command, seed, budget, the cost and its terms, the code version).
"""

from typing import Any

'''


def render(sets: dict[str, dict[str, Any]]) -> str:
    """The module text for ``sets`` (name -> {values, provenance})."""
    return _HEADER + "TUNED_SETS: dict[str, dict[str, Any]] = " + _literal(sets, 0) + "\n"


def _literal(v: Any, depth: int) -> str:
    """``repr`` of plain data, dicts one key a line (sorted), as a formatter would lay it out."""
    if isinstance(v, dict):
        if not v:
            return "{}"
        pad = "    " * (depth + 1)
        items = "".join(f"{pad}{_literal(k, depth)}: {_literal(v[k], depth + 1)},\n" for k in sorted(v))
        return "{\n" + items + "    " * depth + "}"
    if isinstance(v, str):
        return json.dumps(v)  # double quotes, as the formatter writes them
    return repr(v)


def write_set(
    name: str, values: dict[str, Any], provenance: dict[str, Any], path: Path = TUNED_SETS_PATH
) -> Path:
    """Add or replace one named set in the module at ``path`` (other sets are kept)."""
    sets: dict[str, dict[str, Any]] = {}
    if path.exists():
        ns: dict[str, Any] = {}
        exec(compile(path.read_text(encoding="utf-8"), str(path), "exec"), ns)  # our own generated file
        sets = dict(ns.get("TUNED_SETS", {}))
    sets[name] = {"values": dict(values), "provenance": dict(provenance)}
    path.write_text(render(sets), encoding="utf-8")
    return path
