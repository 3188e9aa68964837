"""The manifest's text, made from parts encoded once (:class:`ManifestText`): the bytes
``write_manifest_atomic`` writes (the reference: ``json.dumps(indent=2, ensure_ascii=False)``
of the standard library), after every save of a session and after changes made in place."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from motorlab.devices.registry import open_device
from motorlab.errors import RecordingError
from motorlab.protocol import compile_schedule, load_protocol
from motorlab.recording import StudyLayout, read_manifest, read_trial
from motorlab.session.recorder import ManifestText
from motorlab.session.seating import SeatingRecorder
from motorlab.session.simulate import run_session

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "tests" / "data" / "protocols" / "minimal.yaml"


def _reference(manifest) -> str:
    return json.dumps(manifest, indent=2, ensure_ascii=False) + "\n"


def test_every_save_of_a_session_writes_the_standard_librarys_bytes(tmp_path):
    protocol = load_protocol(MINIMAL)
    plan = compile_schedule(protocol, "P01", "A")
    recorder = SeatingRecorder.open(tmp_path, protocol, plan, device="sim:phenomenological")
    device = open_device("sim:phenomenological", participant="P01", seed=1)
    path = StudyLayout(tmp_path).manifest_path("P01", "A")
    seen = []

    def on_trial(machine, data):
        text = path.read_text(encoding="utf-8")
        assert text == _reference(json.loads(text))
        seen.append(len(json.loads(text)["trials"]))

    try:
        run_session(protocol, recorder, device, device_name="sim:phenomenological",
                    on_trial=on_trial)  # fmt: skip
        recorder.note({"type": "note", "text": "Ölçüm — a note with non-ASCII text"})
    finally:
        recorder.close()
    assert seen == list(range(1, len(seen) + 1)) and len(seen) > 2
    text = path.read_text(encoding="utf-8")
    assert text == _reference(read_manifest(path))
    # and each trial file's schedule attachment is the plan, as before it was encoded once
    first = next(StudyLayout(tmp_path).iter_trial_files()).path
    attached = read_trial(first).attachments["schedule.json"]
    assert attached == json.dumps(plan.to_dict(), indent=1).encode("utf-8")


def test_changes_made_in_place_between_saves_are_written():
    entry = {"run": 1, "systems": ["a"], "ticks": 5000}
    manifest = {"format": "x/1", "schedule": {"n": [1, 2, {"k": None}]}, "trials": [entry],
                "events": [], "extra": {}}  # fmt: skip
    text = ManifestText()
    assert text(manifest) == _reference(manifest)
    entry["ticks"] = 5001
    entry["systems"].append("b")
    manifest["schedule"]["n"][2]["k"] = "é"
    manifest["events"].append({"type": "operator", "text": "x"})
    manifest["trials"].append(dict(entry, run=2))
    assert text(manifest) == _reference(manifest)
    manifest["trials"] = []
    manifest["new"] = [[], {}, [1.5, True, None]]
    assert text(manifest) == _reference(manifest)
    assert text({}) == _reference({})


@pytest.mark.parametrize("bad", [math.nan, math.inf, object()])
def test_a_value_json_cannot_hold_is_a_recording_error(tmp_path, bad):
    protocol = load_protocol(MINIMAL)
    plan = compile_schedule(protocol, "P01", "A")
    recorder = SeatingRecorder.open(tmp_path, protocol, plan, device="sim:phenomenological")
    try:
        before = recorder.manifest_path.read_bytes()
        recorder.manifest["criterion"] = {"value": bad}
        with pytest.raises(RecordingError, match="manifest is not JSON-serialisable"):
            recorder.end("complete")
        assert recorder.manifest_path.read_bytes() == before  # the old manifest stays
    finally:
        recorder.close()
