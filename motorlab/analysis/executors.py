"""Where the batch's per-trial and per-cell work runs: in process, a process pool, or dask.

Every executor returns results in the order of its inputs, whatever order the work finishes
in, so the tables built from them never depend on ``--jobs`` or on the executor. Progress is
reported as items finish (a callback with the number done and the total).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from numbers import Integral
from typing import Any

from motorlab._util import exit_with_parent
from motorlab.errors import AnalysisError, did_you_mean

__all__ = ["EXECUTORS", "MAX_JOBS_PER_CORE", "Executor", "check_jobs", "open_executor", "preload"]

EXECUTORS = ("local", "dask")
#: The longest wait for a ``scheduler`` to answer, s.
MAX_CONNECT_TIMEOUT_S = 600.0
#: The most worker processes ``jobs`` may ask for, per core of this machine (``os.cpu_count()``):
#: the work is CPU-bound, so more only queue for the cores, and each worker is a process of its
#: own (its memory, its start-up) that a pool starts at once.
MAX_JOBS_PER_CORE = 4

Progress = Callable[[int, int], None]


def preload(modules: Iterable[str]) -> None:
    """Import what the workers will need before the pool starts: forked workers inherit the
    modules instead of each importing them again (scipy's alone are about half a second of CPU
    a worker), and a process that analyses several studies imports them once."""
    import importlib

    for name in modules:
        importlib.import_module(name)


class Executor:
    """Maps a picklable module-level function over items, keeping the input order.

    Use :func:`open_executor`; close with :meth:`close` or a ``with`` block.
    """

    name = "serial"
    workers = 1

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Sequence[Any],
        *,
        progress: Progress | None = None,
        chunk_size: int = 4,
    ) -> list[Any]:
        """``[fn(item) for item in items]``, ``chunk_size`` items per task sent to a worker.

        In process, with one BLAS thread for the duration, as in every worker: the numbers
        must not depend on the executor, and a product's last bits depend on its threads.
        """
        from threadpoolctl import threadpool_limits

        _keep_freed_memory()
        out = []
        with threadpool_limits(limits=1, user_api="blas"):
            for i, item in enumerate(items):
                out.append(fn(item))
                if progress is not None:
                    progress(i + 1, len(items))
        return out

    def close(self) -> None:
        """Release workers (nothing to do in process)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _PoolExecutor(Executor):
    name = "local"

    def __init__(self, jobs: int) -> None:
        self.workers = jobs
        self._pool = ProcessPoolExecutor(
            max_workers=jobs, initializer=_init_worker, initargs=(os.getpid(),)
        )

    def map(self, fn, items, *, progress=None, chunk_size=4):
        if not items:
            return []
        # Small chunks keep the progress bar moving while the pickling cost stays negligible.
        futures = {
            self._pool.submit(_run_chunk, fn, chunk): start
            for start, chunk in _chunks(items, chunk_size)
        }
        out: list[Any] = [None] * len(items)
        done = 0
        for future in as_completed(futures):
            start = futures[future]
            results = future.result()
            out[start : start + len(results)] = results
            done += len(results)
            if progress is not None:
                progress(done, len(items))
        return out

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is None:
            self.close()
            return
        # Ctrl-C or an error: the running tasks' results would only be thrown away, so the
        # workers are ended now instead of waited for (a stuck worker would hang the exit).
        # SIGKILL: the workers ignore SIGTERM (see _init_worker).
        workers = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in workers:
            if process.is_alive():
                process.kill()
        for process in workers:
            process.join(timeout=5.0)


