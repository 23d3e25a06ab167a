"""Hardened YAML loading: resolution, rejections, bounds and marks."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hybridtask.errors import TaskFileError
from hybridtask.taskfile import loader
from hybridtask.taskfile.loader import (
    MAX_FILE_BYTES,
    Document,
    format_path,
    load_document,
    load_text,
)

LOCATION = re.compile(r"^t\.yaml:\d+:\d+: ")


def fail(text: str) -> TaskFileError:
    with pytest.raises(TaskFileError) as info:
        load_text(text, "t.yaml")
    assert LOCATION.match(str(info.value)), str(info.value)
    return info.value


def test_duplicate_key_reports_both_lines() -> None:
    error = fail("a: 1\nb:\n  c: 2\n  d: 3\n  c: 4\n")
    assert error.location is not None
    assert (error.location.line, error.location.column) == (5, 3)
    assert error.location.path == "b.c"
    assert "duplicate key 'c'" in error.reason
    assert "line 3" in error.reason and "line 5" in error.reason
    assert str(error).startswith("t.yaml:5:3: b.c: ")


def test_duplicate_key_in_flow_mapping() -> None:
    error = fail("x: {a: 1, a: 2}\n")
    assert "duplicate key 'a'" in error.reason


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1e-3", 1e-3),
        ("1E+5", 1e5),
        (".5", 0.5),
        ("-2.", -2.0),
        ("+1.5e3", 1500.0),
        ("6.2832", 6.2832),
        ("0.0", 0.0),
        ("-0.25", -0.25),
    ],
)
def test_floats_resolve_as_float(text: str, value: float) -> None:
    data = load_text(f"a: {text}\n").data["a"]
    assert isinstance(data, float)
    assert data == value


@pytest.mark.parametrize(("text", "value"), [("1", 1), ("-7", -7), ("010", 10), ("+3", 3)])
def test_integers(text: str, value: int) -> None:
    data = load_text(f"a: {text}\n").data["a"]
    assert type(data) is int and data == value


@pytest.mark.parametrize(
    "text",
    [
        "yes",
        "no",
        "on",
        "off",
        "y",
        "n",
        "True",
        "FALSE",
        "1_000",
        "1:30",
        "0x1F",
        ".inf",
        ".nan",
        "2001-12-14",
        "=",
        "<<",
    ],
)
def test_yaml11_specials_stay_strings(text: str) -> None:
    assert load_text(f"a: {text}\n").data["a"] == text


def test_booleans_and_nulls() -> None:
    data = load_text("a: true\nb: false\nc: null\nd: ~\ne:\n").data
    assert data == {"a": True, "b": False, "c": None, "d": None, "e": None}


def test_quoted_numbers_stay_strings() -> None:
    assert load_text("a: '1e-3'\nb: \"true\"\n").data == {"a": "1e-3", "b": "true"}


@pytest.mark.parametrize(
    "text",
    [
        "a: !!python/object/apply:os.system ['echo hi']\n",
        "a: !foo x\n",
        "a: !!str 1\n",
        "a: !!map {b: 1}\n",
        "a: !!seq [1]\n",
        "a: ! x\n",
        "!!python/name:os.system\n",
        "%TAG !e! tag:example.com,2000:\n---\na: !e!x 1\n",
    ],
)
def test_tags_rejected(text: str) -> None:
    assert "tags are not allowed" in fail(text).reason


def test_billion_laughs_rejected_with_bounded_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """9^9 expansions are refused after at most MAX_NODES + 1 nodes are built."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for level in "bcdefghi":
        previous = chr(ord(level) - 1)
        lines.append(f"{level}: &{level} [" + ",".join([f"*{previous}"] * 9) + "]")
    built = []
    build = loader._Builder.build

    def counted(self: loader._Builder, node: object, path: tuple) -> object:
        built.append(1)
        return build(self, node, path)  # type: ignore[arg-type]

    monkeypatch.setattr(loader._Builder, "build", counted)
    error = fail("\n".join(lines) + "\n")
    assert "more than 100000 nodes" in error.reason
    assert len(built) == loader.MAX_NODES + 1


