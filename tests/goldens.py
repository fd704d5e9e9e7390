"""Golden digests of scaled benchmark presets: what a published preset's code must keep writing, bit for bit.

Each golden is a scaled preset simulated at full rendering size with ``SOURCE_DATE_EPOCH`` and the writer's version
fixed, and three digests of the file:

- ``fingerprint``: the dataset's content fingerprint (images, clouds, uids);
- ``content``: a sha256 over every HDF5 dataset (path, dtype, shape, the uncompressed bytes: truth, pixel classes,
  depth, colours, poses included) and every attribute but the writer's name, version and creation time; the same on
  every CPU where the rendering is CPU-independent (v2, v3);
- ``file``: the file's own sha256, one per CPU the pinning code ran on (the compressed chunks may differ).

Regenerate (only with the code a preset was published with; the goldens exist to catch changes)::

    .venv/bin/python tests/goldens.py tests/data/goldens-v2.json balloon-v2 toy-v2 finger-v2
    .venv/bin/python tests/goldens.py tests/data/goldens-v3.json toy-v3 balloon-v3 finger-v3
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np

GOLDEN_SCALE = 0.016  # v2: 4 frames a session at full rendering size
SCALES = {"v2": GOLDEN_SCALE, "v3": 0.005}  # v3: 5 frames a training session, 1 a val or test one
GOLDEN_EPOCH = "1700000000"
GOLDEN_VERSION = "0.0.0+golden"
VOLATILE_ATTRIBUTES = {"/": {"writer", "writer_version", "created_utc"}}


def _value_bytes(value: Any) -> bytes:
    """A value's bytes; variable-length strings (object arrays) element by element, never their pointers."""
    if isinstance(value, bytes):
        return value
    if isinstance(value, str):
        return value.encode("utf-8")
    array = np.asarray(value)
    header = (array.dtype.str + repr(array.shape)).encode("ascii") + b"\0"
    if array.dtype.kind == "O":
        return header + b"\0".join(_value_bytes(item) for item in array.reshape(-1))
    return header + np.ascontiguousarray(array).tobytes()


def content_digest(path: Path) -> str:
    """sha256 over every dataset's path, dtype, shape and bytes and every attribute, in sorted path order."""
    digest = hashlib.sha256(b"softprop-golden-content/1\n")

    def put(name: str, item: h5py.Dataset | h5py.Group) -> None:
        for key in sorted(item.attrs):
            if key in VOLATILE_ATTRIBUTES.get(item.name, set()):
                continue
            digest.update(f"@{item.name}@{key}\0".encode())
            digest.update(_value_bytes(item.attrs[key]))
        if isinstance(item, h5py.Dataset):
            digest.update(f"#{item.name}\0".encode())
            digest.update(_value_bytes(item[()]))

    with h5py.File(path, "r") as file:
        put("/", file)
        names: list[str] = []
        file.visit(names.append)
        for name in sorted(names):
            put(name, file[name])
    return digest.hexdigest()


def golden_scale(preset: str) -> float:
    return SCALES[preset.rsplit("-", 1)[1]]


def simulate_golden(preset: str, destination: Path, workers: int = 1) -> dict[str, str]:
    """Simulate ``preset`` at the golden scale into ``destination`` (sessions rendered in ``workers`` processes);
    its three digests."""
    import softprop_data
    from softprop_data.format.reader import open_dataset
    from softprop_data.simulate import simulate
    from softprop_data.simulate.presets import PRESETS

    saved = os.environ.get("SOURCE_DATE_EPOCH"), softprop_data.__version__
    os.environ["SOURCE_DATE_EPOCH"] = GOLDEN_EPOCH
    softprop_data.__version__ = GOLDEN_VERSION
    try:
        simulate(PRESETS[preset].config(golden_scale(preset)), destination, overwrite=True, workers=workers)
    finally:
        if saved[0] is None:
            del os.environ["SOURCE_DATE_EPOCH"]
        else:
            os.environ["SOURCE_DATE_EPOCH"] = saved[0]
        softprop_data.__version__ = saved[1]
    with open_dataset(destination) as dataset:
        fingerprint = dataset.fingerprint
    return {
        "fingerprint": fingerprint,
        "content": content_digest(destination),
        "file": hashlib.sha256(destination.read_bytes()).hexdigest(),
    }


def load_goldens(path: Path) -> dict[str, dict[str, Any]]:
    return dict(json.loads(path.read_text(encoding="utf-8"))["presets"])


def main(arguments: list[str]) -> None:
    output, presets = Path(arguments[0]), arguments[1:]
    goldens = load_goldens(output) if output.exists() else {}
    with tempfile.TemporaryDirectory() as folder:
        for preset in presets:
            digests = simulate_golden(preset, Path(folder) / f"{preset}.h5")
            files = set(goldens.get(preset, {}).get("file", [])) | {digests["file"]}
            goldens[preset] = {**digests, "file": sorted(files)}
            print(preset, digests, flush=True)
    document = {
        "about": "tests/goldens.py: digests of scaled presets (scale, SOURCE_DATE_EPOCH and writer version there)",
        "scale": {preset: golden_scale(preset) for preset in sorted(goldens)},
        "presets": goldens,
    }
    output.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main(sys.argv[1:])
