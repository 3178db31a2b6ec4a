"""``flightstack sweep report DIR``: outcome rates with Wilson intervals, worst cases, figures,
and the Markdown page (docs/robustness.md is written by this from a campaign's results).

Wilson score interval (Wilson 1927; e.g. Brown, Cai & DasGupta, "Interval Estimation for a
Binomial Proportion", Statistical Science 16(2), 2001): for k successes in n trials and
z = 1.96, centre (p + z^2/2n) / (1 + z^2/n), half-width z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n).
Unlike the normal approximation it stays inside [0, 1] and is sensible at k = 0 (a campaign
with no crash still bounds the crash rate from above, by about 3.84/n at 95 %).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from flightstack.report.campaign import OUTCOMES
from flightstack.sweep import results as R

Z95 = 1.959963984540054
N_WORST = 10
N_BINS = 6


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k/n (nan, nan for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, centre - half)  # exact ends (no 1e-18 from rounding)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def _num(v: Any) -> float:
    return (
        float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else math.nan
    )


def _worst_key(r: dict[str, Any]) -> float:
    vals = [_num(r.get(f"max_err_true_{a}_m")) for a in "xyz"] + [_num(r.get("max_excursion_m"))]
    vals = [v for v in vals if math.isfinite(v)]
    return max(vals) if vals else -math.inf


def rates(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    counts = Counter(str(r.get("outcome")) for r in rows)
    out: dict[str, Any] = {}
    for o in OUTCOMES:
        k = counts.get(o, 0)
        lo, hi = wilson(k, n)
        out[o] = {"count": k, "rate": k / n if n else math.nan, "ci95": [lo, hi]}
    return out


def summarize(directory: str | Path, *, n_worst: int = N_WORST) -> dict[str, Any]:
    """The campaign summary as one JSON-ready dict."""
    d = Path(directory)
    meta = R.read_meta(d)
    rows = R.read_table(d)
    params = list(meta.get("parameters", {}))
    n = len(rows)
    summ: dict[str, Any] = {
        "campaign": meta.get("name"),
        "sha256": meta.get("sha256"),
        "flights_planned": meta.get("flights"),
        "flights": n,
        "complete": n == meta.get("flights"),
        "parameters": meta.get("parameters", {}),
        "outcomes": rates(rows),
    }
    # per cell: base mission and grid values (the categorical axes of the comparison)
    cats = [p for p in params if any(isinstance(r.get(R.PARAM_PREFIX + p), str) for r in rows)]
    grid = [p for p in cats if "grid" in str(meta.get("parameters", {}).get(p, ""))]
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        key = " / ".join([str(r.get("mission"))] + [f"{g}={r.get(R.PARAM_PREFIX + g)}" for g in grid])
        groups[key].append(r)
    summ["cells"] = {
        k: {
            "flights": len(v),
            "outcomes": {o: x["count"] for o, x in rates(v).items()},
            "completed_ci95": rates(v)["completed"]["ci95"],
            "median_max_err_true_m": _median([_worst_key(r) for r in v if r.get("outcome") == "completed"]),
        }
        for k, v in sorted(groups.items())
    }
    worst = sorted(rows, key=_worst_key, reverse=True)
    failures = [r for r in rows if r.get("outcome") != "completed"]
    summ["worst"] = [_brief(r, params) for r in worst[:n_worst]]
    summ["failures"] = [_brief(r, params) for r in failures[:n_worst]]
    summ["failure_reasons"] = dict(
        Counter(f"{r.get('outcome')}: {_reason(r)}" for r in failures).most_common(12)
    )
    errs = [_worst_key(r) for r in rows if r.get("outcome") == "completed"]
    summ["completed_max_err_true_m"] = {
        "median": _median(errs),
        "p95": _quantile(errs, 0.95),
        "max": max((e for e in errs if math.isfinite(e)), default=None),
    }
    td = [_num(r.get("touchdown_speed_m_s")) for r in rows]
    summ["touchdown_speed_m_s"] = {"median": _median(td), "p95": _quantile(td, 0.95)}
    runs = meta.get("runs", [])
    wall = sum(float(r.get("ended_unix", 0) - r.get("started_unix", 0)) for r in runs)
    cpu = sum(_num(r.get("wall_time_s")) for r in rows if math.isfinite(_num(r.get("wall_time_s"))))
    flown_s = sum(_num(r.get("flight_time_s")) for r in rows if math.isfinite(_num(r.get("flight_time_s"))))
    summ["cost"] = {
        "campaign_wall_s": wall,
        "flight_worker_s": cpu,
        "flown_s": flown_s,
        "flights_per_core_hour": (n / cpu * 3600.0) if cpu > 0 else None,
        "real_time_factor_per_worker": (flown_s / cpu) if cpu > 0 else None,
        "runs": [
            {k: r.get(k) for k in ("executor", "workers", "scheduler", "flights", "stopped")} for r in runs
        ],
    }
    return summ


def _reason(r: dict[str, Any]) -> str:
    msg = str(r.get("message") or "")
    if r.get("failsafes"):
        return f"failsafe {r['failsafes']}"
    return msg.split(" (")[0][:70]


def _brief(r: dict[str, Any], params: list[str]) -> dict[str, Any]:
    return {
        "index": r.get("index"),
        "mission": r.get("mission"),
        "outcome": r.get("outcome"),
        "message": r.get("message"),
        "max_err_true_m": None if not math.isfinite(_worst_key(r)) else _worst_key(r),
        "touchdown_speed_m_s": r.get("touchdown_speed_m_s"),
        "params": {p: r.get(R.PARAM_PREFIX + p) for p in params},
        "log_dir": r.get("log_dir") or None,
    }


def _median(xs: list[float]) -> float | None:
    return _quantile(xs, 0.5)


def _quantile(xs: list[float], q: float) -> float | None:
    v = sorted(x for x in xs if math.isfinite(x))
    if not v:
        return None
    pos = q * (len(v) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


# ============================================================================ figures


def figures(directory: str | Path, out: str | Path) -> list[Path]:
    """PNG figures: error distributions, failure rate against each parameter, worst samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(directory)
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    meta = R.read_meta(d)
    rows = R.read_table(d)
    params = list(meta.get("parameters", {}))
    made: list[Path] = []

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    comp = [r for r in rows if r.get("outcome") == "completed"]
    for ax, (title, cols) in zip(
        axes,
        (("RMSE truth vs ref, mission rows [m]", ("rmse_true_x_m", "rmse_true_y_m", "rmse_true_z_m")),
         ("max error truth vs ref [m]", ("max_err_true_x_m", "max_err_true_y_m", "max_err_true_z_m")),
         ("estimate vs ref RMSE [m]", ("rmse_x_m", "rmse_y_m", "rmse_z_m"))),
        strict=True,
    ):  # fmt: skip
        for col in cols:
            v = [_num(r.get(col)) for r in comp]
            v = [x for x in v if math.isfinite(x)]
            if v:
                ax.hist(v, bins=30, histtype="step", label=col.split("_")[-2])
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8)
    fig.suptitle(f"{meta.get('name')}: error distributions of the {len(comp)} completed flights", fontsize=10)
    fig.tight_layout()
    p = o / "error_distributions.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    made.append(p)

    k = len(params)
    if k:
        cols_n = min(4, k)
        nrows = math.ceil(k / cols_n)
        fig, axes2 = plt.subplots(nrows, cols_n, figsize=(3.2 * cols_n, 2.6 * nrows), squeeze=False)
        for ax, name in zip(axes2.flat, params, strict=False):
            vals = [r.get(R.PARAM_PREFIX + name) for r in rows]
            fail = [r.get("outcome") != "completed" for r in rows]
            rate: list[float] = []
            if all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals if v is not None
            ) and any(v is not None for v in vals):
                xs = [float(v) for v in vals if v is not None]
                lo, hi = min(xs), max(xs)
                edges = [lo + (hi - lo) * i / N_BINS for i in range(N_BINS + 1)] if hi > lo else [lo, lo + 1]
                centres: list[float] = []
                err_lo: list[float] = []
                err_hi: list[float] = []
                for b in range(len(edges) - 1):
                    sel = [
                        f
                        for v, f in zip(vals, fail, strict=True)
                        if v is not None
                        and (edges[b] <= v < edges[b + 1] or (b == len(edges) - 2 and v == edges[-1]))
                    ]
                    if not sel:
                        continue
                    kk, nn = sum(sel), len(sel)
                    w = wilson(kk, nn)
                    centres.append(0.5 * (edges[b] + edges[b + 1]))
                    rate.append(kk / nn)
                    err_lo.append(kk / nn - w[0])
                    err_hi.append(w[1] - kk / nn)
                ax.errorbar(centres, rate, yerr=[err_lo, err_hi], fmt="o-", ms=3, capsize=2)
            else:
                labels = sorted({str(v) for v in vals})
                err: list[list[float]] = [[], []]
                for lab in labels:
                    sel = [f for v, f in zip(vals, fail, strict=True) if str(v) == lab]
                    kk, nn = sum(sel), len(sel)
                    w = wilson(kk, nn)
                    rate.append(kk / nn)
                    err[0].append(kk / nn - w[0])
                    err[1].append(w[1] - kk / nn)
                ax.bar(labels, rate, yerr=err, capsize=2, color="tab:red", alpha=0.6)
                ax.tick_params(axis="x", labelsize=7, rotation=30)
            ax.set_title(name, fontsize=9)
            ax.set_ylim(0, 1)
            ax.set_ylabel("failure rate", fontsize=8)
        for ax in list(axes2.flat)[k:]:
            ax.axis("off")
        fig.suptitle(
            "failure rate (not completed) against each parameter, 95 % Wilson intervals", fontsize=10
        )
        fig.tight_layout()
        p = o / "failure_rate_vs_parameters.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)

    worst = sorted(rows, key=_worst_key, reverse=True)[:N_WORST]
    worst = [r for r in worst if math.isfinite(_worst_key(r))]
    if worst:
        fig, ax = plt.subplots(figsize=(8, 0.35 * len(worst) + 1.2))
        colours = {"completed": "tab:green", "failsafe": "tab:orange", "lost": "tab:purple",
                   "crashed": "tab:red", "timeout": "tab:brown", "refused": "tab:gray"}  # fmt: skip
        labels = [f"#{r['index']} {r.get('mission')} ({r.get('outcome')})" for r in worst]
        ax.barh(labels[::-1], [_worst_key(r) for r in worst][::-1],
                color=[colours.get(str(r.get("outcome")), "k") for r in worst][::-1])  # fmt: skip
        ax.set_xlabel("largest true position error or excursion [m]")
        ax.set_title("worst samples (replay: flightstack sweep replay DIR INDEX)", fontsize=10)
        fig.tight_layout()
        p = o / "worst_samples.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)
    return made


