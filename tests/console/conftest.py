"""Fixtures of the console tests: the short protocol, sessions run with ``--monitor`` (killed
at the end), and Chromium through Playwright (Debian's browser; skipped where it is missing)."""

from __future__ import annotations

from pathlib import Path

import pytest
from console._console import CHROMIUM, Session, Watched, protocol_text


@pytest.fixture()
def protocol_file(tmp_path) -> Path:
    path = tmp_path / "console.yaml"
    path.write_text(protocol_text())
    return path


@pytest.fixture()
def brief_protocol_file(tmp_path) -> Path:
    """The short protocol with two learning trials, four trials in all (the catch block's two
    included): for the tests of what a live session serves, streams or survives, whatever its
    length (each trial of a live session costs its length in wall time and in CPU)."""
    path = tmp_path / "console-brief.yaml"
    path.write_text(protocol_text(learning=2))
    return path


@pytest.fixture()
def sessions():
    started: list[Session] = []

    def start(*args, **kwargs) -> Session:
        session = Session(*args, **kwargs)
        started.append(session)
        return session

    yield start
    for session in started:
        session.close()


@pytest.fixture(scope="module")
def browser():
    """One Chromium for a module's tests.  Not one for the whole run: while Playwright's sync
    API is up, its event loop counts as running in this thread, and the ``asyncio.run`` of the
    later modules' websocket clients fails ("cannot be called from a running event loop")."""
    if not CHROMIUM.exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (Debian's chromium package)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        # --no-sandbox: the test machine runs as root, where Chromium's sandbox cannot start
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture()
def pages(browser):
    opened: list[Watched] = []

    def open_page(url: str) -> Watched:
        page = Watched(browser, url)
        opened.append(page)
        return page

    yield open_page
    for page in opened:
        page.close()
