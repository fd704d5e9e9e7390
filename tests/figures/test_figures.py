"""`show` (a frame as the paper's Fig. 1 and 3 draw it) and `plot_bench` (Table II as a plot)."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from builders import SESSIONS, header, intrinsics, make_frames, rigid, write_dataset
from click.testing import CliRunner
from matplotlib.figure import Figure, SubFigure
from matplotlib.image import imread
from matplotlib.text import Text

from softprop_data.cli import main
from softprop_data.errors import OutputExistsError
from softprop_data.figures import FigureError, plot_bench, show_frame
from softprop_data.figures import frame as frame_module
from softprop_data.format import DatasetWriter, InternalCamera
from softprop_data.format.reader import open_dataset
from softprop_data.scoring.submission import ALL_VIEWS, SubmissionInfo, SubmissionWriter
from softprop_data.simulate import SimulationConfig, simulate

SHIFT_MM = 2.0


def write_shifted_submission(dataset_path: Path, output: Path, *, fingerprint: str | None = None) -> Path:
    """Every frame's ground truth moved SHIFT_MM along x: each predicted point is at most SHIFT_MM off."""
    with open_dataset(dataset_path) as dataset:
        info = SubmissionInfo("shifted", fingerprint or dataset.fingerprint, "ab" * 32)
        with SubmissionWriter(output, info, [ALL_VIEWS]) as writer:
            for index, uid in enumerate(dataset.frame_uids()):
                cloud = next(c for c in (dataset.cloud(v, index) for v in dataset.views) if c is not None)
                writer.add(uid, {ALL_VIEWS: cloud + np.float32([SHIFT_MM, 0.0, 0.0])})
    return output


@pytest.fixture(scope="module")
def balloon(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("figures")
    config = SimulationConfig("balloon", frames=4, sessions=2, seed=0, image_size=(32, 32), depth_size=(96, 72))
    dataset = simulate(config, root / "balloon.h5")
    return {"root": root, "dataset": dataset, "submission": write_shifted_submission(dataset, root / "pred.h5")}


def assert_is_a_drawn_png(path: Path) -> None:
    pixels = imread(path)
    assert pixels.shape[:2] == (1050, 1500)
    assert float(pixels[..., :3].std()) > 0.05  # something was drawn, not a blank canvas


def test_a_frame_with_a_prediction_shows_the_error_on_the_rebuilt_colour_image(
    balloon: dict[str, Path], tmp_path: Path
) -> None:
    drawn = show_frame(balloon["dataset"], "s02/000001", tmp_path / "fig.png", submission=balloon["submission"])
    assert drawn.error_panel == "reprojected" and drawn.view == "kinect0"
    assert drawn.mean_error_mm is not None and 0.0 < drawn.mean_error_mm <= SHIFT_MM + 1e-3
    assert drawn.hausdorff_mm is not None and drawn.hausdorff_mm >= drawn.mean_error_mm
    assert_is_a_drawn_png(drawn.path)


def test_an_existing_figure_is_refused_unless_overwrite(balloon: dict[str, Path], tmp_path: Path) -> None:
    output = tmp_path / "fig.png"
    output.write_text("keep me")
    with pytest.raises(OutputExistsError, match="already exists; pass --overwrite"):
        show_frame(balloon["dataset"], "s01/000000", output)
    with pytest.raises(OutputExistsError):
        plot_bench([{"points": 100, "hz": 10.0}], output)
    assert output.read_text() == "keep me"
    assert_is_a_drawn_png(show_frame(balloon["dataset"], "s01/000000", output, overwrite=True).path)


def test_a_frame_without_a_prediction_shows_images_and_ground_truth(balloon: dict[str, Path], tmp_path: Path) -> None:
    drawn = show_frame(balloon["dataset"], "s01/000000", tmp_path / "fig.png")
    assert drawn.error_panel == "none" and drawn.hausdorff_mm is None
    assert_is_a_drawn_png(drawn.path)


def test_a_view_without_point_colours_gets_a_3d_error_panel(tmp_path: Path) -> None:
    dataset = tmp_path / "data.h5"
    write_dataset(dataset)  # kinect1 stores no colours, on odd frames only
    submission = write_shifted_submission(dataset, tmp_path / "pred.h5")
    drawn = show_frame(dataset, "s01/000001", tmp_path / "fig.svg", submission=submission, view="kinect1")
    assert drawn.error_panel == "3d"
    assert "<svg" in drawn.path.read_text()[:500]


TOY_V2_CAMERAS = ["body", "arm_left", "arm_right", "leg_left", "leg_right", "head"]


def write_many_camera_dataset(path: Path, names: list[str], size: tuple[int, int]) -> Path:
    """A one-session dataset whose body carries one internal camera per name, of ``size`` pixels."""
    given = header()
    given["cameras"] = [
        InternalCamera(name, intrinsics(*size), size, rigid(0.1 * index), np.zeros(5))
        for index, name in enumerate(names)
    ]
    rng = np.random.default_rng(0)
    frames = [
        dataclasses.replace(
            frame, images={name: rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8) for name in names}
        )
        for frame in make_frames(0, 2, with_pose=False)
    ]
    with DatasetWriter(path, **given) as writer:
        writer.write_session(SESSIONS[0], frames)
    return path


