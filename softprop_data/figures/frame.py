"""``show``: one frame as the DeepSoRo paper draws it.

Top row: the internal camera images. Bottom row: the ground truth and the prediction as point
clouds coloured by their depth from the outside view (the paper's Fig. 1), then the prediction
coloured by its distance to the nearest ground-truth point, reprojected onto that view's colour
image (Fig. 3). The softprop format stores no Kinect colour image, only per-point colours of
the ground-truth cloud (and the mask of pixels that saw the body), so the colour image is
rebuilt from those; a view without point colours gets a 3D scatter instead, and the panel's
title says which.
"""

from __future__ import annotations

import os
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import SubFigure

from softprop_data.figures._canvas import check_destination, new_figure, save_figure
from softprop_data.figures.errors import FigureError

__all__ = ["FrameFigure", "show_frame"]

FloatArray = npt.NDArray[np.float64]
ErrorPanel = Literal["reprojected", "3d", "none"]
_SHOWN_POINTS = 5000  # mplot3d draws every marker; more than this only slows the figure down
_BACKGROUND = (0.86, 0.86, 0.86)
_FILL_RADIUS_PX = 3.0  # without a visibility mask, fill pixels this close to a projected point
_IMAGES_PER_ROW = 6  # the v2 toy's six cameras in one row; more go on further rows
_TITLE_CHARACTERS = 150  # about what one row of titles holds at 10 pt across the 15 in figure


@dataclass(frozen=True)
class FrameFigure:
    """What ``show_frame`` drew."""

    path: Path
    frame_uid: str
    view: str
    error_panel: ErrorPanel
    hausdorff_mm: float | None = None
    mean_error_mm: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "frame_uid": self.frame_uid,
            "view": self.view,
            "error_panel": self.error_panel,
            "hausdorff_mm": self.hausdorff_mm,
            "mean_error_mm": self.mean_error_mm,
        }


@dataclass(frozen=True)
class _Scene:
    """Everything the figure needs, read from the files, in the view's frame (mm)."""

    title: str
    images: dict[str, npt.NDArray[np.uint8]]
    view: str
    intrinsics: FloatArray
    resolution: tuple[int, int]
    gt: FloatArray  # (N, 3) view frame
    gt_colors: npt.NDArray[np.uint8] | None
    visibility: npt.NDArray[np.bool_] | None
    prediction: FloatArray | None  # (M, 3) view frame
    method: str = ""


def show_frame(
    dataset_path: str | os.PathLike[str],
    frame_uid: str,
    output: str | os.PathLike[str],
    *,
    submission: str | os.PathLike[str] | None = None,
    view: str | None = None,
    overwrite: bool = False,
) -> FrameFigure:
    """Draw frame ``frame_uid`` of the dataset (and a submission's prediction of it) to ``output``.

    An existing ``output`` is refused unless ``overwrite``.
    """
    destination = Path(output)
    check_destination(destination, overwrite, (Path(dataset_path), None if submission is None else Path(submission)))
    scene = _read_scene(Path(dataset_path), frame_uid, view, None if submission is None else Path(submission))
    # the error panel's axes follow the projected prediction, which can be taller than the image: leave it room
    figure = new_figure(15.0, 10.5)
    panels: Any = figure.subfigures(2, 1, height_ratios=[1.0, 1.7])
    top, bottom = panels[0], panels[1]
    _draw_images(top, scene.images)
    panel, errors = _draw_clouds(bottom, scene)
    figure.suptitle(scene.title, fontsize=13)
    save_figure(figure, destination)
    if errors is None:
        return FrameFigure(destination, frame_uid, scene.view, panel)
    forward, backward = errors
    hausdorff = float(max(forward.max(), backward.max()))
    return FrameFigure(destination, frame_uid, scene.view, panel, hausdorff, float(forward.mean()))


# -- reading ------------------------------------------------------------------------------


