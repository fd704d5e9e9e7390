"""LCM event logs (``lcm-logger`` files), read event by event with every header checked (``lcm_log``).

Events of the project's own types (``schemas/lcm/``, ``softprop_data.lcmtypes.softprop``) become
capture records: the stream is the channel name (``CAM0_IMAGE``) and the stamp is the message's
``timestamp_ns``. Each event is matched to its type by the 8-byte fingerprint that starts its
data, so a channel's name says nothing about its type. Other types can be listed and decoded
for inspection from their ``.lcm`` definitions (``type_paths``), which ``lcm-gen`` turns into
Python modules in a temporary folder.
"""

from __future__ import annotations

import importlib
import io
import shutil
import struct
import subprocess
import sys
import tempfile
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import lcm
import numpy as np

from softprop_data.converters.base import BadMessage, ReaderOptions, SourceReader, TopicInfo
from softprop_data.converters.lcm_log import Damage, LogEvent, read_log
from softprop_data.errors import ConversionError
from softprop_data.lcmtypes.softprop import camera_info_t, cloud_t, depth_t, image_t, pose_t
from softprop_data.records.messages import (
    CameraInfo,
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
)

__all__ = ["LcmEvent", "LcmLogReader", "find_lcm_gen", "load_lcm_types"]

_SOFTPROP_TYPES: tuple[type[Any], ...] = (image_t, depth_t, camera_info_t, cloud_t, pose_t)
_MM_PER_UNIT = {"m": 1000.0, "mm": 1.0}
_LCM_GEN_SECONDS = 120
_SAID_CHARACTERS = 300  # of lcm-gen's complaint, folded onto the one line of the error
_FIX = "record the channel again, or convert with on_error='skip' to leave the event out"


@dataclass(frozen=True)
class LcmEvent:
    """One event decoded with its generated type (softprop or user-defined), for inspection."""

    channel: str
    event_number: int
    utime: int  # the event time, microseconds
    type: str  # e.g. "pronto.joint_state_t"
    message: Any  # the lcm-gen object


@dataclass
class _Channel:
    fingerprints: list[bytes]
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, time_ns: int) -> None:
        self.count += 1
        self.first_ns = time_ns if self.first_ns is None else min(self.first_ns, time_ns)
        self.last_ns = time_ns if self.last_ns is None else max(self.last_ns, time_ns)


def find_lcm_gen() -> Path:
    """The ``lcm-gen`` program: beside the Python interpreter (the lcm wheel installs it there), else on PATH."""
    for candidate in (Path(sys.executable).parent / "lcm-gen", Path(lcm.LCM_BIN_DIR) / "lcm-gen"):
        if candidate.is_file():
            return candidate
    found = shutil.which("lcm-gen")
    if found is None:
        raise ConversionError(
            "lcm-gen is not installed (beside the Python interpreter or on PATH); "
            "install the lcm wheel (pip install lcm) to read user LCM types"
        )
    return Path(found)


def _fingerprint(kind: type[Any]) -> bytes:
    return bytes(kind._get_packed_fingerprint())


def _type_name(kind: type[Any]) -> str:
    package = kind.__module__.rsplit(".", 2)
    return f"{package[-2]}.{kind.__name__}" if len(package) > 1 else kind.__name__


def _definition_files(paths: Sequence[Path]) -> list[Path]:
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            files += sorted(path.rglob("*.lcm"))
        elif path.is_file():
            files.append(path)
        else:
            raise ConversionError(f"{path}: no such LCM type definition file or folder; check type_paths")
    if not files:
        raise ConversionError(f"no .lcm files in {', '.join(map(str, paths))}; pass the folders of the definitions")
    return files


def _import_isolated(folder: Path) -> list[ModuleType]:
    """Import the top-level modules lcm-gen wrote into ``folder``, leaving ``sys.modules`` as it was."""
    names = sorted({path.stem for path in folder.iterdir() if path.is_dir() or path.suffix == ".py"})
    mine = [key for key in sys.modules if key.split(".")[0] in names]
    saved = {key: sys.modules.pop(key) for key in mine}
    sys.path.insert(0, str(folder))
    try:
        return [importlib.import_module(name) for name in names]
    finally:
        sys.path.remove(str(folder))
        for key in [key for key in sys.modules if key.split(".")[0] in names]:
            del sys.modules[key]  # the generated code keeps its own references to the modules it imported
        sys.modules.update(saved)
        importlib.invalidate_caches()


