"""Assignment of frames to parts, one function per method.

Assignment is stable: each unit (frame, session or block) draws u = sha256(salt, unit id) in
[0, 1), so adding a session later leaves every frame already assigned where it was.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from softprop_data.format.reader import SoftPropDataset
from softprop_data.splits.errors import SplitError

__all__ = ["METHODS", "Frames", "Method", "SplitOptions", "assign", "read_frames"]

METHODS = ("random", "session", "stratified", "temporal", "kfold")
Method = Literal["random", "session", "stratified", "temporal", "kfold"]
_USED = {  # the options each method reads: the manifest's parameters
    "random": ("ratio", "val_ratio"),
    "stratified": ("ratio", "val_ratio", "by"),
    "temporal": ("ratio", "val_ratio", "block_s", "gap_ms"),
    "session": ("test_sessions", "fold"),
    "kfold": ("folds", "fold", "block_s", "gap_ms"),
}


@dataclass(frozen=True)
class SplitOptions:
    """Every method's options; each method reads only its own (``parameters``)."""

    ratio: tuple[float, ...] = (5.0, 1.0)  # train:test
    val_ratio: float = 0.0  # share of all frames for a validation part
    test_sessions: tuple[str, ...] = ()  # session: these sessions are the test part
    fold: int = 0  # session/kfold: the test fold
    folds: int = 5  # kfold
    by: str = "deformation"  # stratified: the session attribute
    block_s: float = 5.0  # temporal/kfold: block length
    gap_ms: float = 0.0  # temporal/kfold: frames this close to another part are dropped
    val_sessions: tuple[str, ...] = ()  # session: these sessions are the val part (recorded only when given)
    dropped_sessions: tuple[str, ...] = ()  # session: these sessions go to dropped (recorded only when given)

    def parameters(self, method: str) -> dict[str, Any]:
        """The options ``method`` reads, as the manifest records them (lists for sequences)."""
        document: dict[str, Any] = {
            "ratio": [float(value) for value in self.ratio],
            "val_ratio": float(self.val_ratio),
            "test_sessions": list(self.test_sessions),
            "fold": int(self.fold),
            "folds": int(self.folds),
            "by": self.by,
            "block_s": float(self.block_s),
            "gap_ms": float(self.gap_ms),
        }
        chosen = {key: value for key, value in document.items() if key in _USED[method]}
        if method == "session" and self.val_sessions:  # left out when empty: a 1.0 manifest stays byte for byte
            chosen["val_sessions"] = list(self.val_sessions)
        if method == "session" and self.dropped_sessions:  # a v3 board: the other board's test sessions
            chosen["dropped_sessions"] = list(self.dropped_sessions)
        return chosen


@dataclass(frozen=True)
class Frames:
    """Every frame of a dataset in file order: uid, session and time."""

    uids: list[str]
    sessions: list[str]
    times_ns: npt.NDArray[np.int64]


def read_frames(dataset: SoftPropDataset) -> Frames:
    uids, sessions, times = [], [], []
    for session in dataset.sessions:
        file = dataset.file
        uids += [str(uid) for uid in file[f"sessions/{session}/frame_uid"].asstr()[()]]
        times.append(np.asarray(file[f"sessions/{session}/time_ns"][()], dtype=np.int64))
        sessions += [session] * len(times[-1])
    _refuse_duplicates(dataset, uids, sessions)
    return Frames(uids, sessions, np.concatenate(times))


def _refuse_duplicates(dataset: SoftPropDataset, uids: list[str], sessions: list[str]) -> None:
    """A frame uid stored twice would land in two parts (or one twice): the manifest could never be read back."""
    first: dict[str, int] = {}
    for index, uid in enumerate(uids):
        if uid in first:
            raise SplitError(
                f"{dataset.path}: frame uid {uid} is stored twice (sessions {sessions[first[uid]]} and "
                f"{sessions[index]}); the file is damaged, so run softprop-data validate {dataset.path}"
            )
        first[uid] = index


def _unit(salt: str, key: str) -> float:
    """A stable draw in [0, 1) for one unit: the same salt and key always give the same number."""
    digest = hashlib.sha256(f"{salt}\0{key}".encode()).digest()
    return int.from_bytes(digest[:8], "little") / 2**64


def _fractions(ratio: Sequence[float], val_ratio: float, where: str) -> tuple[float, float]:
    """(test fraction, validation fraction) from train:test and the validation share of the whole."""
    if len(ratio) != 2 or min(ratio) <= 0:
        raise SplitError(f"{where}: ratio {list(ratio)} must be two positive numbers train:test, e.g. 5:1")
    if not 0 <= val_ratio < 1:
        raise SplitError(f"{where}: val ratio {val_ratio} must be in [0, 1)")
    test = ratio[1] / (ratio[0] + ratio[1])
    if test + val_ratio >= 1:
        raise SplitError(f"{where}: test {test:.2f} plus val {val_ratio:.2f} leave no training frames; lower them")
    return test, val_ratio


def _by_draw(draws: Iterable[float], test: float, val: float) -> list[str]:
    return ["test" if u < test else "val" if u < test + val else "train" for u in draws]


def _random(frames: Frames, salt: str, test: float, val: float) -> list[str]:
    return _by_draw((_unit(salt, uid) for uid in frames.uids), test, val)


