"""The protocol files' JSON Schema, generated from the models (``data_schema/protocol.schema.json``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Union

from pydantic import TypeAdapter

from motorlab.protocol.models import FORMAT_VERSION
from motorlab.tasks.registry import BUILTIN, get_task

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "data_schema" / "protocol.schema.json"


def protocol_json_schema() -> dict:
    """JSON Schema (draft 2020-12) of protocol format version 1.

    A protocol is one document per task shipped with motorlab (:data:`BUILTIN`, in that order),
    told apart by ``task`` (none: ``resonance``).  Each refuses the others' keys, so exactly one
    of them matches a valid file.  Tasks installed from other packages publish their own.
    """
    models = tuple(get_task(name).protocol_file_model() for name in BUILTIN)
    schema = TypeAdapter(Union[models]).json_schema()  # noqa: UP007
    one_of = schema.pop("anyOf")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"motorlab-protocol-v{FORMAT_VERSION}",
        "title": "motorlab protocol",
        "oneOf": one_of,
        **schema,
    }


def schema_text() -> str:
    """The schema as committed: indented JSON with a final newline."""
    return json.dumps(protocol_json_schema(), indent=2, sort_keys=False) + "\n"


if __name__ == "__main__":  # python -m motorlab.tasks.schema  regenerates the committed file
    SCHEMA_PATH.write_text(schema_text())
    print(f"wrote {SCHEMA_PATH.name}")
