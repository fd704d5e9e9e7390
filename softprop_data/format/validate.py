"""``validate``: every way a file breaks the softprop format, not just the first.

Structure (groups, datasets, attributes, dtypes, shapes) is checked against the format
document in ``schemas/``; the rules that a document cannot express (offsets, frame uids,
the fingerprint, the ``complete`` flag) are checked here.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from softprop_data.errors import DatasetError, SchemaError, SoftPropError
from softprop_data.format.checks import rigid_problem
from softprop_data.format.fingerprint import fingerprint_of_file
from softprop_data.format.imagecodec import decode_image
from softprop_data.format.reader import attribute_list, attribute_text, open_hdf5
from softprop_data.format.safety import MAX_READ_BYTES, check_rows, read_whole
from softprop_data.format.schema import AttributeSpec, FormatSchema, NodeSpec, load_schema
from softprop_data.format.versions import check_readable_version
from softprop_data.records.dataset import NAME_PATTERN, frame_uid

__all__ = ["Problem", "check_schema_document", "require_valid", "validate"]

_BLOCK_ROWS = 1 << 20
_PLACEHOLDER_SOURCES = {"camera": "/cameras/internal", "view": "/cameras/external", "session": "/sessions"}


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: where (HDF5 path, ``@attribute`` or frame uid) and what."""

    file: str
    location: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.location}: {self.message}"

    def to_dict(self) -> dict[str, str]:
        return {"file": self.file, "location": self.location, "message": self.message}


def validate(path: str | os.PathLike[str], *, check_fingerprint: bool = True) -> list[Problem]:
    """Every problem found in the file at ``path``; an empty list means it is a valid softprop file."""
    return _Validator(Path(path), check_fingerprint).run()


def require_valid(path: str | os.PathLike[str], *, check_fingerprint: bool = False) -> None:
    """Raise a one-line ``SchemaError`` (or ``DatasetError``) unless the file is valid."""
    problems = validate(path, check_fingerprint=check_fingerprint)
    if not problems:
        return
    first = problems[0]
    more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
    if first.location == "/":
        raise DatasetError(f"{first.file}: {first.message}")
    raise SchemaError(f"{first}{more}; run softprop-data validate {path} for the full list")


def _without_file_prefix(error: SoftPropError, file: str) -> str:
    text = str(error)
    prefix = f"{file}: "
    return text[len(prefix) :] if text.startswith(prefix) else text


