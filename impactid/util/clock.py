"""Times a user reads: on the log's own clock, or, for a clock of Unix timestamps, relative to the log's start
with the start as an ISO date ("t = 1.7e+09 s" tells nobody anything)."""

from __future__ import annotations

import datetime as _dt
from typing import Sequence

EPOCH_RANGE_S = (946_684_800.0, 4_102_444_800.0)
"""A clock whose start lies in 2000-01-01 .. 2100-01-01 (as seconds since 1970) is taken as Unix time."""


def is_epoch(start: float) -> bool:
    """Whether a clock starting at ``start`` (s) reads Unix time."""
    return EPOCH_RANGE_S[0] <= float(start) <= EPOCH_RANGE_S[1]


def iso(start: float) -> str:
    """``start`` (Unix time, s) as an ISO 8601 UTC date with milliseconds."""
    moment = _dt.datetime.fromtimestamp(float(start), tz=_dt.timezone.utc)
    return moment.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def describe_clock(t: Sequence[float]) -> str:
    """The span of a log's clock ``t`` (s), for a header line: ``t = 3017.180..3022.840 s``, or for Unix time
    ``starts 2023-11-14T22:13:20.000Z (Unix 1700000000.000 s), 5.66 s long``; milliseconds shown."""
    start, end = float(t[0]), float(t[-1])
    if is_epoch(start):
        return f"starts {iso(start)} (Unix {start:.3f} s), {end - start:.6g} s long; times below from the start"
    return f"t = {start:.3f}..{end:.3f} s"


def describe_time(t: Sequence[float], value: float) -> str:
    """An instant ``value`` of a log with clock ``t``: on the log's clock (``336.602 s``), or after the start
    for Unix time (``+1.290 s``)."""
    start = float(t[0])
    if is_epoch(start):
        return f"+{float(value) - start:.3f} s"
    return f"{float(value):.3f} s"


__all__ = ["describe_clock", "describe_time", "is_epoch", "iso"]
