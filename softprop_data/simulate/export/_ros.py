"""ROS 1 bags and ROS 2 bags (sqlite3 or mcap storage) written through ``rosbags``, no ROS install needed.

Messages are the standard ones a ROS rig records: ``sensor_msgs/msg/Image`` (rgb8 colour, 16UC1
depth in depth units), ``sensor_msgs/msg/CompressedImage`` on ``<topic>/compressed``,
``sensor_msgs/msg/CameraInfo``, ``sensor_msgs/msg/PointCloud2`` and static extrinsics on
``/tf_static``, tracked poses as ``geometry_msgs/msg/PoseStamped``. ROS lengths are metres, so
translations and cloud points are divided by 1000. ``header.stamp`` and the bag time both carry
the message's own stamp.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from softprop_data.errors import ConversionError
from softprop_data.records.messages import (
    CameraInfoMessage,
    CloudMessage,
    DepthMessage,
    EncodedImage,
    ImageMessage,
    Message,
    PoseMessage,
    StreamSpec,
)
from softprop_data.simulate.export._common import SessionExporter, is_static_pose
from softprop_data.simulate.recording import RigDescription, SessionRecording

__all__ = ["ROS2_VERSION", "RosExporter", "quaternion_xyzw", "ros1_typestore", "ros2_typestore", "ros_topic"]

ROS2_VERSION: Literal[8] = 8
"""The rosbag2 metadata version written (read by ROS 2 Jazzy and newer, and by rosbags)."""

TF_STATIC = "/tf_static"
_TF_MESSAGE_ROS1 = "geometry_msgs/TransformStamped[] transforms\n"
_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
_STATIC_QOS = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    False,
)


def ros1_typestore() -> Any:
    """ROS 1 Noetic's types, plus ``tf2_msgs/msg/TFMessage``, which rosbags' Noetic store lacks."""
    store = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.types:
        store.register(get_types_from_msg(_TF_MESSAGE_ROS1, "tf2_msgs/msg/TFMessage"))
    return store


def ros2_typestore() -> Any:
    """ROS 2 Humble's types (the message definitions used here are the same in every ROS 2 release)."""
    return get_typestore(Stores.ROS2_HUMBLE)


def ros_topic(stream: str) -> str:
    """A stream name as a ROS topic: ``cam0/image`` -> ``/cam0/image`` (other characters become ``_``)."""
    parts = [re.sub(r"[^A-Za-z0-9_]", "_", part) for part in stream.split("/") if part]
    return "/" + "/".join(parts)


def quaternion_xyzw(rotation: npt.ArrayLike) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    quaternion = np.asarray(q) / np.linalg.norm(q)
    if quaternion[3] < 0:
        quaternion = -quaternion
    x, y, z, w = (float(value) for value in quaternion)
    return x, y, z, w


