"""``open_dataset``: a lazy, read-only view of a softprop file.

Frames are addressed by a global index (sessions in ``/sessions@order``, frames in time order)
or by uid. Nothing but the small header is read until asked for. Files are untrusted: opening
refuses links, virtual or external data, absurd shapes and compression bombs
(``softprop_data.format.safety``), and any h5py failure on damaged data becomes a ``DatasetError``.
Opening also checks the header's values as ``validate`` does (``check_header``: finite intrinsics
with positive focal lengths, rigid camera poses and extrinsics, a positive normalisation scale), and
every cloud read is checked for NaN, so that no command scores or draws what ``validate`` rejects.
"""

from __future__ import annotations

import bisect
import functools
import os
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import h5py
import numpy as np
import numpy.typing as npt

from softprop_data.errors import DatasetError, IncompleteDatasetError, SchemaError
from softprop_data.format.checks import finite_problem, intrinsics_problem, positive_problem, rigid_problem
from softprop_data.format.fingerprint import StoredImage
from softprop_data.format.frame_blocks import PoseBlock, SessionReads, TruthBlock
from softprop_data.format.hdf5 import (
    Members,
    MissingMember,
    OutOfRange,
    attribute_list,
    attribute_text,
    damaged,
    open_hdf5,
    reading,
    stored_flag,
)
from softprop_data.format.imagecodec import decode_image
from softprop_data.format.safety import check_rows
from softprop_data.format.versions import check_readable_version
from softprop_data.records.dataset import (
    Body,
    BodyPose,
    ExternalView,
    Frame,
    InternalCamera,
    Normalization,
    Registration,
    SessionInfo,
    ViewCloud,
    frame_uid,
)
from softprop_data.textio import NotStrictJSONError, loads_strict_json

__all__ = ["FrameRef", "SoftPropDataset", "open_dataset"]


class FrameRef(NamedTuple):
    """Where a frame lives: global index, session, index within the session, uid and time."""

    global_index: int
    session: str
    local_index: int
    uid: str
    time_ns: int


@dataclass(frozen=True)
class _SessionIndex:
    ids: tuple[str, ...]
    starts: tuple[int, ...]  # global index of each session's first frame, plus the total at the end


