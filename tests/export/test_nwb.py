"""``motorlab export --to nwb``: the NWB files pass the NWB team's checker, read back with pynwb
to exactly what ``read_trial`` and the session manifests hold, and the export is as careful as
the others (verified trials only, complete or absent).

Reference: every expected value here comes from the study itself, read with the recording
room's ``read_trial`` and the session manifests as JSON; the files are read back with pynwb
(not with the code under test), and judged by nwbinspector (the NWB team's best-practice
checker, in the test extra).
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from _cli import motorlab, motorlab_in_process
from export.conftest import export_study, interrupt_held_export, nwb_findings

from motorlab.errors import ExportError
from motorlab.recording import StudyLayout, TrialRecord, read_trial, sha256_file, write_trial

pynwb = pytest.importorskip("pynwb")


def _sibling(name: str):
    """The test module ``name`` beside this one (its cases are run here on NWB exports)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_nwb_{name}", Path(__file__).with_name(
        f"{name}.py"))  # fmt: skip
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


verify = _sibling("test_verify")
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

#: What a lab adds to participants.tsv for an archive (BIDS column names and values).
SUBJECT_COLUMNS = {"P01": ("homo sapiens", "F", "34"), "P02": ("homo sapiens", "male", "89+")}


def _with_subject_columns(study: Path, folder: Path) -> Path:
    copy = folder / "study"
    shutil.copytree(study, copy, symlinks=True)
    table = copy / "participants.tsv"
    lines = table.read_text().splitlines()
    out = [lines[0] + "\tspecies\tsex\tage"]
    for line in lines[1:]:
        pid = line.split("\t")[0].removeprefix("sub-")
        out.append(line + "\t" + "\t".join(SUBJECT_COLUMNS[pid]))
    table.write_text("\n".join(out) + "\n")
    return copy


def _nwb_files(out: Path) -> list[Path]:
    return sorted(out.rglob("*.nwb"))


@pytest.fixture(scope="module")
def cli_nwb(study, tmp_path_factory):
    """``study`` exported by ``motorlab export --to nwb`` with two workers: (folder, the run).
    The export without the subject columns, read back below and judged by the checker.  The
    command's main() in this process (the imports of a process cost seconds):
    test_a_reaching_session_without_a_clock_is_left_out_in_one_line runs the NWB export as a
    process."""
    out = tmp_path_factory.mktemp("cli-nwb") / "nwb"
    return out, motorlab_in_process("export", study, "--to", "nwb", "--out", out, "--jobs", "2")


@pytest.mark.parametrize("which", ["study", "reaching_study"])
def test_nwbinspector_finds_nothing_critical(request, tmp_path, which):
    study = request.getfixturevalue(which)
    # With the subject columns a lab fills in: no CRITICAL and no BEST_PRACTICE_VIOLATION.
    filled = _with_subject_columns(study, tmp_path)
    out = tmp_path / "nwb"
    result = export_study(filled, out, to="nwb", jobs=1)
    assert result.complete
    files = _nwb_files(out)
    assert len(files) == len(list(filled.glob("sub-*/ses-*")))
    for path in files:
        found = nwb_findings(path, validate=True)
        assert found == [], [(m.check_function_name, m.message) for m in found]
    # Without them nothing is made up, and the checker names exactly what the lab must add
    # (the study's: the command's export, which test_every_file_reads_back_as_the_study reads).
    if which == "study":
        bare, run = request.getfixturevalue("cli_nwb")
        assert run.returncode == 0, run.stderr
    else:
        bare = tmp_path / "bare"
        export_study(study, bare, to="nwb", jobs=1)
    assert len(_nwb_files(bare)) == len(files)
    for path in _nwb_files(bare):
        assert sorted(m.check_function_name for m in nwb_findings(path)) == [
            "check_subject_age", "check_subject_sex", "check_subject_species_exists",
        ]  # fmt: skip