def _generated_types(modules: list[ModuleType]) -> list[type[Any]]:
    found: list[type[Any]] = []
    for module in modules:
        for value in vars(module).values():
            if isinstance(value, type) and hasattr(value, "_get_packed_fingerprint"):
                found.append(value)
            elif isinstance(value, ModuleType) and value.__name__.startswith(module.__name__ + "."):
                found += [kind for kind in _generated_types([value]) if kind not in found]
    return found


def load_lcm_types(paths: Sequence[Path]) -> dict[bytes, type[Any]]:
    """Generate Python types from ``.lcm`` definitions with lcm-gen; fingerprint -> type."""
    files = _definition_files(paths)
    generator = find_lcm_gen()
    named = ", ".join(map(str, files))
    with tempfile.TemporaryDirectory(prefix="softprop-lcm-") as folder:
        command = [str(generator), "-p", "--ppath", folder, *map(str, files)]
        try:
            result = subprocess.run(command, capture_output=True, check=False, timeout=_LCM_GEN_SECONDS)
        except (OSError, subprocess.TimeoutExpired) as error:
            raise ConversionError(f"lcm-gen could not run on {named} ({error}); check the lcm install") from None
        if result.returncode != 0:
            said = (result.stderr or result.stdout).decode("utf-8", "replace")
            printable = "".join(letter if letter.isprintable() else " " for letter in said)
            problem = " ".join(printable.split())[:_SAID_CHARACTERS] or f"exit status {result.returncode}"
            raise ConversionError(f"{named}: lcm-gen cannot read these type definitions ({problem}); fix them")
        return {_fingerprint(kind): kind for kind in _generated_types(_import_isolated(Path(folder)))}


