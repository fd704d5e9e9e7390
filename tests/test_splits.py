"""Splits: stable, pinned to the data, honest about leakage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.errors import OutputExistsError
from softprop_data.format import open_dataset
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import (
    SplitError,
    check_manifest,
    make_split,
    manifest_sha256,
    read_manifest,
    write_manifest,
    write_split,
)

SCHEMA = Path(__file__).resolve().parents[1] / "schemas" / "split-1.1.json"


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = SimulationConfig("toy", frames=160, sessions=4, seed=2, depth_size=(32, 24))
    return simulate(config, tmp_path_factory.mktemp("toy") / "toy.h5")


def uids(manifest, part: str) -> set[str]:  # type: ignore[no-untyped-def]
    return set(manifest.part(part).frame_uids)


def test_random_shows_high_leakage_and_session_low(toy: Path) -> None:
    random = make_split(toy, "random")
    session = make_split(toy, "session")
    assert random.leakage is not None and session.leakage is not None
    assert random.leakage.near_duplicate_fraction > 0.25 and random.leakage.verdict.startswith("high")
    assert session.leakage.near_duplicate_fraction < 0.05 and session.leakage.verdict.startswith("low")
    assert random.leakage.gap_to_train_ms_median is not None and random.leakage.gap_to_train_ms_median < 100
    assert session.leakage.test_frames_without_train_in_session == len(session.part("test").frame_uids)


def test_every_frame_is_in_exactly_one_part_and_the_ratio_holds(toy: Path) -> None:
    manifest = make_split(toy, "random", ratio=(5, 1), val_ratio=0.1, leakage=False)
    parts = [uids(manifest, name) for name in ("train", "val", "test")]
    assert sum(len(part) for part in parts) == 160 and len(set().union(*parts)) == 160
    assert 10 <= len(parts[2]) <= 45 and 5 <= len(parts[1]) <= 30


def test_assignment_is_stable_when_a_session_is_added(toy: Path, tmp_path: Path) -> None:
    more = simulate(SimulationConfig("toy", frames=200, sessions=5, seed=2, depth_size=(32, 24)), tmp_path / "more.h5")
    before = make_split(toy, "random", leakage=False)
    after = make_split(more, "random", leakage=False)
    label_before = {uid: part.name for part in before.parts for uid in part.frame_uids}
    label_after = {uid: part.name for part in after.parts for uid in part.frame_uids}
    assert len(label_after) == 200 and set(label_before) < set(label_after)
    assert all(label_after[uid] == label for uid, label in label_before.items())


def test_session_splits_take_named_sessions_or_folds(toy: Path) -> None:
    named = make_split(toy, "session", test_sessions=["s03"], leakage=False)
    assert named.part("test").sessions == ("s03",) and "s03" not in named.part("train").sessions
    folds = [make_split(toy, "session", fold=fold, leakage=False).part("test").sessions for fold in range(4)]
    assert sorted(session for fold in folds for session in fold) == ["s01", "s02", "s03", "s04"]


def test_stratified_keeps_the_ratio_in_each_stratum(toy: Path) -> None:
    manifest = make_split(toy, "stratified", by="operator", ratio=(3, 1), leakage=False)
    test = uids(manifest, "test")
    for session in ("s01", "s02", "s03", "s04"):
        assert sum(uid.startswith(session) for uid in test) == 10  # a quarter of 40 frames


def test_temporal_blocks_leave_a_guard_band_between_train_and_test(toy: Path) -> None:
    manifest = make_split(toy, "temporal", block_s=0.3, gap_ms=50.0, ratio=(1, 1), leakage=False)
    assert uids(manifest, "dropped")
    with open_dataset(toy) as dataset:
        times = {dataset.frame_ref(i).uid: dataset.frame_ref(i).time_ns for i in range(len(dataset))}
    train, test = uids(manifest, "train"), uids(manifest, "test")
    for uid in test:
        session = uid.split("/")[0]
        closest = min(abs(times[uid] - times[other]) for other in train if other.startswith(session + "/"))
        assert closest > 50e6


def test_kfold_deals_sessions_into_folds(toy: Path) -> None:
    tests = [make_split(toy, "kfold", folds=2, fold=fold, leakage=False).part("test").sessions for fold in (0, 1)]
    assert sorted(tests[0] + tests[1]) == ["s01", "s02", "s03", "s04"] and not set(tests[0]) & set(tests[1])


def test_the_manifest_round_trips_follows_its_schema_and_is_cited_by_sha256(toy: Path, tmp_path: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    manifest = make_split(toy, "session")
    path = tmp_path / "split.json"
    sha = write_manifest(manifest, path)
    assert sha == manifest_sha256(path)
    document = json.loads(path.read_text())
    jsonschema.validate(document, json.loads(SCHEMA.read_text()))
    assert document["leakage"]["near_duplicate_fraction"] == manifest.leakage.near_duplicate_fraction  # type: ignore[union-attr]
    again = read_manifest(path)
    assert again.parts == manifest.parts and again.dataset_fingerprint == manifest.dataset_fingerprint


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"method": "random", "ratio": (5, 0)}, "two positive numbers"),
        ({"method": "random", "val_ratio": 1.5}, r"val ratio 1.5 must be in \[0, 1\)"),
        ({"method": "session", "test_sessions": ["s09"]}, r"no sessions \['s09'\]"),
        ({"method": "stratified", "by": "weather"}, "no attribute 'weather'"),
        ({"method": "session", "test_sessions": ["s01", "s02", "s03", "s04"]}, "leaves the train part empty"),
    ],
)
def test_impossible_splits_are_refused_clearly(toy: Path, options: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(SplitError, match=message):
        make_split(toy, leakage=False, **options)


def test_a_manifest_for_other_data_is_refused_naming_the_dataset(toy: Path, tmp_path: Path) -> None:
    other = simulate(SimulationConfig("toy", frames=8, sessions=4, seed=9, depth_size=(32, 24)), tmp_path / "other.h5")
    manifest = make_split(toy, "session", leakage=False)
    with open_dataset(other) as dataset, pytest.raises(SplitError, match="the dataset file changed"):
        check_manifest(manifest, dataset, "split.json")


def test_hand_edited_manifests_with_overlapping_or_missing_frames_are_refused(toy: Path, tmp_path: Path) -> None:
    path = tmp_path / "split.json"
    write_manifest(make_split(toy, "session", leakage=False), path)
    document = json.loads(path.read_text())
    stolen = document["parts"]["train"]["frame_uids"][0]
    document["parts"]["test"]["frame_uids"].append(stolen)
    path.write_text(json.dumps(document))
    with pytest.raises(SplitError, match=f"frame {stolen} is in both"):
        read_manifest(path)
    document["parts"]["test"]["frame_uids"].remove(stolen)
    document["parts"]["train"]["frame_uids"].remove(stolen)
    path.write_text(json.dumps(document))
    with open_dataset(toy) as dataset, pytest.raises(SplitError, match=f"frame {stolen} .* is in no part"):
        check_manifest(read_manifest(path), dataset, str(path))


def test_the_command_writes_and_shows_a_manifest_with_its_verdict(toy: Path, tmp_path: Path) -> None:
    output = tmp_path / "split.json"
    made = CliRunner().invoke(main, ["split", str(toy), "--method", "random", "-o", str(output)])
    assert made.exit_code == 0, made.output
    assert "high leakage" in made.output
    shown = CliRunner().invoke(main, ["split", "show", str(output), "--json"])
    assert shown.exit_code == 0 and json.loads(shown.output)["sha256"] == manifest_sha256(output)
    bad = CliRunner().invoke(main, ["split", str(toy), "--ratio", "five", "-o", str(tmp_path / "x.json")])
    assert bad.exit_code == 2


def test_an_existing_manifest_is_refused_unless_overwrite(toy: Path, tmp_path: Path) -> None:
    output = tmp_path / "split.json"
    output.write_text("{}", encoding="utf-8")
    with pytest.raises(OutputExistsError, match="already exists; pass --overwrite to replace it"):
        write_split(toy, "session", output)
    assert output.read_text(encoding="utf-8") == "{}"
    refused = CliRunner().invoke(main, ["split", str(toy), "-o", str(output)])
    assert refused.exit_code == 2 and "already exists" in refused.output
    written = write_split(toy, "session", output, overwrite=True)
    assert written.sha256 == manifest_sha256(output) and read_manifest(output) == written.manifest
