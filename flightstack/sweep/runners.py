"""Run a campaign: executors, the journal, logs kept, progress, Ctrl-C and ``--resume``.

Executors (one flight per task, each the real runtime in lockstep, see :mod:`.worker`):

- the local process pool (default): ``os.cpu_count()`` worker processes started with
  ``spawn``; the parent knows which flight each worker holds, so a worker that dies (killed,
  out of memory, a segfault) costs exactly that flight one attempt: it is flown again once on
  a fresh worker, and recorded as ``crashed`` if it kills that one too;
- Dask: ``--workers N`` starts a ``distributed.LocalCluster`` of N single-threaded worker
  processes; ``--scheduler tcp://HOST:PORT`` uses an existing cluster. On a LocalCluster the
  scheduler's ``allowed-failures`` is set to 1 (one retry, then ``KilledWorker``: ``crashed``);
  an existing scheduler keeps its own setting.

Workers return one small dict per flight; the parent appends it to ``rows.jsonl`` at once.
Ctrl-C stops the workers (flights in the air are dropped, the finished ones are on disk) and
writes the table; ``--resume`` flies only the indices the journal lacks.

Worker processes of the pool leave the terminal's process group, so the Ctrl-C meant for the
campaign does not reach the flights (each flight would take it as "land now").
"""

from __future__ import annotations

import contextlib
import heapq
import logging
import math
import os
import shutil
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from flightstack.core.errors import BackendUnreachable, ConfigError
from flightstack.sweep import results as R
from flightstack.sweep.campaign import Campaign, load_campaign, validate_sample
from flightstack.sweep.worker import fly_sample, task_of

MAX_ATTEMPTS = 2  # a flight whose worker dies is flown once more, then recorded as crashed
POOL_START_METHOD = "spawn"  # no fork of a parent that runs a progress thread
DASK_CONNECT_TIMEOUT_S = 15.0
FAILURE_OUTCOMES = ("failsafe", "lost", "crashed", "timeout", "refused")

Row = dict[str, Any]
Task = dict[str, Any]
Fly = Callable[[Task], Row]


class CampaignStopped(Exception):
    """Ctrl-C: the finished flights are saved."""


def crashed_row(task: Task, message: str, attempts: int) -> Row:
    return {
        "index": task["index"],
        "draw": task["draw"],
        "cell": task["cell"],
        "mission": task["mission"],
        "seed": task["seed"],
        "params": task["params"],
        "outcome": "crashed",
        "exit_code": None,
        "message": message,
        "attempts": attempts,
        "hard_landing": False,
        "log_dir": "",
    }


# ============================================================================ process pool


def _pool_worker(conn: Any, fly: Fly) -> None:  # runs in the child
    with contextlib.suppress(OSError):
        os.setpgrp()  # out of the terminal's foreground group: Ctrl-C is the parent's alone
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.disable(logging.WARNING)  # flights' warnings would interleave with the progress bar
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if task is None:
            return
        row = fly(task)
        try:
            conn.send(row)
        except (OSError, BrokenPipeError):
            return


class _Slot:
    __slots__ = ("proc", "conn", "task")

    def __init__(self, proc: Any, conn: Any) -> None:
        self.proc = proc
        self.conn = conn
        self.task: Task | None = None


