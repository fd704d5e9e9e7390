"""The checks of a split manifest's JSON document before it becomes a ``SplitManifest``.

A manifest is untrusted input: every field has a type and a range (docs/splits.md, "Reading a
manifest"), and a field outside it is refused in one line naming the file and the field. Methods
come from the known set, part and session names match ``records.dataset.NAME_PATTERN`` (so no name
is a path), and frame uids are ``<session>/<index>`` as the writer makes them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

from softprop_data.records.dataset import NAME_PATTERN
from softprop_data.splits.errors import SplitError
from softprop_data.splits.methods import METHODS

__all__ = ["FRAME_UID_PATTERN", "MANIFEST_LIMIT_BYTES", "MAX_FOLDS", "MAX_SEED", "SHAPE_DISTANCES", "check_document"]

MANIFEST_LIMIT_BYTES = 256 * 1024 * 1024
"""256 MiB: about eight million frame uids; a manifest larger than that is refused before it is read."""
MAX_SEED = 2**63 - 1
MAX_FOLDS = 1_000_000
MAX_TEXT = 1000  # characters of a name or a verdict
FRAME_UID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}/[0-9]{6,12}")
_HEX64 = re.compile(r"[0-9a-f]{64}")
_LEAKAGE_FIELDS = {
    "gap_to_train_ms_median",
    "gap_to_train_ms_min",
    "test_frames_without_train_in_session",
    "consecutive_distance",
    "near_duplicate_fraction",
    "verdict",
}
_SHAPE_FIELDS = {"shape_near_duplicate_fraction", "shape_threshold_mm", "shape_distance"}  # manifest 1.1
SHAPE_DISTANCES = ("truth_rms", "cloud_chamfer")


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def _refuse(where: str, field: str, problem: str) -> SplitError:
    return SplitError(f"{where}: {field} {problem}; make the manifest again with softprop-data split")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value: Any, where: str, field: str, low: int, high: int) -> None:
    if not _is_int(value) or not low <= value <= high:
        raise _refuse(where, field, f"is {_shown(value)}, not an integer in {low}..{high}")


def _number(value: Any, where: str, field: str, accept: Callable[[float], bool], wanted: str) -> None:
    if not _is_number(value) or not accept(float(value)):
        raise _refuse(where, field, f"is {_shown(value)}, not {wanted}")


def _text(value: Any, where: str, field: str, *, pattern: re.Pattern[str] | None = None) -> None:
    if not isinstance(value, str) or not 0 < len(value) <= MAX_TEXT:
        raise _refuse(where, field, f"is {_shown(value)}, not a string of 1 to {MAX_TEXT} characters")
    if pattern is not None and not pattern.fullmatch(value):
        raise _refuse(where, field, f"is {_shown(value)}, which does not match {pattern.pattern}")


def _names(value: Any, where: str, field: str, pattern: re.Pattern[str]) -> None:
    if not isinstance(value, list):
        raise _refuse(where, field, f"is {type(value).__name__}, not a list of strings")
    for item in value:
        if not isinstance(item, str) or not pattern.fullmatch(item):
            raise _refuse(where, field, f"holds {_shown(item)}, which does not match {pattern.pattern}")


def _check_parameters(parameters: Any, where: str) -> None:
    """The method's options as written: each known one in its range (others are kept, never used)."""
    if not isinstance(parameters, dict):
        raise _refuse(where, "parameters", f"is {_shown(parameters)}, not an object")
    field = "parameters.{}".format
    if "ratio" in parameters:
        ratio = parameters["ratio"]
        if not isinstance(ratio, list) or len(ratio) != 2 or not all(_is_number(x) and x > 0 for x in ratio):
            raise _refuse(where, field("ratio"), f"is {_shown(ratio)}, not two positive numbers [train, test]")
    if "val_ratio" in parameters:
        _number(parameters["val_ratio"], where, field("val_ratio"), lambda x: 0 <= x < 1, "a number in [0, 1)")
    for sessions in ("test_sessions", "val_sessions", "dropped_sessions"):
        if sessions in parameters:
            _names(parameters[sessions], where, field(sessions), NAME_PATTERN)
    if "fold" in parameters:
        _integer(parameters["fold"], where, field("fold"), 0, MAX_FOLDS)
    if "folds" in parameters:
        _integer(parameters["folds"], where, field("folds"), 2, MAX_FOLDS)
    if "by" in parameters:
        _text(parameters["by"], where, field("by"))
    if "block_s" in parameters:
        _number(parameters["block_s"], where, field("block_s"), lambda x: x > 0, "a positive number of seconds")
    if "gap_ms" in parameters:
        _number(parameters["gap_ms"], where, field("gap_ms"), lambda x: x >= 0, "a number of ms >= 0")