class _DaskExecutor(Executor):
    name = "dask"

    def __init__(
        self,
        jobs: int,
        scheduler: str | None,
        cluster_kwargs: dict | None,
        connect_timeout_s: float = 20.0,
    ) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise AnalysisError(f"executor: dask needs dask.distributed ({exc})") from None
        self._cluster = None
        if scheduler:
            _identify_scheduler(scheduler, connect_timeout_s)
            try:
                self._client = Client(scheduler, timeout=connect_timeout_s)
            except (OSError, TimeoutError) as exc:
                raise AnalysisError(
                    f"scheduler {scheduler}: cannot connect to a dask scheduler there ({exc})"
                ) from None
        else:
            kwargs = {
                "n_workers": jobs,
                "threads_per_worker": 1,
                "processes": True,
                "dashboard_address": None,
            }
            kwargs.update(cluster_kwargs or {})
            self._cluster = LocalCluster(**kwargs)
            self._client = Client(self._cluster)
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def map(self, fn, items, *, progress=None, chunk_size=4):
        from distributed import as_completed as dask_completed

        if not items:
            return []
        starts = []
        futures = []
        for start, chunk in _chunks(items, chunk_size):
            # pure=False: identical chunks (e.g. two missing files) must still both run.
            futures.append(self._client.submit(_run_chunk, fn, chunk, pure=False))
            starts.append(start)
        index = {f.key: s for f, s in zip(futures, starts, strict=True)}
        out: list[Any] = [None] * len(items)
        done = 0
        for future in dask_completed(futures):
            results = future.result()
            start = index[future.key]
            out[start : start + len(results)] = results
            done += len(results)
            if progress is not None:
                progress(done, len(items))
        return out

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def _identify_scheduler(address: str, timeout_s: float) -> None:
    """Raise :class:`AnalysisError` unless a dask scheduler says it is one at ``address``
    within ``timeout_s``.

    distributed's ``Client`` bounds the TCP connect by its timeout, not the handshake that
    follows: a server that accepts and never answers (an HTTP server, which waits for a
    request, does the same) holds it forever, and one that sends other bytes has them read as
    a message length (a MemoryError for 3 EiB).  This asks the address who it is with
    distributed's own comm (so the wire format stays distributed's), on an event loop of its
    own in a thread of its own, and gives up at the deadline whatever the server does.  A dask
    worker's address is refused too: it answers, as a worker.
    """
    import asyncio
    import threading

    from distributed.comm import connect

    answer: dict[str, Any] = {}

    async def ask() -> Any:
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def probe() -> None:
        try:
            answer["reply"] = asyncio.run(asyncio.wait_for(ask(), timeout_s))
        except BaseException as exc:  # any failure of the exchange; reported by the caller
            answer["error"] = exc

    thread = threading.Thread(target=probe, name="motorlab-scheduler-probe", daemon=True)
    thread.start()
    thread.join(timeout_s + 2.0)
    where = f"scheduler {address}: cannot connect to a dask scheduler there"
    error = answer.get("error")
    if thread.is_alive() or isinstance(error, asyncio.TimeoutError | TimeoutError):
        raise AnalysisError(f"{where} (no answer within {timeout_s:g} s)")
    if error is not None:
        text = (str(error).strip().splitlines() or [""])[0][:200]
        raise AnalysisError(f"{where} ({type(error).__name__}: {text})")
    reply = answer.get("reply")
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        found = f"a dask {kind}" if isinstance(kind, str) else "not a dask message"
        raise AnalysisError(f"{where} (what answers is {found[:100]})")


def _chunks(items: Sequence[Any], size: int = 4) -> Iterable[tuple[int, list[Any]]]:
    for start in range(0, len(items), size):
        yield start, list(items[start : start + size])


