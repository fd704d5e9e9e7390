"""The simulator: deterministic, realistic enough to learn from, and honest about occlusion and clocks."""

from __future__ import annotations

import hashlib
import itertools
from collections import Counter
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from scipy.stats import spearmanr

import softprop_data
from softprop_data._open3d import open3d
from softprop_data.errors import OutputExistsError
from softprop_data.format import open_dataset, validate
from softprop_data.records.dataset import ExternalView, PixelClass
from softprop_data.records.messages import ImageMessage
from softprop_data.simulate import Simulation, SimulationConfig, SimulationError, simulate


def small(body: str, **options: object) -> SimulationConfig:
    settings: dict[str, object] = {
        "frames": 8,
        "sessions": 4,
        "seed": 5,
        "image_size": (24, 24),
        "depth_size": (96, 72),
    }
    settings.update(options)
    return SimulationConfig(body, **settings)  # type: ignore[arg-type]


@pytest.mark.parametrize("body", ["balloon", "toy", "finger"])
def test_every_body_simulates_to_a_valid_dataset_with_its_cameras(tmp_path: Path, body: str) -> None:
    path = simulate(small(body), tmp_path / f"{body}.h5")
    assert validate(path) == []
    with open_dataset(path) as dataset:
        assert len(dataset) == 8
        assert len(dataset.sessions) == 4
        assert len(dataset.cameras) == {"balloon": 1, "toy": 5, "finger": 1}[body]
        assert dataset.body.size_mm == {"balloon": 250.0, "toy": 400.0, "finger": 100.0}[body]
        expected_kind = "compliant" if body == "balloon" else "free"
        assert {info.deformation for info in dataset.sessions.values()} == {expected_kind}
        assert len({info.operator for info in dataset.sessions.values()}) == 4


def test_body_sizes_match_their_description() -> None:
    balloon, toy = Simulation(small("balloon")), Simulation(small("toy"))
    assert np.ptp(balloon.body.rest.vertices, axis=0) == pytest.approx([250.0] * 3, abs=1.0)
    assert np.ptp(toy.body.rest.vertices[:, 2]) == pytest.approx(400.0, abs=2.0)


def test_the_same_seed_gives_the_same_data_and_another_seed_other_data(tmp_path: Path) -> None:
    first = simulate(small("finger"), tmp_path / "a.h5")
    second = simulate(small("finger"), tmp_path / "b.h5")
    other = simulate(small("finger", seed=6), tmp_path / "c.h5")
    with open_dataset(first) as a, open_dataset(second) as b, open_dataset(other) as c:
        assert a.fingerprint == b.fingerprint != c.fingerprint
        np.testing.assert_array_equal(a.images(3)["cam0"], b.images(3)["cam0"])


