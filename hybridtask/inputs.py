"""Every file hybridtask reads: a regular file, within a stated size, opened without blocking.

A FIFO, a device, a socket or a directory given where a file is expected is reported as
what it is, before anything reads from it: the file is opened with ``O_NONBLOCK`` (so a FIFO
with no writer cannot block the open) and checked with ``fstat`` on the open descriptor (so
the check and the read see the same file). Paths that the operating system cannot take (a
NUL byte, a lone surrogate, a symbolic-link loop, a name too long) are input errors too.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from collections.abc import Iterator
from typing import BinaryIO

from hybridtask.errors import Location, TaskFileError

__all__ = ["describe_mode", "open_input", "path_problem", "read_input", "reason_of"]

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)
_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(
    os, "O_CLOEXEC", 0)


def describe_mode(mode: int) -> str:
    """What a file of this ``st_mode`` is, as a noun phrase ("a FIFO (named pipe)")."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "a regular file" if stat.S_ISREG(mode) else "a special file"


def path_problem(path: str | os.PathLike[str]) -> str | None:
    """Why the operating system cannot take ``path`` as a file name, or None if it can."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        return "the path contains a NUL byte" if b"\0" in text else None
    if "\0" in text:
        return "the path contains a NUL byte"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return "the path is not valid text (it holds a lone surrogate character)"
    if text == "":
        return "the path is empty"
    return None


def reason_of(e: OSError) -> str:
    """A short, user-facing reason for an operating-system error."""
    if e.errno == errno.ELOOP:
        return "a loop of symbolic links"
    if e.errno == errno.ENAMETOOLONG:
        return "the file name is too long for the file system"
    return e.strerror or str(e)


@contextlib.contextmanager
def open_input(
    path: str | os.PathLike[str], *, what: str, limit: int | None,
    location: Location | None = None, error: type[TaskFileError] = TaskFileError,
) -> Iterator[BinaryIO]:
    """Open ``path`` for reading, checked to be a regular file of at most ``limit`` bytes.

    Args:
        path: the file.
        what: what the file is, for messages ("task file", "URDF file", "CSV file").
        limit: the largest size accepted [bytes]; None for no limit.
        location: where the task file names it (None: the path is the whole story).
        error: the :class:`TaskFileError` subclass to raise.

    Raises:
        TaskFileError: the path is unusable, missing, not a regular file, or too large.
    """
    shown = os.fspath(path)
    problem = path_problem(path)
    if problem is not None:
        raise error(location, f"{what} {shown!r}: {problem}")
    try:
        fd = os.open(path, _FLAGS)
    except OSError as e:
        if e.errno == errno.ENOENT:
            raise error(location, f"{what} not found: {shown}") from e
        raise error(location, f"cannot read {what} {shown}: {reason_of(e)}") from e
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise error(location, f"{what} {shown} is {describe_mode(info.st_mode)}, not a "
                        "regular file")
        if limit is not None and info.st_size > limit:
            raise error(location, f"{what} {shown} has {info.st_size:,} bytes; at most "
                        f"{limit:,} are read")
        os.set_blocking(fd, True)
        stream = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with stream:
        yield stream


def read_input(
    path: str | os.PathLike[str], *, what: str, limit: int, location: Location | None = None,
    error: type[TaskFileError] = TaskFileError,
) -> bytes:
    """The bytes of ``path``, a regular file of at most ``limit`` bytes (see :func:`open_input`)."""
    with open_input(path, what=what, limit=limit, location=location, error=error) as stream:
        try:
            data = stream.read(limit + 1)
        except OSError as e:
            raise error(location, f"cannot read {what} {os.fspath(path)}: {reason_of(e)}") from e
    if len(data) > limit:  # it grew after the check
        raise error(location, f"{what} {os.fspath(path)} has more than {limit:,} bytes")
    return data

