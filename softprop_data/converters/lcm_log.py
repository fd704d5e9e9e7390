"""An LCM event log read event by event in Python, every header field checked.

The lcm package's C reader (``lcm.EventLog``) prints to stderr on a damaged header, skips
silently to the next sync word, and crashes the process on a data length near 2^31. The format
is simple enough to read here: each event is a 28-byte big-endian header (sync word
``0xEDA1DA01``, event number int64, time in microseconds int64, channel length int32, data
length int32), then the channel name and the data. Damage is reported where it starts, and
reading goes on at the next sync word, as the C reader does.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

__all__ = ["MAX_CHANNEL_BYTES", "MAX_EVENT_BYTES", "Damage", "LogEvent", "read_log"]

SYNC = b"\xed\xa1\xda\x01"
_HEADER = struct.Struct(">4sqqii")
MAX_CHANNEL_BYTES = 4096  # lcm itself publishes at most 63
MAX_EVENT_BYTES = 256 * 2**20  # one message; an image or cloud is a few MiB
_BLOCK = 1 << 20


@dataclass(frozen=True)
class LogEvent:
    """One event: its number, time (microseconds), channel and data."""

    eventnum: int
    timestamp: int
    channel: str
    data: bytes


@dataclass(frozen=True)
class Damage:
    """Where the log stops being events, and what is wrong there."""

    position: int
    reason: str


def read_log(path: Path) -> Iterator[LogEvent | Damage]:
    """Every event of the log at ``path`` in file order, and a ``Damage`` where a stretch is not one."""
    with open(path, "rb") as handle:
        size = os.fstat(handle.fileno()).st_size
        position: int | None = 0
        while position is not None and position < size:
            found = _event_at(handle, position, size)
            if isinstance(found, Damage):
                yield found
                position = _next_sync(handle, position + 1)
            else:
                yield found
                position = handle.tell()


def _event_at(handle: BinaryIO, position: int, size: int) -> LogEvent | Damage:
    handle.seek(position)
    header = handle.read(_HEADER.size)
    if len(header) < _HEADER.size:
        return Damage(position, "cut in an event header")
    sync, eventnum, utime, channel_length, data_length = _HEADER.unpack(header)
    if sync != SYNC:
        return Damage(position, "no event starts there")
    if not 0 < channel_length <= MAX_CHANNEL_BYTES:
        return Damage(position, f"channel length {channel_length} is not 1 to {MAX_CHANNEL_BYTES}")
    if not 0 <= data_length <= MAX_EVENT_BYTES:
        return Damage(position, f"data length {data_length} is not 0 to {MAX_EVENT_BYTES}")
    end = position + _HEADER.size + channel_length + data_length
    if end > size:
        return Damage(position, f"event {eventnum} runs {end - size} bytes past the end of the file")
    try:
        channel = handle.read(channel_length).decode("utf-8")
    except UnicodeDecodeError:
        return Damage(position, f"the channel name of event {eventnum} is not UTF-8")
    return LogEvent(eventnum, utime, channel, handle.read(data_length))


def _next_sync(handle: BinaryIO, start: int) -> int | None:
    """The position of the next sync word at or after ``start``, if any."""
    handle.seek(start)
    offset, tail = start, b""
    while block := handle.read(_BLOCK):
        found = (tail + block).find(SYNC)
        if found >= 0:
            return offset - len(tail) + found
        tail = block[-(len(SYNC) - 1) :]
        offset += len(block)
    return None
