"""Sessions rendered in worker processes, frames written by the parent in session order: the same bytes.

Each session draws from its own random streams (programme, rendering noise), so a session rendered in
another process is, frame for frame, the one rendered in this process. Workers are spawned (no
inherited threads or open files), each with one OpenMP thread: the ray casts and k-d tree queries
otherwise spin a second thread on the same two cores. Where sessions do not share out evenly between
the CPUs, a few render alone in a process of their own (:func:`session_shares`), so that no CPU idles
at the end. A worker renders its sessions in turn and appends
each frame to a spool file of its own, one record at a time, which the parent reads as it grows and hands
to the dataset writer. A record is raw bytes: a length, a JSON header (each array's dtype and shape among
it), then the arrays' bytes, read back with ``numpy.frombuffer`` (no object dtype); nothing crosses a process
boundary pickled but the worker's arguments (a configuration's JSON, ints and paths).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt

from softprop_data.records.dataset import BodyPose, Frame, ViewCloud
from softprop_data.simulate.motion import frame_counts

__all__ = ["ParallelSessions", "decode_frame", "encode_frame", "session_shares", "usable_cpus"]

_LENGTH = 8
_DONE = 0
_FAILED = (1 << 64) - 1
_CLOUD_FIELDS = ("points", "colors", "visibility", "pixel_class")
_POLL_S = 0.02


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity where the platform tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def encode_frame(frame: Frame) -> bytes:
    """One frame as a spool record's payload: a JSON header and its arrays, in the header's order."""
    arrays: list[npt.NDArray[Any]] = []
    images = []
    for name, image in frame.images.items():
        images.append(name)
        arrays.append(np.asarray(image))
    clouds: dict[str, list[str]] = {}
    for view, cloud in frame.clouds.items():
        present = [field for field in _CLOUD_FIELDS if getattr(cloud, field) is not None]
        clouds[view] = present
        arrays.extend(np.asarray(getattr(cloud, field)) for field in present)
    pose = None
    if frame.pose is not None:
        error = frame.pose.reprojection_error_px
        pose = {
            "source": frame.pose.source,
            "valid": frame.pose.valid,
            "reprojection_error_px": None if math.isnan(error) else error,
            "tags_seen": list(frame.pose.tags_seen),
        }
        arrays.append(np.asarray(frame.pose.matrix))
    if frame.truth is not None:
        arrays.append(np.asarray(frame.truth))
    header = {
        "time_ns": frame.time_ns,
        "images": images,
        "clouds": clouds,
        "pose": pose,
        "truth": frame.truth is not None,
        "arrays": [[array.dtype.str, list(array.shape)] for array in arrays],
    }
    encoded = json.dumps(header).encode("utf-8")
    return b"".join([len(encoded).to_bytes(_LENGTH, "little"), encoded, *(array.tobytes() for array in arrays)])


def decode_frame(payload: bytes) -> Frame:
    """The frame :func:`encode_frame` wrote."""
    size = int.from_bytes(payload[:_LENGTH], "little")
    header = json.loads(payload[_LENGTH : _LENGTH + size].decode("utf-8"))
    data = bytearray(payload[_LENGTH + size :])  # writable arrays, as numpy.load gave
    layout = iter(header["arrays"])
    offset = 0

    def array() -> npt.NDArray[Any]:
        nonlocal offset
        dtype_name, shape = next(layout)
        dtype = np.dtype(dtype_name)
        if dtype.hasobject:
            raise ValueError(f"spool record: an array of {dtype} (objects are not read back)")
        count = math.prod(int(extent) for extent in shape)
        found: npt.NDArray[Any] = np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape)
        offset += count * dtype.itemsize
        return found

    images = {name: array() for name in header["images"]}
    clouds = {view: ViewCloud(**{field: array() for field in present}) for view, present in header["clouds"].items()}
    pose = None
    if header["pose"] is not None:
        stored = header["pose"]
        error = stored["reprojection_error_px"]
        pose = BodyPose(
            array(),
            stored["source"],
            valid=stored["valid"],
            reprojection_error_px=float("nan") if error is None else float(error),
            tags_seen=tuple(stored["tags_seen"]),
        )
    truth = array() if header["truth"] else None
    if offset != len(data):
        raise ValueError(f"spool record: {len(data) - offset} bytes after its arrays")
    return Frame(time_ns=int(header["time_ns"]), images=images, clouds=clouds, pose=pose, truth=truth)


def _append(spool: BinaryIO, payload: bytes) -> None:
    spool.write(len(payload).to_bytes(_LENGTH, "little") + payload)
    spool.flush()


def _render_sessions(config_json: str, sessions: list[int], truth: bool, folder: str) -> None:
    """A worker: render ``sessions`` of the configuration in turn, each into ``folder/sNNNN.spool``. A failure is
    written to the spool, for the parent to report in one line; Ctrl-C is the parent's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from softprop_data.simulate.render import set_raycast_threads
    from softprop_data.simulate.simulator import Simulation, SimulationConfig

    set_raycast_threads(1)

    simulation = Simulation(SimulationConfig.from_dict(json.loads(config_json)))
    for index in sessions:
        with open(Path(folder) / f"s{index:04d}.spool", "ab", buffering=0) as spool:
            try:
                for frame in simulation.frames(index, truth):
                    _append(spool, encode_frame(frame))
            except Exception as error:
                message = f"{type(error).__name__}: {error}".encode()
                spool.write(_FAILED.to_bytes(_LENGTH, "little") + len(message).to_bytes(_LENGTH, "little") + message)
                raise SystemExit(1) from None
            spool.write(_DONE.to_bytes(_LENGTH, "little"))


