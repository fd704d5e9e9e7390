"""Registering outside views on a shared target by ICP, and the dataset-wide normalization.

Views recorded separately (Kinects that interfere are run one at a time) see one calibration
target. ``register_views`` aligns every view's cloud of it onto the reference view's, in the
world frame, by point-to-plane ICP from the initial guess of the mapping file.

The target must constrain all six degrees of freedom in the part that every view sees: at least
three planes with linearly independent normals (a box seen at a corner so that each view sees the
same three faces, a room corner, three boards at odd angles). One plane lets ICP slide in the
plane and spin about its normal; two let it slide along their common line. A sphere leaves the
rotations free. Prefer unequal sides: a cube's corner looks the same turned by 120 degrees.
A guess far off lets ICP lock onto such a symmetry with a fair fitness, so a view that ICP turns
by more than ``max_rotation_deg`` (20) from its guess is refused, even where ICP found the truth:
a mapping's guess should be within a few degrees.

ICP runs coarse to fine: correspondences within 4, 2, then 1 times ``max_distance_mm``, the last
stage giving the fitness (the fraction of the view's points within ``max_distance_mm`` of the
reference cloud) and the RMSE of those.

The normalization maps millimetres to the decoders' [-1, 1] cube: center = the centre of the
bounding box of every cloud, scale = half its largest extent times ``margin`` (default 1.05, so
that the extreme points land at about +-0.95 and a model's small overshoot stays in range).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from softprop_data._open3d import open3d
from softprop_data.errors import ConversionError

__all__ = ["RegisteredView", "normalization_for", "register_views", "to_mm", "to_normalized"]

FloatArray = npt.NDArray[np.floating[Any]]
Matrix = npt.NDArray[np.float64]

_STAGES = (4.0, 2.0, 1.0)
_CONVERGED_MM = 0.01  # one more ICP iteration moves no point further than this


@dataclass(frozen=True)
class RegisteredView:
    """A view's registered pose. ``converged`` is False when ICP stopped at the iteration limit still moving."""

    T_world_view: Matrix
    fitness: float
    rmse_mm: float
    converged: bool


def _cloud(points: FloatArray, where: str) -> Any:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 10:
        raise ConversionError(
            f"the target cloud of {where} has {len(points)} valid points; ICP needs the target in view "
            "(check the view's depth stream and crop)"
        )
    o3d = open3d()
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))


def _target(points: FloatArray, T_world_view: Matrix, max_distance_mm: float, where: str) -> Any:
    o3d = open3d()
    cloud = _cloud(points, where).transform(T_world_view)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0 * max_distance_mm, max_nn=30))
    return cloud


def _icp(source: Any, target: Any, initial: Matrix, distance: float, iterations: int) -> Any:
    registration = open3d().pipelines.registration
    return registration.registration_icp(
        source,
        target,
        distance,
        initial,
        registration.TransformationEstimationPointToPlane(),
        registration.ICPConvergenceCriteria(max_iteration=iterations),
    )


def _still_moving(source: Any, target: Any, pose: Matrix, distance: float) -> bool:
    step = np.asarray(_icp(source, target, pose, distance, 1).transformation)
    points = np.asarray(source.points)
    moved = points @ (step[:3, :3] - pose[:3, :3]).T + (step[:3, 3] - pose[:3, 3])
    return bool(np.max(np.linalg.norm(moved, axis=1)) > _CONVERGED_MM)


def _register(source: Any, target: Any, initial: Matrix, max_distance_mm: float, iterations: int) -> RegisteredView:
    pose = np.asarray(initial, dtype=np.float64)
    for factor in _STAGES:
        result = _icp(source, target, pose, factor * max_distance_mm, iterations)
        pose = np.asarray(result.transformation, dtype=np.float64).copy()
    moving = _still_moving(source, target, pose, max_distance_mm)
    return RegisteredView(pose, float(result.fitness), float(result.inlier_rmse), not moving)


