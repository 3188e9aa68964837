"""Crash safety: data files are linked into place, never replaced; manifests replace atomically."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap

import pytest

from motorlab.errors import DataExistsError, RecordingError
from motorlab.recording import (
    StudyLayout,
    is_temp_name,
    read_manifest,
    read_trial,
    sha256_file,
    write_manifest_atomic,
    write_trial,
)
from motorlab.recording.atomic import write_new_file


def _crash_during_write(tmp_path, step: str) -> None:
    """Run write_trial in a child process that dies (os._exit) at ``step``."""
    code = textwrap.dedent(
        f"""
        import os
        import numpy as np
        from motorlab.recording import TrialRecord, empty_samples, write_trial, StudyLayout
        samples = empty_samples(50)
        samples["t_s"] = np.arange(50) / 500
        real_link, real_unlink = os.link, os.unlink
        def die(*args, **kwargs):
            os._exit(9)
        if {step!r} == "link":
            os.link = die
        else:
            def link_then_die(src, dst):
                real_link(src, dst)
                os._exit(9)
            os.link = link_then_die
        path = StudyLayout({str(tmp_path)!r}).trial_path("P01", "1", 1, "learning")
        write_trial(path, TrialRecord(samples))
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 9, done.stderr


def test_crash_before_link_leaves_no_data_file_only_a_hidden_temp(tmp_path):
    _crash_during_write(tmp_path, "link")
    layout = StudyLayout(tmp_path)
    target = layout.trial_path("P01", "1", 1, "learning")
    assert not target.exists()
    assert list(layout.iter_trial_files()) == []
    assert list(target.parent.glob("*.mcap")) == []  # a naive scanner finds nothing either
    leftovers = list(layout.iter_temp_files())
    assert len(leftovers) == 1 and is_temp_name(leftovers[0].name)
    # The interrupted write did not block the retry.
    write_trial(target, read_trial_like())
    assert [f.path for f in layout.iter_trial_files()] == [target]


def test_crash_after_link_leaves_a_complete_file(tmp_path):
    _crash_during_write(tmp_path, "unlink")
    layout = StudyLayout(tmp_path)
    (found,) = layout.iter_trial_files()
    assert read_trial(found.path).n_ticks == 50


def read_trial_like():
    from motorlab.recording import TrialRecord, empty_samples

    return TrialRecord(empty_samples(1))


def test_link_race_never_replaces(tmp_path, monkeypatch):
    """If the target appears between the existence check and the link, the link refuses."""
    import motorlab.recording.atomic as atomic

    target = tmp_path / "t.mcap"
    real_link = atomic.os.link

    def racing_link(src, dst):
        target.write_bytes(b"someone else's data")
        return real_link(src, dst)

    monkeypatch.setattr(atomic.os, "link", racing_link)
    with pytest.raises(DataExistsError, match="appeared while writing"):
        write_new_file(target, b"mine")
    assert target.read_bytes() == b"someone else's data"
    assert [p.name for p in tmp_path.iterdir()] == ["t.mcap"]


def test_failed_write_cleans_its_temp_file(tmp_path, monkeypatch):
    import motorlab.recording.atomic as atomic

    def broken_link(src, dst):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(atomic.os, "link", broken_link)
    with pytest.raises(RecordingError, match="hard links"):
        write_new_file(tmp_path / "t.mcap", b"x")
    assert list(tmp_path.iterdir()) == []


def test_manifest_round_trip_and_atomic_replace(tmp_path):
    path = StudyLayout(tmp_path).manifest_path("P01", "2")
    write_manifest_atomic(path, {"version": 1, "completed": [{"run": 1, "sha256": "ab"}]})
    write_manifest_atomic(path, {"version": 1, "completed": [], "note": "é"})
    assert read_manifest(path) == {"version": 1, "completed": [], "note": "é"}
    assert [p.name for p in path.parent.iterdir()] == ["session.json"]
    assert path.read_text(encoding="utf-8").endswith("}\n")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b'{"a": 1,\n  "b": }', r"session.json:2:8: malformed manifest"),
        (b"[1, 2]", "must hold a JSON object, found list"),
        (b"\xff\xfe", "not UTF-8"),
    ],
)
def test_malformed_manifests_are_clear_errors(tmp_path, content, message):
    path = tmp_path / "session.json"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        read_manifest(path)


def test_manifest_errors(tmp_path):
    with pytest.raises(RecordingError, match="no manifest there"):
        read_manifest(tmp_path / "session.json")
    with pytest.raises(RecordingError, match="not JSON-serialisable"):
        write_manifest_atomic(tmp_path / "session.json", {"x": float("nan")})
    assert not (tmp_path / "session.json").exists()


def test_sha256_file(tmp_path):
    path = tmp_path / "blob"
    path.write_bytes(b"motorlab" * 1000)
    assert sha256_file(path) == hashlib.sha256(b"motorlab" * 1000).hexdigest()
    with pytest.raises(RecordingError, match="no such file"):
        sha256_file(tmp_path / "nope")


def test_manifest_content_is_plain_json(tmp_path):
    path = tmp_path / "m.json"
    write_manifest_atomic(path, {"b": 1, "a": [1, 2]})
    assert json.loads(path.read_text()) == {"b": 1, "a": [1, 2]}


def test_trial_write_into_existing_study_keeps_other_files(tmp_path):
    layout = StudyLayout(tmp_path)
    a = layout.trial_path("P01", "1", 1, "learning")
    b = layout.trial_path("P01", "1", 2, "learning")
    write_trial(a, read_trial_like())
    with pytest.raises(DataExistsError):
        write_trial(a, read_trial_like())
    write_trial(b, read_trial_like())
    assert [f.run for f in layout.iter_trial_files()] == [1, 2]
    assert read_trial(a).n_ticks == 1


def test_exclusive_lock_names_its_holder_and_dies_with_it(tmp_path):
    from motorlab.recording.atomic import ExclusiveLock, LockedError

    path = tmp_path / ".session.lock"
    code = textwrap.dedent(
        f"""
        import sys
        from motorlab.recording.atomic import ExclusiveLock
        lock = ExclusiveLock.acquire({str(path)!r})
        print("held", flush=True)
        sys.stdin.readline()
        """
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockedError, match=f"in use by process {holder.pid}") as info:
            ExclusiveLock.acquire(path)
        assert info.value.holder_pid == holder.pid
    finally:
        holder.kill()  # however the holder ends, the kernel releases its lock
        holder.wait()
    with ExclusiveLock.acquire(path) as lock:
        assert lock.held and path.read_text() == f"{os.getpid()}\n"
    assert not lock.held and path.exists()  # the file stays: removing it would race
    lock = ExclusiveLock.acquire(path)
    lock.release(remove=True)
    assert not path.exists()
