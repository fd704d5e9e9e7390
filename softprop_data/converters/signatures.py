"""What a file is, from its content: the recordings softprop-data reads, and what the others look like.

Other tools name recordings as they please (``x.lcm``, ``lcmlog-2026-01-01.00``, ``data.log``, a bag
without ``.bag``, a bare ``nav2_turtlebot.mcap``), so a file is recognised by its first bytes, never
its name. ``rosbags`` picks its reader by suffix, so :func:`rosbags_alias` hands it a suffixed link
for a bag of another name.
"""

from __future__ import annotations

import sqlite3
import struct
import tempfile
import zipfile
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import h5py

from softprop_data.errors import ConversionError
from softprop_data.format.hdf5 import attribute_text
from softprop_data.format.schema import SCHEMA_NAME

__all__ = ["RecordingFormat", "RosbagsPath", "Signature", "read_signature", "rosbags_alias", "rosbags_suffix"]

RecordingFormat = Literal["rosbag1", "mcap", "sqlite3", "lcm"]

ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
LCM_SYNC = b"\xed\xa1\xda\x01"  # the event sync word 0xEDA1DA01, big-endian
SQLITE_MAGIC = b"SQLite format 3\x00"
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_HDF5_OFFSETS = (0, 512, 1024, 2048, 4096, 8192)  # an HDF5 superblock sits after a user block of 2^n bytes
_HEAD = 4096
_RECORDINGS: dict[bytes, tuple[RecordingFormat, str]] = {
    ROSBAG1_MAGIC: ("rosbag1", "a ROS 1 bag"),
    MCAP_MAGIC: ("mcap", "an MCAP file"),
    LCM_SYNC: ("lcm", "an LCM log"),
    SQLITE_MAGIC: ("sqlite3", "a SQLite database"),
}
_COMPRESSED = {  # magic -> (what, how to undo it)
    b"\x1f\x8b": ("a gzip-compressed file", "gunzip"),
    b"BZh": ("a bzip2-compressed file", "bunzip2"),
    b"\xfd7zXZ\x00": ("an xz-compressed file", "unxz"),
    b"\x28\xb5\x2f\xfd": ("a zstd-compressed file", "unzstd"),
    b"\x04\x22\x4d\x18": ("an lz4-compressed file", "unlz4"),
    b"7z\xbc\xaf\x27\x1c": ("a 7-Zip archive", "7z x"),
}
_READ = "softprop-data reads ROS 1 bags, ROS 2 bags (a folder with metadata.yaml, one .mcap or .db3 file), LCM logs"


@dataclass(frozen=True)
class Signature:
    """What a file's content says it is: a recording format, or ``None`` with what it looks like and what to do."""

    format: RecordingFormat | None
    looks_like: str  # "an MCAP file", "an empty file (zero bytes)", "a softprop dataset", ...
    advice: str = ""
    verdict: str = "not a recording"

    def refusal(self, path: Path) -> ConversionError:
        return ConversionError(f"{path}: this is {self.looks_like}, {self.verdict}; {self.advice}")


def read_signature(path: Path) -> Signature:
    """The signature of the file at ``path`` (which exists and is a file)."""
    try:
        with path.open("rb") as handle:
            head = handle.read(_HEAD)
    except OSError as error:
        return Signature(None, f"an unreadable file ({error.strerror})", "check the file's permissions")
    if not head:
        return Signature(None, "an empty file (zero bytes)", "copy the recording again from the recorder")
    for magic, (kind, what) in _RECORDINGS.items():
        if head.startswith(magic):
            return _checked(path, kind, what, head)
    return _cut(head) or _foreign(path, head)


def _checked(path: Path, kind: RecordingFormat, what: str, head: bytes) -> Signature:
    """A recording's signature, with the checks its magic alone does not make: MCAP profile, rosbag2 tables."""
    if kind == "mcap" and (profile := _mcap_profile(head)) not in (None, "ros2"):
        return Signature(
            None,
            f"an MCAP file of profile {profile!r}",
            "export the recording as a ROS 2 bag",
            "which softprop-data does not read (it reads MCAP files of ROS 2 messages, profile 'ros2')",
        )
    if kind == "sqlite3":
        tables = _sqlite_tables(path)
        if tables is None:
            return Signature(None, "a damaged SQLite database", "copy the bag again", "which cannot be read")
        if not {"topics", "messages"} <= set(tables):
            return Signature(
                None,
                f"a SQLite database without the rosbag2 tables 'topics' and 'messages' (it has "
                f"{', '.join(map(repr, tables)) or 'no tables'})",
                f"give the bag's .db3 file; {_READ}",
            )
    return Signature(kind, what)


def _mcap_profile(head: bytes) -> str | None:
    """The profile in an MCAP file's header record (opcode 0x01, then a length-prefixed string), if in ``head``."""
    start = len(MCAP_MAGIC)
    if len(head) < start + 13 or head[start] != 0x01:
        return None
    (size,) = struct.unpack_from("<I", head, start + 9)
    profile = head[start + 13 : start + 13 + size]
    return profile.decode("utf-8", "replace") if len(profile) == size else None


