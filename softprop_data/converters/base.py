"""What every source reader provides: its topics (or channels, or stream folders) and its messages.

A reader knows its recording format and nothing of HDF5. It turns each message into a
``softprop_data.records.messages`` record whose ``stream`` is the topic it came from, with lengths
converted to millimetres. The conversion (``softprop_data.converters.pipeline``) maps topics to
cameras and views with the mapping file, synchronises, assembles frames and writes.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Literal

from softprop_data.errors import ConversionError
from softprop_data.records.messages import CameraInfo, CameraInfoMessage, Message

__all__ = ["BadMessage", "OnError", "ReaderOptions", "SourceReader", "TopicInfo", "sha256_of_paths"]

OnError = Literal["fail", "skip"]


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a recording, as ``convert --inspect`` lists it."""

    topic: str
    type: str  # e.g. "sensor_msgs/msg/Image", "softprop.image_t", "raw:image"
    count: int
    first_ns: int | None
    last_ns: int | None

    @property
    def rate_hz(self) -> float:
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return 0.0
        return (self.count - 1) / ((self.last_ns - self.first_ns) / 1e9)


@dataclass(frozen=True)
class BadMessage:
    """A message skipped under ``on_error="skip"``: where it was and why."""

    source: str
    topic: str
    time_ns: int | None
    reason: str


@dataclass(frozen=True)
class ReaderOptions:
    """How to read: the recording's length unit (ROS uses metres), and what to do with bad messages."""

    length_unit: Literal["m", "mm"] = "mm"
    on_error: OnError = "fail"
    report: Callable[[BadMessage], None] | None = None  # told of each skipped message


class SourceReader(ABC):
    """One recording (a bag, a log, a capture folder). Use as a context manager."""

    kind: str  # the softprop source_kind it produces: rosbag1, rosbag2, lcm, raw, deepsoro

    def __init__(self, path: Path, options: ReaderOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or ReaderOptions()

    def __enter__(self) -> SourceReader:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:  # noqa: B027 - most readers hold nothing open between calls
        """Release open files."""

    @abstractmethod
    def topics(self) -> list[TopicInfo]:
        """Every topic with its type, message count and time span (stamps, ns)."""

    @abstractmethod
    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        """The messages of ``topics`` in recording order, each record's ``stream`` set to its topic.

        Raises ``ConversionError`` naming the file and topic for anything it cannot decode,
        unless ``options.on_error == "skip"``, where the message is reported and left out.
        """

    def first_camera_infos(self, topics: Collection[str]) -> dict[str, CameraInfo]:
        """The first camera info on each topic, reading only as far as it takes to find them all."""
        infos: dict[str, CameraInfo] = {}
        for message in self.messages(sorted(topics)):
            if isinstance(message, CameraInfoMessage) and message.stream not in infos:
                infos[message.stream] = message.info
                if len(infos) == len(set(topics)):
                    break
        return infos

    def check_known(
        self, wanted: Collection[str], known: Sequence[str], *, noun: str, where: str, none: str, hint: str = ""
    ) -> None:
        """Refuse topics the recording does not hold: ``{path}: no {noun} 'a', 'b' in {where}; it has ...``."""
        missing = [topic for topic in wanted if topic not in known]
        if missing:
            raise ConversionError(
                f"{self.path}: no {noun} {', '.join(map(repr, missing))} in {where}; it has "
                f"{', '.join(known) or none}; fix the mapping's topics{hint}"
            )

    def sha256(self) -> str:
        """sha256 over the recording's files (names and bytes), for the dataset's ``source_sha256``."""
        return sha256_of_paths([self.path])


def sha256_of_paths(paths: Collection[Path]) -> str:
    """A sha256 over files and folders: each file's path relative to its root, then its bytes, sorted."""
    digest = hashlib.sha256()
    for root in sorted(Path(path) for path in paths):
        files = [root] if root.is_file() else sorted(item for item in root.rglob("*") if item.is_file())
        for file in files:
            name = file.name if file == root else str(file.relative_to(root))
            digest.update(name.encode("utf-8") + b"\0")
            with file.open("rb") as handle:
                for block in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(block)
    return digest.hexdigest()