class _Tail:
    """Reads a spool that a worker is still appending to."""

    def __init__(self, path: Path, process: Any) -> None:
        self.path, self.process = path, process
        self._handle: BinaryIO | None = None

    def read(self, count: int) -> bytes:
        """Exactly ``count`` bytes, waiting for the worker to write them; a stopped worker is an error."""
        while True:
            if self._handle is None and self.path.exists():
                self._handle = open(self.path, "rb")  # noqa: SIM115 (closed by close())
            if self._handle is not None:
                start = self._handle.tell()
                data = self._handle.read(count)
                if len(data) == count:
                    return data
                self._handle.seek(start)
            if not self.process.is_alive() and not self._grew(count):
                raise RuntimeError(f"simulation worker {self.process.pid} stopped (exit {self.process.exitcode})")
            time.sleep(_POLL_S)

    def _grew(self, count: int) -> bool:
        position = 0 if self._handle is None else self._handle.tell()
        return self.path.exists() and self.path.stat().st_size >= position + count

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


STARTUP_FRAMES = 50.0
"""What starting a worker process costs (imports, kernels, the rig), in frames of rendering: about 3 s."""


def _makespan(loads: list[float], cpus: int) -> float:
    """When the last of processes with these amounts of work ends, the CPUs shared out evenly between the running
    ones (what the kernel's scheduler does with CPU-bound processes): they end in order of work."""
    elapsed, done = 0.0, 0.0
    for index, load in enumerate(sorted(loads)):
        elapsed += (load - done) / min(1.0, cpus / (len(loads) - index))
        done = load
    return elapsed


