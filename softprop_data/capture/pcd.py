"""PCD point clouds as PCL, open3d and pypcd write them: ASCII, binary and binary_compressed, organised or not.

Only the points (any numeric ``x y z`` type) and their colours (PCL's packed ``rgb`` / ``rgba``, or
separate ``r g b``) are read; other fields (normals, intensity, padding ``_``) are skipped. Points
come back as stored, non-finite ones included: an organised cloud keeps its ``width x height``
grid, where NaN marks a pixel with no return. ``binary_compressed`` data is LZF-compressed
field by field (all the x, then all the y, ...); :func:`lzf_decompress` undoes it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data.errors import ConversionError

__all__ = ["PcdData", "lzf_decompress", "parse_pcd", "read_pcd"]

_HEADER_LIMIT = 65_536
_KINDS = {"I": "i", "U": "u", "F": "f"}
_MAX_LZF_RATIO = 100  # LZF turns 3 bytes into at most 264: a larger declared size is a lie


@dataclass(frozen=True)
class PcdData:
    """(N, 3) float32 points as stored (NaN included), optional (N, 3) uint8 colours, and the cloud's grid."""

    points: npt.NDArray[np.float32]
    colors: npt.NDArray[np.uint8] | None
    width: int
    height: int

    @property
    def organised(self) -> bool:
        return self.height > 1


@dataclass(frozen=True)
class _Field:
    name: str
    dtype: np.dtype[Any]
    count: int


@dataclass(frozen=True)
class _Header:
    fields: tuple[_Field, ...]
    width: int
    height: int
    points: int
    data: str

    @property
    def point_bytes(self) -> int:
        return sum(field.dtype.itemsize * field.count for field in self.fields)


def read_pcd(path: Path) -> PcdData:
    """The points and colours of the PCD file at ``path``; ``ConversionError`` naming it where it is not one."""
    try:
        content = path.read_bytes()
    except OSError as error:
        raise ConversionError(f"{path}: cannot read the PCD file ({error.strerror}); check the path") from None
    return parse_pcd(content, path)


def parse_pcd(content: bytes, path: Path) -> PcdData:
    """The points and colours of a PCD file's ``content``; errors name ``path``."""
    header, start = _header(path, content)
    body = memoryview(content)[start:]
    try:
        columns = _COLUMNS[header.data](header, body)
    except ValueError as error:
        raise ConversionError(f"{path}: the PCD {header.data} data is damaged ({error}); write it again") from None
    points = np.stack([columns[axis].reshape(-1) for axis in "xyz"], axis=1).astype(np.float32)
    return PcdData(points, _colors(columns), header.width, header.height)


def _header(path: Path, content: bytes) -> tuple[_Header, int]:
    """The header's entries up to and including ``DATA``, and where the data starts."""
    entries: dict[str, list[str]] = {}
    position = 0
    while "DATA" not in entries:
        end = content.find(b"\n", position)
        if end < 0 or end > _HEADER_LIMIT:
            raise ConversionError(f"{path}: not a PCD file (no DATA line in its header); write it with PCL or open3d")
        words = content[position:end].decode("ascii", "replace").split()
        position = end + 1
        if words and not words[0].startswith("#"):
            entries[words[0].upper()] = words[1:]
    try:
        return _parse(entries), position
    except (KeyError, ValueError, IndexError) as error:
        raise ConversionError(
            f"{path}: the PCD header is invalid ({error}); write the file with PCL or open3d"
        ) from None


def _parse(entries: dict[str, list[str]]) -> _Header:
    names, sizes, types = entries["FIELDS"], entries["SIZE"], entries["TYPE"]
    counts = entries.get("COUNT", ["1"] * len(names))
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise ValueError("FIELDS, SIZE, TYPE and COUNT differ in length")
    if not {"x", "y", "z"} <= set(names):
        raise ValueError(f"no x y z fields, only {' '.join(names)}")
    fields = []
    for place, (name, size, kind, count) in enumerate(zip(names, sizes, types, counts, strict=True)):
        unique = name if names.count(name) == 1 else f"{name}#{place}"  # pypcd pads with several '_' fields
        fields.append(_Field(unique, np.dtype(f"<{_KINDS[kind.upper()]}{int(size)}"), int(count)))
    width, height = int(entries["WIDTH"][0]), int(entries.get("HEIGHT", ["1"])[0])
    points = int(entries.get("POINTS", [str(width * height)])[0])
    if min(width, height, points) < 0 or points != width * height:
        raise ValueError(f"POINTS {points} is not WIDTH {width} x HEIGHT {height}")
    data = entries["DATA"][0].lower()
    if data not in _COLUMNS:
        raise ValueError(f"DATA {data} is not ascii, binary or binary_compressed")
    return _Header(tuple(fields), width, height, points, data)


def _binary(header: _Header, body: memoryview) -> dict[str, npt.NDArray[Any]]:
    """Point after point, each with all its fields."""
    layout = np.dtype([(field.name, field.dtype, (field.count,)) for field in header.fields])
    if len(body) < header.points * layout.itemsize:
        raise ValueError(f"{len(body)} bytes for {header.points} points of {layout.itemsize}")
    rows = np.frombuffer(body, dtype=layout, count=header.points)
    return {field.name: rows[field.name] for field in header.fields}