def _sqlite_tables(path: Path) -> list[str] | None:
    try:
        with closing(sqlite3.connect(f"{path.resolve().as_uri()}?immutable=1", uri=True)) as database:
            rows = database.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name").fetchall()
    except sqlite3.Error:
        return None
    return [str(row[0]) for row in rows]


def _cut(head: bytes) -> Signature | None:
    """A file shorter than a recording's magic that starts like one: a copy cut short."""
    if len(head) < 4:
        return None
    for magic, (_, what) in _RECORDINGS.items():
        if len(head) < len(magic) and magic.startswith(head):
            return Signature(
                None,
                f"a file cut short inside its header ({len(head)} bytes, the start of {what})",
                "copy the recording again from the recorder",
            )
    return None


def _foreign(path: Path, head: bytes) -> Signature:
    """What a file that is no recording looks like: a softprop dataset, HDF5, an archive, text, binary."""
    if any(head[offset : offset + len(HDF5_MAGIC)] == HDF5_MAGIC for offset in _HDF5_OFFSETS):
        return _hdf5(path)
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return _zip(path)
    for magic, (what, undo) in _COMPRESSED.items():
        if head.startswith(magic):
            return Signature(None, what, f"decompress it ({undo}) and give the recording inside")
    if len(head) > 262 and head[257:262] == b"ustar":
        return Signature(None, "a tar archive", "unpack it (tar -xf) and give the recording inside")
    if head.startswith(b"#ROSBAG V"):
        version = head[9:12].decode("ascii", "replace")
        return Signature(
            None, f"a ROS 1 bag of format {version}", "migrate it with rosbag fix", "which rosbags does not read"
        )
    text = _text(head)
    if text is not None:
        return Signature(None, f"a text file (it begins {text!r})", _text_advice(text))
    return Signature(None, f"an unknown binary file (it begins {head[:8].hex(' ')})", f"check the path; {_READ}")


def _hdf5(path: Path) -> Signature:
    try:
        with h5py.File(path, "r") as file:
            schema = attribute_text(file.attrs.get("schema", ""))
    except (OSError, ValueError):
        schema = ""
    if schema == SCHEMA_NAME:
        return Signature(
            None,
            "a softprop dataset",
            "convert reads recordings; see what the dataset holds with softprop-data info",
        )
    return Signature(None, "an HDF5 file", f"check the path; {_READ}")


def _zip(path: Path) -> Signature:
    try:
        with zipfile.ZipFile(path) as archive:
            names = [name for name in archive.namelist() if not name.endswith("/")]
    except (zipfile.BadZipFile, OSError, ValueError):
        names = []
    inside = f" holding {', '.join(names[:3])}{', ...' if len(names) > 3 else ''}" if names else ""
    return Signature(None, f"a ZIP archive{inside}", "unzip it and give the recording inside")


def _text(head: bytes) -> str | None:
    """The first line of ``head`` (up to 40 characters) where it is UTF-8 text, else None."""
    if b"\0" in head:
        return None
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as error:
        if error.start < len(head) - 3:  # not merely a character cut at the end of the head
            return None
        text = head[: error.start].decode("utf-8")
    lines = text.strip().splitlines()
    return lines[0][:40] if lines else ""


def _text_advice(first_line: str) -> str:
    if first_line.startswith("rosbag2_bagfile_information"):
        return "this is a ROS 2 bag's metadata.yaml: give the folder that holds it"
    return f"give the recording itself, not notes or a listing; {_READ}"


# ------------------------------------------------------------------------------------------ rosbags


def rosbags_suffix(kind: RecordingFormat) -> str:
    """The suffix by which ``rosbags`` picks the reader of a recording file of ``kind``."""
    suffixes = {"rosbag1": ".bag", "mcap": ".mcap", "sqlite3": ".db3"}
    if kind not in suffixes:
        raise ConversionError(f"{kind} files are not read through rosbags")
    return suffixes[kind]


@dataclass(frozen=True)
class RosbagsPath:
    """The path ``rosbags`` opens for a bag file, and the temporary folder of its link, removed by ``cleanup``."""

    path: Path
    folder: tempfile.TemporaryDirectory[str] | None = None

    def cleanup(self) -> None:
        if self.folder is not None:
            self.folder.cleanup()


def rosbags_alias(path: Path, kind: RecordingFormat) -> RosbagsPath:
    """A path to the bag file at ``path`` that ``rosbags`` accepts.

    A file already named with the suffix of its content is used as it is. Otherwise (or where its
    name would break SQLite's URI) it is linked, under the right suffix, from a new temporary folder.
    """
    suffix = rosbags_suffix(kind)
    if path.suffix == suffix and not set("?#%") & set(str(path)):
        return RosbagsPath(path)
    folder = tempfile.TemporaryDirectory(prefix="softprop-bag-")
    alias = Path(folder.name) / f"recording{suffix}"
    try:
        alias.symlink_to(path.resolve())
    except OSError as error:
        folder.cleanup()
        raise ConversionError(
            f"{path}: cannot link the recording under a {suffix} name for rosbags ({error.strerror}); "
            f"rename it to end in {suffix}"
        ) from None
    return RosbagsPath(alias, folder)
