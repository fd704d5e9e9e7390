"""Which schema versions this package reads, and what to tell the user about the others."""

from __future__ import annotations

from softprop_data.errors import SchemaError, VersionError
from softprop_data.format.schema import parse_version, supported_version

__all__ = ["BASE_VERSION", "MINOR_1_1_MEMBERS", "check_readable_version", "version_text"]

BASE_VERSION = "1.0.0"
"""What the writer stores as ``/@schema_version`` when a file uses no 1.1 member (so 1.0 files stay byte for byte)."""

MINOR_1_1_MEMBERS = ("truth", "pixel_class")
"""The member names format 1.1 added: ``/sessions/{s}/truth`` and ``/sessions/{s}/clouds/{view}/pixel_class``."""


def version_text(version: tuple[int, int, int]) -> str:
    return ".".join(str(part) for part in version)


def check_readable_version(file: str, text: str) -> tuple[int, int, int]:
    """Accept ``text`` if this package reads it; otherwise raise ``VersionError`` saying what to do.

    Newer major or minor versions need a newer package (a newer patch only fixes the prose).
    Older major versions must be migrated first.
    """
    try:
        version = parse_version(text)
    except SchemaError as error:
        raise VersionError(
            f"{file}: /@schema_version {text!r} is not MAJOR.MINOR.PATCH; the file is damaged"
        ) from error
    supported = supported_version()
    if version[:2] > supported[:2]:
        raise VersionError(
            f"{file}: /@schema_version is {text}, newer than {version_text(supported)} which this "
            "softprop-data reads; upgrade softprop-data (pip install -U softprop-data)"
        )
    if version[0] < supported[0]:
        raise VersionError(
            f"{file}: /@schema_version is {text}, an older major version; convert it with: "
            f"softprop-data migrate {file} -o <new file>"
        )
    return version
