"""Numbers of a task file: a number, or a constant expression such as ``-pi/2``
(docs/task-format.md#numbers).

Every numeric field outside ``environment`` (robot placement, seed, limits, gains, rates,
profile limits and tables, tolerances, the parameters' values) takes a constant expression:
numbers, ``pi``, ``+ - * / ^`` and the functions of the expression language, evaluated once
when the task is read. Such a field may not name a parameter: it could not follow a parameter
that simulate's ``--set``/``--scale`` changes (the environment's expressions and the
waypoints, which are evaluated from the parameters where they are used, may).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hybridtask.errors import ExpressionError, TaskFileError, UnknownNameError
from hybridtask.taskfile.expressions import as_expr, evaluate_constant
from hybridtask.taskfile.loader import Document, FieldPath

__all__ = ["NumberReader"]


class NumberReader:
    """Reads the numeric fields of a document; ``names`` are the task's symbols so far
    (name -> what it is, for messages)."""

    def __init__(self, doc: Document, names: Mapping[str, str]) -> None:
        self.doc = doc
        self.names = names

    def __call__(self, path: FieldPath, value: Any, *, minimum: float | None = None,
                 above: float | None = None) -> float:
        """The finite value of the number or constant expression ``value`` at ``path``,
        ``>= minimum`` and ``> above`` where given (bool and null are not numbers)."""
        where = self.doc.location(path)
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise TaskFileError(where, f"expected a number or a constant expression, got "
                                f"{value!r}")
        number = self._evaluate(path, value) if isinstance(value, str) else float(value)
        low = minimum if minimum is not None else above
        if low is not None and not (number >= low if minimum is not None else number > low):
            shown = f"'{value}' = {number:g}" if isinstance(value, str) else f"{number}"
            op = ">=" if minimum is not None else ">"
            raise TaskFileError(where, f"expected a number {op} {low:g}, got {shown}")
        return number

    def _evaluate(self, path: FieldPath, text: str) -> float:
        expr = as_expr(text, self.doc.location(path))
        try:
            return evaluate_constant(expr, {})
        except UnknownNameError as e:
            what = self.names.get(e.name)
            if what is None:
                raise TaskFileError(e.location, f"expected a number or a constant expression, "
                                    f"got {text!r}: {e.reason}") from e
            raise ExpressionError(
                e.location,
                f"expected a constant expression (numbers, pi, + - * / ^ and functions), "
                f"which cannot use {what}: this field is evaluated once when the task is read, "
                "so it could not follow a parameter changed by simulate's --set/--scale; only "
                "the environment's expressions and the waypoints may use parameters",
            ) from e
        except ExpressionError as e:
            raise ExpressionError(e.location, f"expected a number or a constant expression, "
                                  f"got {text!r}: {e.reason}") from e

    def vector(self, path: FieldPath, values: Any, *, minimum: float | None = None
               ) -> tuple[float, ...] | None:
        """A list of numbers (or one number, as a 1-tuple); None stays None."""
        if values is None:
            return None
        if not isinstance(values, list):
            return (self(path, values, minimum=minimum),)
        return tuple(self((*path, i), v, minimum=minimum) for i, v in enumerate(values))
