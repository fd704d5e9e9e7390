"""What ``leaderboard render`` owns in its output folder, and the manifest that lists it.

Render writes ``README.md``, ``index.html``, ``entries/`` and ``viewers/`` (the viewers' data files)
and nothing else; ``.softprop-render.json`` lists every file it wrote with its sha256. Before it
replaces or deletes a file there, the file must be its own: listed in the manifest with the same
sha256, or in render's own format (``README.md`` and ``index.html`` open with the page's heading,
``entries/*.json`` are leaderboard entries under their canonical names, ``viewers/*.js`` open with
the viewers' line of script), which adopts a folder rendered before manifests existed. Anything
else (a README of another project, a note in ``entries/``, a folder where a page goes) is refused
with ``OutputExistsError`` unless ``overwrite``. Other siblings (``presets/``, the store) are never
touched.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

from softprop_data._atomic import atomic_destination, remove_stale_siblings, storage_error, temporary_sibling
from softprop_data.errors import OutputExistsError, SoftPropError
from softprop_data.leaderboard.entries import entry_file_name, read_entry_file
from softprop_data.leaderboard.errors import LeaderboardError
from softprop_data.textio import dumps_strict, load_json

__all__ = [
    "ENTRIES",
    "HTML_HEAD",
    "MANIFEST_FORMAT",
    "MANIFEST_NAME",
    "MARKDOWN_HEAD",
    "PAGES",
    "VIEWERS",
    "VIEWER_PREFIX",
    "claim_folder",
    "write_folder",
    "write_manifest",
    "write_page",
]

MANIFEST_NAME = ".softprop-render.json"
MANIFEST_FORMAT = "softprop-leaderboard-render"
MANIFEST_VERSION = "1.0.0"
PAGES = ("README.md", "index.html")
ENTRIES = "entries"
VIEWERS = "viewers"
"""The folder beside the page that holds the viewers' data files, one ``<entry file stem>.js`` per entry."""
VIEWER_PREFIX = "window.SOFTPROP_VIEWERS=window.SOFTPROP_VIEWERS||{};window.SOFTPROP_VIEWERS["
"""How every viewer data file starts."""
MARKDOWN_HEAD = "# softprop-data leaderboard\n\nThe published softprop-data leaderboard"
HTML_HEAD = '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
_HTML_TITLE = "<title>softprop-data leaderboard</title>"
_HEAD_BYTES = 4096
_HEADS = {"README.md": (MARKDOWN_HEAD,), "index.html": (HTML_HEAD, _HTML_TITLE)}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _foreign(path: Path, what_to_do: str = "pass --overwrite to replace it") -> OutputExistsError:
    return OutputExistsError(
        f"{path}: not written by leaderboard render (not in its {MANIFEST_NAME}, not in its format); "
        f"move it away or {what_to_do}"
    )


def _read_manifest(folder: Path) -> dict[str, str]:
    """The manifest's files (relative path to sha256); none where there is no manifest; a foreign one is refused."""
    path = folder / MANIFEST_NAME
    if not path.exists() and not path.is_symlink():
        return {}
    refusal = OutputExistsError(
        f"{path}: not a manifest that leaderboard render wrote; move it away or pass --overwrite to replace it"
    )
    try:
        document = load_json(path, what="render manifest")
    except SoftPropError:
        raise refusal from None
    files = document.get("files") if isinstance(document, dict) else None
    if not isinstance(files, dict) or document.get("format") != MANIFEST_FORMAT:
        raise refusal
    return {str(name): str(sha) for name, sha in files.items()}


def _listed(path: Path, name: str, manifest: Mapping[str, str]) -> bool:
    try:
        return name in manifest and _sha256(path) == manifest[name]
    except OSError:
        return False


def _page_in_format(path: Path, heads: Sequence[str]) -> bool:
    try:
        with path.open("rb") as handle:
            head = handle.read(_HEAD_BYTES).decode("utf-8", errors="replace")
    except OSError:
        return False
    return head.startswith(heads[0]) and all(text in head for text in heads[1:])


