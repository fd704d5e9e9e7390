"""The benchmark presets: the table, small versions of them, and `simulate`/`split --preset`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.format import validate
from softprop_data.format.reader import open_dataset
from softprop_data.simulate import SimulationConfig, SimulationError
from softprop_data.simulate.presets import PRESETS, Rendering, SimulationUsageError, get_preset, requested_config
from softprop_data.splits import official_split, read_manifest

SMALL = 0.003  # 2 balloon frames a session: the same preset, in about a second


def simulate_preset(output: Path, *extra: str) -> dict[str, object]:
    result = CliRunner().invoke(main, ["simulate", "--preset", "balloon-v1", "-o", str(output), "--json", *extra])
    assert result.exit_code == 0, result.output
    return dict(json.loads(result.output))


@pytest.fixture(scope="module")
def small_balloon(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("presets") / "balloon.h5"
    simulate_preset(path, "--scale", str(SMALL))
    return path


def test_the_presets_are_sized_like_the_papers_captures() -> None:
    assert PRESETS["toy-v1"].frames == 7000 == PRESETS["toy-v1"].paper_frames
    assert PRESETS["balloon-v1"].frames == 3200 == PRESETS["balloon-v1"].paper_frames
    assert PRESETS["finger-v1"].frames == PRESETS["balloon-v1"].frames
    for preset in PRESETS.values():
        assert preset.sessions == {1: 4, 2: 7, 3: 11}[preset.generation]
        assert preset.split_method == "session"
        assert set(preset.test_sessions) < set(preset.session_ids)
        assert preset.name.startswith(preset.body)
    assert len({preset.seed for preset in PRESETS.values()}) == len(PRESETS)


def test_a_preset_cannot_be_changed_in_place() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["toy-v1"].seed = 9  # type: ignore[misc]


def test_a_scaled_version_keeps_everything_but_the_frames() -> None:
    preset = PRESETS["toy-v1"]
    full, small = preset.config(), preset.config(0.01)
    assert full.frames == 7000 and small.frames == 4 * 18
    assert dataclasses.replace(small, frames=full.frames) == full
    assert preset.config(1e-6).frames == preset.sessions  # never an empty session


@pytest.mark.parametrize("scale", [0.0, -0.5, 1.5])
def test_a_scale_outside_zero_to_one_is_refused(scale: float) -> None:
    with pytest.raises(SimulationError, match="scale"):
        PRESETS["balloon-v1"].config(scale)


def test_the_library_refuses_to_override_what_a_preset_fixes() -> None:
    with pytest.raises(SimulationError, match="fixes seed"):
        PRESETS["balloon-v1"].config(seed=5)
    assert PRESETS["balloon-v1"].config(depth_size=(48, 36)).depth_size == (48, 36)
    with pytest.raises(SimulationError, match="toy-v1"):
        get_preset("toy-v9")


RENDERING = Rendering(views=1, image_size=(64, 64), depth_size=(48, 36), fov_deg=None)


def requested(preset: str | None, given: set[str], **options: object) -> SimulationConfig:
    values: dict[str, object] = {"body": None, "scale": 1.0, "frames": 400, "sessions": 4, "seed": 0}
    values.update(options)
    return requested_config(preset, rendering=RENDERING, given=given, **values)  # type: ignore[arg-type]


def test_the_simulate_rules_let_typed_out_rendering_options_override_a_preset() -> None:
    config = requested("balloon-v1", {"scale", "depth_size"}, scale=SMALL)
    assert config == PRESETS["balloon-v1"].config(SMALL, depth_size=(48, 36))
    assert requested(None, {"body", "frames"}, body="toy", frames=6, sessions=2, seed=3) == SimulationConfig(
        "toy", frames=6, sessions=2, seed=3, **RENDERING
    )


@pytest.mark.parametrize(
    ("preset", "given", "options", "message"),
    [
        ("balloon-v1", {"seed"}, {}, "fixes --seed; leave it out"),
        ("balloon-v1", {"body", "frames"}, {"body": "balloon"}, "fixes --body, --frames; leave them out"),
        (None, set(), {}, "give --body"),
        (None, {"body", "scale"}, {"body": "toy"}, "--scale needs --preset"),
        (None, {"body", "sessions"}, {"body": "toy", "frames": 2, "sessions": 3}, "cannot fill --sessions 3"),
    ],
)
def test_the_simulate_rules_refuse_what_a_preset_fixes_or_options_that_clash(
    preset: str | None, given: set[str], options: dict[str, object], message: str
) -> None:
    with pytest.raises(SimulationUsageError, match=message):
        requested(preset, given, **options)


def test_the_same_preset_and_scale_give_the_same_fingerprint(small_balloon: Path, tmp_path: Path) -> None:
    again = tmp_path / "again.h5"
    reported = simulate_preset(again, "--scale", str(SMALL))
    assert validate(small_balloon) == [] and validate(again) == []
    with open_dataset(small_balloon) as first, open_dataset(again) as second:
        assert first.fingerprint == second.fingerprint
        assert len(first) == 8 and list(first.sessions) == ["s01", "s02", "s03", "s04"]
        assert first.attrs["source_sha256"] == PRESETS["balloon-v1"].config(SMALL).sha256()
    assert reported["preset"] == "balloon-v1" and reported["seed"] == 1


def test_a_typed_out_rendering_option_overrides_the_preset(tmp_path: Path) -> None:
    output = tmp_path / "small-depth.h5"
    reported = simulate_preset(output, "--scale", str(SMALL), "--depth-size", "48x36")
    with open_dataset(output) as dataset:
        assert dataset.views["kinect0"].resolution == (48, 36)
    assert reported["config_sha256"] != PRESETS["balloon-v1"].config(SMALL).sha256()


@pytest.mark.parametrize(
    "arguments",
    [
        ["--preset", "balloon-v1", "--seed", "4"],
        ["--preset", "balloon-v1", "--body", "balloon"],
        ["--preset", "balloon-v1", "--frames", "10"],
        ["--preset", "balloon-v1", "--sessions", "2"],
        ["--preset", "balloon-v1", "--scale", "0"],
        ["--preset", "balloon-v9"],
        ["--body", "toy", "--scale", "0.5"],
        [],
    ],
)
def test_a_preset_mixed_with_what_it_fixes_is_a_usage_error(tmp_path: Path, arguments: list[str]) -> None:
    result = CliRunner().invoke(main, ["simulate", *arguments, "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "x.h5").exists()


def test_split_preset_writes_the_official_session_split(small_balloon: Path, tmp_path: Path) -> None:
    output = tmp_path / "official.json"
    result = CliRunner().invoke(main, ["split", str(small_balloon), "--preset", "balloon-v1", "-o", str(output)])
    assert result.exit_code == 0, result.output
    assert "not the full-size balloon-v1" in result.output
    manifest = read_manifest(output)
    assert manifest.name == "balloon-v1-official" and manifest.method == "session"
    assert manifest.part("test").sessions == ("s04",)
    assert manifest.part("train").sessions == ("s01", "s02", "s03")
    with open_dataset(small_balloon) as dataset:
        assert manifest.dataset_fingerprint == dataset.fingerprint


def test_the_library_official_split_says_whether_the_data_is_the_full_preset(
    small_balloon: Path, tmp_path: Path
) -> None:
    written = official_split(small_balloon, "balloon-v1", tmp_path / "split.json")
    assert not written.full_size
    assert written.path.is_file() and len(written.sha256) == 64


def test_split_preset_refuses_other_split_options(small_balloon: Path, tmp_path: Path) -> None:
    arguments = ["split", str(small_balloon), "--preset", "balloon-v1", "--method", "random", "-o", str(tmp_path / "s")]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 2 and "--method" in result.output


def test_split_preset_refuses_a_dataset_of_another_body(small_balloon: Path, tmp_path: Path) -> None:
    arguments = ["split", str(small_balloon), "--preset", "toy-v1", "-o", str(tmp_path / "s.json")]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 1
    assert "balloon" in result.output and "toy-v1" in result.output
    assert not (tmp_path / "s.json").exists()


PUBLISHED = Path(__file__).resolve().parents[2] / "leaderboard" / "presets"


@pytest.mark.parametrize("name", ["toy-v2", "balloon-v2", "finger-v2"])
def test_each_published_v2_split_pins_its_fingerprint_holds_the_official_parts_and_meets_the_leakage_goal(
    name: str,
) -> None:
    preset = PRESETS[name]
    manifest = read_manifest(PUBLISHED / f"{name}.split.json")
    assert manifest.dataset_fingerprint == (PUBLISHED / f"{name}.fingerprint").read_text().strip()
    sessions = {part.name: sorted({uid.split("/")[0] for uid in part.frame_uids}) for part in manifest.parts}
    assert sessions == {
        "train": ["s01", "s02", "s03", "s04"],
        "val": list(preset.val_sessions),
        "test": list(preset.test_sessions),
    }
    assert sum(len(part.frame_uids) for part in manifest.parts) == preset.frames
    leakage = manifest.leakage
    assert leakage is not None and leakage.near_duplicate_fraction <= 0.10
    assert leakage.shape_near_duplicate_fraction is not None and leakage.shape_near_duplicate_fraction <= 0.10


@pytest.mark.parametrize("name", ["toy-v3", "balloon-v3", "finger-v3"])
def test_each_published_v3_board_pins_the_fingerprint_shares_its_training_part_and_meets_the_leakage_goal(
    name: str,
) -> None:
    preset = PRESETS[name]
    fingerprint = (PUBLISHED / f"{name}.fingerprint").read_text().strip()
    boards = {board: read_manifest(PUBLISHED / f"{name}-{board}.split.json") for board in preset.boards}
    for board, manifest in boards.items():
        other = next(sessions for named, sessions in preset.boards.items() if named != board)
        sessions = {part.name: sorted({uid.split("/")[0] for uid in part.frame_uids}) for part in manifest.parts}
        assert manifest.dataset_fingerprint == fingerprint and manifest.name == f"{name}-{board}"
        assert sessions == {
            "train": [f"s{index:02d}" for index in range(1, 7)],
            "val": list(preset.val_sessions),
            "test": list(preset.boards[board]),
            "dropped": list(other),
        }
        assert sum(len(part.frame_uids) for part in manifest.parts) == preset.frames
        leakage = manifest.leakage
        assert leakage is not None and leakage.near_duplicate_fraction <= 0.10
        assert leakage.shape_near_duplicate_fraction is not None and leakage.shape_near_duplicate_fraction <= 0.10
    interp, compose = boards["interp"], boards["compose"]
    assert interp.training_identity is not None and interp.training_identity == compose.training_identity
    assert interp.part("train").frame_uids == compose.part("train").frame_uids
