"""The simulator: deterministic, realistic enough to learn from, and honest about occlusion and clocks."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from scipy.stats import spearmanr

from softprop_data.errors import OutputExistsError
from softprop_data.format import open_dataset, validate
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


def test_an_existing_dataset_or_truth_file_is_refused_unless_overwrite(tmp_path: Path) -> None:
    config, path = small("finger", frames=2, sessions=1), tmp_path / "f.h5"
    truth = tmp_path / "f.h5.truth.h5"
    truth.write_text("keep me")
    with pytest.raises(OutputExistsError, match=r"f\.h5\.truth\.h5 already exists; pass --overwrite"):
        simulate(config, path, truth=True)
    assert not path.exists() and truth.read_text() == "keep me"
    simulate(config, path, truth=True, overwrite=True)
    assert h5py.is_hdf5(truth) and validate(path) == []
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


def test_hands_hide_the_balloon_and_hidden_points_are_not_ground_truth(tmp_path: Path) -> None:
    path = simulate(small("balloon", frames=24, sessions=1, depth_size=(160, 120)), tmp_path / "b.h5", truth=True)
    with h5py.File(path) as data, h5py.File(tmp_path / "b.h5.truth.h5") as truth:
        occlusion = truth["s01/occlusion/kinect0"][()]
        visibility = data["sessions/s01/clouds/kinect0/visibility"][()]
        assert truth["s01/vertices"].shape == (24, *Simulation(small("balloon")).body.rest.vertices.shape)
    assert occlusion.any(), "the hands never covered the balloon"
    assert not (occlusion & visibility).any()


def test_internal_images_change_with_the_shape(tmp_path: Path) -> None:
    config = small("toy", frames=40, sessions=1, image_size=(32, 32), depth_size=(64, 48))
    path = simulate(config, tmp_path / "t.h5", truth=True)
    with open_dataset(path) as dataset, h5py.File(tmp_path / "t.h5.truth.h5") as truth:
        vertices = truth["s01/vertices"][()]
        images = np.stack([np.concatenate(list(dataset.images(i).values()), axis=-1) for i in range(40)]).astype(float)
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