def _init_worker(parent_pid: int) -> None:
    """Pool-worker initializer: SIGINT and SIGTERM are left to the parent, which decides what
    happens to the finished work and ends the workers (Ctrl-C reaches the whole process group,
    and a worker's own KeyboardInterrupt would only add a traceback); and the worker ends with
    its parent."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    exit_with_parent(parent_pid)


_BLAS_LIMITED = False


def _one_blas_thread() -> None:
    """Limit this worker process to one BLAS thread (once per process).

    The parallelism is across worker processes, one per core: a multi-threaded BLAS in each
    of them oversubscribes the cores, and its spinning threads cost several times the CPU of
    the product itself (measured: a spectrogram frame product 6x the CPU time, 4x the wall).
    """
    global _BLAS_LIMITED
    if not _BLAS_LIMITED:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
        _BLAS_LIMITED = True


_HEAP_KEPT = False


def _keep_freed_memory() -> None:
    """Let this worker's C heap keep the memory it frees (glibc's ``mallopt``; once per process).

    A cell's bootstrap makes and frees arrays of a few MB a hundred times (all its resamples
    at once).  With glibc's defaults the heap's top is handed back to the system after such a
    free and taken again for the next array, whose every page then faults on first touch: a
    cell's bootstrap took 43 ms instead of 20 ms on the 2-core test machine.  Arrays up to
    32 MB come from the heap, which keeps up to 256 MB unused: the peak memory of the full
    7 x 6 study's analysis with ``--jobs 2`` rose from 516 to 570 MB (process tree; the bound is
    1.5 GB).  Without glibc (no ``mallopt``) nothing changes.
    """
    global _HEAP_KEPT
    if _HEAP_KEPT:
        return
    _HEAP_KEPT = True
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
    mallopt(m_mmap_threshold, 32 << 20)
    mallopt(m_trim_threshold, 256 << 20)


def _run_chunk(fn: Callable[[Any], Any], chunk: list[Any]) -> list[Any]:
    _one_blas_thread()
    _keep_freed_memory()
    return [fn(item) for item in chunk]


def check_jobs(jobs: int | None) -> None:
    """Refuse a ``jobs`` that is not None or a worker count from 1 to
    :data:`MAX_JOBS_PER_CORE` times the cores of this machine.

    Raises
    ------
    AnalysisError
        The message starts with ``jobs``.
    """
    if jobs is None:
        return
    if isinstance(jobs, bool) or not isinstance(jobs, Integral) or jobs < 1:
        raise AnalysisError(f"jobs: expected at least 1, found {jobs!r:.40}")
    cores = os.cpu_count() or 1
    if jobs > MAX_JOBS_PER_CORE * cores:
        shown = str(jobs) if len(str(jobs)) <= 40 else f"{str(jobs)[:40]}..."
        raise AnalysisError(
            f"jobs: expected at most {MAX_JOBS_PER_CORE * cores} worker processes "
            f"({MAX_JOBS_PER_CORE} per core, {cores} cores here), found {shown}"
        )


def open_executor(
    executor: str = "local",
    *,
    jobs: int | None = None,
    work_items: int | None = None,
    scheduler: str | None = None,
    cluster_kwargs: dict | None = None,
    connect_timeout_s: float = 20.0,
) -> Executor:
    """Open the executor the batch runs on.

    Parameters
    ----------
    executor : {"local", "dask"}
        ``local``: in this process when ``jobs`` is 1, else a process pool of ``jobs``
        workers. ``dask``: a dask.distributed client, on the scheduler at ``scheduler`` or on
        a new ``LocalCluster`` of ``jobs`` single-threaded worker processes.
    jobs : int, optional
        Worker count (default: one per core; at most :data:`MAX_JOBS_PER_CORE` per core).
    work_items : int, optional
        The units of work the caller will map (sessions, participants): no more workers than
        these are started (one runs in this process).  None: no such cap.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``); only with ``dask``.
    cluster_kwargs : dict, optional
        Extra ``LocalCluster`` arguments (e.g. ``processes=False`` in tests).
    connect_timeout_s : float
        How long to keep trying to reach ``scheduler`` (20 s; at most
        :data:`MAX_CONNECT_TIMEOUT_S`), and then how long it has to say it is a scheduler.

    Raises
    ------
    AnalysisError
        Unknown executor, a scheduler address without ``dask``, a ``jobs`` out of bounds
        (:func:`check_jobs`), a timeout out of bounds, or a scheduler that cannot be reached
        or is not one (nothing answers, something else answers, a dask worker answers).
    """
    if executor not in EXECUTORS:
        raise AnalysisError(
            f"executor: expected one of {', '.join(EXECUTORS)}, found {executor!r}"
            + did_you_mean(executor, EXECUTORS)
        )
    if scheduler and executor != "dask":
        raise AnalysisError("scheduler: only meaningful with executor 'dask'")
    check_jobs(jobs)
    if not (math.isfinite(connect_timeout_s) and 0 < connect_timeout_s <= MAX_CONNECT_TIMEOUT_S):
        raise AnalysisError(
            f"connect_timeout_s: expected seconds above 0 and at most "
            f"{MAX_CONNECT_TIMEOUT_S:g}, found {connect_timeout_s!r}"
        )
    n = jobs or os.cpu_count() or 1
    if work_items is not None:
        # More workers than units of work would only start and wait (and each costs a process).
        n = max(1, min(n, int(work_items)))
    if executor == "dask":
        return _DaskExecutor(n, scheduler, cluster_kwargs, connect_timeout_s)
    if n == 1:
        return Executor()
    return _PoolExecutor(n)
