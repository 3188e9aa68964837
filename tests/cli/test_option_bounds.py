"""``--jobs``, ``--seed`` and ``--bootstrap`` out of bounds: one line on stderr, exit code 2.

On the code before these bounds: ``analyze STUDY -o OUT --bootstrap 20 -j 10000`` hung (the
local pool started 10000 workers on two cores; nothing capped it at the study's sessions);
a negative ``--seed`` ended ``protocol schedule``, ``analyze``, ``simulate``, ``demo`` and
``run`` in a ``ValueError: expected non-negative integer`` traceback (exit 1), and a seed of
2**63 or more was taken by ``schedule``, ``analyze`` and ``power`` although a protocol's own
seed must be below 2**63; ``analyze --bootstrap 99999999999`` ended in a ``MemoryError``
(2.18 TiB) traceback.  The bounds: ``1 <= jobs <= 4 x os.cpu_count()``, and never more
workers than units of work; ``0 <= seed < 2**63``; at most 10,000 resamples (the tracking
task's bound).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from _cli import motorlab_here

from motorlab.analysis.batch import MAX_BOOTSTRAP, AnalysisOptions, analyze_study
from motorlab.analysis.executors import MAX_JOBS_PER_CORE, check_jobs, open_executor
from motorlab.errors import AnalysisError, ProtocolError
from motorlab.protocol.schedule import SEED_LIMIT, check_seed, session_rng
from motorlab.tasks.reaching.batch import ReachingOptions

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "tests" / "data" / "protocols" / "minimal.yaml"
REACHING = ROOT / "tests" / "data" / "protocols" / "reaching-small.yaml"
#: A refusal that became a hang (or a pool of 10000 workers) fails its test instead.
HANG_S = 60.0
#: The most workers ``jobs`` may ask for on this machine.
MAX_JOBS = MAX_JOBS_PER_CORE * (os.cpu_count() or 1)
HUGE_SEED = "99999999999999999999999"


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """One participant, one seating, one catch block: one session (one unit of work)."""
    from motorlab.session.simulate import simulate_study

    out = tmp_path_factory.mktemp("bounds") / "study"
    simulate_study(MINIMAL, out, participants=1, seatings=["A"], blocks=1, jobs=1)
    return out


def _one_line(code: int, err: str, flag: str) -> str:
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err[-2000:]
    assert code == 2, err[-2000:]
    assert len(lines) == 1, err[-2000:]
    assert lines[0].startswith(f"error: {flag}: "), lines[0]
    return lines[0]


# ------------------------------------------------------------------------------------- --jobs


def test_analyze_refuses_a_huge_jobs_in_one_line(study, tmp_path, capsys):
    out = tmp_path / "results"
    code, _, err = motorlab_here(
        "analyze", study, "-o", out, "--bootstrap", "20", "-j", "10000",
        capsys=capsys, timeout_s=HANG_S,
    )  # fmt: skip
    line = _one_line(code, err, "--jobs")
    assert f"at most {MAX_JOBS} worker processes" in line and "10000" in line
    assert not out.exists()


def test_analyze_starts_no_more_workers_than_sessions(study):
    """The most ``jobs`` allowed on a study of one session: one worker (in this process),
    and the same tables as ``jobs=1``."""
    options = AnalysisOptions(estimators=("hilbert",), bootstrap=20)
    wide = analyze_study(study, options=options, jobs=MAX_JOBS)
    assert wide.record.counts["sessions"] == 1
    assert wide.record.options["jobs"] == MAX_JOBS
    assert wide.record.options["workers"] == 1
    one = analyze_study(study, options=options, jobs=1)
    assert wide.fits.equals(one.fits)
    assert wide.trials.equals(one.trials)


def test_open_executor_caps_workers_at_the_work_items():
    with open_executor("local", jobs=MAX_JOBS, work_items=1) as pool:
        assert pool.workers == 1 and pool.name == "serial"
    if MAX_JOBS >= 2:
        with open_executor("local", jobs=MAX_JOBS, work_items=2) as pool:
            assert pool.workers == 2
            assert pool.map(abs, [-1, -2, -3]) == [1, 2, 3]


@pytest.mark.parametrize("jobs", [MAX_JOBS + 1, 10**30])
def test_open_executor_refuses_more_jobs_than_the_bound(jobs):
    with pytest.raises(AnalysisError, match=r"^jobs: expected at most"):
        open_executor("local", jobs=jobs)
    check_jobs(MAX_JOBS)  # the bound itself is allowed


# ------------------------------------------------------------------------------------- --seed


def _seed_commands(tmp: Path) -> dict[str, tuple]:
    return {
        "schedule-negative": ("protocol", "schedule", MINIMAL, "--participant", "P01",
                              "--seating", "A", "--seed", "-1"),
        "schedule-huge": ("protocol", "schedule", MINIMAL, "--participant", "P01",
                          "--seating", "A", "--seed", HUGE_SEED),
        "schedule-reaching": ("protocol", "schedule", REACHING, "--participant", "P01",
                              "--seed", str(SEED_LIMIT)),
        "simulate-negative": ("simulate", MINIMAL, "-n", "1", "-o", tmp / "out", "--seed", "-1"),
        "simulate-reaching": ("simulate", REACHING, "-n", "1", "-o", tmp / "out",
                              "--seed", str(SEED_LIMIT)),
        "power-huge": ("power", MINIMAL, "--seating", "A", "--sims", "2",
                       "--participants", "3", "-j", "1", "--seed", HUGE_SEED),
        "demo-negative": ("demo", "-o", tmp / "out", "--seed", "-1"),
        "run-negative": ("run", MINIMAL, "-p", "P01", "-s", "A", "-d", "sim:adaptive",
                         "--fast", "--data", tmp / "out", "--seed", "-1"),
    }  # fmt: skip


@pytest.mark.parametrize("case", sorted(_seed_commands(Path("."))))
def test_every_seed_option_refuses_out_of_bounds_in_one_line(case, tmp_path, capsys):
    args = _seed_commands(tmp_path)[case]
    code, _, err = motorlab_here(*args, capsys=capsys, timeout_s=HANG_S)
    line = _one_line(code, err, "--seed")
    assert "expected a non-negative integer below 2**63" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("seed", ["-1", HUGE_SEED])
def test_analyze_refuses_a_seed_out_of_bounds(seed, study, tmp_path, capsys):
    code, _, err = motorlab_here(
        "analyze", study, "-o", tmp_path / "results", "--seed", seed,
        capsys=capsys, timeout_s=HANG_S,
    )  # fmt: skip
    _one_line(code, err, "--seed")
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("seed", [-1, SEED_LIMIT, 1.5, True])
def test_library_seeds_have_the_protocol_seed_bounds(seed):
    with pytest.raises(ProtocolError, match=r"^seed: "):
        session_rng(0, "P01", "A", seed)
    with pytest.raises(AnalysisError, match=r"^seed: "):
        AnalysisOptions(seed=seed)
    with pytest.raises(AnalysisError, match=r"^seed: "):
        ReachingOptions(seed=seed)
    assert check_seed(SEED_LIMIT - 1) == SEED_LIMIT - 1
    assert AnalysisOptions(seed=SEED_LIMIT - 1).seed == SEED_LIMIT - 1


# -------------------------------------------------------------------------------- --bootstrap


def test_analyze_refuses_a_huge_bootstrap_in_one_line(study, tmp_path, capsys):
    code, _, err = motorlab_here(
        "analyze", study, "-o", tmp_path / "results", "--bootstrap", "99999999999",
        capsys=capsys, timeout_s=HANG_S,
    )  # fmt: skip
    line = _one_line(code, err, "--bootstrap")
    assert f"0 to {MAX_BOOTSTRAP} resamples" in line
    assert not (tmp_path / "results").exists()


def test_every_analysis_bounds_its_resamples_alike():
    from motorlab.tasks.tracking.analysis import TrackingOptions

    assert MAX_BOOTSTRAP == 10_000
    for options in (AnalysisOptions, ReachingOptions, TrackingOptions):
        assert options(bootstrap=MAX_BOOTSTRAP).bootstrap == MAX_BOOTSTRAP
        with pytest.raises(Exception, match=r"^bootstrap: expected [01] to 10000 resamples"):
            options(bootstrap=MAX_BOOTSTRAP + 1)
