"""A tree of rigid transforms between named frames, as tf keeps them: static edges and timestamped edges.

Edges are ``T_parent_child`` (4x4, mm, ``x_parent = T_parent_child @ x_child``). ``lookup`` chains
them through any path, inverting edges walked from child to parent. A timestamped edge is
interpolated between the two samples around the asked time (translation linearly, rotation by
slerp) and held at its first or last sample outside them.
"""

from __future__ import annotations

import bisect
import itertools
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.errors import ConversionError
from softprop_data.records.messages import PoseMessage

__all__ = ["TransformTree", "invert_rigid", "matrix_from_quaternion"]

Matrix = npt.NDArray[np.float64]


@dataclass
class _Edge:
    """One parent-child link: a fixed matrix, or samples sorted by time."""

    parent: str
    child: str
    static: Matrix | None = None
    times: list[int] = field(default_factory=list)
    matrices: list[Matrix] = field(default_factory=list)

    def add(self, matrix: Matrix, time_ns: int | None) -> None:
        if (self.static is not None and time_ns is not None) or (self.times and time_ns is None):
            raise ConversionError(
                f"frames {self.parent!r} and {self.child!r} are linked both by a static and by a timestamped "
                "transform; keep one of them"
            )
        if time_ns is None:
            self.static = matrix
            return
        index = bisect.bisect_left(self.times, time_ns)
        if index < len(self.times) and self.times[index] == time_ns:
            self.matrices[index] = matrix
        else:
            self.times.insert(index, time_ns)
            self.matrices.insert(index, matrix)

    def at(self, time_ns: int | None) -> Matrix:
        """T_parent_child at ``time_ns`` (any time for a static edge)."""
        if self.static is not None:
            return self.static
        if time_ns is None:
            raise ConversionError(
                f"the transform from {self.parent!r} to {self.child!r} changes over time; give lookup a time_ns"
            )
        after = bisect.bisect_left(self.times, time_ns)
        if after == 0:
            return self.matrices[0]
        if after == len(self.times):
            return self.matrices[-1]
        before = after - 1
        fraction = (time_ns - self.times[before]) / (self.times[after] - self.times[before])
        return _interpolate(self.matrices[before], self.matrices[after], fraction)


class TransformTree:
    """Frames linked by static and timestamped transforms; ``lookup`` gives T_target_source at a time."""

    def __init__(self) -> None:
        self._edges: dict[tuple[str, str], _Edge] = {}
        self._neighbours: dict[str, set[str]] = {}

    def add_static(self, parent: str, child: str, T_parent_child: npt.ArrayLike) -> None:
        """A transform that never changes (``/tf_static``, a calibrated extrinsic)."""
        self._add(parent, child, T_parent_child, None)

    def add(self, parent: str, child: str, T_parent_child: npt.ArrayLike, time_ns: int) -> None:
        """One sample of a moving transform (``/tf``, a tracked pose) at ``time_ns``."""
        self._add(parent, child, T_parent_child, int(time_ns))

    def add_pose(self, message: PoseMessage, *, static: bool = False) -> None:
        """A ``PoseMessage``'s T_parent_child, as a static edge or as a sample at its stamp."""
        self._add(message.parent_frame, message.child_frame, message.matrix, None if static else message.time_ns)

    def add_poses(self, messages: Iterable[PoseMessage], *, static: bool = False) -> None:
        for message in messages:
            self.add_pose(message, static=static)

    @property
    def frames(self) -> frozenset[str]:
        return frozenset(self._neighbours)

    def lookup(self, target: str, source: str, time_ns: int | None = None) -> Matrix:
        """T_target_source (``x_target = T @ x_source``) through the shortest chain of edges.

        ``time_ns`` is needed where the chain has a timestamped edge. Raises ``ConversionError``
        naming both frames when no chain links them.
        """
        result = np.eye(4)
        path = self._path(target, source)
        for near, far in itertools.pairwise(path):
            edge = self._edges.get((near, far))
            if edge is not None:
                result = result @ edge.at(time_ns)
            else:
                result = result @ invert_rigid(self._edges[(far, near)].at(time_ns))
        return result

    def _add(self, parent: str, child: str, matrix: npt.ArrayLike, time_ns: int | None) -> None:
        transform = _rigid(matrix, parent, child)
        if parent == child:
            raise ConversionError(f"a transform from frame {parent!r} to itself was given; drop it")
        if (child, parent) in self._edges:
            parent, child, transform = child, parent, invert_rigid(transform)
        edge = self._edges.setdefault((parent, child), _Edge(parent, child))
        edge.add(transform, time_ns)
        self._neighbours.setdefault(parent, set()).add(child)
        self._neighbours.setdefault(child, set()).add(parent)

    def _path(self, target: str, source: str) -> list[str]:
        """The frames from ``target`` to ``source``, breadth first (fewest edges)."""
        previous: dict[str, str | None] = {target: None}
        queue = deque([target])
        while queue:
            frame = queue.popleft()
            if frame == source:
                path = [frame]
                while (back := previous[path[-1]]) is not None:
                    path.append(back)
                return path[::-1]
            for neighbour in sorted(self._neighbours.get(frame, ())):
                if neighbour not in previous:
                    previous[neighbour] = frame
                    queue.append(neighbour)
        known = ", ".join(sorted(self._neighbours)) or "none"
        raise ConversionError(
            f"no chain of transforms links frame {source!r} to frame {target!r} (known frames: {known}); "
            "add the missing transform to the recording or the mapping"
        )


