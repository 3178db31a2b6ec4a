"""docs/safety.md's transition matrix and rule names match the code."""

from __future__ import annotations

from pathlib import Path

from flightstack.safety import DEFAULT_RULES, TRANSITIONS, Event, Mode
from flightstack.safety.modes import INTERNAL_EVENTS

DOC = Path(__file__).resolve().parents[3] / "docs" / "safety.md"


def _matrix() -> dict[tuple[Mode, Event], Mode]:
    lines = DOC.read_text(encoding="utf-8").splitlines()
    header = "| event | " + " | ".join(m.value for m in Mode) + " |"
    start = lines.index(header)
    table: dict[tuple[Mode, Event], Mode] = {}
    for line in lines[start + 2 :]:
        if not line.startswith("| `"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        name = cells[0].split("`")[1]
        event = Event[name]
        assert ("(int)" in cells[0]) == (event in INTERNAL_EVENTS), name
        for mode, cell in zip(Mode, cells[1:], strict=True):
            if cell == "·":
                continue
            table[(mode, event)] = mode if cell == "=" else Mode(cell)
    return table


def test_doc_matrix_is_the_transition_table() -> None:
    assert _matrix() == TRANSITIONS


def test_doc_names_every_rule() -> None:
    text = DOC.read_text(encoding="utf-8")
    for r in DEFAULT_RULES:
        assert f"| `{r.name}` |" in text, r.name
