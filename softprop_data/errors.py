"""The one error family of softprop-data.

Every message names where the problem is (file, HDF5 path, topic or channel, frame uid)
and says what to do. The CLI prints ``str(error)`` on one line and exits 1.
"""

from __future__ import annotations

__all__ = [
    "ConversionError",
    "DatasetError",
    "IncompleteDatasetError",
    "MigrationError",
    "OutputError",
    "OutputExistsError",
    "RecordError",
    "SameFileError",
    "SchedulerError",
    "SchemaError",
    "SoftPropError",
    "StorageError",
    "UsageError",
    "VersionError",
]


class SoftPropError(Exception):
    """Base of every error softprop-data raises on purpose."""


class SchemaError(SoftPropError):
    """A file breaks the softprop format (a missing key, a bad dtype, shape or value)."""


class DatasetError(SoftPropError):
    """A file cannot be read as a softprop dataset at all (not HDF5, truncated, unreadable)."""


class IncompleteDatasetError(DatasetError):
    """The writer never finished: the ``complete`` flag is unset."""


class VersionError(SchemaError):
    """The file's schema version is not one this package reads."""


class RecordError(SoftPropError):
    """A record given to the writer is malformed (shape, dtype, non-finite values, time order)."""


class ConversionError(SoftPropError):
    """A source recording cannot be converted."""


class MigrationError(SoftPropError):
    """A file cannot be migrated to the current schema version."""


class StorageError(SoftPropError):
    """Writing failed on the device: it is full, a quota or file-size limit was hit, or it reported an I/O error.

    The destination is left as it was and the temporary file is removed.
    """


class OutputExistsError(SoftPropError):
    """An output path already exists and the caller did not ask to replace it (bad usage: the CLI exits 2)."""


class SchedulerError(SoftPropError):
    """A scheduler that cannot be parsed or reached, or a worker that died under a task."""


class SameFileError(OutputExistsError):
    """An output path is (or would replace) one of the command's own inputs (bad usage: the CLI exits 2)."""


class OutputError(SoftPropError):
    """An output cannot be created where it was asked for: its folder is a file, is read-only, or is missing."""


class UsageError(SoftPropError):
    """An option value the library refuses before doing any work (bad usage: the CLI exits 2)."""
