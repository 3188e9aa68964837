"""The protocol file's JSON Schema, generated from the models (``data_schema/protocol.schema.json``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Union

from pydantic import TypeAdapter

from motorlab.protocol.models import FORMAT_VERSION, ProtocolFile
from motorlab.tasks.reaching.protocol import ReachingProtocolFile

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "data_schema" / "protocol.schema.json"


def protocol_json_schema() -> dict:
    """JSON Schema (draft 2020-12) of protocol format version 1.

    A protocol is one of two documents, told apart by ``task``: a resonance protocol (no
    ``task``, or ``task: resonance``) or a reaching protocol (``task: reaching``).  Each refuses
    the other's keys, so exactly one of them matches a valid file.
    """
    schema = TypeAdapter(Union[ProtocolFile, ReachingProtocolFile]).json_schema()  # noqa: UP007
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


if __name__ == "__main__":  # python -m motorlab.protocol.schema  regenerates the committed file
    SCHEMA_PATH.write_text(schema_text())
    print(f"wrote {SCHEMA_PATH.name}")
