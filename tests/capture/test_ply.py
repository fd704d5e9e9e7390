"""PLY files of points, colours and triangles round-trip bit for bit and open in other tools."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softprop_data.capture.ply import read_ply, write_ply
from softprop_data.errors import SchemaError


def test_points_colours_and_faces_round_trip_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    points = rng.normal(scale=123.4, size=(17, 3)).astype(np.float32)
    colors = rng.integers(0, 256, (17, 3), dtype=np.uint8)
    faces = rng.integers(0, 17, (5, 3), dtype=np.int32)
    write_ply(tmp_path / "mesh.ply", points, colors=colors, faces=faces)
    data = read_ply(tmp_path / "mesh.ply")
    np.testing.assert_array_equal(data.points, points)
    np.testing.assert_array_equal(data.colors, colors)
    np.testing.assert_array_equal(data.faces, faces)
    write_ply(tmp_path / "points.ply", points)
    plain = read_ply(tmp_path / "points.ply")
    assert plain.colors is None and plain.faces is None
    np.testing.assert_array_equal(plain.points, points)


def test_open3d_reads_the_written_points_and_triangles(tmp_path: Path) -> None:
    open3d = pytest.importorskip("open3d")
    points = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]], np.float32)
    write_ply(tmp_path / "mesh.ply", points, faces=[[0, 1, 2], [0, 2, 3]])
    mesh = open3d.io.read_triangle_mesh(str(tmp_path / "mesh.ply"))
    np.testing.assert_array_equal(np.asarray(mesh.vertices), points)
    np.testing.assert_array_equal(np.asarray(mesh.triangles), [[0, 1, 2], [0, 2, 3]])


def test_truncated_or_foreign_files_are_refused_with_the_path(tmp_path: Path) -> None:
    write_ply(tmp_path / "cut.ply", np.ones((10, 3)))
    (tmp_path / "cut.ply").write_bytes((tmp_path / "cut.ply").read_bytes()[:-7])
    with pytest.raises(SchemaError, match=r"cut.ply: the PLY file is shorter than its header says"):
        read_ply(tmp_path / "cut.ply")
    (tmp_path / "text.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(SchemaError, match=r"text.ply: the PLY vertices have no x y z"):
        read_ply(tmp_path / "text.ply")