def register_views(
    clouds: Mapping[str, FloatArray],
    initial: Mapping[str, FloatArray],
    reference: str,
    *,
    max_distance_mm: float = 20.0,
    iterations: int = 100,
    min_fitness: float = 0.5,
    max_rotation_deg: float = 20.0,
) -> dict[str, RegisteredView]:
    """T_world_view of every view, each view's target cloud (N, 3) mm, in its camera frame, ICP'd onto the reference's.

    ``initial`` holds every view's guessed T_world_view; the reference keeps its own (fitness 1,
    RMSE 0). ``ConversionError`` when a view's fitness stays below ``min_fitness``, or when ICP
    turns it by more than ``max_rotation_deg`` from its guess: far from a guess, ICP locks onto
    a symmetry of the target (a box flipped by 90, 120 or 180 degrees reaches fitness 0.6 to 0.8).
    """
    for name in [reference, *clouds]:
        if name not in clouds or name not in initial:
            raise ConversionError(
                f"view {name!r} needs both a target cloud and an initial T_world_view for registration; "
                f"clouds have {sorted(clouds)}, initial guesses {sorted(initial)}"
            )
    reference_pose = np.asarray(initial[reference], dtype=np.float64)
    target = _target(clouds[reference], reference_pose, max_distance_mm, f"reference view {reference}")
    registered = {reference: RegisteredView(reference_pose.copy(), 1.0, 0.0, True)}
    for name, points in clouds.items():
        if name == reference:
            continue
        source = _cloud(points, f"view {name}")
        guess = np.asarray(initial[name], dtype=np.float64)
        result = _register(source, target, guess, max_distance_mm, iterations)
        _check(result, guess, f"ICP of view {name} onto reference view {reference}", min_fitness, max_rotation_deg)
        registered[name] = result
    return registered


def _rotation_deg(first: Matrix, second: Matrix) -> float:
    cosine = (np.trace(first[:3, :3].T @ second[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def _check(result: RegisteredView, guess: Matrix, what: str, min_fitness: float, max_rotation_deg: float) -> None:
    if result.fitness < min_fitness:
        rmse = f"{result.rmse_mm:.2f} mm" if result.fitness > 0 else "undefined (no point in reach)"
        raise ConversionError(
            f"{what} reached fitness {result.fitness:.3f} (below {min_fitness}) with RMSE {rmse}; "
            "check the initial guess in the mapping or the target"
        )
    turned = _rotation_deg(guess, result.T_world_view)
    if turned > max_rotation_deg:
        raise ConversionError(
            f"{what} turned the view by {turned:.1f} degrees from its initial guess (more than {max_rotation_deg}; "
            f"fitness {result.fitness:.3f}, RMSE {result.rmse_mm:.2f} mm): a correction this large cannot be told "
            "from ICP locking onto a symmetry of the target; check the initial guess in the mapping or the target"
        )


def normalization_for(clouds: Iterable[FloatArray], margin: float = 1.05) -> tuple[Matrix, float]:
    """(center (3,), scale) mapping every cloud (mm) into [-1, 1]: ``normalized = (mm - center) / scale``.

    One pass with a running bounding box, so the clouds may come from a generator. Non-finite
    points are ignored.
    """
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    for cloud in clouds:
        points = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points):
            low, high = np.minimum(low, points.min(axis=0)), np.maximum(high, points.max(axis=0))
    if not np.all(np.isfinite(low)):
        raise ConversionError("no cloud has a finite point, so there is no normalization; convert at least one view")
    scale = float(np.max(high - low)) / 2.0 * margin
    return (low + high) / 2.0, scale if scale > 0 else 1.0


def to_normalized(points_mm: FloatArray, center: FloatArray, scale: float) -> Matrix:
    return (np.asarray(points_mm, dtype=np.float64) - center) / scale


def to_mm(normalized: FloatArray, center: FloatArray, scale: float) -> Matrix:
    return np.asarray(normalized, dtype=np.float64) * scale + center
