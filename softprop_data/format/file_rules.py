"""The rules of a softprop file that the format document cannot express.

Member orders and names, the body's faces, intrinsics, and per session: dates, frame uids, cloud
offsets, the visibility of absent views, encoded images, tag lists, the format 1.1 members
(``rules_1_1``); last the fingerprint. ``validate``
runs them after the document's structural checks and collects what they report.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import h5py
import numpy as np

from softprop_data.errors import DatasetError
from softprop_data.format.checks import dtype_matches, focal_problem
from softprop_data.format.fingerprint import fingerprint_of_file
from softprop_data.format.hdf5 import attribute_text
from softprop_data.format.imagecodec import decode_image
from softprop_data.format.rules_1_1 import Rules11
from softprop_data.format.safety import MAX_READ_BYTES, check_rows, read_whole
from softprop_data.records.dataset import NAME_PATTERN, frame_uid

__all__ = ["MEMBER_GROUPS", "FileRules", "Report"]

MEMBER_GROUPS = {"camera": "/cameras/internal", "view": "/cameras/external", "session": "/sessions"}
"""Where the members named by each placeholder of the format document live."""

Report = Callable[[str, str], None]
"""Records one problem: (location, message)."""


class FileRules:
    """Checks one open file against the rules outside the document, reporting each problem found."""

    def __init__(self, where: str, report: Report, version: tuple[int, int, int] = (1, 0, 0)) -> None:
        self.where = where
        self.report = report
        self.rules_1_1 = Rules11(where, report, version)

    def check_members(self, file: h5py.File, names: dict[str, list[str]]) -> None:
        """Orders, body, intrinsics and every session; ``names`` are the members per placeholder."""
        self._check_orders(file, names)
        self._check_body(file)
        for kind, camera in [("internal", c) for c in names["camera"]] + [("external", v) for v in names["view"]]:
            self._check_intrinsics(file, f"/cameras/{kind}/{camera}/intrinsics")
        for session in names["session"]:
            self._check_session(file, session, names)
        self.rules_1_1.check_version()

    def _read(self, dataset: h5py.Dataset) -> np.ndarray[Any, Any]:
        return read_whole(dataset, self.where, DatasetError)

    def _check_orders(self, file: h5py.File, names: dict[str, list[str]]) -> None:
        for placeholder, group_path in MEMBER_GROUPS.items():
            group = file.get(group_path)
            if not isinstance(group, h5py.Group) or "order" not in group.attrs:
                continue
            order = names[placeholder]
            if sorted(order) != sorted(group) or len(set(order)) != len(order):
                self.report(
                    f"{group_path}/@order",
                    f"lists {order} but the group holds {sorted(group)}; they must match exactly",
                )
            for name in order:
                if not NAME_PATTERN.fullmatch(name):
                    self.report(
                        f"{group_path}/{name}", f"{placeholder} name is not allowed (letters, digits, '_', '.', '-')"
                    )

    def _check_body(self, file: h5py.File) -> None:
        prototype, rest, faces = (file.get(f"/body/{name}") for name in ("prototype", "rest_shape", "rest_faces"))
        if isinstance(prototype, h5py.Dataset) and prototype.ndim == 2 and prototype.shape[0] == 0:
            self.report("/body/prototype", "is empty; the decoders need at least one prototype point")
        if isinstance(faces, h5py.Dataset) and faces.ndim == 2 and faces.shape[0]:
            count = rest.shape[0] if isinstance(rest, h5py.Dataset) else 0
            values = self._read(faces)
            if values.min() < 0 or values.max() >= count:
                self.report("/body/rest_faces", f"indexes vertices outside 0..{count - 1} of /body/rest_shape")

    def _check_intrinsics(self, file: h5py.File, path: str) -> None:
        node = file.get(path)
        if not isinstance(node, h5py.Dataset) or node.shape != (3, 3):
            return
        problem = focal_problem(np.asarray(node[()], dtype=np.float64))
        if problem is not None:
            self.report(path, problem)

    def _check_session(self, file: h5py.File, session: str, names: dict[str, list[str]]) -> None:
        base = f"/sessions/{session}"
        date = file[base].attrs.get("date") if base in file else None
        if (
            date is not None
            and attribute_text(date)
            and not re.fullmatch(r"\d{4}-\d{2}-\d{2}([T ].*)?", attribute_text(date))
        ):
            self.report(f"{base}/@date", f"is {attribute_text(date)!r}, not an ISO 8601 date (YYYY-MM-DD)")
        times = file.get(f"{base}/time_ns")
        usable = isinstance(times, h5py.Dataset) and times.ndim == 1 and times.shape[0] and times.dtype.kind == "i"
        if usable and int(np.asarray(times[:1])[0]) < 0:
            self.report(f"{base}/time_ns", "starts before the Unix epoch; times are ns since 1970-01-01 UTC")
        for member, expected in (("images", names["camera"]), ("clouds", names["view"])):
            group = file.get(f"{base}/{member}")
            if isinstance(group, h5py.Group) and sorted(group) != sorted(expected):
                extra = sorted(set(group) - set(expected))
                if extra:
                    self.report(f"{base}/{member}", f"holds {extra}, which /cameras does not declare")
        uids = file.get(f"{base}/frame_uid")
        if isinstance(uids, h5py.Dataset) and h5py.check_string_dtype(uids.dtype) and uids.ndim == 1:
            check_rows(uids, int(uids.shape[0]), self.where, DatasetError)
            for index, uid in enumerate(uids.asstr()[()]):
                if uid != frame_uid(session, index):
                    self.report(f"{base}/frame_uid[{index}]", f"is {uid!r}, expected {frame_uid(session, index)!r}")
                    break
        for view in names["view"]:
            self._check_offsets(file, f"{base}/clouds/{view}")
            self._check_absent_visibility(file, f"{base}/clouds/{view}")
            self.rules_1_1.check_pixel_class(file, f"{base}/clouds/{view}")
        self.rules_1_1.check_truth(file, base)
        tags = file.get(f"{base}/pose/tags_seen")
        if isinstance(tags, h5py.Dataset) and h5py.check_string_dtype(tags.dtype) and tags.ndim == 1:
            check_rows(tags, int(tags.shape[0]), self.where, DatasetError)
            for index, text in enumerate(tags.asstr()[()]):
                if not re.fullmatch(r"(\d+(,\d+)*)?", text):
                    self.report(f"{base}/pose/tags_seen[{index}]", f"is {text!r}, not comma-separated tag ids")
                    break
        for camera in names["camera"]:
            self._check_encoded_images(file, f"{base}/images/{camera}", camera)

    def _check_offsets(self, file: h5py.File, base: str) -> None:
        offsets_node, points_node, present_node = (
            file.get(f"{base}/{name}") for name in ("offsets", "points", "present")
        )
        if not all(isinstance(node, h5py.Dataset) for node in (offsets_node, points_node, present_node)):
            return
        offsets = self._read(offsets_node)
        present = self._read(present_node)
        total = int(points_node.shape[0])
        if offsets.ndim != 1 or len(offsets) == 0 or offsets.dtype.kind not in "iu":
            return
        largest = int(np.max(np.diff(offsets), initial=0))
        if points_node.ndim == 2 and largest * points_node.shape[1] * points_node.dtype.itemsize > MAX_READ_BYTES:
            self.report(f"{base}/offsets", f"gives one frame {largest} points, too many to read at once")
        if offsets[0] != 0:
            self.report(f"{base}/offsets", f"starts at {offsets[0]}, expected 0")
        decreasing = np.flatnonzero(np.diff(offsets) < 0)
        if len(decreasing):
            self.report(
                f"{base}/offsets", f"decreases at index {int(decreasing[0]) + 1}; offsets must be non-decreasing"
            )
        if offsets[-1] != total or np.any(offsets > total):
            self.report(
                f"{base}/offsets",
                f"run to {int(offsets.max())} and end at {int(offsets[-1])}, but points has P = {total} rows; "
                "offsets must end at P",
            )
        if present.shape == (len(offsets) - 1,) and present.dtype == np.bool_:
            counts = np.diff(offsets)
            absent_with_points = np.flatnonzero(~present & (counts != 0))
            present_without = np.flatnonzero(present & (counts <= 0))
            if len(absent_with_points):
                self.report(
                    f"{base}/present[{int(absent_with_points[0])}]",
                    "is false but the frame owns points; an absent view owns none",
                )
            if len(present_without):
                self.report(f"{base}/present[{int(present_without[0])}]", "is true but the frame owns no points")

    def _check_absent_visibility(self, file: h5py.File, base: str) -> None:
        visibility, present = file.get(f"{base}/visibility"), file.get(f"{base}/present")
        if not isinstance(visibility, h5py.Dataset) or not isinstance(present, h5py.Dataset):
            return
        flags = self._read(present)
        if visibility.ndim != 3 or flags.shape != visibility.shape[:1] or flags.dtype != np.bool_:
            return
        check_rows(visibility, 1, self.where, DatasetError)
        for index in np.flatnonzero(~flags).tolist():
            if np.any(visibility[index]):
                self.report(f"{base}/visibility[{index}]", "marks pixels in a frame where the view is absent")
                return

    def _check_encoded_images(self, file: h5py.File, path: str, camera: str) -> None:
        dataset = file.get(path)
        resolution = file.get(f"/cameras/internal/{camera}/resolution")
        if (
            not isinstance(dataset, h5py.Dataset)
            or not isinstance(resolution, h5py.Dataset)
            or dataset.shape[:1] == (0,)
        ):
            return
        if attribute_text(dataset.attrs.get("encoding", "raw")) == "raw" or not dtype_matches(
            dataset.dtype, "vlen_uint8"
        ):
            return
        if resolution.shape != (2,):
            return
        width, height = (int(value) for value in self._read(resolution))
        for index in sorted({0, dataset.shape[0] - 1}):
            pixels = decode_image(bytes(dataset[index]))
            if pixels is None:
                self.report(f"{path}[{index}]", "does not decode as an image")
            elif pixels.shape != (height, width, 3):
                self.report(f"{path}[{index}]", f"decodes to {pixels.shape}, but the camera is {width}x{height}")

    def check_fingerprint(self, file: h5py.File, names: dict[str, list[str]]) -> None:
        stored = attribute_text(file.attrs["fingerprint"])
        actual = fingerprint_of_file(file, names["camera"], names["view"], names["session"])
        if stored != actual:
            self.report(
                "/@fingerprint",
                f"is {stored[:12]}… but the content hashes to {actual[:12]}…; the data changed after writing, "
                "so restore the original file or convert again",
            )
