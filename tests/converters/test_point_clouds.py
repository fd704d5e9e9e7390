"""Point clouds as labs write them: PCD (ASCII, binary, LZF-compressed; organised with NaN) and PLY with extras.

Each file is written by open3d, by a pypcd-style writer (written out here by hand, as pypcd does it)
or by hand, and read back against open3d's reader and against the points that were written.
"""

from __future__ import annotations

import csv
import json
import struct
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from softprop_data._open3d import open3d
from softprop_data.capture.pcd import lzf_decompress, read_pcd
from softprop_data.capture.ply import read_ply, write_ply
from softprop_data.converters import convert
from softprop_data.converters.base import BadMessage, ReaderOptions
from softprop_data.converters.raw import RawCaptureReader
from softprop_data.converters.raw_files import BadFile, read_cloud_file
from softprop_data.errors import ConversionError, SchemaError
from softprop_data.format import open_dataset
from softprop_data.records.messages import CloudMessage

WIDTH, HEIGHT = 32, 24
PCD_HEADER = (
    "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {sizes}\nTYPE {types}\n"
    "COUNT {counts}\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
)


def kinect_grid(nan_share: float = 0.25) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """An organised WIDTH x HEIGHT cloud (metres) of a curved wall, NaN where there is no return, and its colours."""
    rows, columns = np.mgrid[0:HEIGHT, 0:WIDTH]
    z = 1.0 + 0.1 * np.sin(columns / 5.0)
    xyz = np.stack([(columns - WIDTH / 2) * z / 30.0, (rows - HEIGHT / 2) * z / 30.0, z], axis=-1).reshape(-1, 3)
    xyz[np.random.default_rng(2).random(len(xyz)) < nan_share] = np.nan
    xyz[: WIDTH // 2] = np.nan  # a block without returns, as at an image border
    colors = np.stack([columns * 7 % 256, rows * 11 % 256, (columns + rows) % 256], axis=-1).reshape(-1, 3)
    return xyz.astype(np.float32), colors.astype(np.uint8)


def packed_rgb(colors: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint32]:
    c = colors.astype(np.uint32)
    return ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32)


def lzf_compress(data: bytes) -> bytes:
    """A greedy LZF compressor (liblzf's format), with overlapping back references, to write test files."""
    out, literals, i = bytearray(), bytearray(), 0
    table: dict[bytes, int] = {}

    def flush() -> None:
        for start in range(0, len(literals), 32):
            chunk = literals[start : start + 32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
        literals.clear()

    while i < len(data):
        key = data[i : i + 3]
        ref = table.get(key) if len(key) == 3 else None
        table[key] = i
        if ref is not None and i - ref <= 8192:
            length = 0
            while i + length < len(data) and length < 264 and data[ref + length] == data[i + length]:
                length += 1
            if length >= 3:
                flush()
                back, extra = i - ref - 1, length - 2
                out += bytes([(min(extra, 7) << 5) | (back >> 8)])
                if extra >= 7:
                    out.append(extra - 7)
                out.append(back & 0xFF)
                i += length
                continue
        literals.append(data[i])
        i += 1
    flush()
    return bytes(out)


def pypcd_file(path: Path, xyz: npt.NDArray[np.float32], colors: npt.NDArray[np.uint8], data: str) -> Path:
    """As pypcd writes: x y z and a float-packed rgb, organised, padded with a '_' field and an intensity."""
    rows = np.zeros(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_", "<f4"), ("rgb", "<f4"),
                                     ("intensity", "<f4")])  # fmt: skip
    for axis, name in enumerate("xyz"):
        rows[name] = xyz[:, axis]
    rows["rgb"] = packed_rgb(colors).view(np.float32)
    rows["intensity"] = np.arange(len(xyz), dtype=np.float32)
    header = PCD_HEADER.format(
        fields="x y z _ rgb intensity", sizes="4 4 4 4 4 4", types="F F F F F F", counts="1 1 1 1 1 1",
        width=WIDTH, height=HEIGHT, points=len(xyz), data=data,
    )  # fmt: skip
    if data == "binary":
        body = rows.tobytes()
    elif data == "binary_compressed":  # field after field, LZF, behind (compressed, uncompressed) sizes
        raw = b"".join(np.ascontiguousarray(rows[name]).tobytes() for name in rows.dtype.names or ())
        packed = lzf_compress(raw)
        body = struct.pack("<II", len(packed), len(raw)) + packed
    else:  # PCL's ASCII: a float rgb is written as its uint32
        lines = [
            f"{p[0]:.9g} {p[1]:.9g} {p[2]:.9g} 0 {int(v)} {float(i):g}"
            for p, v, i in zip(xyz, packed_rgb(colors), rows["intensity"], strict=True)
        ]
        body = ("\n".join(lines) + "\n").encode("ascii")
    path.write_bytes(header.encode("ascii") + body)
    return path


