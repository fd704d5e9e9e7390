"""The mapping file: how the topics of a recording become a softprop dataset.

A recording (ROS bags, LCM logs, raw capture folders) carries images, depth, calibration and
transforms, but not what they mean: which topic is which internal camera, where each camera
sits in the body, which view a depth topic belongs to, what body was recorded. ``mapping.toml``
beside the recordings says it. ``schemas/mapping-1.0.md`` specifies it and
``schemas/mapping-1.0.json`` is its JSON Schema. Matrices are 4x4, ``T_a_b`` maps points of frame
``b`` into frame ``a``, translations in millimetres, whatever unit the recording uses.

This module holds the mapping's records; ``mapping_reader.read_mapping`` reads and checks a
mapping file, ``mapping_writer.write_mapping`` writes one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.records.dataset import Registration
from softprop_data.records.messages import StreamKind

__all__ = [
    "DEFAULT_TOLERANCE_MS",
    "HSV_MAX",
    "INT64_MAX",
    "MAPPING_VERSION",
    "MAX_DEPTH_SCALE_MM",
    "MAX_GLOVES",
    "MAX_LENGTH_MM",
    "MAX_OFFSET_MS",
    "MAX_OUTLIER_NEIGHBOURS",
    "MAX_OUTLIER_STD_RATIO",
    "MAX_POINTS",
    "MAX_RATE_HZ",
    "MAX_TAG_ID",
    "MAX_TOLERANCE_MS",
    "MIN_RATE_HZ",
    "BodyMapping",
    "BodyPoseMapping",
    "CameraMapping",
    "CaptureMapping",
    "Deformation",
    "LengthUnit",
    "Matrix",
    "PoseSourceKind",
    "ProcessingMapping",
    "SessionMapping",
    "SourceKind",
    "SourceMapping",
    "Storage",
    "StreamMapping",
    "SyncMapping",
    "TagMapping",
    "ViewMapping",
    "default_sync",
]

MAPPING_VERSION = "1.0.0"
"""The version of the mapping format this module writes; it reads every 1.0.x."""

SourceKind = Literal["rosbag1", "rosbag2", "lcm", "raw", "deepsoro"]
Storage = Literal["sqlite3", "mcap"]
LengthUnit = Literal["mm", "m"]
Deformation = Literal["free", "compliant"]
PoseSourceKind = Literal["static", "tag"]
Matrix = npt.NDArray[np.float64]

DEFAULT_TOLERANCE_MS = 20.0

# The documented ranges of the mapping's numbers (schemas/mapping-1.0.md, "Ranges"): each bounds the
# work or memory a conversion spends, or keeps stamps and lengths in the range int64 and float32 hold.
INT64_MAX = 2**63 - 1
MAX_LENGTH_MM = 1e6  # 1 km: every length and translation
MAX_TOLERANCE_MS = 600_000.0  # 10 minutes
MAX_OFFSET_MS = 86_400_000.0  # one day, either way
MAX_RATE_HZ = 100_000.0
MIN_RATE_HZ = 0.001  # a non-zero nominal rate; its default tolerance (500 / rate) stays within the bound above
MAX_DEPTH_SCALE_MM = 1000.0  # 1 m per depth unit
MAX_OUTLIER_NEIGHBOURS = 100
MAX_OUTLIER_STD_RATIO = 100.0
MAX_POINTS = 1_000_000  # per cloud, after down-sampling; also the most points of the prototype and rest shape
MAX_GLOVES = 16
MAX_TAG_ID = 2**31 - 1
HSV_MAX = (179.0, 255.0, 255.0)  # OpenCV HSV: hue 0..179, saturation and value 0..255


@dataclass(frozen=True)
class SourceMapping:
    """What the recordings are: their kind (and rosbag2 storage), the unit of their lengths, their origin."""

    kind: SourceKind
    sha256: str  # of what the recordings were made from (for the simulator, its configuration)
    storage: Storage | None = None  # rosbag2 only
    length_unit: LengthUnit = "mm"  # translations of pose/transform messages and cloud points in the recording
    generator: str = ""
    rig_metadata: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CameraMapping:
    """An internal camera: the topics of its images and calibration, and T_body_camera (mm)."""

    name: str
    image: str
    camera_info: str
    T_body_camera: Matrix
    frame_id: str = ""


@dataclass(frozen=True)
class ProcessingMapping:
    """How a view's depth becomes a clean ground-truth cloud: crops, chroma key, outliers, size.

    Absent from a view, its depth is back-projected as it is: every valid pixel becomes a point.
    """

    range_mm: tuple[float, float] | None = None  # keep camera depths in [min, max]
    box_mm: Matrix | None = None  # (2, 3) min and max corners of a box in the body frame
    chroma_key: bool = True  # drop pixels whose registered colour is the curtain or a glove
    background_hsv: Matrix | None = None  # (2, 3) OpenCV HSV low and high of the curtain (default: green)
    glove_hsv: tuple[Matrix, ...] = ()  # (2, 3) HSV ranges of gloves; empty: the cleaning default
    outlier_neighbours: int = 20  # statistical outlier removal; 0 turns it off
    outlier_std_ratio: float = 2.0
    max_points: int = 4096  # every frame's cloud is down-sampled to at most this many points
    downsample: Literal["random", "voxel"] = "random"
    seed: int = 0


@dataclass(frozen=True)
class ViewMapping:
    """An external depth camera: its depth, colour, calibration (and cloud) topics, scale and T_world_view (mm)."""

    name: str
    depth: str
    camera_info: str
    T_world_view: Matrix
    registration: Registration
    depth_scale_mm: float = 1.0
    color: str | None = None
    cloud: str | None = None
    extrinsics: str | None = None  # the topic that also carries T_world_view in the recording, if any
    frame_id: str = ""
    processing: ProcessingMapping | None = None


@dataclass(frozen=True)
class TagMapping:
    """One fiducial tag on the body: its id and T_body_tag (mm)."""

    id: int
    T_body_tag: Matrix


@dataclass(frozen=True)
class BodyPoseMapping:
    """Where T_world_body comes from: a fixed matrix, or tags seen by the external colour cameras."""

    source: PoseSourceKind
    T_world_body: Matrix | None = None  # source == "static"
    family: str | None = None  # source == "tag", e.g. "tag36h11"
    size_mm: float | None = None  # source == "tag": the tags' black-square edge length
    tags: tuple[TagMapping, ...] = ()  # source == "tag"
    topic: str | None = None  # a tracked body pose in the recording, if any
    on_missing: Literal["drop", "mark"] = "drop"  # source == "tag": a frame where no tag is seen


@dataclass(frozen=True)
class BodyMapping:
    """The soft body: name, characteristic size, prototype file, normalization cube and pose source."""

    name: str
    size_mm: float
    prototype: str  # a PLY file, relative to the mapping file's folder
    normalization_center: Matrix  # (3,) mm
    normalization_scale: float  # mm
    pose: BodyPoseMapping
    rest_shape: str | None = None  # a PLY file (vertices and triangles), relative to the mapping file's folder


@dataclass(frozen=True)
class StreamMapping:
    """One stream as recorded: where it is (topic, channel or folder), its message type, kind and role."""

    name: str
    topic: str
    type: str
    kind: StreamKind
    role: str
    frame_id: str = ""
    rate_hz: float = 0.0  # nominal; 0 = static or unknown
    parent_frame: str | None = None  # pose streams
    child_frame: str | None = None  # pose streams


@dataclass(frozen=True)
class SessionMapping:
    """One recording session: its recording file or folder and its metadata."""

    id: str
    recording: str  # relative to the mapping file's folder
    deformation: Deformation
    operator: str = ""
    date: str = ""
    notes: str = ""
    metadata: Mapping[str, Any] = field(default_factory=dict)
    capture_metadata: Mapping[str, Any] = field(default_factory=dict)
    message_counts: Mapping[str, int] = field(default_factory=dict)  # stream name -> messages recorded


@dataclass(frozen=True)
class SyncMapping:
    """How to pair streams into frames: the reference topic and the largest stamp difference allowed."""

    reference: str
    tolerance_ms: float = DEFAULT_TOLERANCE_MS
    offsets_ms: Mapping[str, float] = field(default_factory=dict)  # topic -> ms added to its stamps before pairing


@dataclass(frozen=True)
class CaptureMapping:
    """The whole mapping file. Tuples keep their order: cameras stack, views decode, sessions run in it."""

    source: SourceMapping
    body: BodyMapping
    cameras: tuple[CameraMapping, ...]
    views: tuple[ViewMapping, ...]
    sessions: tuple[SessionMapping, ...]
    sync: SyncMapping
    streams: tuple[StreamMapping, ...] = ()
    version: str = MAPPING_VERSION


def default_sync(cameras: tuple[CameraMapping, ...], streams: tuple[StreamMapping, ...]) -> SyncMapping:
    """The first camera's image topic, with half its nominal period as tolerance (20 ms when unknown)."""
    reference = cameras[0].image
    rates = [stream.rate_hz for stream in streams if stream.topic == reference and stream.rate_hz > 0]
    return SyncMapping(reference, 500.0 / rates[0] if rates else DEFAULT_TOLERANCE_MS)
