"""Fly one campaign sample with the real runtime and return its compact row.

The flight is :func:`flightstack.runtime.run.fly_mission` in lockstep with the in-process
simulator, exactly what ``flightstack run`` does; the only additions are the sample's simulator
overrides (a ``SimConfig -> SimConfig`` hook) and reading the simulator's touchdown record
afterwards for the table. The worker returns a small dict (no log); the log is written into
``task["log_dir"]`` when that directory is reachable from the worker, else into a temporary
directory that is removed. The campaign runner decides which logs to keep.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

TASK_KEYS = ("campaign_sha256", "index", "draw", "cell", "mission", "seed", "params", "mission_yaml",
             "sim_overrides", "max_duration_s", "log_dir")  # fmt: skip


def task_of(sample: Any, campaign_sha256: str, log_dir: str | None) -> dict[str, Any]:
    """The picklable task for :func:`fly_sample` (plain data only)."""
    return {
        "campaign_sha256": campaign_sha256,
        "index": sample.index,
        "draw": sample.draw,
        "cell": sample.cell,
        "mission": sample.mission,
        "seed": sample.seed,
        "params": dict(sample.params),
        "mission_yaml": sample.mission_yaml,
        "sim_overrides": [list(p) for p in sample.sim_overrides],
        "max_duration_s": sample.max_duration_s,
        "log_dir": log_dir,
    }


def _workdir(task: dict[str, Any]) -> tuple[Path, bool]:
    """(directory for this flight's files, whether it is the campaign's log directory)."""
    d = task.get("log_dir")
    if d:
        p = Path(d)
        with contextlib.suppress(OSError):
            if p.parent.is_dir():
                if p.exists():
                    shutil.rmtree(p)  # a previous attempt of this flight
                p.mkdir(parents=True)
                return p, True
    return Path(tempfile.mkdtemp(prefix=f"fs-sweep-{task['index']}-")), False


def _attempt(task: dict[str, Any]) -> int:
    """How many times this flight has been started (a marker beside its log directory, so a
    retry after a worker died is counted whichever executor ran it)."""
    d = task.get("log_dir")
    if not d:
        return 1
    marker = Path(d).with_name(Path(d).name + ".attempts")
    n = 0
    with contextlib.suppress(OSError, ValueError):
        n = int(marker.read_text())
    with contextlib.suppress(OSError):
        marker.write_text(str(n + 1))
    return n + 1


def fly_sample(task: dict[str, Any]) -> dict[str, Any]:
    """Fly ``task`` (see :func:`task_of`); never raises: an internal failure is a ``crashed`` row."""
    from flightstack.core.errors import ConfigError
    from flightstack.mission.schema import load_mission
    from flightstack.report.campaign import classify, log_figures, sim_facts
    from flightstack.runtime.backends import parse_backend_uri
    from flightstack.runtime.run import fly_mission
    from flightstack.sweep.campaign import sim_hook

    t_wall = time.perf_counter()
    attempt = _attempt(task)
    workdir, shared = _workdir(task)
    row: dict[str, Any] = {
        "index": task["index"],
        "draw": task["draw"],
        "cell": task["cell"],
        "mission": task["mission"],
        "seed": task["seed"],
        "params": task["params"],
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "log_dir": str(workdir) if shared else "",
    }
    try:
        mpath = workdir / "mission.yaml"
        mpath.write_text(task["mission_yaml"], encoding="utf-8")
        spec = load_mission(mpath)
        backends: list[Any] = []
        result = fly_mission(
            spec,
            mission_path=str(mpath),
            uri=parse_backend_uri("sim"),
            flow_url=None,
            log_path=workdir / "flight.csv",
            seed=int(task["seed"]),
            realtime=False,
            max_duration_s=float(task["max_duration_s"]),
            status=False,
            sim_config_hook=sim_hook([tuple(p) for p in task["sim_overrides"]]),
            backend_out=backends,
        )
        facts = sim_facts(backends[0] if backends else None)
        o = result.outcome
        row.update(
            outcome=classify(o, result.exit_code, facts),
            exit_code=int(result.exit_code),
            message=result.message,
            failsafes=",".join(o.failsafes),
            n_failsafes=len(o.failsafes),
            safe_actions=",".join(getattr(o, "safe_actions", None) or []),
            expect_failures=len(result.failures),
            end_mode=o.end_mode,
            hard_landing=bool(facts["hard_landing"]),
            touchdown_speed_m_s=float(facts["touchdown_speed_m_s"]),
        )
        row.update(log_figures(str(result.log_path), result.summary))
    except ConfigError as exc:  # validated before flying; a worker on other code could differ
        row.update(outcome="refused", exit_code=2, message=f"invalid sample: {exc}")
    except Exception as exc:  # the stack itself failed: recorded, never lost
        row.update(
            outcome="crashed",
            exit_code=1,
            message=f"internal error: {type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(limit=8),
        )
    row["attempts"] = attempt
    row["wall_time_s"] = time.perf_counter() - t_wall
    if not shared:
        shutil.rmtree(workdir, ignore_errors=True)
    for k, v in list(row.items()):
        if isinstance(v, float) and math.isnan(v):
            row[k] = None
    return row