class LcmLogReader(SourceReader):
    """One LCM log. ``type_paths``: ``.lcm`` files or folders of further types, for ``topics`` and ``decode_all``."""

    kind = "lcm"

    def __init__(self, path: Path, options: ReaderOptions | None = None, *, type_paths: Sequence[Path] = ()) -> None:
        super().__init__(path, options)
        self._types = load_lcm_types(type_paths) if type_paths else {}
        self._types.update({_fingerprint(kind): kind for kind in _SOFTPROP_TYPES})
        self._channels: dict[str, _Channel] | None = None
        self._reported: set[int] = set()

    # -- reading events --------------------------------------------------------------------

    def _events(self) -> Iterator[LogEvent]:
        """Every event in file order; damage (a gap, a bad header, a cut end) is reported where it starts."""
        if not self.path.is_file():
            raise ConversionError(f"{self.path}: no such LCM log; check the mapping's session recording path")
        try:
            for item in read_log(self.path):
                if isinstance(item, Damage):
                    self._bad(
                        "",
                        None,
                        f"{self.path}: the LCM log is truncated or damaged at byte {item.position} ({item.reason}); "
                        "record it again or cut it at the last good event",
                        key=item.position,
                    )
                    continue
                yield item
        except OSError as error:
            raise ConversionError(f"{self.path}: cannot read the LCM log ({error.strerror}); check the file") from None

    def _bad(self, channel: str, time_ns: int | None, reason: str, *, key: int | None = None) -> None:
        """Raise, or under on_error="skip" report (once per ``key``) and go on."""
        if self.options.on_error == "fail":
            raise ConversionError(reason)
        if key is not None:
            if key in self._reported:
                return
            self._reported.add(key)
        if self.options.report is not None:
            self.options.report(BadMessage(str(self.path), channel, time_ns, reason))

    # -- listing ---------------------------------------------------------------------------

    def _stamp(self, event: LogEvent, kind: type[Any] | None) -> int:
        if kind in _SOFTPROP_TYPES and len(event.data) >= 24:
            return int(struct.unpack_from(">q", event.data, 16)[0])  # after the fingerprint and utime
        if kind is not None:
            try:
                message = kind.decode(event.data)
            except Exception:  # undecodable: decode_all says why; the listing falls back to the event time
                return event.timestamp * 1000
            for field, scale in (("timestamp_ns", 1), ("utime", 1000)):
                value = getattr(message, field, None)
                if isinstance(value, int):
                    return value * scale
        return event.timestamp * 1000

    def _scan(self) -> dict[str, _Channel]:
        if self._channels is None:
            channels: dict[str, _Channel] = {}
            for event in self._events():
                fingerprint = event.data[:8]
                channel = channels.setdefault(event.channel, _Channel([]))
                if fingerprint not in channel.fingerprints:
                    channel.fingerprints.append(fingerprint)
                channel.add(self._stamp(event, self._types.get(fingerprint)))
            self._channels = channels
        return self._channels

    def _describe(self, fingerprint: bytes) -> str:
        kind = self._types.get(fingerprint)
        return _type_name(kind) if kind is not None else f"unknown (fingerprint 0x{fingerprint.hex()})"

    def topics(self) -> list[TopicInfo]:
        """Each channel with its type (``unknown (fingerprint 0x...)`` without a definition), count and span."""
        return [
            TopicInfo(
                name,
                ", ".join(map(self._describe, channel.fingerprints)),
                channel.count,
                channel.first_ns,
                channel.last_ns,
            )
            for name, channel in self._scan().items()
        ]

    def _check_channels(self, channels: Collection[str], *, softprop_only: bool) -> None:
        known = self._scan()
        self.check_known(channels, sorted(known), noun="channel", where="the LCM log", none="no events")
        if not softprop_only:
            return
        for channel in channels:
            fingerprints = known[channel].fingerprints
            foreign = [key for key in fingerprints if self._types.get(key) not in _SOFTPROP_TYPES]
            if not foreign or (self.options.on_error == "skip" and len(foreign) < len(fingerprints)):
                continue  # under skip, the events of foreign fingerprints are left out one by one
            if len(foreign) < len(fingerprints):
                raise ConversionError(
                    f"{self.path}: channel {channel!r} also holds events of {self._describe(foreign[0])} "
                    "(damaged, or another type); convert with on_error='skip' to leave them out"
                )
            raise ConversionError(
                f"{self.path}: channel {channel!r} holds {self._describe(foreign[0])}, not a softprop.*_t type "
                "(schemas/lcm/); only those convert, so map a channel of the project's types"
            )

    # -- decoding --------------------------------------------------------------------------

    def decode_all(self, channels: Collection[str] | None = None) -> Iterator[LcmEvent]:
        """Decode every event (of ``channels``, else all) with its type; ``ConversionError`` for any that fails."""
        if channels is not None:
            self._check_channels(channels, softprop_only=False)
        return self._decoded(channels)

    def _decoded(self, channels: Collection[str] | None) -> Iterator[LcmEvent]:
        for event in self._events():
            if channels is not None and event.channel not in channels:
                continue
            kind = self._types.get(event.data[:8])
            where = f"{self.path}: event {event.eventnum} on channel {event.channel!r}"
            if kind is None:
                self._bad(
                    event.channel,
                    event.timestamp * 1000,
                    f"{where}: no known type has fingerprint 0x{event.data[:8].hex()}; "
                    "pass its .lcm definition in type_paths",
                )
                continue
            message = self._decode(event, kind, where)
            if message is not None:
                yield LcmEvent(event.channel, event.eventnum, event.timestamp, _type_name(kind), message)

    def _decode(self, event: LogEvent, kind: type[Any], where: str) -> Any:
        buffer = io.BytesIO(event.data)
        try:
            message = kind.decode(buffer)
        except Exception as error:  # generated code: struct.error, ValueError, and whatever bad lengths cause
            self._bad(
                event.channel, event.timestamp * 1000, f"{where}: cannot decode {_type_name(kind)} ({error}); {_FIX}"
            )
            return None
        if buffer.tell() != len(event.data):
            reason = f"{len(event.data) - buffer.tell()} bytes left after decoding {_type_name(kind)}"
            self._bad(event.channel, event.timestamp * 1000, f"{where}: {reason}; {_FIX}")
            return None
        return message

    def messages(self, topics: Collection[str]) -> Iterator[Message]:
        """The records of channels ``topics`` (softprop types only) in log order."""
        self._check_channels(topics, softprop_only=True)
        return self._records(topics, _MM_PER_UNIT[self.options.length_unit])

    def _records(self, topics: Collection[str], scale: float) -> Iterator[Message]:
        for event in self._events():
            if event.channel not in topics:
                continue
            kind = self._types.get(event.data[:8])
            where = f"{self.path}: event {event.eventnum} on channel {event.channel!r}"
            if kind is None or kind not in _SOFTPROP_TYPES:
                reason = f"{where}: {self._describe(event.data[:8])} is not a softprop.*_t type; {_FIX}"
                self._bad(event.channel, event.timestamp * 1000, reason)
                continue
            decoded = self._decode(event, kind, where)
            if decoded is None:
                continue
            try:
                record = _record(event.channel, decoded, scale)
            except ValueError as error:
                self._bad(event.channel, int(decoded.timestamp_ns), f"{where}: {error}; {_FIX}")
                continue
            yield record