def test_alias_count_bounded() -> None:
    text = "a: &x 1\nb: [" + ", ".join(["*x"] * 101) + "]\n"
    assert "more than 100 aliases" in fail(text).reason
    ok = load_text("a: &x 1\nb: [" + ", ".join(["*x"] * 10) + "]\n")
    assert ok.data["b"] == [1] * 10


def test_recursive_alias_rejected() -> None:
    assert "nesting deeper than 64" in fail("a: &a [*a]\n").reason


def test_depth_bounded() -> None:
    assert "nesting deeper than 64" in fail("a: " + "[" * 70 + "]" * 70 + "\n").reason
    assert load_text("a: " + "[" * 60 + "]" * 60 + "\n").data is not None


def test_file_size_bounded(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("a: '" + "x" * MAX_FILE_BYTES + "'\n")
    with pytest.raises(TaskFileError, match="at most 1,048,576 are read"):
        load_document(big)


def test_non_string_keys_rejected() -> None:
    assert "keys must be strings" in fail("1: a\n").reason
    assert "keys must be strings" in fail("true: a\n").reason
    assert "keys must be strings" in fail("? [a]\n: b\n").reason


def test_out_of_range_numbers_rejected() -> None:
    assert "out of range" in fail("a: 1e999\n").reason
    assert "out of range" in fail("a: " + "9" * 400 + "\n").reason


def test_syntax_error_has_problem_mark() -> None:
    error = fail("a: 1\nb: [1, 2\n")
    assert error.location is not None and error.location.line == 3
    error = fail("a: b: c\n")
    assert error.location is not None
    assert (error.location.line, error.location.column) == (1, 5)
    assert "invalid YAML" in error.reason


def test_single_document_only() -> None:
    assert "single document" in fail("a: 1\n---\nb: 2\n").reason


def test_control_character_rejected() -> None:
    error = fail("a: x\nb: \x07\n")
    assert error.location is not None and error.location.line == 2


def test_missing_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(TaskFileError) as info:
        load_document(missing)
    assert str(missing) in str(info.value)
    assert "task file not found" in str(info.value)


def test_invalid_utf8(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"a: 1\nb: \xff\n")
    with pytest.raises(TaskFileError, match=r"bad\.yaml:2:4: .*UTF-8"):
        load_document(bad)


def test_marks_are_one_based_and_inside_quotes() -> None:
    doc = load_text(
        "environment:\n  pose:\n    position: [\"0\", y, 'z + 1']\n  k: {a: 1}\n", "t.yaml"
    )
    assert isinstance(doc, Document)
    loc = doc.location(("environment", "pose", "position", 0))
    assert (loc.file, loc.line, loc.column) == ("t.yaml", 3, 17)
    assert loc.path == "environment.pose.position[0]"
    assert doc.location(("environment", "pose", "position", 1)).column == 21
    assert doc.location(("environment", "pose", "position", 2)).column == 25
    assert doc.key_location(("environment", "k")).column == 3
    assert doc.location(("environment", "k", "a")).column == 10


def test_location_falls_back_to_nearest_ancestor() -> None:
    doc = load_text("a:\n  b: [1, 2]\n", "t.yaml")
    loc = doc.location(("a", "b", 5, "c"))
    assert (loc.line, loc.column) == (2, 6)
    assert loc.path == "a.b[5].c"
    assert doc.location(()).line == 1


def test_format_path() -> None:
    assert format_path(("environment", "pose", "position", 1)) == "environment.pose.position[1]"
    assert format_path(()) == ""
    assert format_path(("a", "not ident")) == "a['not ident']"
    assert format_path((0, "x")) == "[0].x"


def test_load_document_reads_file(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("\ufeffa: [1, 2.5]\n", encoding="utf-8")
    doc = load_document(path)
    assert doc.data == {"a": [1, 2.5]}
    assert doc.path == path
    assert doc.location(("a", 1)).file == str(path)


def test_empty_document() -> None:
    assert load_text("# nothing\n").data is None