def drawn_titles(figure: Figure) -> list[Text]:
    """Every title of the figure: its suptitle, its panels' suptitles and each axis' title."""
    titles: list[Text] = [axis.title for axis in figure.get_axes() if axis.get_title()]
    panels: list[Figure | SubFigure] = [figure]
    while panels:
        panel = panels.pop()
        titles += [text for text in panel.texts if text.get_text() and text not in titles]
        panels += panel.subfigs
    return titles


@pytest.mark.parametrize(
    ("names", "size"),
    [(TOY_V2_CAMERAS, (128, 128)), ([f"camera_{index:02d}_" + "x" * 54 for index in range(12)], (64, 48))],
    ids=["toy-v2 six cameras", "twelve cameras with 64-character names"],
)
def test_no_two_titles_of_a_frame_figure_overlap_and_each_stays_on_the_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, names: list[str], size: tuple[int, int]
) -> None:
    dataset = write_many_camera_dataset(tmp_path / "many.h5", names, size)
    figures: list[Figure] = []
    save = frame_module.save_figure
    monkeypatch.setattr(
        frame_module, "save_figure", lambda figure, *rest: (figures.append(figure), save(figure, *rest))[1]
    )
    show_frame(dataset, "s01/000000", tmp_path / "fig.png")
    renderer = figures[0].canvas.get_renderer()  # type: ignore[attr-defined]
    titles = drawn_titles(figures[0])
    boxes = [title.get_window_extent(renderer) for title in titles]
    assert sum(name in title.get_text().replace("\n", "") for title in titles for name in names) == len(names)
    canvas = figures[0].bbox
    for title, box in zip(titles, boxes, strict=True):
        assert canvas.x0 <= box.x0 and box.x1 <= canvas.x1 and box.y1 <= canvas.y1, (
            f"{title.get_text()!r} leaves the figure"
        )
    for first, second in itertools.combinations(range(len(titles)), 2):
        assert not boxes[first].overlaps(boxes[second]), (
            f"{titles[first].get_text()!r} overlaps {titles[second].get_text()!r}"
        )


@pytest.mark.parametrize(
    ("frame", "view", "message"),
    [
        ("s09/000000", None, "no frame 's09/000000'"),
        ("s01/000000", "kinect7", "no view 'kinect7'"),
        ("s01/000000", "kinect1", "has no kinect1 cloud"),
    ],
)
def test_an_unknown_frame_or_view_is_named_and_nothing_is_written(
    tmp_path: Path, frame: str, view: str | None, message: str
) -> None:
    dataset = tmp_path / "data.h5"
    write_dataset(dataset)
    with pytest.raises(FigureError, match=message):
        show_frame(dataset, frame, tmp_path / "fig.png", view=view)
    assert not (tmp_path / "fig.png").exists()


