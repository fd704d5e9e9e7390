"""Converters: one reader per source kind, and the conversion that plans, syncs, assembles and writes.

``convert`` turns recordings (ROS bags, LCM logs, raw capture folders, legacy DeepSoRo folders)
into a softprop dataset; ``inspect_source`` lists what a recording holds and drafts its mapping.
The data flows: ``sources`` (which reader) -> ``plan`` (which recording is which session) ->
``session`` (read, synchronise, assemble frames) -> ``pipeline`` (write); ``distributed`` runs
the sessions on a scheduler.
"""

from __future__ import annotations

from softprop_data.converters.base import BadMessage, ReaderOptions, SourceReader, TopicInfo
from softprop_data.converters.inspection import ExportInspection, SourceInspection, inspect_path, inspect_source
from softprop_data.converters.pipeline import ConversionResult, convert
from softprop_data.converters.plan import ConvertOptions
from softprop_data.converters.sources import detect_kind, open_reader

__all__ = [
    "BadMessage",
    "ConversionResult",
    "ConvertOptions",
    "ExportInspection",
    "ReaderOptions",
    "SourceInspection",
    "SourceReader",
    "TopicInfo",
    "convert",
    "detect_kind",
    "inspect_path",
    "inspect_source",
    "open_reader",
]
