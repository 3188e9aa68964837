"""The analysis benchmark's memory sampler: the process tree it finds through
``/proc/PID/task/TID/children`` is psutil's (the reference), including children started by
another thread than the main one (a pool may start its workers from any), and it never reads
every process of the machine to find them, which cost 6-7 % of a core that the benchmark
counted as the analysis' CPU."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import psutil
import pytest
from _benchmarks import load_benchmark

rss = load_benchmark("_rss")

pytestmark = pytest.mark.skipif(
    not rss._proc_usable(), reason="needs /proc/PID/task/TID/children (Linux)"
)

# A child that starts a grandchild and waits for stdin to close.
_PARENT_OF_ONE = (
    "import subprocess, sys; "
    "g = subprocess.Popen([sys.executable, '-c', 'import sys; sys.stdin.read()'], "
    "stdin=subprocess.PIPE); print(g.pid, flush=True); sys.stdin.read(); "
    "g.stdin.close(); g.wait()"
)


def _start(code: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )


def _stop(*procs: subprocess.Popen) -> None:
    for p in procs:
        p.stdin.close()
        p.wait(timeout=30)


def test_the_tree_is_psutils_with_grandchildren_and_a_threads_children():
    outer = _start(_PARENT_OF_ONE)
    grandchild = int(outer.stdout.readline())
    started: list[subprocess.Popen] = []
    # A child is listed only in the children file of the thread that started it.
    thread = threading.Thread(target=lambda: started.append(_start("import sys; sys.stdin.read()")))
    thread.start()
    thread.join()
    try:
        got = rss._tree_rss_proc()
        want = rss._tree_rss_psutil()
        assert set(got) == set(want)
        assert {os.getpid(), outer.pid, grandchild, started[0].pid} <= set(got)
        assert all(v > 0 for v in got.values())
    finally:
        _stop(outer, *started)


def test_a_process_that_is_gone_is_left_out_without_an_error():
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # reaped: its pid names nothing now
    assert rss._tree_rss_proc(gone.pid) == {}


def test_an_exited_child_not_yet_waited_for_does_not_stop_the_sampling():
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        psutil.Process(zombie.pid).wait(timeout=30)  # ended, still a child: a zombie
    except psutil.TimeoutExpired:
        pytest.fail("the child did not end")
    try:
        with rss.PeakRss() as peak:
            peak.sample()
        assert peak.total_mb > 0 and peak.largest_mb <= peak.total_mb
    finally:
        zombie.wait()


def test_the_sampler_never_reads_every_process(monkeypatch):
    # psutil's children(recursive=True) builds a map of every process's parent, one
    # /proc/PID/stat a process, at every sample: about 3 ms a sample with a hundred processes.
    def every_process():
        raise AssertionError("read every process of the machine")

    monkeypatch.setattr(psutil, "_ppid_map", every_process)
    child = _start("import sys; sys.stdin.read()")
    try:
        with rss.PeakRss(interval_s=0.01) as peak:
            peak.sample()
        assert peak.total_mb > 0
    finally:
        _stop(child)