class SoftPropDataset:
    """A read-only softprop file. Use ``open_dataset(path)``; close it or use it in a with block."""

    def __init__(self, path: Path, file: h5py.File) -> None:
        self.path = path
        self._file = file
        self._members = Members(path, file)
        where = str(path)
        if attribute_text(file.attrs.get("schema", "")) != "softprop":
            raise SchemaError(f"{where}: /@schema is not 'softprop'; this HDF5 file is not a softprop dataset")
        self.schema_version = check_readable_version(where, attribute_text(file.attrs.get("schema_version", "")))
        if not stored_flag(file.attrs.get("complete", False)):
            raise IncompleteDatasetError(
                f"{where}: /@complete is not set, so the writer did not finish; convert the source again"
            )
        self.check_header()
        self._reads = SessionReads(path, self._members, frame_uid)

    # -- plumbing -------------------------------------------------------------------------

    def __enter__(self) -> SoftPropDataset:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    @property
    def file(self) -> h5py.File:
        """The open h5py file, for tools that need raw access (validate, info)."""
        return self._file

    # -- header ---------------------------------------------------------------------------

    def check_header(self) -> None:
        """Read the normalisation and every camera and view, refusing the values ``validate`` refuses."""
        _ = self.normalization, self.cameras, self.views

    def _refuse(self, member: str, problem: str | None) -> None:
        if problem is not None:
            raise SchemaError(f"{self.path}: {member} {problem}; run softprop-data validate {self.path}")

    @functools.cached_property
    @reading
    def attrs(self) -> dict[str, Any]:
        return {
            key: (attribute_text(value) if isinstance(value, (bytes, str)) else value)
            for key, value in self._file.attrs.items()
        }

    @property
    @reading
    def fingerprint(self) -> str:
        return attribute_text(self._file.attrs.get("fingerprint", ""))

    @property
    @reading
    def name(self) -> str:
        return attribute_text(self._file.attrs.get("name", self.path.stem))

    @functools.cached_property
    @reading
    def normalization(self) -> Normalization:
        center = self._members.array("/normalization/center", (3,))
        scale = float(self._members.array("/normalization/scale", ()))
        self._refuse("/normalization/center", finite_problem(center))
        self._refuse("/normalization/scale", positive_problem(scale))
        return Normalization(center=center, scale=scale)

    @functools.cached_property
    @reading
    def body(self) -> Body:
        group = self._members.group("/body")
        return Body(
            name=attribute_text(group.attrs.get("name", "")),
            size_mm=float(group.attrs.get("size_mm", np.nan)),
            prototype=self._members.array("/body/prototype", (None, 3)),
            rest_shape=self._members.array("/body/rest_shape", (None, 3)) if "rest_shape" in group else None,
            rest_faces=self._members.array("/body/rest_faces", (None, 3)) if "rest_faces" in group else None,
        )

    @functools.cached_property
    @reading
    def cameras(self) -> dict[str, InternalCamera]:
        """Internal cameras in channel-stacking order."""
        group = self._members.group("/cameras/internal")
        cameras = {}
        for name in attribute_list(group.attrs.get("order", [])):
            base = f"/cameras/internal/{name}"
            cameras[name] = InternalCamera(
                name=name,
                intrinsics=self._members.array(f"{base}/intrinsics", (3, 3)),
                resolution=self._members.resolution(f"{base}/resolution"),
                pose=self._members.array(f"{base}/pose", (4, 4)),
                distortion=self._members.array(f"{base}/distortion", (None,)),
                distortion_model=attribute_text(self._members.node(base).attrs.get("distortion_model", "none")),
            )
            self._check_camera(base, cameras[name].intrinsics, cameras[name].pose, cameras[name].distortion)
        return cameras

    def _check_camera(
        self, base: str, intrinsics: npt.NDArray[Any], pose: npt.NDArray[Any], distortion: npt.NDArray[Any] | None
    ) -> None:
        self._refuse(f"{base}/intrinsics", intrinsics_problem(intrinsics))
        pose_name = "pose" if base.startswith("/cameras/internal/") else "extrinsics"
        self._refuse(f"{base}/{pose_name}", rigid_problem(pose))
        if distortion is not None:
            self._refuse(f"{base}/distortion", finite_problem(distortion))

    @functools.cached_property
    @reading
    def views(self) -> dict[str, ExternalView]:
        """External views in decoder order."""
        group = self._members.group("/cameras/external")
        views = {}
        for name in attribute_list(group.attrs.get("order", [])):
            base = f"/cameras/external/{name}"
            attrs = self._members.group(base).attrs
            fitness, rmse = attrs.get("registration_fitness"), attrs.get("registration_rmse_mm")
            views[name] = ExternalView(
                name=name,
                intrinsics=self._members.array(f"{base}/intrinsics", (3, 3)),
                resolution=self._members.resolution(f"{base}/resolution"),
                extrinsics=self._members.array(f"{base}/extrinsics", (4, 4)),
                depth_scale_mm=float(attrs.get("depth_scale_mm", 1.0)),
                distortion=self._members.array(f"{base}/distortion", (None,))
                if "distortion" in self._members.group(base)
                else None,
                registration=Registration(
                    method=attribute_text(attrs.get("registration_method", "")),
                    fitness=None if fitness is None else float(fitness),
                    rmse_mm=None if rmse is None else float(rmse),
                ),
            )
            self._check_camera(base, views[name].intrinsics, views[name].extrinsics, views[name].distortion)
            self._refuse(f"{base}/@depth_scale_mm", positive_problem(views[name].depth_scale_mm))
        return views

    @functools.cached_property
    @reading
    def sessions(self) -> dict[str, SessionInfo]:
        """Session metadata in recording order."""
        sessions = {}
        for session_id in attribute_list(self._members.group("/sessions").attrs.get("order", [])):
            attrs = self._members.group(f"/sessions/{session_id}").attrs
            try:
                metadata = loads_strict_json(attribute_text(attrs.get("metadata", "{}")))
            except NotStrictJSONError as problem:
                raise SchemaError(
                    f"{self.path}: /sessions/{session_id}/@metadata {problem}; run softprop-data validate"
                ) from None
            sessions[session_id] = SessionInfo(
                id=session_id,
                deformation=attribute_text(attrs.get("deformation", "")),  # type: ignore[arg-type]
                operator=attribute_text(attrs.get("operator", "")),
                date=attribute_text(attrs.get("date", "")),
                notes=attribute_text(attrs.get("notes", "")),
                metadata=metadata,
            )
        return sessions

    # -- frames ---------------------------------------------------------------------------

    @functools.cached_property
    @reading
    def _index(self) -> _SessionIndex:
        ids = tuple(self.sessions)
        starts = [0]
        for session_id in ids:
            times = self._members.dataset(f"/sessions/{session_id}/time_ns")
            starts.append(starts[-1] + (int(times.shape[0]) if times.ndim == 1 else 0))
        return _SessionIndex(ids=ids, starts=tuple(starts))

    def __len__(self) -> int:
        return self._index.starts[-1]

    def _position(self, session_id: str) -> int:
        try:
            return self._index.ids.index(session_id)
        except ValueError:
            raise MissingMember(
                f"{self.path}: no session {session_id!r}; sessions are {list(self._index.ids)}"
            ) from None

    def session_frame_count(self, session_id: str) -> int:
        position = self._position(session_id)
        return self._index.starts[position + 1] - self._index.starts[position]

    def session_range(self, session_id: str) -> range:
        """The global frame indices of one session."""
        position = self._position(session_id)
        return range(self._index.starts[position], self._index.starts[position + 1])

    def _locate(self, index: int) -> tuple[str, int]:
        if not 0 <= index < len(self):
            raise OutOfRange(f"{self.path}: frame index {index} out of range 0..{len(self) - 1}")
        position = bisect.bisect_right(self._index.starts, index) - 1
        return self._index.ids[position], index - self._index.starts[position]

    @functools.cached_property
    @reading
    def _uids(self) -> dict[str, int]:
        uids: dict[str, int] = {}
        for session_id in self._index.ids:
            start = self.session_range(session_id).start
            dataset = self._members.dataset(f"/sessions/{session_id}/frame_uid")
            check_rows(dataset, len(self.session_range(session_id)), str(self.path), DatasetError)
            for offset, uid in enumerate(dataset.asstr()[: len(self.session_range(session_id))]):
                uids[str(uid)] = start + offset
        return uids

    def frame_uids(self) -> list[str]:
        """Every frame uid, in global index order."""
        return list(self._uids)

    def index_of(self, uid: str) -> int:
        try:
            return self._uids[uid]
        except KeyError:
            raise MissingMember(f"{self.path}: no frame {uid!r}; uids look like '<session>/000123'") from None

    @reading
    def frame_ref(self, index: int) -> FrameRef:
        session_id, local = self._locate(index)
        base = f"/sessions/{session_id}"
        uid = self._members.dataset(f"{base}/frame_uid").asstr()[local]
        return FrameRef(index, session_id, local, str(uid), int(self._members.dataset(f"{base}/time_ns")[local]))

    @reading
    def stored_images(self, index: int) -> list[tuple[str, StoredImage]]:
        """Images as stored: ("raw", pixels) or ("jpeg" | "png", bytes), per camera in order."""
        session_id, local = self._locate(index)
        stored: list[tuple[str, StoredImage]] = []
        for camera in self.cameras:
            dataset = self._members.dataset(f"/sessions/{session_id}/images/{camera}")
            check_rows(dataset, 1, str(self.path), DatasetError)
            encoding = attribute_text(dataset.attrs.get("encoding", "raw"))
            payload = dataset[local]
            stored.append((camera, (encoding, np.asarray(payload) if encoding == "raw" else bytes(payload))))
        return stored

    def images(self, index: int) -> dict[str, npt.NDArray[np.uint8]]:
        """Every internal camera's RGB image of frame ``index``, decoded, in camera order."""
        decoded = {}
        for camera, (encoding, payload) in self.stored_images(index):
            if isinstance(payload, np.ndarray):
                decoded[camera] = payload
                continue
            pixels = decode_image(payload)
            if pixels is None:
                uid = self.frame_ref(index).uid
                raise SchemaError(f"{self.path}: frame {uid}: {encoding} image of camera {camera!r} does not decode")
            decoded[camera] = pixels
        return decoded

    @reading
    def _cloud_slice(self, view: str, index: int) -> tuple[str, slice] | None:
        if view not in self.views:
            raise MissingMember(f"{self.path}: no view {view!r}; views are {list(self.views)}")
        session_id, local = self._locate(index)
        base = f"/sessions/{session_id}/clouds/{view}"
        if not bool(self._members.dataset(f"{base}/present")[local]):
            return None
        start, stop = (int(value) for value in self._members.dataset(f"{base}/offsets")[local : local + 2])
        points = self._members.dataset(f"{base}/points")
        if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind != "f":
            raise SchemaError(
                f"{self.path}: {base}/points is {points.dtype} {points.shape}, not (P, 3) float xyz; "
                f"run softprop-data validate {self.path}"
            )
        if not 0 <= start <= stop <= points.shape[0]:
            raise SchemaError(
                f"{self.path}: {base}/offsets gives frame {local} rows {start}..{stop} of {points.shape[0]}; "
                f"run softprop-data validate {self.path}"
            )
        check_rows(points, stop - start, str(self.path), DatasetError)
        return base, slice(start, stop)

    @reading
    def cloud_size(self, view: str, index: int) -> int:
        """How many points the cloud of ``view`` in frame ``index`` has (0 if absent), read from its offsets."""
        located = self._cloud_slice(view, index)
        return 0 if located is None else located[1].stop - located[1].start

    @reading
    def cloud(self, view: str, index: int) -> npt.NDArray[np.float32] | None:
        """The (N, 3) body-frame cloud (mm) of ``view`` in frame ``index``, or None if absent."""
        located = self._cloud_slice(view, index)
        if located is None:
            return None
        base, rows = located
        return self._finite_points(base, index, np.asarray(self._members.dataset(f"{base}/points")[rows]))

    def _finite_points(self, base: str, index: int, points: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """The ground truth as read, refused (naming the frame) where it holds NaN or infinite coordinates."""
        if not np.all(np.isfinite(points)):
            raise SchemaError(
                f"{self.path}: {base}/points: frame {self.frame_ref(index).uid} holds NaN or infinite ground-truth "
                f"points; run softprop-data validate {self.path}"
            )
        return points

    @reading
    def view_cloud(self, view: str, index: int) -> ViewCloud | None:
        """The cloud with its optional colours, visibility mask and pixel classes, or None if absent.

        Where only ``pixel_class`` is stored (format 1.1), ``visibility`` is ``pixel_class == BODY``.
        """
        if view not in self.views:
            raise MissingMember(f"{self.path}: no view {view!r}; views are {list(self.views)}")
        session_id, local = self._locate(index)
        frames = self.session_frame_count(session_id)
        return self._reads.view_clouds(session_id, self.views[view], frames, local, local + 1, True)[0]

    @reading
    def view_clouds(
        self, view: str, session_id: str, start: int, stop: int, *, colors: bool = False
    ) -> list[ViewCloud | None]:
        """Frames ``start:stop`` (session-local) of one view, as ``view_cloud`` gives them, in bulk.

        The points slice is read once and each mask slice once (in parts only where one read would be
        over the reader's memory bound), with the checks of ``view_cloud``. Colours only if ``colors``.
        """
        if view not in self.views:
            raise MissingMember(f"{self.path}: no view {view!r}; views are {list(self.views)}")
        frames = self.session_frame_count(session_id)
        return self._reads.view_clouds(session_id, self.views[view], frames, start, stop, colors)

    @functools.cached_property
    @reading
    def has_truth(self) -> bool:
        """Whether any session stores the noiseless truth surface (format 1.1 ``/sessions/{s}/truth``)."""
        return any("truth" in self._members.group(f"/sessions/{session}") for session in self.sessions)

    @reading
    def truth_source(self, session_id: str) -> str | None:
        """The session's ``truth@source`` (e.g. ``simulator``), or None where it stores no truth."""
        group = self._members.group(f"/sessions/{session_id}")
        return attribute_text(group["truth"].attrs.get("source", "")) if "truth" in group else None

    @reading
    def truth_block(self, session_id: str, start: int, stop: int) -> TruthBlock | None:
        """Frames ``start:stop`` of a session's truth: vertices (n, R, 3) float32 mm and ``present`` (n,), or None."""
        frames = self.session_frame_count(session_id)
        return self._reads.truth_block(session_id, self.body, frames, start, stop)

    def truth(self, index: int) -> npt.NDArray[np.float32] | None:
        """Frame ``index``'s truth, the deformed /body/rest_shape vertices (R, 3), or None where not in the file."""
        session_id, local = self._locate(index)
        block = self.truth_block(session_id, local, local + 1)
        return None if block is None or not bool(block[1][0]) else block[0][0]

    @reading
    def session_poses(self, session_id: str) -> PoseBlock | None:
        """Every frame's T_world_body (F, 4, 4) and valid flag (F,), or None (the body frame is the rig frame)."""
        return self._reads.session_poses(session_id, self.session_frame_count(session_id))

    @reading
    def cloud_members(self, session_id: str, view: str) -> frozenset[str]:
        """The names stored under ``/sessions/{session_id}/clouds/{view}`` (points, ..., visibility, pixel_class)."""
        return frozenset(self._members.group(f"/sessions/{session_id}/clouds/{view}"))

    @reading
    def pose(self, index: int) -> BodyPose | None:
        """The body pose T_world_body of frame ``index``, or None if the session stores none."""
        session_id, local = self._locate(index)
        base = f"/sessions/{session_id}"
        if "pose" not in self._members.group(base):
            return None
        group = self._members.group(f"{base}/pose")
        tags = attribute_text(group["tags_seen"].asstr()[local]) if "tags_seen" in group else ""
        error = float(group["reprojection_error_px"][local]) if "reprojection_error_px" in group else float("nan")
        matrices = self._members.dataset(f"{base}/pose/matrix")
        if matrices.shape[1:] != (4, 4) or matrices.dtype.kind != "f":
            raise SchemaError(
                f"{self.path}: {base}/pose/matrix is not (N, 4, 4) float; run softprop-data validate {self.path}"
            )
        return BodyPose(
            matrix=np.asarray(matrices[local]),
            source=attribute_text(group.attrs.get("source", "")),  # type: ignore[arg-type]
            valid=bool(self._members.dataset(f"{base}/pose/valid")[local]),
            reprojection_error_px=error,
            tags_seen=tuple(int(tag) for tag in tags.split(",") if tag.strip().isdigit()),
        )

    def frame(self, index: int) -> Frame:
        """The whole frame record, as it was given to the writer (images decoded)."""
        clouds = {}
        for view in self.views:
            cloud = self.view_cloud(view, index)
            if cloud is not None:
                clouds[view] = cloud
        return Frame(
            time_ns=self.frame_ref(index).time_ns,
            images=self.images(index),
            clouds=clouds,
            pose=self.pose(index),
            truth=self.truth(index),
        )


def open_dataset(path: str | os.PathLike[str]) -> SoftPropDataset:
    """Open a softprop file read-only. Raises ``SoftPropError`` subclasses naming the file."""
    resolved = Path(path)
    file = open_hdf5(resolved)
    try:
        return SoftPropDataset(resolved, file)
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as error:
        file.close()
        raise damaged(resolved, "its header", error) from error
    except BaseException:
        file.close()
        raise
