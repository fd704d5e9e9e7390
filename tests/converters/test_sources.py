"""A recording is recognised by its content, never its name, and --inspect counts what rosbags and lcm count.

LCM logs are written by ``lcm.EventLog`` and bags by rosbags' writers, then renamed as other tools
name them (``x.lcm``, no extension, ``lcmlog-2026-01-01.00``, ``data.log``, a bare ``.mcap``, a lone
``.db3``). The real files of ``../shared/external`` are copied under such names too. Files that are
not recordings are refused in one line that names the file and says what it looks like.
"""

from __future__ import annotations

import gzip
import shutil
import sqlite3
import zipfile
from collections import Counter
from pathlib import Path

import h5py
import lcm
import numpy as np
import pytest
from reliability.refusal import refused, run_cli
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore

from softprop_data.converters import detect_kind, inspect_source, open_reader
from softprop_data.converters.inspection import starter_mapping
from softprop_data.converters.signatures import read_signature
from softprop_data.errors import ConversionError
from softprop_data.lcmtypes.softprop import pose_t

SHARED = Path(__file__).resolve().parents[3] / "shared" / "external"
LCM_NAMES = ["x.lcm", "recording", "lcmlog-2026-01-01.00", "data.log"]
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)


def shared(relative: str) -> Path:
    path = SHARED / relative
    if not path.exists():
        pytest.skip(f"the shared external sample {path} is absent; it comes with the shared test files")
    return path


def write_lcm_log(path: Path) -> Path:
    """Six softprop poses on one channel and three events of a foreign type on another."""
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for number in range(6):
        pose = pose_t()
        pose.utime, pose.timestamp_ns = 1000 * number, 1_000_000 * number
        pose.parent_frame, pose.child_frame, pose.matrix = "world", "body", np.eye(4).tolist()
        log.write_event(1000 * number, "BODY_POSE", pose.encode())
    for number in range(3):
        log.write_event(500 + 1000 * number, "FOREIGN", bytes(8) + b"payload")
    log.close()
    return path


def write_ros2_bag(folder: Path, plugin: StoragePlugin) -> Path:
    string = ROS2.types["std_msgs/msg/String"]
    with Rosbag2Writer(folder, version=9, storage_plugin=plugin) as writer:
        chatter = writer.add_connection("/chatter", string.__msgtype__, typestore=ROS2)
        other = writer.add_connection("/other", string.__msgtype__, typestore=ROS2)
        for number in range(5):
            writer.write(chatter, 100 + number, ROS2.serialize_cdr(string(data=f"hi {number}"), string.__msgtype__))
        writer.write(other, 200, ROS2.serialize_cdr(string(data="x"), string.__msgtype__))
    return folder


def write_ros1_bag(path: Path) -> Path:
    string = ROS1.types["std_msgs/msg/String"]
    with Rosbag1Writer(path) as writer:
        chatter = writer.add_connection("/chatter", string.__msgtype__, typestore=ROS1)
        for number in range(4):
            writer.write(chatter, 100 + number, ROS1.serialize_ros1(string(data=f"hi {number}"), string.__msgtype__))
    return path


def inspected_counts(path: Path) -> dict[str, int]:
    counts: Counter[str] = Counter()
    for topic in inspect_source(path).topics:
        counts[topic.topic] += topic.count
    return dict(counts)


def rosbags_counts(path: Path) -> dict[str, int]:
    """What rosbags itself counts: each connection's message count, and the messages it reads."""
    with AnyReader([path], default_typestore=ROS2) as reader:
        declared: Counter[str] = Counter()
        for connection in reader.connections:
            declared[connection.topic] += connection.msgcount
        read = Counter(connection.topic for connection, _, _ in reader.messages())
    assert {topic: count for topic, count in declared.items() if count} == dict(read)
    return dict(declared)


def lcm_counts(path: Path) -> dict[str, int]:
    return dict(Counter(event.channel for event in lcm.EventLog(str(path), "r")))


