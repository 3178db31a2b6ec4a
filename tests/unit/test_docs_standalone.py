"""docs/ stands alone (issue 17 item 4).

1. No tracked file refers to a design note that is not in the repository (the session notes
   ``paper-notes``, ``mavsdk-probe``, ... or anything under ``../shared``): the facts live in
   docs/ in the project's own words, with their public sources.
2. Every reference to a docs page, in code or docs (``docs/protocols.md#asctec-ll`` in a comment,
   ``[x](paper.md#recovery)`` in a page), names a page that exists and a heading it has, so a
   pointer cannot silently go stale when a page is edited.
"""

from __future__ import annotations

import functools
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
THIS = Path(__file__).resolve()

# Names of notes that were never part of the repository. ``protocols.md`` and ``contracts.md``
# are also the names of our own pages, so a bare one is allowed only as docs/NAME.md or as a
# relative link inside docs/ (checked below).
NOTE_NAMES = (
    "paper-notes",
    "mavsdk-probe",
    "px4-offboard-observed",
    "hummingbird-params",  # RotorPy's module is hummingbird_params (underscore): a public source
    "house-style",
    "px4-torque-offboard",
    "px4-sitl.md",
    "reference note",
)
OWN_PAGE_NAMES = ("protocols.md", "contracts.md")
# Paths outside the repository: never, not even in a docs page's sources list.
OUTSIDE_PATHS = ("../shared", "/work/shared", "shared/reference/", "shared/seeds/")

# Files other helpers own this session still carry the old references; the lead applies the
# replacements listed for them after merging and then empties this set (the test fails on an
# entry that no longer has a hit, so the set cannot go stale).
PENDING: set[str] = set()

TEXT_SUFFIXES = {
    ".py", ".pyi", ".c", ".h", ".md", ".txt", ".toml", ".cfg", ".ini", ".yaml", ".yml", ".json",
    ".sh", ".service", ".rules", ".conf", "",
}


@functools.cache
def _tracked_files() -> tuple[Path, ...]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=30
        ).stdout.decode()
        paths = [ROOT / p for p in out.split("\0") if p]
    except (OSError, subprocess.SubprocessError):  # not a git checkout: walk the tree instead
        skip = {".git", ".venv", "build", "dist", "__pycache__", "runs"}
        paths = [p for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.relative_to(ROOT).parts)]
    return tuple(p for p in paths if p.suffix in TEXT_SUFFIXES and p.is_file() and p.resolve() != THIS)


@functools.cache
def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None


def _sources_lines(text: str) -> set[int]:
    """Line numbers (1-based) inside a page's ``## Sources`` section."""
    inside, out = False, set()
    for n, line in enumerate(text.splitlines(), 1):
        m = re.match(r"^(#{1,6})\s+(.*)", line)
        if m:
            inside = m.group(2).strip().lower() == "sources"
        elif inside:
            out.add(n)
    return out


_OWN_PAGE_REF = re.compile(r"docs/(?:protocols|contracts)\.md")
_RELATIVE_LINK = re.compile(r"\[[^\]]*\]\((?![a-z]+:)[^)]*\)")


def note_references(rel: str, text: str) -> list[str]:
    """Each mention of a note outside the repository in one file, as ``path:line: text``."""
    in_docs = rel.startswith("docs/")
    sources = _sources_lines(text) if in_docs else set()
    hits = []
    for n, line in enumerate(text.splitlines(), 1):
        low = line.lower()
        bad = any(p in low for p in OUTSIDE_PATHS)
        if n not in sources:
            bad = bad or any(name in low for name in NOTE_NAMES)
            # our own pages of the same name: as docs/NAME.md, or as a relative link in docs/
            rest = _OWN_PAGE_REF.sub("", line)
            if in_docs:
                rest = _RELATIVE_LINK.sub("", rest)
            bad = bad or any(name in rest for name in OWN_PAGE_NAMES)
        if bad:
            hits.append(f"{rel}:{n}: {line.strip()}")
    return hits


