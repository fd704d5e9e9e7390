"""A small binary PLY writer, and a reader of the PLY files labs write, for point sets, meshes and clouds (mm).

It writes ``binary_little_endian`` PLY 1.0 with float ``x y z`` vertices, optional uchar
``red green blue`` vertex colours and optional triangle faces (``uchar`` count, ``int``
indices), the subset every PLY tool reads; float32 coordinates round-trip bit for bit. It reads
ASCII and binary PLY of any property types, with extra properties (normals, intensity) skipped.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.errors import SchemaError

__all__ = ["PlyData", "read_ply", "write_ply"]

_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
_COLOURED_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
_FACE = np.dtype([("count", "u1"), ("indices", "<i4", (3,))])
_HEADER_BYTES = 64 * 1024
_BYTES_PER_POINT = 256  # an ASCII vertex with normals and colours, and its two faces (a closed mesh has about two)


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


def _content(path: Path, max_points: int | None) -> bytes:
    """The file's bytes: a regular file, no larger than ``max_points`` vertices and twice as many faces need."""
    try:
        status = os.stat(path)
        if not stat.S_ISREG(status.st_mode):
            raise SchemaError(f"{path}: the PLY file is not a regular file (a folder, FIFO or device); give a file")
        if max_points is not None and status.st_size > _HEADER_BYTES + max_points * _BYTES_PER_POINT:
            raise SchemaError(
                f"{path}: the PLY file is {status.st_size} bytes, more than {max_points} points need; "
                f"give at most {max_points} points"
            )
        return path.read_bytes()
    except OSError as error:
        raise SchemaError(f"{path}: cannot read the PLY file ({error.strerror}); check the path") from error


def read_ply(path: Path, *, max_points: int | None = None) -> PlyData:
    """Read a PLY file: ASCII or binary (either byte order), vertex properties of any type and order.

    Points are ``x y z``; colours ``red green blue`` (or ``diffuse_*``, or ``r g b``; floats in
    [0, 1] are scaled to 255); faces a list property ``vertex_indices`` (or ``vertex_index``) of
    triangles. Other properties (normals, intensity, alpha) and elements after these are skipped.
    ``max_points`` refuses a file of more vertices (or larger than they and their faces need) before reading it.
    """
    content = _content(path, max_points)
    header = _header(path, content)
    vertices = sum(element.count for element in header.elements if element.name == "vertex")
    if max_points is not None and vertices > max_points:
        raise SchemaError(
            f"{path}: the PLY file holds {vertices} points, over the limit of {max_points}; down-sample it first"
        )
    body = memoryview(content)[header.start :]
    try:
        read = _read_ascii(header, body) if header.order == "ascii" else _read_binary(header, body)
    except _Short as error:
        raise SchemaError(f"{path}: the PLY file is shorter than its header says ({error}); write it again") from None
    except ValueError as error:
        raise SchemaError(f"{path}: the PLY data does not match its header ({error}); write it again") from None
    return _ply_data(path, read)


_PLY_TYPES = {
    **dict.fromkeys(("char", "int8"), "i1"),
    **dict.fromkeys(("uchar", "uint8"), "u1"),
    **dict.fromkeys(("short", "int16"), "i2"),
    **dict.fromkeys(("ushort", "uint16"), "u2"),
    **dict.fromkeys(("int", "int32"), "i4"),
    **dict.fromkeys(("uint", "uint32"), "u4"),
    **dict.fromkeys(("float", "float32"), "f4"),
    **dict.fromkeys(("double", "float64"), "f8"),
}
_ORDERS = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "ascii"}
_COLOUR_NAMES = (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"), ("r", "g", "b"))
_WANTED = {"vertex", "face"}


class _Short(ValueError):
    """The data ends before the header's counts do."""


@dataclass(frozen=True)
class _Property:
    name: str
    code: str  # numpy type code, e.g. "f4"
    count_code: str | None = None  # a list property: the type of its length


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple[_Property, ...]


@dataclass(frozen=True)
class _Header:
    order: str  # "<", ">" or "ascii"
    elements: tuple[_Element, ...]
    start: int  # where the data begins


def _header(path: Path, content: bytes) -> _Header:
    end = content.find(b"end_header", 0, _HEADER_BYTES)
    newline = content.find(b"\n", end)
    if not content.startswith((b"ply\n", b"ply\r\n")) or end < 0 or newline < 0:
        raise SchemaError(f"{path}: not a PLY file (no 'ply' magic or 'end_header'); write it with write_ply")
    order, elements = None, []
    try:
        for line in content[:end].decode("ascii", "replace").splitlines()[1:]:
            words = line.split()
            if words[:1] == ["format"]:
                order = _ORDERS[words[1]]
            elif words[:1] == ["element"]:
                elements.append(_Element(words[1], int(words[2]), ()))
            elif words[:1] == ["property"]:
                last = elements[-1]
                elements[-1] = _Element(last.name, last.count, (*last.properties, _property(words)))
    except (KeyError, IndexError, ValueError) as error:
        raise SchemaError(f"{path}: the PLY header is invalid (at {error}); write the file with open3d") from None
    if order is None or any(element.count < 0 for element in elements):
        raise SchemaError(f"{path}: the PLY header has no format line or a negative count; write it with open3d")
    return _Header(order, tuple(elements), newline + 1)


def _property(words: list[str]) -> _Property:
    if words[1] == "list":
        return _Property(words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]])
    return _Property(words[2], _PLY_TYPES[words[1]])


