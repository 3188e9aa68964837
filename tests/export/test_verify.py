"""An export certifies only what it can verify, never writes over a study, and is complete or
absent.

Each test is a case where the export used to certify something it could not verify, or wrote
where it must not, or left a half-export under its final name; the comment names what the
code before this change did, measured on the same case.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import pandas as pd
import pytest
from _cli import motorlab, motorlab_in_process
from export.conftest import export_study, interrupt_held_export

from motorlab.errors import ExportError
from motorlab.export.common import MARKER_NAME, MAX_MANIFEST_BYTES

FORMATS = ("bids-motion", "csv", "mat")


def _copy(study: Path, folder: Path) -> Path:
    out = folder / "study"
    shutil.copytree(study, out, symlinks=True)
    return out


def _sessions(study: Path) -> list[Path]:
    return sorted(study.glob("sub-*/ses-*"))


def _left_out(result) -> dict[str, str]:
    return {p.file: p.problem for p in result.problems}


def _no_temp_left(folder: Path) -> None:
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []


# --------------------------------------------------------------------- verify, then certify


@pytest.mark.parametrize("to", FORMATS)
def test_a_session_without_its_manifest_is_not_certified(study, tmp_path, to):
    # Before: every trial of the session went out as genuine, no problem listed (0 problems).
    copy = _copy(study, tmp_path)
    session = copy / "sub-P02" / "ses-A"
    (session / "session.json").unlink()
    n = len(list(session.glob("*.mcap")))
    result = export_study(copy, tmp_path / "out", to=to, jobs=1)
    left_out = _left_out(result)
    assert len(left_out) == n and result.trials == 29 - n
    for name in left_out:
        assert name.startswith("sub-P02/ses-A/")
        assert left_out[name] == (
            "unverified: its session has no session manifest (session.json) to verify it against"
        )
    # Allowed: exported, and the export says which trials are unverified.
    allowed = export_study(copy, tmp_path / "allowed", to=to, jobs=1, allow_unverified=True)
    assert allowed.trials == 29 and allowed.problems == ()
    assert {p.file for p in allowed.unverified} == set(left_out)


def test_unverified_trials_are_marked_in_every_format(study, tmp_path):
    copy = _copy(study, tmp_path)
    (copy / "sub-P02" / "ses-A" / "session.json").unlink()
    bids = tmp_path / "bids"
    export_study(copy, bids, to="bids-motion", jobs=1, allow_unverified=True)
    sidecars = {
        p.name.split("_task-")[0] + "/" + p.name.split("_run-")[1][:4]: json.loads(p.read_text())
        for p in bids.rglob("*_motion.json")
    }
    assert {k for k, v in sidecars.items() if not v["SourceVerified"]} == {
        k for k in sidecars if k.startswith("sub-P02_ses-A")
    }
    checksums = pd.read_csv(bids / "sourcedata" / "motorlab" / "checksums.tsv", sep="\t")
    roles = checksums.groupby("role").size().to_dict()
    assert roles["trial, unverified"] == sum(k.startswith("sub-P02_ses-A") for k in sidecars)
    problems = pd.read_csv(bids / "sourcedata" / "motorlab" / "problems.tsv", sep="\t")
    assert set(problems["exported"]) == {"unverified"}

    mat = tmp_path / "mat"
    export_study(copy, mat, to="mat", jobs=1, allow_unverified=True)
    from scipy.io import loadmat

    data = loadmat(mat / "sub-P02_ses-A.mat")
    flags = {k: bool(v[0, 0]["verified"][0, 0]) for k, v in data.items() if k.startswith("run")}
    assert flags and not any(flags.values())
    data = loadmat(mat / "sub-P01_ses-A.mat")
    assert all(bool(v[0, 0]["verified"][0, 0]) for k, v in data.items() if k.startswith("run"))


@pytest.mark.parametrize("to", FORMATS)
def test_a_trial_from_another_study_is_never_certified(study, other_study, tmp_path, to):
    # Another study: the same protocol, another seed; its trial file is put in the place of
    # one of ours, once where the manifest lists ours and once where it lists nothing (the
    # last trial of a session that crashed before its manifest was updated).
    # Before: the second went out as genuine, no problem listed.
    other = other_study
    copy = _copy(study, tmp_path)
    session = copy / "sub-P01" / "ses-B"
    theirs = {p.name: p for p in (other / "sub-P01" / "ses-B").glob("*.mcap")}
    ours = sorted(p for p in session.glob("*.mcap") if p.name in theirs)
    replaced, unlisted = ours[0], ours[-1]
    assert replaced.read_bytes() != theirs[replaced.name].read_bytes()
    shutil.copyfile(theirs[replaced.name], replaced)
    shutil.copyfile(theirs[unlisted.name], unlisted)
    manifest = json.loads((session / "session.json").read_text())
    manifest["trials"] = [t for t in manifest["trials"] if t["file"] != unlisted.name]
    (session / "session.json").write_text(json.dumps(manifest))

    result = export_study(copy, tmp_path / "out", to=to, jobs=1)
    left_out = _left_out(result)
    base = "sub-P01/ses-B/"
    assert set(left_out) == {base + replaced.name, base + unlisted.name}
    assert "differs from the session manifest" in left_out[base + replaced.name]
    assert left_out[base + unlisted.name] == "unverified: not listed in its session manifest"
    # Allowing unverified trials never lets a refuted one through.
    allowed = export_study(copy, tmp_path / "allowed", to=to, jobs=1, allow_unverified=True)
    assert set(_left_out(allowed)) == {base + replaced.name}
    assert [p.file for p in allowed.unverified] == [base + unlisted.name]


def test_a_manifest_entry_without_a_checksum_is_not_a_verification(study, tmp_path):
    # Before: the checksum was compared only when the entry had one; this trial went out.
    copy = _copy(study, tmp_path)
    path = copy / "sub-P01" / "ses-A" / "session.json"
    manifest = json.loads(path.read_text())
    victim = manifest["trials"][3]
    del victim["sha256"]
    manifest["trials"][4]["sha256"] = "not a checksum"
    # Listed twice, with its own checksum and another: neither can be trusted.
    manifest["trials"].append(dict(manifest["trials"][5], sha256="0" * 64))
    path.write_text(json.dumps(manifest))
    result = export_study(copy, tmp_path / "out", to="csv", jobs=1)
    assert _left_out(result) == {
        f"sub-P01/ses-A/{manifest['trials'][i]['file']}":
            "unverified: its session manifest entry has no usable SHA-256"
        for i in (3, 4, 5)
    }  # fmt: skip


def test_a_file_listed_but_missing_is_reported(study, tmp_path):
    copy = _copy(study, tmp_path)
    gone = sorted((copy / "sub-P02" / "ses-A").glob("*.mcap"))[2]
    gone.unlink()
    result = export_study(copy, tmp_path / "out", to="csv", jobs=1)
    assert _left_out(result) == {
        f"sub-P02/ses-A/{gone.name}": "listed in the session manifest but not there"
    }


def _fifo(path: Path) -> None:
    os.mkfifo(path)


@pytest.mark.parametrize(
    "damage, why",
    [
        (lambda p: p.write_text('{"trials": [ {"file": '), "malformed JSON at line 1"),
        (lambda p: p.write_bytes(b'{"trials": "\xff\xfe"}'), "not UTF-8 text"),
        (lambda p: p.write_text('[{"file": "x", "sha256": "y"}]'), "expected a JSON object"),
        (lambda p: p.write_text('{"trials": {"file": "x"}}'), "'trials': expected a list"),
        (lambda p: p.write_text("[" * 100_000 + "]" * 100_000), "nested too deeply"),
        # Sparse: the size is declared, no disk is used; it is refused before it is read.
        (lambda p: os.truncate(p, MAX_MANIFEST_BYTES + 1), "at most"),
        # A FIFO would block a reader that opened it: it must not hang the export.
        (lambda p: (p.unlink(), _fifo(p)), "expected a regular session manifest, found a FIFO"),
        (lambda p: (p.unlink(), p.mkdir()), "expected a regular session manifest"),
    ],
    ids=["cut", "not-utf8", "list", "trials-not-list", "deep", "huge", "fifo", "folder"],
)
def test_a_damaged_manifest_verifies_nothing(study, tmp_path, damage, why):
    # Before: the manifest was listed as not usable, and its session's trials went out as
    # genuine anyway (the FIFO was skipped unread, so they went out with no problem at all).
    copy = _copy(study, tmp_path)
    session = copy / "sub-P01" / "ses-B"
    damage(session / "session.json")
    n = len(list(session.glob("*.mcap")))
    result = export_study(copy, tmp_path / "out", to="csv", jobs=1)
    left_out = _left_out(result)
    assert why in left_out.pop("sub-P01/ses-B/session.json")
    assert len(left_out) == n
    assert set(left_out.values()) == {"unverified: its session manifest is not usable"}
    assert result.trials == 29 - n


def test_links_leaving_the_study_are_left_out(study, tmp_path):
    # A trial file and a whole session that are links to copies outside the study, each with
    # the checksum its manifest lists.  Before: both went out as the study's own (0 problems).
    copy = _copy(study, tmp_path)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    trial = sorted((copy / "sub-P01" / "ses-A").glob("*.mcap"))[0]
    shutil.move(trial, outside / trial.name)
    trial.symlink_to(outside / trial.name)
    session = copy / "sub-P01" / "ses-B"
    shutil.move(session, outside / "ses-B")
    session.symlink_to(outside / "ses-B")
    # A link inside the study to one of its own files is a file of the study.
    inside = sorted((copy / "sub-P02" / "ses-A").glob("*.mcap"))[0]
    shutil.move(inside, copy / inside.name)
    inside.symlink_to(Path("..") / ".." / inside.name)
    result = export_study(copy, tmp_path / "out", to="csv", jobs=1)
    assert _left_out(result) == {
        f"sub-P01/ses-A/{trial.name}": "a link leading out of the study; left out",
        "sub-P01/ses-B": "a link leading out of the study; left out",
    }
    n_b = len(list((outside / "ses-B").glob("*.mcap")))
    assert result.trials == 29 - 1 - n_b


def test_a_huge_trial_file_is_refused_unread(study, tmp_path):
    copy = _copy(study, tmp_path)
    from motorlab.recording.reader import MAX_FILE_BYTES

    victim = sorted((copy / "sub-P02" / "ses-A").glob("*.mcap"))[1]
    os.truncate(victim, MAX_FILE_BYTES + 1)  # sparse: declared size only
    result = export_study(copy, tmp_path / "out", to="mat", jobs=1)
    assert _left_out(result) == {
        f"sub-P02/ses-A/{victim.name}": f"expected a trial file of at most {MAX_FILE_BYTES} "
        f"bytes, found {MAX_FILE_BYTES + 1} bytes"
    }


@pytest.mark.parametrize(
    "damage, why",
    [
        (lambda p: os.truncate(p, (16 << 20) + 1), "expected at most 16777216 bytes"),
        (lambda p: (p.unlink(), _fifo(p)), "not a regular file"),
        (lambda p: p.write_text("id\tx\nsub-P01\t1\n"), "expected a header starting with"),
    ],
    ids=["huge", "fifo", "bad-header"],
)
def test_a_participants_table_that_cannot_be_read_is_listed(study, tmp_path, damage, why):
    # Before: the FIFO blocked the export for ever; the huge table was read whole.
    copy = _copy(study, tmp_path)
    damage(copy / "participants.tsv")
    out = tmp_path / "ds"
    result = export_study(copy, out, to="bids-motion", jobs=1)
    assert result.trials == 29
    problem = _left_out(result)["participants.tsv"]
    assert problem.startswith("not used, the dataset has ids only") and why in problem
    assert str(copy) not in problem
    table = pd.read_csv(out / "participants.tsv", sep="\t")
    assert list(table.columns) == ["participant_id"]
    assert list(table["participant_id"]) == ["sub-P01", "sub-P02"]


def test_the_cli_exits_1_on_unverified_trials_and_0_when_allowed(study, tmp_path, capsys):
    # Before: exit 0 and no line about the session without a manifest.
    copy = _copy(study, tmp_path)
    (copy / "sub-P01" / "ses-B" / "session.json").unlink()
    res = motorlab("export", copy, "--to", "mat", "--out", tmp_path / "mat")
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    n = len(list((copy / "sub-P01" / "ses-B").glob("*.mcap")))
    assert lines[-1] == f"{n} files left out (listed above)"
    assert all(line.startswith("left out sub-P01/ses-B/") for line in lines[:-1])
    # main() in this process: test_nwb.py runs --allow-unverified as a process
    allowed = motorlab_in_process("export", copy, "--to", "mat", "--out", tmp_path / "allowed",
                                  "--allow-unverified", capsys=capsys)  # fmt: skip
    assert allowed.returncode == 0, allowed.stderr
    lines = allowed.stderr.strip().splitlines()
    assert lines[-1] == f"{n} trials exported unverified (listed above)"
    assert len([line for line in lines if line.startswith("unverified sub-P01/ses-B/")]) == n


# ---------------------------------------------------------------- --force and the output folder


def test_force_never_writes_over_a_study(study, tmp_path, capsys):
    # B: another study, three participants.  Before: `export A --out B --force` rewrote B's
    # participants.tsv (3 rows -> 2) and added its export files among B's recordings.
    other = _copy(study, tmp_path)
    table = other / "participants.tsv"
    rows = table.read_text().splitlines()
    table.write_text("\n".join([*rows, rows[-1].replace("P02", "P03", 1)]) + "\n")
    before = {p: p.read_bytes() for p in other.rglob("*") if p.is_file()}
    for to in FORMATS:
        with pytest.raises(ExportError, match="holds a motorlab study") as err:
            export_study(study, other, to=to, force=True)
        assert "\n" not in str(err.value)
    assert {p: p.read_bytes() for p in other.rglob("*") if p.is_file()} == before
    assert len(table.read_text().splitlines()) == 4
    _no_temp_left(tmp_path)
    # the command's main() in this process (the tests above run export as a process)
    args = ("export", study, "--to", "bids-motion", "--out", other, "--force")
    res = motorlab_in_process(*args, capsys=capsys)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        f"error: {other}: holds a motorlab study (session folders with manifests or trial "
        "files); an export never writes over a study, even with --force"
    ]
    # A single session folder of a study is a study too.
    lone = tmp_path / "lone"
    shutil.copytree(study / "sub-P01" / "ses-B", lone / "sub-P01" / "ses-B")
    with pytest.raises(ExportError, match="holds a motorlab study"):
        export_study(study, lone, to="csv", force=True)


def test_force_replaces_only_an_earlier_export(study, tmp_path):
    # Before: --force wrote into any folder, keeping what was there.
    folder = tmp_path / "documents"
    folder.mkdir()
    (folder / "thesis.tex").write_text("mine")
    with pytest.raises(ExportError, match="is not an earlier motorlab export"):
        export_study(study, folder, to="csv", force=True)
    assert [p.name for p in folder.iterdir()] == ["thesis.tex"]
    # An earlier export with a file of the user's added: not replaced either.
    out = tmp_path / "csv"
    export_study(study, out, to="csv", jobs=1)
    marker = json.loads((out / MARKER_NAME).read_text())
    assert "trials.csv" in marker["files"] and marker["to"] == "csv"
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ExportError, match=r"files the earlier export did not write \(first: notes"):
        export_study(study, out, to="csv", force=True)
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    export_study(study, out, to="bids-motion", jobs=1, force=True)
    assert (out / "dataset_description.json").is_file() and not (out / "trials.csv").exists()
    _no_temp_left(tmp_path)


def test_an_export_never_goes_inside_a_study(study, tmp_path):
    other = _copy(study, tmp_path)
    for out in (other / "exports" / "csv", other / "sub-P01" / "csv"):
        with pytest.raises(ExportError, match="lies inside the motorlab study"):
            export_study(study, out, to="csv", force=True)
    assert not (other / "exports").exists() and not (other / "sub-P01" / "csv").exists()


def test_the_current_folder_is_not_an_export_folder(study, tmp_path, monkeypatch):
    # Renamed into place, the export would swap the folder a shell is in for another.
    here = tmp_path / "empty"
    here.mkdir()
    monkeypatch.chdir(here)
    for out in (".", here, tmp_path):
        with pytest.raises(ExportError, match="must not be the current folder or hold it"):
            export_study(study, out, to="csv")
    assert list(here.iterdir()) == []
    export_study(study, "csv", to="csv", jobs=1)
    assert (here / "csv" / "trials.csv").is_file()


@pytest.mark.skipif(shutil.which("bids-validator-deno") is None,
                    reason="bids-validator-deno is in the test extra")  # fmt: skip
def test_a_bids_export_with_a_participant_left_out_still_validates(study, tmp_path):
    # Every trial of P02 left out (its one session has no manifest): participants.tsv lists
    # only the participants the dataset has, as the validator requires (with P02 listed and
    # no sub-P02 folder it reports PARTICIPANT_ID_MISMATCH, the error a reaching export had).
    copy = _copy(study, tmp_path)
    (copy / "sub-P02" / "ses-A" / "session.json").unlink()
    out = tmp_path / "ds"
    result = export_study(copy, out, to="bids-motion", jobs=1)
    assert result.trials == 22
    assert pd.read_csv(out / "participants.tsv", sep="\t")["participant_id"].tolist() == ["sub-P01"]
    run = subprocess.run(
        [shutil.which("bids-validator-deno"), str(out), "--format", "json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    errors = [i for i in json.loads(run.stdout)["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [] and run.returncode == 0, errors[:3]


# ------------------------------------------------------------------- complete or absent


@pytest.mark.parametrize("to", FORMATS)
def test_a_full_disk_leaves_nothing_under_the_final_name(full_disk, to):
    # Before (mat): a truncated sub-P01_ses-A.mat under its final name, and a traceback.
    folder, res, _ = full_disk[to]
    out = folder / "out"
    assert not res.timed_out and res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines == [f"error: {out}: cannot write the export (File too large); nothing was "
                     "written there"]  # fmt: skip
    assert not out.exists()
    _no_temp_left(folder)


def test_a_full_disk_keeps_the_earlier_export_when_forced(full_disk):
    folder, res, before = full_disk["forced"]
    out = folder / "out"
    assert before and (out / "trials.csv") in before
    assert not res.timed_out and res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    _no_temp_left(folder)


def test_an_output_folder_that_cannot_be_made_is_one_line(study, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / "export"
    res = motorlab_in_process("export", study, "--to", "csv", "--out", out, capsys=capsys)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"error: {out}: cannot write the export (Not a directory)"
    ]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_output_folder_is_one_line(study, tmp_path):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o555)
    try:
        res = motorlab("export", study, "--to", "mat", "--out", parent / "mat")
    finally:
        parent.chmod(0o755)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        f"error: {parent / 'mat'}: cannot write the export (Permission denied)"
    ]


#: Runs the CLI with the MAT writer of the second session held until the test signals: the
#: signal then arrives mid-export, whatever the machine's speed.
_HELD = """
import sys, time
from pathlib import Path
import motorlab.export.tabular as tabular
flag = Path(sys.argv[1])
original = tabular._trial_struct
calls = []
def held(trial):
    calls.append(trial)
    if trial.source.seating == "B":
        flag.write_text("held")
        time.sleep(120)
    return original(trial)
