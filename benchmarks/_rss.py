"""Peak resident memory of this process and all its descendants, sampled while work runs.

``ru_maxrss`` gives each process's own peak, never the peak of their sum, and a pool's workers
are not waited for until the pool closes; so a thread samples the RSS of this process tree
every ``interval_s`` and keeps the largest sum and the largest single process.

    with PeakRss() as peak:
        work()
    peak.total_mb, peak.largest_mb, peak.cpu_s

The sampler runs in the measured process, so its CPU is in that process's CPU time: ``cpu_s``
is the sampling thread's own.  On Linux the tree is found through each thread's
``/proc/PID/task/TID/children`` and the RSS read from ``/proc/PID/statm`` (about 0.2 ms a
sample); ``psutil``'s ``children(recursive=True)`` reads every process's ``/proc/PID/stat``
to find them (about 3 ms a sample on a machine with a hundred processes: 6 % of a core at 20
samples a second, which a benchmark's CPU figures would count as its work).  Elsewhere, or
without those files, psutil.
"""

from __future__ import annotations

import os
import threading
import time

import psutil

_PAGE_BYTES = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _proc_children(pid: int) -> list[int]:
    """The child processes of ``pid``: each of its threads lists the ones it started."""
    out: list[int] = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out += [int(c) for c in f.read().split()]
        except FileNotFoundError:  # a thread that just ended
            continue
    return out


def _proc_rss(pid: int) -> int:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * _PAGE_BYTES


def _tree_rss_proc(root: int | None = None) -> dict[int, int]:
    """RSS in bytes of ``root`` (this process) and every descendant, by pid, from /proc."""
    todo, rss = [os.getpid() if root is None else root], {}
    while todo:
        pid = todo.pop()
        try:
            rss[pid] = _proc_rss(pid)
            todo += _proc_children(pid)
        except (FileNotFoundError, ProcessLookupError):  # a worker that just ended
            rss.pop(pid, None)
    return rss


def _tree_rss_psutil(root: int | None = None) -> dict[int, int]:
    """:func:`_tree_rss_proc` through psutil (which reads every process's stat to do it)."""
    me = psutil.Process(root)
    rss = {}
    for proc in [me, *me.children(recursive=True)]:
        try:
            rss[proc.pid] = proc.memory_info().rss
        except psutil.Error:  # a worker that just ended
            continue
    return rss


def _proc_usable() -> bool:
    try:
        _proc_children(os.getpid())
        _proc_rss(os.getpid())
    except OSError:
        return False
    return True


class PeakRss:
    def __init__(self, interval_s: float = 0.05) -> None:
        self.interval_s = interval_s
        self.total_mb = 0.0
        self.largest_mb = 0.0
        #: CPU time of the sampling thread (it runs in the measured process).
        self.cpu_s = 0.0
        self._tree_rss = _tree_rss_proc if _proc_usable() else _tree_rss_psutil
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def sample(self) -> None:
        rss = self._tree_rss().values()
        self.total_mb = max(self.total_mb, sum(rss) / 2**20)
        self.largest_mb = max(self.largest_mb, max(rss, default=0) / 2**20)

    def _run(self) -> None:
        started = time.thread_time()
        while not self._stop.wait(self.interval_s):
            self.sample()
        self.cpu_s = time.thread_time() - started

    def __enter__(self) -> PeakRss:
        self.sample()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.sample()

    def as_dict(self) -> dict:
        return {"total_mb": round(self.total_mb, 1), "largest_process_mb": round(self.largest_mb, 1)}