class RosExporter(SessionExporter):
    """One session as ``<session>.bag`` (ROS 1) or a ``<session>/`` rosbag2 folder (sqlite3 or mcap)."""

    def __init__(
        self,
        root: Path,
        session: SessionRecording,
        rig: RigDescription,
        fmt: Literal["rosbag1", "rosbag2", "mcap"],
    ) -> None:
        super().__init__(root, session, rig)
        self.ros1 = fmt == "rosbag1"
        self.store = ros1_typestore() if self.ros1 else ros2_typestore()
        self.types: dict[str, Any] = dict(self.store.types)
        self.path = root / self.recording
        self.writer: Rosbag1Writer | Rosbag2Writer
        if self.ros1:
            self.writer = Rosbag1Writer(self.path)
        else:
            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            self.writer = Rosbag2Writer(self.path, version=ROS2_VERSION, storage_plugin=plugin)
        self.connections: dict[tuple[str, str], Connection] = {}
        self.sequence: dict[str, int] = {}

    @property
    def recording(self) -> str:
        return f"{self.session.info.id}.bag" if self.ros1 else self.session.info.id

    def open(self) -> None:
        self.writer.open()

    def close(self) -> None:
        self.writer.close()

    def default_topic(self, spec: StreamSpec) -> tuple[str, str]:
        types = {
            "image": "sensor_msgs/msg/Image",
            "color": "sensor_msgs/msg/Image",
            "depth": "sensor_msgs/msg/Image",
            "cloud": "sensor_msgs/msg/PointCloud2",
            "camera_info": "sensor_msgs/msg/CameraInfo",
            "pose": "tf2_msgs/msg/TFMessage" if is_static_pose(spec) else "geometry_msgs/msg/PoseStamped",
        }
        topic = TF_STATIC if is_static_pose(spec) else ros_topic(spec.name)
        return self.claim(topic, spec, shared=is_static_pose(spec)), types[spec.kind]

    # -------------------------------------------------------------------------------------- messages

    def _connection(self, topic: str, msgtype: str, *, static: bool) -> Connection:
        connection = self.connections.get((topic, msgtype))
        if connection is None:
            if isinstance(self.writer, Rosbag1Writer):
                connection = self.writer.add_connection(
                    topic, msgtype, typestore=self.store, latching=1 if static else None
                )
            else:
                connection = self.writer.add_connection(
                    topic, msgtype, typestore=self.store, offered_qos_profiles=[_STATIC_QOS] if static else ()
                )
            self.connections[(topic, msgtype)] = connection
        return connection

    def _header(self, topic: str, time_ns: int, frame_id: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](
            sec=int(time_ns) // 1_000_000_000, nanosec=int(time_ns) % 1_000_000_000
        )
        if self.ros1:
            seq = self.sequence.get(topic, 0)
            self.sequence[topic] = seq + 1
            return self.types["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
        return self.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _image(self, header: Any, pixels: npt.NDArray[Any], encoding: str) -> Any:
        height, width = pixels.shape[:2]
        data = np.frombuffer(np.ascontiguousarray(pixels).tobytes(), dtype=np.uint8)
        return self.types["sensor_msgs/msg/Image"](
            header=header,
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=data.size // max(height, 1),
            data=data,
        )

    def _camera_info(self, header: Any, message: CameraInfoMessage) -> Any:
        info = message.info
        intrinsics = np.asarray(info.intrinsics, dtype=np.float64).reshape(3, 3)
        projection = np.zeros((3, 4))
        projection[:, :3] = intrinsics
        calibration = {
            "d": np.asarray(info.distortion, dtype=np.float64).reshape(-1),
            "k": intrinsics.reshape(-1),
            "r": np.eye(3).reshape(-1),
            "p": projection.reshape(-1),
        }
        if self.ros1:
            calibration = {key.upper(): value for key, value in calibration.items()}
        roi = self.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return self.types["sensor_msgs/msg/CameraInfo"](
            header=header,
            height=info.height,
            width=info.width,
            distortion_model=info.distortion_model,
            binning_x=0,
            binning_y=0,
            roi=roi,
            **calibration,
        )

    def _cloud(self, header: Any, message: CloudMessage) -> Any:
        points = np.asarray(message.points, dtype=np.float32).reshape(-1, 3)
        names = ["x", "y", "z"] + ([] if message.colors is None else ["rgb"])
        record = np.empty(len(points), dtype=np.dtype([(name, "<f4") for name in names]))
        metres = points / np.float32(1000.0)
        for axis, name in enumerate("xyz"):
            record[name] = metres[:, axis]
        if message.colors is not None:
            rgb = np.asarray(message.colors, dtype=np.uint32).reshape(-1, 3)
            packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
            record["rgb"] = packed.astype("<u4").view("<f4")
        field = self.types["sensor_msgs/msg/PointField"]
        fields = [field(name=name, offset=4 * index, datatype=_FLOAT32, count=1) for index, name in enumerate(names)]
        data = np.frombuffer(record.tobytes(), dtype=np.uint8)
        return self.types["sensor_msgs/msg/PointCloud2"](
            header=header,
            height=1,
            width=len(points),
            fields=fields,
            is_bigendian=False,
            point_step=record.dtype.itemsize,
            row_step=record.dtype.itemsize * len(points),
            data=data,
            is_dense=True,
        )

    def _transform(self, matrix: npt.NDArray[Any]) -> tuple[Any, Any]:
        translation = np.asarray(matrix, dtype=np.float64)[:3, 3] / 1000.0
        x, y, z, w = quaternion_xyzw(np.asarray(matrix)[:3, :3])
        quaternion = self.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)
        return [float(value) for value in translation], quaternion

    def _pose(self, header: Any, message: PoseMessage, static: bool) -> Any:
        (tx, ty, tz), rotation = self._transform(message.matrix)
        if static:
            vector = self.types["geometry_msgs/msg/Vector3"](x=tx, y=ty, z=tz)
            transform = self.types["geometry_msgs/msg/Transform"](translation=vector, rotation=rotation)
            stamped = self.types["geometry_msgs/msg/TransformStamped"](
                header=header, child_frame_id=message.child_frame, transform=transform
            )
            return self.types["tf2_msgs/msg/TFMessage"](transforms=[stamped])
        position = self.types["geometry_msgs/msg/Point"](x=tx, y=ty, z=tz)
        pose = self.types["geometry_msgs/msg/Pose"](position=position, orientation=rotation)
        return self.types["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)

    def write(self, message: Message, spec: StreamSpec) -> tuple[str, str]:
        static = is_static_pose(spec)
        topic, msgtype = self.default_topic(spec)
        if isinstance(message, ImageMessage) and isinstance(message.image, EncodedImage):
            topic, msgtype = self.claim(f"{topic}/compressed", spec), "sensor_msgs/msg/CompressedImage"
        frame_id = message.parent_frame if isinstance(message, PoseMessage) else message.frame_id
        header = self._header(topic, message.time_ns, frame_id)
        ros_message: Any
        if isinstance(message, ImageMessage):
            if isinstance(message.image, EncodedImage):
                data = np.frombuffer(message.image.data, dtype=np.uint8)
                ros_message = self.types[msgtype](header=header, format=message.image.encoding, data=data)
            else:
                ros_message = self._image(header, message.image, "rgb8")
        elif isinstance(message, DepthMessage):
            ros_message = self._image(header, np.asarray(message.depth, dtype="<u2"), "16UC1")
        elif isinstance(message, CameraInfoMessage):
            ros_message = self._camera_info(header, message)
        elif isinstance(message, CloudMessage):
            ros_message = self._cloud(header, message)
        elif isinstance(message, PoseMessage):
            ros_message = self._pose(header, message, static)
        else:  # pragma: no cover - the common checks refuse other records
            raise ConversionError(f"{self.where(message)}: cannot write {type(message).__name__} to a bag")
        if self.ros1:
            data = self.store.serialize_ros1(ros_message, msgtype)
        else:
            data = self.store.serialize_cdr(ros_message, msgtype)
        self.writer.write(self._connection(topic, msgtype, static=static), int(message.time_ns), data)
        return topic, msgtype
