"""Validation of a task document against ``task.schema.json``, with messages for people."""

from __future__ import annotations

import difflib
import json
from collections.abc import Iterable
from functools import cache
from importlib import resources
from typing import Any

import jsonschema
from jsonschema.exceptions import ValidationError

from hybridtask.errors import Location, TaskFileError
from hybridtask.taskfile.expressions import non_ascii_problem
from hybridtask.taskfile.loader import Document, FieldPath

__all__ = ["SCHEMA_RESOURCE", "load_schema", "validate_schema"]

SCHEMA_RESOURCE = "task.schema.json"

_TYPE_NAMES = {
    "number": "a number",
    "integer": "an integer",
    "string": "a string",
    "object": "a mapping",
    "array": "a list",
    "boolean": "true or false",
    "null": "nothing",
}
_OWN_LEVEL = {"type", "required", "const", "enum"}
_IDENTIFIER = "^[A-Za-z_][A-Za-z0-9_]*$"  # the schema's pattern of every name


@cache
def load_schema(resource: str = SCHEMA_RESOURCE) -> dict[str, Any]:
    """A JSON Schema shipped as package data (``hybridtask/data``): the task file's by
    default."""
    try:
        text = resources.files("hybridtask").joinpath("data", resource).read_text("utf-8")
        schema: dict[str, Any] = json.loads(text)
    except (OSError, ValueError) as e:  # a broken installation, not the user's fault
        raise RuntimeError(f"cannot load the task-file schema: {e}") from e
    return schema


@cache
def _validator(resource: str) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(load_schema(resource))