def test_source_date_epoch_makes_the_bytes_identical(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    first = simulate(small("finger", frames=4), tmp_path / "a.h5")
    second = simulate(small("finger", frames=4), tmp_path / "b.h5")
    assert first.read_bytes() == second.read_bytes()
    with h5py.File(first) as file:
        assert file.attrs["created_utc"] == "2023-11-14T22:13:20.000000Z"


V1_BYTES = {
    "balloon": (
        {
            "86dedef5208ee27299d2dcbdf0a59b10060f1ca85f889cd3938e8afb372da976",
            "7be67d916b5fc33345d1006896d02cf59fc273b3fde6b0e4b22d93e25b266ab3",
        },
        "f6eb2c26bf94c60b51fc9efe4802f49f93b4b35caaca115034e75c58dffb8912",
    ),
    "toy": (
        {
            "95f4e2198b33139df3435370c316df7caaacfa1e31042ebe1d7d098813c4f1db",
            "cdc6916ad0d26b2ddb783732fa94a57828db888c08274d96eeca002b3148dd7f",
        },
        "93a99cf10c62a434e44ce1b15d7daa1b48277eee8a4508cab474c3b164955695",
    ),
}
"""(file sha256s, content fingerprint) of ``v1_config(body)`` as the simulator wrote it before format 1.1 (commit
d5da812, softprop-data 0.1.0, h5py 3.16, SOURCE_DATE_EPOCH 1700000000): without --truth the bytes must not move.
The content is the same on every CPU measured, the file bytes are not (the compressed chunks differ): one sha256
per CPU the old code ran on, an Intel Xeon @ 2.00GHz and an AMD EPYC with AVX-512."""


def v1_config(body: str) -> SimulationConfig:
    views = 2 if body == "balloon" else 1
    return SimulationConfig(
        body,  # type: ignore[arg-type]
        frames=4 if views == 2 else 3,
        sessions=views,
        seed=3,
        views=views,
        image_size=(16, 16),
        depth_size=(48, 36),
    )


@pytest.mark.parametrize("body", sorted(V1_BYTES))
def test_without_truth_the_output_is_the_format_1_0_file_byte_for_byte(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, body: str
) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    monkeypatch.setattr(softprop_data, "__version__", "0.1.0")  # the writer's version is in the bytes
    path = simulate(v1_config(body), tmp_path / f"{body}.h5")
    with open_dataset(path) as dataset:
        fingerprint = dataset.fingerprint
    with h5py.File(path) as file:
        assert file.attrs["schema_version"] == "1.0.0"
    file_sha256s, content = V1_BYTES[body]
    assert fingerprint == content
    assert hashlib.sha256(path.read_bytes()).hexdigest() in file_sha256s


def test_an_existing_dataset_is_refused_unless_overwrite_and_truth_writes_no_side_file(tmp_path: Path) -> None:
    config, path = small("finger", frames=2, sessions=1), tmp_path / "f.h5"
    path.write_text("keep me")
    with pytest.raises(OutputExistsError, match=r"f\.h5 already exists; pass --overwrite"):
        simulate(config, path, truth=True)
    assert path.read_text() == "keep me"
    simulate(config, path, truth=True, overwrite=True)
    assert sorted(item.name for item in tmp_path.iterdir()) == ["f.h5"]
    with pytest.raises(OutputExistsError, match="already exists"):
        simulate(config, path)
    with pytest.raises(OutputExistsError, match="is a folder"):
        simulate(config, tmp_path, overwrite=True)


def test_two_views_alternate_so_each_frame_has_exactly_one(tmp_path: Path) -> None:
    path = simulate(small("balloon", views=2, sessions=1), tmp_path / "two.h5")
    with h5py.File(path) as file:
        present = np.stack([file[f"sessions/s01/clouds/{view}/present"][()] for view in ("kinect0", "kinect1")])
    assert present.sum(axis=0).tolist() == [1] * 8
    assert present[0].tolist() == [True, False] * 4


def project(points: np.ndarray, view: ExternalView, world_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel rows and columns of body-frame points in ``view`` (pixel centres at integers)."""
    view_body = np.linalg.inv(view.extrinsics) @ world_body
    camera = points.astype(np.float64) @ view_body[:3, :3].T + view_body[:3, 3]
    k = view.intrinsics
    columns = np.rint(camera[:, 0] / camera[:, 2] * k[0, 0] + k[0, 2]).astype(int)
    rows = np.rint(camera[:, 1] / camera[:, 2] * k[1, 1] + k[1, 2]).astype(int)
    return rows, columns


def test_hands_hide_the_balloon_and_hidden_points_are_not_ground_truth() -> None:
    simulation = Simulation(small("balloon", frames=24, sessions=1, depth_size=(160, 120)))
    occluded = 0
    for frame in simulation.frames(0, truth=True):
        (name, cloud), world_body = next(iter(frame.clouds.items())), np.eye(4)
        assert cloud.pixel_class is not None and cloud.visibility is None  # pixel classes supersede the mask
        assert cloud.pixel_class.shape == (120, 160) and cloud.pixel_class.dtype == np.uint8
        occluded += int((cloud.pixel_class == PixelClass.OCCLUDER).sum())
        rows, columns = project(cloud.points, simulation.views[0], world_body)
        assert (cloud.pixel_class[rows, columns] == PixelClass.BODY).all(), f"{name}: a ground-truth point off the body"
    assert occluded > 0, "the hands never covered the balloon"


@pytest.mark.parametrize("body", ["toy", "balloon"])
def test_truth_is_the_deformed_rest_mesh_in_the_body_frame_under_the_measured_points(body: str) -> None:
    o3d = open3d()
    simulation = Simulation(small(body, frames=4, sessions=1))
    rest = simulation.body.rest
    for frame in simulation.frames(0, truth=True):
        assert frame.truth is not None and frame.truth.dtype == np.float32 and frame.truth.shape == rest.vertices.shape
        assert np.abs(frame.truth - rest.vertices).max() > 1.0  # deformed
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(frame.truth), o3d.core.Tensor(rest.faces.astype(np.uint32)))
        (cloud,) = frame.clouds.values()
        distance = scene.compute_distance(o3d.core.Tensor(cloud.points.astype(np.float32))).numpy()
        assert np.median(distance) < 2.0  # Kinect noise (mm): the truth is in the body frame, in mm
        if body == "balloon":  # the toy's tags are flat quads standing off its belly (up to ~30 mm)
            assert distance.max() < 6.0
        world_body = np.eye(4) if frame.pose is None else frame.pose.matrix  # the toy moves in the world
        rows, columns = project(cloud.points, simulation.views[0], world_body)
        assert cloud.pixel_class is not None and (cloud.pixel_class[rows, columns] == PixelClass.BODY).all()


def test_truth_changes_no_random_stream_and_its_body_pixels_cover_the_visibility_mask() -> None:
    simulation = Simulation(small("balloon", frames=6, sessions=2, views=2))
    for session in range(2):
        for plain, with_truth in zip(simulation.frames(session), simulation.frames(session, truth=True), strict=True):
            assert plain.truth is None and with_truth.truth is not None
            assert plain.time_ns == with_truth.time_ns and plain.clouds.keys() == with_truth.clouds.keys()
            for camera, image in plain.images.items():
                np.testing.assert_array_equal(image, with_truth.images[camera])
            for view, cloud in plain.clouds.items():
                other = with_truth.clouds[view]
                np.testing.assert_array_equal(cloud.points, other.points)
                np.testing.assert_array_equal(cloud.colors, other.colors)
                assert cloud.visibility is not None and other.pixel_class is not None and cloud.pixel_class is None
                assert not (cloud.visibility & (other.pixel_class != PixelClass.BODY)).any()


@pytest.fixture(scope="module")
def balloon_with_truth(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimulationConfig, Path, Path]:
    """The same two-view balloon simulation written with and without --truth."""
    folder, config = tmp_path_factory.mktemp("truth"), small("balloon", frames=6, sessions=2, views=2)
    return config, simulate(config, folder / "truth.h5", truth=True), simulate(config, folder / "plain.h5")


def test_truth_goes_into_the_dataset_as_format_1_1_and_keeps_the_content_fingerprint(
    balloon_with_truth: tuple[SimulationConfig, Path, Path],
) -> None:
    config, path, plain_path = balloon_with_truth
    assert validate(path) == []
    with h5py.File(path) as file, h5py.File(plain_path) as plain:
        assert file.attrs["schema_version"] == "1.1.0" and plain.attrs["schema_version"] == "1.0.0"
        assert "truth" in file["sessions/s01"] and "truth" not in plain["sessions/s01"]
        assert (
            "pixel_class" in file["sessions/s01/clouds/kinect0"]
            and "visibility" in plain["sessions/s01/clouds/kinect0"]
        )
        assert "visibility" not in file["sessions/s01/clouds/kinect0"]  # pixel classes supersede the mask
        assert file["sessions/s01/truth"].attrs["source"] == "simulator"
    simulation = Simulation(config)
    with open_dataset(path) as dataset, open_dataset(plain_path) as plain_dataset:
        assert dataset.fingerprint == plain_dataset.fingerprint
        assert dataset.has_truth and not plain_dataset.has_truth
        assert dataset.body.rest_shape is not None and dataset.body.rest_faces is not None
        np.testing.assert_array_equal(dataset.body.rest_faces, simulation.body.rest.faces)
        index = 0
        for session in range(config.sessions):
            for frame in simulation.frames(session, truth=True):
                np.testing.assert_array_equal(dataset.truth(index), frame.truth)
                for view in dataset.views:
                    stored, plain_cloud = dataset.view_cloud(view, index), plain_dataset.view_cloud(view, index)
                    if view not in frame.clouds:
                        assert stored is None
                        continue
                    assert stored is not None and stored.pixel_class is not None and plain_cloud is not None
                    np.testing.assert_array_equal(stored.pixel_class, frame.clouds[view].pixel_class)
                    np.testing.assert_array_equal(stored.points, plain_cloud.points)
                    assert stored.visibility is not None
                    np.testing.assert_array_equal(stored.visibility, stored.pixel_class == PixelClass.BODY)
                index += 1


def test_internal_images_change_with_the_shape() -> None:
    config = small("toy", frames=40, sessions=1, image_size=(32, 32), depth_size=(64, 48))
    frames = list(Simulation(config).frames(0, truth=True))
    vertices = np.stack([frame.truth for frame in frames if frame.truth is not None])
    images = np.stack([np.concatenate(list(frame.images.values()), axis=-1) for frame in frames]).astype(float)
    pairs = np.random.default_rng(0).integers(0, 40, size=(200, 2))
    image_change = [np.abs(images[a] - images[b]).mean() for a, b in pairs]
    shape_change = [np.linalg.norm(vertices[a] - vertices[b], axis=1).mean() for a, b in pairs]
    assert spearmanr(image_change, shape_change).statistic > 0.6


def test_the_toy_carries_detectable_tags_in_the_outside_colour_image() -> None:
    simulation = Simulation(SimulationConfig("toy", frames=6, sessions=1, image_size=(16, 16)))
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), cv2.aruco.DetectorParameters()
    )
    found = []
    for message in simulation.recording(0).messages():
        if isinstance(message, ImageMessage) and message.stream == "kinect0/color":
            _, ids, _ = detector.detectMarkers(cv2.cvtColor(np.asarray(message.image), cv2.COLOR_RGB2GRAY))
            found.append(set() if ids is None else set(ids.ravel().tolist()))
    assert found and all(ids == {0, 1, 2, 3} for ids in found)


def test_streams_run_on_their_own_clocks_with_offsets_jitter_and_drops() -> None:
    config = small("toy", frames=300, sessions=1, image_size=(8, 8), depth_size=(16, 16))
    simulation = Simulation(config)
    truth = simulation.clock_truth(0)
    kinect = {key: np.asarray(value) for key, value in truth["kinect0"].items()}
    camera = {key: np.asarray(value) for key, value in truth["body"].items()}
    offset = kinect["stamp_ns"] - kinect["true_ns"]
    assert abs(np.median(offset) - config.kinect_clock.offset_ns) < 1_000_000
    assert np.std(offset) > 100_000  # jitter
    assert len(camera["stamp_ns"]) < 300 and len(kinect["stamp_ns"]) < 300  # drops
    assert not np.array_equal(kinect["true_ns"][:50] % 33_333_333, camera["true_ns"][:50] % 33_333_333)


def test_a_recording_is_one_stream_of_messages_in_stamp_order() -> None:
    simulation = Simulation(small("balloon", frames=12, sessions=1, views=2))
    messages = list(simulation.recording(0).messages())
    assert all(a.time_ns <= b.time_ns for a, b in itertools.pairwise(messages))
    counts = Counter(message.stream for message in messages)
    assert counts["cam0/camera_info"] == 1 and counts["tf/kinect1"] == 1
    assert counts["kinect0/depth"] == counts["kinect0/color"] > 0
    assert counts["kinect1/depth"] > 0
    assert {spec.name for spec in simulation.streams()} == set(counts)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"frames": 0}, "at least 1"),
        ({"sessions": 0}, "at least 1"),
        ({"frames": 2, "sessions": 3}, "one frame per session"),
        ({"image_size": (4, 4)}, "too small to render"),
        ({"depth_size": (8, 8)}, "too small to render"),
        ({"views": 3}, "views must be 1 or 2"),
    ],
)
def test_impossible_configurations_are_refused(options: dict[str, object], message: str) -> None:
    with pytest.raises(SimulationError, match=message):
        Simulation(small("finger", **options))