@pytest.fixture(autouse=True)
def own_temporary_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Where the suffixed links for rosbags go, so a test can see that none is left behind."""
    folder = tmp_path / "temporary"
    folder.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(folder))
    return folder


# --------------------------------------------------------------------------------- recognised


@pytest.mark.parametrize("name", LCM_NAMES)
def test_an_lcm_log_is_recognised_under_any_name(tmp_path: Path, name: str) -> None:
    log = write_lcm_log(tmp_path / name)
    assert detect_kind(log) == "lcm"
    assert inspected_counts(log) == lcm_counts(log) == {"BODY_POSE": 6, "FOREIGN": 3}
    result = run_cli(["convert", "--inspect", log])
    assert result.exit_code == 0, result.output
    assert "BODY_POSE\tsoftprop.pose_t\t6" in result.output and 'kind = "lcm"' in result.output


@pytest.mark.parametrize("name", ["nav2_turtlebot.mcap", "nav2_turtlebot"])
def test_a_bare_mcap_file_is_a_ros2_recording(tmp_path: Path, own_temporary_folder: Path, name: str) -> None:
    folder = write_ros2_bag(tmp_path / "written", StoragePlugin.MCAP)
    written = next(folder.glob("*.mcap"))
    bare = shutil.copy(written, tmp_path / name)
    assert detect_kind(Path(bare)) == "rosbag2"
    assert inspected_counts(Path(bare)) == rosbags_counts(written) == {"/chatter": 5, "/other": 1}
    assert starter_mapping(Path(bare), "rosbag2", inspect_source(bare).topics).source.storage == "mcap"
    assert list(own_temporary_folder.iterdir()) == []  # the suffixed link is gone with its reader


@pytest.mark.parametrize("name", ["lone.db3", "lone"])
def test_a_lone_db3_file_without_metadata_is_a_ros2_recording(tmp_path: Path, name: str) -> None:
    folder = write_ros2_bag(tmp_path / "written", StoragePlugin.SQLITE3)
    written = next(folder.glob("*.db3"))
    lone = Path(shutil.copy(written, tmp_path / name))
    assert detect_kind(lone) == "rosbag2" and detect_kind(folder) == "rosbag2"
    assert inspected_counts(lone) == inspected_counts(folder) == rosbags_counts(written)
    assert starter_mapping(lone, "rosbag2", inspect_source(lone).topics).source.storage == "sqlite3"


def test_a_ros1_bag_without_its_suffix_is_read(tmp_path: Path) -> None:
    bag = write_ros1_bag(tmp_path / "session.bag")
    renamed = Path(shutil.copy(bag, tmp_path / "session_2026-01-01"))
    assert detect_kind(renamed) == "rosbag1"
    assert inspected_counts(renamed) == rosbags_counts(bag) == {"/chatter": 4}


def test_the_mapping_kind_wins_but_must_fit_the_content(tmp_path: Path) -> None:
    log = write_lcm_log(tmp_path / "data.bag")  # an LCM log named as a bag
    with open_reader(log, "lcm") as reader:
        assert {topic.topic for topic in reader.topics()} == {"BODY_POSE", "FOREIGN"}
    with pytest.raises(
        ConversionError, match=r"data.bag: the mapping.s source.kind is rosbag1, but the file is an LCM log"
    ):
        open_reader(log, "rosbag1")
    bag = write_ros1_bag(tmp_path / "x.bag")
    with open_reader(bag, "rosbag2") as reader:  # ROS 1 and 2 share a reader, which follows the content
        assert reader.kind == "rosbag1"


def test_folders_are_recognised_by_what_they_hold(tmp_path: Path) -> None:
    assert detect_kind(write_ros2_bag(tmp_path / "bag", StoragePlugin.MCAP)) == "rosbag2"
    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / "capture.json").write_text("{}")
    assert detect_kind(tmp_path / "raw") == "raw"
    for part in ("in", "ex"):
        (tmp_path / "legacy" / part).mkdir(parents=True)
    assert detect_kind(tmp_path / "legacy") == "deepsoro"
    (tmp_path / "bag" / "metadata.yaml").unlink()
    with pytest.raises(ConversionError, match=r"bag: a folder without metadata.yaml holding the recording bag.mcap"):
        detect_kind(tmp_path / "bag")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConversionError, match=r"empty: an empty folder; give a recording file"):
        detect_kind(tmp_path / "empty")


# --------------------------------------------------------------------- the shared real files


@pytest.mark.parametrize("relative", ["ros_numpy/test.bag", "fiducials/aruco_detect_test_aruco_marker.bag"])
def test_real_ros1_bags_under_other_names_count_as_rosbags_counts(tmp_path: Path, relative: str) -> None:
    original = shared(relative)
    renamed = Path(shutil.copy(original, tmp_path / "recording"))
    assert detect_kind(renamed) == "rosbag1"
    assert inspected_counts(renamed) == rosbags_counts(original)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_real_ros2_bags_as_folders_bare_files_and_renamed(tmp_path: Path, storage: str) -> None:
    folder = shared(f"rosbags_rs/test_bag_{storage}")
    file = next(item for item in folder.iterdir() if item.suffix in (".mcap", ".db3"))
    expected = rosbags_counts(folder)
    assert len(expected) > 50
    for path in (folder, Path(shutil.copy(file, tmp_path / file.name)), Path(shutil.copy(file, tmp_path / "bag"))):
        assert detect_kind(path) == "rosbag2"
        assert inspected_counts(path) == expected


@pytest.mark.parametrize("name", LCM_NAMES)
def test_the_real_lcm_log_under_every_name(tmp_path: Path, name: str) -> None:
    log = Path(shutil.copy(shared("lcm/example.lcmlog"), tmp_path / name))
    assert detect_kind(log) == "lcm"
    assert inspected_counts(log) == lcm_counts(log) == {"JOINT_TEST": 10}


# ------------------------------------------------------------------------------- refused


def refusal_cases(tmp_path: Path, dataset_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, what its one line must say)."""
    cases: dict[str, tuple[Path, str]] = {}

    def case(name: str, content: bytes, says: str) -> None:
        (tmp_path / name).write_bytes(content)
        cases[name] = (tmp_path / name, says)

    case("empty.bag", b"", "this is an empty file (zero bytes), not a recording; copy the recording again")
    case("notes.bag", b"recorded on the second rig\n", "this is a text file (it begins 'recorded on the second")
    case("cut.mcap", b"\x89MCAP", "this is a file cut short inside its header (5 bytes, the start of an MCAP file)")
    bag = write_ros1_bag(tmp_path / "whole.bag").read_bytes()
    case("cut_header.bag", bag[:30], "the bag is truncated or damaged")
    lcm_log = write_lcm_log(tmp_path / "whole.lcm").read_bytes()
    case("cut.lcm", lcm_log[:30], "truncated or damaged")
    case("random.bin", bytes(range(200, 256)) * 4, "this is an unknown binary file (it begins c8 c9 ca")
    case("bag.gz", gzip.compress(bag), "this is a gzip-compressed file, not a recording; decompress it (gunzip)")
    with zipfile.ZipFile(tmp_path / "bags.zip", "w") as archive:
        archive.writestr("s01.bag", bag)
    cases["bags.zip"] = (tmp_path / "bags.zip", "this is a ZIP archive holding s01.bag, not a recording; unzip it")
    with h5py.File(tmp_path / "other.h5", "w") as file:
        file["x"] = 1
    cases["other.h5"] = (tmp_path / "other.h5", "this is an HDF5 file, not a recording")
    copy = Path(shutil.copy(dataset_path, tmp_path / "recording.bag"))
    cases["dataset"] = (copy, "this is a softprop dataset, not a recording; convert reads recordings")
    with sqlite3.connect(tmp_path / "notes.db3") as database:
        database.execute("CREATE TABLE notes (text TEXT)")
    cases["notes.db3"] = (tmp_path / "notes.db3", "SQLite database without the rosbag2 tables 'topics' and 'messages'")
    return cases