# ============================================================================ text and Markdown


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100.0 * x:.1f} %"


def render_text(s: dict[str, Any]) -> str:
    lines = [
        f"campaign {s['campaign']} ({str(s['sha256'])[:12]}): "
        f"{s['flights']} of {s['flights_planned']} flights",
    ]
    for o, x in s["outcomes"].items():
        lo, hi = x["ci95"]
        lines.append(f"  {o:<10} {x['count']:>6}  {_pct(x['rate']):>8}  (95 % CI {_pct(lo)} .. {_pct(hi)})")
    lines.append("cells:")
    for k, v in s["cells"].items():
        oc = ", ".join(f"{o} {n}" for o, n in v["outcomes"].items() if n)
        lines.append(f"  {k}: {v['flights']} flights ({oc})")
    lines.append("worst:")
    for w in s["worst"][:5]:
        e = w["max_err_true_m"]
        lines.append(
            f"  #{w['index']} {w['mission']} {w['outcome']} {e if e is None else round(e, 3)} m: "
            f"{w['message']}"
        )
    c = s["cost"]
    if c.get("flights_per_core_hour"):
        lines.append(
            f"cost: {c['flight_worker_s']:.0f} worker-s for {s['flights']} flights "
            f"({c['flights_per_core_hour']:.0f} flights per core-hour, "
            f"{c['real_time_factor_per_worker']:.1f}x "
            f"real time per worker), campaign wall time {c['campaign_wall_s']:.0f} s"
        )
    return "\n".join(lines)


