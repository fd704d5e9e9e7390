"""Small text inputs (JSON manifests, entries, run descriptions, TOML mappings) read safely, and strict JSON out.

Every input is untrusted: it may be a FIFO or a device that never ends, a file of gigabytes, text
nested a hundred thousand levels deep, or not UTF-8. ``read_text`` refuses what is not a regular
file, reads at most ``limit`` bytes, and turns every ``OSError`` and decoding failure into one
``SoftPropError`` line naming the path. ``dumps_strict`` writes JSON that every parser accepts:
``NaN`` and the infinities become ``null``.

JSON stored inside a file (a softprop session's ``metadata`` attribute, a mapping's metadata strings) is
read and written strictly, RFC 8259 and nothing more: ``loads_strict_json`` refuses ``NaN``, ``Infinity``
and numbers beyond float64, which Python's ``json`` would take; ``dumps_attribute_json`` refuses to write them.
"""

from __future__ import annotations

import json
import math
import os
import stat
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from softprop_data.errors import SoftPropError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "DEFAULT_LIMIT_BYTES",
    "NotStrictJSONError",
    "dumps_attribute_json",
    "dumps_strict",
    "load_json",
    "load_toml",
    "loads_strict_json",
    "parse_json_text",
    "read_text",
    "to_strict_json",
]

DEFAULT_LIMIT_BYTES = 16 * 1024 * 1024
"""16 MiB: the largest manifest of a million frame uids is about 30 MB, so manifests pass a larger limit."""

ErrorFactory = Callable[[str], SoftPropError]


def _size_text(count: int) -> str:
    return f"{count / 1024 / 1024:.0f} MiB" if count >= 1024 * 1024 else f"{count} bytes"


def read_text(path: Path, *, what: str, limit: int = DEFAULT_LIMIT_BYTES, error: ErrorFactory = SoftPropError) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``limit`` bytes; ``what`` names it in messages."""
    try:
        status = os.stat(path)
    except OSError as failure:
        raise error(f"{path}: cannot read the {what} ({failure.strerror or failure}); check the path") from None
    if not stat.S_ISREG(status.st_mode):
        raise error(f"{path}: the {what} is not a regular file (a folder, FIFO or device); give a file")
    if status.st_size > limit:
        raise error(
            f"{path}: the {what} is {_size_text(status.st_size)}, over the {_size_text(limit)} limit; "
            "check that it is the right file"
        )
    try:
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except OSError as failure:
        raise error(f"{path}: cannot read the {what} ({failure.strerror or failure}); check the path") from None
    if len(data) > limit:
        raise error(f"{path}: the {what} is over the {_size_text(limit)} limit; check that it is the right file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as failure:
        raise error(
            f"{path}: the {what} is not UTF-8 text (byte {failure.start}); give the file softprop-data wrote"
        ) from None


def parse_json_text(text: str, *, source: str, what: str, error: ErrorFactory = SoftPropError) -> Any:
    """Parse JSON text; bad syntax and absurd nesting become one line naming ``source``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as failure:
        raise error(
            f"{source}: the {what} is not valid JSON ({failure.msg} at line {failure.lineno}); "
            "fix or regenerate the file"
        ) from None
    except ValueError:  # an integer of more than 4300 digits
        raise error(f"{source}: the {what} holds a number too long to read; give the file as written") from None
    except RecursionError:
        raise error(
            f"{source}: the {what} is nested too deeply to be a {what}; give the file softprop-data wrote"
        ) from None


def load_json(path: Path, *, what: str, limit: int = DEFAULT_LIMIT_BYTES, error: ErrorFactory = SoftPropError) -> Any:
    """The parsed JSON document at ``path`` (see ``read_text`` for the guards)."""
    text = read_text(path, what=what, limit=limit, error=error)
    return parse_json_text(text, source=str(path), what=what, error=error)


def load_toml(text: str, *, source: str, what: str, error: ErrorFactory = SoftPropError) -> dict[str, Any]:
    """Parse TOML text; bad syntax and absurd nesting become one line naming ``source``."""
    try:
        document: dict[str, Any] = tomllib.loads(text)
        return document
    except tomllib.TOMLDecodeError as failure:
        raise error(f"{source}: the {what} is not valid TOML ({failure}); fix the file") from None
    except RecursionError:
        raise error(f"{source}: the {what} is nested too deeply; give a {what} as documented") from None


def to_strict_json(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None, so that ``json.dumps(allow_nan=False)`` takes it."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: to_strict_json(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [to_strict_json(item) for item in value]
    return value


def dumps_strict(value: Any, **options: Any) -> str:
    """``json.dumps`` that never writes ``NaN`` or ``Infinity`` (they become ``null``), so any parser reads it."""
    return json.dumps(to_strict_json(value), allow_nan=False, **options)


class NotStrictJSONError(ValueError):
    """Text that is not strict JSON; the message is a phrase to follow the text's name ("is not valid JSON (...)")."""


def _refuse_constant(name: str) -> Any:
    raise NotStrictJSONError(f"holds {name}, which is not JSON; store null or a finite number instead")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise NotStrictJSONError(f"holds {text[:40]}, a number beyond float64's range; store a finite number instead")
    return value


def loads_strict_json(text: str) -> Any:
    """Parse ``text`` as strict JSON: ``NaN``, ``Infinity``, ``-Infinity`` and numbers that overflow float64 are
    refused (``NotStrictJSONError``, as is anything else that is not JSON), so what passes reads the same in
    every JSON parser."""
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except NotStrictJSONError:
        raise
    except json.JSONDecodeError as failure:
        raise NotStrictJSONError(f"is not valid JSON ({failure.msg} at character {failure.pos})") from None
    except ValueError:  # an integer of more than 4300 digits
        raise NotStrictJSONError("holds a number too long to read") from None
    except RecursionError:
        raise NotStrictJSONError("is JSON nested too deeply") from None


def dumps_attribute_json(value: Any, *, where: str, error: ErrorFactory = SoftPropError) -> str:
    """``value`` as strict JSON text (keys sorted), for storing inside a file; ``where`` names it in the one-line
    ``error`` raised for a value JSON cannot hold (NaN, an infinity, a set, an object)."""
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except ValueError:
        raise error(
            f"{where} holds NaN or an infinity, which JSON cannot store; give null or a finite number"
        ) from None
    except (TypeError, RecursionError) as failure:
        raise error(
            f"{where} is not JSON-serialisable ({failure}); give strings, numbers, booleans, lists and dicts"
        ) from None
