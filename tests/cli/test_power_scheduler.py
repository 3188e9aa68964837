"""`power --scheduler` pointed at something that is not a dask scheduler: one line on stderr,
exit 2, in bounded time, whatever the other end does.

The other ends are small servers this test starts on 127.0.0.1 (a port the OS picks), each in
a thread that stops with the test: one that sends junk, one that accepts and never answers,
one that announces an 8 GiB message and then nothing, an HTTP server, one that closes at once.

On the code before, with ``--scheduler-timeout 2``: junk -> ValueError traceback ("Maximum
allowed dimension exceeded", exit 1); the silent server, the 8 GiB announcement and the HTTP
server held the command until it was killed at 90 s (the client bounds its TCP connect, not
the handshake after it; a reply to it read as a length was "3.07 EiB"); ``--scheduler-timeout
inf`` was a KeyError traceback and ``601`` was taken (and hung on the silent server).  The
closing server, ``nan`` and ``0`` were already one line.
"""

from __future__ import annotations

import http.server
import socket
import struct
import threading
from contextlib import contextmanager
from pathlib import Path

import pytest
from _cli import motorlab_here
from hostile.harness import run_motorlab

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
#: A child still running after this is hung: killed, and the test fails (the bound under test
#: is --scheduler-timeout 2 plus start-up; this only tells a hang from a slow machine).
HANG_S = 90.0
#: The servers stop by themselves after this even if a test forgot them.
SERVER_LIFE_S = 120.0


@contextmanager
def tcp_server(behaviour):
    """A loopback TCP server calling ``behaviour(conn)`` for every connection; yields its
    address.  Stops (and closes every connection) when the block ends or after SERVER_LIFE_S."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    listener.settimeout(0.2)
    stop = threading.Event()
    conns: list[socket.socket] = []

    def serve() -> None:
        timer = threading.Timer(SERVER_LIFE_S, stop.set)
        timer.start()
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            conns.append(conn)
            threading.Thread(target=_quietly, args=(behaviour, conn, stop), daemon=True).start()
        timer.cancel()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5)
        listener.close()
        for conn in conns:
            conn.close()


def _quietly(behaviour, conn, stop) -> None:
    try:
        behaviour(conn, stop)
    except OSError:
        pass  # the client went away


def _junk(conn, stop) -> None:
    conn.sendall(b"\xff" * 64 + b"this is not a dask message\n" * 100)
    stop.wait()


def _silent(conn, stop) -> None:
    stop.wait()


def _announce_8_gib(conn, stop) -> None:
    # distributed's TCP frames start with their total length; this one never comes.
    conn.sendall(struct.pack("<Q", 8 << 30))
    stop.wait()


def _closes(conn, stop) -> None:
    conn.close()


@contextmanager
def http_server():
    """A real HTTP server (the standard library's) on loopback, in a thread."""

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                              daemon=True)  # fmt: skip
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


SERVERS = {
    "junk": lambda: tcp_server(_junk),
    "silent": lambda: tcp_server(_silent),
    "announces-8-GiB": lambda: tcp_server(_announce_8_gib),
    "closes": lambda: tcp_server(_closes),
    "http": http_server,
}


def _power(address: str, *extra: str):
    return run_motorlab(
        "power", SHORT, "--seating", "A", "--participants", "3", "--sims", "2",
        "--executor", "dask", "--scheduler", address, *extra, timeout_s=HANG_S,
    )  # fmt: skip


#: The servers whose client end is run by main() in this process (bounded by SIGALRM, its
#: allocations by tracemalloc): the two whose old failure was immediate (a traceback, or
#: already one line).  The ones that held the old code, or announced sizes, stay processes
#: that are killed on a hang and measured whole.
IN_PROCESS = ("closes", "junk")
#: The peak memory of a refusal: the whole process's, or this process's allocations.
MAX_PEAK_MB = 400


@pytest.mark.parametrize("kind", sorted(SERVERS))
def test_a_server_that_is_not_a_dask_scheduler_is_one_line(kind, capsys):
    with SERVERS[kind]() as address:
        if kind in IN_PROCESS:
            import tracemalloc

            # imported before, not measured (and not slowed down by tracemalloc)
            import distributed.comm  # noqa: F401

            import motorlab.analysis.executors
            import motorlab.planning.calibrate
            import motorlab.planning.power  # noqa: F401

            tracemalloc.start()
            try:
                code, _, err = motorlab_here(
                    "power", SHORT, "--seating", "A", "--participants", "3", "--sims", "2",
                    "--executor", "dask", "--scheduler", address, "--scheduler-timeout", "2",
                    capsys=capsys, timeout_s=HANG_S,
                )  # fmt: skip
                peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
            finally:
                tracemalloc.stop()
        else:
            run = _power(address, "--scheduler-timeout", "2")
            print(run.describe())
            assert not run.timed_out, f"hung: {run.describe()}"
            code, err, peak_mb = run.returncode, run.stderr, run.peak_rss_mb
    lines = err.strip().splitlines()
    assert code == 2, err[-3000:]
    assert len(lines) == 1 and "Traceback" not in err, err[-3000:]
    assert lines[0].startswith(f"error: --scheduler {address}: cannot connect to a dask "
                               "scheduler there ("), lines[0]  # fmt: skip
    # Nothing of the announced 8 GiB (or the 3 EiB an HTTP reply reads as) was kept.
    assert peak_mb < MAX_PEAK_MB, peak_mb


@pytest.mark.parametrize("timeout", ["inf", "nan", "0", "601"])
def test_the_scheduler_timeout_is_bounded(timeout, capsys):
    # Each is refused by the same check before any connection (on the code before, "inf" was a
    # KeyError traceback at once and "601" hung on the silent server): main() in this process,
    # stopped (and failed) if it is still running after HANG_S.  The refusals above run the
    # command's path to the scheduler as processes.
    with tcp_server(_silent) as address:
        code, _, err = motorlab_here(
            "power", SHORT, "--seating", "A", "--participants", "3", "--sims", "2",
            "--executor", "dask", "--scheduler", address, "--scheduler-timeout", timeout,
            capsys=capsys, timeout_s=HANG_S,
        )  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err[-3000:]
    assert "--scheduler-timeout: expected seconds above 0 and at most 600" in lines[0]