def open3d_points(path: Path) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    cloud = open3d().io.read_point_cloud(str(path), format="pcd", remove_nan_points=False)
    return np.asarray(cloud.points), np.asarray(cloud.colors)


# -------------------------------------------------------------------------------------------- LZF


def test_lzf_undoes_literals_back_references_and_overlapping_runs() -> None:
    data = b"abcabcabcabc" + bytes(300) + b"xyz" * 50 + bytes(range(256)) * 3
    packed = lzf_compress(data)
    assert len(packed) < len(data) / 2
    assert lzf_decompress(packed, len(data)) == data
    by_hand = bytes([2]) + b"abc" + bytes([(1 << 5) | 0, 2])  # "abc" then 3 bytes from 3 back
    assert lzf_decompress(by_hand, 6) == b"abcabc"
    assert lzf_decompress(bytes([0]) + b"a" + bytes([(7 << 5), 10, 0]), 20) == b"a" * 20  # 19 copies of 1 back


@pytest.mark.parametrize(
    ("data", "size", "problem"),
    [
        (bytes([5]) + b"ab", 6, "literal run passes the end"),
        (bytes([(1 << 5) | 0, 0]), 3, "before the start"),
        (bytes([0]) + b"a" + bytes([7 << 5]), 20, "cut"),
        (bytes([1]) + b"ab", 5, "not the declared 5"),
        (bytes([3]) + b"abcd", 2, "declared size"),
    ],
)
def test_damaged_lzf_is_refused(data: bytes, size: int, problem: str) -> None:
    with pytest.raises(ValueError, match=problem):
        lzf_decompress(data, size)


# -------------------------------------------------------------------------------------------- PCD


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_a_pypcd_style_organised_pcd_reads_as_written_and_as_open3d_reads_it(tmp_path: Path, data: str) -> None:
    xyz, colors = kinect_grid()
    path = pypcd_file(tmp_path / f"frame_{data}.pcd", xyz, colors, data)
    cloud = read_pcd(path)
    assert (cloud.width, cloud.height, cloud.organised) == (WIDTH, HEIGHT, True)
    np.testing.assert_array_equal(cloud.points, xyz)  # NaN where there is no return, in grid order
    np.testing.assert_array_equal(cloud.colors, colors)
    points, _ = open3d_points(path)
    np.testing.assert_array_equal(points.astype(np.float32), cloud.points)


@pytest.mark.parametrize("options", [{"write_ascii": True}, {}, {"compressed": True}], ids=["ascii", "binary", "lzf"])
def test_pcds_written_by_open3d_read_as_open3d_reads_them(tmp_path: Path, options: dict[str, bool]) -> None:
    o3d = open3d()
    xyz, colors = kinect_grid()
    written = o3d.geometry.PointCloud()
    written.points = o3d.utility.Vector3dVector(xyz.astype(np.float64))
    written.colors = o3d.utility.Vector3dVector(colors / 255.0)
    written.normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.0, 1.0], (len(xyz), 1)))
    path = tmp_path / "open3d.pcd"
    assert o3d.io.write_point_cloud(str(path), written, **options)
    cloud = read_pcd(path)
    points, rgb = open3d_points(path)
    np.testing.assert_array_equal(cloud.points, points.astype(np.float32))
    np.testing.assert_array_equal(cloud.colors, np.round(rgb * 255).astype(np.uint8))
    np.testing.assert_array_equal(cloud.colors, colors)


def test_a_hand_written_ascii_pcd_with_defaults_and_a_float_rgb(tmp_path: Path) -> None:
    red = np.array([0xFF0000], dtype=np.uint32).view(np.float32)[0]
    path = tmp_path / "hand.pcd"
    path.write_text(
        "VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nWIDTH 3\nHEIGHT 2\nDATA ascii\n"
        f"1 2 3 {float(red)!r}\nnan nan nan 0\n4 5 6 65280\n7 8 9 255\ninf 0 0 0\n-1 -2 -3.5 16777215\n"
    )
    cloud = read_pcd(path)
    assert (cloud.width, cloud.height) == (3, 2)
    np.testing.assert_array_equal(cloud.points[[0, 2, 3, 5]], [[1, 2, 3], [4, 5, 6], [7, 8, 9], [-1, -2, -3.5]])
    assert np.isnan(cloud.points[1]).all() and np.isinf(cloud.points[4, 0])
    assert cloud.colors is not None
    assert cloud.colors[[0, 2, 3, 5]].tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]


