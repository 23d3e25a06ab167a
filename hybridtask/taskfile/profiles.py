"""Typed profiles of a task file: waypoints, inline samples, or a CSV table
(docs/model.md#profiles)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from hybridtask.errors import Location, TaskFileError
from hybridtask.inputs import read_input
from hybridtask.taskfile.expressions import as_expr
from hybridtask.taskfile.loader import Document, FieldPath, format_path
from hybridtask.taskfile.numbers import NumberReader
from hybridtask.taskfile.spec import ProfileSpec

__all__ = ["MAX_CSV_BYTES", "build_profile", "read_csv_table"]

MAX_CSV_BYTES = 4 << 20  # about 200,000 rows; 35 bytes of memory per byte read


def build_profile(doc: Document, path: FieldPath, name: str, data: dict[str, Any],
                  number: NumberReader) -> ProfileSpec:
    """The :class:`ProfileSpec` of the (schema-valid) profile ``data`` at ``path``; its
    numbers (times, limits, samples) are read by ``number``."""
    fields = {key: doc.location((*path, key)) for key in data}
    location = doc.key_location(path)
    if "waypoints" in data:
        waypoints = tuple(
            as_expr(v, doc.location((*path, "waypoints", i)))
            for i, v in enumerate(data["waypoints"])
        )
        times = _times(doc, path, number.vector((*path, "times"), data.get("times")),
                       len(waypoints), fields)

        def limit(key: str) -> float | None:
            return None if data.get(key) is None else number((*path, key), data[key], above=0.0)

        return ProfileSpec(
            name,
            location,
            waypoints=waypoints,
            times=times,
            max_velocity=limit("max_velocity"),
            max_acceleration=limit("max_acceleration"),
            max_jerk=limit("max_jerk"),
            field_locations=fields,
        )
    if "samples" in data:
        rows = tuple((number((*path, "samples", i, 0), t), number((*path, "samples", i, 1), v))
                     for i, (t, v) in enumerate(data["samples"]))
        where = [doc.location((*path, "samples", i)) for i in range(len(rows))]
        _check_table(rows, where)
        fields.update({f"samples[{i}]": loc for i, loc in enumerate(where)})
        return ProfileSpec(name, location, samples=rows, field_locations=fields)
    csv_path, rows, where = read_csv_table(doc, (*path, "csv"), data["csv"])
    _check_table(rows, where)
    fields.update({f"samples[{i}]": loc for i, loc in enumerate(where)})
    return ProfileSpec(name, location, samples=rows, csv=csv_path, field_locations=fields)


def _times(
    doc: Document,
    path: FieldPath,
    times: tuple[float, ...] | None,
    count: int,
    fields: dict[str, Location],
) -> tuple[float, ...] | None:
    """Check ``times``: one per waypoint after the first, positive and increasing."""
    if times is None:
        return None
    p = (*path, "times")
    if len(times) != count - 1:
        raise doc.error(
            p,
            f"expected {count - 1} time{'s' if count != 2 else ''} (one per "
            f"waypoint after the first), got {len(times)}",
        )
    previous, label = 0.0, "the start (t = 0)"
    for i, value in enumerate(times):
        fields[f"times[{i}]"] = doc.location((*p, i))
        if not value > previous:
            raise doc.error(
                (*p, i), f"times must be strictly increasing: {value} is not after {label}"
            )
        previous, label = float(value), f"{value}"
    return tuple(float(t) for t in times)


def _check_table(rows: tuple[tuple[float, float], ...], where: list[Location]) -> None:
    """t strictly increasing from 0; a finite rate between consecutive samples."""
    if not rows:
        raise TaskFileError(where[0] if where else None, "the table has no samples")
    if rows[0][0] != 0.0:
        raise TaskFileError(where[0], f"the first sample must be at t = 0, got t = {rows[0][0]}")
    for i in range(1, len(rows)):
        (t0, v0), (t1, v1) = rows[i - 1], rows[i]
        if not t1 > t0:
            raise TaskFileError(
                where[i],
                f"sample times must be strictly increasing: t = {t1} is not after t = {t0}",
            )
        if not math.isfinite((v1 - v0) / (t1 - t0)):
            raise TaskFileError(
                where[i],
                f"the profile goes from {v0:g} at t = {t0:g} to {v1:g} at t = {t1:g}: its rate "
                "overflows (a profile's rate must be finite, within ±1.8e308 per second)",
            )


def read_csv_table(
    doc: Document, path: FieldPath, value: str
) -> tuple[Path, tuple[tuple[float, float], ...], list[Location]]:
    """Read a two-column CSV (t, value) named relative to the task file.

    Returns the absolute path, the rows and each row's location in the CSV file. A first
    non-numeric line is a header; blank lines and lines starting with ``#`` are skipped.
    """
    shown = str(doc.path.parent / value)
    field = format_path(path)
    raw = read_input(shown, what="CSV file", limit=MAX_CSV_BYTES, location=doc.location(path))
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise doc.error(path, f"CSV file '{shown}' is not valid UTF-8") from e
    rows: list[tuple[float, float]] = []
    where: list[Location] = []
    header_allowed = True
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != 2:
            raise TaskFileError(
                Location(shown, number, 1, field), f"expected two columns t,value, got {len(cells)}"
            )
        numbers = [_number(cell) for cell in cells]
        bad = [i for i, item in enumerate(numbers) if item is None]
        if bad and header_allowed:
            header_allowed = False
            continue
        if bad:
            cell = cells[bad[0]]
            column = (len(cells[0]) + 1 if bad[0] else 0) + len(cell) - len(cell.lstrip()) + 1
            raise TaskFileError(
                Location(shown, number, column, field),
                f"expected a finite number, got '{cell.strip()}'",
            )
        header_allowed = False
        rows.append((numbers[0], numbers[1]))  # type: ignore[arg-type]
        where.append(Location(shown, number, 1, field))
    if len(rows) < 2:
        raise doc.error(path, f"CSV file '{shown}' needs at least 2 rows t,value, got {len(rows)}")
    return Path(os.path.abspath(shown)), tuple(rows), where


def _number(cell: str) -> float | None:
    """The finite float in ``cell``, else None."""
    try:
        value = float(cell.strip())
    except ValueError:
        return None
    return value if math.isfinite(value) else None
