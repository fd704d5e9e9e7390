"""The v2 presets: motion programmes per session, held-out combinations, cameras that ride their parts, v1 intact."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.format import validate
from softprop_data.format.reader import open_dataset
from softprop_data.simulate import SimulationConfig, SimulationError, simulate
from softprop_data.simulate.bodies_v2 import BalloonV2, ToyV2
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.programmes import (
    CONTACT_KINDS,
    TOY_GROUPS,
    ZONES,
    HermiteSpline,
    SmoothProcess,
    draw_programme,
)
from softprop_data.simulate.simulator import Simulation

V2 = ("balloon-v2", "toy-v2", "finger-v2")
ROLES = PRESETS["balloon-v2"].roles
FAST = {"depth_size": (48, 36), "image_size": (16, 16)}

# Written by the code before generation 2 existed (git archive 57f1ff6, SOURCE_DATE_EPOCH=1700000000): a v1 preset
# must keep producing exactly these bytes. v1 renders take Embree's distances, which differ by a few ulp between
# CPUs (docs/simulator.md), so each CPU the old code ran on has its own bytes: an Intel Xeon @ 2.00GHz (first) and
# an AMD EPYC with AVX-512 (second). On another CPU, add its pair from the old code (git archive 57f1ff6).
V1_FILE_SHA256 = {
    ("balloon-v1", False): {
        "a635932d849e646a0289a4bba97287b1deb28cc70422719d16fc0a520247a039",
        "518fa2a64bc69348da82159b008e32ca564e9803e18e7b8ee0520b722828e389",
    },
    ("toy-v1", True): {
        "d03b9870848be2b8451926562ef1cd913e8da8d43bbbbd5fdeec4e2e1820dfb5",
        "d5ad0130852201bfb878279e63b6d13c9cdbaa8229006e531b8e86bc48ec9154",
    },
}
V1_CONFIG_SHA256 = {"balloon-v1": "940fac1d082d0418", "toy-v1": "4f5ca1170439af1a"}


@pytest.mark.parametrize("workers", [1, 2], ids=["one process", "worker processes"])
@pytest.mark.parametrize(("name", "truth"), sorted(V1_FILE_SHA256))
def test_a_v1_preset_writes_the_same_bytes_as_before_generation_two(
    name: str, truth: bool, workers: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    config = PRESETS[name].config(0.003, depth_size=(64, 48))
    assert "generation" not in config.to_dict() and "roles" not in config.to_dict()
    assert config.sha256().startswith(V1_CONFIG_SHA256[name])
    simulate(config, tmp_path / "v1.h5", truth=truth, workers=workers)  # workers cast rays on one thread each
    assert hashlib.sha256((tmp_path / "v1.h5").read_bytes()).hexdigest() in V1_FILE_SHA256[(name, truth)]


def test_v2_presets_have_train_val_and_test_sessions_and_always_carry_truth() -> None:
    for name in V2:
        preset = PRESETS[name]
        assert preset.generation == 2 and preset.sessions >= 6
        assert preset.val_sessions == ("s05",) and preset.test_sessions == ("s06", "s07")
        config = preset.config(0.01)
        assert config.generation == 2 and config.roles == preset.roles
        assert preset.config().sha256() != dataclasses.replace(preset.config(), generation=1, roles=()).sha256()
    assert "generation" not in PRESETS["balloon-v1"].to_dict()


def test_generation_two_options_are_refused_on_a_generation_one_configuration() -> None:
    with pytest.raises(SimulationError, match="generation-2"):
        SimulationConfig("toy", frames=4, sessions=2, roles=("train", "test")).check()
    with pytest.raises(SimulationError, match="one of train, val, test"):
        SimulationConfig("toy", frames=4, sessions=2, generation=2, roles=("train",)).check()


def test_a_smooth_process_is_continuous_non_periodic_and_a_shorter_session_is_its_prefix() -> None:
    long, short = SmoothProcess([1, 2], 3, 60.0, 1.0), SmoothProcess([1, 2], 3, 5.0, 1.0)
    times = np.arange(0.0, 5.0, 1 / 30)
    values = np.array([long(t) for t in times])
    assert np.allclose(values, [short(t) for t in times])
    assert np.all(np.abs(values) < 1.0)
    assert np.abs(np.diff(values, axis=0)).max() < 0.2  # smooth at 30 Hz: a full swing takes many frames
    assert values.std(axis=0).min() > 0.1  # it moves
    later = np.array([long(t) for t in times + 30.0])
    assert np.abs(later - values).mean() > 0.1  # no period of 30 s (nor any of its divisors)


def test_the_balloon_test_sessions_press_from_opposite_sides_which_training_never_does() -> None:
    programmes = [draw_programme("balloon", 21, index, role, 10.0) for index, role in enumerate(ROLES)]
    seen: dict[str, set[object]] = {"count": set(), "zone": set(), "kind": set()}
    for programme in programmes:
        contacts = programme.params["contacts"]
        quadrants = {ZONES.index(contact["zone"]) for contact in contacts}
        opposite = any((quadrant + 2) % 4 in quadrants for quadrant in quadrants)
        assert opposite == (programme.role == "test")
        assert 1 <= len(contacts) <= 3
        assert all(0.0 < contact["max_depth_fraction"] <= 0.30 for contact in contacts)
        if programme.role == "train":
            seen["count"].add(len(contacts))
            seen["zone"] |= {contact["zone"] for contact in contacts}
            seen["kind"] |= {contact["kind"] for contact in contacts}
    assert seen == {"count": {1, 2, 3}, "zone": set(ZONES), "kind": set(CONTACT_KINDS)}  # within training's range


def test_the_toy_test_sessions_move_limbs_together_that_training_moves_apart() -> None:
    programmes = [draw_programme("toy", 22, index, role, 10.0) for index, role in enumerate(ROLES)]
    trained = set()
    for programme in programmes:
        active = programme.params["active"]
        assert (len(active) >= 5) == (programme.role == "test")
        if programme.role == "train":
            trained |= set(active)
    assert trained == set(TOY_GROUPS)


def test_the_finger_test_sessions_press_the_tip_of_a_strongly_bent_finger() -> None:
    programmes = [draw_programme("finger", 23, index, role, 10.0) for index, role in enumerate(ROLES)]
    combos = {(p.params["contact_zone"], p.params["bend_regime"]) for p in programmes if p.role != "test"}
    assert ("distal", "strong") not in combos
    assert {zone for zone, _ in combos} == {"proximal", "distal"} and {r for _, r in combos} == {"mild", "strong"}
    assert all(p.params["contact_zone"] == "distal" for p in programmes if p.role == "test")


def test_balloon_contacts_indent_up_to_thirty_percent_of_the_radius() -> None:
    body = BalloonV2(0)
    params = {
        "squash_axis": [0.0, 0.0, 1.0],
        "contacts": [
            {"kind": kind, "home_azimuth": azimuth, "home_elevation": 0.3, "slide_rad": 0.0}
            | {"max_depth_fraction": 0.3, "duty": 0.0}
            for kind, azimuth in zip(CONTACT_KINDS, (0.0, 2.0, -2.0), strict=True)
        ],
    }
    state = {"press": np.ones(3), "slide": np.zeros(6), "squash": np.array([-1.0])}
    deformed = body.pose(state, params)
    radius = np.linalg.norm(deformed.vertices, axis=1)
    assert 0.22 * body.RADIUS < body.RADIUS - radius.min() < 0.36 * body.RADIUS
    assert deformed.occluders is not None
    released = body.pose({**state, "press": -np.ones(3)}, params)
    assert np.abs(np.linalg.norm(released.vertices, axis=1) - body.RADIUS).max() < 1.0


def _rigid_fit(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rigid T with target = T(source) (Kabsch)."""
    a, b = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - a).T @ (target - b))
    rotation = (u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt).T
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, b - rotation @ a
    return matrix


