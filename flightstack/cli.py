"""The ``flightstack`` command line.

Exit codes (docs/contracts.md#exit-codes): ``run``: 0 completed and expectations held; 1 failsafe, refused arm
or pre-arm check, or failed expectation; 2 invalid input; 3 backend unreachable or link lost
(2 wins over 3, 3 over 1). ``check``: 0 or 2. Other commands: 0, 2 invalid input, 3 backend
unreachable. Errors are one line; ``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
import traceback
from collections.abc import Callable, Sequence

from flightstack.core.errors import BackendUnreachable, ConfigError, LinkLost

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_INPUT = 2
EXIT_BACKEND = 3


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments in one line with exit code 2 (no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        name = self.prog if self.prog == "flightstack" else f"flightstack {self.prog.split()[-1]}"
        sys.stderr.write(f"{name}: error: {message}\n")
        raise SystemExit(EXIT_INPUT)


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, not {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, not {text!r}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, not {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, not {text!r}")
    return v


def _mav_id(lo: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a MAVLink id {lo}..255, not {text!r}") from None
        if not lo <= v <= 255:
            raise argparse.ArgumentTypeError(f"expected a MAVLink id {lo}..255, not {text!r}")
        return v

    return parse


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flightstack", description="GPS-denied quadrotor flight stack with UDE control")
    p.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    r = sub.add_parser("run", help="fly a mission (simulator by default)")
    r.add_argument("mission", help="mission YAML file")
    r.add_argument(
        "--backend", default="sim", help="sim | sim:attitude | px4:<url> | asctec:<port>[?mode=hl&baud=N]"
    )
    r.add_argument(
        "--flow", default=None, help="PX4FLOW source for hardware backends (pymavlink URL or serial port)"
    )
    r.add_argument(
        "--flow-system-id", type=_mav_id(1), default=None, metavar="N", help="--flow: only from system N"
    )
    r.add_argument(
        "--flow-component-id", type=_mav_id(0), default=None, metavar="N", help="--flow: only component N"
    )
    r.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key file (mode 0600) for the PX4 link (signs, accepts only signed)",
    )
    r.add_argument(
        "--flow-signing-key", default=None, metavar="FILE", help="--flow accepts only frames signed with FILE"
    )
    r.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="real-time runs: SCHED_FIFO priority 1..99 for the attitude thread (refusal is logged)",
    )
    r.add_argument(
        "--lock-memory", action="store_true", help="real-time runs: mlockall resident memory"
    )
    r.add_argument("--log", default=None, help="flight log CSV path (default runs/<mission>-<time>.csv)")
    r.add_argument(
        "--seed", type=_seed, default=None, help="random seed for the simulator (default: mission's, else 0)"
    )
    r.add_argument("--realtime", action="store_true", help="pace the simulator in real time")
    r.add_argument(
        "--report", default=None, metavar="DIR", help="write the flight report into DIR at the end"
    )
    r.add_argument("--ulog", action="store_true", help="also write the log as ULog (LOG.ulg)")
    r.add_argument(
        "--max-duration",
        type=_positive_float,
        default=None,
        metavar="S",
        help="stop the flight after S seconds of mission time (CI shortened flights)",
    )
    r.add_argument("--quiet", action="store_true", help="no live status line")
    r.add_argument(
        "--rc",
        choices=("required", "optional"),
        default=None,
        help="safety pilot's RC: required to arm (default, or the mission's rc:) or optional (bench, SITL)",
    )
    r.add_argument(
        "--estimator",
        choices=("paper", "fused"),
        default=None,
        help="position estimator, overriding the mission's estimator.mode",
    )
    r.add_argument(
        "--position-law",
        choices=("ude", "pid"),
        default=None,
        help="position control law, overriding the mission's controller.position",
    )
    r.add_argument(
        "--attitude-law",
        choices=("ude", "pid"),
        default=None,
        help="attitude control law, overriding the mission's controller.attitude",
    )

    c = sub.add_parser("check", help="validate mission files without flying")
    c.add_argument("missions", nargs="+", metavar="MISSION", help="mission YAML file(s) to validate")
    c.add_argument(
        "--backend", default="sim", help="validate for this backend, as run would (default sim)"
    )

    rep = sub.add_parser("report", help="Table 3 figures and plots from a flight log")
    rep.add_argument("log", help="flight log (CSV as written by run, or .ulg)")
    rep.add_argument("--out", default=None, metavar="DIR", help="write the figures and summary.json to DIR")
    rep.add_argument(
        "--window", default=None, metavar="A:B", help="mission-time window [s]; a side may be empty (20:)"
    )
    rep.add_argument("--json", action="store_true", help="print one JSON object and nothing else")
    rep.add_argument("--compare", default=None, metavar="LOG2", help="second log for a side-by-side figure")

    pr = sub.add_parser("probe", help="connect, command nothing, print what the vehicle reports")
    pr.add_argument("backend", help="backend URI, as run --backend: sim | px4:<url> | asctec:<port>")
    pr.add_argument(
        "--seconds", type=_positive_float, default=3.0, metavar="S", help="how long to listen (default 3)"
    )
    pr.add_argument("--json", action="store_true", help="print one JSON object and nothing else")
    pr.add_argument("--flow", default=None, help="also listen to a PX4FLOW (pymavlink URL or serial port)")

    sv = sub.add_parser(
        "sim-vehicle", help="run the simulator as a MAVLink (PX4-like) or AscTec serial vehicle"
    )
    g = sv.add_mutually_exclusive_group(required=True)
    g.add_argument("--mavlink", metavar="URL", help="pymavlink URL, e.g. udpout:127.0.0.1:14540")
    g.add_argument(
        "--asctec", nargs="?", const="", metavar="PORT", help="serial port (default: create a pty)"
    )
    sv.add_argument(
        "--flow", default=None, metavar="URL", help="emit the simulated PX4FLOW on this MAVLink URL"
    )
    sv.add_argument("--seed", type=_seed, default=0, help="random seed of the simulation (default 0)")
    sv.add_argument("--vehicle", default="hummingbird", help="vehicle profile (default hummingbird)")
    sv.add_argument("--sensors", default="default", help="sensor profile: default (noisy) or ideal")
    sv.add_argument("--mode", choices=("ll", "hl"), default="ll", help="AscTec interface")
    sv.add_argument("--baud", type=int, default=None, help="AscTec baud (ll: 57600, hl: 921600)")
    sv.add_argument(
        "--duration", type=_positive_float, default=None, metavar="S", help="stop after S seconds"
    )
    sv.add_argument(
        "--pilot", default=None, metavar="YAML", help="mission file whose pilot: section scripts the RC pilot"
    )
    sv.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="MAVLink: a PX4 parameter"
    )
    sv.add_argument(
        "--position-estimate", action="store_true", help="MAVLink: the vehicle has its own position"
    )
    sv.add_argument("--no-rc", action="store_true", help="MAVLink: no RC transmitter connected")
    sv.add_argument(
        "--start-switch-channel", type=int, default=7, metavar="N", help="RC channel of the start switch"
    )
    sv.add_argument(
        "--start-switch-file", default=None, metavar="FILE", help="the start switch follows FILE (on/off)"
    )
    sv.add_argument(
        "--event-log", default=None, metavar="FILE", help="MAVLink: JSON-lines log of vehicle events"
    )

    sb = sub.add_parser(
        "standby", help="the companion daemon: status, pre-arm checks, missions on the pilot's switch"
    )
    sb.add_argument(
        "config", nargs="?", default="/etc/flightstack/flightstack.toml", help="config file (TOML)"
    )
    for name, text in (
        ("submit", "fly a mission on the standby daemon"),
        ("status", "the standby daemon's state"),
        ("abort", "land the current flight now"),
        ("pilot", "hand the current flight over to the pilot"),
    ):
        cp = sub.add_parser(name, help=text)
        if name == "submit":
            cp.add_argument("mission", help="mission YAML file")
        cp.add_argument(
            "--socket", default=None, help="daemon socket (default /run/flightstack/flightstack.sock)"
        )
        cp.add_argument("--json", action="store_true", help="print the daemon's answer as one JSON object")
    lg = sub.add_parser("logs", help="the last flights on this companion")
    lg.add_argument("--dir", default=None, help="log directory (default: the standby config's, else runs)")
    lg.add_argument("--config", default=None, help="standby config whose log directory to list")
    lg.add_argument("-n", type=int, default=10, help="how many flights (default 10)")
    lg.add_argument("--json", action="store_true", help="print one JSON object and nothing else")

    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("--quick", action="store_true", help="fewer and shorter repeats (CI; rougher numbers)")
    b.add_argument("--json", action="store_true", help="print one JSON object and nothing else")
    b.add_argument("--markdown", default=None, metavar="FILE", help="also write the table as Markdown")

    from flightstack.sweep.cli import add_parser as add_sweep_parser

    add_sweep_parser(sub)
    from flightstack.tune.cli import add_parser as add_tune_parser

    add_tune_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    try:
        return _dispatch(args)
    except ConfigError as exc:
        _err(args, exc)
        return EXIT_INPUT
    except (BackendUnreachable, LinkLost) as exc:
        _err(args, exc)
        return EXIT_BACKEND
    except KeyboardInterrupt:
        sys.stderr.write("flightstack: interrupted\n")
        return EXIT_FAIL
    except Exception as exc:  # last resort: one line, never a traceback without --debug
        _err(args, exc, prefix="internal error")
        return EXIT_FAIL


def _err(args: argparse.Namespace, exc: BaseException, prefix: str = "error") -> None:
    if getattr(args, "debug", False):
        traceback.print_exception(exc)
    msg = str(exc).replace("\n", " ") or type(exc).__name__
    sys.stderr.write(f"flightstack {args.command}: {prefix}: {msg}\n")


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "run":
        from flightstack.runtime.run import run_main

        return run_main(args)
    if args.command == "check":
        from flightstack.mission.check import check_main

        return check_main(list(args.missions), backend=args.backend)
    if args.command == "report":
        from flightstack.report.cli import report_main

        return report_main(args.log, args.out, args.window, args.json, args.compare)
    if args.command == "probe":
        from flightstack.runtime.probe import probe_main

        return probe_main(args)
    if args.command == "sim-vehicle":
        return _sim_vehicle(args)
    if args.command == "bench":
        from flightstack.bench import bench_main

        return bench_main(quick=args.quick, as_json=args.json, markdown=args.markdown)
    if args.command == "sweep":
        from flightstack.sweep.cli import sweep_main

        return sweep_main(args)
    if args.command == "tune":
        from flightstack.tune.cli import tune_main

        return tune_main(args)
    if args.command in ("standby", "submit", "status", "abort", "pilot", "logs"):
        return _standby_commands(args)
    raise ConfigError(f"unknown command {args.command!r}")


def _standby_commands(args: argparse.Namespace) -> int:
    if args.command == "standby":
        from flightstack.standby.daemon import standby_main

        return standby_main(args.config)
    if args.command == "logs":
        from flightstack.standby.client import logs_main

        log_dir = args.dir
        if log_dir is None:
            import os

            from flightstack.standby.config import DEFAULT_CONFIG_PATH, load_config

            cfg_path = args.config or (DEFAULT_CONFIG_PATH if os.path.exists(DEFAULT_CONFIG_PATH) else None)
            log_dir = load_config(cfg_path).log_dir if cfg_path else "runs"
        return logs_main(log_dir, args.n, args.json)
    from flightstack.standby.client import client_main
    from flightstack.standby.config import DEFAULT_SOCKET_PATH

    return client_main(
        args.command,
        socket_path=args.socket or DEFAULT_SOCKET_PATH,
        mission=getattr(args, "mission", None),
        as_json=args.json,
    )


def _sim_vehicle(args: argparse.Namespace) -> int:
    pilot = None
    if args.pilot:
        from flightstack.mission.schema import load_mission

        pilot = load_mission(args.pilot).pilot
    if args.mavlink is not None:
        from sim_backend.mavlink_vehicle import run_mavlink_vehicle

        params: dict[str, float] = {}
        for item in args.param:
            name, sep, value = item.partition("=")
            try:
                params[name.strip()] = float(value)
            except ValueError:
                raise ConfigError(f"expected NAME=VALUE with a number, got {item!r}", "--param") from None
            if not sep or not name.strip():
                raise ConfigError(f"expected NAME=VALUE, got {item!r}", "--param")
        return run_mavlink_vehicle(
            args.mavlink,
            args.flow,
            seed=args.seed,
            vehicle=args.vehicle,
            sensors=args.sensors,
            duration_s=args.duration,
            pilot_script=pilot,
            params=params or None,
            position_estimate=args.position_estimate,
            rc=not args.no_rc,
            event_log=args.event_log,
            start_switch_channel=args.start_switch_channel,
            start_switch_file=args.start_switch_file,
        )
    from sim_backend.asctec_vehicle import run_asctec_vehicle

    baud = args.baud if args.baud is not None else (57600 if args.mode == "ll" else 921600)
    return run_asctec_vehicle(
        args.asctec or None,
        args.flow,
        mode=args.mode,
        baud=baud,
        seed=args.seed,
        vehicle=args.vehicle,
        sensors=args.sensors,
        duration_s=args.duration,
        pilot_script=pilot,
        start_switch_channel=args.start_switch_channel,
        start_switch_file=args.start_switch_file,
    )


if __name__ == "__main__":
    raise SystemExit(main())
