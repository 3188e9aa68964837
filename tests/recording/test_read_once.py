"""Whatever checksums a trial file decodes the bytes it checksummed: each file is read once.

The analyses of the three tasks, ``motorlab inspect``'s summary and the exports used to read a
file twice, once for its SHA-256 and once to decode it, so a file replaced between the two
reads would have been measured from other bytes than those its digest (checked against the
session manifest, and written to the results) describes.  Here every read of a trial file goes
through a counter (``read_regular_file``, which opens a trial file for the reader, and
``Path.read_bytes``), and the digest each of them reports is that of the file.
"""

from __future__ import annotations

import collections
import os
from pathlib import Path

import pytest
from _protocols import short_tracking_protocol

from motorlab.recording import StudyLayout, sha256_file

DATA = Path(__file__).resolve().parents[1] / "data" / "protocols"


@pytest.fixture
def reads(monkeypatch) -> collections.Counter:
    """Real path of each trial file read -> times read, through ``read_regular_file`` or
    ``Path.read_bytes`` (the tracking analysis checksummed a second read so)."""
    import motorlab.recording.reader as reader

    seen: collections.Counter = collections.Counter()
    real, read_bytes = reader.read_regular_file, Path.read_bytes

    def counted(path, **kwargs):
        seen[os.path.realpath(path)] += 1
        return real(path, **kwargs)

    def counted_bytes(path):
        if path.suffix == ".mcap":
            seen[os.path.realpath(path)] += 1
        return read_bytes(path)

    monkeypatch.setattr(reader, "read_regular_file", counted)
    monkeypatch.setattr(Path, "read_bytes", counted_bytes)
    return seen


@pytest.fixture(scope="module")
def resonance_study(tmp_path_factory) -> Path:
    """One participant of the minimal resonance protocol, both seatings, one block (read only)."""
    from motorlab.session.simulate import simulate_study

    study = tmp_path_factory.mktemp("read-once") / "study"
    simulate_study(DATA / "minimal.yaml", study, participants=1, blocks=1, seed=3, jobs=1)
    return study


def _trial_files(study: Path) -> dict[str, Path]:
    return {
        f.path.relative_to(study).as_posix(): f.path for f in StudyLayout(study).iter_trial_files()
    }


def _each_read_once(
    reads: collections.Counter, files: dict[str, Path], protocol_from: Path | None = None
) -> None:
    """Each file read once; ``protocol_from`` once more (the analyses read the protocol
    attached to the study's first trial before their workers start)."""
    assert files, "no trial file to read"
    want = {os.path.realpath(p): 1 for p in files.values()}
    if protocol_from is not None:
        want[os.path.realpath(protocol_from)] += 1
    assert dict(reads) == want


def _digests_are_the_files(digests: dict[str, str], files: dict[str, Path]) -> None:
    assert digests == {name: sha256_file(p) for name, p in files.items()}


def test_the_resonance_analysis_reads_each_trial_once(resonance_study, reads):
    from motorlab.analysis.batch import AnalysisOptions, analyze_study
    from motorlab.analysis.study import scan_study

    study = resonance_study
    files = _trial_files(study)
    reads.clear()
    results = analyze_study(study, options=AnalysisOptions(bootstrap=2), jobs=1)
    _each_read_once(reads, files, protocol_from=Path(scan_study(study).tasks[0].path))
    _digests_are_the_files(results.record.files_sha256, files)
    assert results.record.counts["catch_trials_analysed"] == results.record.counts["catch_trials"]


def test_the_reaching_analysis_reads_each_trial_once(tmp_path, reads):
    from _reaching import SMALL, shortened

    from motorlab.analysis.study import scan_study
    from motorlab.tasks.reaching.batch import ReachingOptions, analyze_reaching_study
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    study = tmp_path / "study"
    simulate_reaching_study(shortened(SMALL, tmp_path, [2, 2, 1, 1, 1]), study, participants=1,
                            seed=3, jobs=1)  # fmt: skip
    files = _trial_files(study)
    reads.clear()
    results = analyze_reaching_study(study, options=ReachingOptions(bootstrap=2), jobs=1)
    _each_read_once(reads, files, protocol_from=Path(scan_study(study).tasks[0].path))
    _digests_are_the_files(results.record["files"], files)


def test_the_tracking_analysis_reads_each_trial_once(tmp_path, reads):
    from motorlab.tasks import get_task
    from motorlab.tasks.tracking.analysis import TrackingOptions, analyze_tracking_study

    study = tmp_path / "study"
    protocol = short_tracking_protocol(tmp_path)
    get_task("tracking").simulate_study(protocol, study, participants=1, jobs=1)
    files = _trial_files(study)
    reads.clear()
    results = analyze_tracking_study(study, options=TrackingOptions(bootstrap=2))
    _each_read_once(reads, files)
    _digests_are_the_files(results.record["files"], files)
    assert results.problems.empty


def test_the_summary_and_the_export_read_each_trial_once(resonance_study, tmp_path, reads):
    from motorlab.export import export_study
    from motorlab.recording import summarize_trial
    from motorlab.tasks.registry import export_views

    study = resonance_study
    files = _trial_files(study)
    reads.clear()
    for name, path in files.items():
        assert summarize_trial(path).sha256 == sha256_file(path), name
    _each_read_once(reads, files)
    reads.clear()
    export_study(study, tmp_path / "csv", to="csv", views=export_views(), jobs=1)
    _each_read_once(reads, files)


def test_bytes_are_refused_as_their_file_would_be(resonance_study, monkeypatch):
    import motorlab.recording.reader as reader
    from motorlab.errors import CorruptFileError, RecordingError
    from motorlab.recording import read_trial_bytes, trial_from_bytes

    path = next(iter(_trial_files(resonance_study).values()))
    data = read_trial_bytes(path)
    assert trial_from_bytes(data, path).n_ticks > 0
    with pytest.raises(CorruptFileError, match=r"^x\.mcap: damaged trial file"):
        trial_from_bytes(data[: len(data) // 2], "x.mcap")
    monkeypatch.setattr(reader, "MAX_FILE_BYTES", len(data) - 1)
    with pytest.raises(RecordingError) as refused:
        trial_from_bytes(data, "x.mcap")
    assert str(refused.value) == (
        f"x.mcap: expected a trial file of at most {len(data) - 1} bytes, found {len(data)} bytes"
    )
