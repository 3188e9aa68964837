"""The session recorder's resume rules, each provoked on purpose (no timing involved)."""

from __future__ import annotations

from pathlib import Path

import pytest

from motorlab.devices.registry import open_device
from motorlab.errors import DataExistsError, SessionError
from motorlab.protocol import compile_schedule, load_protocol, loads_protocol
from motorlab.recording import StudyLayout, read_manifest, sha256_file
from motorlab.session.seating import SeatingRecorder
from motorlab.session.simulate import run_session

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "tests" / "data" / "protocols" / "minimal.yaml"


@pytest.fixture()
def protocol():
    return load_protocol(MINIMAL)


def _run(protocol, study, plan, *, stop_after=None, **kw):
    recorder = SeatingRecorder.open(study, protocol, plan, device="sim:phenomenological", **kw)
    device = open_device("sim:phenomenological", participant=plan.participant, seed=1)

    class Stop(Exception):
        pass

    def on_trial(machine, data):
        if stop_after is not None and len(machine.completed) >= stop_after:
            raise Stop

    try:
        run_session(protocol, recorder, device, device_name="sim:phenomenological",
                    on_trial=on_trial)  # fmt: skip
    except Stop:
        pass
    finally:
        recorder.close()
    return recorder


def test_resume_continues_with_the_same_schedule_and_files(tmp_path, protocol):
    plan = compile_schedule(protocol, "P01", "A")
    _run(protocol, tmp_path, plan, stop_after=5)
    layout = StudyLayout(tmp_path)
    before = {p.path.name: sha256_file(p.path) for p in layout.iter_trial_files()}
    assert len(before) == 5
    with pytest.raises(DataExistsError, match="--resume"):
        SeatingRecorder.open(tmp_path, protocol, plan, device="sim:phenomenological")
    _run(protocol, tmp_path, plan, resume=True)
    manifest = read_manifest(layout.manifest_path("P01", "A"))
    assert manifest["status"] == "complete"
    runs = [t["run"] for t in manifest["trials"]]
    assert runs == list(range(1, len(runs) + 1))
    after = {p.path.name: sha256_file(p.path) for p in layout.iter_trial_files()}
    assert all(after[name] == digest for name, digest in before.items())
    assert any(e["type"] == "resume" for e in manifest["events"])


def test_a_file_linked_before_the_manifest_was_updated_is_adopted(tmp_path, protocol):
    plan = compile_schedule(protocol, "P02", "A")
    recorder = _run(protocol, tmp_path, plan, stop_after=3)
    # Simulate a crash between linking trial 3's file and replacing the manifest: drop the
    # manifest's last entry; the file stays, as it would have.
    manifest = recorder.manifest
    last = manifest["trials"].pop()
    recorder._save()
    # ... and a temporary file a crash mid-write leaves behind.
    temp = recorder.session_dir / ".sub-P02_ses-A_run-004_learning.mcap.abc.tmp"
    temp.write_bytes(b"partial")
    resumed = SeatingRecorder.open(tmp_path, protocol, plan, device="x", resume=True)
    resumed.close()
    entry = resumed.manifest["trials"][-1]
    assert entry["file"] == last["file"] and entry["sha256"] == last["sha256"]
    assert entry["adopted_after_crash"] is True
    assert not temp.exists()
    assert [t.run for t in resumed.completed_trials()] == [1, 2, 3]


def test_resume_refuses_another_protocol_or_schedule(tmp_path, protocol):
    plan = compile_schedule(protocol, "P03", "A")
    _run(protocol, tmp_path, plan, stop_after=2)
    edited = loads_protocol(MINIMAL.read_text().replace("seed: 7", "seed: 8"), filename="e.yaml")
    with pytest.raises(SessionError, match="another version of protocol"):
        SeatingRecorder.open(tmp_path, edited, compile_schedule(edited, "P03", "A"), device="x",
                             resume=True)  # fmt: skip
    other_seed = compile_schedule(protocol, "P03", "A", seed=99)
    with pytest.raises(SessionError, match="schedule differs"):
        SeatingRecorder.open(tmp_path, protocol, other_seed, device="x", resume=True)


def test_force_sets_the_old_session_aside_instead_of_deleting_it(tmp_path, protocol):
    plan = compile_schedule(protocol, "P04", "A")
    _run(protocol, tmp_path, plan, stop_after=2)
    SeatingRecorder.open(tmp_path, protocol, plan, device="x", force=True).close()
    kept = list((tmp_path / "sub-P04" / ".replaced").glob("ses-A-*/*.mcap"))
    assert len(kept) == 2
    # the set-aside copy is not data of the study
    assert [p.path for p in StudyLayout(tmp_path).iter_trial_files()] == []
    with pytest.raises(SessionError, match="exclude each other"):
        SeatingRecorder.open(tmp_path, protocol, plan, device="x", force=True, resume=True)


def test_an_unlisted_file_that_is_not_this_sessions_next_trial_is_refused(tmp_path, protocol):
    # Hostile resume: a file of another participant's session put where the next run's file
    # would be (its name says P06, run 3; its metadata says P07).
    plan = compile_schedule(protocol, "P06", "A")
    recorder = _run(protocol, tmp_path, plan, stop_after=3)
    lost = recorder.manifest["trials"].pop()
    recorder._save()
    other = _run(protocol, tmp_path / "other", compile_schedule(protocol, "P07", "A"),
                 stop_after=3)  # fmt: skip
    planted = recorder.session_dir / lost["file"]
    planted.write_bytes((other.session_dir / other.manifest["trials"][2]["file"]).read_bytes())
    with pytest.raises(SessionError, match=r"does not list, and not run 3 of participant P06"):
        SeatingRecorder.open(tmp_path, protocol, plan, device="x", resume=True)
    assert len(read_manifest(recorder.manifest_path)["trials"]) == 2  # nothing was written


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("file", "../../../elsewhere.mcap", r"trials\[1\].file: expected 'sub-P08_ses-A_run-0002"),
        ("file", "sub-P08_ses-A_run-0003_learning.mcap", r"trials\[1\].file: expected"),
        ("run", 7, r"trials\[1\].run: expected 2, found 7"),
    ],
)
def test_a_manifest_entry_naming_another_file_or_run_is_refused(
    tmp_path, protocol, field, value, message
):
    # Hostile manifest: a resume never follows a path or run number the manifest makes up.
    plan = compile_schedule(protocol, "P08", "A")
    recorder = _run(protocol, tmp_path, plan, stop_after=3)
    recorder.manifest["trials"][1][field] = value
    recorder._save()
    with pytest.raises(SessionError, match=message):
        SeatingRecorder.open(tmp_path, protocol, plan, device="x", resume=True)
