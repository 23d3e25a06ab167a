"""Running a sweep: the points' task files, the pending points on a process pool (or a Dask
cluster), each result appended to ``points.jsonl`` as it finishes (resumable), then the table
and the report.

A point is keyed by a hash of its full input (its task file, what runs, the figures kept, the
contents of its URDF and CSV files): a rerun skips the points already in ``points.jsonl``. The
table is sorted by point index and holds no timings, so the same sweep gives the same table
whatever the number of workers.

Interrupted (Ctrl-C, SIGTERM), the pending points are cancelled and the workers ended at once;
every finished point stays in ``points.jsonl`` and no table or report is left (a rerun
resumes).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hybridtask.errors import TaskFileError
from hybridtask.inputs import reason_of
from hybridtask.outputs import (
    Output,
    atomic_write_bytes,
    make_folder,
    plan_output,
    raise_if_interrupted,
    remove_output,
    temporaries_of,
    written_by_hybridtask,
)
from hybridtask.study.points import Point, sweep_points
from hybridtask.study.spec import SweepSpec, load_sweep
from hybridtask.study.worker import OUTCOMES, PointJob, run_point

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = ["OUTPUT_FILES", "SweepResult", "run_sweep"]

Progress = Callable[[int, int], None]
Record = Callable[[PointJob, dict[str, Any]], None]
#: what a sweep writes in its folder (and points/<hash>.yaml, logs/<hash>.mcap)
OUTPUT_FILES = ("points.jsonl", "results.parquet", "results.csv", "report.html", "sweep.json")
_HEADER = "hybridtask sweep points"


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: its spec, points, table and where it was written."""

    spec: SweepSpec
    points: list[Point]
    table: pa.Table
    folder: Path
    ran: int  # points run now (the others were in points.jsonl already)

    def counts(self) -> dict[str, int]:
        """Points by outcome, every outcome named (in the order of ``OUTCOMES``)."""
        outcomes = self.table.column("outcome").to_pylist()
        return {name: outcomes.count(name) for name in OUTCOMES}


class _Folder:
    """The sweep's folder: a file in it may be replaced if hybridtask wrote it (its mark, or
    listed in ``sweep.json``), never an input, anything with ``force``."""

    def __init__(self, folder: Path, inputs: tuple[Path, ...], force: bool) -> None:
        if folder.exists() and not folder.is_dir():
            raise TaskFileError(None, f"the sweep folder {folder} exists and is not a folder")
        self.folder, self.inputs, self.force = folder, inputs, force
        manifest = folder / "sweep.json"
        self.ours: set[str] = set()
        if written_by_hybridtask(manifest):
            try:
                self.ours = set(json.loads(manifest.read_text("utf-8")).get("files", []))
            except (OSError, ValueError):
                self.ours = set()

    def output(self, name: str, what: str) -> Output:
        path = self.folder / name
        ours = name in self.ours or name.split("/")[0] in ("points", "logs")
        out = plan_output(path, self.inputs, force=self.force or ours, what=what)
        if out is None:
            raise TaskFileError(None, f"the sweep's {what} cannot be {path}")
        return out


def _done(path: Path, wanted: dict[str, Point]) -> dict[str, dict[str, Any]]:
    """The rows in ``points.jsonl`` of the points wanted (a line cut short by a kill is
    skipped: its point runs again)."""
    rows: dict[str, dict[str, Any]] = {}
    try:
        lines = path.read_text("utf-8").splitlines()
    except FileNotFoundError:
        return rows
    for line in lines[1:]:
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict) and entry.get("hash") in wanted:
            rows[entry["hash"]] = entry["row"]
    return rows


class _Journal:
    """``points.jsonl``: one JSON line per finished point, each appended in one write."""

    def __init__(self, output: Output, name: str) -> None:
        output.check()
        path = output.path
        size = path.stat().st_size if path.exists() else 0
        cut = size > 0 and not path.read_bytes().endswith(b"\n")  # a line cut by a kill
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        if cut:
            os.write(self.fd, b"\n")
        if size == 0:
            self._write({"hybridtask": _HEADER, "sweep": name})

    def _write(self, entry: dict[str, Any]) -> None:
        data = (json.dumps(entry, allow_nan=True) + "\n").encode()
        if os.write(self.fd, data) != len(data):
            raise OSError("short write to points.jsonl")

    def add(self, point: Point, row: dict[str, Any]) -> None:
        self._write({"index": point.index, "hash": point.hash, "row": row})

    def close(self) -> None:
        os.fsync(self.fd)
        os.close(self.fd)


def _row(future: Any) -> dict[str, Any]:
    """A finished future's row; a worker that died makes the point an error, not the sweep."""
    try:
        return future.result()  # type: ignore[no-any-return]
    except Exception as e:
        return {"outcome": "error", "failed": "", "error": f"{type(e).__name__}: {e}"}


