"""`motorlab simulate`: a study folder exactly as a real study writes it (the recording requirements)."""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from _cli import motorlab_in_process
from mcap.reader import make_reader

from motorlab.errors import SessionError
from motorlab.protocol import load_protocol
from motorlab.recording import SAMPLE_DTYPE, StudyLayout, read_manifest, read_trial, sha256_file
from motorlab.session.simulate import simulate_study

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
PROTOCOL = load_protocol(SHIPPED)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "study"
    # Two participants, the full catch session of two seatings (S1 is P01's first day).
    simulate_study(SHIPPED, out, participants=2, seatings=["S1", "S5"], seed=3)
    return out


def _official_samples(path: Path) -> tuple[np.ndarray, list]:
    """The samples and events of a trial file read by the official mcap reader.

    The container is parsed by mcap's own reader; the fixed-size CDR payloads (4-byte
    encapsulation header, then the packed fields) are decoded with numpy.  The messages are in
    log-time order, ties in the order of the file, as mcap's ``log_time_order=True`` gives them:
    read in the file's order and sorted (stably) by log time here, without the reader's heap of
    Python comparisons, half of its time.
    """
    messages = []
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            messages.append((message.log_time, channel.topic, message.data))
    messages.sort(key=lambda m: m[0])  # stable: equal log times keep the file's order
    payloads, events = [], []
    for _log_time, topic, data in messages:
        if topic == "/sample":
            payloads.append(data[4:])
        elif topic == "/events":
            events.append(json.loads(data))
    samples = np.frombuffer(b"".join(payloads), dtype=SAMPLE_DTYPE)
    return samples, events


def test_sessions_have_fifty_catch_trials_in_permuted_blocks(study):
    layout = StudyLayout(study)
    sessions = layout.find_sessions()
    assert {(s.participant, s.seating) for s in sessions} == {
        ("P01", "S1"), ("P01", "S5"), ("P02", "S1"), ("P02", "S5")
    }  # fmt: skip
    for session in sessions:
        manifest = read_manifest(session.manifest_path)
        assert manifest["status"] == "complete"
        blocks = defaultdict(list)
        for trial in manifest["trials"]:
            if trial["kind"] == "catch":
                blocks[trial["block"]].append(trial["systems"][-1])
        assert sorted(blocks) == list(range(1, 11))
        levels = sorted(PROTOCOL.seating(session.seating).levels)
        for order in blocks.values():
            assert sorted(order) == levels
        # the blocks recorded are the ones the schedule planned, in order
        planned = [list(b) for b in manifest["schedule"]["block_orders"]]
        assert [blocks[b] for b in sorted(blocks)] == planned
        kinds = [t["kind"] for t in manifest["trials"]]
        assert kinds.count("washout") == 9
        assert [t["run"] for t in manifest["trials"]] == list(range(1, len(kinds) + 1))


def test_every_file_reads_back_identically_through_both_readers(study):
    files = list(StudyLayout(study).iter_trial_files())
    assert len(files) > 250
    hashes = {}
    for session in StudyLayout(study).find_sessions():
        for trial in read_manifest(session.manifest_path)["trials"]:
            hashes[trial["file"]] = trial["sha256"]
    # Every file's hash; both readers on a seeded tenth of the files and on the first trial of
    # each kind in every session (the official reader is slow, a Python loop over the 10,000
    # to 20,000 messages of a file: it read a fifth, and all 99 files of the first session
    # before, for the same comparison).
    rng = np.random.default_rng(7)
    kinds_seen = set()
    for item in files:
        assert sha256_file(item.path) == hashes[item.path.name]
        first_of_kind = (item.participant, item.seating, item.kind) not in kinds_seen
        kinds_seen.add((item.participant, item.seating, item.kind))
        if not first_of_kind and rng.random() > 0.1:
            continue
        record = read_trial(item.path)
        samples, events = _official_samples(item.path)
        np.testing.assert_array_equal(record.samples, samples)
        assert [e["type"] for e in record.events] == [e["type"] for e in events]
        if item.kind == "catch":
            # 20 s at 500 Hz; the system switches at 10 s with the state carried over
            assert record.n_ticks == 10_000
            assert np.all(samples["system"][:5000] == 0) and np.all(samples["system"][5000:] == 1)
            assert any(e["type"] == "switch" and e["t_s"] == 10.0 for e in events)
            meta = record.metadata
            assert meta["switch_time_s"] == 10.0 and len(meta["systems"]) == 2
            assert set(record.attachments) == {"protocol.yaml", "schedule.json"}
        else:
            assert record.n_ticks == 5_000


