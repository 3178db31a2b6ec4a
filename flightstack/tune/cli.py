"""``flightstack tune``: search, write the set with its provenance, plot eq 42."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from flightstack.core.errors import ConfigError

SET_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789_")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    t = sub.add_parser("tune", help="choose UDE parameters by flying (writes a named parameter set)")
    t.add_argument("--name", default="tuned_hummingbird", help="parameter-set name to write")
    t.add_argument("--budget", type=int, default=40, help="candidates to fly (each flies 4 flights)")
    t.add_argument("--seed", type=int, default=1, help="simulator seed of every cost flight")
    t.add_argument("--plot", default="docs/control_eq42.png", help="eq 42 frequency-response plot (PNG)")
    t.add_argument("--dry-run", action="store_true", help="search and print, write nothing")
    t.add_argument("--json", action="store_true", help="print the result as JSON")


def _commit() -> str:
    try:
        return (
            subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"],
                capture_output=True,
                text=True,
                timeout=5,
                check=False,
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def tune_main(args: argparse.Namespace) -> int:
    from flightstack.control.params import get_params, params_from_values
    from flightstack.tune import freq
    from flightstack.tune.optimize import tune
    from flightstack.tune.writer import write_set

    if not (isinstance(args.budget, int) and 1 <= args.budget <= 1000):
        raise ConfigError(f"must be an integer in 1..1000, got {args.budget!r}", where="--budget")
    if not args.name or not set(args.name) <= SET_NAME_CHARS or args.name in ("paper", "paper_case5"):
        raise ConfigError(
            f"must be lower-case letters, digits and _ (not a paper set), got {args.name!r}", where="--name"
        )
    plot_dir = Path(args.plot).parent
    if args.plot and not plot_dir.is_dir():
        raise ConfigError(f"directory {str(plot_dir)!r} does not exist", where="--plot")

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    res = tune(budget=args.budget, seed=args.seed, progress=say)
    best = res["best"]
    provenance: dict[str, Any] = {
        "command": "flightstack tune "
        + " ".join(
            f"--{k.replace('_', '-')} {v}"
            for k, v in (("name", args.name), ("budget", args.budget), ("seed", args.seed))
        ),
        "seed": args.seed,
        "budget": args.budget,
        "evaluations": len(res["history"]),
        "cost": round(float(best["cost"]), 4),
        "terms": {k: (round(v, 5) if isinstance(v, float) else v) for k, v in best["terms"].items()},
        "start_cost": round(float(res["history"][0]["cost"]), 4) if res["history"] else None,
        "wall_s": round(res["wall_s"], 1),
        "commit": _commit(),
        "optimizer": "scipy.optimize.minimize Nelder-Mead (flightstack/tune/optimize.py)",
    }
    out: dict[str, Any] = {"name": args.name, "values": best["values"], "provenance": provenance}
    if not args.dry_run:
        path = write_set(args.name, best["values"], provenance)
        out["written"] = str(path)
        if args.plot:
            sets = {"paper": get_params("paper"), args.name: params_from_values(best["values"])}
            out["plot"] = freq.plot(sets, args.plot)
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        print(
            f"{args.name}: cost {provenance['cost']} (start {provenance['start_cost']}) after "
            f"{provenance['evaluations']} candidates; terms {provenance['terms']}"
        )
        for k, v in sorted(best["values"].items()):
            print(f"  {k}: {v}")
        if "written" in out:
            print(f"written: {out['written']}")
        if "plot" in out:
            print(f"plot: {out['plot']}")
    return 0