def _describe(value: Any) -> str:
    """A short description of a YAML value for messages."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _expected_types(types: str | list[str]) -> str:
    if isinstance(types, str):
        types = [types]
    if sorted(types) == ["number", "string"]:
        return "a number or an expression (a string)"
    return " or ".join(_TYPE_NAMES.get(t, t) for t in types)


def _resolve(schema: dict[str, Any]) -> dict[str, Any]:
    """Follow local ``$ref``s (``#/$defs/...``) of the task schema."""
    while "$ref" in schema:
        node: Any = load_schema()
        for part in str(schema["$ref"]).removeprefix("#/").split("/"):
            node = node[part]
        schema = node
    return schema


def _branches(error: ValidationError) -> dict[int, list[ValidationError]]:
    """The sub-errors of a oneOf/anyOf error, grouped by branch index."""
    out: dict[int, list[ValidationError]] = {}
    for sub in error.context or ():
        out.setdefault(int(sub.relative_schema_path[0]), []).append(sub)
    return out


def _leaves(error: ValidationError) -> Iterable[tuple[ValidationError, str | None]]:
    """Resolve combinators into the errors of the branch the value was meant for.

    Yields (error, message) pairs; ``message`` is set when no single branch fits.
    """
    if error.validator not in ("oneOf", "anyOf") or not error.context:
        yield error, None
        return
    branches = _branches(error)
    alternatives: Any = error.validator_value
    instance: Any = error.instance
    options = [_resolve(option) for option in alternatives]
    keys = [option.get("required", [None])[0] for option in options]
    if isinstance(instance, dict) and all(keys):
        present = [key for key in keys if key in instance]
        if len(present) == 1:
            for sub in branches.get(keys.index(present[0]), []):
                yield from _leaves(sub)
            return
        names = ", ".join(f"'{key}'" for key in keys)
        got = " and ".join(f"'{key}'" for key in present) or "none of them"
        yield error, f"expected exactly one of the fields {names}; got {got}"
        return
    fitting = [
        subs
        for subs in branches.values()
        if not any(not sub.relative_path and sub.validator in _OWN_LEVEL for sub in subs)
    ]
    if len(fitting) == 1:
        for sub in fitting[0]:
            yield from _leaves(sub)
        return
    types: list[Any] = [
        sub.validator_value
        for subs in branches.values()
        for sub in subs
        if sub.validator == "type" and not sub.relative_path
    ]
    flat = list(
        dict.fromkeys(t for item in types for t in ([item] if isinstance(item, str) else item))
    )
    expected = _expected_types(flat) if flat else "a value matching one of the allowed forms"
    yield error, f"expected {expected}, got {_describe(instance)}"


def _name_reason(name: str) -> str:
    """Why ``name`` is not a valid name of the task (the names the schema restricts)."""
    problem = non_ascii_problem(name)
    if problem is not None:
        return f"invalid name '{name}': {problem[1]}"
    return (
        f"invalid name '{name}': expected an identifier "
        "(letters, digits and _, not starting with a digit)"
    )


def _name_column(name: object) -> int:
    """Offset of the character of a name to point at: its first non-ASCII one, else 0."""
    problem = non_ascii_problem(name) if isinstance(name, str) else None
    return 0 if problem is None else problem[0]


def _message(error: ValidationError, doc: Document) -> tuple[FieldPath, str, bool]:
    """(field path, message, whether to point at the key) for one leaf error."""
    path: FieldPath = tuple(error.absolute_path)
    kind = error.validator
    value: Any = error.validator_value
    instance: Any = error.instance
    schema: Any = error.schema
    if "propertyNames" in error.absolute_schema_path:
        return (*path, instance), _name_reason(str(instance)), True
    if kind == "additionalProperties":
        allowed = list(schema.get("properties", {}))
        extra = [key for key in instance if key not in allowed]
        key = min(extra, key=lambda k: doc.key_location((*path, k)).line) if extra else "?"
        hint = difflib.get_close_matches(str(key), allowed, n=1)
        reason = f"unknown field '{key}'."
        if hint:
            reason += f" Did you mean '{hint[0]}'?"
        reason += " Allowed fields: " + ", ".join(allowed)
        return (*path, key), reason, True
    if kind == "required":
        missing = [name for name in value if name not in instance]
        return path, f"missing required field '{missing[0] if missing else value[0]}'", True
    if kind == "type":
        return path, f"expected {_expected_types(value)}, got {_describe(instance)}", False
    if kind in ("minItems", "maxItems"):
        low, high = schema.get("minItems"), schema.get("maxItems")
        if low is not None and low == high:
            expected = f"{low} item" + ("s" if low != 1 else "")
        elif kind == "minItems":
            expected = f"at least {value} item" + ("s" if value != 1 else "")
        else:
            expected = f"at most {value} item" + ("s" if value != 1 else "")
        return path, f"expected {expected}, got {len(instance)}", False
    if kind in ("minProperties", "maxProperties"):
        fields = ", ".join(schema.get("properties", {}))
        low, high = schema.get("minProperties"), schema.get("maxProperties")
        count = "exactly one" if low == high == 1 else f"{low or 0} to {high or 'any'}"
        got = ", ".join(instance) or "none"
        return path, f"expected {count} of the fields {fields}; got {got}", False
    if kind == "enum":
        options = ", ".join(str(option) for option in value)
        return path, f"expected one of {options}; got {_describe(instance)}", False
    if kind == "const":
        return path, f"expected {value!r}, got {_describe(instance)}", False
    if kind == "pattern" and value == _IDENTIFIER:
        return path, _name_reason(str(instance)), False
    if kind == "pattern":
        return path, f"expected text matching {value}, got {_describe(instance)}", False
    if kind == "minLength":
        return path, "expected a non-empty string", False
    bounds = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}
    if kind in bounds:
        return path, f"expected a number {bounds[kind]} {value}, got {_describe(instance)}", False
    return path, error.message, False


def validate_schema(doc: Document, resource: str = SCHEMA_RESOURCE, what: str = "task"
                    ) -> None:
    """Check ``doc`` against the task schema (or another, ``resource``, of ``what`` files);
    raise at the deepest offending node."""
    if not isinstance(doc.data, dict):
        raise TaskFileError(
            doc.location(()),
            f"expected a mapping of {what} fields at the top level, got {_describe(doc.data)}",
        )
    candidates: list[tuple[tuple[int, int, int], Location, str]] = []
    for error in _validator(resource).iter_errors(doc.data):
        for leaf, override in list(_leaves(error)) or [(error, None)]:
            path, reason, key = _message(leaf, doc)
            if override is not None:
                path, reason, key = tuple(leaf.absolute_path), override, False
            where = doc.key_location(path) if key else doc.location(path)
            if leaf.validator == "pattern" and leaf.validator_value == _IDENTIFIER:
                where = where.shifted(_name_column(leaf.instance))
            candidates.append(((-len(path), where.line, where.column), where, reason))
    if candidates:
        _, where, reason = min(candidates, key=lambda item: item[0])
        raise TaskFileError(where, reason)
