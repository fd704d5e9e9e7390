"""Crashes and full disks while writing: the destination is absent or the previous complete file, never half-written.

``convert`` and ``leaderboard submit`` run as child processes killed with SIGKILL at seeded random
moments. A full device is a tmpfs with room for the previous dataset only (where this process may
mount one) and, everywhere, a child process under ``RLIMIT_FSIZE`` with SIGXFSZ ignored, where the
kernel answers writes past the limit with EFBIG exactly as a full device answers with ENOSPC.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import random
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from builders import write_dataset
from leaderboard.board_builders import Scene, make_scene, write_submission

from softprop_data._atomic import atomic_destination
from softprop_data.converters import convert
from softprop_data.errors import StorageError
from softprop_data.format import guarded_file as guarded_file_module
from softprop_data.format import open_dataset, validate
from softprop_data.leaderboard.submit import submit
from softprop_data.simulate import SimulationConfig, simulate

KILLS = 10
SUBMIT_KILLS = 6
KILL_SEED = 20260110


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A raw capture whose conversion takes about a second and writes about 0.7 MB."""
    folder = tmp_path_factory.mktemp("capture") / "balloon"
    config = SimulationConfig("balloon", frames=60, sessions=2, seed=3, image_size=(32, 32), depth_size=(64, 48))
    return simulate(config, folder, "raw")


@pytest.fixture(scope="module")
def reference(capture: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, float]:
    """The fingerprint of a complete conversion, and how long the command takes."""
    destination = tmp_path_factory.mktemp("reference") / "out.h5"
    for _ in range(2):  # the first run of a fresh clone also compiles every module: time the second
        started = time.perf_counter()
        finished = subprocess.run(convert_command(capture, destination), capture_output=True, text=True, check=False)
        elapsed = time.perf_counter() - started
        assert finished.returncode == 0, finished.stderr
    with open_dataset(destination) as dataset:
        return dataset.fingerprint, elapsed


def convert_command(capture: Path, destination: Path) -> list[str]:
    return [sys.executable, "-m", "softprop_data.cli", "convert", str(capture), "-o", str(destination), "--overwrite"]


def partial_siblings(destination: Path) -> list[Path]:
    return sorted(destination.parent.glob(f".{destination.name}.*.partial"))


def kill_after(command: list[str], delay_s: float) -> int:
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return child.wait(timeout=delay_s)
    except subprocess.TimeoutExpired:
        child.send_signal(signal.SIGKILL)
        child.wait()
        return -signal.SIGKILL


def destination_state(destination: Path, fingerprint: str) -> str:
    """'absent' or 'complete' (valid, with the expected fingerprint); anything else fails the test."""
    if not destination.exists():
        return "absent"
    assert validate(destination) == [], f"{destination} is half-written after a kill"
    with open_dataset(destination) as dataset:
        assert dataset.fingerprint == fingerprint
    return "complete"


@pytest.mark.slow
def test_convert_killed_at_ten_random_moments_never_leaves_a_half_written_destination(
    capture: Path, reference: tuple[str, float], tmp_path: Path
) -> None:
    fingerprint, run_s = reference
    destination = tmp_path / "out.h5"
    moments = random.Random(KILL_SEED)
    killed_while_writing = 0
    states: list[tuple[bool, int, str]] = []
    for kill in range(KILLS):
        had_previous = kill % 2 == 1  # odd kills overwrite the previous complete file, even ones start from nothing
        if not had_previous:
            destination.unlink(missing_ok=True)
        status = kill_after(convert_command(capture, destination), moments.uniform(0.3 * run_s, run_s))
        # absent, or complete and valid with the reference fingerprint (the previous file, or the new one when
        # the kill landed after the final rename): destination_state fails the test on anything else
        states.append((had_previous, status, destination_state(destination, fingerprint)))
        killed_while_writing += bool(partial_siblings(destination))
        # the rerun removes what the killed run left and succeeds
        result = convert([capture], destination, overwrite=True)
        assert result.fingerprint == fingerprint
        assert partial_siblings(destination) == []
    assert killed_while_writing >= 1, "no kill landed while the dataset was being written"
    assert any(not previous and status != 0 and state == "absent" for previous, status, state in states), states


def test_a_temporary_file_of_a_dead_writer_is_removed_by_the_next_write(tmp_path: Path) -> None:
    destination = tmp_path / "data.h5"
    finished = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(finished.stdout)
    stale = tmp_path / f".data.h5.{dead_pid}.0badc0de.partial"
    stale.write_bytes(b"half a dataset")
    live = tmp_path / f".data.h5.{os.getppid()}.0123abcd.partial"  # a writer that is still running
    live.write_bytes(b"being written")

    write_dataset(destination)

    assert not stale.exists() and live.exists()
    assert validate(destination) == []


# -- full disk -----------------------------------------------------------------------------------


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def assert_refused_cleanly(finished: subprocess.CompletedProcess[str], destination: Path, before: str) -> None:
    assert finished.returncode == 1, finished.stderr
    lines = finished.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {destination}: "), finished.stderr
    assert "temporary file was removed" in lines[0]
    assert sha256(destination) == before
    assert partial_siblings(destination) == []


@pytest.fixture
def previous_dataset(tmp_path: Path) -> Path:
    path = tmp_path / "previous.h5"
    write_dataset(path)
    return path


