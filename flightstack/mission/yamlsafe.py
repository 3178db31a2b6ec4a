"""Safe, strict YAML reading with file:line:key errors.

A mission file is plain data. This module reads it without ever building a Python object from
a tag, with bounds on everything an attacker (or an accident) could make large:

- file size, checked on the bytes before parsing (``MAX_FILE_BYTES``);
- the number of nodes (values, lists, mappings) in the document (``MAX_NODES``), counted on
  the parser's event stream before any node object is built (libyaml's C parser when PyYAML
  has it: a 1 MiB file of tiny mappings is refused in a fraction of a second), and again while
  composing;
- alias uses (``MAX_ALIAS_USES``) and the size the document expands to when aliases are
  followed (``MAX_EXPANDED_NODES``), which together stop "billion laughs" alias bombs;
- integers: at most ``MAX_INT_DIGITS`` digits (no mission number needs more; Python refuses
  to convert more than 4300 and a float overflows above 309);
- nesting depth (``MAX_DEPTH``) and recursive aliases;
- tags: only the core YAML scalars, sequences and mappings; ``!!python/object``, ``!!binary``,
  timestamps, sets and custom ``!tags`` are errors.

Parsing uses a :class:`yaml.SafeLoader` subclass only to compose the node graph (which keeps
each node's line); values are then read through :class:`Value`, a typed accessor that knows
the dotted key path of every node, so every error reads ``FILE:LINE: KEY: problem`` on one
line (the format of :class:`~flightstack.core.errors.ConfigError`). Duplicate keys, which
PyYAML would silently overwrite, are errors too.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

import yaml

from flightstack.core.errors import ConfigError

MAX_FILE_BYTES = 1 << 20  # 1 MiB: a mission is a few kilobytes
MAX_ALIAS_USES = 100  # anchors are handy for repeated segments; a hundred uses is plenty
MAX_EXPANDED_NODES = 100_000  # nodes visited with aliases followed
MAX_NODES = MAX_EXPANDED_NODES  # nodes in the document itself (aliases not followed)
MAX_INT_DIGITS = 30  # the largest integer a mission holds is a seed below 2**63 (19 digits)
MAX_DEPTH = 64

_CORE = "tag:yaml.org,2002:"
TAG_STR = _CORE + "str"
TAG_INT = _CORE + "int"
TAG_FLOAT = _CORE + "float"
TAG_BOOL = _CORE + "bool"
TAG_NULL = _CORE + "null"
TAG_SEQ = _CORE + "seq"
TAG_MAP = _CORE + "map"
ALLOWED_TAGS = frozenset({TAG_STR, TAG_INT, TAG_FLOAT, TAG_BOOL, TAG_NULL, TAG_SEQ, TAG_MAP})

_WS = re.compile(r"\s+")


def one_line(text: str) -> str:
    """Collapse whitespace (PyYAML's messages span lines) so an error stays on one line."""
    return _WS.sub(" ", text).strip()


def _short_tag(tag: str) -> str:
    return "!!" + tag[len(_CORE) :] if tag.startswith(_CORE) else tag


class _LimitExceeded(Exception):
    def __init__(self, mark: Any, problem: str) -> None:
        super().__init__(problem)
        self.mark = mark
        self.problem = problem


def _too_many_nodes() -> str:
    return (
        f"the document has more than {MAX_NODES} nodes (values, lists and mappings); "
        "a mission has a few thousand at most"
    )


class MissionLoader(yaml.SafeLoader):
    """SafeLoader that counts nodes and alias uses while composing (nodes keep their start
    marks)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.alias_uses = 0
        self.nodes = 0

    def compose_node(self, parent: Any, index: Any) -> Any:  # PyYAML hook
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise _LimitExceeded(self.peek_event().start_mark, _too_many_nodes())
        if self.check_event(yaml.AliasEvent):
            self.alias_uses += 1
            if self.alias_uses > MAX_ALIAS_USES:
                mark = self.peek_event().start_mark
                raise _LimitExceeded(mark, f"more than {MAX_ALIAS_USES} alias uses (alias bomb?)")
        return super().compose_node(parent, index)


_NODE_EVENTS = (yaml.ScalarEvent, yaml.SequenceStartEvent, yaml.MappingStartEvent, yaml.AliasEvent)
_END_EVENTS = (yaml.SequenceEndEvent, yaml.MappingEndEvent)


def _count_nodes(name: str, text: str) -> None:
    """Refuse a document with more than ``MAX_NODES`` nodes before any node is built.

    Reads only the event stream of libyaml's C parser (about 20x faster than PyYAML's own
    scanner, and it builds no node objects), keeping the key path of the current node so the
    error names where the document grew too large. Without libyaml this does nothing and the
    count in :meth:`MissionLoader.compose_node` applies. A syntax error stops the count
    quietly: the Python parser reports it in its own words.
    """
    if not getattr(yaml, "__with_libyaml__", False):
        return
    from yaml._yaml import CParser  # the C parser's event stream (yaml.cyaml re-exports it)

    parser = CParser(text)
    # one frame per open collection: [path, is_mapping, next index or "expecting a key", key]
    stack: list[list[Any]] = []
    count = 0
    try:
        while True:
            event = parser.get_event()
            if event is None or isinstance(event, yaml.StreamEndEvent):
                return
            if isinstance(event, _END_EVENTS):
                stack.pop()
                continue
            if not isinstance(event, _NODE_EVENTS):
                continue
            path = ""
            if stack:
                frame = stack[-1]
                if not frame[1]:
                    path = f"{frame[0]}[{frame[2]}]"
                    frame[2] += 1
                elif frame[2]:  # a key: errors name the mapping, as _check_graph does
                    path = frame[0]
                    frame[2] = False
                    frame[3] = event.value if isinstance(event, yaml.ScalarEvent) else "?"
                else:
                    path = f"{frame[0]}.{frame[3]}" if frame[0] else str(frame[3])
                    frame[2] = True
            count += 1
            if count > MAX_NODES:
                mark = event.start_mark
                line = mark.line + 1 if mark is not None else 1
                raise error_at(name, line, path or "document", _too_many_nodes())
            if isinstance(event, yaml.SequenceStartEvent):
                stack.append([path, False, 0, None])
            elif isinstance(event, yaml.MappingStartEvent):
                stack.append([path, True, True, None])
    except yaml.YAMLError:
        return
    finally:
        parser.dispose()


class Source:
    """One file being read: its display name and the loader that parsed it (for scalars)."""

    __slots__ = ("name", "loader")

    def __init__(self, name: str, loader: MissionLoader) -> None:
        self.name = name
        self.loader = loader


def error_at(file: str, line: int, key: str, problem: str) -> ConfigError:
    """The one-line ``FILE:LINE: KEY: problem`` error."""
    return ConfigError(one_line(problem), where=f"{file}:{line}: {key}")


def read_document(path: str | Path) -> Value:
    """Read, bound and parse a YAML file into the root :class:`Value`.

    Parameters
    ----------
    path : str | Path
        the mission file

    Raises
    ------
    ConfigError
        unreadable, too large, empty, not UTF-8, a syntax error, an alias bomb, a recursive
        alias, too deep, or a tag other than the core YAML ones; the message names file, line
        and key (``yaml`` for syntax, ``file`` for the file as a whole)
    """
    name = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise error_at(name, 1, "file", f"cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise error_at(name, 1, "file", f"file is larger than {MAX_FILE_BYTES} bytes (1 MiB); not a mission")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error_at(name, line, "file", f"not UTF-8 text ({exc.reason})") from None
    _count_nodes(name, text)
    loader: MissionLoader | None = None
    try:
        try:
            loader = MissionLoader(text)  # the reader refuses control characters right here
            root = loader.get_single_node()
        except _LimitExceeded as exc:
            raise error_at(name, exc.mark.line + 1, "yaml", exc.problem) from None
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            line = mark.line + 1 if mark is not None else 1
            col = f" (column {mark.column + 1})" if mark is not None else ""
            problem = exc.problem or exc.context or "syntax error"
            ctx = ""
            if exc.context and exc.problem:
                cm = exc.context_mark
                starts = cm.line + 1 if cm is not None else line
                started = f" that starts on line {starts}" if starts != line else ""
                ctx = f", {exc.context}{started}"
            raise error_at(name, line, "yaml", f"syntax error: {problem}{col}{ctx}") from None
        except yaml.reader.ReaderError as exc:
            line = text[: exc.position].count("\n") + 1
            raise error_at(
                name, line, "yaml", f"character {exc.character!r} is not allowed in YAML"
            ) from None
        except yaml.YAMLError as exc:
            raise error_at(name, 1, "yaml", f"syntax error: {exc}") from None
        except RecursionError:
            raise error_at(
                name, 1, "yaml", f"nested deeper than the parser allows (limit {MAX_DEPTH})"
            ) from None
    finally:
        if loader is not None:
            loader.dispose()
    if root is None or loader is None:
        raise error_at(name, 1, "file", "empty file: no mission in it")
    src = Source(name, loader)
    _check_graph(src, root)
    return Value(src, root, "")


def _check_graph(src: Source, root: yaml.Node) -> None:
    """Walk the composed graph with aliases followed: tags, expansion, depth, cycles."""
    visited = 0
    on_path: set[int] = set()

    def walk(node: yaml.Node, path: str, depth: int) -> None:
        nonlocal visited
        visited += 1
        line = node.start_mark.line + 1
        key = path or "document"
        if visited > MAX_EXPANDED_NODES:
            raise error_at(
                src.name,
                line,
                key,
                f"document expands to more than {MAX_EXPANDED_NODES} nodes through aliases (alias bomb?)",
            )
        if depth > MAX_DEPTH:
            raise error_at(src.name, line, key, f"nested deeper than {MAX_DEPTH} levels")
        if node.tag not in ALLOWED_TAGS:
            tag = _short_tag(node.tag)
            if "python/" in node.tag:
                raise error_at(
                    src.name, line, key, f"object tag '{tag}' is not allowed: a mission file is plain data"
                )
            raise error_at(src.name, line, key, f"tag '{tag}' is not allowed (only plain YAML values)")
        if isinstance(node, yaml.ScalarNode):
            return
        ident = id(node)
        if ident in on_path:
            raise error_at(src.name, line, key, "recursive alias (a node contains itself)")
        on_path.add(ident)
        if isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                walk(item, f"{path}[{i}]", depth + 1)
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                walk(k, path, depth + 1)
                kname = k.value if isinstance(k, yaml.ScalarNode) else "?"
                walk(v, f"{path}.{kname}" if path else str(kname), depth + 1)
        on_path.discard(ident)

    walk(root, "", 0)


_KIND_NAMES = {
    TAG_STR: "a string",
    TAG_INT: "an integer",
    TAG_FLOAT: "a number",
    TAG_BOOL: "a boolean",
    TAG_NULL: "nothing (null)",
    TAG_SEQ: "a list",
    TAG_MAP: "a mapping",
}


class Value:
    """A YAML node with its dotted key path: typed reads that raise file:line:key errors."""

    __slots__ = ("src", "node", "path")

    def __init__(self, src: Source, node: yaml.Node, path: str) -> None:
        self.src = src
        self.node = node
        self.path = path

    # ------------------------------------------------------------------ where / errors
    @property
    def line(self) -> int:
        """1-based line of the node in the file."""
        return int(self.node.start_mark.line) + 1

    @property
    def where(self) -> str:
        """``FILE:LINE: KEY`` for this node."""
        return f"{self.src.name}:{self.line}: {self.path or 'document'}"

    def error(self, problem: str) -> ConfigError:
        """An error about this node's value (to be raised by the caller)."""
        return error_at(self.src.name, self.line, self.path or "document", problem)

    def describe(self) -> str:
        """What the node holds, for 'expected X, got Y' messages."""
        if isinstance(self.node, yaml.ScalarNode) and self.node.tag != TAG_NULL:
            text = str(self.node.value)
            shown = text if len(text) <= 40 else text[:37] + "..."
            return f"{_KIND_NAMES.get(self.node.tag, 'a value')} ({shown!r})"
        return _KIND_NAMES.get(self.node.tag, "a value")

    # ------------------------------------------------------------------ kinds
    @property
    def is_null(self) -> bool:
        return self.node.tag == TAG_NULL

    @property
    def is_mapping(self) -> bool:
        return isinstance(self.node, yaml.MappingNode)

    @property
    def is_sequence(self) -> bool:
        return isinstance(self.node, yaml.SequenceNode)

    @property
    def is_scalar(self) -> bool:
        return isinstance(self.node, yaml.ScalarNode) and not self.is_null

    def mapping(self, allowed: Collection[str] | None, what: str = "") -> Mapping:
        """Read a mapping whose keys must all be in ``allowed`` (None: any key; with
        did-you-mean hints)."""
        if not self.is_mapping:
            raise self.error(f"expected a mapping{' of ' + what if what else ''}, got {self.describe()}")
        m = Mapping(self)
        for key_node, val_node in self.node.value:
            kline = key_node.start_mark.line + 1
            if not (isinstance(key_node, yaml.ScalarNode) and key_node.tag == TAG_STR):
                shown = str(key_node.value)[:40] if isinstance(key_node, yaml.ScalarNode) else "?"
                raise error_at(
                    self.src.name,
                    kline,
                    self.path or "document",
                    f"key {shown!r} must be a plain name (a string)",
                )
            key = str(key_node.value)
            child_path = f"{self.path}.{key}" if self.path else key
            if key in m.values:
                first = m.values[key].line
                raise error_at(
                    self.src.name, kline, child_path, f"duplicate key (first given on line {first})"
                )
            if allowed is not None and key not in allowed:
                hint = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
                tip = f"; did you mean '{hint[0]}'?" if hint else f"; allowed: {', '.join(sorted(allowed))}"
                raise error_at(self.src.name, kline, child_path, f"unknown key{tip}")
            m.values[key] = Value(self.src, val_node, child_path)
        return m

    def sequence(self, *, min_len: int = 0, max_len: int | None = None) -> list[Value]:
        """Read a list of values, with a bound on its length."""
        if not self.is_sequence:
            raise self.error(f"expected a list, got {self.describe()}")
        items = [Value(self.src, n, f"{self.path}[{i}]") for i, n in enumerate(self.node.value)]
        if len(items) < min_len:
            raise self.error(f"needs at least {min_len} item{'s' if min_len != 1 else ''}, got {len(items)}")
        if max_len is not None and len(items) > max_len:
            raise self.error(f"at most {max_len} items, got {len(items)}")
        return items

    # ------------------------------------------------------------------ scalars
    def string(
        self,
        choices: Collection[str] | None = None,
        *,
        pattern: re.Pattern[str] | None = None,
        max_len: int = 200,
    ) -> str:
        """Read a string (optionally one of ``choices`` or matching ``pattern``)."""
        if not (isinstance(self.node, yaml.ScalarNode) and self.node.tag == TAG_STR):
            raise self.error(f"expected a string, got {self.describe()}")
        text = str(self.node.value)
        if len(text) > max_len:
            raise self.error(f"longer than {max_len} characters")
        if choices is not None and text not in choices:
            hint = difflib.get_close_matches(text, list(choices), n=1, cutoff=0.6)
            tip = f" (did you mean '{hint[0]}'?)" if hint else ""
            raise self.error(f"{text!r} is not one of {', '.join(choices)}{tip}")
        if pattern is not None and not pattern.fullmatch(text):
            raise self.error(f"{text!r} is not a valid name (letters, digits, '_', '-', '.')")
        return text

    def boolean(self) -> bool:
        """Read true/false."""
        if not (isinstance(self.node, yaml.ScalarNode) and self.node.tag == TAG_BOOL):
            raise self.error(f"expected true or false, got {self.describe()}")
        return bool(self.src.loader.construct_yaml_bool(self.node))

    def _int(
        self, lo: float | None, hi: float | None, unit: str, lo_open: bool = False, hi_open: bool = False
    ) -> int:
        """The value of an integer node, refusing one too long to be any mission number.

        Python will not convert more than 4300 digits and no float holds more than 309, so
        the length is checked on the text first (``MAX_INT_DIGITS``), naming the bounds.
        """
        node = self.node
        assert isinstance(node, yaml.ScalarNode)
        text = str(node.value)
        digits = sum(c.isdigit() or c in "abcdefABCDEF" for c in text)
        if digits > MAX_INT_DIGITS:
            negative = text.lstrip().startswith("-")
            bound = lo if negative else hi
            u = f" {unit}" if unit else ""
            op = (">" if lo_open else ">=") if negative else ("<" if hi_open else "<=")
            need = f"; must be {op} {bound:g}{u}" if bound is not None else ""
            raise self.error(
                f"a {digits}-digit integer is out of range (at most {MAX_INT_DIGITS} digits){need}"
            )
        try:
            return int(self.src.loader.construct_yaml_int(node))
        except (ValueError, OverflowError) as exc:  # e.g. a sexagesimal 1:2:3:... too large
            raise self.error(f"not a usable integer ({one_line(str(exc))[:80]})") from None

    def integer(self, *, lo: int | None = None, hi: int | None = None) -> int:
        """Read an integer within ``[lo, hi]``."""
        if not (isinstance(self.node, yaml.ScalarNode) and self.node.tag == TAG_INT):
            raise self.error(f"expected an integer, got {self.describe()}")
        v = self._int(lo, hi, "")
        if lo is not None and v < lo:
            raise self.error(f"must be >= {lo} (got {v})")
        if hi is not None and v > hi:
            raise self.error(f"must be <= {hi} (got {v})")
        return v

    def number(
        self,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        unit: str = "",
    ) -> float:
        """Read a finite number within the bounds (``lo_open``: strictly above ``lo``).

        Plain (unquoted) text that Python reads as a float, such as ``1e-3`` (which YAML 1.1
        leaves a string), is accepted; ``.nan``/``.inf`` and their spellings are refused.
        """
        node = self.node
        if not isinstance(node, yaml.ScalarNode) or node.tag in (TAG_BOOL, TAG_NULL):
            raise self.error(f"expected a number, got {self.describe()}")
        v: float
        if node.tag == TAG_INT:
            v = float(self._int(lo, hi, unit, lo_open, hi_open))
        elif node.tag == TAG_FLOAT:
            v = float(self.src.loader.construct_yaml_float(node))
        elif node.tag == TAG_STR and node.style is None:
            try:
                v = float(str(node.value))
            except ValueError:
                raise self.error(f"expected a number, got {self.describe()}") from None
        else:
            raise self.error(f"expected a number, got {self.describe()}")
        u = f" {unit}" if unit else ""
        if not math.isfinite(v):
            shown = str(node.value) if len(str(node.value)) <= 40 else str(node.value)[:37] + "..."
            raise self.error(f"must be a finite number, got {shown}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.error(f"must be {'>' if lo_open else '>='} {lo:g}{u} (got {v:g})")
        if hi is not None and (v >= hi if hi_open else v > hi):
            raise self.error(f"must be {'<' if hi_open else '<='} {hi:g}{u} (got {v:g})")
        return v

    def number_list(self, n: int, **bounds: Any) -> tuple[float, ...]:
        """Read a list of exactly ``n`` numbers, each within ``bounds`` (see :meth:`number`)."""
        items = self.sequence(min_len=n, max_len=n)
        return tuple(item.number(**bounds) for item in items)


class Mapping:
    """The checked keys of a YAML mapping (values keep their paths and lines)."""

    __slots__ = ("owner", "values")

    def __init__(self, owner: Value) -> None:
        self.owner = owner
        self.values: dict[str, Value] = {}

    def __contains__(self, key: str) -> bool:
        return key in self.values

    def __iter__(self) -> Iterator[str]:
        return iter(self.values)

    def get(self, key: str) -> Value | None:
        """The value for ``key``, or None when absent."""
        return self.values.get(key)

    def require(self, key: str, hint: str = "") -> Value:
        """The value for ``key``; a missing key is an error on the mapping's line."""
        v = self.values.get(key)
        if v is None:
            o = self.owner
            path = f"{o.path}.{key}" if o.path else key
            raise error_at(o.src.name, o.line, path, f"missing{': ' + hint if hint else ''}")
        return v

    def exclusive(self, *keys: str, required: bool = False) -> str | None:
        """At most one (exactly one if ``required``) of ``keys`` is given; returns which."""
        given = [k for k in keys if k in self.values]
        if len(given) > 1:
            v = self.values[given[1]]
            raise v.error(f"give only one of {', '.join(keys)}")
        if not given:
            if required:
                o = self.owner
                raise error_at(o.src.name, o.line, o.path or "document", f"needs one of {', '.join(keys)}")
            return None
        return given[0]


def key_lines(root: Value) -> tuple[tuple[str, int], ...]:
    """Every key path in the document with its line (``segments[2].circle.diameter_m`` -> 14).

    The graph was bounded by :func:`read_document`, so this walk is too.
    """
    out: list[tuple[str, int]] = []

    def walk(node: yaml.Node, path: str, depth: int) -> None:
        if depth > MAX_DEPTH or len(out) > MAX_EXPANDED_NODES:
            return
        if isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                p = f"{path}[{i}]"
                out.append((p, item.start_mark.line + 1))
                walk(item, p, depth + 1)
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode):
                    p = f"{path}.{k.value}" if path else str(k.value)
                    out.append((p, k.start_mark.line + 1))
                    walk(v, p, depth + 1)

    walk(root.node, root.path, 0)
    return tuple(out)
