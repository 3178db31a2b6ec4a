"""Hostile mission files (issue 20 items 1 and 2): huge integers and huge node counts are
one-line ``FILE:LINE: KEY: problem`` errors with exit 2, found before the document is built."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from flightstack.cli import main
from flightstack.core.errors import ConfigError
from flightstack.mission import yamlsafe
from flightstack.mission.schema import load_mission

LINE_RE = re.compile(r"^(?P<file>[^\n]+?):(?P<line>\d+): (?P<key>[^:\n]+): (?P<problem>[^\n]+)$")
HEAD = "name: t\nsegments:\n  - takeoff: {altitude_m: 0.7}\n"
TAIL = "  - land\n"


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    return code, lines[0]


def _cli_error(argv: list[str], capsys: pytest.CaptureFixture[str], prefix: str) -> re.Match[str]:
    code, line = _cli(argv, capsys)
    assert code == 2, line
    assert line.startswith(prefix), line
    m = LINE_RE.match(line[len(prefix) :])
    assert m is not None, line
    return m


@pytest.mark.parametrize("digits", [400, 5000])
@pytest.mark.parametrize("sign", ["", "-"])
def test_huge_integer_is_an_input_error_through_check_and_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], digits: int, sign: str
) -> None:
    # given: a hover duration of 400 digits (a float overflows) or 5000 (Python's int limit)
    path = tmp_path / "m.yaml"
    path.write_text(HEAD + f"  - hover: {{duration_s: {sign}{'9' * digits}}}\n" + TAIL)
    # then: check and run both exit 2 with one FILE:LINE: KEY line naming the digits
    for argv, prefix in (
        (["check", str(path)], ""),
        (["run", str(path), "--log", str(tmp_path / "log.csv"), "--quiet"], "flightstack run: error: "),
    ):
        m = _cli_error(argv, capsys, prefix)
        assert (m["file"], m["line"], m["key"]) == (str(path), "4", "segments[1].hover.duration_s")
        assert f"a {digits}-digit integer is out of range" in m["problem"]
        assert ("must be > 0 s" if sign else "must be <= 1200 s") in m["problem"]
    assert not (tmp_path / "log.csv").exists()


@pytest.mark.parametrize(
    ("text", "line", "key"),
    [
        (HEAD + TAIL + "seed: " + "7" * 400 + "\n", 5, "seed"),
        (
            HEAD + TAIL + "controller:\n  overrides:\n    x.lambda_per_s: " + "1" * 5000 + "\n",
            7,
            "controller.overrides.x.lambda_per_s",
        ),
        (HEAD + TAIL + "sim:\n  wind_ned_m_s: [0, 0x" + "f" * 400 + ", 0]\n", 6, "sim.wind_ned_m_s[1]"),
        (HEAD + "  - goto: {x_m: 1:" + ":".join(["59"] * 200) + "}\n" + TAIL, 4, "segments[1].goto.x_m"),
    ],
    ids=["seed", "override", "hex", "sexagesimal"],
)
def test_huge_integer_anywhere(tmp_path: Path, text: str, line: int, key: str) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    m = LINE_RE.match(str(info.value))
    assert m is not None, str(info.value)
    assert (int(m["line"]), m["key"]) == (line, key), m.group(0)
    assert "-digit integer is out of range" in m["problem"]


def test_an_integer_of_thirty_digits_is_still_read_and_bounded(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(HEAD + f"  - hover: {{duration_s: {'9' * 30}}}\n" + TAIL)
    with pytest.raises(ConfigError, match=r":4: segments\[1\]\.hover\.duration_s: must be <= 1200 s"):
        load_mission(path)


def _many_waypoints(path: Path, n: int) -> None:
    rows = "".join("      - {x_m: 0, y_m: 0}\n" for _ in range(n))
    path.write_text(HEAD + "  - waypoints:\n      points:\n" + rows + TAIL)


def test_forty_thousand_waypoints_are_refused_for_their_node_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # given: 40,000 waypoints (200,000 nodes) in under 1 MiB
    path = tmp_path / "wp.yaml"
    _many_waypoints(path, 40_000)
    assert path.stat().st_size < yamlsafe.MAX_FILE_BYTES
    # then: refused on the node count, at the node that crosses the limit (5 nodes a point,
    # 15 before the first point), through the CLI with exit 2
    m = _cli_error(["check", str(path)], capsys, "")
    first_over = (yamlsafe.MAX_NODES + 1 - 16) // 5
    assert m["key"] == f"segments[1].waypoints.points[{first_over}]"
    assert int(m["line"]) == 6 + first_over
    assert f"more than {yamlsafe.MAX_NODES} nodes" in m["problem"]
    assert "alias" not in m["problem"]


def test_node_count_without_libyaml_is_checked_while_composing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # given: PyYAML without its C parser, and a lower limit to keep the test short
    monkeypatch.setattr(yamlsafe.yaml, "__with_libyaml__", False)
    monkeypatch.setattr(yamlsafe, "MAX_NODES", 500)
    path = tmp_path / "wp.yaml"
    _many_waypoints(path, 200)
    # then: the composer's own count refuses it, with the line of the crossing node
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    m = LINE_RE.match(str(info.value))
    assert m is not None
    assert int(m["line"]) == 6 + (500 + 1 - 16) // 5
    assert "more than 500 nodes" in m["problem"]


def test_node_count_names_nested_keys_and_alias_expansion_is_still_bounded(tmp_path: Path) -> None:
    # a mapping of lists: the key path of the crossing node is followed through mappings
    path = tmp_path / "big.yaml"
    path.write_text("name: t\nsim:\n  deep:\n    a: [" + ", ".join(["1"] * 100_010) + "]\n")
    with pytest.raises(ConfigError, match=r":4: sim\.deep\.a\[99991\]: the document has more than"):
        load_mission(path)
    # few nodes, many through aliases: the expansion limit, which says so
    bomb = tmp_path / "bomb.yaml"
    layers = ["a0: &a0 [" + ", ".join(["1"] * 50) + "]"]
    for i in range(1, 5):
        layers.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 20) + "]")
    bomb.write_text("\n".join(layers) + "\n")
    with pytest.raises(ConfigError, match=r"expands to more than 100000 nodes through aliases"):
        load_mission(bomb)


def test_a_syntax_error_is_reported_by_the_python_parser(tmp_path: Path) -> None:
    # the C pre-count stops quietly on a syntax error; the message is PyYAML's, with its line
    path = tmp_path / "bad.yaml"
    path.write_text("name: t\nsegments: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml:3: yaml: syntax error"):
        load_mission(path)