HOW_TO_RUN = """## How to run it

```sh
C=missions/campaigns/robustness.yaml
flightstack sweep $C --out runs/robustness              # local process pool
flightstack sweep $C --out runs/robustness --workers 2  # Dask LocalCluster
flightstack sweep $C --out runs/robustness --resume     # after a Ctrl-C
flightstack sweep report runs/robustness [--json] [--markdown docs/robustness.md]
flightstack sweep replay runs/robustness 17             # one flight again, full log
```

On a cluster: start a scheduler and workers with this package installed on every machine
(`pip install -e .` of the same commit: the flights must be the same code), then point the
sweep at the scheduler:

```sh
dask scheduler --port 8786                             # on the head node
dask worker tcp://HEAD:8786 --nworkers 8 --nthreads 1  # on each machine, a flight per process
flightstack sweep $C --scheduler tcp://HEAD:8786 --out runs/robustness
```

Workers return one small row per flight; full logs are kept (in `DIR/logs/`) only for
failures and the worst flights, and only where the worker can write into `DIR` (a shared
file system); any flight's log can be made again with `sweep replay`, since a flight depends
only on the campaign's hash and index. A worker that dies mid-flight costs that flight one
attempt: it is flown once more, then recorded as `crashed` (an existing scheduler applies its
own `distributed.scheduler.allowed-failures`).
"""