def test_subject_fields_come_from_the_study_only():
    from motorlab.export.nwb import subject_fields

    assert subject_fields("P01", {}) == {
        "subject_id": "P01", "description": "A motorlab participant, by pseudonymous id.",
    }  # fmt: skip
    got = subject_fields("P01", {"species": "homo sapiens", "sex": "female", "age": "23.5"})
    assert (got["species"], got["sex"], got["age"]) == ("Homo sapiens", "F", "P23.5Y")
    got = subject_fields("P01", {"species": "n/a", "sex": "n/a", "age": "89+"})
    assert "species" not in got and got["sex"] == "U" and got["age"] == "P89Y/"


@pytest.mark.parametrize(
    "row, expected",
    [
        ({"species": "", "sex": "weird", "age": "-5"}, {"sex": "weird", "age": "-5"}),
        ({"species": "x" * 10_000, "sex": " F ", "age": "nan"},
         {"species": "X" + "x" * 9_999, "sex": "F", "age": "nan"}),
        ({"age": "P", "sex": "\u00e9"}, {"sex": "\u00e9", "age": "P"}),
        ({"age": "1e400"}, {"age": "1e400"}),
    ],
)  # fmt: skip
def test_hostile_subject_cells_go_through_as_written(row, expected):
    # A participants.tsv cell that is not a BIDS value is passed on as written (nwbinspector
    # then names it); nothing raises, nothing is replaced by a guess.
    from pynwb.file import Subject

    from motorlab.export.nwb import subject_fields

    got = subject_fields("P01", row)
    Subject(**got)
    assert {k: v for k, v in got.items() if k not in ("subject_id", "description")} == expected


@pytest.mark.parametrize(
    "created",
    [None, 12345, "not a time", "2026-01-01T00:00:00", "2026-13-01T00:00:00Z", "9" * 10_000],
)
def test_a_session_start_that_is_not_a_time_falls_back_to_the_first_trial(study, created):
    from motorlab.export.common import load_trial, scan_study
    from motorlab.export.nwb import session_start
    from motorlab.tasks.registry import export_views

    scan = scan_study(study, views=export_views())
    trials = [load_trial(t, scan.views) for t in scan.trials if t.seating == "B"]
    first = min(_utc(t.record.metadata["started_utc"]) for t in trials)
    assert session_start({"created_utc": created}, trials) == first
    assert session_start({"created_utc": "2026-01-01T00:00:00Z"}, trials).year == 2026
    with pytest.raises(ExportError, match="no session start time"):
        session_start({"created_utc": created}, [])


def test_event_fields_of_any_shape_become_columns(tmp_path):
    from motorlab.export.nwb_tables import _column_kind, _flat

    event = {"t_s": 0.5, "type": "safety", "timestamp": 3, "nested": {"a": [1, 2], "b": "x"},
             "objs": [{"a": 1}], "mixed": [1, "a"], "flag": True}  # fmt: skip
    flat = _flat(event)
    assert flat == {"timestamp": 3, "nested_a": [1, 2], "nested_b": "x", "objs": [{"a": 1}],
                    "mixed": [1, "a"], "flag": True}  # fmt: skip
    assert [_column_kind([flat[k], None]) for k in sorted(flat)] == [
        "text", "json", 2, "str", "json", "float",
    ]  # fmt: skip


# --------------------------------------------------------------------------- read back


def _utc(text: str) -> datetime:
    return datetime.fromisoformat(text)


