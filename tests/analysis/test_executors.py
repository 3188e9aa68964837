"""The local process pool: input order kept, and no worker outlives a killed parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from motorlab.analysis.executors import open_executor


def square(x: int) -> int:
    return x * x


def test_the_pool_keeps_the_input_order_and_reports_progress():
    seen = []
    with open_executor("local", jobs=2) as pool:
        out = pool.map(square, list(range(11)), progress=lambda d, n: seen.append((d, n)),
                       chunk_size=3)  # fmt: skip
    assert out == [x * x for x in range(11)]
    assert seen[-1] == (11, 11) and [d for d, _ in seen] == sorted(d for d, _ in seen)


def nap(seconds: float) -> None:
    time.sleep(seconds)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_an_error_in_the_parent_ends_the_workers_instead_of_waiting_for_them():
    # The workers inherit a SIGTERM handler that only takes note (as a session's does): they
    # must end all the same.
    previous = signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        _interrupt_busy_pool()
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt_busy_pool() -> None:
    started = None
    with pytest.raises(KeyboardInterrupt):
        with open_executor("local", jobs=2) as pool:
            futures = [pool._pool.submit(nap, 60.0) for _ in range(2)]
            workers = list(pool._pool._processes)  # pids
            time.sleep(0.5)
            assert not any(f.done() for f in futures)
            started = time.monotonic()
            raise KeyboardInterrupt  # Ctrl-C while both workers are 60 s from done
    assert time.monotonic() - started < 30  # about 0.1 s: not the 60 s of the tasks
    # From /proc, not Process.is_alive(): the pool's own thread waits for its workers too,
    # and when it reaps one first, is_alive() in this thread can still answer True (1 run in
    # 12 here).
    assert not [pid for pid in workers if _alive(pid)]


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie waiting for init to reap it counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


# The parent: a pool of two workers, each busy in a 60 s task, then it prints their pids.
PARENT = textwrap.dedent(
    """
    import sys, time
    from motorlab.analysis.executors import open_executor

    def busy(_):
        end = time.monotonic() + 60
        while time.monotonic() < end:
            pass

    with open_executor("local", jobs=2) as pool:
        futures = [pool._pool.submit(busy, i) for i in range(2)]
        time.sleep(1.0)
        print(*pool._pool._processes, flush=True)
        time.sleep(120)
    """
)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_pool_workers_exit_soon_after_their_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    workers: list[int] = []
    try:
        workers += [int(p) for p in parent.stdout.readline().split()]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        os.kill(parent.pid, signal.SIGKILL)  # no clean-up of any kind in the parent
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10.0  # each worker checks every 0.5 s
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if _alive(p)], "a worker outlived its killed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for p in workers:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
