"""data_schema/protocol.schema.json is generated from the models; it must not go stale."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
from ruamel.yaml import YAML

from motorlab.tasks.schema import SCHEMA_PATH, schema_text

ROOT = Path(__file__).resolve().parents[2]


def test_committed_schema_is_current():
    assert SCHEMA_PATH.read_text() == schema_text(), (
        "data_schema/protocol.schema.json is stale: run `python -m motorlab.protocol.schema`"
    )


def test_shipped_protocols_validate_against_the_schema():
    schema = json.loads(SCHEMA_PATH.read_text())
    for path in [*ROOT.glob("protocols/*.yaml"), ROOT / "tests/data/protocols/minimal.yaml"]:
        jsonschema.validate(YAML(typ="safe", pure=True).load(path.read_text()), schema)
