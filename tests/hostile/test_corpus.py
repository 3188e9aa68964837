"""The hostile-input corpus through the installed ``motorlab`` command.

Each input is refused with exit code 2 and one line on stderr (no traceback), within 2 s of
the child's start, and the child's own peak memory (``os.wait4``'s rusage) stays below
300 MB.  On the code before these bounds, the same inputs raised MemoryError, RecursionError
or TypeError tracebacks, hung (FIFO, billion laughs, 1.2 M keys), took gigabytes (zstd bomb,
/dev/zero) or validated ("ok" for 1e11 catch blocks).  The figures are printed (``-s``).

The 2 s and 300 MB bounds are the issue's.  The 2 s is asserted on the CPU time the child
used from its start (``os.wait4``'s rusage: user + system), which includes starting Python and
does not depend on how busy the machine is; its wall time is printed beside it and asserted
against a looser bound that still catches a hang.  Measured on an idle machine: about 1 s of
wall time and 0.3 s of CPU per child; with the test suite and other jobs sharing two cores,
wall times reached 4 s while the CPU times stayed under 0.8 s.

One input of each command path runs as a child of its own (:data:`OWN_CHILD`: the console
script from its start); the other inputs of that path run one after the other in one child
(:func:`hostile.harness.run_motorlab_cases`), each with its own exit code, output and figures,
its CPU time counted from that child's start.  One child a path instead of one an input took
the corpus and the device files from about 49 s of CPU to about 11 (analyze aside).
"""

from __future__ import annotations

import csv
import json
import shutil

import pytest
from hostile import corpus
from hostile.harness import ChildRun, run_motorlab, run_motorlab_cases

MAX_CPU_S = 2.0
#: Wall time from the child's start: generous, as the machine may be busy; a hang is far beyond.
MAX_WALL_S = 60.0
MAX_PEAK_MB = 300.0
#: A child still running after this is hung (a FIFO read blocks forever): kill it and fail.
HANG_S = 120.0


def _assert_refused(run: ChildRun, *, needle: str | None = None) -> None:
    print(run.describe())
    assert not run.timed_out, f"hung: {run.describe()}"
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2, run.stderr[-2000:]
    assert len(lines) == 1, run.stderr[-2000:]
    assert lines[0].startswith("error: ") and "Traceback" not in run.stderr
    if needle is not None:
        assert needle in lines[0], lines[0]
    assert run.cpu_s < MAX_CPU_S and run.wall_s < MAX_WALL_S, run.describe()
    assert run.peak_rss_mb < MAX_PEAK_MB, run.describe()


#: The input of each command path that runs as a child of its own, the console script from its
#: start (the others of the path share one child): the one most likely to hang or to grow.
OWN_CHILD = {"inspect": "zstd-bomb", "protocol validate": "fifo"}


def runs_of(command: tuple[str, ...], inputs: dict[str, tuple], own: str) -> dict[str, ChildRun]:
    """``motorlab COMMAND ARGS`` for each input (name -> ARGS): ``own`` as a child of its own,
    the others one after the other in one child; the timeout bounds each child."""
    shared = sorted(name for name in inputs if name != own)
    cases = [(*command, *inputs[name]) for name in shared]
    runs = dict(zip(shared, run_motorlab_cases(cases, timeout_s=HANG_S), strict=True))
    runs[own] = run_motorlab(*command, *inputs[own], timeout_s=HANG_S)
    return runs


# ---------------------------------------------------------------------------- inspect


@pytest.fixture(scope="module")
def inspected(tmp_path_factory) -> dict[str, ChildRun]:
    """``motorlab inspect`` of every hostile trial file and every path that is not a file."""
    folder = tmp_path_factory.mktemp("inspect")
    inputs = {name: (build(folder),) for name, build in corpus.TRIAL_FILES.items()}
    specials = folder / "specials"
    specials.mkdir()
    inputs |= {name: (build(specials),) for name, build in corpus.SPECIAL_FILES.items()}
    assert len(inputs) == len(corpus.TRIAL_FILES) + len(corpus.SPECIAL_FILES)
    return runs_of(("inspect",), inputs, OWN_CHILD["inspect"])