def _compressed(header: _Header, body: memoryview) -> dict[str, npt.NDArray[Any]]:
    """Two uint32 (compressed and full size), then LZF of every field's values, one field after another."""
    if len(body) < 8:
        raise ValueError("no compressed sizes")
    packed, size = (int(value) for value in np.frombuffer(body, dtype="<u4", count=2))
    if size != header.points * header.point_bytes:
        raise ValueError(f"declares {size} bytes uncompressed, not the {header.points * header.point_bytes} it needs")
    if packed > len(body) - 8 or size > _MAX_LZF_RATIO * packed + 1024:
        raise ValueError(f"declares {packed} compressed bytes for {size}, with {len(body) - 8} in the file")
    raw = lzf_decompress(bytes(body[8 : 8 + packed]), size)
    columns, offset = {}, 0
    for field in header.fields:
        values = np.frombuffer(raw, dtype=field.dtype, count=header.points * field.count, offset=offset)
        columns[field.name] = values.reshape(header.points, field.count)
        offset += values.nbytes
    return columns


def _ascii(header: _Header, body: memoryview) -> dict[str, npt.NDArray[Any]]:
    """One point a line, its values as text; a packed colour is an integer (PCL) or a float (open3d)."""
    width = sum(field.count for field in header.fields)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy only warns where a value is not a number
        try:
            values = np.fromstring(bytes(body).decode("ascii"), dtype=np.float64, sep=" ")
        except (DeprecationWarning, UnicodeDecodeError, ValueError):
            raise ValueError("a value is not a number") from None
    if len(values) != header.points * width:
        raise ValueError(f"{len(values)} values for {header.points} points of {width}")
    table = values.reshape(header.points, width)
    columns, start = {}, 0
    for field in header.fields:
        column = table[:, start : start + field.count]
        start += field.count
        columns[field.name] = _packed(column, field.dtype.kind) if _is_packed(field) else column
    return columns


def _is_packed(field: _Field) -> bool:
    return field.name in ("rgb", "rgba") and field.dtype.itemsize == 4


def _packed(values: npt.NDArray[np.float64], kind: str) -> npt.NDArray[np.uint32]:
    """The 0x00RRGGBB of packed colours written as text: an integer, or (a float field) maybe the float itself.

    PCL writes a float ``rgb`` as its uint32, since many colours are NaN as floats; others write the
    float, which for a colour without alpha is below 1e-38. So a whole number of 1 or more is the integer.
    """
    whole = np.isfinite(values) & (values >= 1) & (values == np.floor(values))
    if kind in "iu":
        whole = np.isfinite(values)
    packed = np.zeros(values.shape, dtype=np.uint32)
    packed[whole] = (values[whole].astype(np.int64) & 0xFFFFFFFF).astype(np.uint32)
    packed[~whole] = values[~whole].astype(np.float32).view(np.uint32)
    return packed


_COLUMNS = {"binary": _binary, "binary_compressed": _compressed, "ascii": _ascii}


def _colors(columns: dict[str, npt.NDArray[Any]]) -> npt.NDArray[np.uint8] | None:
    packed = columns.get("rgb", columns.get("rgba"))
    if packed is not None and packed.dtype.itemsize == 4:  # 0x00RRGGBB in four bytes, whatever the declared type
        value = np.ascontiguousarray(packed.reshape(-1)).view(np.uint32)
        return np.stack([value >> 16, value >> 8, value], axis=1).astype(np.uint8)
    if {"r", "g", "b"} <= columns.keys():
        channels = [np.asarray(columns[name], dtype=np.float64).reshape(-1) for name in "rgb"]
        return np.clip(np.nan_to_num(np.stack(channels, axis=1)), 0, 255).astype(np.uint8)
    return None


def lzf_decompress(data: bytes, size: int) -> bytes:
    """LZF (liblzf's format) to exactly ``size`` bytes: per control byte, 1-32 literal bytes or a back reference.

    Pure Python, about a second for a 640 x 480 cloud; the loop is inlined, as a call per token doubles that.
    """
    out = bytearray(size)
    position, written, end = 0, 0, len(data)
    try:
        while position < end:
            control = data[position]
            position += 1
            if control < 32:  # a literal run of control + 1 bytes
                stop = written + control + 1
                if stop > size or position + control + 1 > end:
                    raise ValueError("a literal run passes the end of the data or of the declared size")
                out[written:stop] = data[position : position + control + 1]
                position += control + 1
                written = stop
                continue
            length = control >> 5  # a back reference of length + 2 bytes, 1 to 8192 bytes back
            if length == 7:
                length += data[position]
                position += 1
            back = ((control & 0x1F) << 8) + data[position] + 1
            position += 1
            start, stop = written - back, written + length + 2
            if start < 0 or stop > size:
                raise ValueError("a back reference points before the start or past the declared size")
            if back >= length + 2:
                out[written:stop] = out[start : start + length + 2]
            else:  # the copy overlaps what it writes: the last `back` bytes repeat
                out[written:stop] = (out[start:written] * ((length + 2) // back + 1))[: length + 2]
            written = stop
    except IndexError:
        raise ValueError("a back reference is cut at the end of the data") from None
    if written != size:
        raise ValueError(f"decompresses to {written} bytes, not the declared {size}")
    return bytes(out)