def _check_parts(parts: Any, where: str) -> None:
    if not isinstance(parts, dict) or not parts:
        raise _refuse(where, "parts", f"is {_shown(parts)}, not an object of parts")
    for name, part in parts.items():
        if not NAME_PATTERN.fullmatch(name):
            raise _refuse(where, "parts", f"names a part {_shown(name)}, which does not match {NAME_PATTERN.pattern}")
        if not isinstance(part, dict) or set(part) != {"frame_uids", "sessions"}:
            raise _refuse(where, f"parts.{name}", "is not an object of frame_uids and sessions")
        _names(part["frame_uids"], where, f"parts.{name}.frame_uids", FRAME_UID_PATTERN)
        _names(part["sessions"], where, f"parts.{name}.sessions", NAME_PATTERN)


def _check_counts(counts: Any, where: str) -> None:
    if not isinstance(counts, dict):
        raise _refuse(where, "counts", f"is {_shown(counts)}, not an object of frame counts")
    for name, count in counts.items():
        _integer(count, where, f"counts.{name}", 0, 10**12)


def _check_leakage(leakage: Any, where: str) -> None:
    if leakage is None:
        return
    if not isinstance(leakage, dict) or set(leakage) not in (_LEAKAGE_FIELDS, _LEAKAGE_FIELDS | _SHAPE_FIELDS):
        raise _refuse(
            where,
            "leakage",
            f"is not null or an object of exactly {sorted(_LEAKAGE_FIELDS)} "
            f"(and, version 1.1, {sorted(_SHAPE_FIELDS)})",
        )
    for name in ("gap_to_train_ms_median", "gap_to_train_ms_min"):
        if leakage[name] is not None:
            _number(leakage[name], where, f"leakage.{name}", lambda x: x >= 0, "null or a number of ms >= 0")
    lonely = "test_frames_without_train_in_session"
    _integer(leakage[lonely], where, f"leakage.{lonely}", 0, 10**12)
    _number(leakage["consecutive_distance"], where, "leakage.consecutive_distance", lambda x: x >= 0, "a number >= 0")
    fraction = leakage["near_duplicate_fraction"]
    _number(fraction, where, "leakage.near_duplicate_fraction", lambda x: 0 <= x <= 1, "a number in [0, 1]")
    _text(leakage["verdict"], where, "leakage.verdict")
    if "shape_distance" in leakage:
        _check_shape(leakage, where)


def _check_shape(leakage: dict[str, Any], where: str) -> None:
    """The shape-space figure of manifest 1.1: a fraction, a threshold in mm and which distance gave them."""
    fraction = leakage["shape_near_duplicate_fraction"]
    _number(fraction, where, "leakage.shape_near_duplicate_fraction", lambda x: 0 <= x <= 1, "a number in [0, 1]")
    threshold = leakage["shape_threshold_mm"]
    _number(threshold, where, "leakage.shape_threshold_mm", lambda x: x >= 0, "a number of mm >= 0")
    if leakage["shape_distance"] not in SHAPE_DISTANCES:
        raise _refuse(
            where,
            "leakage.shape_distance",
            f"is {_shown(leakage['shape_distance'])}, not one of {', '.join(SHAPE_DISTANCES)}",
        )


def check_document(document: dict[str, Any], where: str) -> None:
    """Refuse a manifest document with a field of the wrong type or out of its range (format and version aside)."""
    for field in ("name", "method", "parameters", "seed", "dataset_name", "dataset_fingerprint", "parts"):
        if field not in document:
            raise _refuse(where, field, "is missing")
    _text(document["name"], where, "name")
    if document["method"] not in METHODS:
        raise _refuse(where, "method", f"is {_shown(document['method'])}, not one of {', '.join(METHODS)}")
    _check_parameters(document["parameters"], where)
    _integer(document["seed"], where, "seed", 0, MAX_SEED)
    if not isinstance(document["dataset_name"], str) or len(document["dataset_name"]) > MAX_TEXT:
        raise _refuse(where, "dataset_name", f"is {_shown(document['dataset_name'])}, not a string")
    _text(document["dataset_fingerprint"], where, "dataset_fingerprint", pattern=_HEX64)
    _check_parts(document["parts"], where)
    _check_counts(document.get("counts", {}), where)
    _check_leakage(document.get("leakage"), where)
    if "training_identity" in document:  # manifest 1.2
        _text(document["training_identity"], where, "training_identity", pattern=_HEX64)
