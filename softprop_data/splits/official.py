"""The official split of a preset's dataset (``split --preset``): by session, the preset's test sessions.

A v1 preset's split (four sessions, the last one the test part) is written exactly as before, a 1.0
manifest whose leakage report has no shape-space figure, so the published ``split_sha256`` still
match. A v2 preset (``generation`` 2) also names its ``val_sessions``: the split has train, val and
test parts, and its leakage report adds the shape-space figure (manifest 1.1). A v3 preset
(``generation`` 3) has two boards, ``interp`` and ``compose`` (``Preset.boards``), and one manifest each
(``board``, named ``<preset>-<board>``): the same train and val parts, the board's test sessions as
the test part and the other board's test sessions as the ``dropped`` part, never trained on. Both
record the same ``training_identity`` (manifest 1.2), so a model trained on one board's manifest is
scored on either.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from softprop_data._atomic import check_output_folder, refuse_existing, refuse_same_file
from softprop_data.errors import UsageError
from softprop_data.format.reader import open_dataset
from softprop_data.splits.errors import SplitError
from softprop_data.splits.make import Progress, WrittenSplit, make_split
from softprop_data.splits.manifest import with_training_identity, write_manifest

if TYPE_CHECKING:
    from softprop_data.simulate.presets import Preset

__all__ = ["OfficialSplit", "board_sessions", "official_split", "preset_generation", "preset_val_sessions"]


@dataclass(frozen=True)
class OfficialSplit(WrittenSplit):
    """What ``official_split`` wrote, and whether the data is the full-size preset (the published fingerprint)."""

    full_size: bool
    board: str | None = None  # a v3 preset's board; None for the one official split of a v1 or v2 preset


def preset_generation(preset: Preset) -> int:
    """1 for a v1 preset, 2 for a v2 one: the preset's ``generation`` (or its configuration's), else 1."""
    found: object = getattr(preset, "generation", None)
    if found is None:
        found = getattr(preset.config(), "generation", 1)
    return int(found) if isinstance(found, int) else 1


def preset_val_sessions(preset: Preset) -> tuple[str, ...]:
    """The sessions of the preset's val part (none for a v1 preset)."""
    return tuple(getattr(preset, "val_sessions", ()))


def board_sessions(preset: Preset, board: str | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(test sessions, dropped sessions) of the preset's ``board``; a v1 or v2 preset's own test sessions and none.

    Refuses (``UsageError``) a v3 preset without a board, a board of a preset that has none, and an unknown board.
    """
    boards = dict(preset.boards)
    if not boards:
        if board is not None:
            raise UsageError(
                f"preset {preset.name} has one official split and no boards; leave out --board {board} "
                "(only v3 presets have the interp and compose boards)"
            )
        return tuple(preset.test_sessions), ()
    names = " or ".join(f"--board {name}" for name in boards)
    if board is None:
        raise UsageError(f"preset {preset.name} has the boards {' and '.join(boards)}; give {names}")
    if board not in boards:
        raise UsageError(f"preset {preset.name} has no board {board!r}; give {names}")
    dropped = tuple(session for name, sessions in boards.items() if name != board for session in sessions)
    return tuple(boards[board]), dropped


def official_split(
    dataset_path: str | os.PathLike[str],
    preset: str | Preset,
    output: str | os.PathLike[str],
    *,
    board: str | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> OfficialSplit:
    """Write the preset's official split manifest of the dataset (any scale of the preset) to ``output``.

    A v3 preset needs its ``board`` (``interp`` or ``compose``); a v1 or v2 preset takes none (``UsageError``).
    """
    from softprop_data.simulate.presets import get_preset  # the preset table, loaded only when a preset is asked for

    chosen = get_preset(preset) if isinstance(preset, str) else preset
    test_sessions, dropped_sessions = board_sessions(chosen, board)
    destination = Path(output)
    refuse_same_file(destination, [Path(dataset_path)], inside=False)
    refuse_existing(destination, overwrite)
    check_output_folder(destination)
    dataset_path = Path(dataset_path)
    with open_dataset(dataset_path) as dataset:
        if dataset.body.name != chosen.body:
            raise SplitError(
                f"{dataset_path}: body {dataset.body.name!r} is not preset {chosen.name}'s {chosen.body!r}; "
                f"simulate it with softprop-data simulate --preset {chosen.name}"
            )
        val_sessions = preset_val_sessions(chosen)
        of = f"preset {chosen.name}" if board is None else f"board {board} of preset {chosen.name}"
        for part, named in (("test", test_sessions), ("val", val_sessions), ("dropped", dropped_sessions)):
            missing = [session for session in named if session not in dataset.sessions]
            if missing:
                raise SplitError(
                    f"{dataset_path}: has no session {', '.join(missing)}, the {part} part of {of}; "
                    f"its sessions are {', '.join(dataset.sessions)}"
                )
        full_size = str(dataset.attrs.get("source_sha256", "")) == chosen.config().sha256()
    manifest = make_split(
        dataset_path,
        chosen.split_method,
        seed=chosen.seed,
        test_sessions=test_sessions,
        val_sessions=val_sessions,
        dropped_sessions=dropped_sessions,
        name=f"{chosen.name}-official" if board is None else f"{chosen.name}-{board}",
        shape=preset_generation(chosen) >= 2,  # v1: the 1.0 manifest, byte for byte
        progress=progress,
    )
    if board is not None:  # manifest 1.2: the identity both boards share
        manifest = with_training_identity(manifest)
    return OfficialSplit(destination, write_manifest(manifest, destination), manifest, full_size, board)
