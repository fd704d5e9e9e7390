"""``make_split``: a dataset's frames assigned to parts, with the leakage report; ``write_split`` also saves it."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from softprop_data._atomic import check_output_folder, refuse_existing, refuse_same_file
from softprop_data.format.reader import open_dataset
from softprop_data.splits.errors import SplitError
from softprop_data.splits.leakage import leakage_report
from softprop_data.splits.manifest import (
    PART_ORDER,
    SPLIT_VERSION,
    SPLIT_VERSION_SHAPE,
    SplitManifest,
    SplitPart,
    write_manifest,
)
from softprop_data.splits.methods import METHODS, Method, SplitOptions, assign, read_frames

__all__ = ["WrittenSplit", "make_split", "split_with", "write_split"]

Progress = Callable[[int], None]


@dataclass(frozen=True)
class WrittenSplit:
    """A manifest written to ``path``, and its sha256 (what submissions and results cite)."""

    path: Path
    sha256: str
    manifest: SplitManifest


def make_split(
    dataset_path: str | os.PathLike[str],
    method: Method,
    *,
    seed: int = 0,
    ratio: Sequence[float] = (5.0, 1.0),
    val_ratio: float = 0.0,
    test_sessions: Sequence[str] = (),
    val_sessions: Sequence[str] = (),
    dropped_sessions: Sequence[str] = (),
    fold: int = 0,
    folds: int = 5,
    by: str = "deformation",
    block_s: float = 5.0,
    gap_ms: float = 0.0,
    name: str | None = None,
    leakage: bool = True,
    shape: bool = True,
    progress: Progress | None = None,
) -> SplitManifest:
    """Split the dataset at ``dataset_path``; the manifest is returned, ``write_manifest`` saves it.

    ``leakage=False`` leaves the report out; ``shape=False`` only its shape-space figure (manifest 1.0).
    """
    options = SplitOptions(
        ratio=tuple(float(value) for value in ratio),
        val_ratio=float(val_ratio),
        test_sessions=tuple(test_sessions),
        fold=int(fold),
        folds=int(folds),
        by=by,
        block_s=float(block_s),
        gap_ms=float(gap_ms),
        val_sessions=tuple(val_sessions),
        dropped_sessions=tuple(dropped_sessions),
    )
    return split_with(
        dataset_path, method, options, seed=seed, name=name, leakage=leakage, shape=shape, progress=progress
    )


def write_split(
    dataset_path: str | os.PathLike[str],
    method: Method,
    output: str | os.PathLike[str],
    options: SplitOptions | None = None,
    *,
    seed: int = 0,
    name: str | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> WrittenSplit:
    """``make_split`` with the leakage report, written to ``output`` (refused if it exists, unless ``overwrite``)."""
    destination = Path(output)
    refuse_same_file(destination, [Path(dataset_path)], inside=False)
    refuse_existing(destination, overwrite)
    check_output_folder(destination)
    manifest = split_with(dataset_path, method, options or SplitOptions(), seed=seed, name=name, progress=progress)
    return WrittenSplit(destination, write_manifest(manifest, destination), manifest)


def split_with(
    dataset_path: str | os.PathLike[str],
    method: Method,
    options: SplitOptions,
    *,
    seed: int = 0,
    name: str | None = None,
    leakage: bool = True,
    shape: bool = True,
    progress: Progress | None = None,
) -> SplitManifest:
    """``make_split`` with the method's options as one record."""
    if method not in METHODS:
        raise SplitError(f"unknown split method {method!r}; use one of {', '.join(METHODS)}")
    salt = f"softprop-split/{seed}"
    with open_dataset(dataset_path) as dataset:
        frames = read_frames(dataset)
        labels = assign(dataset, frames, method, salt, options)
        for required in ("train", "test"):
            if required not in labels:
                raise SplitError(
                    f"{dataset.path}: the {method} split leaves the {required} part empty "
                    f"({len(dataset.sessions)} sessions, {len(labels)} frames); change the ratio, sessions or fold"
                )
        if (options.val_ratio > 0 or (method == "session" and options.val_sessions)) and "val" not in labels:
            raise SplitError(f"{dataset.path}: val ratio {options.val_ratio} leaves the val part empty; raise it")
        report = leakage_report(dataset, frames, labels, progress, shape=shape) if leakage else None
        parts = []
        for part_name in PART_ORDER:
            indices = [i for i, label in enumerate(labels) if label == part_name]
            if part_name in ("val", "dropped") and not indices:
                continue
            uids = tuple(sorted(frames.uids[i] for i in indices))
            parts.append(SplitPart(part_name, uids, tuple(sorted({frames.sessions[i] for i in indices}))))
        return SplitManifest(
            name=name or f"{dataset.name}-{method}-seed{seed}",
            method=method,
            parameters=options.parameters(method),
            seed=seed,
            dataset_name=dataset.name,
            dataset_fingerprint=dataset.fingerprint,
            parts=tuple(parts),
            leakage=report,
            counts={part.name: len(part.frame_uids) for part in parts},
            version=SPLIT_VERSION_SHAPE if report is not None and report.has_shape else SPLIT_VERSION,
        )
