"""``export-public``: a dataset without the test clouds (``public.h5``) and those clouds apart (``labels.h5``).

``public.h5`` is a valid softprop file: every frame keeps its images and pose, the frames of the
hidden part and of every held-out part (``test`` and ``dropped``, ``HELD_OUT_PARTS``: a v3 board's
``dropped`` part is the other board's test part) lose their clouds (points, colours, visibility
masks and pixel classes) and, where the dataset has truth (format 1.1), their truth
(``truth/present`` false, zero vertices); the other frames keep their truth, which a model may train
on. Its root attribute ``full_fingerprint`` names the full dataset, which the split manifest and
submissions cite. ``labels.h5`` (``softprop_data.scoring.labels``) holds the hidden part's clouds,
masks, pixel classes and truth with the full fingerprint; ``score --labels`` joins the two again,
with the same results as the full file. Both files are written under temporary names and renamed
only once both are complete.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

from softprop_data._atomic import atomic_destination, refuse_existing, refuse_same_file
from softprop_data.format.public import PUBLIC_OF_ATTRIBUTE, mark_public
from softprop_data.format.reader import SoftPropDataset, open_dataset
from softprop_data.format.writer import DatasetWriter
from softprop_data.leaderboard.errors import LeaderboardError
from softprop_data.records.dataset import EncodedImage, Frame, Image, SessionInfo, SourceInfo, ViewCloud
from softprop_data.scoring.labels import LabelledFrame, LabelsHeader, write_labels
from softprop_data.splits import SplitManifest, check_manifest, manifest_sha256, read_manifest

__all__ = ["HELD_OUT_PARTS", "PublicExport", "export_public"]

PathLike = str | os.PathLike[str]
HELD_OUT_PARTS = ("test", "dropped")  # never trained on: no public file carries their clouds or truth


@dataclass(frozen=True)
class PublicExport:
    public: Path
    labels: Path
    hidden_frames: int  # frames without clouds in the public file: the hidden part's and every held-out part's
    labelled_frames: int  # the hidden part's frames, whose clouds the labels hold
    dataset_fingerprint: str
    public_fingerprint: str


def _images(dataset: SoftPropDataset, index: int) -> dict[str, Image]:
    """The stored images, JPEG and PNG bytes kept as they are (so the public file holds the same images)."""
    images: dict[str, Image] = {}
    for camera, (encoding, payload) in dataset.stored_images(index):
        if isinstance(payload, bytes):
            images[camera] = EncodedImage(payload, "jpeg" if encoding == "jpeg" else "png")
        else:
            images[camera] = payload
    return images


def _clouds(dataset: SoftPropDataset, index: int, session: str) -> dict[str, ViewCloud]:
    """The frame's clouds as stored: a visibility mask the reader derived from pixel classes is left out."""
    clouds = {}
    for view in dataset.views:
        cloud = dataset.view_cloud(view, index)
        if cloud is None:
            continue
        if cloud.pixel_class is not None and "visibility" not in dataset.cloud_members(session, view):
            cloud = replace(cloud, visibility=None)
        clouds[view] = cloud
    return clouds


def _write_session(
    writer: DatasetWriter,
    dataset: SoftPropDataset,
    session: SessionInfo,
    hidden: set[str],
    progress: Callable[[int], None] | None,
) -> None:
    with_truth = dataset.truth_source(session.id) is not None
    with writer.session(session) as output:
        for index in dataset.session_range(session.id):
            ref = dataset.frame_ref(index)
            held = ref.uid in hidden
            clouds = {} if held else _clouds(dataset, index, session.id)
            truth = None if held or not with_truth else dataset.truth(index)
            frame = Frame(ref.time_ns, _images(dataset, index), clouds, dataset.pose(index), truth=truth)
            output.append(frame, truth_held_out=with_truth and truth is None)
            if progress is not None:
                progress(1)


def _hidden_frames(dataset: SoftPropDataset, ordered: list[str]) -> Iterator[LabelledFrame]:
    for uid in ordered:
        index = dataset.index_of(uid)
        yield uid, _clouds(dataset, index, dataset.frame_ref(index).session), dataset.truth(index)


def _image_encoding(dataset: SoftPropDataset) -> str:
    encodings = {encoding for _, (encoding, _) in dataset.stored_images(0)}
    if len(encodings) != 1:
        raise LeaderboardError(f"{dataset.path}: cameras store images as {sorted(encodings)}; export needs one kind")
    return encodings.pop()


