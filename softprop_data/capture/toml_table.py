"""A TOML table being read: typed getters that name the file and key of a problem, and a check for unknown keys.

Every getter raises a one-line ``SchemaError`` that names the file and the dotted key and says to fix the file.
"""

from __future__ import annotations

import math
from pathlib import Path, PurePosixPath
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from softprop_data.capture.mapping import INT64_MAX, MAX_LENGTH_MM
from softprop_data.errors import SchemaError
from softprop_data.records.dataset import NAME_PATTERN
from softprop_data.textio import NotStrictJSONError, loads_strict_json

__all__ = ["REQUIRED", "TomlTable"]

Matrix = npt.NDArray[np.float64]

REQUIRED: Any = object()
"""The default of a getter whose key must be present."""


class TomlTable:
    """A TOML table being read: typed getters that name the file and key, and a check for unknown keys."""

    def __init__(self, file: Path, where: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise SchemaError(f"{file}: '{where}' must be a table; fix the mapping file")
        self.file, self.where, self.data = file, where, cast("dict[str, Any]", data)
        self.seen: set[str] = set()

    def key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, problem: str) -> SchemaError:
        return SchemaError(f"{self.file}: key '{self.key(key)}' {problem}; fix the mapping file")

    def get(self, key: str, default: Any = REQUIRED) -> Any:
        self.seen.add(key)
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            raise SchemaError(f"{self.file}: required key '{self.key(key)}' is missing; add it to the mapping file")
        return default

    def string(self, key: str, default: Any = REQUIRED, *, choices: tuple[str, ...] = ()) -> Any:
        value = self.get(key, default)
        if value is None and default is None:
            return None
        if not isinstance(value, str):
            raise self.fail(key, f"must be a string, not {value!r}")
        if choices and value not in choices:
            raise self.fail(key, f"is {value!r}, not one of {', '.join(choices)}")
        return value

    def name(self, key: str, value: str) -> str:
        if not NAME_PATTERN.fullmatch(value):
            raise self.fail(
                key, "is not a name (1 to 64 letters, digits, '_', '.', '-', starting with one of the first two)"
            )
        return value

    def relative_path(self, key: str, default: Any = REQUIRED) -> Any:
        value = self.string(key, default)
        if value is None:
            return None
        parts = PurePosixPath(value).parts
        if not value or value.startswith("/") or "\\" in value or ".." in parts or ":" in value:
            raise self.fail(key, f"{value!r} must be a relative path inside the mapping's folder (no '..')")
        return value

    def number(
        self,
        key: str,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> Any:
        """A finite number; ``positive`` (> 0), ``minimum`` and ``maximum`` (inclusive) bound it."""
        value = self.get(key, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(key, f"must be a finite number, not {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be positive, not {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be at least {minimum:g}, not {value!r}")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be at most {maximum:g}, not {value!r}")
        return float(value)

    def integer(self, key: str, value: Any, *, minimum: int = 0, maximum: int = INT64_MAX) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
            span = f"of at least {minimum}" if maximum == INT64_MAX else f"from {minimum} to {maximum}"
            raise self.fail(key, f"must be an integer {span}, not {value!r}")
        return value

    def vector(self, key: str, length: int, *, bound: float | None = None) -> Matrix:
        return self.numbers(key, self.get(key), (length,), bound=bound)

    def numbers(self, key: str, value: Any, shape: tuple[int, ...], *, bound: float | None = None) -> Matrix:
        """An array of finite numbers of ``shape``; with ``bound``, each within [-bound, bound]."""
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(key, f"must be an array of numbers of shape {shape}") from None
        flat: list[Any] = list(np.asarray(value, dtype=object).reshape(-1)) if array.shape == shape else []
        if array.shape != shape or any(isinstance(item, bool) for item in flat):
            raise self.fail(key, f"must be an array of numbers of shape {shape}, not {value!r}")
        if not np.all(np.isfinite(array)):
            raise self.fail(key, "must hold finite numbers")
        if bound is not None and np.any(np.abs(array) > bound):
            raise self.fail(key, f"must hold numbers from {-bound:g} to {bound:g}")
        return array

    def rigid(self, key: str) -> Matrix:
        """A 4x4 rigid transform: orthonormal rotation with determinant +1, last row 0 0 0 1, translation bounded."""
        matrix = self.numbers(key, self.get(key), (4, 4), bound=MAX_LENGTH_MM)
        rotation = matrix[:3, :3]
        if (
            not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
            or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5)
            or abs(np.linalg.det(rotation) - 1.0) > 1e-5
        ):
            raise self.fail(key, "is not a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)")
        return matrix

    def json_object(self, key: str) -> dict[str, Any]:
        text = self.string(key, "{}")
        try:
            value = loads_strict_json(text)
        except NotStrictJSONError as problem:
            raise self.fail(key, str(problem)) from None
        if not isinstance(value, dict):
            raise self.fail(key, "must be a JSON object as a string")
        return value

    def table(self, key: str, *, required: bool = True) -> TomlTable | None:
        value = self.get(key, REQUIRED if required else None)
        return None if value is None else TomlTable(self.file, self.key(key), value)

    def required_table(self, key: str) -> TomlTable:
        return TomlTable(self.file, self.key(key), self.get(key, REQUIRED))

    def tables(self, key: str, *, required: bool = True) -> dict[str, TomlTable]:
        outer = self.table(key, required=required)
        if outer is None:
            return {}
        outer.seen.update(outer.data)
        return {name: TomlTable(self.file, outer.key(name), value) for name, value in outer.data.items()}

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise SchemaError(
                f"{self.file}: unknown key '{self.key(unknown[0])}'; remove it or check its spelling "
                "(see schemas/mapping-1.0.md)"
            )
