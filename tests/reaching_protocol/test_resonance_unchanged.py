"""Resonance protocols are untouched by the ``task:`` field: same models, same schedules.

The golden file ``tests/data/resonance-schedules.json`` was written by this module's
``__main__`` from the code *before* protocols gained ``task:`` (commit message says so), so
it is a reference from outside the code under test.  Each entry holds the SHA-256 of the
compiled plan's canonical JSON (byte identity of the schedule), a readable summary (day,
trial counts, catch block orders) so a mismatch shows what moved, and the SHA-256 of the
resolved protocol model's JSON, so downstream code sees the same object too.

Regenerate (only for a deliberate change to resonance schedules)::

    python tests/reaching_protocol/test_resonance_unchanged.py
"""

from __future__ import annotations

import ast
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "resonance-schedules.json"
DATA = ROOT / "tests" / "data" / "protocols"
sys.path.insert(0, str(ROOT / "tests"))

from _protocols import timed_protocol  # noqa: E402

from motorlab.protocol import compile_schedule, loads_protocol  # noqa: E402


def _interrupt_protocol() -> str:
    """The protocol text of tests/session/test_interrupt.py, read without importing it."""
    tree = ast.parse((ROOT / "tests" / "session" / "test_interrupt.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "PROTOCOL":
            # PROTOCOL = """...""" % {"ramp": RAMP_S}; RAMP_S is 0.08 there.
            return ast.literal_eval(node.value.left) % {"ramp": 0.08}
    raise LookupError("PROTOCOL not found in tests/session/test_interrupt.py")


def _sources() -> dict[str, str]:
    with tempfile.TemporaryDirectory() as tmp:
        timed = {
            f"timed-{s}-of-{d}": timed_protocol(Path(tmp), s, d).read_text()
            for s, d in ((5, 12), (15, 25))
        }
    return {
        "erdogan2014-resonance": (ROOT / "protocols" / "erdogan2014-resonance.yaml").read_text(),
        "minimal": (DATA / "minimal.yaml").read_text(),
        "short": (DATA / "short.yaml").read_text(),
        "interrupt-test": _interrupt_protocol(),
        **timed,
    }


#: protocol -> (participants, seatings, user seeds)
CASES = {
    "erdogan2014-resonance": (("P01", "P02", "P07"), ("S1", "S4", "S6"), (0, 5)),
    "minimal": (("P01", "P02", "P03"), ("A", "B"), (0, 3)),
    "short": (("P01", "X9"), ("A",), (0, 1)),
    "interrupt-test": (("P01",), ("A",), (0,)),
    "timed-5-of-12": (("P01", "P04"), ("S2",), (0,)),
    "timed-15-of-25": (("P03",), ("S5",), (2,)),
}


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


#: Fields the resonance models gained on purpose after the golden file was written (the fade-in
#: and the force-step bound of the safety section, the trial-validity section); the model hash
#: leaves them out, so it still shows that nothing else moved.
ADDED_FIELDS = frozenset({"ramp_up_s", "max_force_rate_n_per_s", "validity"})


def _without_added(value):
    if isinstance(value, dict):
        return {k: _without_added(v) for k, v in value.items() if k not in ADDED_FIELDS}
    if isinstance(value, list | tuple):
        return type(value)(_without_added(v) for v in value)
    return value


def _model_sha(protocol) -> str:
    """SHA-256 of the model's JSON (pydantic's own serialiser), the added fields left out."""
    from pydantic_core import to_json

    return hashlib.sha256(to_json(_without_added(protocol.model_dump()))).hexdigest()


def record() -> dict:
    """The golden record of every case, from the code as it is now."""
    out: dict = {}
    for name, text in _sources().items():
        protocol = loads_protocol(text, filename=f"{name}.yaml")
        participants, seatings, seeds = CASES[name]
        entry: dict = {"protocol_model_sha256": _model_sha(protocol), "plans": {}}
        for participant in participants:
            for seating in seatings:
                for seed in seeds:
                    plan = compile_schedule(protocol, participant, seating, seed=seed)
                    canonical = json.dumps(plan.to_dict(), sort_keys=True)
                    entry["plans"][f"{participant}/{seating}/seed{seed}"] = {
                        "plan_sha256": _sha(canonical),
                        "day": plan.day,
                        "learning": len(plan.learning),
                        "catch": len(plan.catch),
                        "block_orders": [" ".join(b) for b in plan.block_orders],
                    }
        out[name] = entry
    return out


@pytest.fixture(scope="module")
def now() -> dict:
    return record()


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def test_golden_covers_every_case(golden):
    assert set(golden) == set(CASES)
    assert sum(len(e["plans"]) for e in golden.values()) >= 30


@pytest.mark.parametrize("name", list(CASES))
def test_resonance_schedules_are_byte_identical(name, now, golden):
    for key, expected in golden[name]["plans"].items():
        # The summary first, so a failure shows what changed, then the byte-level hash.
        got = now[name]["plans"][key]
        assert {k: v for k, v in got.items() if k != "plan_sha256"} == {
            k: v for k, v in expected.items() if k != "plan_sha256"
        }, f"{name} {key}"
        assert got["plan_sha256"] == expected["plan_sha256"], f"{name} {key}"


@pytest.mark.parametrize("name", list(CASES))
def test_resonance_protocol_models_are_unchanged(name, now, golden):
    assert now[name]["protocol_model_sha256"] == golden[name]["protocol_model_sha256"], name


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(record(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN.relative_to(ROOT)}")