CASES = [
    "empty.bag",
    "notes.bag",
    "cut.mcap",
    "cut_header.bag",
    "cut.lcm",
    "random.bin",
    "bag.gz",
    "bags.zip",
    "other.h5",
    "dataset",
    "notes.db3",
]


@pytest.mark.parametrize("case", CASES)
def test_what_is_not_a_recording_is_refused_in_one_line(tmp_path: Path, dataset_path: Path, case: str) -> None:
    path, says = refusal_cases(tmp_path, dataset_path)[case]
    line = refused(["convert", "--inspect", path], exit_code=1, names=[path], inputs=[path])
    assert says in line, line


@pytest.mark.parametrize("case", ["empty.bag", "notes.bag", "cut_header.bag", "cut.mcap"])
def test_converting_what_is_not_a_recording_writes_nothing(tmp_path: Path, dataset_path: Path, case: str) -> None:
    path, _ = refusal_cases(tmp_path, dataset_path)[case]
    mapping = tmp_path / "mapping.toml"
    mapping.write_text(MAPPING.format(recording=path.name, identity=IDENTITY, zeros="0" * 64))
    output = tmp_path / "out" / "dataset.h5"
    output.parent.mkdir()
    refused(["convert", path, "--mapping", mapping, "-o", output], exit_code=1, names=[path], inputs=[path, mapping])
    assert list(output.parent.iterdir()) == []


def test_the_signature_of_an_unreadable_mcap_profile_and_an_old_bag(tmp_path: Path) -> None:
    header = b"\x89MCAP0\r\n" + b"\x01" + (13).to_bytes(8, "little") + (8).to_bytes(4, "little") + b"protobuf"
    (tmp_path / "foxglove.mcap").write_bytes(header + bytes(40))
    signature = read_signature(tmp_path / "foxglove.mcap")
    assert signature.format is None and signature.looks_like == "an MCAP file of profile 'protobuf'"
    (tmp_path / "old.bag").write_bytes(b"#ROSBAG V1.2\n" + bytes(40))
    with pytest.raises(ConversionError, match=r"old.bag: this is a ROS 1 bag of format 1.2, which rosbags does not"):
        detect_kind(tmp_path / "old.bag")


IDENTITY = "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]"
MAPPING = """mapping_version = "1.0.0"
[source]
kind = "rosbag1"
sha256 = "{zeros}"
length_unit = "m"
[sync]
reference = "/camera/image"
[body]
name = "balloon"
size_mm = 100.0
prototype = "prototype.ply"
[body.normalization]
center = [0.0, 0.0, 0.0]
scale = 100.0
[body.pose]
source = "static"
T_world_body = {identity}
[cameras.cam0]
image = "/camera/image"
camera_info = "/camera/info"
T_body_camera = {identity}
[sessions.s01]
recording = "{recording}"
deformation = "free"
"""