def _ignore_interrupts() -> None:
    """A pool worker's start: Ctrl-C, which the terminal sends to every process of the
    command, is the sweep's to handle (it ends its workers), not the point's."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _local(jobs: list[PointJob], workers: int, record: Record) -> None:
    """Run the jobs, each row recorded as it finishes: in this process (one worker) or on a
    process pool. Interrupted, the pool's pending points are cancelled and its workers ended
    at once; every row already finished is recorded first."""
    if workers <= 1:
        for job in jobs:
            raise_if_interrupted()
            row = run_point(job)
            raise_if_interrupted()  # a library may have made the interrupt the point's error
            record(job, row)
        return
    context = multiprocessing.get_context("forkserver")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                               initializer=_ignore_interrupts)
    futures = {pool.submit(run_point, job): job for job in jobs}
    recorded: set[Future[dict[str, Any]]] = set()
    try:
        for future in as_completed(futures):
            record(futures[future], _row(future))
            recorded.add(future)
    except BaseException as e:
        processes = list((pool._processes or {}).values())  # no public handle before 3.14
        pool.shutdown(wait=False, cancel_futures=True)
        if isinstance(e, KeyboardInterrupt):
            for future, job in futures.items():
                if (future not in recorded and future.done() and not future.cancelled()
                        and future.exception() is None):
                    record(job, future.result())
        for process in processes:
            process.terminate()
        for process in processes:
            process.join()
        for job in jobs:  # the logs the ended workers were writing
            if job.log is not None:
                for tmp in temporaries_of(Path(job.log)):
                    tmp.unlink(missing_ok=True)
        raise
    pool.shutdown(wait=True)


def _dask(jobs: list[PointJob], address: str, record: Record) -> None:
    """Run the jobs on the Dask distributed cluster at ``address``, each row recorded as it
    finishes; interrupted, the finished rows are recorded and the other futures cancelled."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as e:
        raise TaskFileError(None, '--scheduler needs Dask: pip install "hybridtask[cluster]"'
                            ) from e
    with Client(address) as client:
        futures = client.map(run_point, jobs, pure=False)
        job_of = {f.key: job for f, job in zip(futures, jobs, strict=True)}
        recorded: set[str] = set()
        try:
            for future in dask_completed(futures):
                record(job_of[future.key], _row(future))
                recorded.add(future.key)
        except BaseException as e:
            client.cancel([f for f in futures if f.status != "finished"])
            if isinstance(e, KeyboardInterrupt):
                for future in futures:
                    if future.key not in recorded and future.status == "finished":
                        record(job_of[future.key], future.result())
            raise


def _write_points(folder: _Folder, points: Iterable[Point]) -> None:
    make_folder(folder.folder / "points", "sweep's points")
    for point in points:
        name = f"points/{point.hash}.yaml"
        path = folder.folder / name
        data = point.text.encode()
        try:
            if path.read_bytes() == data:
                continue
        except OSError:
            pass
        atomic_write_bytes(folder.output(name, "point task file"), data)


def run_sweep(sweep: str | Path | SweepSpec, output: str | Path, *, jobs: int | None = None,
              scheduler: str | None = None, force: bool = False, keep_logs: bool = False,
              report: bool = True, progress: Progress | None = None) -> SweepResult:
    """Run the sweep file ``sweep`` into the folder ``output``; see the module docstring.

    ``jobs``: local worker processes (default: every core; 1 runs in this process);
    ``scheduler``: the address of a Dask scheduler to run on instead; ``keep_logs``: write
    each point's MCAP log to ``logs/<hash>.mcap``; ``progress(done, total)`` as points finish.
    """
    from hybridtask.study.table import build_table, write_table

    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(Path(sweep))
    points = sweep_points(spec)
    folder_path = Path(output)
    inputs = (spec.path, spec.task)
    folder = _Folder(folder_path, inputs, force)
    files = {name: folder.output(name, "sweep output") for name in OUTPUT_FILES}
    make_folder(folder_path, "sweep")
    _write_points(folder, points)
    if keep_logs:
        make_folder(folder_path / "logs", "sweep's logs")
    by_hash = {p.hash: p for p in points}
    rows = _done(files["points.jsonl"].path, by_hash)
    pending = [p for p in points if p.hash not in rows]
    todo = [PointJob(p.index, p.hash, str((folder_path / "points" / f"{p.hash}.yaml")
                                          .resolve()), spec.run, spec.controller, spec.keep,
                     str((folder_path / "logs" / f"{p.hash}.mcap").resolve()) if keep_logs
                     else None) for p in pending]
    total, done = len(points), len(points) - len(pending)
    if progress is not None:
        progress(done, total)
    if pending:  # a table or report of an earlier run would pose as this one's until it ends
        for name in ("results.parquet", "results.csv", "report.html"):
            remove_output(files[name])
    journal = _Journal(files["points.jsonl"], spec.name)

    def record(job: PointJob, row: dict[str, Any]) -> None:
        nonlocal done
        journal.add(by_hash[job.hash], row)
        rows[job.hash] = row
        done += 1
        if progress is not None:
            progress(done, total)

    try:
        if scheduler is not None:
            _dask(todo, scheduler, record)
        else:
            _local(todo, jobs if jobs is not None else (os.cpu_count() or 1), record)
    except OSError as e:
        raise TaskFileError(None, f"cannot append to {files['points.jsonl'].path}: "
                            f"{reason_of(e)}") from e
    finally:
        journal.close()
    table = build_table(spec, points, rows)
    write_table(table, files["results.parquet"], files["results.csv"])
    result = SweepResult(spec, points, table, folder_path, len(pending))
    if report:
        from hybridtask.study.report import sweep_report

        atomic_write_bytes(files["report.html"], sweep_report(result).encode())
    manifest = {"hybridtask": "sweep", "sweep": spec.name, "points": len(points),
                "files": [*OUTPUT_FILES, "points", "logs"]}
    atomic_write_bytes(files["sweep.json"], (json.dumps(manifest, indent=2) + "\n").encode())
    return result
