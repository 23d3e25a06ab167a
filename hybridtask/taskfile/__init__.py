"""Task files: hardened YAML loading, schema validation, expressions, typed Task
(docs/task-format.md)."""

from hybridtask.taskfile.expressions import evaluate_constant, parse_expression
from hybridtask.taskfile.loader import load_document
from hybridtask.taskfile.parse import load_task
from hybridtask.taskfile.schema import validate_schema

__all__ = [
    "evaluate_constant",
    "load_document",
    "load_task",
    "parse_expression",
    "validate_schema",
]
