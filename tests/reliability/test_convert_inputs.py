"""convert and register inputs: never replaced by an output, every number bounded, one line for every mistake.

Recordings are tiny exports of the simulator (raw, LCM, ROS 2), written by the real libraries
(``lcm.EventLog``, rosbags), copied per test so that each test hashes its own inputs.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import lcm
import numpy as np
import pytest
from reliability.refusal import refused, run_cli

from softprop_data.capture import cleaning
from softprop_data.capture.cleaning import outlier_mask
from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.lcm import LcmLogReader
from softprop_data.format import validate
from softprop_data.lcmtypes.softprop import pose_t
from softprop_data.simulate import SimulationConfig, simulate

CONFIG = SimulationConfig("balloon", frames=5, sessions=1, seed=3, views=1, image_size=(16, 16), depth_size=(40, 30))
LCM_HEADER = 28  # sync word, event number, utime, channel length, data length


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("exports")
    return {fmt: simulate(CONFIG, root / fmt, fmt) for fmt in ("raw", "lcm", "rosbag2")}  # type: ignore[arg-type]


def copy(exports: dict[str, Path], fmt: str, tmp_path: Path) -> Path:
    return Path(shutil.copytree(exports[fmt], tmp_path / fmt))


def edit(mapping: Path, old: str, new: str) -> Path:
    text = mapping.read_text()
    assert old in text, old
    mapping.write_text(text.replace(old, new, 1))
    return mapping


def strict_json(text: str) -> object:
    def refuse(constant: str) -> float:
        raise AssertionError(f"{constant} in JSON output")

    return json.loads(text, parse_constant=refuse)


# -- outputs that would replace an input ------------------------------------------------------------


@pytest.mark.parametrize("target", ["mapping.toml", "s01/capture.json", "s01/streams/cam0/image/000000.png"])
def test_convert_refuses_to_write_over_its_mapping_or_a_file_of_its_recording(
    exports: dict[str, Path], tmp_path: Path, target: str
) -> None:
    folder = copy(exports, "raw", tmp_path)
    args = ["convert", folder, "-o", folder / target, "--overwrite"]
    line = refused(args, exit_code=2, names=[folder / target, "also an input"], inputs=[folder])
    assert "write the output elsewhere" in line


def test_convert_refuses_an_output_that_links_to_its_mapping(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = copy(exports, "raw", tmp_path)
    link = tmp_path / "link.h5"
    link.symlink_to(folder / "mapping.toml")
    refused(["convert", folder, "-o", link, "--overwrite"], exit_code=2, names=[link], inputs=[folder])
    os.link(folder / "body_prototype.ply", tmp_path / "hard.h5")
    args = ["convert", folder, "-o", tmp_path / "hard.h5", "--overwrite"]
    refused(args, exit_code=2, names=[tmp_path / "hard.h5"], inputs=[folder])


def test_convert_may_still_replace_its_own_earlier_output_beside_the_recordings(
    exports: dict[str, Path], tmp_path: Path
) -> None:
    folder = copy(exports, "raw", tmp_path)
    assert run_cli(["convert", folder, "-o", folder / "data.h5"]).exit_code == 0
    again = run_cli(["convert", folder, "-o", folder / "data.h5", "--overwrite", "--json"])
    assert again.exit_code == 0, again.output
    assert strict_json(again.stdout)["frames"] == CONFIG.frames  # type: ignore[index]
    assert validate(folder / "data.h5") == []


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_register_refuses_to_write_over_its_own_mapping_even_with_overwrite(
    exports: dict[str, Path], tmp_path: Path, overwrite: list[str]
) -> None:
    folder = copy(exports, "raw", tmp_path)
    args = ["register", folder, "-o", folder / "mapping.toml", *overwrite]
    refused(args, exit_code=2, names=[folder / "mapping.toml", "also an input"], inputs=[folder])


def test_register_refuses_an_existing_output_without_overwrite(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = copy(exports, "raw", tmp_path)
    other = tmp_path / "registered.toml"
    other.write_text("# an earlier result\n")
    line = refused(["register", folder, "-o", other], exit_code=2, names=[other], inputs=[folder, other])
    assert "--overwrite" in line


# -- numbers of the mapping, bounded -------------------------------------------------------------


BOUNDED = [
    (
        "outlier_neighbours = 20",
        "outlier_neighbours = 99999999999999999",
        "views.kinect0.processing.outlier_neighbours",
    ),
    ("max_points = 4096", "max_points = 1000000000000", "views.kinect0.processing.max_points"),
    ("outlier_std_ratio = 2.0", "outlier_std_ratio = 1e300", "views.kinect0.processing.outlier_std_ratio"),
    ("chroma_key = true", "chroma_key = true\nbackground_hsv = [[0, 0, 0], [1e9, 255, 255]]", "background_hsv"),
    ("chroma_key = true", "chroma_key = true\nrange_mm = [0.0, 1e300]", "views.kinect0.processing.range_mm"),
    ("chroma_key = true", "chroma_key = true\nbox_mm = [[-1e300, 0, 0], [1, 1, 1]]", "processing.box_mm"),
    ("tolerance_ms = 16.666666666666668", "tolerance_ms = 1e308", "sync.tolerance_ms"),
    ('"kinect0/depth" = -12.5', '"kinect0/depth" = -1e18', "sync.offsets_ms.kinect0/depth"),
    ('"kinect0/depth" = -12.5', '"kinect0/depth" = -12.5\n"nowhere" = 1.0', "sync.offsets_ms.nowhere"),
    ("depth_scale_mm = 1.0", "depth_scale_mm = 1e300", "views.kinect0.depth_scale_mm"),
    ("size_mm = 250.0", "size_mm = 1e300", "body.size_mm"),
    ("scale = 156.25", "scale = 1e300", "body.normalization.scale"),
    ("rate_hz = 30.0", "rate_hz = 1e-300", "rate_hz"),
    ("-600.0],", "-1e300],", "views.kinect0.T_world_view"),
]


@pytest.mark.parametrize(("old", "new", "key"), BOUNDED, ids=[case[2] for case in BOUNDED])
def test_a_number_outside_its_documented_range_is_refused_naming_the_file_and_key(
    exports: dict[str, Path], tmp_path: Path, old: str, new: str, key: str
) -> None:
    folder = copy(exports, "raw", tmp_path)
    mapping = edit(folder / "mapping.toml", old, new)
    args = ["convert", folder, "-o", tmp_path / "out.h5"]
    refused(args, exit_code=1, names=[mapping, key], inputs=[folder])
    assert not (tmp_path / "out.h5").exists()


@pytest.mark.parametrize(("option", "value"), [("--tolerance-ms", "1e308"), ("--body-size-mm", "1e300")])
def test_an_option_outside_its_range_is_bad_usage(
    exports: dict[str, Path], tmp_path: Path, option: str, value: str
) -> None:
    folder = copy(exports, "raw", tmp_path)
    refused(["convert", folder, "-o", tmp_path / "o.h5", option, value], exit_code=2, names=[option], inputs=[folder])


def test_a_clock_offset_within_range_that_misses_every_frame_is_reported(
    exports: dict[str, Path], tmp_path: Path
) -> None:
    folder = copy(exports, "raw", tmp_path)
    edit(folder / "mapping.toml", '"kinect0/depth" = -12.5', '"kinect0/depth" = -86400000.0')
    result = run_cli(["convert", folder, "-o", tmp_path / "out.h5"])
    assert result.exit_code == 0, result.output
    assert "warning: none of the 5 messages of kinect0/depth came within" in result.stdout


def test_the_largest_outlier_neighbours_converts_promptly_and_the_query_runs_in_blocks(
    exports: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = copy(exports, "raw", tmp_path)
    edit(folder / "mapping.toml", "outlier_neighbours = 20", "outlier_neighbours = 100")
    assert run_cli(["convert", folder, "-o", tmp_path / "out.h5"]).exit_code == 0
    points = np.random.default_rng(0).normal(size=(3000, 3))
    whole = outlier_mask(points, 100)
    monkeypatch.setattr(cleaning, "_QUERY_ENTRIES", 1000)  # ten rows a block: the same answer
    np.testing.assert_array_equal(outlier_mask(points, 100), whole)


def test_ctrl_c_during_a_convert_stops_it_with_nothing_written(
    exports: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    folder = copy(exports, "raw", tmp_path)
    monkeypatch.setattr(cleaning, "outlier_mask", interrupted)
    result = run_cli(["convert", folder, "-o", tmp_path / "out.h5"])
    assert result.exit_code == 130 and "interrupted" in result.stderr
    assert not any(tmp_path.glob("*out.h5*"))


# -- text inputs: size, FIFOs, nesting ------------------------------------------------------------


def test_a_deeply_nested_mapping_or_capture_json_is_one_line(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = copy(exports, "raw", tmp_path)
    mapping, capture = folder / "mapping.toml", folder / "s01" / "capture.json"
    original = mapping.read_text()
    mapping.write_text("x = " + "[" * 100_000)
    refused(["convert", folder, "-o", tmp_path / "o.h5"], exit_code=1, names=[mapping], inputs=[folder])
    mapping.write_text(original.replace('metadata = "{', 'metadata = "' + "[" * 100_000 + "{", 1))
    refused(["convert", folder, "-o", tmp_path / "o.h5"], exit_code=1, names=[mapping, "metadata"], inputs=[folder])
    mapping.write_text(original)
    capture.write_text("[" * 100_000)
    refused(["convert", folder, "-o", tmp_path / "o.h5"], exit_code=1, names=[capture], inputs=[folder])


def test_a_fifo_as_mapping_or_capture_json_is_refused_not_waited_on(exports: dict[str, Path], tmp_path: Path) -> None:
    folder = copy(exports, "raw", tmp_path)
    fifo = tmp_path / "mapping.toml"
    os.mkfifo(fifo)
    args = ["convert", folder / "s01", "--mapping", fifo, "-o", tmp_path / "o.h5"]
    refused(args, exit_code=1, names=[fifo, "not a regular file"], inputs=[folder])
    capture = folder / "s01" / "capture.json"
    capture.unlink()
    os.mkfifo(capture)
    refused(
        ["convert", folder, "-o", tmp_path / "o.h5"], exit_code=1, names=[capture], inputs=[folder / "mapping.toml"]
    )


# -- LCM and ROS 2: one line for a damaged file --------------------------------------------------------


def pose_log(path: Path, count: int = 3) -> Path:
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for index in range(count):
        message = pose_t()
        message.utime, message.timestamp_ns, message.parent_frame, message.child_frame = index, index * 1000, "w", "b"
        message.matrix = np.eye(4).tolist()
        log.write_event(index, "POSE", message.encode())
    log.close()
    return path


def second_event(path: Path) -> int:
    data = path.read_bytes()
    channel, length = struct.unpack_from(">ii", data, 20)
    return LCM_HEADER + channel + length


def test_an_lcm_length_field_of_two_to_the_31_is_one_line_and_nothing_from_the_c_library(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    log = pose_log(tmp_path / "s.lcmlog")
    data = bytearray(log.read_bytes())
    struct.pack_into(">I", data, second_event(log) + 24, 2**31)
    log.write_bytes(bytes(data))
    line = refused(["convert", "--inspect", log], exit_code=1, names=[log, "data length"], inputs=[log])
    assert f"byte {second_event(log)}" in line
    assert capfd.readouterr().err == ""


def test_an_lcm_length_just_under_two_to_the_31_does_not_crash_the_process(tmp_path: Path) -> None:
    log = pose_log(tmp_path / "s.lcmlog")
    data = bytearray(log.read_bytes())
    struct.pack_into(">I", data, 24, 2**31 - 1)  # lcm.EventLog crashed the interpreter on this
    log.write_bytes(bytes(data))
    command = [sys.executable, "-m", "softprop_data.cli", "convert", "--inspect", str(log)]
    result = subprocess.run(command, capture_output=True, text=True, check=False, timeout=120)
    assert result.returncode == 1, result.stderr
    assert result.stderr.count("\n") == 1 and result.stderr.startswith(f"error: {log}: ")


def test_under_skip_reading_goes_on_after_a_damaged_lcm_header(tmp_path: Path) -> None:
    log = pose_log(tmp_path / "s.lcmlog", count=5)
    data = bytearray(log.read_bytes())
    struct.pack_into(">I", data, second_event(log) + 24, 2**31)
    log.write_bytes(bytes(data))
    told: list[BadMessage] = []
    reader = LcmLogReader(log, ReaderOptions(on_error="skip", report=told.append))
    assert [message.time_ns for message in reader.messages(["POSE"])] == [0, 2000, 3000, 4000]
    assert len(told) == 1 and f"at byte {second_event(log)}" in told[0].reason


@pytest.mark.parametrize("content", [b"struct { garbage !!!\n", bytes(range(256)) * 4])
def test_a_garbage_lcm_type_file_is_one_line_naming_it(
    exports: dict[str, Path], tmp_path: Path, content: bytes
) -> None:
    types = tmp_path / "bad.lcm"
    types.write_bytes(content)
    log = exports["lcm"] / "s01.lcmlog"
    args = ["convert", "--inspect", log, "--lcm-types", types]
    refused(args, exit_code=1, names=[types, "lcm-gen"], inputs=[types, log])


def damage_a_fingerprint(log: Path, channel: str) -> None:
    data, position, done = bytearray(log.read_bytes()), 0, False
    while position < len(data) and not done:
        length, size = struct.unpack_from(">ii", data, position + 20)
        name = data[position + LCM_HEADER : position + LCM_HEADER + length].decode()
        if name == channel and position > 0:
            data[position + LCM_HEADER + length] ^= 0xFF
            done = True
        position += LCM_HEADER + length + size
    log.write_bytes(bytes(data))


def test_on_error_skip_leaves_out_an_lcm_event_with_a_damaged_fingerprint(
    exports: dict[str, Path], tmp_path: Path
) -> None:
    folder = copy(exports, "lcm", tmp_path)
    damage_a_fingerprint(folder / "s01.lcmlog", "CAM0_IMAGE")
    args = ["convert", folder, "-o", tmp_path / "out.h5"]
    refused(args, exit_code=1, names=[folder / "s01.lcmlog", "CAM0_IMAGE", "skip"], inputs=[folder])
    result = run_cli([*args, "--on-error", "skip", "--json"])
    assert result.exit_code == 0, result.output
    report = strict_json(result.stdout)
    assert isinstance(report, dict) and report["frames"] == CONFIG.frames - 1
    [bad] = report["bad_messages"]
    assert bad["topic"] == "CAM0_IMAGE" and "fingerprint" in bad["reason"]
    assert validate(tmp_path / "out.h5") == []


@pytest.mark.parametrize(
    "metadata", ["rosbag2_bagfile_information:\n  version: [[[\n  : : :\n\t- x", "\x00\x01 not yaml {", ""]
)
def test_a_garbage_ros2_metadata_yaml_is_one_line(exports: dict[str, Path], tmp_path: Path, metadata: str) -> None:
    folder = copy(exports, "rosbag2", tmp_path)
    (folder / "s01" / "metadata.yaml").write_text(metadata)
    refused(["convert", folder, "-o", tmp_path / "o.h5"], exit_code=1, names=[folder / "s01"], inputs=[folder])
    refused(["convert", "--inspect", folder / "s01"], exit_code=1, names=[folder / "s01"], inputs=[folder])


def test_every_bound_is_finite_and_documented() -> None:
    from softprop_data.capture import mapping

    text = (Path(__file__).resolve().parents[2] / "schemas" / "mapping-1.0.md").read_text()
    for name in ("MAX_TOLERANCE_MS", "MAX_OFFSET_MS", "MAX_OUTLIER_NEIGHBOURS", "MAX_POINTS", "MAX_DEPTH_SCALE_MM"):
        value = getattr(mapping, name)
        assert math.isfinite(value) and str(int(value)) in text, name