def _read_back(study: Path, out: Path) -> int:
    """Compare every NWB file of ``out`` with the study; return the trials compared."""
    from pynwb import NWBHDF5IO

    from motorlab.export.nwb import MANUFACTURERS

    compared = 0
    for session in StudyLayout(study).find_sessions():
        manifest = json.loads(session.manifest_path.read_text())
        entries = {e["file"]: e for e in manifest["trials"]}
        nwb = (
            out
            / f"sub-{session.participant}"
            / (f"sub-{session.participant}_ses-{session.seating}_behavior.nwb")
        )
        files = sorted(StudyLayout(study).iter_trial_files(session.participant, session.seating),
                       key=lambda f: f.run)  # fmt: skip
        with NWBHDF5IO(str(nwb), "r") as io:
            f = io.read()
            assert f.session_start_time == _utc(manifest["created_utc"])
            assert f.subject.subject_id == session.participant
            protocol = f.protocol.encode("utf-8")
            import hashlib

            assert hashlib.sha256(protocol).hexdigest() == manifest["protocol"]["sha256"]
            assert manifest["protocol"]["sha256"] in f.experiment_description
            device = f.devices["haptic_device"]
            assert repr(manifest["device"]) in device.description
            # The manufacturer is the model's (Device.manufacturer is deprecated in NWB 2.9).
            assert device.manufacturer is None
            assert device.model.manufacturer == MANUFACTURERS[manifest["device"].split(":")[0]]
            trials = f.trials.to_dataframe()
            assert len(trials) == len(files)
            hand = f.acquisition["Position"].spatial_series["hand_position"]
            force = f.stimulus["commanded_force"]
            if hand.timestamps is not None:
                stamps = hand.timestamps[:]
                assert force.timestamps[:].tobytes() == stamps.tobytes()
            else:
                stamps = hand.starting_time + np.arange(hand.data.shape[0]) / hand.rate
            reaching = session.seating == "reach"
            names = ("x_m", "y_m") if reaching else ("x1_m", "y_m")
            forces = ("force_x_n", "force_y_n") if reaching else ("force_cmd_n", "force_y_n")
            at = 0
            for i, tf in enumerate(files):
                record = read_trial(tf.path)
                row = trials.iloc[i]
                entry = entries[tf.path.name]
                n = record.n_ticks
                assert (row["run"], row["kind"], row["ticks"]) == (tf.run, tf.kind, n)
                assert row["source_sha256"] == entry["sha256"] and bool(row["verified"])
                assert row["ticks"] == entry["ticks"]
                if reaching:
                    assert row["phase"] == entry["phase"]
                    assert row["direction_deg"] == entry["direction_deg"]
                    assert row["catch"] == (entry["catch"] or "")
                else:
                    systems = record.metadata["systems"]
                    assert [row["system"]] + ([row["catch_system"]] if len(systems) > 1
                                              else []) == entry["systems"]  # fmt: skip
                    assert row["system_k_n_per_m"] == systems[0]["k"]
                    if len(systems) > 1:
                        assert row["catch_G"] == systems[1]["G"]
                        assert row["switch_time_s"] == record.metadata["switch_time_s"]
                    assert (row["block"], row["position"]) == (
                        entry["block"] if entry["block"] is not None else -1,
                        entry["position"] if entry["position"] is not None else -1,
                    )
                # Samples: exactly the recorded float64 values.
                s = record.samples
                assert np.array_equal(
                    hand.data[at : at + n], np.column_stack([s[k] for k in names])
                )
                assert np.array_equal(force.data[at:at + n],
                                      np.column_stack([s[k] for k in forces]))  # fmt: skip
                # Timestamps: the trial's start plus its recorded tick times.
                expected = row["start_time"] + (s["t_s"] - s["t_s"][0])
                np.testing.assert_allclose(stamps[at : at + n], expected, rtol=0, atol=1e-9)
                if row["start_time_source"] == "started_utc":
                    offset = (_utc(entry["started_utc"]) - f.session_start_time).total_seconds()
                    assert row["start_time"] == pytest.approx(offset, abs=1e-6)
                rate = record.metadata["rate_hz"]
                assert row["stop_time"] == pytest.approx(expected[-1] + 1 / rate, abs=1e-9)
                # Events: each one in its type's table, at its tick, linked to this trial.
                for event in record.events:
                    table = f.events[event["type"]]
                    rows, ticks = table["trial"].data[:], table["tick"].data[:]
                    tick = round(event["t_s"] * rate)
                    hits = [j for j in range(len(rows)) if rows[j] == i and ticks[j] == tick]
                    assert hits, (tf.path.name, event)
                    assert table["timestamp"].data[hits[0]] == pytest.approx(
                        expected[min(tick, n - 1)], abs=1e-9
                    )
                at += n
                compared += 1
            assert at == hand.data.shape[0]
    return compared


def test_every_file_reads_back_as_the_study(study, cli_nwb):
    out, res = cli_nwb
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"exported 29 trials of {study} as nwb to {out} (3 files)"
    assert _read_back(study, out) == 29


