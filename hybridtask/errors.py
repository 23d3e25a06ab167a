"""Exceptions of hybridtask: one base error, each subclass keeps the offending name/value.

Every error a user can cause by what they wrote in a task file is a :class:`TaskFileError`,
which carries ``file:line:column`` and the field path so the CLI can point into the file.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

__all__ = [
    "ExpressionError",
    "HybridTaskError",
    "Location",
    "NonFiniteError",
    "NumericalError",
    "RobotModelError",
    "SingularEnvironmentError",
    "TaskFileError",
    "UnknownNameError",
]


@dataclass(frozen=True)
class Location:
    """Where something stands in a task file: ``file:line:column`` (1-based) and field path."""

    file: str
    line: int
    column: int
    path: str = ""

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"

    def shifted(self, columns: int) -> Location:
        """The same place, ``columns`` characters further right (inside a scalar)."""
        return Location(self.file, self.line, self.column + columns, self.path)


class HybridTaskError(Exception):
    """Base class of every error raised by hybridtask."""


class TaskFileError(HybridTaskError):
    """The task file (or a file it names) is invalid: exit code 2.

    Attributes:
        location: file, line, column and field path of the offending node.
        reason: what is wrong and what was expected.
    """

    def __init__(self, location: Location | None, reason: str) -> None:
        self.location = location
        self.reason = reason
        super().__init__(self.__str__())

    def __str__(self) -> str:
        if self.location is None:
            return self.reason
        where = str(self.location)
        field = f" {self.location.path}:" if self.location.path else ""
        return f"{where}:{field} {self.reason}"


class ExpressionError(TaskFileError):
    """An expression is not in the task language (bad syntax, forbidden construct)."""


class NonFiniteError(TaskFileError):
    """An expression of the environment (or a derivative of it) is NaN or inf at a state.

    Attributes:
        s: the environment coordinates where it happened.
        sdot: their rates.
    """

    def __init__(
        self, location: Location | None, reason: str, s: tuple[float, ...],
        sdot: tuple[float, ...],
    ) -> None:
        self.s = s
        self.sdot = sdot
        super().__init__(location, reason)


class UnknownNameError(TaskFileError):
    """A name (parameter, coordinate, frame, check, ...) that is not defined.

    Attributes:
        name: the unknown name.
        available: the names that would have been valid.
    """

    def __init__(
        self, location: Location | None, kind: str, name: str, available: Iterable[str]
    ) -> None:
        self.kind = kind
        self.name = name
        self.available = tuple(sorted(available))
        listing = ", ".join(self.available) if self.available else "(none)"
        super().__init__(location, f"unknown {kind} '{name}'. Available {kind}s: {listing}")


class RobotModelError(TaskFileError):
    """The robot description cannot be loaded or used (URDF, frame, joint count, IK)."""


class NumericalError(HybridTaskError):
    """A numerical backend (CasADi, OSQP, ruckig, Pinocchio) failed on the task's data."""

    def __init__(self, what: str, detail: str) -> None:
        self.what = what
        self.detail = detail
        super().__init__(f"{what}: {detail}")


class SingularEnvironmentError(NumericalError):
    """(14b) cannot be solved for the mix of motion- and force-driven coordinates.

    Attributes:
        time: the task time where it happened [s] (None if unknown).
    """

    def __init__(self, detail: str, time: float | None = None) -> None:
        self.time = time
        where = "" if time is None else f" at t = {time:.4g} s"
        super().__init__("environment dynamics (14b)", f"{detail}{where}")
