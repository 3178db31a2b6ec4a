"""Every option and positional argument of every `flightstack` subcommand has help text (issue 17
item 6), found by walking the real argparse tree, sweep and tune included."""

from __future__ import annotations

import argparse

from flightstack.cli import build_parser


def _missing_help(parser: argparse.ArgumentParser, path: str) -> list[str]:
    missing: list[str] = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, sub in action.choices.items():
                if not helps.get(name):
                    missing.append(f"{path} {name} (the subcommand)")
                missing += _missing_help(sub, f"{path} {name}")
            continue
        if not action.help or action.help == argparse.SUPPRESS:
            missing.append(f"{path} {'/'.join(action.option_strings) or action.dest}")
    return missing


def test_every_option_of_every_subcommand_has_help() -> None:
    parser = build_parser()
    assert _missing_help(parser, "flightstack") == []


def test_the_walk_reaches_every_subcommand_and_finds_a_missing_help() -> None:
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    names = set(subs.choices)
    assert {"run", "check", "report", "probe", "sweep", "tune", "standby", "bench"} <= names
    subs.choices["check"].add_argument("--undocumented")
    assert _missing_help(parser, "flightstack") == ["flightstack check --undocumented"]
