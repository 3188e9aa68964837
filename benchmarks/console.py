"""What the operator console costs the real-time loop: the same 1 kHz session, alternating.

Three conditions, run in turn ``--repeats`` times (so that a slow spell of the machine falls on
all of them alike): a headless live session (``motorlab run``, ``sim:adaptive`` in the loop
process, every trial recorded) without ``--monitor``; with ``--monitor`` and three clients that
read every message (WebSocket readers, or Chromium pages with ``--browsers``); with
``--monitor`` and one client that connects and never reads.  For each run it reads the loop
timing every trial file records (``loop.period_p99_s``) and samples the session process's
resident memory every 0.1 s.  Prints JSON: per condition, the median over runs of the
per-trial median p99 period error (|p99 - 1/rate|, us), the late ticks, the peak memory and its
growth from the end of the first trial to the end of the last (MB); and the differences from
the run without the console (the target: at most 5 us).

    python benchmarks/console.py [--repeats 3] [--trials 6] [--trial-seconds 4] [--browsers]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 1000

# The loop benchmark's protocol (learning trials, one catch block), at this benchmark's sizes.
sys.path.insert(0, str(Path(__file__).resolve().parent))
from loop import PROTOCOL  # noqa: E402


class Memory:
    """The session process's resident memory, sampled every 0.1 s in a thread."""

    def __init__(self, pid: int) -> None:
        self.proc = psutil.Process(pid)
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.samples.append((time.monotonic(), self.proc.memory_info().rss / 2**20))
            except psutil.Error:
                return
            time.sleep(0.1)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def readers(host: str, n: int, stop: threading.Event, counts: list[int]) -> threading.Thread:
    """``n`` WebSocket clients that read every message until ``stop``."""
    import websockets

    async def one(i: int) -> None:
        async with websockets.connect(f"ws://{host}/ws", max_size=None) as ws:
            while not stop.is_set():
                try:
                    await asyncio.wait_for(ws.recv(), 0.5)
                    counts[i] += 1
                except TimeoutError:
                    continue
                except websockets.exceptions.ConnectionClosed:
                    return

    async def all_of_them() -> None:
        await asyncio.gather(*(one(i) for i in range(n)), return_exceptions=True)

    thread = threading.Thread(target=asyncio.run, args=(all_of_them(),), daemon=True)
    thread.start()
    return thread


def browsers(url: str, n: int, stop: threading.Event, counts: list[int]) -> threading.Thread:
    """``n`` Chromium pages (Debian's browser) showing the console until ``stop``."""

    def run() -> None:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
            pages = [b.new_page() for _ in range(n)]
            for page in pages:
                page.goto(url)
            while not stop.is_set():
                time.sleep(0.2)
            for i, page in enumerate(pages):
                counts[i] = page.evaluate("() => window.motorlab.frames")
            b.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def stalled(host: str) -> socket.socket:
    """A WebSocket handshake, then never a read (a small receive buffer fills at once)."""
    address, port = host.rsplit(":", 1)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((address, int(port)))
    sock.sendall(f"GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade"
                 "\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13"
                 "\r\n\r\n".encode())  # fmt: skip
    return sock


def one_run(protocol: Path, folder: Path, condition: str, *, use_browsers: bool) -> dict:
    study = folder / f"study-{condition}-{time.monotonic_ns()}"
    args = ["--monitor", "0"] if condition != "none" else []
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    env.pop("MOTORLAB_CONSOLE_TOKEN", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "run", str(protocol), "-p", "B01", "-s", "A",
         "-d", "sim:adaptive", "--headless", "--data", str(study), *args],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    memory = Memory(proc.pid)
    stop, counts, extra = threading.Event(), [0, 0, 0], []
    if condition != "none":
        line = proc.stdout.readline()
        found = re.search(r"console: http://(\S+)/", line)
        if found is None:
            raise SystemExit(f"the session did not serve a console: {line}{proc.stdout.read()}")
        host = found.group(1)
        if condition == "three_clients":
            start = browsers if use_browsers else readers
            extra.append(start(f"http://{host}/" if use_browsers else host, 3, stop, counts))
        else:
            extra.append(stalled(host))
    out = proc.stdout.read()
    code = proc.wait()
    stop.set()
    memory.stop()
    for item in extra:
        item.join(timeout=30) if isinstance(item, threading.Thread) else item.close()
    if code != 0:
        raise SystemExit(f"session failed ({code}): {out}")
    manifest = json.loads(next(study.glob("sub-*/ses-*/session.json")).read_text())
    errors, late = [], 0
    for entry in manifest["trials"]:
        from motorlab.recording import read_trial

        loop = read_trial(study / "sub-B01" / "ses-A" / entry["file"]).metadata["loop"]
        errors.append(abs(loop["period_p99_s"] - 1.0 / RATE_HZ) * 1e6)
        late += int(loop["overruns"])
    first_end, last_end = _trial_end(manifest, 0), _trial_end(manifest, -1)
    rss = [mb for _, mb in memory.samples]
    during = [mb for t, mb in memory.samples if first_end <= t <= last_end] or rss
    return {"p99_error_us": statistics.median(errors), "late_ticks": late,
            "peak_mb": max(rss), "growth_mb": max(during) - during[0], "messages": counts}  # fmt: skip


def _trial_end(manifest: dict, index: int) -> float:
    """The monotonic time trial ``index`` ended (its wall-clock stamp, mapped now)."""
    from datetime import datetime

    stamp = manifest["trials"][index].get("finished_utc")
    finished = datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()
    return time.monotonic() - (time.time() - finished)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--trials", type=int, default=6, help="learning trials per session")
    parser.add_argument("--trial-seconds", type=float, default=4.0)
    parser.add_argument("--browsers", action="store_true", help="Chromium pages, not readers")
    args = parser.parse_args()
    conditions = ("none", "three_clients", "stalled_client")
    runs: dict[str, list[dict]] = {c: [] for c in conditions}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        protocol = folder / "benchmark.yaml"
        protocol.write_text(PROTOCOL.format(n_learning=args.trials, trial_s=args.trial_seconds,
                                            switch_s=args.trial_seconds / 2, rate=RATE_HZ))  # fmt: skip
        for _ in range(args.repeats):
            for condition in conditions:
                runs[condition].append(one_run(protocol, folder, condition,
                                               use_browsers=args.browsers))  # fmt: skip
    summary = {
        c: {"p99_error_us": statistics.median(r["p99_error_us"] for r in rs),
            "late_ticks": statistics.median(r["late_ticks"] for r in rs),
            "peak_mb": max(r["peak_mb"] for r in rs),
            "growth_mb": max(r["growth_mb"] for r in rs)}
        for c, rs in runs.items()
    }  # fmt: skip
    base = summary["none"]["p99_error_us"]
    print(json.dumps({
        "rate_hz": RATE_HZ, "repeats": args.repeats, "trials_per_run": args.trials + 2,
        "trial_s": args.trial_seconds, "clients": "chromium" if args.browsers else "websockets",
        "summary": summary,
        "p99_error_increase_us": {c: summary[c]["p99_error_us"] - base for c in conditions[1:]},
        "target_us": 5.0, "runs": runs,
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