def test_separate_rgb_fields_and_double_coordinates(tmp_path: Path) -> None:
    rows = np.zeros(2, dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rows["x"], rows["z"], rows["r"], rows["b"] = [1.5, 2.5], [3.0, 4.0], [10, 20], [30, 40]
    header = PCD_HEADER.format(
        fields="x y z r g b", sizes="8 8 8 1 1 1", types="F F F U U U", counts="1 1 1 1 1 1",
        width=2, height=1, points=2, data="binary",
    )  # fmt: skip
    (tmp_path / "doubles.pcd").write_bytes(header.encode() + rows.tobytes())
    cloud = read_pcd(tmp_path / "doubles.pcd")
    np.testing.assert_array_equal(cloud.points, [[1.5, 0, 3], [2.5, 0, 4]])
    assert cloud.colors is not None and cloud.colors.tolist() == [[10, 0, 30], [20, 0, 40]]


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"VERSION .7\nFIELDS x y z\n", r"not a PCD file \(no DATA line"),
        (b"FIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nDATA ascii\n1 2\n", r"header is invalid \(no x y z fields"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nPOINTS 3\nDATA ascii\n", r"POINTS 3 is not WIDTH 2"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nDATA binary\n" + bytes(20), r"binary data is damaged"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 x\n", r"a value is not a number"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA zip\n", r"DATA zip is not ascii"),
        (
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1000000\nDATA binary_compressed\n"
            + struct.pack("<II", 10, 12_000_000)
            + bytes(10),
            r"declares 10 compressed bytes for 12000000",
        ),
    ],
)
def test_damaged_pcds_are_refused_with_the_path(tmp_path: Path, content: bytes, problem: str) -> None:
    (tmp_path / "bad.pcd").write_bytes(content)
    with pytest.raises(ConversionError, match=rf"bad.pcd: .*{problem}"):
        read_pcd(tmp_path / "bad.pcd")


def test_a_truncated_compressed_pcd_is_refused(tmp_path: Path) -> None:
    xyz, colors = kinect_grid()
    path = pypcd_file(tmp_path / "cut.pcd", xyz, colors, "binary_compressed")
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(ConversionError, match=r"cut.pcd: the PCD binary_compressed data is damaged"):
        read_pcd(path)


# -------------------------------------------------------------------------------------------- PLY


@pytest.mark.parametrize("ascii", [True, False], ids=["ascii", "binary"])
def test_a_ply_written_by_open3d_with_normals_reads_as_open3d_reads_it(tmp_path: Path, ascii: bool) -> None:
    o3d = open3d()
    xyz, colors = kinect_grid(nan_share=0.0)
    keep = np.all(np.isfinite(xyz), axis=1)
    written = o3d.geometry.PointCloud()
    written.points = o3d.utility.Vector3dVector(xyz[keep].astype(np.float64) * 1000)
    written.colors = o3d.utility.Vector3dVector(colors[keep] / 255.0)
    written.normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.6, 0.8], (int(keep.sum()), 1)))
    path = tmp_path / "cloud.ply"
    assert o3d.io.write_point_cloud(str(path), written, write_ascii=ascii)
    assert b"property double nx" in path.read_bytes()[:400]
    ply = read_ply(path)
    reference = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(ply.points, np.asarray(reference.points).astype(np.float32))
    np.testing.assert_array_equal(ply.colors, colors[keep])


