"""The log time of t = 0 (``--start-time``): 0 by default, so that a log's bytes depend on
its input alone; an ISO 8601 time or ``now`` puts Foxglove's timeline at that date."""

from __future__ import annotations

import time
from datetime import UTC, datetime

from hybridtask.errors import TaskFileError

__all__ = ["start_time_ns"]

_NS = 1_000_000_000
_LATEST = 1 << 62  # ns: year 2116; the log's own times [ns] must fit above it in int64


def start_time_ns(value: str | int | None, option: str = "--start-time") -> int:
    """The log time of t = 0 [ns since the Unix epoch] of ``value``: ``None`` (0), ns, ``now``
    (the wall clock: the only non-deterministic choice) or an ISO 8601 time (without an offset,
    UTC), e.g. ``2024-05-01T12:00:00Z``; anything else is a :class:`TaskFileError` (exit 2)."""
    if value is None:
        return 0
    if isinstance(value, int) and not isinstance(value, bool):
        ns = value
    elif isinstance(value, str) and value.strip().lower() == "now":
        return time.time_ns()
    elif isinstance(value, str):
        try:
            when = datetime.fromisoformat(value.strip())
        except ValueError:
            raise TaskFileError(None, f"{option} {value!r}: expected an ISO 8601 time such as "
                                "2024-05-01T12:00:00Z, or now") from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=UTC)
        delta = when - datetime(1970, 1, 1, tzinfo=UTC)
        ns = (delta.days * 86_400 + delta.seconds) * _NS + delta.microseconds * 1000
    else:
        raise TaskFileError(None, f"{option}: expected an ISO 8601 time, now or ns, got "
                            f"{value!r}")
    if not 0 <= ns < _LATEST:
        raise TaskFileError(None, f"{option} {value!r}: expected a time from 1970 to 2116")
    return ns