def test_each_toy_limb_camera_rides_its_limb() -> None:
    body = ToyV2(0)
    state = {name: np.zeros(4 if name.startswith("arm") else 3) for name in TOY_GROUPS}
    state["arm_left"] = np.array([0.8, -0.5, 0.6, 0.0])  # swing, raise and twist; no bend: a rigid motion
    state["head"] = np.array([0.5, -0.7, 0.3])
    deformed = body.pose(state, {})
    assert deformed.cameras is not None
    names = [mount.name for mount in body.cameras]
    for part, name in ((1, "arm_left"), (5, "head")):
        selected = body.part_of_vertex == part
        carried = _rigid_fit(body.rest.vertices[selected], deformed.vertices[selected])
        pose = deformed.cameras[names.index(name)]
        assert np.allclose(pose, carried @ body.cameras[names.index(name)].pose, atol=1e-6)
        assert not np.allclose(pose, body.cameras[names.index(name)].pose, atol=1.0)
    for name in ("body", "arm_right", "leg_left", "leg_right"):
        assert np.allclose(deformed.cameras[names.index(name)], body.cameras[names.index(name)].pose)


@pytest.fixture(scope="module")
def small_toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("v2") / "toy-v2.h5"
    simulate(PRESETS["toy-v2"].config(0.005, **FAST), path)  # 2 frames a session
    return path


