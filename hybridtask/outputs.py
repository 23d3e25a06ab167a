"""Where hybridtask writes: complete or absent, and never over a file that is not its own.

An output is written to a temporary file beside its target and renamed onto it, so a crash,
Ctrl-C or SIGTERM leaves the old file or none. Before anything is written, and again right
before the rename, the target is checked:

- it may replace only a **regular file**: never a directory, FIFO, socket or device;
- never one of the run's **inputs** (the task file, its URDF, its CSV profiles, a torques
  log), compared by device and inode, so another spelling of the same path or a link to it
  is caught too;
- never a file that hybridtask **did not write** (the generator mark of its MCAP header,
  summary, report page or plot), unless ``force`` is given;
- ``/dev/null`` (or a link to it) as an output means "write nothing".

Every refusal is a :class:`TaskFileError` (exit 2) naming the file and the reason.
"""

from __future__ import annotations

import contextlib
import glob
import io
import os
import re
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from hybridtask.errors import TaskFileError
from hybridtask.inputs import describe_mode, open_input, path_problem, reason_of

__all__ = [
    "GENERATOR",
    "Output",
    "atomic_write_bytes",
    "file_mode",
    "fsync_dir",
    "interrupt",
    "is_devnull",
    "make_folder",
    "plan_output",
    "raise_if_interrupted",
    "remove_output",
    "signals_deferred",
    "temporaries_of",
    "temporary_beside",
    "written_by_hybridtask",
]

GENERATOR = "hybridtask"  # the mark every file hybridtask writes starts with
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_HEAD_BYTES = 4096  # how much of an existing file is read to find its generator mark
_TEMP_STEM = 64  # characters of the target's name kept in its temporary file's name


@dataclass(frozen=True)
class Output:
    """A checked output path and what it must not replace.

    Attributes:
        path: the file to write.
        inputs: (device, inode) of every input of the run.
        force: replace an existing regular file that hybridtask did not write.
        what: what the output is, for messages ("MCAP log", "report page").
    """

    path: Path
    inputs: frozenset[tuple[int, int]]
    force: bool = False
    what: str = "output"

    def check(self) -> None:
        """Raise :class:`TaskFileError` if writing :attr:`path` would destroy something."""
        path = self.path
        try:
            info = os.stat(path)
        except FileNotFoundError:
            return
        except OSError as e:
            raise TaskFileError(None, f"cannot write the {self.what} {path}: {reason_of(e)}"
                                ) from e
        if not stat.S_ISREG(info.st_mode):
            raise TaskFileError(None, f"the {self.what} {path} is {describe_mode(info.st_mode)}"
                                "; an output replaces only a regular file")
        if (info.st_dev, info.st_ino) in self.inputs:
            raise TaskFileError(None, f"the {self.what} {path} is an input of this run; "
                                "choose another output name")
        if not self.force and not written_by_hybridtask(path):
            raise TaskFileError(None, f"the {self.what} {path} exists and was not written by "
                                "hybridtask; give --force to replace it, or another name")


def _identity(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return None
    return info.st_dev, info.st_ino


def is_devnull(path: Path) -> bool:
    """``path`` is the null device (``/dev/null`` or a link to it)."""
    null = _identity(os.devnull)
    return null is not None and _identity(path) == null


def plan_output(path: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str]], *,
                force: bool = False, what: str = "output") -> Output | None:
    """The checked :class:`Output` for ``path``; None for ``/dev/null`` (write nothing).

    Raises:
        TaskFileError: the path is unusable or writing it would destroy a file.
    """
    problem = path_problem(path)
    if problem is not None:
        raise TaskFileError(None, f"{what} {os.fspath(path)!r}: {problem}")
    target = Path(path)
    if is_devnull(target):
        return None
    if target.name in ("", ".", ".."):
        raise TaskFileError(None, f"the {what} {target} names a folder, not a file")
    ids = frozenset(i for i in map(_identity, inputs) if i is not None)
    out = Output(target, ids, force, what)
    out.check()
    _check_name_length(target, what)
    return out


def _check_name_length(path: Path, what: str) -> None:
    folder = path.absolute().parent
    while not folder.is_dir() and folder != folder.parent:
        folder = folder.parent
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(path.name)) > limit:
        raise TaskFileError(None, f"the {what} name {path.name[:40]}… has "
                            f"{len(os.fsencode(path.name))} bytes; the file system takes at "
                            f"most {limit}")


