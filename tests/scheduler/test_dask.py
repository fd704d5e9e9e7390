"""Conversion and scoring on a Dask cluster of 2 worker processes give what a single process gives."""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from softprop_data.cli import main
from softprop_data.converters import ConvertOptions, convert
from softprop_data.converters.distributed import convert_sources
from softprop_data.errors import ConversionError, SoftPropError
from softprop_data.format import open_dataset, validate
from softprop_data.scoring import SubmissionInfo, SubmissionWriter
from softprop_data.scoring.score import score_submission
from softprop_data.simulate import SimulationConfig, simulate
from softprop_data.splits import make_split, write_manifest

CAPTURE = SimulationConfig("balloon", frames=12, sessions=3, seed=5, views=2, image_size=(16, 16), depth_size=(40, 30))


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """One LocalCluster of 2 single-threaded worker processes for every test here; its dask:// address."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    ) as running:
        yield "dask://" + running.scheduler_address.removeprefix("tcp://")


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("scale")


@pytest.fixture(scope="module")
def raw_export(root: Path) -> Path:
    return simulate(CAPTURE, root / "raw", "raw")


def stored(path: Path) -> dict[str, Any]:
    """What a conversion decides, read back from the file (everything but created_utc)."""
    with h5py.File(path, "r") as file:
        sessions = file["sessions"]
        return {
            "fingerprint": file.attrs["fingerprint"],
            "source_sha256": file.attrs["source_sha256"],
            "normalization": (file["normalization/center"][()].tolist(), float(file["normalization/scale"][()])),
            "prototype": file["body/prototype"][()].tolist(),
            "order": [str(name) for name in sessions.attrs["order"]],
            "sessions": {name: dict(group.attrs) for name, group in sessions.items()},
            "complete": bool(file.attrs["complete"]),
        }


def leftovers(folder: Path) -> list[str]:
    return sorted(path.name for path in folder.iterdir() if path.name.startswith("."))


def test_an_export_folder_converted_on_dask_equals_the_single_process_conversion(
    cluster: str, raw_export: Path, tmp_path: Path
) -> None:
    local = convert([raw_export], tmp_path / "local.h5")
    lines: list[str] = []
    sharded = convert_sources([raw_export], tmp_path / "dask.h5", scheduler=cluster, echo=lines.append)
    assert sharded.fingerprint == local.fingerprint and sharded.frames == local.frames == 12
    assert stored(sharded.path) == stored(local.path)
    assert validate(sharded.path) == []
    assert list(sharded.reports) == ["s01", "s02", "s03"] and sharded.reports == local.reports
    assert sum(line.endswith(("session s01", "session s02", "session s03")) for line in lines) == 3
    assert leftovers(tmp_path) == []


def test_many_recordings_given_one_by_one_convert_on_dask_to_the_same_dataset(
    cluster: str, root: Path, tmp_path: Path
) -> None:
    export = simulate(CAPTURE, root / "bags", "rosbag1")
    bags = sorted(export.glob("*.bag"))
    assert len(bags) == 3
    local = convert(bags, tmp_path / "local.h5", mapping_path=export / "mapping.toml")
    output = tmp_path / "dask.h5"
    arguments = ["convert", *map(str, bags), "--mapping", str(export / "mapping.toml"), "-o", str(output)]
    result = CliRunner().invoke(main, [*arguments, "--scheduler", cluster, "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.output)
    assert printed["fingerprint"] == local.fingerprint and printed["frames"] == local.frames
    assert stored(output) == stored(local.path)


def test_png_images_keep_their_encoded_bytes_through_the_merge(cluster: str, raw_export: Path, tmp_path: Path) -> None:
    options = ConvertOptions(image_encoding="png", normalization="mapping")
    local = convert([raw_export], tmp_path / "local.h5", options=options)
    sharded = convert_sources([raw_export], tmp_path / "dask.h5", scheduler=cluster, options=options)
    assert sharded.fingerprint == local.fingerprint
    assert stored(sharded.path) == stored(local.path)


def test_a_failing_recording_leaves_the_previous_dataset_and_no_shard_behind(
    cluster: str, raw_export: Path, tmp_path: Path
) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(raw_export, broken)
    shutil.rmtree(broken / "s02" / "streams" / "cam0")
    output = tmp_path / "out" / "data.h5"
    output.parent.mkdir()
    output.write_bytes(b"the previous dataset")
    with pytest.raises(ConversionError, match="s02"):
        convert_sources([broken], output, scheduler=cluster, overwrite=True)
    assert output.read_bytes() == b"the previous dataset"
    assert leftovers(output.parent) == []


@pytest.fixture(scope="module")
def scoring(root: Path) -> dict[str, Path]:
    dataset = simulate(
        SimulationConfig("balloon", frames=16, sessions=3, seed=2, image_size=(16, 16), depth_size=(64, 48)),
        root / "scored.h5",
    )
    split = root / "split.json"
    sha = write_manifest(make_split(dataset, "random", ratio=(1.0, 1.0), leakage=False), split)
    submission = root / "noisy.h5"
    with open_dataset(dataset) as opened:
        uids = json.loads(split.read_text())["parts"]["test"]["frame_uids"]
        with SubmissionWriter(submission, SubmissionInfo("noisy", opened.fingerprint, sha), ["kinect0"]) as writer:
            for uid in uids:
                cloud = opened.cloud("kinect0", opened.index_of(uid))
                assert cloud is not None
                wobble = np.sin(np.arange(cloud.size, dtype=np.float32)).reshape(cloud.shape)
                writer.add(uid, {"kinect0": cloud + 2.0 * wobble})
    return {"dataset": dataset, "split": split, "submission": submission}


def without_scheduler(results: dict[str, Any]) -> dict[str, Any]:
    config = {key: value for key, value in results["config"].items() if key != "scheduler"}
    return {**results, "config": config}


def test_scoring_on_dask_equals_local_scoring_exactly(cluster: str, scoring: dict[str, Path], tmp_path: Path) -> None:
    local = score_submission(scoring["dataset"], scoring["split"], scoring["submission"], tmp_path / "local")
    ticks: list[int] = []
    remote = score_submission(
        scoring["dataset"],
        scoring["split"],
        scoring["submission"],
        tmp_path / "dask",
        scheduler=cluster,
        progress=ticks.append,
    )
    assert local.results["frames"] > 4 and local.results["hausdorff_mm"]["mean"] > 0.5
    assert "visible_hausdorff_mm" in local.results
    assert (remote.results["config"]["scheduler"], local.results["config"]["scheduler"]) == (cluster, "local")
    on_disk = [json.loads((folder / "results.json").read_text()) for folder in (local.output, remote.output)]
    assert without_scheduler(on_disk[1]) == without_scheduler(on_disk[0])
    assert (remote.output / "per_frame.csv").read_bytes() == (local.output / "per_frame.csv").read_bytes()
    assert sum(ticks) == local.results["scored_frame_views"] and len(ticks) > 1


def test_a_bad_frame_found_by_a_worker_is_the_same_error_as_locally(
    cluster: str, scoring: dict[str, Path], tmp_path: Path
) -> None:
    damaged = tmp_path / "nan.h5"
    shutil.copy(scoring["submission"], damaged)
    with h5py.File(damaged, "r+") as file:
        file["views/kinect0/points"][-1] = [np.nan, 0.0, 0.0]
    errors = []
    for scheduler in ("local", cluster):
        with pytest.raises(SoftPropError) as caught:
            score_submission(
                scoring["dataset"], scoring["split"], damaged, tmp_path / scheduler[-4:], scheduler=scheduler
            )
        errors.append((type(caught.value), str(caught.value)))
        assert not (tmp_path / scheduler[-4:]).exists()
    assert errors[0] == errors[1] and "NaN" in errors[0][1]


def test_the_score_command_runs_on_an_existing_cluster(cluster: str, scoring: dict[str, Path], tmp_path: Path) -> None:
    arguments = ["score", str(scoring["dataset"]), "--split", str(scoring["split"])]
    arguments += ["--submission", str(scoring["submission"]), "-o", str(tmp_path / "out"), "--json"]
    result = CliRunner().invoke(main, [*arguments, "--scheduler", cluster])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["config"]["scheduler"] == cluster


@pytest.mark.slow
def test_scheduler_dask_starts_its_own_local_cluster_for_the_run(raw_export: Path, tmp_path: Path) -> None:
    local = convert([raw_export], tmp_path / "local.h5")
    output = tmp_path / "dask.h5"
    result = CliRunner().invoke(
        main, ["convert", str(raw_export), "-o", str(output), "--scheduler", "dask", "--workers", "2", "--json"]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["fingerprint"] == local.fingerprint
