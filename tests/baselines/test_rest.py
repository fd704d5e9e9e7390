"""The rest baseline: the whole rest surface as ``/views/all``, which ``score`` places in each view by the pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd
import pytest
from click.testing import CliRunner

from softprop_data.baselines import BaselineError, run_baseline
from softprop_data.cli import main
from softprop_data.format import open_dataset
from softprop_data.metrics.distances import KDTree
from softprop_data.metrics.oracle import poisson_spacing, surface_area
from softprop_data.metrics.visibility import neighbour_spacing, visible_points
from softprop_data.scoring.submission import ALL_VIEWS, open_submission

POINTS = 10_000


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """toy-v3 at scale 0.005 (five frames a training session, one a test session, held and turned by hand), its
    interp board, rest, scored."""
    root = tmp_path_factory.mktemp("rest")
    paths = {name: root / name for name in ("toy.h5", "split.json", "rest.h5", "scores")}
    data, split, rest = (str(paths[name]) for name in ("toy.h5", "split.json", "rest.h5"))
    commands = [
        ["simulate", "--preset", "toy-v3", "--scale", "0.005", "-o", data],
        ["split", data, "--preset", "toy-v3", "--board", "interp", "-o", split],
        ["baseline", "rest", data, "--split", split, "-o", rest],
        ["score", data, "--split", split, "--submission", rest, "-o", str(paths["scores"])],
    ]
    for command in commands:
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 0, result.output
    return paths


def _face_shares(vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.intp], axis: int) -> float:
    """The share of the mesh's area whose triangles' centroids lie above the body's centre along ``axis``."""
    a, b, c = (vertices[faces[:, corner]] for corner in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    centre = vertices[:, axis].mean()
    return float(areas[(a + b + c)[:, axis] / 3 > centre].sum() / areas.sum())


def test_rest_is_ten_thousand_area_samples_of_the_whole_rest_surface_for_every_frame(toy: dict[str, Path]) -> None:
    with open_dataset(toy["toy.h5"]) as dataset, open_submission(toy["rest.h5"]) as submission:
        assert list(submission.views) == [ALL_VIEWS] and submission.info.training_split_sha256 is None
        vertices = np.asarray(dataset.body.rest_shape, np.float64)
        faces = np.asarray(dataset.body.rest_faces, np.intp)
        first = submission.cloud(ALL_VIEWS, 0)
        assert first.shape == (POINTS, 3)
        for row in range(len(submission.frame_uids)):
            np.testing.assert_array_equal(submission.cloud(ALL_VIEWS, row), first)  # the rest shape: no pose applied
    points = first.astype(np.float64)
    # on the surface: as close to a dense reference sampling as that sampling's own spacing allows
    dense = _reference_samples(vertices, faces, 200_000)
    assert KDTree(dense).distances(points).max() < 3 * poisson_spacing(surface_area(vertices, faces), len(dense))
    # the whole surface, front and back: every rest vertex has a sample near it
    assert KDTree(points).distances(vertices).max() < 4 * poisson_spacing(surface_area(vertices, faces), POINTS)
    # by area: each half of the body holds its share of the area
    for axis in range(3):
        above = float((points[:, axis] > vertices[:, axis].mean()).mean())
        assert abs(above - _face_shares(vertices, faces, axis)) < 0.03


def _reference_samples(vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.intp], count: int) -> npt.NDArray:
    """Uniform by area, drawn independently of the package: triangles by area, then uniform barycentrics."""
    rng = np.random.default_rng(12345)
    a, b, c = (vertices[faces[:, corner]] for corner in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    chosen = rng.choice(len(faces), size=count, p=areas / areas.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return np.asarray(a[chosen] + u[:, None] * (b - a)[chosen] + v[:, None] * (c - a)[chosen])


def _nearest(queries: npt.NDArray, cloud: npt.NDArray) -> npt.NDArray:
    """Each query's distance to its nearest point of ``cloud``, by brute force (in chunks of queries)."""
    found = [
        np.sqrt(np.maximum(((chunk**2).sum(1)[:, None] + (cloud**2).sum(1)[None] - 2 * chunk @ cloud.T).min(1), 0))
        for chunk in np.array_split(queries, max(1, len(queries) // 500))
    ]
    return np.concatenate(found)


def _visible_hausdorff(points: npt.NDArray, truth: npt.NDArray, seen: npt.NDArray[np.bool_]) -> float:
    """max(seen prediction -> GT, GT -> whole prediction): the visible protocol's Hausdorff."""
    return float(max(_nearest(points[seen], truth).max(), _nearest(truth, points).max()))


def _reference(dataset_path: Path, points: npt.NDArray, uid: str, view: str, placed: bool) -> float:
    """The visible Hausdorff of ``points`` seen by ``view`` in frame ``uid``, placed by its pose or (not) at rest."""
    with open_dataset(dataset_path) as dataset:
        index = dataset.index_of(uid)
        pose = dataset.pose(index)
        assert pose is not None and pose.valid
        world_body = pose.matrix if placed else np.eye(4)
        camera = dataset.views[view]
        cloud = dataset.view_cloud(view, index)
        assert cloud is not None and cloud.pixel_class is not None
        seen = visible_points(
            points,
            np.linalg.inv(camera.extrinsics) @ world_body,
            camera.intrinsics,
            cloud.pixel_class,
            neighbour_spacing(KDTree(points)),
        )
        return _visible_hausdorff(points, np.asarray(cloud.points, np.float64), seen)


def test_score_places_the_rest_body_in_each_view_by_the_frames_pose(toy: dict[str, Path]) -> None:
    rows = pd.read_csv(toy["scores"] / "per_frame.csv")
    with open_submission(toy["rest.h5"]) as submission:
        points = submission.cloud(ALL_VIEWS, 0).astype(np.float64)
    unplaced = []
    for row in rows.head(4).itertuples():
        placed = _reference(toy["toy.h5"], points, str(row.frame_uid), str(row.view), placed=True)
        assert row.visible_hausdorff_mm == pytest.approx(placed, abs=1e-3)
        unplaced.append(
            abs(_reference(toy["toy.h5"], points, str(row.frame_uid), str(row.view), placed=False) - placed)
        )
    assert max(unplaced) > 1.0  # the pose matters: at rest, the view would see another part of the body
    # the plain protocol charges the whole body's hidden side against a partial view
    assert rows["visible_hausdorff_mm"].mean() < 0.8 * rows["hausdorff_mm"].mean()


def test_a_frame_without_a_valid_pose_is_refused_before_anything_is_written(
    toy: dict[str, Path], tmp_path: Path
) -> None:
    import shutil

    import h5py

    broken = tmp_path / "no-pose.h5"
    shutil.copyfile(toy["toy.h5"], broken)
    with h5py.File(broken, "r+") as file:
        file["sessions/s08/pose/valid"][0] = False  # a test frame of the interp board
    output = tmp_path / "rest.h5"
    with pytest.raises(BaselineError, match=r"no-pose\.h5: 1 frame\(s\) .*/sessions/s08/pose/valid.*split without"):
        run_baseline("rest", broken, toy["split.json"], output)
    assert not output.exists()
