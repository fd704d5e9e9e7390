"""The leakage report: how close test frames are to training frames, in time, in the KNN thumbnail space and,
where asked (``shape``), in shape space (``shape.py``: truth surfaces, or ground-truth clouds)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from softprop_data.features import thumbnail_features
from softprop_data.format.reader import SoftPropDataset
from softprop_data.splits.manifest import LeakageReport
from softprop_data.splits.methods import Frames
from softprop_data.splits.shape import shape_leakage

__all__ = ["leakage_report"]


def _thumbnails(dataset: SoftPropDataset, progress: Callable[[int], None] | None) -> npt.NDArray[np.float32]:
    rows = []
    for index in range(len(dataset)):
        rows.append(thumbnail_features(dataset, index))
        if progress is not None:
            progress(1)
    return np.stack(rows)


def _nearest_distances(
    queries: npt.NDArray[np.float32], references: npt.NDArray[np.float32]
) -> npt.NDArray[np.float64]:
    """Exact nearest-neighbour L2 distances, in blocks (thumbnails are small, clouds of them are not)."""
    reference_norms = (references.astype(np.float64) ** 2).sum(axis=1)
    out = np.empty(len(queries))
    for start in range(0, len(queries), 512):
        block = queries[start : start + 512].astype(np.float64)
        squared = (
            (block**2).sum(axis=1)[:, None] + reference_norms[None, :] - 2.0 * block @ references.T.astype(np.float64)
        )
        out[start : start + 512] = np.sqrt(np.maximum(squared.min(axis=1), 0.0))
    return out


def _gaps_to_train(
    frames: Frames, train: npt.NDArray[np.bool_], test: npt.NDArray[np.bool_]
) -> tuple[list[float], int]:
    """Per test frame, ms to the nearest training frame of its session; and how many test frames have none."""
    sessions = np.asarray(frames.sessions)
    gaps = []
    lonely = 0
    for index in np.flatnonzero(test):
        same = train & (sessions == sessions[index])
        if not same.any():
            lonely += 1
            continue
        gaps.append(float(np.abs(frames.times_ns[same] - frames.times_ns[index]).min()) / 1e6)
    return gaps, lonely


def leakage_report(
    dataset: SoftPropDataset,
    frames: Frames,
    labels: list[str],
    progress: Callable[[int], None] | None = None,
    *,
    shape: bool = True,
) -> LeakageReport:
    """The report; ``shape=False`` leaves out the shape-space figure (a 1.0 report, as v1 presets publish)."""
    train = np.array([label == "train" for label in labels])
    test = np.array([label == "test" for label in labels])
    sessions = np.asarray(frames.sessions)
    gaps, lonely = _gaps_to_train(frames, train, test)
    thumbnails = _thumbnails(dataset, progress)
    consecutive = [
        float(np.linalg.norm(thumbnails[i + 1] - thumbnails[i]))
        for i in range(len(thumbnails) - 1)
        if sessions[i] == sessions[i + 1]
    ]
    typical = float(np.median(consecutive)) if consecutive else 0.0
    fraction = 0.0
    if test.any() and train.any():
        nearest = _nearest_distances(thumbnails[test], thumbnails[train])
        fraction = float(np.mean(nearest < typical))
    median = float(np.median(gaps)) if gaps else None
    measured = shape_leakage(dataset, frames, train, test) if shape else None
    worst = fraction if measured is None else max(fraction, measured.fraction)
    level = "high" if worst > 0.25 else "moderate" if worst > 0.05 else "low"
    gap_text = (
        f"median {median:.0f} ms from training frames of the same session"
        if median is not None
        else "no training frame shares a session"
    )
    report = LeakageReport(median, min(gaps) if gaps else None, lonely, typical, fraction, "")
    if measured is None:
        verdict = f"{level} leakage: {fraction:.0%} of test frames have a near-duplicate in training; {gap_text}"
        return dataclasses.replace(report, verdict=verdict)
    verdict = (
        f"{level} leakage: {fraction:.0%} of test frames have a near-duplicate in training in image space, "
        f"{measured.fraction:.0%} in shape space ({measured.distance} < {measured.threshold_mm:.2f} mm); {gap_text}"
    )
    return dataclasses.replace(
        report,
        verdict=verdict,
        shape_near_duplicate_fraction=measured.fraction,
        shape_threshold_mm=measured.threshold_mm,
        shape_distance=measured.distance,
    )
