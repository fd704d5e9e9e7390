"""The split manifest (``schemas/split-1.2.json``): its records, reading and writing, and the checks against data.

The manifest records the method and parameters, the dataset fingerprint, each part's sorted frame
uids and sessions, counts and the leakage report. Its own sha256 (of the file's bytes) is what
submissions and results cite. A manifest is version 1.1.0 only when its leakage report carries the
shape-space figure (``shape_near_duplicate_fraction``, ``shape_threshold_mm``, ``shape_distance``);
without it the document is exactly a 1.0.0 manifest, byte for byte (``split --preset X-v1``). It is
version 1.2.0 when it records its ``training_identity`` (``split --preset X-v3 --board B``): the
sha256 of what a model may learn from, the dataset fingerprint and the train and val uids
(``training_identity``), equal for every manifest with the same training part, so that one trained
model is scored on both boards of a v3 preset.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from softprop_data._atomic import atomic_destination
from softprop_data.format.public import PUBLIC_OF_ATTRIBUTE
from softprop_data.format.reader import SoftPropDataset
from softprop_data.splits.errors import SplitError
from softprop_data.splits.manifest_checks import MANIFEST_LIMIT_BYTES, check_document
from softprop_data.textio import dumps_strict, parse_json_text, read_text

__all__ = [
    "PART_ORDER",
    "SHAPE_FIELDS",
    "SPLIT_FORMAT",
    "SPLIT_VERSION",
    "SPLIT_VERSION_IDENTITY",
    "SPLIT_VERSION_SHAPE",
    "TRAINING_IDENTITY_HEADER",
    "LeakageReport",
    "SplitManifest",
    "SplitPart",
    "check_manifest",
    "cited_fingerprint",
    "manifest_sha256",
    "read_manifest",
    "training_identity",
    "with_training_identity",
    "write_manifest",
]

SPLIT_FORMAT = "softprop-split"
SPLIT_VERSION = "1.0.0"
SPLIT_VERSION_SHAPE = "1.1.0"  # a leakage report with the shape-space figure
SPLIT_VERSION_IDENTITY = "1.2.0"  # the manifest records its training identity
TRAINING_IDENTITY_HEADER = "softprop-training-identity/1"
TRAINING_PARTS = ("train", "val")  # what a model may learn from (val: model selection)
SHAPE_FIELDS = ("shape_near_duplicate_fraction", "shape_threshold_mm", "shape_distance")
PART_ORDER = ("train", "val", "test", "dropped")


@dataclass(frozen=True)
class SplitPart:
    name: str  # train, val, test or dropped
    frame_uids: tuple[str, ...]
    sessions: tuple[str, ...]


@dataclass(frozen=True)
class LeakageReport:
    """How close test frames are to training frames: in time, and in a cheap image space."""

    gap_to_train_ms_median: float | None  # per test frame: time to the nearest training frame of its session
    gap_to_train_ms_min: float | None
    test_frames_without_train_in_session: int
    consecutive_distance: float  # median thumbnail distance between consecutive frames of a session
    near_duplicate_fraction: float  # test frames whose nearest training thumbnail is closer than that
    verdict: str
    # Shape space (manifest 1.1, optional): test frames whose nearest training frame's surface is closer than
    # shape_threshold_mm, the median distance between consecutive frames of a session, by shape_distance
    # ("truth_rms": RMS vertex distance of the truth surfaces; "cloud_chamfer": Chamfer of the ground-truth clouds).
    shape_near_duplicate_fraction: float | None = None
    shape_threshold_mm: float | None = None
    shape_distance: str | None = None

    @property
    def has_shape(self) -> bool:
        return self.shape_near_duplicate_fraction is not None

    def to_dict(self) -> dict[str, Any]:
        """The report as the manifest stores it: the shape fields only where measured (else a 1.0 report)."""
        document = asdict(self)
        if not self.has_shape:
            for name in SHAPE_FIELDS:
                del document[name]
        return document


@dataclass(frozen=True)
class SplitManifest:
    name: str
    method: str
    parameters: dict[str, Any]  # the method's options, as the manifest's JSON holds them
    seed: int
    dataset_name: str
    dataset_fingerprint: str
    parts: tuple[SplitPart, ...]
    leakage: LeakageReport | None = None
    format: str = SPLIT_FORMAT
    version: str = SPLIT_VERSION
    counts: dict[str, int] = field(default_factory=dict)
    training_identity: str | None = None  # manifest 1.2: training_identity(self), recorded

    def part(self, name: str) -> SplitPart:
        for part in self.parts:
            if part.name == name:
                return part
        raise SplitError(f"split {self.name!r} has no part {name!r}; it has {[p.name for p in self.parts]}")

    def to_dict(self) -> dict[str, Any]:
        document = asdict(self)
        document["counts"] = {part.name: len(part.frame_uids) for part in self.parts}
        document["parts"] = {part.pop("name"): part for part in document["parts"]}
        document["leakage"] = None if self.leakage is None else self.leakage.to_dict()
        if self.training_identity is None:  # a 1.0 or 1.1 manifest, byte for byte
            del document["training_identity"]
        return document

    @classmethod
    def from_dict(cls, document: dict[str, Any], where: str) -> SplitManifest:
        try:
            order = {name: position for position, name in enumerate(PART_ORDER)}
            parts = tuple(
                SplitPart(name, tuple(part["frame_uids"]), tuple(part["sessions"]))
                for name, part in sorted(document["parts"].items(), key=lambda item: order.get(item[0], len(order)))
            )
            leakage = document.get("leakage")
            return cls(
                name=document["name"],
                method=document["method"],
                parameters=dict(document["parameters"]),
                seed=int(document["seed"]),
                dataset_name=document["dataset_name"],
                dataset_fingerprint=document["dataset_fingerprint"],
                parts=parts,
                leakage=None if leakage is None else LeakageReport(**leakage),
                format=document["format"],
                version=document["version"],
                counts=dict(document.get("counts", {})),
                training_identity=document.get("training_identity"),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise SplitError(
                f"{where}: not a split manifest ({error!r} missing or wrong); make it with softprop-data split"
            ) from None


def training_identity(manifest: SplitManifest) -> str:
    """The sha256 of what a model trained on this split learnt from: the fingerprint and the train and val uids.

    The hashed text is UTF-8, one item a line, each line ending in ``\\n``: the header
    ``softprop-training-identity/1``, then ``dataset_fingerprint <64 hex>``, then for ``train`` and then
    ``val`` the line ``<part> <count>`` followed by the part's uids sorted (by code point: uids are
    ASCII), one a line; a split without a val part gives ``val 0``. Test and dropped parts, the name,
    the method and the leakage report do not enter it.
    """
    lines = [TRAINING_IDENTITY_HEADER, f"dataset_fingerprint {manifest.dataset_fingerprint}"]
    names = {part.name for part in manifest.parts}
    for name in TRAINING_PARTS:
        uids = sorted(manifest.part(name).frame_uids) if name in names else []
        lines += [f"{name} {len(uids)}", *uids]
    return hashlib.sha256(("\n".join(lines) + "\n").encode("utf-8")).hexdigest()


def with_training_identity(manifest: SplitManifest) -> SplitManifest:
    """The manifest recording its training identity (version 1.2.0)."""
    return replace(manifest, training_identity=training_identity(manifest), version=SPLIT_VERSION_IDENTITY)


def write_manifest(manifest: SplitManifest, path: str | os.PathLike[str]) -> str:
    """Write the manifest as canonical JSON, atomically; return its sha256 (what results cite)."""
    text = dumps_strict(manifest.to_dict(), indent=1, sort_keys=True) + "\n"
    destination = Path(path)
    with atomic_destination(destination) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _manifest_text(path: str | os.PathLike[str]) -> str:
    """The manifest's text: a regular file of at most ``MANIFEST_LIMIT_BYTES`` (a FIFO or device is refused)."""
    return read_text(Path(path), what="split manifest", limit=MANIFEST_LIMIT_BYTES, error=SplitError)