def test_a_v2_dataset_has_truth_pixel_classes_and_each_sessions_programme(small_toy: Path) -> None:
    assert validate(small_toy) == []
    with open_dataset(small_toy) as dataset:
        assert dataset.has_truth and list(dataset.sessions) == list(PRESETS["toy-v2"].session_ids)
        cloud = dataset.view_cloud("kinect0", 0)
        assert cloud is not None and cloud.pixel_class is not None
        truth, rest_shape = dataset.truth(0), dataset.body.rest_shape
        assert truth is not None and rest_shape is not None and truth.shape == rest_shape.shape
        for session, role in zip(dataset.sessions, ROLES, strict=True):
            programme = dataset.sessions[session].metadata["simulator"]["programme"]
            assert programme["role"] == role and programme["generation"] == 2
            assert json.loads(json.dumps(programme)) == programme
        # the file stores each camera's rest pose; the images come from the pose carried by its part
        rest = {mount.name: mount.pose for mount in ToyV2(PRESETS["toy-v2"].seed).cameras}
        assert set(dataset.cameras) == set(rest)
        for name, camera in dataset.cameras.items():
            assert np.allclose(camera.pose, rest[name])


def test_fixed_cameras_keep_the_rest_pose_and_change_the_limb_images() -> None:
    config = PRESETS["toy-v2"].config(0.002, **FAST)
    riding = next(Simulation(config).frames(5, truth=True))
    fixed = next(Simulation(dataclasses.replace(config, fixed_cameras=True)).frames(5, truth=True))
    assert riding.truth is not None and fixed.truth is not None
    assert np.array_equal(riding.truth, fixed.truth)
    assert not np.array_equal(np.asarray(riding.images["arm_left"]), np.asarray(fixed.images["arm_left"]))
    assert np.array_equal(riding.clouds["kinect0"].points, fixed.clouds["kinect0"].points)


def test_simulate_takes_a_v2_preset_and_reports_its_truth(tmp_path: Path) -> None:
    output = tmp_path / "finger.h5"
    arguments = ["simulate", "--preset", "finger-v2", "--scale", "0.003", "--depth-size", "48x36", "--image-size", "16"]
    result = CliRunner().invoke(main, [*arguments, "-o", str(output), "--json"])
    assert result.exit_code == 0, result.output
    reported = json.loads(result.output)
    assert reported["generation"] == 2 and reported["truth"] is True and reported["sessions"] == 7


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--preset", "balloon-v1", "--fixed-cameras"], "preset balloon-v1 is a v1 preset; use --preset balloon-v2"),
        (["--body", "toy", "--fixed-cameras"], "and it needs a v2 preset; give --preset toy-v2 or balloon-v2"),
    ],
)
def test_a_v2_option_without_a_v2_preset_is_a_one_line_usage_error(
    tmp_path: Path, arguments: list[str], message: str
) -> None:
    result = CliRunner().invoke(main, ["simulate", *arguments, "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 2
    assert result.output.startswith("error: --fixed-cameras is a v2 option") and message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "x.h5").exists()


def test_the_hermite_spline_is_scipys_bit_for_bit_inside_at_the_knots_and_beyond_the_ends() -> None:
    from scipy.interpolate import CubicHermiteSpline

    rng = np.random.default_rng(0)
    for _ in range(60):
        count, dims, scale = int(rng.integers(2, 30)), int(rng.integers(1, 7)), float(rng.uniform(0.1, 5.0))
        knots = np.cumsum(scale * rng.uniform(0.7, 1.3, count)) - 2.0 * scale
        values = rng.standard_normal((count, dims))
        slopes = rng.standard_normal((count, dims))
        ours, scipys = HermiteSpline(knots, values, slopes), CubicHermiteSpline(knots, values, slopes, axis=0)
        times = [*rng.uniform(knots[0] - 3.0, knots[-1] + 3.0, 60), *knots, np.nextafter(knots[-1], -np.inf)]
        for time_s in [*times, *np.arange(0.0, 10.0, 1 / 30)]:
            np.testing.assert_array_equal(ours(float(time_s)), scipys(float(time_s)))
    assert np.isnan(HermiteSpline(knots, values, slopes)(float("nan"))).all()
    with pytest.raises(ValueError, match="increasing"):
        HermiteSpline(np.array([0.0, 0.0]), np.zeros((2, 1)), np.zeros((2, 1)))