def test_a_hand_written_big_endian_ply_with_intensity_normals_and_alpha(tmp_path: Path) -> None:
    layout = [("intensity", ">f4"), ("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("nx", ">f4"), ("ny", ">f4"),
              ("nz", ">f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]  # fmt: skip
    rows = np.zeros(3, dtype=layout)
    rows["x"], rows["y"], rows["z"] = [1, 2, 3], [4, 5, 6], [7, 8, np.nan]
    rows["red"], rows["blue"], rows["intensity"] = [255, 128, 0], [1, 2, 3], [0.5, 0.25, 0.0]
    header = "ply\nformat binary_big_endian 1.0\ncomment a scanner's export\nelement vertex 3\n"
    header += "property float intensity\nproperty double x\nproperty double y\nproperty double z\n"
    header += "property float nx\nproperty float ny\nproperty float nz\n"
    header += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
    header += "element camera 1\nproperty float view_px\nend_header\n"
    (tmp_path / "scan.ply").write_bytes(header.encode() + rows.tobytes() + struct.pack(">f", 1.0))
    ply = read_ply(tmp_path / "scan.ply")
    np.testing.assert_array_equal(ply.points[:2], [[1, 4, 7], [2, 5, 8]])
    assert np.isnan(ply.points[2, 2])
    assert ply.colors is not None and ply.colors.tolist() == [[255, 0, 1], [128, 0, 2], [0, 0, 3]]
    cloud = read_cloud_file(tmp_path / "scan.ply", "scanner")
    assert cloud.non_finite == 1 and len(cloud.points) == 2


def test_an_ascii_ply_mesh_with_float_colours_and_faces(tmp_path: Path) -> None:
    (tmp_path / "mesh.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "property float red\nproperty float green\nproperty float blue\n"
        "element face 2\nproperty list uchar uint vertex_indices\nend_header\n"
        "0 0 0 1 0 0\n1 0 0 0 1 0\n0 1 0 0 0 1\n0 0 1 0.5 0.5 0.5\n3 0 1 2\n3 0 2 3\n"
    )
    ply = read_ply(tmp_path / "mesh.ply")
    np.testing.assert_array_equal(ply.points, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert ply.colors is not None and ply.colors.tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128]]
    assert ply.faces is not None and ply.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    reference = open3d().io.read_triangle_mesh(str(tmp_path / "mesh.ply"))
    np.testing.assert_array_equal(ply.faces, np.asarray(reference.triangles))


def test_quads_and_a_short_ascii_ply_are_refused(tmp_path: Path) -> None:
    head = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    (tmp_path / "quad.ply").write_text(
        head + "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"
    )
    with pytest.raises(SchemaError, match=r"quad.ply: only triangle faces are read; triangulate the mesh"):
        read_ply(tmp_path / "quad.ply")
    (tmp_path / "short.ply").write_text(head + "end_header\n0 0 0\n1 0 0\n")
    with pytest.raises(SchemaError, match=r"short.ply: the PLY file is shorter than its header says"):
        read_ply(tmp_path / "short.ply")


# ------------------------------------------------------------------------- non-finite points


def cloud_capture(folder: Path, clouds: list[npt.NDArray[np.float32]]) -> Path:
    """A raw capture with one cloud stream of pypcd-style organised PCDs (metres)."""
    stream = folder / "streams" / "kinect0" / "points"
    stream.mkdir(parents=True)
    _, colors = kinect_grid()
    with (stream / "index.csv").open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["time_ns", "frame_id", "file"])
        for number, xyz in enumerate(clouds):
            pypcd_file(stream / f"{number:06d}.pcd", xyz, colors, "binary_compressed")
            writer.writerow([1_000_000 * (number + 1), "kinect0", f"{number:06d}.pcd"])
    entry = {"name": "kinect0/points", "kind": "cloud", "frame_id": "kinect0", "rate_hz": 30.0, "role": "external"}
    description = {"format": "softprop-raw-capture", "version": "1.0.0", "session": "s01", "streams": [entry]}
    (folder / "capture.json").write_text(json.dumps(description))
    return folder


def test_organised_nan_points_are_dropped_and_counted(tmp_path: Path) -> None:
    xyz, _ = kinect_grid()
    nan = int(np.count_nonzero(~np.all(np.isfinite(xyz), axis=1)))
    folder = cloud_capture(tmp_path / "s01", [xyz])
    cloud = read_cloud_file(folder / "streams" / "kinect0" / "points" / "000000.pcd", "kinect0/points")
    assert cloud.non_finite == nan and len(cloud.points) == len(xyz) - nan
    assert np.isfinite(cloud.points).all()
    with RawCaptureReader(folder, ReaderOptions(length_unit="m")) as reader:
        (message,) = list(reader.messages(["kinect0/points"]))
    assert isinstance(message, CloudMessage) and message.non_finite == nan
    np.testing.assert_allclose(message.points, xyz[np.all(np.isfinite(xyz), axis=1)] * 1000, rtol=1e-6)


def test_a_cloud_with_no_finite_point_is_a_bad_message(tmp_path: Path) -> None:
    xyz, _ = kinect_grid()
    folder = cloud_capture(tmp_path / "s01", [xyz, np.full_like(xyz, np.nan), xyz])
    bad: list[BadMessage] = []
    with RawCaptureReader(folder, ReaderOptions(on_error="skip", report=bad.append)) as reader:
        kept = list(reader.messages(["kinect0/points"]))
    assert [message.time_ns for message in kept] == [1_000_000, 3_000_000]
    assert len(bad) == 1 and bad[0].source.endswith("000001.pcd") and "no finite point" in bad[0].reason
    with (
        RawCaptureReader(folder) as reader,
        pytest.raises(ConversionError, match=r"000001.pcd: the cloud of stream 'kinect0/points' has no finite point"),
    ):
        list(reader.messages(["kinect0/points"]))
    with pytest.raises(BadFile, match=rf"{WIDTH * HEIGHT} non-finite dropped"):
        read_cloud_file(folder / "streams" / "kinect0" / "points" / "000001.pcd", "kinect0/points")


IDENTITY = "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]"
CLOUD_MAPPING = f"""mapping_version = "1.0.0"
[source]
kind = "raw"
sha256 = "{"0" * 64}"
length_unit = "m"
[sync]
reference = "cam0/image"
tolerance_ms = 5.0
[body]
name = "wall"
size_mm = 1000.0
prototype = "prototype.ply"
[body.normalization]
center = [0.0, 0.0, 1000.0]
scale = 1000.0
[body.pose]
source = "static"
T_world_body = {IDENTITY}
[cameras.cam0]
image = "cam0/image"
camera_info = "cam0/camera_info"
T_body_camera = {IDENTITY}
[views.kinect0]
depth = ""
cloud = "kinect0/points"
camera_info = "kinect0/camera_info"
T_world_view = {IDENTITY}
[views.kinect0.registration]
method = "identity"
[sessions.s01]
recording = "s01"
deformation = "free"
"""


def add_stream(folder: Path, name: str, kind: str, files: dict[str, bytes]) -> dict[str, object]:
    """A stream of ``files`` (name -> content), one every 33 ms from 1 ms, in a raw capture folder."""
    stream = folder / "streams" / name
    stream.mkdir(parents=True, exist_ok=True)
    with (stream / "index.csv").open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["time_ns", "frame_id", "file"])
        for number, (file, content) in enumerate(files.items()):
            (stream / file).write_bytes(content)
            writer.writerow([1_000_000 + 33_000_000 * number, name.split("/")[0], file])
    return {"name": name, "kind": kind, "frame_id": name.split("/")[0], "rate_hz": 30.0, "role": "internal:cam0"}