def manifest_sha256(path: str | os.PathLike[str]) -> str:
    """The sha256 of the manifest file's bytes (what submissions and results cite)."""
    return hashlib.sha256(_manifest_text(path).encode("utf-8")).hexdigest()


def read_manifest(path: str | os.PathLike[str]) -> SplitManifest:
    """Read and check a manifest on its own: size, format, version, each field's range, and parts that never overlap."""
    where = str(path)
    document = parse_json_text(_manifest_text(path), source=where, what="split manifest", error=SplitError)
    if not isinstance(document, dict) or document.get("format") != SPLIT_FORMAT:
        raise SplitError(f"{where}: not a {SPLIT_FORMAT} manifest; make one with softprop-data split")
    if str(document.get("version", "")).split(".")[0] != SPLIT_VERSION.split(".")[0]:
        raise SplitError(
            f"{where}: split format version {document.get('version')} is not {SPLIT_VERSION}; upgrade softprop-data"
        )
    check_document(document, where)
    manifest = SplitManifest.from_dict(document, where)
    seen: dict[str, str] = {}
    for part in manifest.parts:
        for uid in part.frame_uids:
            if uid in seen:
                raise SplitError(f"{where}: frame {uid} is in both {seen[uid]} and {part.name}; parts must not overlap")
            seen[uid] = part.name
    if manifest.training_identity is not None and manifest.training_identity != training_identity(manifest):
        raise SplitError(
            f"{where}: training_identity {manifest.training_identity[:12]}… is not that of its train and val parts "
            f"({training_identity(manifest)[:12]}…); the manifest was edited, so make it again with softprop-data split"
        )
    return manifest


def cited_fingerprint(dataset: SoftPropDataset) -> str:
    """The fingerprint splits and submissions cite: a public file's full dataset's, else the file's own.

    A public file (``export-public``: test frames without clouds) records the full dataset's
    fingerprint in its ``full_fingerprint`` root attribute, so the published split fits both files.
    """
    full = dataset.attrs.get(PUBLIC_OF_ATTRIBUTE)
    return str(full) if full else dataset.fingerprint


def check_manifest(manifest: SplitManifest, dataset: SoftPropDataset, manifest_path: str = "split manifest") -> None:
    """Refuse a manifest made for other data, or one whose parts miss or invent frames."""
    if manifest.dataset_fingerprint not in (dataset.fingerprint, cited_fingerprint(dataset)):
        raise SplitError(
            f"{manifest_path}: made for dataset fingerprint {manifest.dataset_fingerprint[:12]}…, but {dataset.path} "
            f"has {dataset.fingerprint[:12]}…: the dataset file changed; split it again or restore the original"
        )
    listed = {uid for part in manifest.parts for uid in part.frame_uids}
    frames = set(dataset.frame_uids())
    unknown, missing = sorted(listed - frames), sorted(frames - listed)
    if unknown:
        raise SplitError(
            f"{manifest_path}: frame {unknown[0]} is not in {dataset.path} ({len(unknown)} such); "
            "the manifest was edited"
        )
    if missing:
        raise SplitError(
            f"{manifest_path}: frame {missing[0]} of {dataset.path} is in no part ({len(missing)} such); "
            "the manifest was edited"
        )