def run_pool(
    tasks: Sequence[Task],
    on_row: Callable[[Row], None],
    *,
    workers: int | None = None,
    fly: Fly = fly_sample,
    start_method: str = POOL_START_METHOD,
) -> None:
    """Fly ``tasks`` on local worker processes; ``on_row`` gets each row as it lands."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx: Any = mp.get_context(start_method)
    n = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    queue: deque[Task] = deque(tasks)
    attempts: dict[int, int] = {}
    slots: list[_Slot] = []

    def spawn() -> _Slot:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_pool_worker, args=(child, fly), daemon=True, name="flightstack-sweep")
        proc.start()
        child.close()
        return _Slot(proc, parent)

    try:
        slots = [spawn() for _ in range(n)] if tasks else []
        while queue or any(s.task is not None for s in slots):
            for s in slots:
                if s.task is None and queue:
                    s.task = queue.popleft()
                    attempts[s.task["index"]] = attempts.get(s.task["index"], 0) + 1
                    try:
                        s.conn.send(s.task)
                    except (OSError, BrokenPipeError):
                        pass  # found dead below
            busy = [s for s in slots if s.task is not None]
            wait([s.conn for s in busy] + [s.proc.sentinel for s in slots])
            for i, s in enumerate(slots):
                if s.task is not None and s.conn.poll():
                    try:
                        row = s.conn.recv()
                    except (EOFError, OSError):
                        row = None
                    if row is not None:
                        row["attempts"] = max(int(row.get("attempts") or 1), attempts[s.task["index"]])
                        s.task = None
                        on_row(row)
                        continue
                if not s.proc.is_alive():
                    s.proc.join()
                    t = s.task
                    if t is not None:
                        idx = t["index"]
                        code = s.proc.exitcode
                        how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                        if attempts[idx] >= MAX_ATTEMPTS:
                            on_row(crashed_row(t, f"worker process died on this flight {attempts[idx]} times "
                                                  f"(last: {how})", attempts[idx]))  # fmt: skip
                        else:
                            queue.appendleft(t)
                    with contextlib.suppress(OSError):
                        s.conn.close()
                    slots[i] = spawn()
        for s in slots:
            with contextlib.suppress(OSError, BrokenPipeError):
                s.conn.send(None)
        for s in slots:
            s.proc.join(timeout=5.0)
    finally:
        for s in slots:
            if s.proc.is_alive():
                s.proc.kill()
                s.proc.join(timeout=5.0)
            with contextlib.suppress(OSError):
                s.conn.close()


# ============================================================================ dask


def run_dask(
    tasks: Sequence[Task],
    on_row: Callable[[Row], None],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    fly: Fly = fly_sample,
    info: dict[str, Any] | None = None,
) -> None:
    """Fly ``tasks`` on a Dask cluster: a LocalCluster of ``workers`` processes, or the existing
    cluster at ``scheduler``. ``info`` receives the cluster's worker count and address."""
    import dask
    from distributed import Client, LocalCluster, as_completed

    try:
        from distributed import KilledWorker
    except ImportError:  # older distributed
        from distributed.scheduler import KilledWorker

    cluster = None
    with dask.config.set({"distributed.scheduler.allowed-failures": MAX_ATTEMPTS - 1}):
        try:
            if scheduler is not None:
                try:
                    client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S)
                except (OSError, TimeoutError) as exc:
                    raise BackendUnreachable(f"no Dask scheduler at {scheduler}: {exc}") from None
            else:
                cluster = LocalCluster(
                    n_workers=workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
                client = Client(cluster)
            try:
                n_workers = len(client.scheduler_info().get("workers", {})) or (workers or 1)
                if info is not None:
                    info["workers"] = n_workers
                    info["scheduler"] = getattr(client.scheduler, "address", scheduler)
                window = max(8, 4 * n_workers)
                pending = iter(tasks)
                fmap: dict[Any, Task] = {}
                ac = as_completed()

                def submit_one() -> bool:
                    t = next(pending, None)
                    if t is None:
                        return False
                    f = client.submit(
                        fly, t, key=f"flight-{t['campaign_sha256'][:12]}-{t['index']}", pure=False
                    )
                    fmap[f] = t
                    ac.add(f)
                    return True

                for _ in range(window):
                    if not submit_one():
                        break
                for fut in ac:
                    t = fmap.pop(fut)
                    try:
                        row = fut.result()
                    except KilledWorker:
                        row = crashed_row(
                            t, f"worker process died on this flight {MAX_ATTEMPTS} times", MAX_ATTEMPTS
                        )
                    except Exception as exc:
                        row = crashed_row(t, f"task failed on the cluster: {type(exc).__name__}: {exc}", 1)
                    fut.release()
                    on_row(row)
                    submit_one()
            finally:
                with contextlib.suppress(Exception):
                    client.close(timeout=10)
        finally:
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close(timeout=10)


# ============================================================================ progress


class Progress:
    """Flights done, rate, ETA and failures so far: a rich bar on a terminal, else a plain line
    every 5 % (CI logs)."""

    def __init__(self, total: int, done: int, failures: int, *, enabled: bool = True) -> None:
        self.total, self.done, self.failures = total, done, failures
        self.start_done = done
        self.t0 = time.monotonic()
        self.enabled = enabled
        self._bar: Any = None
        self._task: Any = None
        self._next_line = done
        if enabled and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]flights"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[rate]}"),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                TimeElapsedColumn(),
                TextColumn("[red]{task.fields[fail]}"),
                console=Console(stderr=True),
                transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task(
                "flights", total=total, completed=done, rate="", fail=self._fail()
            )

    def _fail(self) -> str:
        return f"failures {self.failures}"

    def rate_per_s(self) -> float:
        dt = time.monotonic() - self.t0
        return (self.done - self.start_done) / dt if dt > 0 else 0.0

    def update(self, row: Row) -> None:
        self.done += 1
        if row.get("outcome") != "completed":
            self.failures += 1
        if self._bar is not None:
            self._bar.update(
                self._task, completed=self.done, rate=f"{self.rate_per_s():.2f}/s", fail=self._fail()
            )
        elif self.enabled and (self.done >= self._next_line or self.done == self.total):
            self._next_line = self.done + max(1, self.total // 20)
            r = self.rate_per_s()
            eta = (self.total - self.done) / r if r > 0 else math.nan
            sys.stderr.write(
                f"sweep: {self.done}/{self.total} flights, {r:.2f}/s, ETA {eta:.0f} s, "
                f"{self.failures} failures\n"
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


# ============================================================================ the campaign run


def _score(row: Row) -> float:
    """Worst-case ranking: the largest true position error (else the excursion)."""
    raw = [row.get(f"max_err_true_{a}_m") for a in "xyz"] + [row.get("max_excursion_m")]
    vals = [float(v) for v in raw if isinstance(v, (int, float)) and math.isfinite(v)]
    return max(vals) if vals else -math.inf


class LogKeeper:
    """Keeps the logs of the failures and of the ``worst`` completed flights; removes the rest."""

    def __init__(self, keep_failures: bool, worst: int) -> None:
        self.keep_failures = keep_failures
        self.worst = worst
        self.heap: list[tuple[float, int, str]] = []

    def offer(self, row: Row) -> None:
        d = row.get("log_dir") or ""
        if not d:
            return
        if row.get("outcome") != "completed":
            if not self.keep_failures:
                shutil.rmtree(d, ignore_errors=True)
            return
        item = (_score(row), int(row["index"]), d)
        if self.worst <= 0:
            shutil.rmtree(d, ignore_errors=True)
        elif len(self.heap) < self.worst:
            heapq.heappush(self.heap, item)
        else:
            evicted = heapq.heappushpop(self.heap, item)
            shutil.rmtree(evicted[2], ignore_errors=True)


def _prepare(c: Campaign, out: Path, resume: bool) -> dict[str, Any]:
    """Create the campaign directory (or check it for --resume); returns its metadata."""
    meta_path = out / R.META
    if meta_path.exists():
        meta = R.read_meta(out)
        if meta.get("sha256") != c.sha256:
            raise ConfigError(
                f"holds a different campaign (hash {str(meta.get('sha256'))[:12]}, "
                f"this one {c.sha256[:12]}); "
                "choose another --out",
                str(out),
            )
        if not resume:
            raise ConfigError("already holds this campaign; pass --resume to continue it", str(out))
        return meta
    if resume:
        raise ConfigError("no campaign to resume here (no campaign.json)", str(out))
    if out.exists() and any(out.iterdir()):
        raise ConfigError("exists and is not empty; choose another --out", str(out))
    (out / "missions").mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    (out / "campaign.yaml").write_text(c.text, encoding="utf-8")
    saved = {}
    for k, bm in enumerate(c.missions):
        fname = f"{k:02d}-{Path(bm.path).name}"
        (out / "missions" / fname).write_text(bm.text, encoding="utf-8")
        saved[bm.path] = f"missions/{fname}"
    meta = {
        "format": 1,
        "name": c.name,
        "sha256": c.sha256,
        "source": c.path,
        "flights": c.total,
        "cells": c.cells,
        "samples": c.samples,
        "sampling": c.sampling,
        "base_seed": c.base_seed,
        "missions": saved,
        "parameters": {d.name: d.describe() for d in c.distributions},
        "runs": [],
    }
    R.write_meta(out, meta)
    return meta


def load_saved_campaign(out: Path) -> Campaign:
    """The campaign as saved in its directory (the inputs as flown, whatever changed since)."""
    meta = R.read_meta(out)
    texts = {
        rel: (out / saved).read_text(encoding="utf-8") for rel, saved in meta.get("missions", {}).items()
    }
    c = load_campaign(out / "campaign.yaml", mission_texts=texts)
    if c.sha256 != meta.get("sha256"):
        raise ConfigError("the saved campaign does not match its hash (edited?)", str(out))
    return c


def default_out_dir(c: Campaign) -> Path:
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in c.name) or "campaign"
    return Path("runs") / "sweeps" / f"{safe}-{c.sha256[:8]}"


def run_campaign(
    c: Campaign,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: str = "pool",
    resume: bool = False,
    progress: bool = True,
    fly: Fly = fly_sample,
    start_method: str = POOL_START_METHOD,
    limit: int | None = None,
) -> dict[str, Any]:
    """Fly the campaign into ``out``; returns the run's record (also appended to campaign.json).

    ``executor``: ``pool`` (local processes) or ``dask`` (LocalCluster with ``workers``, or the
    cluster at ``scheduler``). ``limit``: fly at most this many of the missing flights (tests,
    "the first 100"). Raises :class:`CampaignStopped` on Ctrl-C after saving what is done.
    """
    _prepare(c, out, resume)
    done = R.read_journal(out)
    todo = [i for i in range(c.total) if i not in done]
    if limit is not None:
        todo = todo[:limit]
    # every sample through the mission loader before anything flies (a bad one: exit 2)
    samples = [c.sample(i) for i in todo]
    for s in samples:
        validate_sample(c, s)
    keeper = LogKeeper(c.keep_failures, c.keep_worst)
    for r in done.values():
        if r.get("outcome") == "completed" and r.get("log_dir") and Path(r["log_dir"]).exists():
            keeper.offer(r)
    tasks = [task_of(s, c.sha256, str((out / "logs" / f"{s.index:06d}").resolve())) for s in samples]
    failures = sum(1 for r in done.values() if r.get("outcome") != "completed")
    bar = Progress(c.total, len(done), failures, enabled=progress)
    info: dict[str, Any] = {}
    run: dict[str, Any] = {
        "executor": executor if scheduler is None else "dask-scheduler",
        "workers": workers or (os.cpu_count() if executor == "pool" else None),
        "scheduler": scheduler,
        "started_unix": time.time(),
        "flights": 0,
        "flight_wall_s": 0.0,
    }
    stopped = False
    with open(out / R.JOURNAL, "a", encoding="utf-8") as journal:

        def on_row(row: Row) -> None:
            R.append_row(journal, row)
            done[int(row["index"])] = row
            run["flights"] += 1
            run["flight_wall_s"] += float(row.get("wall_time_s") or 0.0)
            with contextlib.suppress(OSError):
                Path(str(out / "logs" / f"{int(row['index']):06d}") + ".attempts").unlink()
            keeper.offer(row)
            bar.update(row)

        try:
            if executor == "dask" or scheduler is not None:
                run_dask(tasks, on_row, workers=workers, scheduler=scheduler, fly=fly, info=info)
                run["workers"] = info.get("workers", workers)
            else:
                run_pool(tasks, on_row, workers=workers, fly=fly, start_method=start_method)
        except KeyboardInterrupt:
            stopped = True
        finally:
            bar.close()
    run["ended_unix"] = time.time()
    run["stopped"] = stopped
    meta = R.read_meta(out)
    meta.setdefault("runs", []).append(run)
    R.write_meta(out, meta)
    finish_table(out, c, done)
    if stopped:
        raise CampaignStopped(f"{len(done)} of {c.total} flights done")
    return run


def finish_table(out: Path, c: Campaign, rows: dict[int, Row]) -> Path:
    """Write results.parquet; a row's log_dir is cleared when its log was not kept."""
    for r in rows.values():
        if r.get("log_dir") and not Path(r["log_dir"]).exists():
            r["log_dir"] = ""
    meta = {"name": c.name, "sha256": c.sha256, "flights": c.total}
    return R.write_table(out, rows, list(c.param_names), meta)


def outcome_counts(rows: Iterable[Row]) -> dict[str, int]:
    from flightstack.report.campaign import OUTCOMES

    counts = dict.fromkeys(OUTCOMES, 0)
    for r in rows:
        counts[str(r.get("outcome"))] = counts.get(str(r.get("outcome")), 0) + 1
    return counts
