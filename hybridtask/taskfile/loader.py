"""Hardened YAML loading with a (line, column) mark for every node (docs/task-format.md).

PyYAML's pure-Python safe loader, restricted: duplicate keys are errors, scalars resolve
like YAML 1.2's core schema (``1e-3`` is a float, only ``true``/``false`` are booleans),
explicit tags are rejected, and size, alias count, expansion and nesting are bounded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from yaml.events import AliasEvent, MappingStartEvent, ScalarEvent, SequenceStartEvent
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from hybridtask.errors import Location, TaskFileError
from hybridtask.inputs import read_input

__all__ = [
    "MAX_ALIASES",
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "Document",
    "FieldPath",
    "Mark",
    "format_path",
    "load_document",
    "load_text",
]

MAX_FILE_BYTES = 1 << 20
MAX_ALIASES = 100
MAX_NODES = 100_000
MAX_DEPTH = 64

FieldPath = tuple[str | int, ...]

_STR = "tag:yaml.org,2002:str"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_BOOL = "tag:yaml.org,2002:bool"
_NULL = "tag:yaml.org,2002:null"
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class Mark(NamedTuple):
    """A 1-based (line, column) position in the file."""

    line: int
    column: int


def format_path(path: FieldPath) -> str:
    """Format a field path: ``("a", "b", 1)`` -> ``a.b[1]``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _IDENT.match(part):
            out += f".{part}" if out else part
        else:
            out += f"[{part!r}]"
    return out


@dataclass(frozen=True)
class Document:
    """Plain data of a YAML file plus the marks of its nodes, keyed by field path."""

    data: Any
    path: Path
    text: str
    marks: Mapping[FieldPath, Mark] = field(repr=False)
    key_marks: Mapping[FieldPath, Mark] = field(repr=False)

    @property
    def file(self) -> str:
        """The file name as given by the caller."""
        return str(self.path)

    def location(self, path: FieldPath = ()) -> Location:
        """Location of the value at ``path`` (or of its nearest ancestor that has a mark)."""
        probe = tuple(path)
        while probe and probe not in self.marks:
            probe = probe[:-1]
        line, column = self.marks.get(probe, Mark(1, 1))
        return Location(self.file, line, column, format_path(tuple(path)))

    def key_location(self, path: FieldPath) -> Location:
        """Location of the mapping key that names ``path`` (else of its value)."""
        mark = self.key_marks.get(tuple(path))
        if mark is None:
            return self.location(path)
        return Location(self.file, mark.line, mark.column, format_path(tuple(path)))

    def error(self, path: FieldPath, reason: str, *, key: bool = False) -> TaskFileError:
        """A :class:`TaskFileError` pointing at ``path`` (its key if ``key``)."""
        where = self.key_location(path) if key else self.location(path)
        return TaskFileError(where, reason)


def _add_resolvers(cls: type[yaml.SafeLoader]) -> None:
    """Implicit scalar resolution of YAML 1.2's core schema (no .inf/.nan, no octal 1.1)."""
    cls.yaml_implicit_resolvers = {}
    cls.add_implicit_resolver(_BOOL, re.compile(r"^(?:true|false)$"), list("tf"))
    cls.add_implicit_resolver(_NULL, re.compile(r"^(?:~|null|)$"), ["~", "n", ""])
    cls.add_implicit_resolver(_INT, re.compile(r"^[-+]?[0-9]+$"), list("-+0123456789"))
    cls.add_implicit_resolver(
        _FLOAT,
        re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$"),
        list("-+.0123456789"),
    )


class _Loader(yaml.SafeLoader):
    """SafeLoader that counts aliases, bounds nesting and rejects explicit tags."""

    def __init__(self, text: str, file: str) -> None:
        super().__init__(text)
        self.file = file
        self.alias_count = 0
        self.depth = 0

    def _fail(self, mark: Any, reason: str) -> TaskFileError:
        return TaskFileError(Location(self.file, mark.line + 1, mark.column + 1), reason)

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            self.alias_count += 1
            if self.alias_count > MAX_ALIASES:
                raise self._fail(event.start_mark, f"more than {MAX_ALIASES} aliases")
        elif (
            isinstance(event, ScalarEvent | SequenceStartEvent | MappingStartEvent)
            and event.tag is not None
        ):
            shown = event.tag.replace("tag:yaml.org,2002:", "!!")
            raise self._fail(event.start_mark, f"YAML tags are not allowed (found '{shown}')")
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self._fail(event.start_mark, f"nesting deeper than {MAX_DEPTH} levels")
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


_add_resolvers(_Loader)


