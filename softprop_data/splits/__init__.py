"""Splits with session metadata: reproducible, pinned to the exact data, honest about leakage.

Methods (``make_split``, ``softprop_data.splits.methods``):
- ``random``: the paper's, over frames; ``ratio`` train:test (default 5:1), optional validation part.
- ``session``: whole sessions to test, named (``test_sessions``) or leave-one-session-out (``fold``).
- ``stratified``: random within strata of a session attribute (``by``: deformation, operator,
  date, or a key of the session's metadata).
- ``temporal``: contiguous blocks of ``block_s`` seconds per session, frames within ``gap_ms`` of
  a boundary between parts dropped.
- ``kfold``: ``folds`` folds of whole sessions (or of blocks when there are fewer sessions than
  folds); ``fold`` is the test fold.

The manifest (``manifest``) records the method, parameters, fingerprint, parts and the leakage
report (``leakage``); ``official_split`` writes a preset's published split (``official``), for a v3
preset one per board, whose train and val parts, and so whose ``training_identity``, are the same.
"""

from __future__ import annotations

from softprop_data.splits.errors import SplitError
from softprop_data.splits.leakage import leakage_report
from softprop_data.splits.make import WrittenSplit, make_split, split_with, write_split
from softprop_data.splits.manifest import (
    LeakageReport,
    SplitManifest,
    SplitPart,
    check_manifest,
    cited_fingerprint,
    manifest_sha256,
    read_manifest,
    training_identity,
    with_training_identity,
    write_manifest,
)
from softprop_data.splits.methods import METHODS, Method, SplitOptions
from softprop_data.splits.official import OfficialSplit, official_split

__all__ = [
    "METHODS",
    "LeakageReport",
    "Method",
    "OfficialSplit",
    "SplitError",
    "SplitManifest",
    "SplitOptions",
    "SplitPart",
    "WrittenSplit",
    "check_manifest",
    "cited_fingerprint",
    "leakage_report",
    "make_split",
    "manifest_sha256",
    "official_split",
    "read_manifest",
    "split_with",
    "training_identity",
    "with_training_identity",
    "write_manifest",
    "write_split",
]