TRIAL_NEEDLES = {
    "huge-declared-chunk": "declares 1099511627776 uncompressed bytes, more than a trial can hold",
    "zstd-bomb": "uncompressed bytes, more than a trial can hold",
    "zstd-bomb-lying": "zstd data holds more than the declared",
    "deep-json-event": "event message 1 is 400000 bytes of JSON",
    "deep-json-event-small": "event message 1 is JSON nested more than 32 deep",
    "wrong-type-event": "event message 1 is not a trial event (expected a dict, found int)",
    "deep-json-metadata": "trial metadata 'systems' is JSON nested more than 32 deep",
    "wrong-type-json-keys": "_json_keys is not a list of names",
    "record-length-overflow": "claims 18446744073709551615 bytes",
    "chunk-record-overflow": "claims 18446744073709551607 bytes",
}


@pytest.mark.parametrize("name", sorted(corpus.TRIAL_FILES))
def test_inspect_refuses_each_hostile_trial_file(inspected, name):
    run = inspected[name]
    _assert_refused(run, needle=TRIAL_NEEDLES.get(name))
    assert "damaged trial file" in run.stderr


def test_salvage_does_not_take_a_declared_size_on_trust(tmp_path):
    # Salvage keeps what is intact before the lying chunk: the definitions, no ticks (before:
    # a MemoryError traceback from allocating the declared 1 TiB).  The command path of
    # --salvage: the first file as a child of its own, the second in a child of cases.
    first, second = (corpus.huge_declared_chunk, corpus.huge_declared_chunk_unindexed)
    own = run_motorlab("inspect", "--salvage", first(tmp_path), timeout_s=HANG_S)
    (shared,) = run_motorlab_cases([("inspect", "--salvage", second(tmp_path))], timeout_s=HANG_S)
    for run in (own, shared):
        print(run.describe())
        assert run.returncode == 0, run.stderr[-2000:]
        assert "ticks:       0 over" in run.stdout and "SALVAGED" in run.stdout
        assert run.cpu_s < MAX_CPU_S and run.wall_s < MAX_WALL_S, run.describe()
        assert run.peak_rss_mb < MAX_PEAK_MB, run.describe()


@pytest.mark.parametrize("name", sorted(corpus.SPECIAL_FILES))
def test_inspect_never_opens_a_path_that_is_not_a_regular_file(inspected, name):
    run = inspected[name]
    _assert_refused(run, needle="expected a regular trial file, found a")


# ------------------------------------------------------------------------- protocols

PROTOCOL_NEEDLES = {
    "billion-laughs": "values with aliases expanded",
    "deep-nesting": "nested at most 32 deep",
    "deep-block-nesting": "nested at most 32 deep",
    "many-keys": "expected a protocol file of at most 1000000 bytes, found 49200000 bytes",
    "many-keys-small": "values with aliases expanded",
    "blocks-1e11": "defaults.catch.blocks: expected a number <= 9999",
    "blocks-float-1e11": "defaults.catch.blocks: expected a number <= 9999",
    "trial-duration-1e12": "defaults.catch.trial_duration_s: expected a number <= 120",
    "learning-10000": "defaults.learning.trials_first_day: expected a number <= 9999",
    "session-10000": "seatings[0]: expected a session of at most 9999 trials",
    "haptic-1e9": "defaults.rates.haptic_hz: expected a number <= 2000",
    "force-50-unacknowledged": "safety.high_force_acknowledged: true, found 50 N",
}


@pytest.fixture(scope="module")
def validated(tmp_path_factory) -> dict[str, ChildRun]:
    """``motorlab protocol validate`` of every hostile protocol and of a FIFO."""
    folder = tmp_path_factory.mktemp("protocols")
    inputs = {name: (build(folder),) for name, build in corpus.PROTOCOLS.items()}
    inputs |= {name: (path,) for name, path in corpus.huge_counts(folder).items()}
    assert set(inputs) == set(PROTOCOL_NEEDLES)
    inputs["fifo"] = (corpus.fifo(folder, "protocol.yaml"),)
    return runs_of(("protocol", "validate"), inputs, OWN_CHILD["protocol validate"])


@pytest.mark.parametrize("name", sorted(PROTOCOL_NEEDLES))
def test_protocol_validate_refuses_each_hostile_protocol(validated, name):
    _assert_refused(validated[name], needle=PROTOCOL_NEEDLES[name])


def test_protocol_validate_never_opens_a_fifo(validated):
    run = validated["fifo"]
    _assert_refused(run, needle="expected a regular protocol file, found a FIFO")


# --------------------------------------------------------------------------- analyze


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """A simulated one-participant study of the short protocol (the good trials)."""
    from motorlab.session.simulate import simulate_study

    study = tmp_path_factory.mktemp("study") / "study"
    protocol = corpus.Path(__file__).resolve().parents[1] / "data" / "protocols" / "short.yaml"
    simulate_study(protocol, study, participants=1, jobs=1)
    return study