class _Validator:
    def __init__(self, path: Path, check_fingerprint: bool) -> None:
        self.path = path
        self.where = str(path)
        self.check_fingerprint = check_fingerprint
        self.problems: list[Problem] = []
        self.dimensions: dict[tuple[str, tuple[str, ...]], int] = {}
        self.schema: FormatSchema = load_schema()

    def report(self, location: str, message: str) -> None:
        self.problems.append(Problem(self.where, location, message))

    def run(self) -> list[Problem]:
        try:
            file = open_hdf5(self.path)
        except SoftPropError as error:
            self.report("/", _without_file_prefix(error, self.where))
            return self.problems
        with file:
            try:
                self._check_file(file)
            except SoftPropError as error:  # a dataset too large to read at once
                self.report("/", f"reading stopped: {_without_file_prefix(error, self.where)}")
            except (OSError, RuntimeError, KeyError, IndexError, ValueError, TypeError) as error:  # h5py on damage
                reason = str(error).split("\n")[0]
                self.report("/", f"reading stopped: {reason}; the file is damaged, so copy or convert it again")
        return self.problems

    # -- whole file -----------------------------------------------------------------------

    def _check_file(self, file: h5py.File) -> None:
        if attribute_text(file.attrs.get("schema", "")) != "softprop":
            self.report("/@schema", "is not 'softprop'; this HDF5 file is not a softprop dataset")
            return
        try:
            version = check_readable_version(self.where, attribute_text(file.attrs.get("schema_version", "")))
        except SoftPropError as error:
            self.report("/@schema_version", _without_file_prefix(error, self.where).removeprefix("/@schema_version "))
            return
        self.schema = schema = load_schema(version)
        names = self._member_names(file)
        structural_before = len(self.problems)
        for node in schema.nodes:
            for binding in self._bindings(node, names):
                self._check_node(file, node, binding)
        self._check_orders(file, names)
        self._check_body(file)
        for kind, camera in [("internal", c) for c in names["camera"]] + [("external", v) for v in names["view"]]:
            self._check_intrinsics(file, f"/cameras/{kind}/{camera}/intrinsics")
        for session in names["session"]:
            self._check_session(file, session, names)
        structurally_sound = len(self.problems) == structural_before
        if self.check_fingerprint and structurally_sound and "fingerprint" in file.attrs:
            self._check_fingerprint(file, names)
        if not bool(file.attrs.get("complete", False)):
            self.report("/@complete", "is not set, so the writer did not finish; convert the source again")

    def _member_names(self, file: h5py.File) -> dict[str, list[str]]:
        names = {}
        for placeholder, group_path in _PLACEHOLDER_SOURCES.items():
            group = file.get(group_path)
            if isinstance(group, h5py.Group) and "order" in group.attrs:
                names[placeholder] = attribute_list(group.attrs["order"])
            elif isinstance(group, h5py.Group):
                names[placeholder] = sorted(group)
            else:
                names[placeholder] = []
        return names

    @staticmethod
    def _bindings(node: NodeSpec, names: dict[str, list[str]]) -> Iterator[dict[str, str]]:
        placeholders = node.placeholders
        for values in product(*(names.get(placeholder, []) for placeholder in placeholders)):
            yield dict(zip(placeholders, values, strict=True))

    # -- one node -------------------------------------------------------------------------

    def _check_node(self, file: h5py.File, node: NodeSpec, binding: dict[str, str]) -> None:
        path = node.concrete(binding)
        parent = path.rsplit("/", 1)[0] or "/"
        if parent not in file:
            return  # the missing parent is reported already (or is optional)
        item = file.get(path)
        if item is None:
            if node.required:
                self.report(path, f"required {node.kind} is missing ({node.description}); the writer must add it")
            return
        expected = h5py.Group if node.kind == "group" else h5py.Dataset
        if not isinstance(item, expected):
            self.report(path, f"is not a {node.kind}")
            return
        for attribute in node.attributes:
            self._check_attribute(path, item.attrs, attribute)
        if isinstance(item, h5py.Dataset):
            self._check_dataset(path, item, node, binding)

    def _check_attribute(self, path: str, attrs: h5py.AttributeManager, spec: AttributeSpec) -> None:
        location = f"{path.rstrip('/')}/@{spec.name}" if path != "/" else f"/@{spec.name}"
        if spec.name not in attrs:
            if spec.required:
                self.report(location, f"required attribute is missing ({spec.description})")
            return
        value = attrs[spec.name]
        problem = _attribute_type_problem(value, spec.dtype)
        if problem is None:
            problem = _attribute_value_problem(value, spec)
        if problem is not None:
            self.report(location, problem)

    def _check_dataset(self, path: str, dataset: h5py.Dataset, node: NodeSpec, binding: dict[str, str]) -> None:
        dtype, shape = node.dtype, node.shape
        if node.variants:
            variant = node.variant_for({key: attribute_text(value) for key, value in dataset.attrs.items()})
            if variant is None:
                return  # the attribute check reported the unknown encoding
            dtype, shape = variant.dtype, variant.shape
        if dtype is not None and not _dtype_matches(dataset.dtype, dtype):
            self.report(path, f"has dtype {dataset.dtype}, expected {dtype}")
            return
        if shape is not None and not self._shape_matches(path, dataset.shape, shape, binding):
            return
        if node.binds:
            values = self._read(dataset).reshape(-1)
            for dimension, value in zip(node.binds, values.tolist(), strict=False):
                self._bind(dimension, binding, int(value), path)
        self._check_values(path, dataset, node)

    def _dimension_key(self, dimension: str, binding: dict[str, str]) -> tuple[str, tuple[str, ...]]:
        spec = self.schema.dimensions.get(dimension)
        scope = spec.scope if spec is not None else ()
        return dimension, tuple(binding.get(name, "") for name in scope)

    def _bind(self, dimension: str, binding: dict[str, str], size: int, path: str) -> bool:
        key = self._dimension_key(dimension, binding)
        known = self.dimensions.setdefault(key, size)
        if known != size:
            spec = self.schema.dimensions.get(dimension)
            meaning = spec.description if spec is not None else dimension
            self.report(path, f"has {size} along {dimension}, but {dimension} is {known} elsewhere ({meaning})")
            return False
        return True

    def _shape_matches(
        self, path: str, actual: tuple[int, ...], expected: tuple[int | str, ...], binding: dict[str, str]
    ) -> bool:
        if len(actual) != len(expected):
            self.report(path, f"has shape {actual}, expected {_shape_text(expected)}")
            return False
        for size, symbol in zip(actual, expected, strict=True):
            if isinstance(symbol, int):
                if size != symbol:
                    self.report(path, f"has shape {actual}, expected {_shape_text(expected)}")
                    return False
                continue
            dimension, plus = _parse_dimension(symbol)
            if not self._bind(dimension, binding, size - plus, path):
                return False
        return True

    def _read(self, dataset: h5py.Dataset) -> np.ndarray[Any, Any]:
        return read_whole(dataset, self.where, DatasetError)

    def _check_values(self, path: str, dataset: h5py.Dataset, node: NodeSpec) -> None:
        if node.finite and not _all_finite(dataset):
            self.report(path, "holds NaN or infinite values; remove them (or the frames) and write the file again")
        if node.positive and not np.all(self._read(dataset) > 0):
            self.report(path, "must be positive")
        if node.rigid:
            problem = rigid_problem(self._read(dataset))
            if problem is not None:
                self.report(path, f"{problem}; it must be a rigid transform")
        if node.rigid_where:
            self._check_rigid_where(path, dataset, node.rigid_where)
        if node.increasing and dataset.shape[0] > 1:
            values = self._read(dataset)
            bad = np.flatnonzero(np.diff(values) <= 0)
            if len(bad):
                self.report(
                    path,
                    f"does not increase at index {int(bad[0]) + 1} ({values[bad[0]]} then {values[bad[0] + 1]}); "
                    "sort frames by time",
                )

    def _check_rigid_where(self, path: str, dataset: h5py.Dataset, flag_name: str) -> None:
        flags_path = f"{path.rsplit('/', 1)[0]}/{flag_name}"
        flags = dataset.file.get(flags_path)
        if not isinstance(flags, h5py.Dataset) or flags.shape != dataset.shape[:1]:
            return
        matrices = self._read(dataset)
        for index in np.flatnonzero(self._read(flags)).tolist():
            problem = rigid_problem(matrices[index])
            if problem is not None:
                self.report(f"{path}[{index}]", f"{problem}; a valid pose must be a rigid transform")
                return

    # -- rules outside the document -------------------------------------------------------

    def _check_orders(self, file: h5py.File, names: dict[str, list[str]]) -> None:
        for placeholder, group_path in _PLACEHOLDER_SOURCES.items():
            group = file.get(group_path)
            if not isinstance(group, h5py.Group) or "order" not in group.attrs:
                continue
            order = names[placeholder]
            if sorted(order) != sorted(group) or len(set(order)) != len(order):
                self.report(
                    f"{group_path}/@order",
                    f"lists {order} but the group holds {sorted(group)}; they must match exactly",
                )
            for name in order:
                if not NAME_PATTERN.fullmatch(name):
                    self.report(
                        f"{group_path}/{name}", f"{placeholder} name is not allowed (letters, digits, '_', '.', '-')"
                    )

    def _check_body(self, file: h5py.File) -> None:
        prototype, rest, faces = (file.get(f"/body/{name}") for name in ("prototype", "rest_shape", "rest_faces"))
        if isinstance(prototype, h5py.Dataset) and prototype.ndim == 2 and prototype.shape[0] == 0:
            self.report("/body/prototype", "is empty; the decoders need at least one prototype point")
        if isinstance(faces, h5py.Dataset) and faces.ndim == 2 and faces.shape[0]:
            count = rest.shape[0] if isinstance(rest, h5py.Dataset) else 0
            values = self._read(faces)
            if values.min() < 0 or values.max() >= count:
                self.report("/body/rest_faces", f"indexes vertices outside 0..{count - 1} of /body/rest_shape")

    def _check_intrinsics(self, file: h5py.File, path: str) -> None:
        node = file.get(path)
        if not isinstance(node, h5py.Dataset) or node.shape != (3, 3):
            return
        matrix = np.asarray(node[()], dtype=np.float64)
        if not (matrix[0, 0] > 0 and matrix[1, 1] > 0 and matrix[2, 2] == 1.0):
            self.report(path, "must have positive focal lengths fx, fy and K[2, 2] = 1")

    def _check_session(self, file: h5py.File, session: str, names: dict[str, list[str]]) -> None:
        base = f"/sessions/{session}"
        date = file[base].attrs.get("date") if base in file else None
        if (
            date is not None
            and attribute_text(date)
            and not re.fullmatch(r"\d{4}-\d{2}-\d{2}([T ].*)?", attribute_text(date))
        ):
            self.report(f"{base}/@date", f"is {attribute_text(date)!r}, not an ISO 8601 date (YYYY-MM-DD)")
        times = file.get(f"{base}/time_ns")
        usable = isinstance(times, h5py.Dataset) and times.ndim == 1 and times.shape[0] and times.dtype.kind == "i"
        if usable and int(np.asarray(times[:1])[0]) < 0:
            self.report(f"{base}/time_ns", "starts before the Unix epoch; times are ns since 1970-01-01 UTC")
        for member, expected in (("images", names["camera"]), ("clouds", names["view"])):
            group = file.get(f"{base}/{member}")
            if isinstance(group, h5py.Group) and sorted(group) != sorted(expected):
                extra = sorted(set(group) - set(expected))
                if extra:
                    self.report(f"{base}/{member}", f"holds {extra}, which /cameras does not declare")
        uids = file.get(f"{base}/frame_uid")
        if isinstance(uids, h5py.Dataset) and h5py.check_string_dtype(uids.dtype) and uids.ndim == 1:
            check_rows(uids, int(uids.shape[0]), self.where, DatasetError)
            for index, uid in enumerate(uids.asstr()[()]):
                if uid != frame_uid(session, index):
                    self.report(f"{base}/frame_uid[{index}]", f"is {uid!r}, expected {frame_uid(session, index)!r}")
                    break
        for view in names["view"]:
            self._check_offsets(file, f"{base}/clouds/{view}")
            self._check_absent_visibility(file, f"{base}/clouds/{view}")
        tags = file.get(f"{base}/pose/tags_seen")
        if isinstance(tags, h5py.Dataset) and h5py.check_string_dtype(tags.dtype) and tags.ndim == 1:
            check_rows(tags, int(tags.shape[0]), self.where, DatasetError)
            for index, text in enumerate(tags.asstr()[()]):
                if not re.fullmatch(r"(\d+(,\d+)*)?", text):
                    self.report(f"{base}/pose/tags_seen[{index}]", f"is {text!r}, not comma-separated tag ids")
                    break
        for camera in names["camera"]:
            self._check_encoded_images(file, f"{base}/images/{camera}", camera)

    def _check_offsets(self, file: h5py.File, base: str) -> None:
        offsets_node, points_node, present_node = (
            file.get(f"{base}/{name}") for name in ("offsets", "points", "present")
        )
        if not all(isinstance(node, h5py.Dataset) for node in (offsets_node, points_node, present_node)):
            return
        offsets = self._read(offsets_node)
        present = self._read(present_node)
        total = int(points_node.shape[0])
        if offsets.ndim != 1 or len(offsets) == 0 or offsets.dtype.kind not in "iu":
            return
        largest = int(np.max(np.diff(offsets), initial=0))
        if points_node.ndim == 2 and largest * points_node.shape[1] * points_node.dtype.itemsize > MAX_READ_BYTES:
            self.report(f"{base}/offsets", f"gives one frame {largest} points, too many to read at once")
        if offsets[0] != 0:
            self.report(f"{base}/offsets", f"starts at {offsets[0]}, expected 0")
        decreasing = np.flatnonzero(np.diff(offsets) < 0)
        if len(decreasing):
            self.report(
                f"{base}/offsets", f"decreases at index {int(decreasing[0]) + 1}; offsets must be non-decreasing"
            )
        if offsets[-1] != total or np.any(offsets > total):
            self.report(
                f"{base}/offsets",
                f"run to {int(offsets.max())} and end at {int(offsets[-1])}, but points has P = {total} rows; "
                "offsets must end at P",
            )
        if present.shape == (len(offsets) - 1,) and present.dtype == np.bool_:
            counts = np.diff(offsets)
            absent_with_points = np.flatnonzero(~present & (counts != 0))
            present_without = np.flatnonzero(present & (counts <= 0))
            if len(absent_with_points):
                self.report(
                    f"{base}/present[{int(absent_with_points[0])}]",
                    "is false but the frame owns points; an absent view owns none",
                )
            if len(present_without):
                self.report(f"{base}/present[{int(present_without[0])}]", "is true but the frame owns no points")

    def _check_absent_visibility(self, file: h5py.File, base: str) -> None:
        visibility, present = file.get(f"{base}/visibility"), file.get(f"{base}/present")
        if not isinstance(visibility, h5py.Dataset) or not isinstance(present, h5py.Dataset):
            return
        flags = self._read(present)
        if visibility.ndim != 3 or flags.shape != visibility.shape[:1] or flags.dtype != np.bool_:
            return
        check_rows(visibility, 1, self.where, DatasetError)
        for index in np.flatnonzero(~flags).tolist():
            if np.any(visibility[index]):
                self.report(f"{base}/visibility[{index}]", "marks pixels in a frame where the view is absent")
                return

    def _check_encoded_images(self, file: h5py.File, path: str, camera: str) -> None:
        dataset = file.get(path)
        resolution = file.get(f"/cameras/internal/{camera}/resolution")
        if (
            not isinstance(dataset, h5py.Dataset)
            or not isinstance(resolution, h5py.Dataset)
            or dataset.shape[:1] == (0,)
        ):
            return
        if attribute_text(dataset.attrs.get("encoding", "raw")) == "raw" or not _dtype_matches(
            dataset.dtype, "vlen_uint8"
        ):
            return
        if resolution.shape != (2,):
            return
        width, height = (int(value) for value in self._read(resolution))
        for index in sorted({0, dataset.shape[0] - 1}):
            pixels = decode_image(bytes(dataset[index]))
            if pixels is None:
                self.report(f"{path}[{index}]", "does not decode as an image")
            elif pixels.shape != (height, width, 3):
                self.report(f"{path}[{index}]", f"decodes to {pixels.shape}, but the camera is {width}x{height}")

    def _check_fingerprint(self, file: h5py.File, names: dict[str, list[str]]) -> None:
        stored = attribute_text(file.attrs["fingerprint"])
        actual = fingerprint_of_file(file, names["camera"], names["view"], names["session"])
        if stored != actual:
            self.report(
                "/@fingerprint",
                f"is {stored[:12]}… but the content hashes to {actual[:12]}…; the data changed after writing, "
                "so restore the original file or convert again",
            )