@pytest.fixture
def small_device(tmp_path: Path, previous_dataset: Path) -> Iterator[Path]:
    """A tmpfs with room for the previous dataset and 128 KiB more (root with CAP_SYS_ADMIN only)."""
    mount_point = tmp_path / "small-device"
    mount_point.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8); the RLIMIT_FSIZE test covers a full device")
    size_k = previous_dataset.stat().st_size // 1024 + 128
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_k}k", "tmpfs", str(mount_point)], check=False)
    if mounted.returncode != 0:
        pytest.skip("this container may not mount a tmpfs (no CAP_SYS_ADMIN); the RLIMIT_FSIZE test covers it")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


def test_a_full_device_leaves_the_previous_dataset_and_no_temporary_file(
    capture: Path, small_device: Path, previous_dataset: Path
) -> None:
    destination = small_device / "out.h5"
    shutil.copyfile(previous_dataset, destination)
    before = sha256(destination)

    finished = subprocess.run(convert_command(capture, destination), capture_output=True, text=True, check=False)

    assert_refused_cleanly(finished, destination, before)
    assert "the device is full" in finished.stderr


def limit_file_size(limit_bytes: int) -> Callable[[], None]:
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


def test_a_file_size_limit_is_refused_like_a_full_device(capture: Path, previous_dataset: Path) -> None:
    destination = previous_dataset
    before = sha256(destination)

    finished = subprocess.run(
        convert_command(capture, destination),
        capture_output=True,
        text=True,
        check=False,
        preexec_fn=limit_file_size(256 * 1024),
    )

    assert_refused_cleanly(finished, destination, before)
    assert "a file-size limit was reached" in finished.stderr


@pytest.mark.parametrize(
    ("number", "reason"),
    [(errno.ENOSPC, "the device is full"), (errno.EDQUOT, "the disk quota is exceeded"), (errno.EIO, "writing failed")],
)
def test_a_refused_write_raises_storage_error_naming_the_destination(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, number: int, reason: str
) -> None:
    destination = tmp_path / "data.h5"
    write_dataset(destination)
    before = sha256(destination)
    real_write = guarded_file_module.GuardedFile._write_through

    def refuse_after_header(self: guarded_file_module.GuardedFile, block: memoryview) -> None:
        if self._position > 4096:
            raise OSError(number, os.strerror(number))
        real_write(self, block)

    monkeypatch.setattr(guarded_file_module.GuardedFile, "_write_through", refuse_after_header)

    with pytest.raises(StorageError, match=rf"^{destination}: {reason} \("):
        write_dataset(destination, frames_per_session=(40, 40), overwrite=True)

    assert sha256(destination) == before
    assert partial_siblings(destination) == []


# -- leaderboard submit ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    return make_scene(tmp_path_factory.mktemp("board"))


def submit_command(scene: Scene, submission: Path, method: str, store: Path) -> list[str]:
    return [
        *[sys.executable, "-m", "softprop_data.cli", "leaderboard", "submit", str(scene.dataset)],
        *["--split", str(scene.split), "--submission", str(submission), "--method", method, "--store", str(store)],
    ]


def stored_rows(store: Path) -> list[tuple[str, str, str]]:
    """(method, submission sha256, results) of every row, after checking the whole store is consistent."""
    with contextlib.closing(sqlite3.connect(store)) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        return connection.execute("SELECT method, submission_sha256, results_json FROM entries ORDER BY id").fetchall()


def assert_every_row_whole(rows: list[tuple[str, str, str]]) -> None:
    for method, sha, results in rows:
        assert method and len(sha) == 64
        assert "hausdorff_mm" in json.loads(results), f"entry {method} is half-stored"


@pytest.mark.slow
def test_leaderboard_submit_killed_mid_run_leaves_a_consistent_store(scene: Scene, tmp_path: Path) -> None:
    store = tmp_path / "lb.sqlite"
    first = write_submission(scene, tmp_path / "first.h5", 0.25, method="first")
    started = time.perf_counter()
    finished = subprocess.run(submit_command(scene, first, "first", store), capture_output=True, text=True)
    run_s = time.perf_counter() - started
    assert finished.returncode == 0, finished.stderr
    moments = random.Random(KILL_SEED + 1)
    for kill in range(SUBMIT_KILLS):
        submission = write_submission(scene, tmp_path / f"p{kill}.h5", 0.5 + kill, method=f"m{kill}")
        kill_after(submit_command(scene, submission, f"m{kill}", store), moments.uniform(0.3 * run_s, run_s))
        rows = stored_rows(store)
        assert_every_row_whole(rows)
        assert [method for method, _, _ in rows][: kill + 1] == ["first", *(f"m{index}" for index in range(kill))]
        # the rerun stores the submission, or finds it already stored by the killed run
        submit(scene.dataset, scene.split, submission, method=f"m{kill}", store=store)
    rows = stored_rows(store)
    assert_every_row_whole(rows)
    assert [method for method, _, _ in rows] == ["first", *(f"m{index}" for index in range(SUBMIT_KILLS))]


def test_every_atomic_writer_turns_a_full_device_into_a_storage_error(tmp_path: Path) -> None:
    destination = tmp_path / "split.json"
    destination.write_text("previous")

    full = pytest.raises(StorageError, match=rf"^{destination}: the device is full")
    with full, atomic_destination(destination) as temporary:
        temporary.write_text("half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    assert destination.read_text() == "previous"
    assert partial_siblings(destination) == []