def test_analyze_lists_every_hostile_trial_file_in_problems_and_finishes(tmp_path, small_study):
    study = tmp_path / "study"
    shutil.copytree(small_study, study, symlinks=True)
    session = study / f"sub-{corpus.PARTICIPANT}" / f"ses-{corpus.SEATING}"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    manifest_path = session / "session.json"
    manifest = json.loads(manifest_path.read_text())
    builders = {**corpus.TRIAL_FILES, **corpus.ANALYSIS_BREAKERS}
    outside = corpus.small_record(run=1)
    from motorlab.recording import write_trial

    outside_path = scratch / "outside.mcap"
    write_trial(outside_path, outside)
    names = {}
    run = 100
    for name in [*sorted(builders), *sorted(corpus.SPECIAL_FILES), "outside-link"]:
        run += 1
        target = f"sub-{corpus.PARTICIPANT}_ses-{corpus.SEATING}_run-{run:04d}_learning.mcap"
        if name in builders:
            built = builders[name](scratch)
            built.rename(session / target)
        elif name == "outside-link":
            corpus.link_outside(session, outside_path, target)
        else:
            corpus.SPECIAL_FILES[name](session, target)
        names[target] = name
        # Listed in the manifest, as a trial written by a session would be: a listed FIFO is
        # what hung the analysis before (unlisted ones were skipped unseen).
        if name not in ("folder",):
            manifest["trials"].append({"file": target, "run": run, "kind": "learning"})
    manifest_path.write_text(json.dumps(manifest))

    out = tmp_path / "results"
    child = run_motorlab(
        "analyze", study, "--out", out, "--jobs", "1", "--bootstrap", "0", timeout_s=600
    )
    print(child.describe())
    assert not child.timed_out and child.returncode == 0, child.stderr[-3000:]
    assert "Traceback" not in child.stderr
    assert child.peak_rss_mb < MAX_PEAK_MB, child.describe()
    with (out / "problems.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    for target, name in names.items():
        mine = [r for r in rows if r["file"].endswith(target)]
        real = [r for r in mine if not r["problem"].startswith("not listed in session.json")]
        assert real, f"{name}: no problem row, found {mine}"
        problem = real[0]["problem"]
        if name in corpus.TRIAL_FILES:
            assert real[0]["error_type"] == "CorruptFileError", (name, real[0])
        elif name in corpus.ANALYSIS_BREAKERS:
            # The typed trial metadata refuses it while the file is read, naming the field.
            assert problem.startswith("trial metadata"), (name, problem)
            assert real[0]["error_type"] == "RecordingError", (name, real[0])
        elif name == "outside-link":
            assert "leading outside the study folder" in problem and "follow_links" in problem
        else:
            assert "never opened" in problem, (name, problem)
    with (out / "trials.csv").open() as fh:
        good = [r for r in csv.DictReader(fh) if r["excluded"] == "False"]
    assert good, "the good trials of the study were analysed too"


def test_analyze_reads_a_link_leaving_the_study_only_when_asked(tmp_path, small_study, capsys):
    from _cli import motorlab_here

    study = tmp_path / "study"
    shutil.copytree(small_study, study, symlinks=True)
    session = study / f"sub-{corpus.PARTICIPANT}" / f"ses-{corpus.SEATING}"
    first = sorted(session.glob("*_learning.mcap"))[0]
    moved = tmp_path / "elsewhere.mcap"
    shutil.move(first, moved)
    first.symlink_to(moved)
    # Both by the command's main() in this process (the test above runs analyze as a child of
    # its own, with its figures): what is checked here is which file is read.
    args = ("analyze", study, "-j", "1", "--bootstrap", "0", "--out")
    code, _out, err = motorlab_here(*args, tmp_path / "a", capsys=capsys)
    assert code == 0, err[-2000:]
    with (tmp_path / "a" / "problems.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["file"].endswith(first.name)]
    assert rows and "leading outside the study folder" in rows[0]["problem"]
    code, _out, err = motorlab_here(*args, tmp_path / "b", "--follow-links", capsys=capsys)
    assert code == 0, err[-2000:]
    with (tmp_path / "b" / "problems.csv").open() as fh:
        assert not [r for r in csv.DictReader(fh) if r["file"].endswith(first.name)]
