"""Write-then-rename, so a failure never leaves a partial file at the destination.

Temporary siblings are named ``.<name>.<pid>.<token>.partial``. A process killed mid-write leaves its
sibling behind; the next write to the same destination removes those whose process is gone. A full
device (or a quota or file-size limit) becomes a ``StorageError`` naming the destination; an output
that cannot be made where it was asked for (a file where its folder should be, a read-only folder)
becomes an ``OutputError`` naming it, before any work when it can be seen in advance. A folder is judged
writable by its mode bits as well as by ``os.access``, so that root too keeps off a folder made read-only.
An output path is resolved before anything is made (``resolved_output``), and ``OutputFolders`` removes the
folders a failed command made for its outputs.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

from softprop_data.errors import OutputError, OutputExistsError, SameFileError, StorageError

__all__ = [
    "OutputFolders",
    "atomic_destination",
    "check_output_folder",
    "is_storage_failure",
    "output_error",
    "refuse_existing",
    "refuse_existing_file",
    "refuse_same_file",
    "refuse_without_room",
    "remove_stale_siblings",
    "replace_into",
    "resolved_output",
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


def _same_inode(first: Path, second: Path) -> bool:
    try:
        return os.path.samefile(first, second)
    except (OSError, ValueError):  # one of them does not exist (yet): not a hard link
        return False


def _lies_inside(inner: str, outer: str) -> bool:
    return Path(inner).is_relative_to(outer) and inner != outer


def refuse_same_file(output: Path, inputs: Iterable[Path | None], *, inside: bool = True) -> None:
    """Raise ``SameFileError`` when writing ``output`` would replace one of ``inputs``.

    The output is the input when both resolve to one path (symbolic links and ``..`` followed) or
    are one inode (hard links). With ``inside`` (an output folder that is replaced whole), an input
    within the output is refused as well. ``None`` inputs (optional options not given) are skipped.
    """
    target = os.path.realpath(output)
    for source in inputs:
        if source is None:
            continue
        resolved = os.path.realpath(source)
        if resolved == target or _same_inode(output, source) or (inside and _lies_inside(resolved, target)):
            raise SameFileError(f"{output} is also an input of this command ({source}); write the output elsewhere")


def _writable(folder: Path) -> bool:
    """Whether files may be made in ``folder``: its mode has a write bit and ``os.access`` agrees.

    The mode bits are the owner's word: root, whom ``os.access`` always lets write, keeps off a folder of
    mode 0555 too.
    """
    try:
        mode = folder.stat().st_mode
    except OSError:
        return False
    return bool(mode & 0o222) and os.access(folder, os.W_OK | os.X_OK)


def _refuse_read_only_output(destination: Path) -> None:
    """An output that is an existing folder without write bits is the user's: it is neither replaced nor filled."""
    if destination.is_dir() and not _writable(destination):
        mode = stat.S_IMODE(destination.stat().st_mode)
        raise OutputError(
            f"{destination} is a read-only folder (mode {mode:04o}); it is left as it is: "
            "write the output elsewhere or make the folder writable (chmod u+w)"
        )


def check_output_folder(destination: Path) -> None:
    """Raise ``OutputError`` when ``destination`` cannot be made: an ancestor is a file, or is read-only.

    The nearest ancestor that exists must be a folder this process may write in (``mkdir`` makes
    the rest), and a ``destination`` that is an existing folder must be writable too (it is replaced
    or filled). Nothing is created.
    """
    _refuse_read_only_output(destination)
    for folder in destination.parents:
        if not folder.exists() and not folder.is_symlink():
            continue
        if not folder.is_dir():
            raise OutputError(f"{destination}: {folder} is a file, not a folder; write the output elsewhere")
        if not _writable(folder):
            raise OutputError(
                f"{destination}: the folder {folder} is not writable (read-only or not yours); "
                "write the output elsewhere or change the folder's permissions"
            )
        return


def resolved_output(destination: Path) -> Path:
    """``destination`` with its ``..`` resolved (links before them followed), before anything is made.

    ``new/../f.png`` is ``f.png``: writing it makes no folder ``new``. A path without ``..`` is returned
    as given; a relative one stays relative.
    """
    if ".." not in destination.parts:
        return destination
    resolved = os.path.realpath(destination)
    return Path(resolved if destination.is_absolute() else os.path.relpath(resolved))


