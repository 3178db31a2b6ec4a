"""``flightstack sweep``: fly a campaign, summarise it, replay one of its flights.

::

    flightstack sweep CAMPAIGN.yaml [--out DIR] [--workers N | --scheduler ADDRESS] [--resume]
    flightstack sweep report DIR [--json] [--markdown FILE] [--figures DIR]
    flightstack sweep replay DIR INDEX [--out DIR2]

Exit codes: 0 done; 1 stopped by Ctrl-C (what is done is saved; ``--resume`` continues);
2 invalid input (the campaign, a sample's mission, the arguments: before anything flies);
3 the Dask scheduler is unreachable.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flightstack.core.errors import ConfigError

EXIT_OK, EXIT_STOPPED, EXIT_INPUT = 0, 1, 2


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sw = sub.add_parser(
        "sweep",
        help="fly a campaign of randomized flights; 'sweep report DIR', 'sweep replay DIR INDEX'",
        description="flightstack sweep CAMPAIGN.yaml | sweep report DIR | sweep replay DIR INDEX",
    )
    sw.add_argument(
        "target",
        nargs="+",
        metavar="CAMPAIGN | report DIR | replay DIR INDEX",
        help="a campaign YAML to fly, 'report DIR' to summarise one, or 'replay DIR INDEX' to refly a flight",
    )
    sw.add_argument(
        "--out", default=None, metavar="DIR", help="campaign directory (default runs/sweeps/NAME-HASH)"
    )
    g = sw.add_mutually_exclusive_group()
    g.add_argument(
        "--workers", type=_positive_int, default=None, metavar="N", help="Dask LocalCluster of N workers"
    )
    g.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="existing Dask scheduler, tcp://HOST:PORT"
    )
    sw.add_argument("--resume", action="store_true", help="continue a stopped campaign in --out")
    sw.add_argument(
        "--limit", type=_positive_int, default=None, metavar="N", help="fly at most N missing flights"
    )
    sw.add_argument("--quiet", action="store_true", help="no progress display")
    sw.add_argument("--json", action="store_true", help="report: the summary as JSON")
    sw.add_argument("--markdown", default=None, metavar="FILE", help="report: also write a Markdown page")
    sw.add_argument("--figures", default=None, metavar="DIR", help="report: where to write the figures")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, not {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, not {text!r}")
    return v


def _only(args: argparse.Namespace, action: str, allowed: tuple[str, ...]) -> None:
    for opt in ("workers", "scheduler", "resume", "limit", "json", "markdown", "figures", "out"):
        val = getattr(args, opt)
        if opt not in allowed and val not in (None, False):
            raise ConfigError(f"--{opt} does not apply to 'sweep {action}'", "arguments")


def sweep_main(args: argparse.Namespace) -> int:
    t = list(args.target)
    if t[0] == "report":
        if len(t) != 2:
            raise ConfigError("usage: flightstack sweep report DIR [--json] [--markdown FILE]", "arguments")
        _only(args, "report", ("json", "markdown", "figures"))
        from flightstack.sweep.report import report_main

        return report_main(t[1], as_json=args.json, markdown=args.markdown, figures_dir=args.figures)
    if t[0] == "replay":
        if len(t) != 3:
            raise ConfigError("usage: flightstack sweep replay DIR INDEX [--out DIR2]", "arguments")
        _only(args, "replay", ("out",))
        try:
            index = int(t[2])
        except ValueError:
            raise ConfigError(f"INDEX must be an integer, not {t[2]!r}", "arguments") from None
        from flightstack.sweep.replay import replay_main

        return replay_main(Path(t[1]), index, Path(args.out) if args.out else None)
    if len(t) != 1:
        raise ConfigError(f"expected one campaign file, got {' '.join(t)}", "arguments")
    _only(args, "CAMPAIGN", ("workers", "scheduler", "resume", "limit", "out"))
    from flightstack.sweep.campaign import load_campaign
    from flightstack.sweep.runners import CampaignStopped, default_out_dir, run_campaign

    c = load_campaign(t[0])
    out = Path(args.out) if args.out else default_out_dir(c)
    executor = "dask" if (args.workers is not None or args.scheduler is not None) else "pool"
    sys.stderr.write(
        f"sweep: campaign {c.name} ({c.sha256[:12]}): {c.total} flights "
        f"({len(c.missions)} mission(s) x {c.cells // len(c.missions)} grid cell(s) x {c.samples} draws)"
        f" -> {out}\n"
    )
    try:
        run = run_campaign(
            c,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            executor=executor,
            resume=args.resume,
            progress=not args.quiet,
            limit=args.limit,
        )
    except CampaignStopped as exc:
        sys.stderr.write(f"sweep: stopped: {exc}; continue with --resume --out {out}\n")
        return EXIT_STOPPED
    from flightstack.sweep.report import render_text, summarize

    print(render_text(summarize(out)))
    print(f"results: {out / 'results.parquet'}")
    del run
    return EXIT_OK


def _dump(obj: object) -> str:
    return json.dumps(obj, indent=2, default=str)