def test_the_conversion_reports_the_non_finite_points_it_dropped(tmp_path: Path) -> None:
    folder = tmp_path / "s01"
    info = json.dumps({"width": WIDTH, "height": HEIGHT, "intrinsics": [[30, 0, 16], [0, 30, 12], [0, 0, 1]]})
    xyz, colors = kinect_grid()
    clouds = {}
    for number in range(3):
        clouds[f"{number:06d}.pcd"] = pypcd_file(tmp_path / f"{number}.pcd", xyz, colors, "binary").read_bytes()
    png = cv2.imencode(".png", np.zeros((HEIGHT, WIDTH, 3), np.uint8))[1]
    streams = [
        add_stream(folder, "cam0/camera_info", "camera_info", {"info.json": info.encode()}),
        add_stream(folder, "kinect0/camera_info", "camera_info", {"info.json": info.encode()}),
        add_stream(folder, "cam0/image", "image", {f"{n:06d}.png": png.tobytes() for n in range(3)}),
        add_stream(folder, "kinect0/points", "cloud", clouds),
    ]
    description = {"format": "softprop-raw-capture", "version": "1.0.0", "session": "s01", "streams": streams}
    (folder / "capture.json").write_text(json.dumps(description))
    (tmp_path / "mapping.toml").write_text(CLOUD_MAPPING)
    write_ply(tmp_path / "prototype.ply", np.zeros((4, 3), np.float32))
    said: list[str] = []
    result = convert([folder], tmp_path / "wall.h5", mapping_path=tmp_path / "mapping.toml", echo=said.append)
    nan = int(np.count_nonzero(~np.all(np.isfinite(xyz), axis=1)))
    assert f"  {3 * nan} non-finite cloud points (no return) were dropped" in said
    with open_dataset(result.path) as dataset:
        cloud = dataset.view_cloud("kinect0", 0)
        assert cloud is not None and len(cloud.points) == len(xyz) - nan