def _entry_in_format(path: Path) -> bool:
    try:
        return entry_file_name(read_entry_file(path)) == path.name
    except SoftPropError:
        return False


def _viewer_in_format(path: Path) -> bool:
    return path.suffix == ".js" and _page_in_format(path, (VIEWER_PREFIX,))


def _is_own(path: Path, name: str, manifest: Mapping[str, str]) -> bool:
    """A regular file (not a link) that render wrote: listed with its sha256, or in render's format."""
    if path.is_symlink() or not path.is_file():
        return False
    if _listed(path, name, manifest):
        return True
    if name in _HEADS:
        return _page_in_format(path, _HEADS[name])
    return _viewer_in_format(path) if name.startswith(f"{VIEWERS}/") else _entry_in_format(path)


def claim_folder(folder: Path, overwrite: bool) -> None:
    """Refuse (``OutputExistsError``) to render into ``folder`` where that would replace what render did not write.

    With ``overwrite`` only a file where the folder goes and a folder where a page goes are refused.
    """
    if folder.exists() and not folder.is_dir():
        raise OutputExistsError(f"{folder}: is a file; give a folder for README.md, index.html and entries/")
    for name in PAGES:
        if (folder / name).is_dir() and not (folder / name).is_symlink():
            raise OutputExistsError(f"{folder / name}: is a folder; move it away, render writes a file there")
    if overwrite or not folder.exists():
        return
    manifest = _read_manifest(folder)
    for name in PAGES:
        path = folder / name
        if (path.exists() or path.is_symlink()) and not _is_own(path, name, manifest):
            raise _foreign(path)
    for name in (ENTRIES, VIEWERS):
        _claim_subfolder(folder / name, manifest)


def _claim_subfolder(subfolder: Path, manifest: Mapping[str, str]) -> None:
    """entries/ and viewers/ are replaced whole, so every file in them must be render's."""
    if not subfolder.exists() and not subfolder.is_symlink():
        return
    if subfolder.is_symlink() or not subfolder.is_dir():
        raise _foreign(subfolder)
    for path in sorted(subfolder.iterdir()):
        if not _is_own(path, f"{subfolder.name}/{path.name}", manifest):
            raise _foreign(path, f"pass --overwrite to delete it (render replaces {subfolder.name}/ whole)")


def write_page(path: Path, text: str) -> None:
    with atomic_destination(path) as temporary:
        temporary.write_text(text, encoding="utf-8")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _swap_in(temporary: Path, folder: Path) -> None:
    """Put the finished ``temporary`` folder at ``folder``, the old one moved aside first and then deleted."""
    previous = temporary_sibling(folder)
    try:
        if folder.exists() or folder.is_symlink():
            os.replace(folder, previous)
        os.replace(temporary, folder)
    except OSError as error:
        if previous.exists() and not folder.exists():
            os.replace(previous, folder)
        raise LeaderboardError(
            f"{folder}: cannot replace it ({error.strerror or error}); is another render writing there? "
            "render again once it is done"
        ) from None
    _remove(previous)


def write_folder(folder: Path, files: Mapping[str, str]) -> list[Path]:
    """A fresh ``folder`` of ``files`` (name to text), swapped in whole: no stale or half-written file is ever left.

    With no files, the folder is removed (render owns it whole).
    """
    remove_stale_siblings(folder)
    temporary = temporary_sibling(folder)
    try:
        temporary.mkdir(parents=True)
        for name, text in files.items():
            (temporary / name).write_text(text, encoding="utf-8")
        _swap_in(temporary, folder)
        if not files:
            _remove(folder)
    except OSError as error:
        raise storage_error(folder, error) from error
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    return sorted(folder / name for name in files)


def write_manifest(folder: Path, written: Sequence[Path]) -> Path:
    """``.softprop-render.json``: every file render wrote, relative to ``folder``, with its sha256."""
    files = {path.relative_to(folder).as_posix(): _sha256(path) for path in written}
    document = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "files": files}
    path = folder / MANIFEST_NAME
    write_page(path, dumps_strict(document, indent=2, sort_keys=True) + "\n")
    return path
