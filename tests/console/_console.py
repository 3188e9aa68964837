"""Helpers of the console tests: a short real-time protocol, hostile texts, a session run with
``--monitor``, and a watched browser page."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
#: The console token the sessions of these tests use (from the environment, never argv).
TOKEN = "0x00c0ffee00c0ffee"
#: Hostile texts: inert in the page (no dialog, no request, no element made from them).
SCRIPT_TEXT = "<script>alert('title')</script>"
IMG_TEXT = '<img src="http://198.51.100.7/x.png" onerror="alert(document.domain)">'
#: How long a page's waits (clicks, fills, ``wait_for_function``) may take, ms: Playwright's own
#: 30 s ran out at load 12-24, where a starved Chromium takes seconds for each click; a wait
#: that never ends still fails, with Playwright's message of what it waited for.
WAIT_MS = 180_000


def protocol_text(*, learning: int = 4, learning_s: float = 1.2) -> str:
    """The interrupt tests' protocol (500 Hz, a 0.08 s ramp, one catch block of two trials) with
    ``learning`` trials of ``learning_s`` s, 1.2 s catch trials switching at 0.6 s, and the
    hostile texts as its title and description."""
    from session.test_interrupt import PROTOCOL, RAMP_S

    text = PROTOCOL % {"ramp": RAMP_S}
    title, description = SCRIPT_TEXT.replace('"', '\\"'), IMG_TEXT.replace("'", "''")
    for old, new in (
        ("name: interrupt-test\n",
         f'name: console-test\ntitle: "{title}"\ndescription: \'{description}\'\n'),
        ("trials_first_day: 2\n    trials_later_days: 2",
         f"trials_first_day: {learning}\n    trials_later_days: {learning}"),
        ("trial_duration_s: 2.5", f"trial_duration_s: {learning_s}"),
        ("trial_duration_s: 1.6\n    switch_time_s: 0.7", "trial_duration_s: 1.2\n    switch_time_s: 0.6"),
    ):  # fmt: skip
        assert old in text, old
        text = text.replace(old, new)
    return text


def environment(**extra: str) -> dict:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", **extra}
    env.pop("MOTORLAB_CONSOLE_TOKEN", None)
    env.update(extra)
    return env


class Session:
    """A ``motorlab run`` subprocess with ``--monitor``; :attr:`url` once it serves."""

    def __init__(self, protocol: Path, study: Path, *args: str, device: str = "sim:adaptive",
                 seating: str | None = "A", env: dict | None = None) -> None:  # fmt: skip
        self.out = study.parent / f"{study.name}.out"
        seat = ["-s", seating] if seating else []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "motorlab.cli.main", "run", str(protocol), "-p", "P01", *seat,
             "--device", device, "--data", str(study), "--headless", *args],
            env=env if env is not None else environment(MOTORLAB_CONSOLE_TOKEN=TOKEN),
            cwd=ROOT, stdout=self.out.open("w"), stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
        self.url = self._wait_url()

    def _wait_url(self, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = re.search(r"console: (http://\S+/)", self.out.read_text())
            if found:
                return found.group(1)
            assert self.proc.poll() is None, self.out.read_text()
            time.sleep(0.05)
        raise AssertionError("the console never started: " + self.out.read_text())

    def wait(self, timeout_s: float = 120.0) -> int:
        return self.proc.wait(timeout=timeout_s)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class Watched:
    """A page of ``browser`` with every console error, dialog and request kept."""

    def __init__(self, browser, url: str) -> None:
        self.page = browser.new_page()
        self.page.set_default_timeout(WAIT_MS)
        self.errors: list[str] = []
        self.dialogs: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("dialog", lambda d: (self.dialogs.append(d.message), d.dismiss()))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(url)

    def close(self) -> None:
        self.page.close()
