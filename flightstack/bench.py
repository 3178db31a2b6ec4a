"""``flightstack bench [--quick] [--json]``: the numbers behind the speed targets.

Every figure is a median over repeats with its spread (min..max), measured in this process so
ratios (ours vs RotorPy, runtime vs bare loop) are taken side by side on the same noisy machine.
Targets (one core of the benchmark machine): cascade tick <= 20 us; plant+sensors >= 50x real
time; closed loop >= 20x and >= 5x RotorPy; real-time 500 Hz attitude loop p99 period error
< 1 ms and < 1% missed deadlines; peak memory < 150 MB for a 10-minute flight.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
MISSION_DIR = ROOT / "missions"


def _med(values: list[float]) -> dict[str, float]:
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "n": float(len(values)),
    }


def _repeat(fn: Callable[[], float], repeats: int) -> dict[str, float]:
    return _med([fn() for _ in range(repeats)])


def _progress(msg: str) -> None:
    sys.stderr.write(f"bench: {msg}\n")
    sys.stderr.flush()


# ----------------------------------------------------------------------------- parts


def bench_cascade(quick: bool) -> dict[str, float] | None:
    from flightstack.control.bench import cascade_tick_us

    return _repeat(lambda: cascade_tick_us(repeats=1, n=2000 if quick else 20000), 3 if quick else 5)


def bench_estimator(quick: bool) -> dict[str, float] | None:
    from flightstack.estimation.bench import estimator_update_us

    return _repeat(
        lambda: estimator_update_us(mode="fused", repeats=1, n=2000 if quick else 20000), 3 if quick else 5
    )


def bench_plant(quick: bool) -> dict[str, float] | None:
    from sim_backend.bench import plant_rtf

    secs = 5.0 if quick else 60.0
    plant_rtf(1.0)  # warm-up (imports, first allocations) outside the measurement
    return _repeat(lambda: plant_rtf(secs), 2 if quick else 3)


def _fly(
    mission: str,
    *,
    seconds: float | None = None,
    realtime: bool = False,
    seed: int = 0,
    log_dir: str | None = None,
    hooks: dict[str, Any] | None = None,
) -> tuple[float, Any]:
    """Fly a mission in-process; return (wall seconds, FlightResult)."""
    from flightstack.mission.schema import load_mission
    from flightstack.runtime.backends import parse_backend_uri
    from flightstack.runtime.run import fly_mission

    spec = load_mission(mission)
    with tempfile.TemporaryDirectory() as td:
        log_path = Path(log_dir or td) / "bench.csv"
        t0 = time.perf_counter()
        res = fly_mission(
            spec,
            mission_path=mission,
            uri=parse_backend_uri("sim"),
            flow_url=None,
            log_path=log_path,
            seed=seed,
            realtime=realtime,
            max_duration_s=seconds,
            test_hooks=hooks,
        )
        wall = time.perf_counter() - t0
        res.log_bytes = log_path.stat().st_size if log_path.exists() else 0  # type: ignore[attr-defined]
        res.sim_s = _last_t(log_path)  # type: ignore[attr-defined]
    return wall, res


def _last_t(log_path: Path) -> float:
    try:
        with open(log_path, "rb") as fh:
            fh.seek(max(0, log_path.stat().st_size - 4096))
            last = fh.read().decode("utf-8", "replace").strip().splitlines()[-1]
        return float(last.split(",")[0])
    except (OSError, ValueError, IndexError):
        return math.nan


def bench_closed_loop(quick: bool) -> tuple[dict[str, float], dict[str, Any]]:
    mission = str(MISSION_DIR / "paper" / "case4_circle.yaml")
    secs = 15.0 if quick else 60.0
    rtfs: list[float] = []
    info: dict[str, Any] = {}
    for _ in range(1 if quick else 3):
        wall, res = _fly(mission, seconds=secs)
        rtfs.append(res.sim_s / wall)
        info = {
            "rmse_true_m": (res.summary or {}).get("rmse_true_m"),
            "rmse_m": (res.summary or {}).get("rmse_m"),
            "log_bytes_per_min": res.log_bytes / max(res.sim_s, 1e-9) * 60.0,
        }
    return _med(rtfs), info


def _bare_loop(period_s: float, seconds: float) -> dict[str, float]:
    """A bare thread ticking on absolute deadlines at the same rate: what the OS+Python give."""
    from flightstack.runtime.attitude_thread import RealtimeLoopThread
    from flightstack.runtime.stats import LoopStats

    stats = LoopStats("bare", period_s)
    th = RealtimeLoopThread("bare", period_s, lambda now: None, stats)
    th.start()
    time.sleep(seconds)
    th.stop()
    return stats.summary()


def bench_realtime(quick: bool) -> dict[str, Any]:
    mission = str(MISSION_DIR / "paper" / "case2_hover.yaml")
    secs = 5.0 if quick else 30.0
    _, res = _fly(mission, seconds=secs, realtime=True)
    st = res.outcome.stats
    bare = _bare_loop(0.002, secs / 3)
    bare_100 = _bare_loop(0.01, secs / 3)
    return {
        "attitude": st.get("attitude"),
        "position": st.get("position"),
        "bare_500hz": bare,
        "bare_100hz": bare_100,
    }


def bench_memory(quick: bool) -> dict[str, float]:
    """Peak RSS of long lockstep flights, each in a fresh process (imports included).

    Two flight lengths (1/5 and all of the 10 minutes): the difference of their peaks is the
    growth with flight length, which must be ~0. The RSS in flight is also sampled at 10 s and
    at the end of the flight, before the post-flight report is computed.
    """
    lengths = (12.0, 60.0) if quick else (120.0, 600.0)
    out: dict[str, float] = {}
    for secs in lengths:
        code = (
            "from flightstack.bench import _fly, _peak_rss_mb, _rss_mb\n"
            "marks = {}\n"
            f"end = {secs} - 0.5\n"
            "def hook(mt):\n"
            "    if abs(mt - 10.0) < 0.005: marks['at_10s'] = _rss_mb()\n"
            "    if abs(mt - end) < 0.005: marks['at_end'] = _rss_mb()\n"
            f"mission = {str(MISSION_DIR / 'examples' / 'long_hover.yaml')!r}\n"
            f"wall,res=_fly(mission, seconds={secs}, hooks={{'position_tick': hook}})\n"
            "print(_peak_rss_mb(), res.log_bytes, res.sim_s,"
            " marks.get('at_10s', 0.0), marks.get('at_end', 0.0))\n"
        )
        proc = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=1800, cwd=ROOT
        )
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr else "memory run failed")
        peak, log_bytes, sim_s, at10, at_end = (float(v) for v in proc.stdout.split()[-5:])
        tag = f"{secs:.0f}s"
        out[f"peak_rss_mb_{tag}"] = peak
        out[f"rss_in_flight_10s_mb_{tag}"] = at10
        out[f"rss_in_flight_end_mb_{tag}"] = at_end
        out["flight_s"] = sim_s
        out["log_bytes_per_min"] = log_bytes / max(sim_s, 1e-9) * 60.0
        out["peak_rss_mb"] = peak
    short, long_ = (f"{s:.0f}s" for s in lengths)
    out["peak_growth_mb"] = out[f"peak_rss_mb_{long_}"] - out[f"peak_rss_mb_{short}"]
    out["in_flight_growth_mb"] = out[f"rss_in_flight_end_mb_{long_}"] - out[f"rss_in_flight_10s_mb_{long_}"]
    return out


def _peak_rss_mb() -> float:
    """Peak resident set size of this process [MB]: Linux ``VmHWM``, the high-water mark of this
    process's own address space. Not ``getrusage().ru_maxrss``: across ``exec`` Linux carries the
    parent's high-water mark into it, so a small child of a large bench process reported the
    parent's size (measured: 169 MB for a child using 15 MB)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource  # not Linux: the best available, with the caveat above

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _rss_mb() -> float:
    """Current resident set size [MB] (Linux /proc)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def bench_px4(quick: bool) -> dict[str, float] | None:
    from drivers.px4_bench import setpoint_rate_and_latency

    return setpoint_rate_and_latency(seconds=2.0 if quick else 5.0)


def bench_asctec(quick: bool) -> dict[str, Any] | None:
    from drivers.asctec_bench import poll_and_command_rates

    secs = 2.0 if quick else 5.0
    return {
        "ll_57600": poll_and_command_rates(57600, "ll", seconds=secs),
        "hl_921600": poll_and_command_rates(921600, "hl", seconds=secs),
    }


def bench_rotorpy(quick: bool) -> dict[str, Any] | None:
    from flightstack.bench_peer import rotorpy_circle

    secs = 15.0 if quick else 60.0
    runs = [rotorpy_circle(secs) for _ in range(1 if quick else 3)]
    if runs[0] is None:
        return None
    rtfs = [r["rtf"] for r in runs if r]
    return {"rtf": _med(rtfs), "rmse_m": runs[-1]["rmse_m"] if runs[-1] else None}


def bench_sweep(quick: bool) -> dict[str, Any]:
    """Campaign throughput: the smoke campaign's first flights on a Dask LocalCluster of 1 and of
    2 workers (each flight the real runtime in lockstep). ``flights_per_core_hour`` is the
    1-worker rate; ``scaling_1_to_2`` is the 2-worker rate over twice the 1-worker rate."""
    import tempfile

    from flightstack.sweep.campaign import load_campaign
    from flightstack.sweep.runners import run_campaign

    root = Path(__file__).resolve().parents[1]
    c = load_campaign(root / "missions" / "campaigns" / "smoke.yaml")
    n = 8 if quick else 24
    rate: dict[int, float] = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix="fs-bench-sweep-") as td:
            t0 = time.perf_counter()
            run_campaign(c, Path(td) / "c", workers=workers, executor="dask", progress=False, limit=n)
            rate[workers] = n / (time.perf_counter() - t0) * 3600.0  # cluster start-up included
    return {
        "flights": n,
        "flights_per_core_hour": rate[1],
        "flights_per_hour_2_workers": rate[2],
        "scaling_1_to_2": rate[2] / (2.0 * rate[1]),
    }


# ----------------------------------------------------------------------------- main


def run_bench(quick: bool = False) -> dict[str, Any]:
    res: dict[str, Any] = {"machine": _machine(), "quick": quick}
    parts: dict[str, Any] = {}
    errors: dict[str, str] = {}

    def part(name: str, fn: Callable[[], Any]) -> Any:
        _progress(f"{name} ...")
        t0 = time.perf_counter()
        try:
            v = fn()
        except (ImportError, ModuleNotFoundError) as exc:
            errors[name] = f"not available: {exc}"
            v = None
        except Exception as exc:  # a broken part must not hide the others' numbers
            errors[name] = f"{type(exc).__name__}: {exc}"
            v = None
        _progress(f"{name} done in {time.perf_counter() - t0:.1f} s")
        parts[name] = v
        return v

    cas = part("cascade_tick_us", lambda: bench_cascade(quick))
    est = part("estimator_update_us", lambda: bench_estimator(quick))
    plant = part("plant_rtf", lambda: bench_plant(quick))
    cl = part("closed_loop", lambda: bench_closed_loop(quick))
    rp = part("rotorpy", lambda: bench_rotorpy(quick))
    rt = part("realtime", lambda: bench_realtime(quick))
    mem = part("memory", lambda: bench_memory(quick))
    px4 = part("px4", lambda: bench_px4(quick))
    asc = part("asctec", lambda: bench_asctec(quick))
    sw = part("sweep", lambda: bench_sweep(quick))

    cl_rtf = cl[0]["median"] if cl else None
    rp_rtf = rp["rtf"]["median"] if rp else None
    att = (rt or {}).get("attitude") or {}
    res.update(
        {
            "sim_kernel": _sim_kernel(),
            "cascade_tick_us": cas["median"] if cas else None,
            "estimator_update_us": est["median"] if est else None,
            "plant_rtf": plant["median"] if plant else None,
            "closed_loop_rtf": cl_rtf,
            "rotorpy_rtf": rp_rtf,
            "rtf_ratio_vs_rotorpy": (cl_rtf / rp_rtf) if (cl_rtf and rp_rtf) else None,
            "rt_attitude_p99_ms": att.get("period_err_p99_ms"),
            "rt_missed_pct": att.get("missed_pct"),
            "peak_rss_mb": mem["peak_rss_mb"] if mem else None,
            "log_bytes_per_min": mem["log_bytes_per_min"]
            if mem
            else (cl[1]["log_bytes_per_min"] if cl else None),
            "sweep_flights_per_core_hour": sw["flights_per_core_hour"] if sw else None,
            "sweep_scaling_1_to_2": sw["scaling_1_to_2"] if sw else None,
            "details": {
                "sweep": sw,
                "cascade_tick_us": cas,
                "estimator_update_us": est,
                "plant_rtf": plant,
                "closed_loop_rtf": cl[0] if cl else None,
                "closed_loop_tracking": cl[1] if cl else None,
                "rotorpy": rp,
                "realtime": rt,
                "memory": mem,
                "px4": px4,
                "asctec": asc,
            },
            "errors": errors,
        }
    )
    return res


def _sim_kernel() -> str | None:
    """Which simulator kernel the measurements ran on (``c`` or ``python``)."""
    try:
        from sim_backend.native import resolve

        return resolve()[0]
    except Exception:  # reported as unknown; the parts that need it report their own error
        return None


def _machine() -> dict[str, Any]:
    import platform

    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
    }


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.3g}{unit}"
    return f"{v}{unit}"


def render_table(r: dict[str, Any]) -> str:
    d = r["details"]
    rows = [
        (
            "cascade tick (pos+att+mixer)",
            _fmt(r["cascade_tick_us"], " us"),
            "<= 20 us",
            _spread(d["cascade_tick_us"]),
        ),
        (
            "estimator update (fused)",
            _fmt(r["estimator_update_us"], " us"),
            "",
            _spread(d["estimator_update_us"]),
        ),
        ("plant+sensors 1 kHz (plant_rtf)", _fmt(r["plant_rtf"], "x"), ">= 50x", _spread(d["plant_rtf"])),
        (
            "closed loop lockstep (closed_loop_rtf)",
            _fmt(r["closed_loop_rtf"], "x"),
            ">= 20x",
            _spread(d["closed_loop_rtf"]),
        ),
        (
            "RotorPy same circle (rotorpy_rtf)",
            _fmt(r["rotorpy_rtf"], "x"),
            "",
            _spread((d["rotorpy"] or {}).get("rtf")),
        ),
        ("ours / RotorPy", _fmt(r["rtf_ratio_vs_rotorpy"], "x"), ">= 5x", ""),
        ("RT attitude 500 Hz p99 period error", _fmt(r["rt_attitude_p99_ms"], " ms"), "< 1 ms", ""),
        ("RT attitude missed deadlines", _fmt(r["rt_missed_pct"], " %"), "< 1 %", ""),
        ("peak RSS, 10-min flight", _fmt(r["peak_rss_mb"], " MB"), "< 150 MB", ""),
        (
            "  RSS growth in flight (10 s -> end)",
            _fmt((d["memory"] or {}).get("in_flight_growth_mb"), " MB"),
            "~0",
            "",
        ),
        (
            "  peak growth, short -> long flight",
            _fmt((d["memory"] or {}).get("peak_growth_mb"), " MB"),
            "",
            "post-flight report streams the log",
        ),
        ("log bytes per flight minute", _fmt(r["log_bytes_per_min"]), "", ""),
    ]
    w = max(len(a) for a, *_ in rows)
    out = [f"simulator kernel: {r.get('sim_kernel') or 'unknown'}"]
    out.append(f"{'figure':<{w}}  {'value':>12}  {'target':>9}  spread")
    for a, b, c, s in rows:
        out.append(f"{a:<{w}}  {b:>12}  {c:>9}  {s}")
    rt = d.get("realtime") or {}
    for name in ("attitude", "position", "bare_500hz", "bare_100hz"):
        st = rt.get(name)
        if st:
            out.append(
                f"RT {name:<10} rate {st['rate_hz']:.1f} Hz  p50 {st['period_err_p50_ms']:.3f} ms  "
                f"p99 {st['period_err_p99_ms']:.3f} ms  max {st['period_err_max_ms']:.2f} ms  "
                f"missed {st['missed_pct']:.2f} %"
            )
    if d.get("px4"):
        out.append("PX4 sim vehicle: " + ", ".join(f"{k} {_fmt(v)}" for k, v in d["px4"].items()))
    if d.get("asctec"):
        for k, v in d["asctec"].items():
            out.append(f"AscTec {k}: " + ", ".join(f"{a} {_fmt(b)}" for a, b in (v or {}).items()))
    track = d.get("closed_loop_tracking") or {}
    if track.get("rmse_true_m") and d.get("rotorpy"):
        ours = track["rmse_true_m"]
        theirs = d["rotorpy"]["rmse_m"]
        out.append(
            "circle tracking RMSE truth vs ref: ours x {x:.3f} y {y:.3f} z {z:.3f} m".format(**ours)
            + "; RotorPy SE3 x {x:.3f} y {y:.3f} z {z:.3f} m".format(**theirs)
        )
    for k, v in r.get("errors", {}).items():
        out.append(f"! {k}: {v}")
    return "\n".join(out)


def _spread(s: dict[str, float] | None) -> str:
    if not s:
        return ""
    return f"{s['min']:.3g}..{s['max']:.3g} (n={int(s['n'])})"


def render_markdown(r: dict[str, Any]) -> str:
    """docs/benchmarks.md: the table, the machine, how to reproduce."""
    m = r["machine"]
    lines = [
        "# Benchmarks",
        "",
        "Produced by `flightstack bench --markdown docs/benchmarks.md` (`make bench` prints the same",
        "table). Every figure is a median over repeats with its spread; ratios are taken side by side",
        "in the same run, so a noisy shared machine still gives a fair comparison. CI runs",
        "`flightstack bench --quick --json` so the benchmark cannot rot (it asserts no timings).",
        "",
        f"Machine: {m['platform']}, {m['cpus']} CPUs ({m['processor']}), Python {m['python']}; "
        f"run {m['date_utc']} UTC{' (quick)' if r.get('quick') else ''}.",
        "",
        "```",
        render_table(r),
        "```",
        "",
        "Memory detail: " + json.dumps((r["details"] or {}).get("memory")),
        "",
        "How to reproduce: `make bench` (or `flightstack bench --json` for one JSON object with the",
        "keys `cascade_tick_us`, `estimator_update_us`, `plant_rtf`, `closed_loop_rtf`, `rotorpy_rtf`,",
        "`rtf_ratio_vs_rotorpy`, `rt_attitude_p99_ms`, `rt_missed_pct`, `peak_rss_mb`,",
        "`log_bytes_per_min`). The RotorPy peer needs `pip install -e \".[bench]\"`.",
        "",
    ]
    return "\n".join(lines)


def bench_main(quick: bool = False, as_json: bool = False, markdown: str | None = None) -> int:
    r = run_bench(quick)
    if as_json:
        sys.stdout.write(json.dumps(r) + "\n")
    else:
        print(render_table(r))
    if markdown:
        from flightstack.bench_peer import with_kept_section

        # the cross-plant section (make bench-peer, tens of minutes) survives a re-run
        Path(markdown).write_text(with_kept_section(markdown, render_markdown(r)))
    return 0