tabular._trial_struct = held
sys.argv = ["motorlab", *sys.argv[2:]]
from motorlab.cli.main import main
main()
"""


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_export_leaves_nothing(study, tmp_path, sig, code):
    # Before (SIGINT): a MAT export under --out that looked complete (files of the sessions
    # done, no sign of the interruption); SIGTERM ended the process with its files in place.
    out = tmp_path / "mat"
    flag = tmp_path / "flag"

    def staged():  # the first session's file is written: the export is under way
        staged = [p for p in tmp_path.iterdir() if p.name.startswith(".mat.")]
        assert len(staged) == 1 and list(staged[0].glob("*.mat"))

    args = ["export", study, "--to", "mat", "--out", out, "--jobs", "1"]
    returned, err = interrupt_held_export(_HELD, flag, args, sig, staged=staged)
    assert returned == code, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"export interrupted ({sig.name}); {out} is as it was before"
    )
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["flag"]


def test_an_interrupt_in_parallel_stops_the_workers_and_cleans_up(study, tmp_path):
    out = tmp_path / "bids"
    seen = []

    def progress(stage, done, total):
        seen.append(done)
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        export_study(study, out, to="bids-motion", jobs=2, progress=progress)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    assert seen[-1] == 3


def test_a_complete_export_says_what_it_wrote(csv_export):
    out, result = csv_export
    marker = json.loads((out / MARKER_NAME).read_text())
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*")
                   if p.is_file() and p.name != MARKER_NAME)  # fmt: skip
    assert marker["format"] == "motorlab-export/1" and marker["files"] == files
    assert result.files == len(files) and result.out == out
