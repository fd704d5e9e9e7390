"""The official split of a preset's dataset (``split --preset``): by session, the preset's test sessions.

A v1 preset's split (four sessions, the last one the test part) is written exactly as before, a 1.0
manifest whose leakage report has no shape-space figure, so the published ``split_sha256`` still
match. A v2 preset (``generation`` 2) also names its ``val_sessions``: the split has train, val and
test parts, and its leakage report adds the shape-space figure (manifest 1.1).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from softprop_data._atomic import check_output_folder, refuse_existing, refuse_same_file
from softprop_data.format.reader import open_dataset
from softprop_data.splits.errors import SplitError
from softprop_data.splits.make import Progress, WrittenSplit, make_split
from softprop_data.splits.manifest import write_manifest

if TYPE_CHECKING:
    from softprop_data.simulate.presets import Preset

__all__ = ["OfficialSplit", "official_split", "preset_generation", "preset_val_sessions"]


@dataclass(frozen=True)
class OfficialSplit(WrittenSplit):
    """What ``official_split`` wrote, and whether the data is the full-size preset (the published fingerprint)."""

    full_size: bool


def preset_generation(preset: Preset) -> int:
    """1 for a v1 preset, 2 for a v2 one: the preset's ``generation`` (or its configuration's), else 1."""
    found: object = getattr(preset, "generation", None)
    if found is None:
        found = getattr(preset.config(), "generation", 1)
    return int(found) if isinstance(found, int) else 1


def preset_val_sessions(preset: Preset) -> tuple[str, ...]:
    """The sessions of the preset's val part (none for a v1 preset)."""
    return tuple(getattr(preset, "val_sessions", ()))


def official_split(
    dataset_path: str | os.PathLike[str],
    preset: str | Preset,
    output: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> OfficialSplit:
    """Write the preset's official split manifest of the dataset (any scale of the preset) to ``output``."""
    from softprop_data.simulate.presets import get_preset  # the preset table, loaded only when a preset is asked for

    destination = Path(output)
    refuse_same_file(destination, [Path(dataset_path)], inside=False)
    refuse_existing(destination, overwrite)
    check_output_folder(destination)
    chosen = get_preset(preset) if isinstance(preset, str) else preset
    dataset_path = Path(dataset_path)
    with open_dataset(dataset_path) as dataset:
        if dataset.body.name != chosen.body:
            raise SplitError(
                f"{dataset_path}: body {dataset.body.name!r} is not preset {chosen.name}'s {chosen.body!r}; "
                f"simulate it with softprop-data simulate --preset {chosen.name}"
            )
        val_sessions = preset_val_sessions(chosen)
        for part, named in (("test", chosen.test_sessions), ("val", val_sessions)):
            missing = [session for session in named if session not in dataset.sessions]
            if missing:
                raise SplitError(
                    f"{dataset_path}: has no session {', '.join(missing)}, the {part} part of preset {chosen.name}; "
                    f"its sessions are {', '.join(dataset.sessions)}"
                )
        full_size = str(dataset.attrs.get("source_sha256", "")) == chosen.config().sha256()
    manifest = make_split(
        dataset_path,
        chosen.split_method,
        seed=chosen.seed,
        test_sessions=chosen.test_sessions,
        val_sessions=val_sessions,
        name=f"{chosen.name}-official",
        shape=preset_generation(chosen) >= 2,  # v1: the 1.0 manifest, byte for byte
        progress=progress,
    )
    return OfficialSplit(destination, write_manifest(manifest, destination), manifest, full_size)