def _read_binary(header: _Header, body: memoryview) -> dict[str, dict[str, npt.NDArray[Any]]]:
    """Each vertex and face element's properties; an element whose rows differ in length ends the reading."""
    read: dict[str, dict[str, npt.NDArray[Any]]] = {}
    offset = 0
    for place, element in enumerate(header.elements):
        if not _WANTED & {later.name for later in header.elements[place:]}:
            break
        layout = _row_layout(header.order, element, body, offset)
        if len(body) - offset < element.count * layout.itemsize:
            raise _Short(f"element {element.name}: {element.count} rows of {layout.itemsize} bytes")
        rows = np.frombuffer(body, dtype=layout, count=element.count, offset=offset)
        offset += element.count * layout.itemsize
        read[element.name] = {name: rows[name] for name in layout.names or ()}
        _check_lists(element, read[element.name])
    return read


def _row_layout(order: str, element: _Element, body: memoryview, offset: int) -> np.dtype[Any]:
    """The element's row as a numpy type, list lengths taken from its first row (all rows must share them)."""
    fields: list[tuple[Any, ...]] = []
    for prop in element.properties:
        if prop.count_code is None:
            fields.append((prop.name, order + prop.code))
            continue
        length = np.dtype(order + prop.count_code)
        first = np.dtype(fields).itemsize if fields else 0
        if element.count == 0 or len(body) < offset + first + length.itemsize:
            size = 0
        else:
            size = int(np.frombuffer(body, dtype=length, count=1, offset=offset + first)[0])
        fields += [(f"{prop.name}#length", length), (prop.name, order + prop.code, (size,))]
    return np.dtype(fields)


def _check_lists(element: _Element, read: dict[str, npt.NDArray[Any]]) -> None:
    for prop in element.properties:
        lengths = read.get(f"{prop.name}#length")
        if lengths is not None and len(lengths) and np.any(lengths != lengths[0]):
            raise ValueError(f"the lists {prop.name} of element {element.name} differ in length; triangulate the mesh")


def _read_ascii(header: _Header, body: memoryview) -> dict[str, dict[str, npt.NDArray[Any]]]:
    lines = [line for line in bytes(body).splitlines() if line.strip()]
    read: dict[str, dict[str, npt.NDArray[Any]]] = {}
    start = 0
    for place, element in enumerate(header.elements):
        if not _WANTED & {later.name for later in header.elements[place:]}:
            break
        rows = lines[start : start + element.count]
        if len(rows) < element.count:
            raise _Short(f"element {element.name}: {len(rows)} of {element.count} lines")
        start += element.count
        read[element.name] = _ascii_rows(element, rows)
        _check_lists(element, read[element.name])
    return read


def _ascii_rows(element: _Element, rows: list[bytes]) -> dict[str, npt.NDArray[Any]]:
    """The element's lines as columns; list lengths from the first line, as in binary."""
    first = rows[0].split() if rows else []
    columns: list[tuple[str, slice | int]] = []  # (name, its values in a row)
    position = 0
    for prop in element.properties:
        if prop.count_code is None:
            columns.append((prop.name, position))
            position += 1
            continue
        size = int(float(first[position])) if position < len(first) else 0
        columns += [(f"{prop.name}#length", position), (prop.name, slice(position + 1, position + 1 + size))]
        position += 1 + size
    table = np.array(b" ".join(rows).split(), dtype=np.float64)
    if table.size != element.count * position:
        raise ValueError(f"element {element.name} has {table.size} values, not {element.count} x {position}")
    table = table.reshape(element.count, position)
    return {name: table[:, where] for name, where in columns}


def _ply_data(path: Path, read: dict[str, dict[str, npt.NDArray[Any]]]) -> PlyData:
    vertex = read.get("vertex", {})
    if vertex and not {"x", "y", "z"} <= vertex.keys():
        raise SchemaError(f"{path}: the PLY vertices have no x y z ({', '.join(vertex)}); write them with x, y and z")
    points = (
        np.stack([np.asarray(vertex[axis]).reshape(-1) for axis in "xyz"], axis=1).astype(np.float32)
        if vertex
        else np.zeros((0, 3), dtype=np.float32)
    )
    return PlyData(points=points, colors=_ply_colors(vertex), faces=_ply_faces(path, read.get("face")))


def _ply_colors(vertex: dict[str, npt.NDArray[Any]]) -> npt.NDArray[np.uint8] | None:
    for names in _COLOUR_NAMES:
        if set(names) <= vertex.keys():
            channels = np.stack([np.asarray(vertex[name], dtype=np.float64).reshape(-1) for name in names], axis=1)
            if any(np.asarray(vertex[name]).dtype.kind == "f" for name in names) and channels.max(initial=0) <= 1.0:
                channels = channels * 255.0
            return np.clip(np.round(channels), 0, 255).astype(np.uint8)
    return None


def _ply_faces(path: Path, face: dict[str, npt.NDArray[Any]] | None) -> npt.NDArray[np.int32] | None:
    if face is None:
        return None
    indices = face.get("vertex_indices", face.get("vertex_index"))
    if indices is None:
        raise SchemaError(f"{path}: the PLY faces have no vertex_indices list; write the mesh with open3d")
    indices = np.asarray(indices).reshape(len(indices), -1)
    if len(indices) and indices.shape[1] != 3:
        raise SchemaError(f"{path}: only triangle faces are read; triangulate the mesh")
    return indices.reshape(-1, 3).astype(np.int32)