def make_folder(folder: Path, what: str) -> None:
    """Create ``folder`` and its missing parents (like ``mkdir -p``)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise TaskFileError(None, f"cannot create the folder {folder} of the {what}: "
                            f"{reason_of(e)}") from e
    if not folder.is_dir():
        raise TaskFileError(None, f"the folder {folder} of the {what} is not a folder")


# signals_deferred blocks open; interrupts held back; interrupts received
_held = {"depth": 0, "pending": 0, "received": 0}


def interrupt() -> None:
    """Raise KeyboardInterrupt now, or when the outermost :func:`signals_deferred` block
    ends if one is open (the handler of SIGINT, SIGTERM and SIGHUP calls this)."""
    _held["received"] += 1
    if _held["depth"]:
        _held["pending"] += 1
        return
    raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if :func:`interrupt` was called: the loops call this once a
    block, in case a library swallowed the first one (CasADi checks for signals and turns the
    handler's exception into its own error, which it may ignore)."""
    if _held["received"]:
        raise KeyboardInterrupt


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP held back until the block ends: a temporary file and what
    removes it come into being together, so an interrupt can never fall between the two.

    The signals are blocked in this thread (pthread_sigmask), and an interrupt delivered
    through another thread while the block runs (Python runs its handler in the main thread
    at the next bytecode, perhaps inside a callback from the Foxglove SDK) is raised when the
    block ends (:func:`interrupt`)."""
    if (not hasattr(signal, "pthread_sigmask")
            or threading.current_thread() is not threading.main_thread()):
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM,
                                                     signal.SIGHUP})
    _held["depth"] += 1
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)
        _held["depth"] -= 1
        if not _held["depth"] and _held["pending"]:
            _held["pending"] = 0
            raise KeyboardInterrupt


def temporary_beside(path: Path) -> tuple[int, str]:
    """A new temporary file beside ``path``: ``(fd, name)``, the name short enough for any
    file system whatever the length of ``path``'s."""
    try:
        return tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:_TEMP_STEM]}.",
                                suffix=".tmp")
    except OSError as e:
        raise TaskFileError(None, f"cannot write {path}: {reason_of(e)}") from e


def temporaries_of(path: Path) -> list[Path]:
    """The temporary files :func:`temporary_beside` made for ``path`` that are still there
    (a process killed while it wrote ``path`` leaves one)."""
    return sorted(path.parent.glob(f".{glob.escape(path.name[:_TEMP_STEM])}.*.tmp"))


def file_mode() -> int:
    """Mode of a new file under the current umask (temporary files are created 0600)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def fsync_dir(folder: Path) -> None:
    """Flush a folder's entry table, so a rename in it survives a crash (POSIX)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_bytes(output: Output, data: bytes) -> None:
    """Write ``data`` to ``output`` atomically (a crash leaves the old file or none)."""
    path = output.path
    with signals_deferred():
        fd, tmp = temporary_beside(path)
        _write_and_replace(output, fd, tmp, data)
    fsync_dir(path.parent)


def remove_output(output: Output) -> None:
    """Remove ``output``'s file if it exists, checked as a replacement is (:meth:`Output.check`):
    an output of an earlier run that this run does not write (a report's figure with
    nothing to show) must not be left looking current."""
    output.check()
    try:
        output.path.unlink(missing_ok=True)
    except OSError as e:
        raise TaskFileError(None, f"cannot remove the stale {output.what} {output.path}: "
                            f"{reason_of(e)}") from e
    fsync_dir(output.path.parent)


def _write_and_replace(output: Output, fd: int, tmp: str, data: bytes) -> None:
    path = output.path
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, file_mode())
        output.check()
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise TaskFileError(None, f"cannot write the {output.what} {path}: {reason_of(e)}"
                            ) from e
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def written_by_hybridtask(path: Path) -> bool:
    """True iff ``path`` starts with hybridtask's generator mark (MCAP header library, PNG
    software, HTML generator, JSON summary), read from its first bytes only."""
    try:
        with open_input(path, what="file", limit=None) as f:
            head = f.read(_HEAD_BYTES)
    except (TaskFileError, OSError):  # missing, unreadable or not a regular file: not ours
        return False
    if head.startswith(_MCAP_MAGIC):
        return any(mark.startswith(GENERATOR) for mark in _mcap_marks(head))
    if head.startswith(b"\x89PNG"):
        return b"Software\x00" + GENERATOR.encode() in head
    if head.startswith(b"PK\x03\x04"):  # an npz export: its first member names hybridtask
        return head[30:43] == b"generator.npy" and f"{GENERATOR} export".encode("utf-32-le") in head
    if head.startswith(b"PAR1"):  # a Parquet export: the generator is in the footer
        return _parquet_generator(path) == GENERATOR
    return bool(re.match(rb'\s*(\{\s*"hybridtask"\s*:|# generated by hybridtask |'
                         rb'<!DOCTYPE html>\s*<html[^>]*>\s*<head>'
                         rb'\s*<meta name="generator" content="hybridtask)', head))


def _parquet_generator(path: Path) -> str | None:
    """The ``generator`` of a Parquet file's key-value metadata (None: none, or unreadable)."""
    import pyarrow.parquet as pq

    try:
        metadata = pq.read_metadata(path).metadata or {}
    except Exception:  # truncated, corrupt or not Parquet: not ours
        return None
    value = metadata.get(b"generator")
    return value.decode("utf-8", "replace") if value is not None else None


def _mcap_marks(head: bytes) -> tuple[str, ...]:
    """The ``profile`` and ``library`` of an MCAP header in ``head`` (none if there is none;
    the log writer's library is the Foxglove SDK's, its profile is hybridtask's mark)."""
    from mcap.records import Header
    from mcap.stream_reader import StreamReader

    try:
        record = next(iter(StreamReader(io.BytesIO(head), skip_magic=False).records))
    except Exception:  # truncated, corrupt or not an MCAP header: not ours
        return ()
    return (record.profile, record.library) if isinstance(record, Header) else ()

