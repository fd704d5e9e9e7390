"""Leakage in shape space: how close each test frame's surface is to the nearest training frame's.

The rule is the image space's (``leakage.py``): a test frame is a near-duplicate when its nearest
training frame is closer than the median distance between consecutive frames of one session. The
distance is, where every train and test frame stores the noiseless truth (format 1.1), the RMS
vertex distance between the truth surfaces (``truth_rms``, mm): ``sqrt(mean_i |a_i - b_i|²)`` over a
fixed subset of ``TRUTH_VERTICES`` vertices of ``/body/rest_shape`` (evenly spaced indices), which
makes each frame one flat vector whose L2 norm over ``sqrt(K)`` is the RMS, so the nearest training
frame is one blocked matrix product. Elsewhere it is the Chamfer distance between the ground-truth
clouds (``cloud_chamfer``, mm, ``mean_a d(a, B) / 2 + mean_b d(b, A) / 2`` as ``chamfer_mm``), all views
merged in the body frame and subsampled to ``CLOUD_POINTS`` points (evenly spaced indices), exact over
every training frame in blocks.

Cost, measured on this project's shared 2-core machine: ``truth_rms`` reads each session's truth once
(bounded reads) and its nearest-frame search takes 0.3 s for 600 test against 2,500 training frames
(768-float vectors); ``cloud_chamfer`` is O(test x train x CLOUD_POINTS²), about 60 ms per test frame
against 2,400 training frames (50 s for 800 test frames): a fallback for data without truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset
from softprop_data.splits.methods import Frames

__all__ = ["CLOUD_POINTS", "TRUTH_VERTICES", "ShapeLeakage", "shape_leakage"]

TRUTH_VERTICES = 256
CLOUD_POINTS = 32
_BLOCK_BYTES = 32 * 1024 * 1024  # float64 working set of one blocked step

Distance = Literal["truth_rms", "cloud_chamfer"]


@dataclass(frozen=True)
class ShapeLeakage:
    fraction: float  # test frames whose nearest training surface is closer than threshold_mm
    threshold_mm: float  # median distance between consecutive frames of one session
    distance: Distance
    measured_test_frames: int


def _session_rows(dataset: SoftPropDataset) -> list[tuple[str, int]]:
    return [(session, len(dataset.session_range(session))) for session in dataset.sessions]


def truth_vectors(dataset: SoftPropDataset) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]] | None:
    """Per frame (file order), the subsampled truth vertices flattened and scaled by 1/sqrt(K), and presence."""
    rest = dataset.body.rest_shape
    if not dataset.has_truth or rest is None or len(rest) == 0:
        return None
    picks = np.unique(np.linspace(0, len(rest) - 1, min(TRUTH_VERTICES, len(rest))).round().astype(np.intp))
    scale = np.float32(1.0 / np.sqrt(len(picks)))
    vectors, present = [], []
    for session, count in _session_rows(dataset):
        block = dataset.truth_block(session, 0, count) if count else None
        if block is None:
            vectors.append(np.zeros((count, 3 * len(picks)), np.float32))
            present.append(np.zeros(count, np.bool_))
            continue
        vectors.append(block[0][:, picks].reshape(count, -1) * scale)
        present.append(np.asarray(block[1], dtype=np.bool_))
    return np.concatenate(vectors), np.concatenate(present)


def cloud_samples(dataset: SoftPropDataset) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Per frame (file order), ``CLOUD_POINTS`` points of the ground-truth clouds of all views, and presence."""
    samples, present = [], []
    for session, count in _session_rows(dataset):
        columns = [dataset.view_clouds(view, session, 0, count) for view in dataset.views]
        for local in range(count):
            parts = [column[local].points for column in columns if column[local] is not None]  # type: ignore[union-attr]
            merged = np.concatenate(parts) if parts else np.zeros((0, 3), np.float32)
            if len(merged) == 0:
                samples.append(np.zeros((CLOUD_POINTS, 3), np.float32))
                present.append(False)
                continue
            picks = np.linspace(0, len(merged) - 1, CLOUD_POINTS).round().astype(np.intp)
            samples.append(np.asarray(merged[picks], dtype=np.float32))
            present.append(True)
    if not samples:
        return np.zeros((0, CLOUD_POINTS, 3), np.float32), np.zeros(0, np.bool_)
    return np.stack(samples), np.array(present, dtype=np.bool_)


