"""The softprop HDF5 format: writer, reader, validation, migration, the fingerprint (and the record types)."""

from __future__ import annotations

from softprop_data.format.info import DatasetSummary, describe
from softprop_data.format.migrate import Migration, migrate, register_migration
from softprop_data.format.reader import FrameRef, SoftPropDataset, open_dataset
from softprop_data.format.schema import load_schema, supported_version
from softprop_data.format.session_writer import SessionWriter
from softprop_data.format.validate import Problem, validate
from softprop_data.format.writer import DatasetWriter
from softprop_data.records.dataset import (
    Body,
    BodyPose,
    EncodedImage,
    ExternalView,
    Frame,
    InternalCamera,
    Normalization,
    Registration,
    SessionInfo,
    SourceInfo,
    ViewCloud,
    frame_uid,
)

__all__ = [
    "Body",
    "BodyPose",
    "DatasetSummary",
    "DatasetWriter",
    "EncodedImage",
    "ExternalView",
    "Frame",
    "FrameRef",
    "InternalCamera",
    "Migration",
    "Normalization",
    "Problem",
    "Registration",
    "SessionInfo",
    "SessionWriter",
    "SoftPropDataset",
    "SourceInfo",
    "ViewCloud",
    "describe",
    "frame_uid",
    "load_schema",
    "migrate",
    "open_dataset",
    "register_migration",
    "supported_version",
    "validate",
]
