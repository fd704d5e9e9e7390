"""The synchroniser: nearest message within the tolerance, required streams, bounded waiting, the report."""

from __future__ import annotations

import numpy as np

from softprop_data.converters.sync import Synchroniser
from softprop_data.records.messages import ImageMessage, Message

MS = 1_000_000
PIXEL = np.zeros((1, 1, 3), np.uint8)


def message(stream: str, time_ms: float) -> Message:
    return ImageMessage(stream, round(time_ms * MS), stream, PIXEL)


def run(sync: Synchroniser, messages: list[Message]) -> list[dict[str, int]]:
    frames = []
    for item in sorted(messages, key=lambda m: m.time_ns):
        frames += [{k: v.time_ns // MS for k, v in f.messages.items()} for f in sync.push(item)]
    frames += [{k: v.time_ns // MS for k, v in f.messages.items()} for f in sync.finish()]
    return frames


def test_each_anchor_takes_the_nearest_message_of_each_stream_within_the_tolerance() -> None:
    sync = Synchroniser("cam0", ["cam0", "cam1"], ["kinect0"], tolerance_ns=16 * MS)
    messages = [message("cam0", t) for t in (0, 33, 66)]
    messages += [message("cam1", t) for t in (2, 30, 70)]
    messages += [message("kinect0", t) for t in (10, 45, 100)]
    frames = run(sync, messages)
    assert frames == [
        {"cam0": 0, "cam1": 2, "kinect0": 10},
        {"cam0": 33, "cam1": 30, "kinect0": 45},
        {"cam0": 66, "cam1": 70},
    ]


def test_a_frame_missing_a_required_camera_is_dropped_and_counted() -> None:
    sync = Synchroniser("cam0", ["cam0", "cam1"], [], tolerance_ns=10 * MS)
    frames = run(sync, [message("cam0", 0), message("cam0", 33), message("cam1", 31)])
    assert frames == [{"cam0": 33, "cam1": 31}]
    report = sync.report()
    assert (report.frames, report.frames_dropped, report.anchor_messages) == (1, 1, 2)


def test_a_message_is_used_by_one_frame_only() -> None:
    sync = Synchroniser("cam0", ["cam0"], ["kinect0"], tolerance_ns=20 * MS)
    frames = run(sync, [message("cam0", 0), message("cam0", 20), message("kinect0", 10)])
    assert [("kinect0" in frame) for frame in frames] == [True, False]


def test_frames_leave_as_soon_as_every_stream_has_moved_past_them() -> None:
    sync = Synchroniser("cam0", ["cam0"], ["kinect0"], tolerance_ns=5 * MS)
    assert list(sync.push(message("cam0", 0))) == []
    assert list(sync.push(message("kinect0", 3))) == []
    emitted = list(sync.push(message("kinect0", 6)))
    assert [frame.time_ns for frame in emitted] == [0]


def test_a_silent_stream_holds_frames_back_no_longer_than_the_lag_limit() -> None:
    sync = Synchroniser("cam0", ["cam0"], ["kinect0"], tolerance_ns=5 * MS, max_lag_ns=100 * MS)
    emitted = []
    for t in range(0, 300, 33):
        emitted += list(sync.push(message("cam0", t)))
    assert emitted and emitted[0].time_ns == 0
    assert len(emitted) >= 5  # bounded: not everything waits for finish()


def test_the_report_counts_use_and_skew_per_stream() -> None:
    sync = Synchroniser("cam0", ["cam0"], ["kinect0"], tolerance_ns=10 * MS)
    run(
        sync,
        [
            message("cam0", 0),
            message("cam0", 33),
            message("kinect0", 4),
            message("kinect0", 35),
            message("kinect0", 90),
        ],
    )
    kinect = next(stream for stream in sync.report().streams if stream.stream == "kinect0")
    assert (kinect.messages, kinect.used, kinect.dropped) == (3, 2, 1)
    assert kinect.skew_median_ms == 3.0 and kinect.skew_max_ms == 4.0
    assert any("kinect0 (optional): 2 of 3 used" in line for line in sync.report().lines())