def _rigid(matrix: npt.ArrayLike, parent: str, child: str) -> Matrix:
    array = np.asarray(matrix, dtype=np.float64)
    if array.shape != (4, 4) or not np.all(np.isfinite(array)):
        raise ConversionError(
            f"the transform from {parent!r} to {child!r} is not a finite 4x4 matrix (shape {array.shape})"
        )
    return array


def invert_rigid(matrix: npt.ArrayLike) -> Matrix:
    """The inverse of a rigid 4x4 transform, exactly: (R, t) -> (R^T, -R^T t)."""
    rigid = np.asarray(matrix, dtype=np.float64)
    rotation = rigid[:3, :3]
    inverse = np.eye(4)
    inverse[:3, :3] = rotation.T
    inverse[:3, 3] = -rotation.T @ rigid[:3, 3]
    return inverse


def _interpolate(first: Matrix, second: Matrix, fraction: float) -> Matrix:
    result = np.eye(4)
    result[:3, 3] = (1.0 - fraction) * first[:3, 3] + fraction * second[:3, 3]
    result[:3, :3] = _rotation(_slerp(_quaternion(first[:3, :3]), _quaternion(second[:3, :3]), fraction))
    return result


def _slerp(first: npt.NDArray[Any], second: npt.NDArray[Any], fraction: float) -> npt.NDArray[np.float64]:
    cosine = float(np.dot(first, second))
    if cosine < 0.0:  # q and -q are the same rotation; take the short way round
        second, cosine = -second, -cosine
    if cosine > 0.9995:
        blend = first + fraction * (second - first)
    else:
        angle = np.arccos(cosine)
        blend = (np.sin((1.0 - fraction) * angle) * first + np.sin(fraction * angle) * second) / np.sin(angle)
    return np.asarray(blend / np.linalg.norm(blend), dtype=np.float64)


def _quaternion(rotation: Matrix) -> npt.NDArray[np.float64]:
    """(w, x, y, z) of a rotation matrix."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4]
    quaternion = np.asarray(q, dtype=np.float64)
    return np.asarray(quaternion / np.linalg.norm(quaternion), dtype=np.float64)


def matrix_from_quaternion(quaternion_xyzw: npt.ArrayLike, translation: npt.ArrayLike = (0.0, 0.0, 0.0)) -> Matrix:
    """The 4x4 rigid transform of a quaternion (x, y, z, w, as ROS orders it; normalised here) and a translation."""
    x, y, z, w = np.asarray(quaternion_xyzw, dtype=np.float64)
    matrix = np.eye(4)
    matrix[:3, :3] = _rotation(np.array([w, x, y, z]) / np.linalg.norm([w, x, y, z]))
    matrix[:3, 3] = np.asarray(translation, dtype=np.float64)
    return matrix


def _rotation(quaternion: npt.NDArray[np.float64]) -> Matrix:
    """The rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