def _stratified(frames: Frames, salt: str, test: float, val: float, strata: dict[str, str]) -> list[str]:
    """Within each stratum, frames ranked by their draw: the first share to test, the next to val."""
    labels = ["train"] * len(frames.uids)
    groups: dict[str, list[int]] = {}
    for index, session in enumerate(frames.sessions):
        groups.setdefault(strata[session], []).append(index)
    for indices in groups.values():
        ranked = sorted(indices, key=lambda index: _unit(salt, frames.uids[index]))
        n_test, n_val = round(test * len(ranked)), round(val * len(ranked))
        for position, index in enumerate(ranked):
            labels[index] = "test" if position < n_test else "val" if position < n_test + n_val else "train"
    return labels


def _blocks(frames: Frames, block_s: float) -> list[str]:
    """Each frame's block id: its session and the index of its block_s-long stretch of time."""
    starts: dict[str, int] = {}
    for session, time in zip(frames.sessions, frames.times_ns.tolist(), strict=True):
        starts.setdefault(session, time)
    return [
        f"{session}#{int((time - starts[session]) // (block_s * 1e9))}"
        for session, time in zip(frames.sessions, frames.times_ns.tolist(), strict=True)
    ]


def _guard(frames: Frames, labels: list[str], gap_ms: float) -> list[str]:
    """Drop frames within gap_ms of a frame of another part in the same session."""
    if gap_ms <= 0:
        return labels
    guarded = list(labels)
    gap_ns = gap_ms * 1e6
    for session in dict.fromkeys(frames.sessions):
        indices = [i for i, s in enumerate(frames.sessions) if s == session]
        times = frames.times_ns[indices]
        for position, index in enumerate(indices):
            near = np.flatnonzero(np.abs(times - times[position]) <= gap_ns)
            if any(labels[indices[other]] != labels[index] for other in near):
                guarded[index] = "dropped"
    return guarded


def _folds(units: list[str], salt: str, folds: int) -> dict[str, int]:
    """Units dealt into folds in the order of their draws, so every fold gets its share."""
    ranked = sorted(dict.fromkeys(units), key=lambda unit: _unit(salt, unit))
    return {unit: position % folds for position, unit in enumerate(ranked)}


def _session_attribute(dataset: SoftPropDataset, attribute: str) -> dict[str, str]:
    values = {}
    for session_id, info in dataset.sessions.items():
        if attribute in ("deformation", "operator", "date", "notes"):
            values[session_id] = str(getattr(info, attribute))
        elif attribute == "body":
            values[session_id] = dataset.body.name
        elif attribute in info.metadata:
            values[session_id] = json.dumps(info.metadata[attribute], sort_keys=True)
        else:
            raise SplitError(
                f"{dataset.path}: session {session_id} has no attribute {attribute!r}; use deformation, operator, "
                f"date, body or a metadata key ({', '.join(sorted(info.metadata)) or 'none'})"
            )
    return values


def _session(dataset: SoftPropDataset, frames: Frames, salt: str, options: SplitOptions) -> list[str]:
    names = list(dataset.sessions)
    named = {"test": options.test_sessions, "val": options.val_sessions, "dropped": options.dropped_sessions}
    unknown = sorted({session for sessions in named.values() for session in sessions} - set(names))
    if unknown:
        raise SplitError(f"{dataset.path}: no sessions {unknown}; the dataset has {names}")
    for first, second in (("test", "val"), ("test", "dropped"), ("val", "dropped")):
        both = sorted(set(named[first]) & set(named[second]))
        if both:
            raise SplitError(
                f"{dataset.path}: session {both[0]} is named for both {first} and {second}; name it for one"
            )
    dropped_sessions, val_sessions = set(options.dropped_sessions), set(options.val_sessions)
    if options.test_sessions:
        test_sessions = set(options.test_sessions)
    else:
        fold = _folds(names, salt, len(names))
        test_sessions = {name for name, number in fold.items() if number == options.fold % len(names)}
        test_sessions -= val_sessions | dropped_sessions
    return [
        "test"
        if session in test_sessions
        else "val"
        if session in val_sessions
        else "dropped"
        if session in dropped_sessions
        else "train"
        for session in frames.sessions
    ]


def _kfold(dataset: SoftPropDataset, frames: Frames, salt: str, options: SplitOptions) -> list[str]:
    count = options.folds
    if count < 2:
        raise SplitError(f"{dataset.path}: kfold needs at least 2 folds, not {count}")
    units = frames.sessions if len(dataset.sessions) >= count else _blocks(frames, options.block_s)
    fold = _folds(units, salt, count)
    if not 0 <= options.fold < count:
        raise SplitError(f"{dataset.path}: fold {options.fold} is not one of 0..{count - 1}")
    return _guard(frames, ["test" if fold[unit] == options.fold else "train" for unit in units], options.gap_ms)


def assign(dataset: SoftPropDataset, frames: Frames, method: str, salt: str, options: SplitOptions) -> list[str]:
    """Each frame's part (train, val, test or dropped), in the order of ``frames``."""
    where = str(dataset.path)
    if method == "random":
        return _random(frames, salt, *_fractions(options.ratio, options.val_ratio, where))
    if method == "stratified":
        strata = _session_attribute(dataset, options.by)
        return _stratified(frames, salt, *_fractions(options.ratio, options.val_ratio, where), strata)
    if method == "temporal":
        test, val = _fractions(options.ratio, options.val_ratio, where)
        blocks = _blocks(frames, options.block_s)
        draws = {block: _unit(salt, block) for block in dict.fromkeys(blocks)}
        return _guard(frames, _by_draw((draws[block] for block in blocks), test, val), options.gap_ms)
    if method == "session":
        return _session(dataset, frames, salt, options)
    if method == "kfold":
        return _kfold(dataset, frames, salt, options)
    raise SplitError(f"{where}: unknown split method {method!r}; use one of {', '.join(METHODS)}")