def _read_scene(dataset_path: Path, frame_uid: str, view: str | None, submission: Path | None) -> _Scene:
    from softprop_data.capture.transforms import invert_rigid
    from softprop_data.format.reader import open_dataset

    with open_dataset(dataset_path) as dataset:
        try:
            index = dataset.index_of(frame_uid)
        except KeyError as error:
            raise FigureError(str(error.args[0])) from None
        chosen = _choose_view(dataset, index, frame_uid, view)
        cloud = dataset.view_cloud(chosen, index)
        assert cloud is not None  # _choose_view only returns views with a cloud in this frame
        pose = dataset.pose(index)
        world_body = np.asarray(pose.matrix) if pose is not None and pose.valid else np.eye(4)
        view_body = invert_rigid(np.asarray(dataset.views[chosen].extrinsics)) @ world_body
        ref = dataset.frame_ref(index)
        title = f"{dataset.name}: frame {frame_uid} (session {ref.session}), ground truth from {chosen}"
        prediction, method = (None, "")
        if submission is not None:
            prediction, method = _read_prediction(submission, dataset.fingerprint, frame_uid, chosen)
            title += f"\nprediction: {method} ({submission.name})"
        return _Scene(
            title=title,
            images=dataset.images(index),
            view=chosen,
            intrinsics=np.asarray(dataset.views[chosen].intrinsics, dtype=np.float64),
            resolution=dataset.views[chosen].resolution,
            gt=_transform(view_body, cloud.points),
            gt_colors=cloud.colors,
            visibility=cloud.visibility,
            prediction=None if prediction is None else _transform(view_body, prediction),
            method=method,
        )


def _choose_view(dataset: Any, index: int, frame_uid: str, view: str | None) -> str:
    present = [name for name in dataset.views if dataset.cloud(name, index) is not None]
    if view is not None:
        if view not in dataset.views:
            raise FigureError(f"{dataset.path}: no view {view!r}; its views are {', '.join(dataset.views)}")
        if view not in present:
            others = f"; frame {frame_uid} has clouds from {', '.join(present)}" if present else ""
            raise FigureError(f"{dataset.path}: frame {frame_uid} has no {view} cloud{others}")
        return view
    if not present:
        raise FigureError(
            f"{dataset.path}: frame {frame_uid} has no ground-truth cloud in any view; choose another frame"
        )
    return str(present[0])


def _read_prediction(path: Path, fingerprint: str, frame_uid: str, view: str) -> tuple[FloatArray, str]:
    from softprop_data.scoring.submission import ALL_VIEWS, open_submission

    with open_submission(path) as submission:
        if submission.info.dataset_fingerprint != fingerprint:
            raise FigureError(
                f"{path}: predicts the dataset with fingerprint {submission.info.dataset_fingerprint[:12]}..., "
                f"not this one ({fingerprint[:12]}...); show it with the dataset it was made for"
            )
        if frame_uid not in submission.frame_uids:
            first = submission.frame_uids[0] if submission.frame_uids else "none"
            raise FigureError(
                f"{path}: no prediction for frame {frame_uid}; it predicts {len(submission.frame_uids)} frames "
                f"(first: {first}), so choose one of those"
            )
        source = view if view in submission.views else ALL_VIEWS
        if source not in submission.views:
            raise FigureError(f"{path}: no prediction for view {view} (its views: {', '.join(submission.views)})")
        points = submission.cloud(source, submission.frame_uids.index(frame_uid))
        return np.asarray(points, dtype=np.float64), submission.info.method


def _transform(matrix: FloatArray, points: npt.ArrayLike) -> FloatArray:
    cloud = np.asarray(points, dtype=np.float64)
    return np.asarray(cloud @ matrix[:3, :3].T + matrix[:3, 3], dtype=np.float64)


# -- drawing ------------------------------------------------------------------------------