class _Builder:
    """Turns a composed node graph into plain data, recording marks by field path."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.marks: dict[FieldPath, Mark] = {}
        self.key_marks: dict[FieldPath, Mark] = {}
        self.count = 0

    def _fail(self, node: Node, reason: str, path: FieldPath) -> TaskFileError:
        mark = node.start_mark
        return TaskFileError(
            Location(self.file, mark.line + 1, mark.column + 1, format_path(path)), reason
        )

    def build(self, node: Node, path: FieldPath) -> Any:
        self.count += 1
        if self.count > MAX_NODES:
            raise self._fail(node, f"document expands to more than {MAX_NODES} nodes", path)
        if len(path) > MAX_DEPTH:
            raise self._fail(node, f"nesting deeper than {MAX_DEPTH} levels", path)
        self.marks[path] = _mark(node)
        if isinstance(node, ScalarNode):
            value = _scalar(node)
            if isinstance(value, int | float) and not _finite(value):
                shown = node.value if len(node.value) < 40 else node.value[:37] + "..."
                raise self._fail(node, f"number {shown} is out of range", path)
            return value
        if isinstance(node, SequenceNode):
            return [self.build(item, (*path, i)) for i, item in enumerate(node.value)]
        if isinstance(node, MappingNode):
            return self._mapping(node, path)
        raise self._fail(node, f"unsupported YAML node {type(node).__name__}", path)

    def _mapping(self, node: MappingNode, path: FieldPath) -> dict[str, Any]:
        out: dict[str, Any] = {}
        seen: dict[str, Node] = {}
        for key_node, value_node in node.value:
            key = _scalar(key_node) if isinstance(key_node, ScalarNode) else key_node
            if not isinstance(key, str):
                shown = repr(key) if isinstance(key_node, ScalarNode) else "a collection"
                raise self._fail(key_node, f"mapping keys must be strings, got {shown}", path)
            if key in seen:
                first = seen[key].start_mark.line + 1
                here = key_node.start_mark.line + 1
                raise self._fail(
                    key_node,
                    f"duplicate key '{key}' (first on line {first}, again on line {here})",
                    (*path, key),
                )
            seen[key] = key_node
            self.key_marks[(*path, key)] = _mark(key_node)
            out[key] = self.build(value_node, (*path, key))
        return out


def _finite(value: float) -> bool:
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _mark(node: Node) -> Mark:
    """1-based mark of a node; for a quoted scalar, of the first character inside quotes."""
    quoted = isinstance(node, ScalarNode) and node.style in ("'", '"')
    return Mark(node.start_mark.line + 1, node.start_mark.column + 1 + int(quoted))


def _scalar(node: ScalarNode) -> Any:
    """Construct a scalar from the tag the resolver gave it."""
    value: str = node.value
    if node.tag == _INT:
        return int(value, 10) if len(value) < 310 else math.inf
    if node.tag == _FLOAT:
        return float(value)
    if node.tag == _BOOL:
        return value == "true"
    if node.tag == _NULL:
        return None
    return value


def _yaml_location(error: yaml.YAMLError, file: str, text: str) -> Location:
    """Where a PyYAML error happened (problem mark, else context mark, else reader offset)."""
    mark = getattr(error, "problem_mark", None) or getattr(error, "context_mark", None)
    if mark is not None:
        return Location(file, mark.line + 1, mark.column + 1)
    position = getattr(error, "position", None)
    if isinstance(position, int):
        before = text[:position]
        return Location(file, before.count("\n") + 1, position - (before.rfind("\n") + 1) + 1)
    return Location(file, 1, 1)


def _yaml_reason(error: yaml.YAMLError) -> str:
    if isinstance(error, yaml.reader.ReaderError):
        character = error.character
        code = ord(character) if isinstance(character, str) else character
        return f"invalid YAML: unacceptable character #x{code:04x}: {error.reason}"
    problem = getattr(error, "problem", None)
    if not problem:
        return f"invalid YAML: {error}"
    context, context_mark = getattr(error, "context", None), getattr(error, "context_mark", None)
    if context and problem.startswith("but "):
        return f"invalid YAML: {context} {problem}"
    reason = f"invalid YAML: {problem}"
    if context and context_mark is not None:
        reason += f" ({context}, started on line {context_mark.line + 1})"
    return reason


def load_text(text: str, path: str | Path = "<string>") -> Document:
    """Parse YAML ``text`` (as if read from ``path``) into a :class:`Document`."""
    file = str(path)
    if len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        raise TaskFileError(None, f"{file}: file is larger than {MAX_FILE_BYTES} bytes")
    loader: _Loader | None = None
    try:
        loader = _Loader(text, file)
        root = loader.get_single_node()
    except yaml.YAMLError as e:
        raise TaskFileError(_yaml_location(e, file, text), _yaml_reason(e)) from e
    except RecursionError as e:
        raise TaskFileError(Location(file, 1, 1), "YAML nested too deeply") from e
    finally:
        if loader is not None:
            loader.dispose()
    builder = _Builder(file)
    data = None if root is None else builder.build(root, ())
    marks = builder.marks
    marks.setdefault((), Mark(1, 1))
    return Document(data, Path(path), text, marks, builder.key_marks)


def load_document(path: str | Path) -> Document:
    """Read and parse the YAML file at ``path`` (bounded size, UTF-8)."""
    file = str(path)
    raw = read_input(path, what="task file", limit=MAX_FILE_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        before = raw[: e.start]
        line = before.count(b"\n") + 1
        column = len(before) - (before.rfind(b"\n") + 1) + 1
        raise TaskFileError(Location(file, line, column), "file is not valid UTF-8") from e
    return load_text(text, path)
