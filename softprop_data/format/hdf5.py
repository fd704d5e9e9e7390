"""Reading an untrusted HDF5 file: opening it read-only, typed members, attribute values, one error for damage.

Every h5py failure on damaged or forged data becomes a one-line ``DatasetError`` naming the file
(``open_hdf5``, ``damaged``, the ``reading`` decorator); asking for a frame or view that is not there
is not damage (``MissingMember``, ``OutOfRange``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, Protocol, TypeVar

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.errors import DatasetError, SchemaError
from softprop_data.format.safety import read_whole, refuse_unsafe

__all__ = [
    "Members",
    "MissingMember",
    "OutOfRange",
    "attribute_list",
    "attribute_text",
    "damaged",
    "open_hdf5",
    "reading",
    "stored_flag",
]


def open_hdf5(path: Path) -> h5py.File:
    """Open ``path`` read-only, turning every HDF5 failure into a one-line ``DatasetError``."""
    if not path.exists():
        raise DatasetError(f"{path}: no such file; check the path")
    if path.is_dir():
        raise DatasetError(f"{path}: is a folder, not a softprop HDF5 file; give the .h5 file inside it")
    if not h5py.is_hdf5(path):
        raise DatasetError(
            f"{path}: not an HDF5 file; give a softprop .h5 file (convert recordings with softprop-data convert)"
        )
    try:
        file = h5py.File(path, "r", locking=False)
    except OSError as error:
        reason = str(error).split("(")[0].strip() or type(error).__name__
        raise DatasetError(
            f"{path}: cannot be read as HDF5 ({reason}); the file is truncated or damaged, so copy or convert it again"
        ) from error
    try:
        refuse_unsafe(file, str(path), DatasetError)
    except BaseException as error:
        file.close()
        if isinstance(error, (OSError, RuntimeError, KeyError, ValueError, TypeError)):
            raise damaged(path, "its structure", error) from error
        raise
    return file


def damaged(path: Path, what: str, error: BaseException) -> DatasetError:
    """The one-line error for an h5py failure on damaged or forged data."""
    reason = str(error).split("\n")[0].split(" (")[0].strip() or type(error).__name__
    return DatasetError(
        f"{path}: {what} cannot be read ({type(error).__name__}: {reason}); the file is damaged, "
        f"so run softprop-data validate {path}, then copy or convert it again"
    )


class MissingMember(KeyError):
    """An asked-for frame uid or view that the dataset does not hold (not damage)."""


class OutOfRange(IndexError):
    """An asked-for frame index beyond the dataset (not damage)."""


class _OpenFile(Protocol):
    @property
    def path(self) -> Path: ...


_Reader = TypeVar("_Reader", bound=_OpenFile)
_Result = TypeVar("_Result")
_Arguments = ParamSpec("_Arguments")


def reading(
    method: Callable[Concatenate[_Reader, _Arguments], _Result],
) -> Callable[Concatenate[_Reader, _Arguments], _Result]:
    """Turn h5py and numpy failures on damaged data inside ``method`` into a ``DatasetError`` naming the file."""

    @functools.wraps(method)
    def guarded(self: _Reader, /, *args: _Arguments.args, **kwargs: _Arguments.kwargs) -> _Result:
        try:
            return method(self, *args, **kwargs)
        except (MissingMember, OutOfRange):
            raise
        except (OSError, RuntimeError, KeyError, IndexError, ValueError, TypeError) as error:
            raise damaged(self.path, method.__name__.strip("_").replace("_", " "), error) from error

    return guarded


def attribute_text(value: Any) -> str:
    """A stored string attribute as ``str`` (h5py gives ``bytes`` or ``str``)."""
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def attribute_list(value: Any) -> list[str]:
    """A stored list-of-strings attribute (or a single string) as a list of ``str``."""
    return [attribute_text(item) for item in np.atleast_1d(np.asarray(value, dtype=object)).tolist()]


def stored_flag(value: Any) -> bool:
    """A stored boolean attribute; anything but a true scalar (a string, an array) counts as unset."""
    array = np.asarray(value)
    return array.shape == () and array.dtype.kind in "biu" and bool(array)


class Members:
    """Typed access to the members of an open softprop file: a missing or mistyped one is a ``SchemaError``."""

    def __init__(self, path: Path, file: h5py.File) -> None:
        self._path = path
        self._file = file

    def _wrong(self, member: str, problem: str) -> SchemaError:
        return SchemaError(f"{self._path}: {member} {problem}; run softprop-data validate {self._path}")

    def node(self, member: str) -> Any:
        try:
            return self._file[member]
        except KeyError:
            raise self._wrong(member, "is missing") from None

    def dataset(self, member: str) -> h5py.Dataset:
        node = self.node(member)
        if not isinstance(node, h5py.Dataset):
            raise self._wrong(member, "is not a dataset")
        return node

    def group(self, member: str) -> h5py.Group:
        node = self.node(member)
        if not isinstance(node, h5py.Group):
            raise self._wrong(member, "is not a group")
        return node

    def array(self, member: str, shape: tuple[int | None, ...] | None = None) -> npt.NDArray[Any]:
        """A whole numeric dataset; with ``shape``, refused unless it has that shape (None: any size)."""
        array = read_whole(self.dataset(member), str(self._path), DatasetError)
        wrong_shape = shape is not None and (
            array.ndim != len(shape)
            or any(want not in (None, size) for size, want in zip(array.shape, shape, strict=True))
        )
        if array.dtype.kind not in "biuf" or wrong_shape:
            sizes = ", ".join("N" if size is None else str(size) for size in shape or ())
            wanted = "" if shape is None else f" ({sizes})"
            raise self._wrong(member, f"is {array.dtype} {array.shape}, not a numeric{wanted} array")
        return array

    def resolution(self, member: str) -> tuple[int, int]:
        """A stored (width, height) in pixels."""
        values = self.array(member, (2,))
        if values.dtype.kind not in "iu":
            raise self._wrong(member, "is not (width, height)")
        return int(values[0]), int(values[1])
