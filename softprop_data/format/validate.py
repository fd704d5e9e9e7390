"""``validate``: every way a file breaks the softprop format, not just the first.

Structure (groups, datasets, attributes, dtypes, shapes) is checked against the format
document in ``schemas/``; the rules that a document cannot express (offsets, frame uids,
the fingerprint) are in ``file_rules``; the ``complete`` flag is checked last.
"""

from __future__ import annotations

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
from softprop_data.format.checks import all_finite, dtype_matches, rigid_problem
from softprop_data.format.file_rules import MEMBER_GROUPS, FileRules
from softprop_data.format.hdf5 import attribute_list, attribute_text, open_hdf5
from softprop_data.format.safety import read_whole
from softprop_data.format.schema import (
    AttributeSpec,
    FormatSchema,
    NodeSpec,
    load_schema,
    parse_dimension,
    reading_schema,
)
from softprop_data.format.versions import check_readable_version
from softprop_data.textio import NotStrictJSONError, loads_strict_json

__all__ = ["Problem", "require_valid", "validate"]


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
        self.schema = schema = reading_schema(version)  # the newest document of the file's major version
        names = self._member_names(file)
        structural_before = len(self.problems)
        for node in schema.nodes:
            for binding in self._bindings(node, names):
                self._check_node(file, node, binding)
        rules = FileRules(self.where, self.report, version)
        rules.check_members(file, names)
        structurally_sound = len(self.problems) == structural_before
        if self.check_fingerprint and structurally_sound and "fingerprint" in file.attrs:
            rules.check_fingerprint(file, names)
        if not bool(file.attrs.get("complete", False)):
            self.report("/@complete", "is not set, so the writer did not finish; convert the source again")

    def _member_names(self, file: h5py.File) -> dict[str, list[str]]:
        names = {}
        for placeholder, group_path in MEMBER_GROUPS.items():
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
        if dtype is not None and not dtype_matches(dataset.dtype, dtype):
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
            dimension, plus = parse_dimension(symbol)
            if not self._bind(dimension, binding, size - plus, path):
                return False
        return True

    def _read(self, dataset: h5py.Dataset) -> np.ndarray[Any, Any]:
        return read_whole(dataset, self.where, DatasetError)

    def _check_values(self, path: str, dataset: h5py.Dataset, node: NodeSpec) -> None:
        if node.finite and not all_finite(dataset):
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


# -- helpers ------------------------------------------------------------------------------


def _shape_text(shape: tuple[int | str, ...]) -> str:
    return "(" + ", ".join(str(size) for size in shape) + ("," if len(shape) == 1 else "") + ")"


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
        parsed = loads_strict_json(text)
    except NotStrictJSONError as problem:
        return str(problem)
    return None if isinstance(parsed, dict) else "is JSON but not an object"