def _draw_images(panel: SubFigure, images: dict[str, npt.NDArray[np.uint8]]) -> None:
    """One axis per internal camera, at most ``_IMAGES_PER_ROW`` to a row, each titled with its name (wrapped to
    the axis' width) over its size, so that the titles of a body's six cameras do not run into each other."""
    count = max(len(images), 1)
    columns = min(count, _IMAGES_PER_ROW)
    rows = -(-count // columns)
    axes = panel.subplots(rows, columns, squeeze=False).ravel()
    for axis in axes[len(images) :]:
        axis.set_axis_off()
    if images:
        panel.suptitle("internal cameras", fontsize=11)
    wrap = max(8, _TITLE_CHARACTERS // columns)
    for axis, (camera, pixels) in zip(axes, images.items(), strict=False):
        axis.imshow(pixels, interpolation="nearest")
        name = "\n".join(textwrap.wrap(camera, wrap, break_on_hyphens=False)) or camera
        axis.set_title(f"{name}\n{pixels.shape[1]}x{pixels.shape[0]} px", fontsize=10)
        axis.set_xticks([])
        axis.set_yticks([])


def _draw_clouds(panel: SubFigure, scene: _Scene) -> tuple[ErrorPanel, tuple[FloatArray, FloatArray] | None]:
    """Ground truth, prediction and error panels; returns the error panel's kind and the distances."""
    columns = 3 if scene.prediction is not None else 2
    grid = panel.add_gridspec(1, columns)
    shown = [scene.gt] if scene.prediction is None else [scene.gt, scene.prediction]
    limits = _limits(shown)
    depth = (min(float(cloud[:, 2].min()) for cloud in shown), max(float(cloud[:, 2].max()) for cloud in shown))
    gt_axis = panel.add_subplot(grid[0, 0], projection="3d")
    mappable = _scatter_3d(gt_axis, scene.gt, scene.gt[:, 2], "viridis", depth, limits)
    gt_axis.set_title(f"ground truth ({len(scene.gt):,} points), coloured by depth", fontsize=10)
    if scene.prediction is None:
        if scene.gt_colors is None:
            panel.colorbar(mappable, ax=gt_axis, shrink=0.7, label=f"depth from {scene.view} (mm)")
            return "none", None
        image_axis = panel.add_subplot(grid[0, 1])
        image_axis.imshow(_rebuilt_image(scene), interpolation="nearest")
        ground_pixels, ground_front = _project(scene.intrinsics, scene.gt)
        _crop(image_axis, ground_pixels[ground_front], *scene.resolution)
        image_axis.set_title(
            f"{scene.view} colour image, rebuilt from the ground-truth point colours\n"
            "(the file stores no colour image)",
            fontsize=10,
        )
        _pixel_axes(image_axis)
        panel.colorbar(mappable, ax=gt_axis, shrink=0.7, label=f"depth from {scene.view} (mm)")
        return "none", None
    prediction_axis = panel.add_subplot(grid[0, 1], projection="3d")
    _scatter_3d(prediction_axis, scene.prediction, scene.prediction[:, 2], "viridis", depth, limits)
    prediction_axis.set_title(f"prediction ({len(scene.prediction):,} points), coloured by depth", fontsize=10)
    panel.colorbar(mappable, ax=[gt_axis, prediction_axis], shrink=0.7, label=f"depth from {scene.view} (mm)")
    return _draw_error(panel, grid, scene, limits)


def _draw_error(
    panel: SubFigure, grid: Any, scene: _Scene, limits: FloatArray
) -> tuple[ErrorPanel, tuple[FloatArray, FloatArray]]:
    from softprop_data.metrics import nearest_distances

    assert scene.prediction is not None
    forward = nearest_distances(scene.prediction, scene.gt)
    backward = nearest_distances(scene.gt, scene.prediction)
    scale = (0.0, max(float(forward.max()), 1e-6))
    summary = f"max {forward.max():.1f} mm, mean {forward.mean():.1f} mm"
    if scene.gt_colors is None:
        axis = panel.add_subplot(grid[0, 2], projection="3d")
        mappable = _scatter_3d(axis, scene.prediction, forward, "turbo", scale, limits)
        axis.set_title(
            f"prediction error ({summary}) in 3D:\n{scene.view} stores no colour image or point colours", fontsize=10
        )
        kind: ErrorPanel = "3d"
    else:
        axis = panel.add_subplot(grid[0, 2])
        mappable = _error_on_image(axis, scene, forward, scale)
        axis.set_title(
            f"prediction error ({summary})\non {scene.view}'s colour image (grey), rebuilt from the\n"
            "ground-truth point colours: the file stores no colour image",
            fontsize=10,
        )
        kind = "reprojected"
    panel.colorbar(mappable, ax=axis, shrink=0.7, label="distance to the nearest ground-truth point (mm)")
    return kind, (forward, backward)


def _limits(clouds: list[FloatArray]) -> FloatArray:
    """One cube (in plot axes: right, depth, up) holding every cloud, so that shapes are not distorted."""
    stacked = np.concatenate([_plot_axes(cloud) for cloud in clouds])
    centre = (stacked.min(axis=0) + stacked.max(axis=0)) / 2.0
    half = max(float(np.ptp(stacked, axis=0).max()) / 2.0, 1.0)
    return np.asarray([centre - half, centre + half], dtype=np.float64)


def _plot_axes(cloud: FloatArray) -> FloatArray:
    """View frame (x right, y down, z forward) to plot axes (right, depth, up), as the camera sees it."""
    return np.column_stack([cloud[:, 0], cloud[:, 2], -cloud[:, 1]])


def _scatter_3d(
    axis: Any,  # mplot3d's Axes3D, which ships no type information
    cloud: FloatArray,
    values: FloatArray,
    colormap: str,
    value_range: tuple[float, float],
    limits: FloatArray,
) -> Any:
    chosen = np.linspace(0, len(cloud) - 1, min(len(cloud), _SHOWN_POINTS)).astype(np.intp)
    points = _plot_axes(cloud[chosen])
    mappable = axis.scatter(
        points[:, 0],
        points[:, 1],
        points[:, 2],
        c=values[chosen],
        cmap=colormap,
        vmin=value_range[0],
        vmax=value_range[1],
        s=float(np.clip(8000.0 / len(chosen), 2.0, 12.0)),  # sparse clouds get bigger markers
        depthshade=False,
    )
    axis.set_xlim(limits[0, 0], limits[1, 0])
    axis.set_ylim(limits[0, 1], limits[1, 1])
    axis.set_zlim(limits[0, 2], limits[1, 2])
    axis.set_box_aspect((1.0, 1.0, 1.0), zoom=0.85)  # room for the axis labels
    axis.view_init(elev=15.0, azim=-65.0)
    axis.set_xlabel("right (mm)", fontsize=9)
    axis.set_ylabel("depth (mm)", fontsize=9)
    axis.set_zlabel("up (mm)", fontsize=9)
    axis.tick_params(labelsize=7)
    axis.locator_params(nbins=4)  # the foreshortened depth axis has room for few labels
    return mappable


def _project(intrinsics: FloatArray, cloud: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Pixel coordinates (N, 2) of view-frame points, and which points are in front of the camera."""
    front = cloud[:, 2] > 0.0
    pixels = np.full((len(cloud), 2), np.nan)
    homogeneous = cloud[front] @ intrinsics.T
    pixels[front] = homogeneous[:, :2] / homogeneous[:, 2:3]
    return pixels, front


def _rebuilt_image(scene: _Scene) -> FloatArray:
    """The view's colour image as far as the file knows it: each body pixel the colour of its nearest point."""
    from scipy.spatial import cKDTree

    width, height = scene.resolution
    image = np.empty((height, width, 3))
    image[:] = _BACKGROUND
    assert scene.gt_colors is not None
    pixels, front = _project(scene.intrinsics, scene.gt)
    colours = np.asarray(scene.gt_colors, dtype=np.float64)[front] / 255.0
    if not front.any():
        return image
    rows, columns = np.mgrid[0:height, 0:width]
    if scene.visibility is not None and scene.visibility.shape == (height, width):
        wanted = scene.visibility
        bound = np.inf
    else:
        wanted = np.ones((height, width), dtype=bool)
        bound = _FILL_RADIUS_PX
    targets = np.column_stack([columns[wanted], rows[wanted]]).astype(np.float64)
    distance, nearest = cKDTree(pixels[front]).query(targets, distance_upper_bound=bound)
    found = np.isfinite(distance)
    filled = image[wanted]
    filled[found] = colours[nearest[found]]
    image[wanted] = filled
    return image


def _faded(image: FloatArray) -> FloatArray:
    """Light grey shades of the image, so that the error colours read on any body colour."""
    luminance = image @ np.array([0.299, 0.587, 0.114])
    return np.repeat((0.45 + 0.5 * luminance)[..., None], 3, axis=2)


def _error_on_image(axis: Axes, scene: _Scene, errors: FloatArray, scale: tuple[float, float]) -> Any:
    assert scene.prediction is not None
    width, height = scene.resolution
    axis.imshow(_faded(_rebuilt_image(scene)), interpolation="nearest")
    pixels, front = _project(scene.intrinsics, scene.prediction)
    inside = front & (pixels[:, 0] >= -0.5) & (pixels[:, 0] < width - 0.5)
    inside &= (pixels[:, 1] >= -0.5) & (pixels[:, 1] < height - 0.5)
    order = np.argsort(errors[inside])  # the largest errors drawn last, on top
    shown, values = pixels[inside][order], errors[inside][order]
    mappable = axis.scatter(
        shown[:, 0], shown[:, 1], c=values, cmap="turbo", vmin=scale[0], vmax=scale[1], s=3.0, linewidths=0
    )
    ground_pixels, ground_front = _project(scene.intrinsics, scene.gt)
    _crop(axis, np.concatenate([ground_pixels[ground_front], shown]), width, height)
    _pixel_axes(axis)
    return mappable


def _crop(axis: Axes, pixels: FloatArray, width: int, height: int) -> None:
    """Zoom onto the body with a margin, inside the image."""
    if len(pixels) == 0:
        return
    low, high = pixels.min(axis=0), pixels.max(axis=0)
    margin = max(0.12 * float((high - low).max()), 8.0)
    axis.set_xlim(max(low[0] - margin, -0.5), min(high[0] + margin, width - 0.5))
    axis.set_ylim(min(high[1] + margin, height - 0.5), max(low[1] - margin, -0.5))


def _pixel_axes(axis: Axes) -> None:
    axis.set_xlabel("u (px)", fontsize=9)
    axis.set_ylabel("v (px)", fontsize=9)
    axis.tick_params(labelsize=7)
