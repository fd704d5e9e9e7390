"""Files the writer makes are plain HDF5: the reference tool h5dump reads every one."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from builders import write_dataset

H5DUMP = shutil.which("h5dump")


@pytest.mark.skipif(H5DUMP is None, reason="h5dump not installed (Debian: apt-get install hdf5-tools)")
@pytest.mark.parametrize("encoding", ["raw", "png", "jpeg"])
def test_h5dump_reads_the_header_of_every_file_the_writer_makes(tmp_path: Path, encoding: str) -> None:
    path = tmp_path / f"{encoding}.h5"
    write_dataset(path, image_encoding=encoding)
    assert H5DUMP is not None
    result = subprocess.run([H5DUMP, "-H", str(path)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    for name in ("/sessions/s01/images/cam0", "kinect0", "visibility", "fingerprint", "schema_version"):
        assert name.rsplit("/", 1)[-1] in result.stdout


@pytest.mark.skipif(H5DUMP is None, reason="h5dump not installed (Debian: apt-get install hdf5-tools)")
def test_h5dump_reads_the_data_of_clouds_and_raw_images(dataset_path: Path) -> None:
    assert H5DUMP is not None
    for path in ("/sessions/s01/clouds/kinect0/points", "/sessions/s01/images/cam0", "/sessions/s01/pose/valid"):
        result = subprocess.run([H5DUMP, "-d", path, str(dataset_path)], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        assert "DATA {" in result.stdout