def test_a_reaching_study_reads_back(reaching_study, tmp_path):
    out = tmp_path / "nwb"
    export_study(reaching_study, out, to="nwb", jobs=1)
    assert _read_back(reaching_study, out) == 7
    from pynwb import NWBHDF5IO

    with NWBHDF5IO(str(_nwb_files(out)[0]), "r") as io:
        f = io.read()
        go = f.events["go"]
        assert go["target_m"].data.shape == (7, 2)  # a list field became a 2-column array
        assert "reaching" in f.keywords[:]


def _paced_copy(study: Path, folder: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """A copy of ``study`` whose session sub-P01/ses-B is as a paced run records it: one
    loop timing row per tick, periods 0.6 to 1.4 times the nominal one; the manifest lists the
    rewritten files' checksums."""
    copy = verify._copy(study, folder)
    session = copy / "sub-P01" / "ses-B"
    manifest = json.loads((session / "session.json").read_text())
    rng = np.random.default_rng(5)
    periods = {}
    for entry in manifest["trials"]:
        path = session / entry["file"]
        record = read_trial(path)
        n = record.n_ticks
        timing = np.zeros(n, dtype=record.timing.dtype)
        timing["t_s"] = record.samples["t_s"]
        timing["period_s"] = (1 / record.metadata["rate_hz"]) * rng.uniform(0.6, 1.4, n)
        timing["busy_s"] = 1e-5
        paced = TrialRecord(record.samples, timing, record.events, record.metadata,
                            record.attachments, layout=record.layout)  # fmt: skip
        write_trial(path, paced, overwrite=True)
        entry["sha256"] = sha256_file(path)
        periods[entry["file"]] = timing["period_s"]
    (session / "session.json").write_text(json.dumps(manifest))
    return copy, periods


def test_paced_trials_keep_their_measured_tick_times(study, tmp_path):
    # The nominal t_s would put tick i at i / rate; the loop's recorded periods put it at
    # sum(period_s[1 : i + 1]), up to 40 % of a period away here, and that is what NWB gets.
    copy, periods = _paced_copy(study, tmp_path)
    out = tmp_path / "nwb"
    assert export_study(copy, out, to="nwb", jobs=1).complete
    from pynwb import NWBHDF5IO

    with NWBHDF5IO(str(out / "sub-P01" / "sub-P01_ses-B_behavior.nwb"), "r") as io:
        f = io.read()
        trials = f.trials.to_dataframe()
        stamps = f.acquisition["Position"].spatial_series["hand_position"].timestamps[:]
        loop = f.processing["misc"]["period"].data[:]
        at = 0
        for i, name in enumerate(sorted(periods)):
            p = periods[name]
            n = len(p)
            row = trials.iloc[i]
            assert row["tick_times"] == "measured loop periods"
            expected = row["start_time"] + np.concatenate([[0.0], np.cumsum(p[1:])])
            np.testing.assert_allclose(stamps[at : at + n], expected, rtol=0, atol=1e-12)
            nominal = row["start_time"] + np.arange(n) / row["rate_hz"]
            assert np.abs(stamps[at : at + n] - nominal).max() > 1e-4
            assert np.array_equal(loop[at : at + n], p)
            at += n
        assert np.all(np.diff(stamps) > 0)


def test_a_dropped_trial_s_safety_trip_is_in_the_session_log(study, tmp_path):
    # A trial stopped by a safety trip is never written: only the session manifest keeps its
    # events (as live.dropped_event writes them).  Entries that are not the recorder's (no
    # time, a time that is not one, not an object) are left out of the log.
    copy = _with_subject_columns(study, tmp_path)
    path = copy / "sub-P01" / "ses-B" / "session.json"
    manifest = json.loads(path.read_text())
    created = _utc(manifest["created_utc"])
    noted = (created + timedelta(seconds=5.25)).isoformat().replace("+00:00", "Z")
    dropped = {
        "utc": noted, "type": "trial_dropped", "run": 3,
        "kind": "catch", "reason": "safety", "ticks": 812,
        "events": [{"t_s": 1.62, "type": "safety", "reason": "force limit", "force_n": 9.1},
                   {"t_s": 1.62, "type": "abort", "reason": "safety"}],
    }  # fmt: skip
    manifest["events"] += [dropped, {"utc": "yesterday", "type": "pause"}, "junk",
                           {"type": "resume"}]  # fmt: skip
    path.write_text(json.dumps(manifest))
    out = tmp_path / "nwb"
    assert export_study(copy, out, to="nwb", jobs=1).complete
    nwb = out / "sub-P01" / "sub-P01_ses-B_behavior.nwb"
    from pynwb import NWBHDF5IO

    with NWBHDF5IO(str(nwb), "r") as io:
        events = io.read().events
        assert sorted(k for k in events if k.startswith("session_")) == [
            "session_created", "session_dropped_abort", "session_dropped_safety",
            "session_trial_dropped",
        ]  # fmt: skip
        row = events["session_trial_dropped"].to_dataframe().iloc[0]
        at = (_utc(dropped["utc"]) - created).total_seconds()
        assert row["timestamp"] == pytest.approx(at, abs=1e-9)
        assert (row["run"], row["reason"], row["ticks"]) == (3, "safety", 812)
        trip = events["session_dropped_safety"].to_dataframe().iloc[0]
        assert (trip["run"], trip["t_s"], trip["reason"], trip["force_n"]) == (
            3,
            1.62,
            "force limit",
            9.1,
        )
    assert nwb_findings(nwb) == []


# ------------------------------------------------------------------------------ hostile


def test_a_session_without_its_manifest_is_not_certified(study, tmp_path):
    verify.test_a_session_without_its_manifest_is_not_certified(study, tmp_path, "nwb")


def test_a_trial_from_another_study_is_never_certified(study, other_study, tmp_path):
    verify.test_a_trial_from_another_study_is_never_certified(study, other_study, tmp_path, "nwb")


def test_a_full_disk_leaves_nothing_under_the_final_name(full_disk):
    # Before the file was built in memory: HDF5's destructor tracebacks on stderr and exit 245.
    verify.test_a_full_disk_leaves_nothing_under_the_final_name(full_disk, "nwb")


#: The hostile studies of test_verify that it runs on one format only: here on NWB exports.
_ONE_FORMAT_CASES = (
    "test_a_manifest_entry_without_a_checksum_is_not_a_verification",
    "test_a_file_listed_but_missing_is_reported",
    "test_links_leaving_the_study_are_left_out",
    "test_a_huge_trial_file_is_refused_unread",
)
_DAMAGED_MANIFESTS = verify.test_a_damaged_manifest_verifies_nothing.pytestmark[0]


def _as_nwb(monkeypatch) -> None:
    """test_verify's export_study, made to export NWB whatever format the case names."""
    monkeypatch.setattr(verify, "export_study",
                        lambda *args, **kw: export_study(*args, **{**kw, "to": "nwb"}))  # fmt: skip


@pytest.mark.parametrize("case", _ONE_FORMAT_CASES)
def test_the_hostile_studies_of_the_other_exports(study, tmp_path, monkeypatch, case):
    _as_nwb(monkeypatch)
    getattr(verify, case)(study, tmp_path)
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("damage, why", _DAMAGED_MANIFESTS.args[1],
                         ids=_DAMAGED_MANIFESTS.kwargs["ids"])  # fmt: skip
def test_a_damaged_manifest_verifies_nothing(study, tmp_path, monkeypatch, damage, why):
    _as_nwb(monkeypatch)
    verify.test_a_damaged_manifest_verifies_nothing(study, tmp_path, damage, why)
    # The session whose every trial is left out has no file; the others do.
    out = tmp_path / "out"
    assert not (out / "sub-P01" / "sub-P01_ses-B_behavior.nwb").exists()
    assert (out / "sub-P01" / "sub-P01_ses-A_behavior.nwb").is_file()
    assert (out / "problems.csv").is_file()


def test_a_reaching_session_without_a_clock_is_left_out_in_one_line(reaching_study, tmp_path):
    # A reaching trial file carries no clock time: without its manifest's created_utc an NWB
    # file has no session_start_time, and inventing one would be worse than saying so.
    copy = verify._copy(reaching_study, tmp_path)
    (next(copy.glob("sub-*/ses-reach")) / "session.json").unlink()
    res = motorlab("export", copy, "--to", "nwb", "--out", tmp_path / "out", "--allow-unverified")
    # (--allow-unverified exits 0 whatever is left out, as for every format.)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines[-1] == "7 files left out (listed above)"
    left = [line for line in lines if line.startswith("left out ")]
    assert len(left) == 7 and all("no session start time" in line for line in left)
    assert _nwb_files(tmp_path / "out") == []


def test_bad_metadata_leaves_one_trial_out(reaching_study, tmp_path):
    copy = verify._copy(reaching_study, tmp_path)
    session = next(copy.glob("sub-*/ses-reach"))
    manifest = json.loads((session / "session.json").read_text())
    entry = manifest["trials"][2]
    path = session / entry["file"]
    record = read_trial(path)
    meta = dict(record.metadata, perturbation={"kind": "curl", "B_n_s_per_m": [["x", 1], [2, 3]]})
    write_trial(path, TrialRecord(record.samples, record.timing, record.events, meta,
                                  record.attachments, layout=record.layout), overwrite=True)  # fmt: skip
    entry["sha256"] = sha256_file(path)
    (session / "session.json").write_text(json.dumps(manifest))
    result = export_study(copy, tmp_path / "out", to="nwb", jobs=1)
    assert result.trials == 6
    ((name, why),) = verify._left_out(result).items()
    assert name.endswith(entry["file"])
    assert (
        why == "metadata ['perturbation']['B_n_s_per_m'][0][0]: expected a finite number, found 'x'"
    )


def test_an_unreadable_participants_table_leaves_ids_only(study, tmp_path):
    copy = verify._copy(study, tmp_path)
    (copy / "participants.tsv").unlink()
    verify._fifo(copy / "participants.tsv")
    result = export_study(copy, tmp_path / "out", to="nwb", jobs=1)
    assert result.trials == 29
    assert verify._left_out(result)["participants.tsv"].startswith(
        "not used, the subjects have ids only (not a regular file"
    )


def test_without_pynwb_the_cli_says_what_to_install(study, tmp_path, monkeypatch, capsys):
    # main() in this process, pynwb made unimportable (the export imports it when it starts)
    monkeypatch.setitem(sys.modules, "pynwb", None)
    out = tmp_path / "out"
    res = motorlab_in_process("export", study, "--to", "nwb", "--out", out, capsys=capsys)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        'error: NWB export needs pynwb: pip install "motorlab[nwb]"'
    ]
    assert not out.exists()
    with pytest.raises(ExportError, match=r"export format: .* found 'nbw'; did you mean 'nwb'"):
        export_study(study, out, to="nbw")


#: The CLI with the NWB file of the second session held until the test signals.
_HELD = """
import sys, time
from pathlib import Path
import motorlab.export.nwb as nwb
flag = Path(sys.argv[1])
original = nwb.build_nwbfile
def held(trials, *args):
    if trials[0].source.seating == "B":
        flag.write_text("held")
        time.sleep(120)
    return original(trials, *args)
nwb.build_nwbfile = held
sys.argv = ["motorlab", *sys.argv[2:]]
from motorlab.cli.main import main
main()
"""


def test_ctrl_c_mid_export_leaves_nothing(study, tmp_path):
    out = tmp_path / "nwb"
    flag = tmp_path / "flag"

    def staged():  # the first session's file is written, in the temporary folder
        staged = [p for p in tmp_path.iterdir() if p.name.startswith(".nwb.")]
        assert len(staged) == 1 and list(staged[0].rglob("*.nwb"))

    args = ["export", study, "--to", "nwb", "--out", out, "--jobs", "1"]
    code, err = interrupt_held_export(_HELD, flag, args, signal.SIGINT, staged=staged)
    assert code == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"export interrupted (SIGINT); {out} is as it was before"
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["flag"]
