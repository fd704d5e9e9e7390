"""Depth as labs write it: 16-bit TIFF read as PNG is, 32-bit float TIFF in metres, behind the pixel-bomb guard."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pytest
from builders import rgbd_scene_mapping

from softprop_data.capture.ply import write_ply
from softprop_data.converters import ConvertOptions, convert
from softprop_data.converters.raw import RawCaptureReader, RawPattern
from softprop_data.converters.raw_files import BadFile, depth_message, read_depth
from softprop_data.format import open_dataset
from softprop_data.format.imagecodec import declared_size, decode_image
from softprop_data.records.messages import DepthMessage

SHARED = Path(__file__).resolve().parents[3] / "shared" / "external"
PRIMESENSE = SHARED / "open3d_rgbd"


def depth_mm(height: int = 48, width: int = 64) -> npt.NDArray[np.uint16]:
    rows, columns = np.mgrid[0:height, 0:width]
    depth = np.asarray(800 + 3 * columns + 5 * rows, dtype=np.uint16)
    depth[:4, :4] = 0  # no return
    return depth


def tiff_header(width: int, height: int, *, big: bool = False, order: str = "<") -> bytes:
    """A TIFF (or BigTIFF) whose first directory declares ``width`` x ``height`` and nothing else."""
    mark = b"II" if order == "<" else b"MM"
    if big:
        entries = [struct.pack(f"{order}HHQQ", tag, 16, 1, value) for tag, value in ((256, width), (257, height))]
        return mark + struct.pack(f"{order}HHHQ", 43, 8, 0, 16) + struct.pack(f"{order}Q", 2) + b"".join(entries)
    entries = [struct.pack(f"{order}HHII", tag, 4, 1, value) for tag, value in ((256, width), (257, height))]
    return mark + struct.pack(f"{order}HI", 42, 8) + struct.pack(f"{order}H", 2) + b"".join(entries) + bytes(4)


def test_a_16_bit_tiff_reads_as_the_same_png_does(tmp_path: Path) -> None:
    depth = depth_mm()
    assert cv2.imwrite(str(tmp_path / "d.png"), depth) and cv2.imwrite(str(tmp_path / "d.tif"), depth)
    from_tiff, from_png = read_depth(tmp_path / "d.tif", "kinect0/depth"), read_depth(tmp_path / "d.png", "k")
    assert from_tiff.dtype == np.uint16
    np.testing.assert_array_equal(from_tiff, from_png)
    message = depth_message("kinect0/depth", 5, "kinect0", tmp_path / "d.tif", 0.25)
    assert message.depth_scale_mm == 0.25  # integer depth keeps the units its stream declares


def test_a_32_bit_float_tiff_is_metres_and_its_non_finite_pixels_no_return(tmp_path: Path) -> None:
    metres = depth_mm().astype(np.float32) / 1000
    metres[10, 10], metres[11, 11] = np.nan, np.inf
    assert cv2.imwrite(str(tmp_path / "d.tiff"), metres)
    depth = read_depth(tmp_path / "d.tiff", "kinect0/depth")
    assert depth.dtype == np.float32 and depth[10, 10] == 0 and depth[11, 11] == 0
    message = depth_message("kinect0/depth", 5, "kinect0", tmp_path / "d.tiff", 1.0)
    assert message.depth_scale_mm == 1000.0
    finite = np.isfinite(metres)
    np.testing.assert_allclose(message.depth[finite] * message.depth_scale_mm, depth_mm()[finite], atol=1e-3)


@pytest.mark.parametrize(
    "header",
    [tiff_header(100_000, 100_000), tiff_header(9000, 9000, order=">"), tiff_header(2**20, 2**20, big=True)],
    ids=["little", "big-endian", "bigtiff"],
)
def test_a_tiff_declaring_too_many_pixels_is_refused_before_decoding(tmp_path: Path, header: bytes) -> None:
    size = declared_size(header)
    assert size is not None and size[0] * size[1] > 64_000_000
    (tmp_path / "bomb.tif").write_bytes(header + bytes(64))
    with pytest.raises(BadFile, match=rf"bomb.tif: this depth image of stream 'k' declares {size[0]}x{size[1]} pixels"):
        read_depth(tmp_path / "bomb.tif", "k")
    assert decode_image(header) is None


def test_a_tiff_without_a_readable_size_is_not_decoded(tmp_path: Path) -> None:
    (tmp_path / "cut.tif").write_bytes(b"II*\0" + struct.pack("<I", 4096) + bytes(16))
    with pytest.raises(BadFile, match=r"cut.tif: this TIFF depth image of stream 'k' declares no readable size"):
        read_depth(tmp_path / "cut.tif", "k")
    assert decode_image(b"MM\0*" + bytes(4)) is None


def test_colour_or_8_bit_depth_is_refused_with_what_to_write(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "eight.tif"), np.zeros((4, 4), np.uint8))
    with pytest.raises(BadFile, match=r"eight.tif: depth of stream 'k' is uint8 .* not a single-channel 16-bit"):
        read_depth(tmp_path / "eight.tif", "k")


def test_a_tiff_depth_folder_reads_as_its_png_twin(tmp_path: Path) -> None:
    color = np.full((48, 64, 3), 90, np.uint8)
    for folder, suffix in (("png", ".png"), ("tif", ".tif"), ("float", ".tiff")):
        (tmp_path / folder / "color").mkdir(parents=True)
        (tmp_path / folder / "depth").mkdir()
        for number in range(3):
            cv2.imwrite(str(tmp_path / folder / "color" / f"{number:05d}.jpg"), color)
            depth = depth_mm() + number
            pixels = depth.astype(np.float32) / 1000 if folder == "float" else depth
            cv2.imwrite(str(tmp_path / folder / "depth" / f"{number:05d}{suffix}"), pixels)
    read = {}
    for folder, glob in (("png", "depth/*.png"), ("tif", "depth/*.tif"), ("float", "depth/*.tiff")):
        pattern = RawPattern.rgbd(depth=glob, intrinsics=None)
        with RawCaptureReader(tmp_path / folder, pattern=pattern) as reader:
            read[folder] = [m for m in reader.messages(["camera/depth"]) if isinstance(m, DepthMessage)]
    assert [len(messages) for messages in read.values()] == [3, 3, 3]
    for png, tif, metres in zip(read["png"], read["tif"], read["float"], strict=True):
        assert (png.time_ns, png.depth_scale_mm) == (tif.time_ns, tif.depth_scale_mm)
        np.testing.assert_array_equal(png.depth, tif.depth)
        np.testing.assert_allclose(metres.depth * metres.depth_scale_mm, png.depth, atol=1e-3)


@pytest.mark.skipif(not PRIMESENSE.is_dir(), reason=f"the external Open3D RGB-D sample is absent ({PRIMESENSE})")
def test_the_primesense_folder_with_tiff_depth_converts_to_the_same_clouds(tmp_path: Path) -> None:
    (tmp_path / "mapping.toml").write_text(rgbd_scene_mapping({"png": "png"}))
    write_ply(tmp_path / "prototype.ply", np.zeros((4, 3), np.float32))
    clouds = {}
    for name, suffix in (("png", ".png"), ("tif", ".tif"), ("metres", ".tiff")):
        folder = tmp_path / name
        (folder / "color").mkdir(parents=True)
        (folder / "depth").mkdir()
        shutil.copy(PRIMESENSE / "camera_primesense.json", folder)
        for number in range(2):  # two frames are enough, and quick
            shutil.copy(PRIMESENSE / "color" / f"{number:05d}.jpg", folder / "color")
            depth = np.asarray(cv2.imread(str(PRIMESENSE / "depth" / f"{number:05d}.png"), cv2.IMREAD_UNCHANGED))
            pixels = depth.astype(np.float32) / 1000 if name == "metres" else depth
            cv2.imwrite(str(folder / "depth" / f"{number:05d}{suffix}"), pixels)
        options = ConvertOptions(raw_pattern=RawPattern.rgbd(depth=f"depth/*{suffix}"))
        result = convert([folder], tmp_path / f"{name}.h5", mapping_path=tmp_path / "mapping.toml", options=options)
        with open_dataset(result.path) as dataset:
            clouds[name] = [dataset.view_cloud("depth", index) for index in range(len(dataset))]
    assert len(clouds["png"]) == 2
    for png, tif, metres in zip(clouds["png"], clouds["tif"], clouds["metres"], strict=True):
        assert png is not None and tif is not None and metres is not None and len(png.points) > 100_000
        np.testing.assert_array_equal(png.points, tif.points)
        np.testing.assert_allclose(metres.points, png.points, atol=0.01)


def test_the_rgbd_tiff_preset_reads_a_tiff_depth_folder_without_capture_json() -> None:
    assert RawPattern.preset("rgbd-tiff") == RawPattern.rgbd(depth="depth/*.tif")
    assert RawPattern.preset("rgbd") == RawPattern.rgbd()