def render_markdown(s: dict[str, Any], directory: Path, fig_rel: list[str], command: str) -> str:
    c = s["cost"]
    runs = c.get("runs") or []
    executor = ", ".join(f"{r.get('executor')} x{r.get('workers')}" for r in runs) or "n/a"
    out = [
        "# Robustness: Monte Carlo campaigns",
        "",
        f"Generated by `{command}` from the results in `{directory}` on "
        f"{time.strftime('%Y-%m-%d')}; do not edit by hand.",
        "",
        f"## Measured result: campaign `{s['campaign']}`",
        "",
        f"- campaign hash `{s['sha256']}`; {s['flights']} of {s['flights_planned']} flights flown "
        f"({'complete' if s['complete'] else 'incomplete'}), executor: {executor}",
        "- every flight is the real flight stack (`fly_mission`, the runtime `flightstack run` uses) in "
        "lockstep with the in-process simulator: estimator, UDE/PID cascade, safety supervisor, mission "
        "runner and log, one flight per task",
        "",
        "Parameters:",
        "",
        "| parameter | distribution |",
        "|---|---|",
    ]
    out += [f"| `{k}` | {v} |" for k, v in s["parameters"].items()]
    out += [
        "",
        "Outcomes (95 % Wilson score intervals):",
        "",
        "| outcome | flights | rate | 95 % CI |",
        "|---|---|---|---|",
    ]
    for o, x in s["outcomes"].items():
        lo, hi = x["ci95"]
        out.append(f"| {o} | {x['count']} | {_pct(x['rate'])} | {_pct(lo)} .. {_pct(hi)} |")
    out += ["", "Per cell (base mission x grid values):", "", "| cell | flights | " + " | ".join(OUTCOMES)
            + " | completed, 95 % CI | median max true error [m] |",
            "|---|---|" + "---|" * len(OUTCOMES) + "---|---|"]  # fmt: skip
    for k, v in s["cells"].items():
        lo, hi = v["completed_ci95"]
        med = v["median_max_err_true_m"]
        out.append(
            f"| {k} | {v['flights']} | "
            + " | ".join(str(v["outcomes"][o]) for o in OUTCOMES)
            + f" | {_pct(lo)} .. {_pct(hi)} | {'n/a' if med is None else f'{med:.3f}'} |"
        )
    e = s["completed_max_err_true_m"]
    if e["median"] is not None:
        out += ["", f"Completed flights, largest true position error: median {e['median']:.3f} m, "
                f"95th percentile {e['p95']:.3f} m, worst {e['max']:.3f} m."]  # fmt: skip
    if s["failure_reasons"]:
        out += ["", "Why flights did not complete:", "", "| outcome: reason | flights |", "|---|---|"]
        out += [f"| {k} | {n} |" for k, n in s["failure_reasons"].items()]
    out += ["", "Worst cases (largest true error or excursion; `flightstack sweep replay DIR INDEX` "
            "re-flies one "
            "with its full log and report):", "", "| index | mission | outcome | error [m] | parameters |",
            "|---|---|---|---|---|"]  # fmt: skip
    for w in s["worst"]:
        ps = ", ".join(f"{k}={_short(v)}" for k, v in w["params"].items())
        err = w["max_err_true_m"]
        out.append(
            f"| {w['index']} | {w['mission']} | {w['outcome']} | "
            f"{'n/a' if err is None else f'{err:.3f}'} | {ps} |"
        )
    if fig_rel:
        out += ["", "Figures:", ""]
        out += [f"![{Path(f).stem}]({f})" for f in fig_rel]
    out += ["", "## Cost", ""]
    if c.get("flights_per_core_hour"):
        out += [
            f"- {c['flight_worker_s']:.0f} worker-seconds for {s['flights']} flights "
            f"({c['flown_s'] / 3600.0:.1f} h of flight): "
            f"{c['flights_per_core_hour']:.0f} flights per core-hour, "
            f"{c['real_time_factor_per_worker']:.1f}x real time per worker",
            f"- campaign wall time {c['campaign_wall_s'] / 60.0:.1f} min on {executor}",
        ]
    out += ["", HOW_TO_RUN]
    return "\n".join(out)


def _short(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def report_main(directory: str, *, as_json: bool, markdown: str | None, figures_dir: str | None) -> int:
    d = Path(directory)
    s = summarize(d)
    fig_out = (
        Path(figures_dir) if figures_dir else (Path(markdown).with_suffix("") if markdown else d / "report")
    )
    made = figures(d, fig_out) if s["flights"] else []
    s["figures"] = [str(p) for p in made]
    if markdown:
        md = Path(markdown)
        rel = [str(p.relative_to(md.parent)) if p.is_relative_to(md.parent) else str(p) for p in made]
        cmd = f"flightstack sweep report {directory} --markdown {markdown}"
        md.write_text(render_markdown(s, d, rel, cmd), encoding="utf-8")
    if as_json:
        print(json.dumps(s, indent=2, default=str))
    else:
        print(render_text(s))
        if made:
            print(f"figures: {fig_out}")
        if markdown:
            print(f"markdown: {markdown}")
    return 0
