"""Participant counts and output folders that no study has: one line on stderr, exit code 2,
before anything is written.

On the code before these bounds: ``power --participants 1:1000000000000`` (and a count of
99999999999, or a comma list holding 99999999999999) ended in a MemoryError traceback,
``simulate -n 1000000000000`` ran until killed building a million million participant ids,
and an output folder whose name passes NAME_MAX (255 bytes) ended ``run``, ``simulate``,
``export`` and ``demo`` in an ``OSError: [Errno 36] File name too long`` traceback (exit 1).
The limits are Linux's (NAME_MAX 255, PATH_MAX 4096 bytes) and ``motorlab.limits``'.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from _cli import motorlab_here
from hostile import corpus
from hostile.harness import run_motorlab

from motorlab.limits import MAX_PARTICIPANTS

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
#: A child still running after this is hung (or building 10^12 ids): killed, and the test fails.
HANG_S = 90.0
#: The refusal happens before any work: far below what the old code's children reached.
MAX_PEAK_MB = 300.0


def _one_line(code: int, err: str, flag: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2, err[-2000:]
    assert len(lines) == 1 and "Traceback" not in err, err[-2000:]
    assert lines[0].startswith(f"error: {flag}: "), lines[0]
    return lines[0]


# ------------------------------------------------------------------------- participant counts

HUGE = ["range-1e12", "comma-1e14", "count-1e11", "digits-4000"]


#: What the command may allocate (tracemalloc's peak) in this process to refuse a count.
MAX_ALLOCATED_MB = 30.0


@pytest.mark.parametrize("case", HUGE)
def test_power_refuses_a_huge_participant_count_in_bounded_time(case, capsys):
    args = ("power", SHORT, "--seating", "A", "--sims", "2",
            "--participants", corpus.PARTICIPANT_COUNTS[case])  # fmt: skip
    if case == HUGE[0]:  # as a user runs it: its time and peak memory as a process
        run = run_motorlab(*args, timeout_s=HANG_S)
        print(run.describe())
        assert not run.timed_out, run.describe()
        assert run.peak_rss_mb < MAX_PEAK_MB, run.describe()
        code, err = run.returncode, run.stderr
    else:  # main() in this process, stopped after HANG_S; its own allocations are measured
        import tracemalloc

        import motorlab.planning.calibrate
        import motorlab.planning.power  # noqa: F401  (imported before, not measured)

        tracemalloc.start()
        try:
            code, _, err = motorlab_here(*args, capsys=capsys, timeout_s=HANG_S)
            peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
        finally:
            tracemalloc.stop()
        assert peak_mb < MAX_ALLOCATED_MB, peak_mb
    line = _one_line(code, err, "--participants")
    assert f"at most {MAX_PARTICIPANTS} participants" in line
    assert len(line) < 300  # the 4000 digits are not echoed back


@pytest.mark.parametrize("case", ["step-0", "negative", "not-a-number"])
def test_power_refuses_a_malformed_participant_range(case, capsys):
    code, _, err = motorlab_here(
        "power", SHORT, "--seating", "A", f"--participants={corpus.PARTICIPANT_COUNTS[case]}",
        capsys=capsys,
    )  # fmt: skip
    assert "expected a count, A:B, A:B:STEP" in _one_line(code, err, "--participants")


def test_the_participant_bound_is_inclusive():
    from motorlab.errors import UsageError
    from motorlab.planning.power import parse_participants

    assert parse_participants(str(MAX_PARTICIPANTS)) == [MAX_PARTICIPANTS]
    assert parse_participants(f"{MAX_PARTICIPANTS - 4}:{MAX_PARTICIPANTS}:2")[-1] == 1000
    with pytest.raises(UsageError, match=f"found {MAX_PARTICIPANTS + 1}"):
        parse_participants(f"2:{MAX_PARTICIPANTS + 1}")


@pytest.mark.parametrize(
    "args",
    [
        ("simulate", SHORT, "-n", "1000000000000", "--out", "{tmp}/study"),
        ("simulate", SHORT, "-n", str(MAX_PARTICIPANTS + 1), "--out", "{tmp}/study"),
        ("demo", "--participants", "1000000000000", "--out", "{tmp}/demo"),
    ],
    ids=["simulate-1e12", "simulate-1001", "demo-1e12"],
)
def test_simulate_and_demo_refuse_a_huge_participant_count(args, tmp_path):
    run = run_motorlab(*(str(a).format(tmp=tmp_path) for a in args), timeout_s=HANG_S)
    print(run.describe())
    assert not run.timed_out, run.describe()
    assert "at most 1000 participants" in _one_line(run.returncode, run.stderr, "--participants")
    assert run.peak_rss_mb < MAX_PEAK_MB, run.describe()
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- output folders


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """A small real study for export to read (so the refusal is the output's, not the input's);
    simulated by the function ``motorlab simulate`` runs (which the README's test runs)."""
    from motorlab.session.simulate import simulate_study

    out = tmp_path_factory.mktemp("bounded") / "study"
    simulate_study(SHORT, out, participants=1, jobs=1)
    return out


def _commands(study: Path, target: Path, tmp: Path) -> dict[str, tuple]:
    return {
        "run --data": (
            "run", SHORT, "-p", "P01", "-s", "A", "-d", "sim:adaptive", "--headless", "--fast",
            "--data", target,
        ),
        "run --token-file": (
            "run", SHORT, "-p", "P01", "-s", "A", "-d", "udp:127.0.0.1:9", "--headless",
            "--data", tmp / "study", "--token-file", target,
        ),
        "simulate --out": ("simulate", SHORT, "-n", "1", "--out", target),
        "export --out": ("export", study, "--to", "csv", "--out", target),
        "demo --out": ("demo", "--out", target),
    }  # fmt: skip


@pytest.mark.parametrize("where", sorted(corpus.OUTPUT_PATHS))
@pytest.mark.parametrize(
    "command", ["run --data", "run --token-file", "simulate --out", "export --out", "demo --out"]
)
def test_a_folder_the_file_system_cannot_hold_is_one_line(command, where, study, tmp_path, capsys):
    target = corpus.OUTPUT_PATHS[where](tmp_path)
    args = _commands(study, target, tmp_path)[command]
    code, _, err = motorlab_here(*args, capsys=capsys)
    line = _one_line(code, err, command.split()[1])
    assert ("NAME_MAX" if where.startswith("name") else "PATH_MAX") in line
    assert list(tmp_path.iterdir()) == []  # nothing written, not even the parents


def test_the_path_limits_are_inclusive(tmp_path):
    from motorlab.cli._common import check_output_path
    from motorlab.errors import UsageError

    check_output_path(tmp_path / ("x" * 255), "--out")  # NAME_MAX itself is allowed
    check_output_path(tmp_path / ("\u00e9" * 127), "--out")  # 254 bytes
    with pytest.raises(UsageError, match="256 bytes"):
        check_output_path(tmp_path / ("x" * 256), "--out")
    # PATH_MAX counts what is written below the folder too.
    room = 4096 - len(os.fsencode(str(tmp_path))) - 1
    deep = tmp_path.joinpath(*["d" * 99] * (room // 100))
    check_output_path(deep, "--out", below_bytes=4096 - len(os.fsencode(str(deep))))
    with pytest.raises(UsageError, match="PATH_MAX"):
        check_output_path(deep, "--out", below_bytes=4097 - len(os.fsencode(str(deep))))
    with pytest.raises(UsageError, match="NUL"):
        check_output_path(str(tmp_path) + "/a\0b", "--out")


def test_a_participant_id_past_name_max_is_one_line(tmp_path, capsys):
    # Already refused before these bounds (ids are at most 64 characters); kept as the
    # hostile-input case of the id that names two folders and every trial file.
    code, _, err = motorlab_here(
        "run", SHORT, "-p", "P" + "x" * 300, "-s", "A", "-d", "sim:adaptive", "--headless",
        "--fast", "--data", tmp_path / "study", capsys=capsys,
    )  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "participant id" in lines[0], err
    assert list(tmp_path.iterdir()) == []
