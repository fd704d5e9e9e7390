"""Synchronisation: one stream of timestamped messages in, frames out.

Each message of the anchor stream (by default the first internal camera) makes a frame. Every
other stream contributes its message nearest in time to the anchor, if one lies within the
tolerance (default: half the anchor period) and no earlier frame took it. A frame without every
required stream is dropped; optional streams (external views, which interfering Kinects record
at other times) are simply absent.

Streaming with bounded memory: a frame is emitted as soon as every stream has moved past its
anchor time plus the tolerance, or the anchor stream has moved ``max_lag_ns`` beyond it (so a
silent stream cannot hold frames back for ever).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Collection, Iterator
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from softprop_data.records.messages import Message

__all__ = ["StreamSyncReport", "SyncReport", "SyncedFrame", "Synchroniser"]


@dataclass(frozen=True)
class SyncedFrame:
    time_ns: int  # the anchor message's stamp
    messages: dict[str, Message]  # stream -> the message paired with the anchor (the anchor included)


@dataclass(frozen=True)
class StreamSyncReport:
    stream: str
    required: bool
    messages: int
    used: int
    dropped: int
    skew_median_ms: float | None
    skew_p95_ms: float | None
    skew_max_ms: float | None
    closest_miss_ms: float | None = None  # the nearest a message came to an anchor it was not paired with


@dataclass(frozen=True)
class SyncReport:
    anchor: str
    tolerance_ms: float
    anchor_messages: int
    frames: int
    frames_dropped: int  # anchor messages without every required stream
    streams: tuple[StreamSyncReport, ...]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def lines(self) -> list[str]:
        head = (
            f"sync on {self.anchor} (tolerance {self.tolerance_ms:g} ms): {self.frames} frames from "
            f"{self.anchor_messages} anchor messages, {self.frames_dropped} dropped for a missing required stream"
        )
        rows = [head]
        for stream in self.streams:
            skew = "no match"
            if stream.skew_median_ms is not None:
                skew = f"skew median {stream.skew_median_ms:.2f} ms, p95 {stream.skew_p95_ms:.2f} ms, "
                skew += f"max {stream.skew_max_ms:.2f} ms"
            kind = "required" if stream.required else "optional"
            rows.append(
                f"  {stream.stream} ({kind}): {stream.used} of {stream.messages} used, {stream.dropped} dropped, {skew}"
            )
        return rows


class _Stream:
    def __init__(self, name: str, required: bool) -> None:
        self.name = name
        self.required = required
        self.pending: deque[Message] = deque()
        self.horizon: int | None = None
        self.count = 0
        self.used = 0
        self.skews: list[int] = []
        self.closest_miss_ns: int | None = None  # smallest skew of a message that was not within the tolerance

    def add(self, message: Message) -> None:
        self.pending.append(message)
        self.horizon = message.time_ns
        self.count += 1

    def nearest(self, time_ns: int, tolerance_ns: int) -> int | None:
        """Index in ``pending`` of the message nearest ``time_ns`` within the tolerance, if any."""
        while self.pending and self.pending[0].time_ns < time_ns - tolerance_ns:
            self.pending.popleft()  # too old for this anchor and every later one
        best_index, best_skew = None, tolerance_ns + 1
        for index, message in enumerate(self.pending):
            if message.time_ns > time_ns + tolerance_ns:
                break
            skew = abs(message.time_ns - time_ns)
            if skew < best_skew:
                best_index, best_skew = index, skew
        if best_index is None and self.pending:
            miss = abs(self.pending[0].time_ns - time_ns)
            self.closest_miss_ns = miss if self.closest_miss_ns is None else min(self.closest_miss_ns, miss)
        return best_index

    def take(self, index: int, time_ns: int) -> Message:
        chosen = self.pending[index]
        del self.pending[index]
        self.used += 1
        self.skews.append(abs(chosen.time_ns - time_ns))
        return chosen

    def report(self) -> StreamSyncReport:
        skews = np.asarray(self.skews, dtype=np.float64) / 1e6
        have = len(skews) > 0
        return StreamSyncReport(
            stream=self.name,
            required=self.required,
            messages=self.count,
            used=self.used,
            dropped=self.count - self.used,
            skew_median_ms=float(np.median(skews)) if have else None,
            skew_p95_ms=float(np.percentile(skews, 95)) if have else None,
            skew_max_ms=float(skews.max()) if have else None,
            closest_miss_ms=None if self.closest_miss_ns is None else self.closest_miss_ns / 1e6,
        )


class Synchroniser:
    """Push messages in recording order; collect the frames that become complete."""

    def __init__(
        self,
        anchor: str,
        required: Collection[str],
        optional: Collection[str],
        tolerance_ns: int,
        max_lag_ns: int = 2_000_000_000,
    ) -> None:
        self.anchor = anchor
        self.tolerance_ns = int(tolerance_ns)
        self.max_lag_ns = int(max_lag_ns)
        self._anchors: deque[Message] = deque()
        self._anchor_count = 0
        self._anchor_horizon: int | None = None
        self._streams = {name: _Stream(name, True) for name in required if name != anchor}
        self._streams.update(
            {name: _Stream(name, False) for name in optional if name != anchor and name not in self._streams}
        )
        self.frames = 0
        self.frames_dropped = 0

    @property
    def streams(self) -> list[str]:
        return [self.anchor, *self._streams]

    def push(self, message: Message) -> Iterator[SyncedFrame]:
        if message.stream == self.anchor:
            self._anchors.append(message)
            self._anchor_count += 1
            self._anchor_horizon = message.time_ns
        elif message.stream in self._streams:
            self._streams[message.stream].add(message)
        else:
            return
        yield from self._emit(final=False)

    def finish(self) -> Iterator[SyncedFrame]:
        yield from self._emit(final=True)

    def _ready(self, time_ns: int) -> bool:
        if self._anchor_horizon is not None and self._anchor_horizon > time_ns + self.max_lag_ns:
            return True
        limit = time_ns + self.tolerance_ns
        return all(stream.horizon is not None and stream.horizon > limit for stream in self._streams.values())

    def _emit(self, final: bool) -> Iterator[SyncedFrame]:
        while self._anchors and (final or self._ready(self._anchors[0].time_ns)):
            anchor = self._anchors.popleft()
            chosen = {name: stream.nearest(anchor.time_ns, self.tolerance_ns) for name, stream in self._streams.items()}
            if any(chosen[name] is None for name, stream in self._streams.items() if stream.required):
                self.frames_dropped += 1
                continue
            messages: dict[str, Message] = {self.anchor: anchor}
            for name, index in chosen.items():
                if index is not None:
                    messages[name] = self._streams[name].take(index, anchor.time_ns)
            self.frames += 1
            yield SyncedFrame(anchor.time_ns, messages)

    def report(self) -> SyncReport:
        anchor_report = StreamSyncReport(
            self.anchor, True, self._anchor_count, self.frames, self._anchor_count - self.frames, 0.0, 0.0, 0.0
        )
        return SyncReport(
            anchor=self.anchor,
            tolerance_ms=self.tolerance_ns / 1e6,
            anchor_messages=self._anchor_count,
            frames=self.frames,
            frames_dropped=self.frames_dropped,
            streams=(anchor_report, *(stream.report() for stream in self._streams.values())),
        )