# -- helpers ------------------------------------------------------------------------------


def _parse_dimension(symbol: str) -> tuple[str, int]:
    match = re.fullmatch(r"(\w+?)(?:\+(\d+))?", symbol)
    if match is None:
        raise ValueError(f"bad dimension {symbol!r} in the format document")
    return match.group(1), int(match.group(2) or 0)


def _shape_text(shape: tuple[int | str, ...]) -> str:
    return "(" + ", ".join(str(size) for size in shape) + ("," if len(shape) == 1 else "") + ")"


def _dtype_matches(actual: np.dtype[Any], expected: str) -> bool:
    if expected == "string":
        return h5py.check_string_dtype(actual) is not None
    if expected == "vlen_uint8":
        return bool(h5py.check_vlen_dtype(actual) == np.dtype(np.uint8))
    return bool(actual == np.dtype(expected))


def _stored_row_ranges(dataset: h5py.Dataset) -> list[tuple[int, int]]:
    """The row ranges that hold data: every chunk written (the rest reads as the fill value), or all rows."""
    rows = int(dataset.shape[0])
    if dataset.chunks is None or not hasattr(dataset.id, "chunk_iter"):
        return [(start, min(start + _BLOCK_ROWS, rows)) for start in range(0, rows, _BLOCK_ROWS)]
    chunk_rows = int(dataset.chunks[0])
    starts: set[int] = set()
    dataset.id.chunk_iter(lambda info: starts.add(int(info.chunk_offset[0])))
    return [(start, min(start + chunk_rows, rows)) for start in sorted(starts)]


