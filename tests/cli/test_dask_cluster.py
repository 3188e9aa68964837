"""`analyze` and `power` on a real dask cluster: a scheduler and two workers started as separate
processes with distributed's own `dask scheduler` / `dask worker` commands on loopback, as a lab
would start them; the results are identical to the local executor's."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from _cli import motorlab, motorlab_here, motorlab_in_process

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT_S = 90
#: distributed's own settings for the scheduler and workers, read from the environment: no
#: sampling of the workers' stacks every 10 ms (the profile a dashboard shows), no GIL
#: sampling every 1 ms, and the event loop's health tick every second instead of 20 ms.
#: Idle, these cost a scheduler and a worker 0.055 CPU-s a second; the cluster waits for the
#: tests' own commands most of its life.  What the cluster computes does not change.
QUIET_CLUSTER = {
    "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
    "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__GIL__ENABLED": "False",
    "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "1s",
}


def _stop(proc: subprocess.Popen) -> None:
    """End a process this test started, and the worker processes it started (its group)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=15)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """Address of a scheduler on 127.0.0.1 (a free port the OS picks) with two workers."""
    if not DASK.exists():
        pytest.skip("the dask command of distributed is not installed next to this Python")
    from distributed import Client

    tmp = tmp_path_factory.mktemp("cluster")
    info = tmp / "scheduler.json"
    procs: list[subprocess.Popen] = []

    def start(*args: str, log: str) -> None:
        procs.append(
            subprocess.Popen(
                [str(DASK), *args],
                stdout=(tmp / log).open("w"),
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group, so _stop reaches what it started
                cwd=tmp,
                env={**os.environ, **QUIET_CLUSTER},
            )
        )

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(info), log="scheduler.log")  # fmt: skip
        deadline = time.monotonic() + START_TIMEOUT_S
        while not info.exists() or not info.read_text().strip():
            if procs[0].poll() is not None or time.monotonic() > deadline:
                pytest.fail("dask scheduler did not start:\n" + (tmp / "scheduler.log").read_text())
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            # no nanny: the process that would restart a dead worker, which no test here
            # kills (two more interpreters' imports and heartbeats: 4.5 s of CPU a module)
            start("worker", address, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
                  "--no-nanny",
                  "--no-dashboard", "--name", f"w{i}", "--local-directory", str(tmp / f"w{i}"),
                  "--death-timeout", "60", log=f"worker{i}.log")  # fmt: skip
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
            assert len(client.scheduler_info()["workers"]) == 2
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    from motorlab.session.simulate import simulate_study

    out = tmp_path_factory.mktemp("study") / "study"
    simulate_study(SHORT, out, participants=3, seed=2, jobs=1)
    return out


def _chunks_run_on(address: str) -> int:
    """How many batch chunks the cluster's scheduler has seen (proof the work went there)."""
    from distributed import Client

    def count(dask_scheduler) -> int:
        # dask names a task prefix after the function, leading underscores dropped.
        prefix = dask_scheduler.task_prefixes.get("run_chunk")
        return 0 if prefix is None else prefix.state_counts.get("memory", 0)

    with Client(address, timeout="30s") as client:
        return client.run_on_scheduler(count)


def _tables(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.csv"))}


def test_analyze_on_the_cluster_matches_the_local_executor(scheduler, study, tmp_path, capsys):
    common = ("--estimator", "hilbert,spectrogram", "--bootstrap", "40", "--seed", "4")
    before = _chunks_run_on(scheduler)
    # the local reference by main() in this process (tests/cli/test_analyze_cli.py runs the
    # local analysis as a process); the cluster's run is the real command
    local = motorlab_in_process("analyze", study, "--out", tmp_path / "local", "--jobs", "1",
                                *common, capsys=capsys)  # fmt: skip
    assert local.returncode == 0, local.stderr
    dask = motorlab(
        "analyze", study, "--out", tmp_path / "dask", "--executor", "dask",
        "--scheduler", scheduler, *common,
    )  # fmt: skip
    assert dask.returncode == 0, dask.stderr
    assert _chunks_run_on(scheduler) > before
    a, b = _tables(tmp_path / "local"), _tables(tmp_path / "dask")
    assert set(a) >= {"trials.csv", "fits.csv", "anova.csv", "pairwise.csv"}
    assert a == b  # every table, byte for byte
    assert len(pd.read_csv(tmp_path / "dask" / "fits.csv")) > 0
    info = json.loads((tmp_path / "dask" / "analysis.json").read_text())
    assert info["options"]["executor"] == "dask"


def test_power_on_the_cluster_matches_the_local_executor(scheduler, tmp_path, capsys):
    common = ("--seating", "A", "--participants", "3:4", "--sims", "6", "--effect", "law:0.4",
              "--seed", "9")  # fmt: skip
    local = motorlab_in_process("power", SHORT, *common, "--jobs", "1", "-o",
                                tmp_path / "local.csv", capsys=capsys)  # fmt: skip
    assert local.returncode == 0, local.stderr
    before = _chunks_run_on(scheduler)
    dask = motorlab(
        "power", SHORT, *common, "--executor", "dask", "--scheduler", scheduler,
        "-o", tmp_path / "dask.csv",
    )  # fmt: skip
    assert dask.returncode == 0, dask.stderr
    assert _chunks_run_on(scheduler) > before
    assert (tmp_path / "local.csv").read_bytes() == (tmp_path / "dask.csv").read_bytes()
    assert list(pd.read_csv(tmp_path / "dask.csv")["participants"]) == [3, 4]


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    # A port nothing listens on (the scheduler fixture is not needed); the client keeps trying
    # for --scheduler-timeout (hidden; 20 s by default), then gives up the same way.  main() in
    # this process, stopped if still running after 120 s (the next test, and
    # tests/cli/test_power_scheduler.py, run the refusals as processes).
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = motorlab_here(
        "power", SHORT, "--seating", "A", "--participants", "3", "--sims", "2",
        "--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{port}",
        "--scheduler-timeout", "2", capsys=capsys, timeout_s=120,
    )  # fmt: skip
    assert code == 2, err
    assert "cannot connect to a dask scheduler" in err
    assert "Traceback" not in err


def test_a_dask_worker_is_not_taken_for_the_scheduler(scheduler, capsys):
    # A worker answers distributed's handshake too; it says it is a worker. On the code before,
    # the client's own identity call to it ended in a TypeError traceback (exit 1).  main() in
    # this process, stopped if still running after 120 s (tests/cli/test_power_scheduler.py
    # runs the refusals of what is not a scheduler as processes).
    from distributed import Client

    with Client(scheduler, timeout="30s") as client:
        worker = sorted(client.scheduler_info()["workers"])[0]
    code, _, err = motorlab_here(
        "power", SHORT, "--seating", "A", "--participants", "3", "--sims", "2",
        "--executor", "dask", "--scheduler", worker, "--scheduler-timeout", "5",
        capsys=capsys, timeout_s=120,
    )  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err[-3000:]
    assert lines[0].endswith("cannot connect to a dask scheduler there (what answers is a dask "
                             "Worker)"), lines[0]  # fmt: skip
