"""The root attributes that make a softprop file a public file (``export-public``: test frames without clouds).

``full_fingerprint`` names the full dataset, which the split manifest and submissions cite;
``hidden_part`` and ``hidden_split_sha256`` say which frames lost their clouds, and by which split.
"""

from __future__ import annotations

import os

import h5py

__all__ = ["PUBLIC_OF_ATTRIBUTE", "mark_public"]

PUBLIC_OF_ATTRIBUTE = "full_fingerprint"  # root attribute of a public file: the full dataset's fingerprint


def mark_public(
    path: str | os.PathLike[str], *, full_fingerprint: str, hidden_part: str, hidden_split_sha256: str
) -> None:
    """Record in the finished softprop file at ``path`` that it is the public file of ``full_fingerprint``."""
    with h5py.File(path, "r+") as file:
        file.attrs[PUBLIC_OF_ATTRIBUTE] = full_fingerprint
        file.attrs["hidden_part"] = hidden_part
        file.attrs["hidden_split_sha256"] = hidden_split_sha256
