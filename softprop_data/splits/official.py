"""The official split of a preset's dataset (``split --preset``): by session, the preset's test sessions."""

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

__all__ = ["OfficialSplit", "official_split"]


@dataclass(frozen=True)
class OfficialSplit(WrittenSplit):
    """What ``official_split`` wrote, and whether the data is the full-size preset (the published fingerprint)."""

    full_size: bool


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
        missing = [session for session in chosen.test_sessions if session not in dataset.sessions]
        if missing:
            raise SplitError(
                f"{dataset_path}: has no session {', '.join(missing)}, the test part of preset {chosen.name}; "
                f"its sessions are {', '.join(dataset.sessions)}"
            )
        full_size = str(dataset.attrs.get("source_sha256", "")) == chosen.config().sha256()
    manifest = make_split(
        dataset_path,
        chosen.split_method,
        seed=chosen.seed,
        test_sessions=chosen.test_sessions,
        name=f"{chosen.name}-official",
        progress=progress,
    )
    return OfficialSplit(destination, write_manifest(manifest, destination), manifest, full_size)
