"""A small binary PLY writer and reader for point sets, meshes and coloured clouds (mm).

It writes ``binary_little_endian`` PLY 1.0 with float ``x y z`` vertices, optional uchar
``red green blue`` vertex colours and optional triangle faces (``uchar`` count, ``int``
indices), the subset every PLY tool reads. It reads back exactly that subset, so float32
coordinates round-trip bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from softprop_data.errors import SchemaError

__all__ = ["PlyData", "read_ply", "write_ply"]

_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
_COLOURED_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
_FACE = np.dtype([("count", "u1"), ("indices", "<i4", (3,))])


@dataclass(frozen=True)
class PlyData:
    """What a PLY file holds: (N, 3) float32 points, optional (N, 3) uint8 colours and (T, 3) int32 faces."""

    points: npt.NDArray[np.float32]
    colors: npt.NDArray[np.uint8] | None = None
    faces: npt.NDArray[np.int32] | None = None


def write_ply(
    path: Path,
    points: npt.ArrayLike,
    *,
    colors: npt.ArrayLike | None = None,
    faces: npt.ArrayLike | None = None,
) -> None:
    """Write points (mm, stored as float32), with optional per-point RGB and triangles, to ``path``."""
    xyz = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    header = ["ply", "format binary_little_endian 1.0", "comment softprop-data, lengths in mm"]
    header += [f"element vertex {len(xyz)}", "property float x", "property float y", "property float z"]
    if colors is not None:
        rgb = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        if len(rgb) != len(xyz):
            raise SchemaError(f"{path}: {len(rgb)} colours for {len(xyz)} points; give one RGB triple per point")
        vertices = np.empty(len(xyz), dtype=_COLOURED_VERTEX)
        for axis, name in enumerate(("red", "green", "blue")):
            vertices[name] = rgb[:, axis]
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    else:
        vertices = np.empty(len(xyz), dtype=_VERTEX)
    for axis, name in enumerate("xyz"):
        vertices[name] = xyz[:, axis]
    triangles = None
    if faces is not None:
        triangles = np.empty(len(np.asarray(faces).reshape(-1, 3)), dtype=_FACE)
        triangles["count"] = 3
        triangles["indices"] = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
        header += [f"element face {len(triangles)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    with path.open("wb") as stream:
        stream.write(("\n".join(header) + "\n").encode("ascii"))
        stream.write(vertices.tobytes())
        if triangles is not None:
            stream.write(triangles.tobytes())


def read_ply(path: Path) -> PlyData:
    """Read a PLY file written by :func:`write_ply` (or any tool writing the same subset)."""
    try:
        content = path.read_bytes()
    except OSError as error:
        raise SchemaError(f"{path}: cannot read the PLY file ({error.strerror}); check the path") from error
    end = content.find(b"end_header\n")
    if not content.startswith(b"ply\n") or end < 0:
        raise SchemaError(f"{path}: not a PLY file (no 'ply' magic or 'end_header'); write it with write_ply")
    lines = content[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise SchemaError(f"{path}: only binary_little_endian PLY is read; convert the file (e.g. with open3d)")
    elements: list[tuple[str, int, list[str]]] = []
    for line in lines:
        words = line.split()
        if words[:1] == ["element"] and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"] and elements:
            elements[-1][2].append(" ".join(words[1:]))
    try:
        return _read_elements(path, memoryview(content)[end + len(b"end_header\n") :], elements)
    except ValueError as error:
        raise SchemaError(f"{path}: the PLY file is shorter than its header says ({error}); write it again") from None


def _read_elements(path: Path, body: memoryview, elements: list[tuple[str, int, list[str]]]) -> PlyData:
    points: npt.NDArray[np.float32] = np.zeros((0, 3), dtype=np.float32)
    colors = faces = None
    offset = 0
    for name, count, properties in elements:
        if name == "vertex":
            coloured = properties == ["float x", "float y", "float z", "uchar red", "uchar green", "uchar blue"]
            if not coloured and properties != ["float x", "float y", "float z"]:
                raise SchemaError(
                    f"{path}: vertex properties {properties} are not 'float x y z [uchar red green blue]'"
                )
            dtype = _COLOURED_VERTEX if coloured else _VERTEX
            vertices = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
            offset += count * dtype.itemsize
            points = np.stack([vertices["x"], vertices["y"], vertices["z"]], axis=1).astype(np.float32)
            if coloured:
                colors = np.stack([vertices["red"], vertices["green"], vertices["blue"]], axis=1).astype(np.uint8)
        elif name == "face":
            if properties != ["list uchar int vertex_indices"]:
                raise SchemaError(f"{path}: face property {properties} is not 'list uchar int vertex_indices'")
            triangles = np.frombuffer(body, dtype=_FACE, count=count, offset=offset)
            offset += count * _FACE.itemsize
            if np.any(triangles["count"] != 3):
                raise SchemaError(f"{path}: only triangle faces are read; triangulate the mesh")
            faces = triangles["indices"].astype(np.int32)
        else:
            raise SchemaError(f"{path}: unexpected PLY element '{name}'; only 'vertex' and 'face' are read")
    return PlyData(points=points, colors=colors, faces=faces)