def test_truth_covers_every_trial(study):
    with open(study / "truth.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["participant", "seating", "run", "kind", "system", "l0_hz",
                             "linf_hz", "tau_per_s"]  # fmt: skip
    assert len(rows) == len(list(StudyLayout(study).iter_trial_files()))
    catch = [r for r in rows if r["kind"] == "catch"]
    assert all(float(r["tau_per_s"]) > 0 for r in catch)
    assert {r["system"] for r in catch} == set(PROTOCOL.seating("S1").levels) | set(
        PROTOCOL.seating("S5").levels
    )


def test_participants_tsv_lists_everyone_with_their_seating_order(study):
    from motorlab.protocol import seating_order
    from motorlab.recording import read_participants

    rows = read_participants(study / "participants.tsv")
    assert set(rows) == {"P01", "P02"}
    for pid, row in rows.items():
        assert row["seating_order"] == " ".join(seating_order(PROTOCOL, pid))
        assert row["order_mode"] == "latin_square" and row["device"] == "sim:phenomenological"


def test_existing_study_is_never_overwritten(study):
    with pytest.raises(SessionError, match="never overwritten"):
        simulate_study(SHIPPED, study, participants=1, seatings=["S1"])


def _short_learning(folder: Path, trials: int) -> Path:
    """The shipped protocol with ``trials`` learning trials a day and no extensions (its
    systems, catch trials and rates unchanged), written into ``folder``."""
    import yaml

    doc = yaml.safe_load(SHIPPED.read_text(encoding="utf-8"))
    learning = doc["defaults"]["learning"]
    learning.update(trials_first_day=trials, trials_later_days=trials, max_extensions=0)
    learning["criterion"].update(window=trials, required=trials)
    path = folder / "short-learning.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def test_adaptive_participant_settles_then_follows_the_catch(tmp_path):
    # 4 learning trials instead of the first day's 40 (to 70 with extensions): the participant
    # settles within each catch trial's 10 s before the switch and keeps what it learned
    # between trials either way; the learning trials were three quarters of the test's CPU.
    out = tmp_path / "adaptive"
    protocol = _short_learning(tmp_path, 4)
    simulate_study(protocol, out, participants=1, seatings=["S1"], model="adaptive", blocks=1)
    catch_trials = 0
    low = PROTOCOL.system("low_nominal").fn_hz
    from motorlab.analysis import decimate, track_frequency

    for item in StudyLayout(out).iter_trial_files():
        if item.kind != "catch":
            continue
        catch_trials += 1
        record = read_trial(item.path)
        x, rate = decimate(np.ascontiguousarray(record.samples["x1_m"]), 500.0)
        t, f = track_frequency(x, rate, method="hilbert")
        before = np.nanmedian(f[(t > 7) & (t < 10)])
        after = np.nanmedian(f[(t > 17) & (t < 20)])
        catch = PROTOCOL.system(record.metadata["systems"][1]["name"]).fn_hz
        # settled within 5 % of the low nominal's resonance before the catch ...
        assert abs(before - low) / low < 0.05, (item.path.name, before)
        # ... and moved towards the catch system's resonance after it
        assert abs(after - catch) < 0.5 * abs(before - catch), (item.path.name, before, after)
    assert catch_trials == len(PROTOCOL.seating("S1").levels)  # one block: every level once


def test_simulate_cli(tmp_path, capsys):
    # the shipped seatings and systems with 2 learning trials: the command's path, not the
    # first day's 40 trials.  main() in this process: the command runs as a process of its
    # own, the resonance protocol's, in test_simulate_plan.py and test_simulate_interrupt.py.
    protocol = _short_learning(tmp_path, 2)
    args = ["simulate", str(protocol), "-n", "1", "--out", str(tmp_path / "s"), "--seating",
            "S2", "--blocks", "1"]  # fmt: skip
    out = motorlab_in_process(*args, capsys=capsys)
    assert out.returncode == 0, out.stderr
    assert "wrote 1 sessions" in out.stdout and (tmp_path / "s" / "truth.csv").exists()
    # the refusals: they come before anything starts
    again = motorlab_in_process(*args, capsys=capsys)
    assert again.returncode == 2 and again.stderr.startswith("error:")
    bad = motorlab_in_process(*args[:-4], "--seating", "S9", capsys=capsys)
    assert bad.returncode == 2 and "it has S1" in bad.stderr