def test_a_submission_for_another_dataset_is_refused(balloon: dict[str, Path], tmp_path: Path) -> None:
    other = write_shifted_submission(balloon["dataset"], tmp_path / "other.h5", fingerprint="0" * 64)
    with pytest.raises(FigureError, match="show it with the dataset it was made for"):
        show_frame(balloon["dataset"], "s01/000000", tmp_path / "fig.png", submission=other)


def test_a_frame_the_submission_does_not_predict_is_named(balloon: dict[str, Path], tmp_path: Path) -> None:
    with (
        open_dataset(balloon["dataset"]) as dataset,
        SubmissionWriter(
            tmp_path / "one.h5", SubmissionInfo("one", dataset.fingerprint, "ab" * 32), [ALL_VIEWS]
        ) as writer,
    ):
        writer.add("s01/000000", {ALL_VIEWS: dataset.cloud("kinect0", 0)})
    with pytest.raises(FigureError, match="no prediction for frame s02/000000"):
        show_frame(balloon["dataset"], "s02/000000", tmp_path / "fig.png", submission=tmp_path / "one.h5")


def test_show_command_draws_the_frame_and_reports_it(balloon: dict[str, Path], tmp_path: Path) -> None:
    output = tmp_path / "fig.png"
    arguments = ["show", str(balloon["dataset"]), "--frame", "s01/000001", "--submission", str(balloon["submission"])]
    result = CliRunner().invoke(main, [*arguments, "-o", str(output), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["error_panel"] == "reprojected"
    assert_is_a_drawn_png(output)
    again = CliRunner().invoke(main, [*arguments, "-o", str(output)])
    assert again.exit_code == 2 and "--overwrite" in again.output


@pytest.mark.parametrize(
    ("arguments", "status"),
    [(["--frame", "s01/000000", "-o", "fig.jpg"], 2), (["--frame", "nope", "-o", "fig.png"], 1), (["-o", "f.png"], 2)],
)
def test_show_command_errors(balloon: dict[str, Path], tmp_path: Path, arguments: list[str], status: int) -> None:
    arguments = [str(tmp_path / a) if a.startswith(("fig", "f.")) else a for a in arguments]
    result = CliRunner().invoke(main, ["show", str(balloon["dataset"]), *arguments])
    assert result.exit_code == status, result.output
    assert not list(tmp_path.iterdir())


def test_plot_bench_draws_one_line_per_device(tmp_path: Path) -> None:
    points = [10_000, 14_400, 19_600, 25_600, 32_400, 40_000]
    rates = {"TITAN Xp": [430, 428, 423, 428, 423, 421], "Jetson": [29, 24, 20, 17, 15, 13]}
    table = [
        {"points": p, "hz": hz, "device": device}
        for device, hz_list in rates.items()
        for p, hz in zip(points, hz_list, strict=True)
    ]
    path = plot_bench(table, tmp_path / "bench.png")
    assert imread(path).shape[:2] == (450, 700)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ([], "empty"),
        ([{"points": 100}], "needs 'points'"),
        ([{"points": 100, "hz": "fast"}], "needs 'points'"),
        ([{"points": 0, "hz": 10.0}], "must be > 0"),
    ],
)
def test_plot_bench_names_a_bad_row(tmp_path: Path, table: list[dict[str, object]], message: str) -> None:
    with pytest.raises(FigureError, match=message):
        plot_bench(table, tmp_path / "bench.png")
    assert not (tmp_path / "bench.png").exists()


def test_figures_refuse_a_file_type_they_cannot_write(tmp_path: Path) -> None:
    with pytest.raises(FigureError, match=r"\.png, \.pdf or \.svg"):
        plot_bench([{"points": 100, "hz": 10.0}], tmp_path / "bench.gif")
