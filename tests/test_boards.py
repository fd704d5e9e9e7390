"""A v3 preset's two official boards: one training part, two test parts, one training identity.

One scaled balloon-v3 (34 frames: 4 per training session, 2 per val and test session, 16x16 images,
a 64x48 Kinect) is split into both boards' manifests by ``split --preset balloon-v3 --board B``;
the tests check what users rely on: identical train and val bytes, the other board's test sessions
in ``dropped``, the training identity (its definition, shared by both boards, changed by any train or
val uid), ``predict`` across boards, ``leaderboard submit`` across boards and the usage errors.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import pytest
from reliability.refusal import refused, run_cli

from softprop_data.format import open_dataset, validate
from softprop_data.leaderboard.store import LeaderboardStore
from softprop_data.models import TrainConfig, train
from softprop_data.scoring import SubmissionInfo, SubmissionWriter, open_submission
from softprop_data.scoring.errors import SubmissionError
from softprop_data.simulate import simulate
from softprop_data.simulate.presets import BOARDS, get_preset
from softprop_data.splits import (
    SplitError,
    SplitManifest,
    SplitPart,
    make_split,
    manifest_sha256,
    read_manifest,
    training_identity,
    write_manifest,
)

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"
PUBLISHED = Path(__file__).resolve().parents[1] / "leaderboard" / "presets"
TINY = TrainConfig(epochs=1, batch_size=4, learning_rate=1e-3, image_size=(16, 16), latent=16, points=16)
OTHER = {"interp": "compose", "compose": "interp"}


@dataclass(frozen=True)
class Boards:
    root: Path
    dataset: Path
    splits: dict[str, Path]

    def manifest(self, board: str) -> SplitManifest:
        return read_manifest(self.splits[board])

    def sha(self, board: str) -> str:
        return manifest_sha256(self.splits[board])


@pytest.fixture(scope="module")
def boards(tmp_path_factory: pytest.TempPathFactory) -> Boards:
    root = tmp_path_factory.mktemp("boards")
    config = get_preset("balloon-v3").config(0.01, image_size=(16, 16), depth_size=(64, 48))
    dataset = simulate(config, root / "balloon-v3.h5")
    splits = {}
    for board in BOARDS:
        splits[board] = root / f"balloon-v3-{board}.json"
        result = run_cli(["split", dataset, "--preset", "balloon-v3", "--board", board, "-o", splits[board]])
        assert result.exit_code == 0, result.output
        assert f"training identity {training_identity(read_manifest(splits[board]))}" in result.output
    return Boards(root, Path(dataset), splits)


def _documented_identity(document: dict[str, object]) -> str:
    """The identity as docs/splits.md defines it, from the manifest's JSON."""
    parts = document["parts"]
    assert isinstance(parts, dict)
    lines = ["softprop-training-identity/1", f"dataset_fingerprint {document['dataset_fingerprint']}"]
    for name in ("train", "val"):
        uids = sorted(parts.get(name, {"frame_uids": []})["frame_uids"])
        lines += [f"{name} {len(uids)}", *uids]
    return hashlib.sha256(("\n".join(lines) + "\n").encode("utf-8")).hexdigest()


def test_both_boards_share_train_and_val_bytes_and_drop_the_other_boards_test_sessions(boards: Boards) -> None:
    documents = {board: json.loads(path.read_text()) for board, path in boards.splits.items()}
    preset = get_preset("balloon-v3")
    for board, document in documents.items():
        other = documents[OTHER[board]]
        assert document["name"] == f"balloon-v3-{board}" and document["version"] == "1.2.0"
        for part in ("train", "val"):
            assert json.dumps(document["parts"][part]) == json.dumps(other["parts"][part])
        assert document["parts"]["test"]["sessions"] == list(preset.boards[board])
        assert document["parts"]["dropped"] == other["parts"]["test"]  # never in train
        assert document["parts"]["train"]["sessions"] == ["s01", "s02", "s03", "s04", "s05", "s06"]
        assert document["parts"]["val"]["sessions"] == ["s07"]
        assert document["parameters"]["dropped_sessions"] == list(preset.boards[OTHER[board]])
        leakage = boards.manifest(board).leakage  # on this board's test part, in image and shape space
        assert leakage is not None and leakage.has_shape and leakage.shape_distance == "truth_rms"
        assert document["training_identity"] == _documented_identity(document)
    assert documents["interp"]["training_identity"] == documents["compose"]["training_identity"]
    assert boards.sha("interp") != boards.sha("compose")