def _write_public(
    dataset: SoftPropDataset, destination: Path, hidden: set[str], progress: Callable[[int], None] | None
) -> str:
    source = SourceInfo(
        str(dataset.attrs.get("source_kind", "other")), str(dataset.attrs.get("source_sha256", "")), name=dataset.name
    )
    truth_sources = [dataset.truth_source(session) for session in dataset.sessions]
    writer = DatasetWriter(
        destination,
        body=dataset.body,
        cameras=list(dataset.cameras.values()),
        views=list(dataset.views.values()),
        normalization=dataset.normalization,
        source=source,
        image_encoding=_image_encoding(dataset),  # type: ignore[arg-type]
        truth_source=next((found for found in truth_sources if found is not None), None),
    )
    with writer:
        for session in dataset.sessions.values():
            _write_session(writer, dataset, session, hidden, progress)
    _refuse_hidden_truth(destination, hidden)
    return writer.fingerprint


def _refuse_hidden_truth(public: Path, hidden: set[str]) -> None:
    """The public file just written carries no truth for a hidden frame (checked before it is renamed into place)."""
    with open_dataset(public) as written:
        for session in written.sessions:
            block = written.truth_block(session, 0, written.session_frame_count(session))
            if block is None:
                continue
            first = written.session_range(session).start
            uids = written.frame_uids()[first : first + len(block[1])]
            leaked = [uid for uid, present in zip(uids, block[1].tolist(), strict=True) if present and uid in hidden]
            if leaked:
                raise LeaderboardError(
                    f"{public}: /sessions/{session}/truth holds the truth of hidden frame {leaked[0]}; a public file "
                    "must not carry it; please report this"
                )


def _held_out(manifest: SplitManifest, part: str) -> set[str]:
    """The uids no public file may carry clouds or truth of: ``part``'s and those of the held-out parts present."""
    names = {part} | {found.name for found in manifest.parts if found.name in HELD_OUT_PARTS}
    return {uid for name in names for uid in manifest.part(name).frame_uids}


def export_public(
    dataset_path: PathLike,
    split_path: PathLike,
    public_out: PathLike,
    labels_out: PathLike,
    *,
    part: str = "test",
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
) -> PublicExport:
    """Write ``public_out`` (no clouds in ``part``'s frames nor the held-out parts') and ``labels_out`` (``part``'s).

    Existing outputs are refused (``OutputExistsError``) unless ``overwrite``; an output that is the
    dataset or the split (by resolved path or inode, links included) is refused even then (``SameFileError``).
    """
    public_path, labels_path = Path(public_out), Path(labels_out)
    for path in (public_path, labels_path):
        refuse_same_file(path, [Path(dataset_path), Path(split_path)], inside=False)
    if public_path.resolve() == labels_path.resolve():
        raise LeaderboardError(f"{public_path}, {labels_path}: give two different paths for the public file and labels")
    for path in (public_path, labels_path):
        refuse_existing(path, overwrite)
    manifest = read_manifest(split_path)
    with open_dataset(dataset_path) as dataset:
        check_manifest(manifest, dataset, str(split_path))
        if PUBLIC_OF_ATTRIBUTE in dataset.file.attrs:
            raise LeaderboardError(f"{dataset.path}: already a public file; export from the full dataset")
        labelled = set(manifest.part(part).frame_uids)
        hidden = _held_out(manifest, part)
        with atomic_destination(public_path) as public_temporary, atomic_destination(labels_path) as labels_temporary:
            public_fingerprint = _write_public(dataset, public_temporary, hidden, progress)
            mark_public(
                public_temporary,
                full_fingerprint=dataset.fingerprint,
                hidden_part=part,
                hidden_split_sha256=manifest_sha256(split_path),
            )
            header = LabelsHeader(
                dataset.name, dataset.fingerprint, public_fingerprint, manifest.name, manifest_sha256(split_path), part
            )
            ordered = [uid for uid in dataset.frame_uids() if uid in labelled]
            rest = dataset.body.rest_shape
            write_labels(
                labels_temporary,
                header,
                dataset.views,
                _hidden_frames(dataset, ordered),
                truth_vertices=len(rest) if dataset.has_truth and rest is not None else None,
            )
        return PublicExport(
            public_path, labels_path, len(hidden), len(labelled), dataset.fingerprint, public_fingerprint
        )
