"""The published entry's JSON Schemas (``schemas/leaderboard-entry-1.0.json``, ``-1.1.json``, ``-1.2.json``).

Every entry is checked against it wherever one comes in: an ``entries/*.json`` file that
``leaderboard import`` reads, a row that ``show`` or ``render`` reads back from a store, and an
entry before it is stored. Each entry is checked against the schema of its own format version
(``versions.ENTRY_VERSIONS``). A refusal names where the entry came from and the first field that
breaks the schema (``results.chamfer_mm``), on one line.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import Any

from softprop_data.errors import SchemaError
from softprop_data.format.schema import schema_directory
from softprop_data.leaderboard.errors import EntryError
from softprop_data.leaderboard.versions import ENTRY_VERSIONS
from softprop_data.textio import load_json

__all__ = ["ENTRY_SCHEMA_FILE", "FILE_REMEDY", "check_entry_document", "field_name"]

ENTRY_SCHEMA_FILE = ENTRY_VERSIONS["1.2.0"]
"""The newest entry schema (each entry is checked against its own version's, ``ENTRY_VERSIONS``)."""
_MESSAGE_LIMIT = 160


@functools.cache
def _validator(name: str) -> Any:
    import jsonschema

    document = load_json(schema_directory() / name, what="leaderboard entry schema", error=SchemaError)
    return jsonschema.Draft202012Validator(document)


def field_name(path: Iterable[str | int]) -> str:
    """``results.by_session`` for the JSON path ``["results", "by_session"]``; list positions as ``[3]``."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(the whole entry)"


def _shortened(message: str, instance: Any) -> str:
    """jsonschema's message with a long quoted value (a whole list or object) cut short."""
    quoted = repr(instance)
    if len(quoted) > 40 and message.startswith(quoted):
        return f"{quoted[:40]}…{message[len(quoted) :]}"
    return message


FILE_REMEDY = "fix it to match schemas/{schema} or render it again"
"""``{schema}`` becomes the schema file of the entry's version."""


def check_entry_document(document: Any, where: str, remedy: str = FILE_REMEDY, version: str = "1.1.0") -> None:
    """Raise ``EntryError`` naming ``where`` and the field when ``document`` breaks its version's entry schema."""
    from jsonschema.exceptions import best_match

    schema = ENTRY_VERSIONS[version]
    error = best_match(_validator(schema).iter_errors(document))
    if error is None:
        return
    message = " ".join(_shortened(error.message, error.instance).split())
    if len(message) > _MESSAGE_LIMIT:
        message = message[:_MESSAGE_LIMIT] + "…"
    raise EntryError(
        f"{where}: field {field_name(error.absolute_path)}: {message}; {remedy.replace('{schema}', schema)}"
    )