def test_the_1_2_schema_accepts_the_board_manifests_and_every_older_published_manifest(boards: Boards) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((SCHEMAS / "split-1.2.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    published = sorted(PUBLISHED.glob("*.split.json"))
    assert published
    for path in [*boards.splits.values(), *published]:
        jsonschema.validate(json.loads(path.read_text()), schema)
    for path in published:  # v3 boards record their identity; 1.0 and 1.1 manifests read as they always did
        manifest = read_manifest(path)
        if path.name.endswith(("-interp.split.json", "-compose.split.json")):
            assert manifest.version == "1.2.0" and manifest.training_identity is not None
        else:
            assert manifest.version in ("1.0.0", "1.1.0") and manifest.training_identity is None


def _moved(manifest: SplitManifest, source: str, target: str) -> SplitManifest:
    """The manifest with the first uid of part ``source`` moved to part ``target`` (made if missing)."""
    parts = {part.name: list(part.frame_uids) for part in manifest.parts}
    uid = parts[source].pop(0)
    parts.setdefault(target, []).append(uid)
    rebuilt = tuple(SplitPart(name, tuple(sorted(uids)), ()) for name, uids in parts.items())
    return dataclasses.replace(manifest, parts=rebuilt)


@pytest.mark.parametrize(
    ("edit", "changes"),
    [
        (lambda m: _moved(m, "train", "dropped"), True),
        (lambda m: _moved(m, "train", "val"), True),
        (lambda m: _moved(m, "train", "test"), True),
        (lambda m: _moved(m, "val", "test"), True),
        (lambda m: _moved(m, "test", "train"), True),
        (lambda m: dataclasses.replace(m, dataset_fingerprint="0" * 64), True),
        (lambda m: _moved(m, "test", "dropped"), False),
        (lambda m: _moved(m, "dropped", "test"), False),
        (lambda m: dataclasses.replace(m, name="renamed", seed=7, leakage=None), False),
    ],
    ids=[
        "train-to-dropped",
        "train-to-val",
        "train-to-test",
        "val-to-test",
        "test-to-train",
        "other-dataset",
        "test-to-dropped",
        "dropped-to-test",
        "name-seed-leakage",
    ],
)
def test_the_training_identity_changes_with_any_train_or_val_uid_and_nothing_else(
    boards: Boards, edit: Callable[[SplitManifest], SplitManifest], changes: bool
) -> None:
    manifest = boards.manifest("interp")
    edited = edit(manifest)
    assert (training_identity(edited) != training_identity(manifest)) is changes
    assert training_identity(edited) == _documented_identity(edited.to_dict())


def test_a_manifest_whose_recorded_identity_is_not_its_parts_is_refused(boards: Boards, tmp_path: Path) -> None:
    document = json.loads(boards.splits["interp"].read_text())
    document["parts"]["train"]["frame_uids"].pop()  # its identity no longer matches
    document["parts"]["dropped"]["frame_uids"].append(boards.manifest("interp").part("train").frame_uids[-1])
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(document))
    with pytest.raises(SplitError, match=r"edited\.json: training_identity .* is not that of its train and val parts"):
        read_manifest(path)


@pytest.mark.parametrize(
    ("options", "names"),
    [
        (["--preset", "balloon-v3"], ["balloon-v3", "--board interp", "--board compose"]),
        (["--preset", "balloon-v1", "--board", "interp"], ["balloon-v1", "no boards", "leave out --board"]),
        (["--preset", "balloon-v2", "--board", "compose"], ["balloon-v2", "no boards", "leave out --board"]),
        (["--board", "interp"], ["--board interp", "--preset"]),
        (["--preset", "balloon-v3", "--board", "both"], ["--board", "both"]),
    ],
    ids=["v3-without-board", "board-with-v1", "board-with-v2", "board-without-preset", "unknown-board"],
)
def test_split_board_usage_errors(boards: Boards, tmp_path: Path, options: list[str], names: list[str]) -> None:
    output = tmp_path / "split.json"
    refused(["split", boards.dataset, *options, "-o", output], exit_code=2, names=names, inputs=[boards.dataset])
    assert not output.exists()


def _truth_submission(boards: Boards, board: str, path: Path, identity: str | None, trained_on: str | None) -> Path:
    """The board's test part's ground truth as a submission recording ``identity`` and ``trained_on``."""
    manifest = boards.manifest(board)
    with open_dataset(boards.dataset) as dataset:
        info = SubmissionInfo(
            "truth",
            dataset.fingerprint,
            boards.sha(board),
            training_split_sha256=trained_on,
            training_identity=identity,
        )
        with SubmissionWriter(path, info, list(dataset.views)) as writer:
            for uid in manifest.part("test").frame_uids:
                index = dataset.index_of(uid)
                clouds = {view: dataset.cloud(view, index) for view in dataset.views}
                writer.add(uid, {view: cloud for view, cloud in clouds.items() if cloud is not None})
    return path


def _submit(boards: Boards, board: str, submission: Path, store: Path) -> list[str | Path]:
    arguments = ["leaderboard", "submit", boards.dataset, "--split", boards.splits[board], "--submission", submission]
    return [*arguments, "--method", submission.stem, "--store", store]


# (board submitted to, identity recorded, training split recorded, accepted); "shared" is both boards' identity
SUBMISSIONS = [
    ("interp", "shared", None, True),
    ("compose", "shared", None, True),
    ("compose", "shared", "interp", True),  # predict of a run trained on the interp manifest
    ("interp", None, "interp", True),  # submission 1.0: only the split it trained on, its own board
    ("compose", None, "interp", False),  # ... and no other board
    ("interp", "other", "interp", False),  # the identity decides
    ("compose", "other-dataset", None, False),  # the same uids of another dataset (another preset's board)
]


@pytest.mark.parametrize(("board", "identity", "trained_on", "accepted"), SUBMISSIONS)
def test_submit_accepts_a_submission_on_either_board_of_its_training_identity_and_refuses_another(
    boards: Boards, tmp_path: Path, board: str, identity: str | None, trained_on: str | None, accepted: bool
) -> None:
    shared = boards.manifest("interp").training_identity
    assert shared is not None
    other_split = make_split(boards.dataset, "session", test_sessions=["s01"], leakage=False)
    elsewhere = dataclasses.replace(boards.manifest("interp"), dataset_fingerprint="0" * 64)
    identities = {"shared": shared, "other": training_identity(other_split), None: None}
    identities["other-dataset"] = training_identity(elsewhere)
    recorded = identities[identity]
    path = _truth_submission(boards, board, tmp_path / f"{board}.h5", recorded, trained_on and boards.sha(trained_on))
    with h5py.File(path, "r") as file:  # 1.1 only where the identity is recorded: otherwise the 1.0 file of before
        assert file.attrs["schema_version"] == ("1.1.0" if recorded else "1.0.0")
    store = tmp_path / "lb.sqlite"
    if accepted:
        result = run_cli(_submit(boards, board, path, store))
        assert result.exit_code == 0, result.stderr
        with LeaderboardStore(store, read_only=True) as opened:
            assert [entry.split_name for _, entry in opened.entries()] == [f"balloon-v3-{board}"]
        return
    names = [path, boards.sha(board)[:12]] if recorded is None else [path, recorded, shared]
    refused(_submit(boards, board, path, store), exit_code=1, names=names, inputs=[path, boards.splits[board]])
    assert not store.exists()


def test_a_submission_identity_that_is_not_a_sha256_is_refused(boards: Boards, tmp_path: Path) -> None:
    path = _truth_submission(boards, "interp", tmp_path / "p.h5", "a" * 64, None)
    with h5py.File(path, "r+") as file:
        file.attrs["training_identity"] = "not\nhex"
    with pytest.raises(SubmissionError, match=r"p\.h5: /@training_identity is not 64 lowercase hex digits"):
        open_submission(path)


def test_a_run_trained_on_one_board_predicts_the_other_boards_test_part_but_never_its_own_frames(
    boards: Boards, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    train(boards.dataset, boards.splits["interp"], run_dir, TINY)
    run = json.loads((run_dir / "run.json").read_text())
    shared = boards.manifest("compose").training_identity
    since_identity = tuple(int(part) for part in run["schema_version"].split(".")) >= (1, 2, 0)  # run.json 1.2
    assert since_identity and run["training_identity"] == shared
    output = tmp_path / "compose.h5"
    predict = ["predict", run_dir, boards.dataset, "--points", "8"]
    result = run_cli([*predict, "--split", boards.splits["compose"], "-o", output])
    assert result.exit_code == 0, result.output
    with open_submission(output) as submission:
        assert submission.training_identity == shared
        assert submission.training_split_sha256 == boards.sha("interp")
        assert sorted(submission.frame_uids) == list(boards.manifest("compose").part("test").frame_uids)
    overlapping = tmp_path / "s01.json"  # a split whose test part is a training session
    write_manifest(make_split(boards.dataset, "session", test_sessions=["s01"], leakage=False), overlapping)
    refused(
        [*predict, "--split", overlapping, "-o", tmp_path / "leak.h5"],
        exit_code=1,
        names=[overlapping, "trained on"],
        inputs=[run_dir, overlapping],
    )
    assert not (tmp_path / "leak.h5").exists()


def test_the_knn_baseline_records_the_training_identity(boards: Boards, tmp_path: Path) -> None:
    output = tmp_path / "knn.h5"
    result = run_cli(["baseline", "knn", boards.dataset, "--split", boards.splits["compose"], "-o", output])
    assert result.exit_code == 0, result.output
    with open_submission(output) as submission:
        assert submission.training_identity == boards.manifest("interp").training_identity


def test_a_public_file_of_one_board_holds_no_cloud_truth_or_pixel_class_of_either_boards_test_part(
    boards: Boards, tmp_path: Path
) -> None:
    public, labels = tmp_path / "public.h5", tmp_path / "labels.h5"
    export = ["export-public", boards.dataset, "--split", boards.splits["interp"], "-o", public, "--labels-out", labels]
    result = run_cli([*export, "--json"])
    assert result.exit_code == 0, result.output
    manifest = boards.manifest("interp")
    test, dropped = set(manifest.part("test").frame_uids), set(manifest.part("dropped").frame_uids)
    assert json.loads(result.output)["hidden_frames"] == len(test | dropped) and test and dropped
    assert validate(public) == []
    with open_dataset(public) as shown:
        for index, uid in enumerate(shown.frame_uids()):
            held_out = uid in test | dropped
            assert (shown.truth(index) is None) is held_out, uid
            assert all((shown.view_cloud(view, index) is None) is held_out for view in shown.views), uid
    with h5py.File(public, "r") as file:  # the held-out sessions' pixel classes are stored as zeros
        for session in manifest.part("test").sessions + manifest.part("dropped").sessions:
            for view in file[f"sessions/{session}/clouds"].values():
                assert "pixel_class" not in view or not view["pixel_class"][()].any()
    with h5py.File(labels, "r") as file:  # the labels are this board's test part, which they score
        assert sorted(file["frame_uid"].asstr()[()]) == sorted(test)
    submission = _truth_submission(boards, "interp", tmp_path / "truth.h5", None, None)
    score = ["score", public, "--split", boards.splits["interp"], "--submission", submission, "--labels", labels]
    scored = run_cli([*score, "-o", tmp_path / "scores", "--json"])
    assert scored.exit_code == 0, scored.output
    assert json.loads(scored.output)["hausdorff_mm"]["max"] == 0.0