def _all_finite(dataset: h5py.Dataset) -> bool:
    if dataset.ndim == 0:
        return bool(np.all(np.isfinite(np.asarray(dataset[()]))))
    fill = np.asarray(dataset.fillvalue)
    if not np.all(np.isfinite(fill)):
        return False
    return all(np.all(np.isfinite(np.asarray(dataset[start:stop]))) for start, stop in _stored_row_ranges(dataset))


def _attribute_type_problem(value: Any, dtype: str) -> str | None:
    if dtype in ("string", "json"):
        ok = isinstance(value, (str, bytes))
    elif dtype == "string_list":
        array = np.asarray(value, dtype=object)
        ok = array.ndim == 1 and all(isinstance(item, (str, bytes)) for item in array.tolist())
    elif dtype == "bool":
        ok = isinstance(value, (bool, np.bool_))
    elif dtype == "float64":
        ok = isinstance(value, (float, int, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_))
    else:
        ok = True
    return None if ok else f"has {type(value).__name__} {value!r}, expected {dtype}"


def _attribute_value_problem(value: Any, spec: AttributeSpec) -> str | None:
    if spec.dtype in ("string", "json"):
        text = attribute_text(value)
        if spec.const is not None and text != spec.const:
            return f"is {text!r}, expected {spec.const!r}"
        if spec.enum is not None and text not in spec.enum:
            return f"is {text!r}, expected one of {list(spec.enum)}"
        if spec.pattern is not None and not re.fullmatch(spec.pattern, text):
            return f"is {text!r}, which does not match {spec.pattern}"
        if spec.dtype == "json":
            return _json_object_problem(text)
    if spec.positive and spec.dtype == "float64" and not (np.isfinite(float(value)) and float(value) > 0):
        return f"is {value}, expected a positive number"
    return None


def _json_object_problem(text: str) -> str | None:
    try:
        parsed = json.loads(text)
    except json.JSONDecodeError as error:
        return f"is not JSON ({error.msg} at character {error.pos})"
    return None if isinstance(parsed, dict) else "is JSON but not an object"


def check_schema_document(schema: FormatSchema) -> list[str]:
    """Internal consistency of a format document: every shape symbol is a declared dimension."""
    issues = []
    for node in schema.nodes:
        shapes = [node.shape] + [variant.shape for variant in node.variants]
        for shape in shapes:
            for symbol in shape or ():
                if isinstance(symbol, str) and _parse_dimension(symbol)[0] not in schema.dimensions:
                    issues.append(f"{node.path}: shape symbol {symbol!r} is not declared under dimensions")
    return issues