def anchor(heading: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def page_anchors(text: str) -> set[str]:
    """The anchors of a page's headings (outside fenced code), with GitHub's -1, -2 suffixes."""
    seen: dict[str, int] = {}
    fenced = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if m:
            a = anchor(m.group(2))
            k = seen.get(a, 0)
            seen[a] = k + 1
            if k:
                seen[f"{a}-{k}"] = 1
    return set(seen)


_DOCS_REF = re.compile(r"(?<![\w/.-])docs/([\w.-]+?\.md)(?:#([\w-]+))?")
_MD_LINK = re.compile(r"\]\(([^)\s]+?)\)")


def docs_references(rel: str, text: str) -> list[tuple[str, Path, str | None]]:
    """(where, page, anchor or None) for each reference to a docs page in one file."""
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        where = f"{rel}:{n}"
        for m in _DOCS_REF.finditer(line):
            out.append((where, DOCS / m.group(1), m.group(2)))
        if rel.endswith(".md"):
            base = (ROOT / rel).parent
            for m in _MD_LINK.finditer(line):
                target = m.group(1)
                if re.match(r"^[a-z]+:", target):
                    continue  # a URL
                page, _, frag = target.partition("#")
                if page and not page.endswith(".md"):
                    continue  # an image or another file: existence is enough for those elsewhere
                path = (base / page).resolve() if page else (ROOT / rel)
                out.append((where, path, frag or None))
    return out


def test_no_reference_to_notes_outside_the_repository() -> None:
    hits: dict[str, list[str]] = {}
    for path in _tracked_files():
        text = _read(path)
        if text is None:
            continue
        rel = path.relative_to(ROOT).as_posix()
        found = note_references(rel, text)
        if found:
            hits[rel] = found
    stale = sorted(PENDING - set(hits))
    assert not stale, f"PENDING entries without a hit any more (remove them): {stale}"
    new = [line for rel, lines in sorted(hits.items()) if rel not in PENDING for line in lines]
    assert not new, "references to notes outside the repository:\n" + "\n".join(new)


def test_every_docs_reference_names_an_existing_page_and_heading() -> None:
    anchors: dict[Path, set[str]] = {}
    broken = []
    for path in _tracked_files():
        text = _read(path)
        if text is None:
            continue
        rel = path.relative_to(ROOT).as_posix()
        for where, page, frag in docs_references(rel, text):
            if not page.is_file():
                broken.append(f"{where}: no page {page.relative_to(ROOT) if page.is_relative_to(ROOT) else page}")
                continue
            if frag is None:
                continue
            if page not in anchors:
                anchors[page] = page_anchors(page.read_text(encoding="utf-8"))
            if frag not in anchors[page]:
                broken.append(f"{where}: {page.relative_to(ROOT)} has no heading #{frag}")
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize(
    ("line", "bad"),
    [
        ("see paper-notes.md Case II", True),
        ("(protocols.md B.3)", True),
        ("exit codes (contracts.md)", True),
        ("(docs/protocols.md#px4flow-mavlink)", False),
        ("[protocols.md](protocols.md#asctec-ll)", False),
        ("from rotorpy.vehicles.hummingbird_params import quad_params", False),
        ("facts in ../shared/reference", True),
    ],
)
def test_the_checker_itself(line: str, bad: bool) -> None:
    # given one line in a code file (and the docs-page form of the relative link)
    rel = "docs/x.md" if line.startswith("[") else "flightstack/x.py"
    assert bool(note_references(rel, line)) is bad


def test_anchor_rule_matches_github() -> None:
    assert anchor("The simulated PX4 vehicle (`sim_backend/mavlink_vehicle.py`)") == (
        "the-simulated-px4-vehicle-sim_backendmavlink_vehiclepy"
    )
    assert anchor("The eq 21/28 typo") == "the-eq-2128-typo"
    assert page_anchors("# A\n```\n# not a heading\n```\n## A\n") == {"a", "a-1"}