def session_shares(frames: list[int], workers: int) -> list[list[int]]:
    """Which sessions (``frames``: each one's frame count) each worker process renders, in turn, on ``workers``
    CPUs: round-robin over as many processes as CPUs, or, where that leaves CPUs idle at the end, one process
    more for each of a few sessions that then render alone, so that the other processes end together.

    Seven equal sessions on two CPUs: [[0], [1, 3, 5], [2, 4, 6]] (round-robin would leave one CPU idle while
    the other renders the seventh session; the lone session's process shares both CPUs with the two others
    instead, which the kernel's scheduler shares evenly). Chosen by when the last process would end
    (:func:`_makespan`, each process's work its frames plus ``STARTUP_FRAMES``); small runs stay round-robin."""
    sessions = len(frames)
    cpus = max(1, min(workers, sessions))
    order = list(range(sessions))
    candidates = [[order[worker::cpus] for worker in range(cpus)]]
    smallest = sorted(order, key=lambda index: (frames[index], index))
    for alone in range(1, min(cpus, sessions - cpus + 1)):
        for chosen in (order[:alone], sorted(smallest[:alone])):
            rest = [index for index in order if index not in chosen]
            candidates.append([[index] for index in chosen] + [rest[worker::cpus] for worker in range(cpus)])

    def cost(shares: list[list[int]]) -> tuple[float, int]:
        loads = [STARTUP_FRAMES + sum(frames[index] for index in share) for share in shares]
        return _makespan(loads, cpus), len(shares)

    return min(candidates, key=cost)


class ParallelSessions:
    """``with ParallelSessions(config, truth, workers) as sessions: for frame in sessions.frames(i): ...``.

    Sessions go to spawned processes for ``workers`` CPUs (:func:`session_shares`); :meth:`frames` must be asked
    for in session order. A worker's failure is re-raised here as a ``RuntimeError`` with its message;
    leaving the block stops every worker and removes the spools.
    """

    def __init__(self, config: Any, truth: bool, workers: int) -> None:
        self.config, self.truth = config, truth
        self.workers = max(1, min(workers, config.sessions))
        frames = list(config.session_frames) or frame_counts(config.frames, config.sessions)
        self.shares = session_shares(frames, self.workers)
        self._worker_of = {index: worker for worker, share in enumerate(self.shares) for index in share}
        self._folder: tempfile.TemporaryDirectory[str] | None = None
        self._processes: list[Any] = []

    def __enter__(self) -> ParallelSessions:
        self._folder = tempfile.TemporaryDirectory(prefix="softprop-simulate-")
        context = multiprocessing.get_context("spawn")
        config_json = json.dumps(self.config.to_dict())
        saved = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = "1"  # a spawned worker starts with this environment
        try:
            for sessions in self.shares:
                arguments = (config_json, sessions, self.truth, self._folder.name)
                process = context.Process(target=_render_sessions, args=arguments, daemon=True)
                process.start()
                self._processes.append(process)
        finally:
            if saved is None:
                del os.environ["OMP_NUM_THREADS"]
            else:
                os.environ["OMP_NUM_THREADS"] = saved
        return self

    def __exit__(self, *exc: object) -> None:
        for process in self._processes:
            if process.is_alive():
                process.terminate()
            process.join()
        if self._folder is not None:
            self._folder.cleanup()

    def spool_path(self, index: int) -> Path:
        """Where session ``index``'s worker appends its frames (removed once the session is read)."""
        if self._folder is None:
            raise RuntimeError("ParallelSessions used outside its with block")
        return Path(self._folder.name) / f"s{index:04d}.spool"

    @property
    def pids(self) -> list[int]:
        """The workers' process ids, in worker order."""
        return [int(process.pid) for process in self._processes]

    def frames(self, index: int) -> Iterator[Frame]:
        """Session ``index``'s frames, as its worker renders them."""
        from softprop_data.simulate.simulator import SimulationError

        tail = _Tail(self.spool_path(index), self._processes[self._worker_of[index]])
        try:
            while True:
                length = int.from_bytes(tail.read(_LENGTH), "little")
                if length == _DONE:
                    tail.close()
                    tail.path.unlink()  # read: a full-size session's spool holds hundreds of MB
                    return
                if length == _FAILED:
                    size = int.from_bytes(tail.read(_LENGTH), "little")
                    message = tail.read(size).decode("utf-8", "replace")
                    raise SimulationError(f"session {index + 1} failed in its worker process: {message}")
                yield decode_frame(tail.read(length))
        except RuntimeError as error:
            raise SimulationError(f"session {index + 1}: {error}; rerun with --workers 1 to see why") from None
        finally:
            tail.close()
