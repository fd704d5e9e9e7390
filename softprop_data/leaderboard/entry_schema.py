"""The published entry's JSON Schema (``schemas/leaderboard-entry-1.0.json``), checked with ``jsonschema``.

Every entry is checked against it wherever one comes in: an ``entries/*.json`` file that
``leaderboard import`` reads, a row that ``show`` or ``render`` reads back from a store, and an
entry before it is stored. A refusal names where the entry came from and the first field that
breaks the schema (``results.chamfer_mm``), on one line.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import Any

from softprop_data.errors import SchemaError
from softprop_data.format.schema import schema_directory
from softprop_data.leaderboard.errors import EntryError
from softprop_data.textio import load_json

__all__ = ["ENTRY_SCHEMA_FILE", "FILE_REMEDY", "check_entry_document", "field_name"]

ENTRY_SCHEMA_FILE = "leaderboard-entry-1.0.json"
_MESSAGE_LIMIT = 160


@functools.cache
def _validator() -> Any:
    import jsonschema

    document = load_json(schema_directory() / ENTRY_SCHEMA_FILE, what="leaderboard entry schema", error=SchemaError)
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


FILE_REMEDY = f"fix it to match schemas/{ENTRY_SCHEMA_FILE} or render it again"


def check_entry_document(document: Any, where: str, remedy: str = FILE_REMEDY) -> None:
    """Raise ``EntryError`` naming ``where`` and the field when ``document`` breaks the entry schema."""
    from jsonschema.exceptions import best_match

    error = best_match(_validator().iter_errors(document))
    if error is None:
        return
    message = " ".join(_shortened(error.message, error.instance).split())
    if len(message) > _MESSAGE_LIMIT:
        message = message[:_MESSAGE_LIMIT] + "…"
    raise EntryError(f"{where}: field {field_name(error.absolute_path)}: {message}; {remedy}")
