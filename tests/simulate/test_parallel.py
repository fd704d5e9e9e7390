"""Sessions rendered in worker processes: frames cross the process boundary intact, a dead worker is one clear error."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

from softprop_data.records.dataset import BodyPose, Frame, ViewCloud
from softprop_data.simulate.parallel import (
    STARTUP_FRAMES,
    ParallelSessions,
    _makespan,
    decode_frame,
    encode_frame,
    session_shares,
)
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.simulator import SimulationError


def full_frame() -> Frame:
    rng = np.random.default_rng(0)
    cloud = ViewCloud(
        rng.normal(size=(5, 3)).astype(np.float32),
        colors=rng.integers(0, 255, (5, 3), dtype=np.uint8),
        pixel_class=rng.integers(0, 4, (4, 6), dtype=np.uint8),
    )
    return Frame(
        time_ns=1_700_000_000_123_456_789,
        images={"cam0": rng.integers(0, 255, (4, 4, 3), dtype=np.uint8), "cam1": np.zeros((4, 4, 3), np.uint8)},
        clouds={"kinect0": cloud, "kinect1": ViewCloud(np.zeros((0, 3), np.float32), visibility=np.ones((2, 2), bool))},
        pose=BodyPose(np.eye(4) * 2.0, "simulator", tags_seen=(3, 5)),
        truth=rng.normal(size=(7, 3)).astype(np.float32),
    )


def assert_same_frame(a: Frame, b: Frame) -> None:
    assert a.time_ns == b.time_ns and list(a.images) == list(b.images) and list(a.clouds) == list(b.clouds)
    for name in a.images:
        np.testing.assert_array_equal(a.images[name], b.images[name])
    for view in a.clouds:
        for field in ("points", "colors", "visibility", "pixel_class"):
            left, right = getattr(a.clouds[view], field), getattr(b.clouds[view], field)
            assert (left is None) == (right is None)
            if left is not None:
                assert left.dtype == right.dtype
                np.testing.assert_array_equal(left, right)
    assert (a.pose is None) == (b.pose is None)
    if a.pose is not None and b.pose is not None:
        np.testing.assert_array_equal(a.pose.matrix, b.pose.matrix)
        assert (a.pose.source, a.pose.valid, a.pose.tags_seen) == (b.pose.source, b.pose.valid, b.pose.tags_seen)
        assert np.isnan(a.pose.reprojection_error_px) and np.isnan(b.pose.reprojection_error_px)
    np.testing.assert_array_equal(a.truth, b.truth)  # type: ignore[arg-type]


def test_a_frame_survives_the_spool_with_every_array_its_dtype_and_a_nan_pose_error() -> None:
    frame = full_frame()
    assert_same_frame(decode_frame(encode_frame(frame)), frame)


def test_a_frame_without_pose_or_truth_survives_the_spool() -> None:
    frame = Frame(time_ns=5, images={"c": np.ones((2, 2, 3), np.uint8)}, clouds={})
    decoded = decode_frame(encode_frame(frame))
    assert decoded.pose is None and decoded.truth is None and decoded.time_ns == 5


def test_a_worker_that_dies_is_one_simulation_error_naming_the_session_and_what_to_do() -> None:
    config = PRESETS["finger-v2"].config(0.01, depth_size=(48, 36), image_size=(16, 16))
    with ParallelSessions(config, truth=True, workers=2) as sessions:
        os.kill(sessions.pids[0], signal.SIGKILL)
        with pytest.raises(SimulationError, match=r"session 1: simulation worker \d+ stopped .*--workers 1"):
            list(sessions.frames(0))


def test_each_session_arrives_in_order_and_its_spool_is_removed_once_read() -> None:
    config = PRESETS["finger-v2"].config(0.01, depth_size=(48, 36), image_size=(16, 16))
    with ParallelSessions(config, truth=True, workers=2) as sessions:
        for index in range(2):
            frames = list(sessions.frames(index))
            assert len(frames) == 2 and not sessions.spool_path(index).exists()


def test_any_layout_survives_the_spool_and_a_record_of_objects_is_refused() -> None:
    frame = full_frame()
    frame.images["cam0"] = np.asfortranarray(np.arange(48, dtype=np.uint8).reshape(4, 4, 3))
    frame.clouds["kinect0"] = ViewCloud(
        np.arange(30, dtype=np.float32).reshape(10, 3)[::2], pixel_class=np.zeros((0, 4), np.uint8)
    )
    assert_same_frame(decode_frame(encode_frame(frame)), frame)
    decoded = decode_frame(encode_frame(frame))
    decoded.images["cam1"][0, 0, 0] = 7  # writable, as numpy.load's arrays were
    payload = encode_frame(frame)
    size = int.from_bytes(payload[:8], "little")
    header = json.loads(payload[8 : 8 + size])
    header["arrays"][0][0] = "|O"
    forged = json.dumps(header).encode()
    with pytest.raises(ValueError, match="objects"):
        decode_frame(len(forged).to_bytes(8, "little") + forged + payload[8 + size :])
    with pytest.raises(ValueError, match="bytes after"):
        decode_frame(payload + b"\0")


def _split_makespan(frames: list[int], shares: list[list[int]], cpus: int) -> float:
    return _makespan([STARTUP_FRAMES + sum(frames[index] for index in share) for share in shares], cpus)


def test_sessions_that_do_not_share_out_evenly_render_alone_so_that_no_cpu_idles_at_the_end() -> None:
    assert session_shares([250] * 7, 2) == [[0], [1, 3, 5], [2, 4, 6]]  # toy-v2
    assert session_shares([963] * 6 + [250] * 5, 2) == [[6], [0, 2, 4, 7, 9], [1, 3, 5, 8, 10]]  # toy-v3
    assert session_shares([800] * 4, 2) == [[0, 2], [1, 3]]  # shares out evenly: round-robin
    assert session_shares([2] * 7, 2) == [[0, 2, 4, 6], [1, 3, 5]]  # too small to pay for a process
    assert session_shares([250] * 3, 8) == [[0], [1], [2]]
    for frames, cpus in (([250] * 7, 2), ([963] * 6 + [250] * 5, 2), ([31, 7, 90, 250, 1, 64, 12, 5], 3)):
        shares = session_shares(frames, cpus)
        assert sorted(index for share in shares for index in share) == list(range(len(frames)))
        assert all(share == sorted(share) for share in shares)
        round_robin = [list(range(len(frames)))[worker::cpus] for worker in range(cpus)]
        assert _split_makespan(frames, shares, cpus) <= _split_makespan(frames, round_robin, cpus)
    assert _makespan([300.0, 800.0, 800.0], 2) == 950.0 and _makespan([800.0, 1050.0], 2) == 1050.0
