"""The sweep's result table: one row per point in index order, its axis values, outcome and
kept figures; written as Parquet (pyarrow) and CSV."""

from __future__ import annotations

from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from hybridtask.outputs import Output, atomic_write_bytes
from hybridtask.study.points import Point
from hybridtask.study.spec import SweepSpec

__all__ = ["build_table", "write_table"]

_FIRST = ("outcome", "failed", "error")


def build_table(spec: SweepSpec, points: list[Point], rows: dict[str, dict[str, Any]]
                ) -> pa.Table:
    """The table: point, hash, the axes, outcome, failed, error, then the figures (columns in
    order of first appearance over the points, in index order; absent: null)."""
    columns: dict[str, list[Any]] = {"point": [p.index for p in points],
                                     "hash": [p.hash for p in points]}
    for axis in spec.axes:
        columns[axis.name] = [p.values[axis.name] for p in points]
    figures: dict[str, None] = dict.fromkeys(_FIRST)
    for p in points:
        figures.update(dict.fromkeys(rows[p.hash]))
    for name in figures:
        columns[name] = [rows[p.hash].get(name) for p in points]
    table = pa.table(columns)
    units = {a.name: a.unit for a in spec.axes}
    return table.replace_schema_metadata({"hybridtask": "sweep", "sweep": spec.name,
                                          "axis_units": repr(units)})


def write_table(table: pa.Table, parquet: Output, csv: Output) -> None:
    """Write ``results.parquet`` and ``results.csv`` atomically."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    atomic_write_bytes(parquet, sink.getvalue().to_pybytes())
    sink = pa.BufferOutputStream()
    pa_csv.write_csv(table, sink)
    atomic_write_bytes(csv, sink.getvalue().to_pybytes())