class OutputFolders:
    """The folders that a command's outputs need and that do not exist yet, to remove if the command fails.

    ``add`` each output (resolved) before any work; after a failure ``remove_empty`` deletes those of them
    that are empty, deepest first, so a failed command leaves no folder it made and nothing else.
    """

    def __init__(self) -> None:
        self._missing: set[Path] = set()

    def add(self, destination: Path) -> None:
        absolute = Path(os.path.abspath(destination))
        for folder in (absolute, *absolute.parents):
            if folder.exists() or folder.is_symlink():
                return
            self._missing.add(folder)

    def remove_empty(self) -> list[Path]:
        removed = []
        for folder in sorted(self._missing, key=lambda path: len(path.parts), reverse=True):
            with contextlib.suppress(OSError):  # not empty, a file, or gone: not ours to remove
                folder.rmdir()
                removed.append(folder)
        self._missing.clear()
        return removed


def _nearest_folder(destination: Path) -> Path:
    for folder in Path(os.path.abspath(destination)).parents:
        if folder.is_dir():
            return folder
    return Path(os.path.abspath(os.sep))


def _size(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if count < 1024 or unit == "TiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024
    raise AssertionError("unreachable")


def refuse_without_room(destination: Path, needed: int, advice: str) -> None:
    """Raise ``StorageError`` when the device that will hold ``destination`` has less than ``needed`` bytes free.

    ``needed`` is an estimate from the options, at the low end (an output that cannot fit is refused
    before any work; one that might fit is left to the write-time checks). ``advice`` says how to ask for less.
    """
    folder = _nearest_folder(destination)
    try:
        free = shutil.disk_usage(folder).free
    except OSError:  # not a file system that says: the write-time checks answer a full device
        return
    if needed > free:
        raise StorageError(
            f"{destination}: this output needs at least {_size(needed)} and {folder} has {_size(free)} free; "
            f"free space, write elsewhere or {advice}"
        )


def output_error(destination: Path, error: OSError) -> OutputError:
    """A one-line ``OutputError`` for an ``OSError`` met while making ``destination``."""
    detail = error.strerror or type(error).__name__
    return OutputError(f"{destination}: cannot write it ({detail}); write the output elsewhere")


def _concerns(error: OSError, paths: Iterable[Path]) -> bool:
    """Whether ``error`` is about one of ``paths`` (not one raised reading an input)."""
    names = {os.fspath(path) for path in paths}
    given = (error.filename, error.filename2)
    return any(isinstance(name, str | os.PathLike) and os.fspath(name) in names for name in given)


def replace_into(temporary: Path, destination: Path) -> None:
    """``os.replace(temporary, destination)``; a failure is one ``OutputError`` line naming the destination.

    The usual failure is a concurrent writer: another process put a non-empty folder at the destination first.
    """
    try:
        os.replace(temporary, destination)
    except OSError as error:
        if error.errno in (errno.ENOTEMPTY, errno.EEXIST):
            raise OutputError(
                f"{destination}: another run wrote it meanwhile (it exists and is not empty); "
                "choose a new output or remove it and run again"
            ) from error
        raise output_error(destination, error) from error


def temporary_sibling(destination: Path) -> Path:
    """A fresh hidden path in the destination's folder (same file system, so rename is atomic).

    An output folder that cannot be written is refused here (``check_output_folder``).
    """
    check_output_folder(destination)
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

    A write that fails on the device (full, quota, size limit) raises ``StorageError``; an output
    folder that is a file or read-only, or another ``OSError`` about the temporary or destination
    path, raises ``OutputError``. A ``destination`` with ``..`` is resolved first (``resolved_output``).
    """
    destination = resolved_output(destination)
    check_output_folder(destination)
    try:
        destination.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise output_error(destination, error) from error
    remove_stale_siblings(destination)
    temporary = temporary_sibling(destination)
    try:
        yield temporary
        replace_into(temporary, destination)
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if storage_errno(error) in _STORAGE_REASONS:
            raise storage_error(destination, error) from error
        if isinstance(error, OSError) and _concerns(error, (temporary, destination, destination.parent)):
            raise output_error(destination, error) from error
        raise
