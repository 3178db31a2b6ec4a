"""``flightstack sweep replay DIR INDEX``: fly one campaign sample again, with its full log and
report, from the campaign as saved in DIR and the index alone; then compare the new row with the
campaign's (a flight is deterministic: the same row, apart from where and how long it ran)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from flightstack.core.errors import ConfigError
from flightstack.sweep import results as R


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return bool(a == b)


def replay_main(directory: Path, index: int, out: Path | None) -> int:
    from flightstack.report.cli import write_report
    from flightstack.sweep.runners import load_saved_campaign
    from flightstack.sweep.worker import fly_sample, task_of

    c = load_saved_campaign(directory)
    sample = c.sample(index)
    dest = out if out is not None else directory / "replay" / f"{index:06d}"
    if dest.exists() and any(dest.iterdir()):
        raise ConfigError("exists and is not empty; choose another --out", str(dest))
    dest.parent.mkdir(parents=True, exist_ok=True)
    task = task_of(sample, c.sha256, str(dest.resolve()))
    row = fly_sample(task)
    print(
        f"flight {index} of campaign {c.name} ({c.sha256[:12]}): {row.get('outcome')}: {row.get('message')}"
    )
    print("parameters: " + ", ".join(f"{k}={v}" for k, v in sample.params.items()))
    log = dest / "flight.csv"
    if log.exists():
        try:
            write_report(str(log), dest / "report")
            print(f"report: {dest / 'report'}")
        except ConfigError as exc:
            print(f"no report: {exc}")
        print(f"log: {log}")
    stored = R.read_journal(directory).get(index)
    if stored is None:
        print("the campaign has no row for this index yet")
        return 0
    diffs = [
        k
        for k, _ in R.COLUMNS
        if k not in R.RUN_COLUMNS and not _same(_norm(stored.get(k)), _norm(row.get(k)))
    ]
    if diffs:
        print(
            "differs from the campaign's row in: "
            + ", ".join(f"{k} ({stored.get(k)!r} vs {row.get(k)!r})" for k in diffs)
        )
        return 1
    print("identical to the campaign's row (outcome, failsafes and every figure)")
    return 0


def _norm(v: Any) -> Any:
    return math.nan if v is None else v