def _array(data: bytes, dtype: str, shape: tuple[int, ...], what: str) -> np.ndarray[Any, Any]:
    expected = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if len(data) != expected:
        raise ValueError(f"{what} has {len(data)} bytes, not the {expected} its size {shape} needs")
    array: np.ndarray[Any, Any] = np.frombuffer(data, dtype=dtype).reshape(shape).copy()
    return array


def _record(channel: str, message: Any, scale: float) -> Message:
    """A decoded softprop.*_t as a capture record, lengths times ``scale`` (mm per recorded unit)."""
    time_ns = int(message.timestamp_ns)
    if isinstance(message, image_t):
        if message.encoding in ("jpeg", "png"):
            encoding: Literal["jpeg", "png"] = "jpeg" if message.encoding == "jpeg" else "png"
            return ImageMessage(channel, time_ns, message.frame_id, EncodedImage(bytes(message.data), encoding))
        if message.encoding != "rgb8":
            raise ValueError(f"image encoding {message.encoding!r} is not rgb8, jpeg or png")
        pixels = _array(message.data, "u1", (message.height, message.width, 3), "the rgb8 image")
        return ImageMessage(channel, time_ns, message.frame_id, pixels)
    if isinstance(message, depth_t):
        shape = (message.height, message.width)
        if message.encoding == "32FC1":  # float metres, as ROS writes it (REP 118): the scale is the metre
            metres = _array(message.data, "<f4", shape, "the 32FC1 depth").astype(np.float32)
            metres[~np.isfinite(metres)] = 0.0  # NaN and +-inf mean no return
            return DepthMessage(channel, time_ns, message.frame_id, metres, 1000.0)
        if message.encoding != "16UC1":
            raise ValueError(f"depth encoding {message.encoding!r} is not 16UC1 or 32FC1")
        depth = _array(message.data, "<u2", shape, "the 16UC1 depth").astype(np.uint16)
        return DepthMessage(channel, time_ns, message.frame_id, depth, float(message.depth_scale_mm))
    if isinstance(message, camera_info_t):
        info = CameraInfo(
            int(message.width),
            int(message.height),
            np.asarray(message.intrinsics, dtype=np.float64).reshape(3, 3),
            np.asarray(message.distortion, dtype=np.float64),
            message.distortion_model,
        )
        return CameraInfoMessage(channel, time_ns, message.frame_id, info)
    if isinstance(message, cloud_t):
        points = np.asarray(message.xyz, dtype=np.float32)
        if points.size != 3 * message.num_points:
            raise ValueError(f"the cloud has {points.size} coordinates for {message.num_points} points")
        colors = _array(message.rgb, "u1", (message.num_points, 3), "the cloud colours") if message.rgb else None
        return CloudMessage(channel, time_ns, message.frame_id, points.reshape(-1, 3) * np.float32(scale), colors)
    matrix = np.asarray(message.matrix, dtype=np.float64).reshape(4, 4)
    matrix[:3, 3] *= scale
    return PoseMessage(channel, time_ns, message.parent_frame, message.child_frame, matrix)
