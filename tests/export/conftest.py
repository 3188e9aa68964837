"""A small simulated study of two protocols (the short test protocol and the minimal one)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = ROOT / "tests" / "data" / "protocols"


@pytest.fixture(scope="session")
def study(tmp_path_factory) -> Path:
    from motorlab.session.simulate import simulate_study

    out = tmp_path_factory.mktemp("export") / "study"
    simulate_study(PROTOCOLS / "short.yaml", out, participants=2, seed=3, jobs=1)
    # A second protocol in the same study: sub-P01 gets a seating B of the minimal protocol.
    _minimal_seating_b(out, seed=3)
    return out


def _minimal_seating_b(out: Path, *, seed: int) -> None:
    """Simulate sub-P01's seating B of the minimal protocol (one block) into ``out``."""
    from motorlab.session.simulate import simulate_study

    simulate_study(PROTOCOLS / "minimal.yaml", out, participants=1, seatings=["B"], seed=seed,
                   blocks=1, jobs=1)  # fmt: skip


@pytest.fixture(scope="session")
def other_study(tmp_path_factory) -> Path:
    """Another study of the minimal protocol of :func:`study` (sub-P01, seating B), with
    another seed: its trial files have the names of the study's and other contents."""
    out = tmp_path_factory.mktemp("other") / "study"
    _minimal_seating_b(out, seed=11)
    return out


@pytest.fixture(scope="session")
def trials(study):
    """(TrialFile, TrialRecord) of every trial, read with the recording room's reader."""
    from motorlab.recording import StudyLayout, read_trial

    return [(f, read_trial(f.path)) for f in StudyLayout(study).iter_trial_files()]


@pytest.fixture(scope="session")
def reaching_study(tmp_path_factory) -> Path:
    """A small simulated reaching study: one participant, seven reaches over every phase kind
    of the test protocol (tests/data/protocols/reaching-small.yaml, cut short)."""
    from _reaching import SMALL, shortened

    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    folder = tmp_path_factory.mktemp("reaching")
    protocol = shortened(SMALL, folder, [2, 2, 1, 1, 1])
    out = folder / "study"
    simulate_reaching_study(protocol, out, participants=1, seed=3, jobs=1)
    return out


def nwb_findings(path: Path, *, validate: bool = False) -> list:
    """nwbinspector's CRITICAL and BEST_PRACTICE_VIOLATION messages on the NWB file ``path``
    (the checks below those are not run: their messages would be dropped).

    ``validate`` runs pynwb's schema validation first, as the checker does by default, and
    counts its messages as findings too: 70 % of the checker's CPU, so once per export (the
    other calls judge files whose schema a validated export of the same writer passed).
    """
    from nwbinspector import Importance, inspect_nwbfile

    serious = {Importance.CRITICAL, Importance.BEST_PRACTICE_VIOLATION}
    if validate:
        serious.add(Importance.PYNWB_VALIDATION)
    found = inspect_nwbfile(nwbfile_path=path, skip_validate=not validate,
                            importance_threshold=Importance.BEST_PRACTICE_VIOLATION)  # fmt: skip
    return [m for m in found if m.importance in serious]


@pytest.fixture(scope="session")
def csv_export(study, tmp_path_factory) -> tuple:
    """:func:`study` exported as CSV with two workers: (the folder, the ExportResult).  For
    tests that only read it."""
    out = tmp_path_factory.mktemp("csv") / "csv"
    return out, export_study(study, out, to="csv", jobs=2)


#: What a file may grow to in :func:`full_disk`'s child: less than any export of the study.
FULL_DISK_BYTES = 60_000


@pytest.fixture(scope="session")
def full_disk(study, tmp_path_factory) -> dict[str, tuple]:
    """``motorlab export`` of :func:`study` on a full disk: in each format, and ``--to mat
    --force`` over an earlier CSV export (``"forced"``), one after the other in one child
    whose files cannot grow past :data:`FULL_DISK_BYTES` (one interpreter, where a child each
    took five).  Name -> (the case's folder, with the export's ``out`` in it; the run; the
    files of ``out`` and their bytes before the run)."""
    from hostile.harness import run_motorlab_cases

    base = tmp_path_factory.mktemp("full-disk")
    folders = {name: base / name for name in ("csv", "mat", "bids-motion", "forced", "nwb")}
    for folder in folders.values():
        folder.mkdir()
    export_study(study, folders["forced"] / "out", to="csv", jobs=1)
    before = {name: {p: p.read_bytes() for p in (folder / "out").rglob("*") if p.is_file()}
              for name, folder in folders.items()}  # fmt: skip
    cases = [
        ("export", study, "--to", "mat" if name == "forced" else name, "--out", folder / "out",
         "--jobs", "1", *(["--force"] if name == "forced" else []))
        for name, folder in folders.items()
    ]  # fmt: skip
    runs = run_motorlab_cases(cases, timeout_s=600, file_bytes=FULL_DISK_BYTES)
    return {name: (folder, run, before[name])
            for (name, folder), run in zip(folders.items(), runs, strict=True)}  # fmt: skip


def export_study(*args, **kwargs):
    """``motorlab.export.export_study`` with every installed task's export views, as
    ``motorlab export`` passes them (``views=`` given overrides them)."""
    from motorlab.export import export_study as run
    from motorlab.tasks.registry import export_views

    kwargs.setdefault("views", export_views())
    return run(*args, **kwargs)


def interrupt_held_export(held: str, flag: Path, args: list, sig, *, staged) -> tuple[int, str]:
    """Run ``python -c held FLAG ARGS`` (an export that writes ``flag`` once its first session
    is written, then waits), check ``staged()`` (the export's temporary folder) once the flag is
    there, send ``sig``, and return the exit code and stderr."""
    import subprocess
    import sys
    import time

    from _cli import ROOT

    proc = subprocess.Popen(
        [sys.executable, "-c", held, str(flag), *map(str, args)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        while not flag.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the export never reached the second session"
            time.sleep(0.05)
        staged()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err
