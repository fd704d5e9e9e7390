"""Write-then-rename, so a failure never leaves a partial file at the destination.

Temporary siblings are named ``.<name>.<pid>.<token>.partial``. A process killed mid-write leaves its
sibling behind; the next write to the same destination removes those whose process is gone. A full
device (or a quota or file-size limit) becomes a ``StorageError`` naming the destination.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path

from softprop_data.errors import OutputExistsError, StorageError

__all__ = [
    "atomic_destination",
    "is_storage_failure",
    "refuse_existing",
    "refuse_existing_file",
    "remove_stale_siblings",
    "storage_errno",
    "storage_error",
    "temporary_sibling",
]

_STORAGE_REASONS = {
    errno.ENOSPC: "the device is full",
    errno.EFBIG: "a file-size limit was reached",
    errno.EDQUOT: "the disk quota is exceeded",
}
_HDF5_ERRNO = re.compile(r"errno = (\d+)")


def refuse_existing(destination: Path, overwrite: bool) -> None:
    """Raise ``OutputExistsError`` when ``destination`` exists and ``overwrite`` was not asked for."""
    if not overwrite and (destination.exists() or destination.is_symlink()):
        raise OutputExistsError(f"{destination} already exists; pass --overwrite to replace it")


def refuse_existing_file(destination: Path, overwrite: bool) -> None:
    """``refuse_existing`` for an output that must be a file: a folder is refused even with ``overwrite``."""
    if destination.is_dir():
        raise OutputExistsError(f"{destination} is a folder; give a file name")
    refuse_existing(destination, overwrite)


def temporary_sibling(destination: Path) -> Path:
    """A fresh hidden path in the destination's folder (same file system, so rename is atomic)."""
    token = secrets.token_hex(4)
    return destination.with_name(f".{destination.name}.{os.getpid()}.{token}.partial")


def _process_is_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, owned by someone else
        return False
    return False


def remove_stale_siblings(destination: Path) -> list[Path]:
    """Delete the temporary siblings of ``destination`` left by writers that were killed; return them."""
    pattern = re.compile(rf"\.{re.escape(destination.name)}\.(\d+)\.[0-9a-f]{{8}}\.partial")
    removed = []
    with contextlib.suppress(OSError):
        for candidate in destination.parent.iterdir():
            match = pattern.fullmatch(candidate.name)
            if match is None or int(match.group(1)) == os.getpid() or not _process_is_gone(int(match.group(1))):
                continue
            with contextlib.suppress(OSError):
                if candidate.is_dir() and not candidate.is_symlink():
                    shutil.rmtree(candidate)
                else:
                    candidate.unlink()
                removed.append(candidate)
    return removed


def storage_errno(error: BaseException) -> int | None:
    """The errno of a failed write, also where HDF5 only names it in its message (h5py RuntimeError)."""
    if isinstance(error, OSError) and error.errno is not None:
        return error.errno
    match = _HDF5_ERRNO.search(str(error))
    return int(match.group(1)) if match else None


def storage_error(destination: Path, error: BaseException) -> StorageError:
    """A one-line ``StorageError`` naming the destination and saying what to do."""
    number = storage_errno(error)
    reason = _STORAGE_REASONS.get(number or 0, "writing failed")
    detail = os.strerror(number) if number else str(error).split("(")[0].strip() or type(error).__name__
    return StorageError(
        f"{destination}: {reason} ({detail}) while writing it; free space or write elsewhere "
        "(the destination is unchanged and the temporary file was removed)"
    )


def is_storage_failure(error: BaseException) -> bool:
    """An OSError, or an h5py error that carries the errno of a failed write."""
    if isinstance(error, OSError):
        return True
    return isinstance(error, RuntimeError) and _HDF5_ERRNO.search(str(error)) is not None


@contextlib.contextmanager
def atomic_destination(destination: Path) -> Iterator[Path]:
    """Yield a temporary path; on success rename it onto ``destination``, on error delete it.

    A write that fails on the device (full, quota, size limit) raises ``StorageError``.
    """
    destination.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_siblings(destination)
    temporary = temporary_sibling(destination)
    try:
        yield temporary
        os.replace(temporary, destination)
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if storage_errno(error) in _STORAGE_REASONS:
            raise storage_error(destination, error) from error
        raise