def nearest_l2(queries: npt.NDArray[np.float32], references: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
    """Exact nearest-neighbour L2 distance of each query row to the reference rows, in blocks."""
    reference_norms = (references.astype(np.float64) ** 2).sum(axis=1)
    step = max(1, _BLOCK_BYTES // 8 // max(len(references), 1))
    out = np.empty(len(queries))
    for start in range(0, len(queries), step):
        block = queries[start : start + step].astype(np.float64)
        squared = (block**2).sum(axis=1)[:, None] + reference_norms[None, :] - 2.0 * block @ references.T
        out[start : start + step] = np.sqrt(np.maximum(squared.min(axis=1), 0.0))
    return out


def chamfer_to_each(query: npt.NDArray[np.floating], clouds: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
    """Chamfer distance (mm) of one (M, 3) cloud to each of ``clouds`` (n, M, 3), in blocks (float32 work)."""
    out = np.empty(len(clouds))
    query = np.asarray(query, dtype=np.float32)
    clouds = np.asarray(clouds, dtype=np.float32)
    step = max(1, _BLOCK_BYTES // 4 // (clouds.shape[1] * len(query)))
    query_norms = (query**2).sum(axis=1)
    cloud_norms = (clouds**2).sum(axis=2)
    for start in range(0, len(clouds), step):
        block = clouds[start : start + step]
        squared = block @ (-2.0 * query.T).astype(np.float32)  # (b, M_block, M_query)
        squared += cloud_norms[start : start + step, :, None]
        squared += query_norms[None, None, :]
        to_block = np.sqrt(np.maximum(squared.min(axis=1), 0.0))  # each query point to the block's cloud
        to_query = np.sqrt(np.maximum(squared.min(axis=2), 0.0))
        out[start : start + step] = 0.5 * to_block.mean(axis=1, dtype=np.float64) + 0.5 * to_query.mean(
            axis=1, dtype=np.float64
        )
    return out


def _consecutive(frames: Frames, present: npt.NDArray[np.bool_]) -> npt.NDArray[np.intp]:
    """Indices i where frames i and i + 1 are of one session and both measurable."""
    sessions = np.asarray(frames.sessions)
    same = (sessions[1:] == sessions[:-1]) & present[1:] & present[:-1]
    return np.flatnonzero(same)


def shape_leakage(
    dataset: SoftPropDataset, frames: Frames, train: npt.NDArray[np.bool_], test: npt.NDArray[np.bool_]
) -> ShapeLeakage | None:
    """The shape-space figure (see the module doc), or None where nothing can be measured."""
    truth = truth_vectors(dataset)
    if truth is not None and truth[1][train | test].all():
        vectors, present = truth
        pairs = _consecutive(frames, present)
        if len(pairs) == 0 or not test.any() or not train.any():
            return None
        threshold = float(np.median(np.linalg.norm(vectors[pairs + 1] - vectors[pairs], axis=1)))
        nearest = nearest_l2(vectors[test], vectors[train])
        return ShapeLeakage(float(np.mean(nearest < threshold)), threshold, "truth_rms", int(test.sum()))
    clouds, present = cloud_samples(dataset)
    pairs = _consecutive(frames, present)
    queries, references = test & present, train & present
    if len(pairs) == 0 or not queries.any() or not references.any():
        return None
    samples = clouds
    steps = [float(chamfer_to_each(samples[i], samples[i + 1 : i + 2])[0]) for i in pairs.tolist()]
    threshold = float(np.median(steps))
    train_clouds = samples[references]
    nearest = np.array([chamfer_to_each(samples[i], train_clouds).min() for i in np.flatnonzero(queries)])
    return ShapeLeakage(float(np.mean(nearest < threshold)), threshold, "cloud_chamfer", int(queries.sum()))
