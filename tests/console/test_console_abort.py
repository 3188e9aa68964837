"""The console's abort, with the token, ends the session through the same force ramp as every
other ending: the udp controller's own force log (the stand-in of the device, which keeps its
own rate) shows the ramp, as for Ctrl-C (``tests/session/test_interrupt.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest
from console._console import TOKEN, environment, protocol_text
from session.test_interrupt import TOKEN as UDP_TOKEN
from session.test_interrupt import (
    assert_host_ramp,
    free_port,
    guard_ramp_ticks,
    ramp_of,
    read_log,
    start_controller,
    wait_for_strong_force,
)

from motorlab.recording import read_manifest

RAMP_S = 0.08  # the test protocol's ramp_down_s
RATE_HZ = 500
#: The learning trials' length, s: the session never reaches its end.
LEARNING_S = 60.0


#: Sessions the test runs at most until an abort lands at a force worth ramping.
ATTEMPTS = 3
#: The force an abort must land at for the ramp to be told from a step, N.
STRONG_N = 0.2


def abort_a_session(folder: Path, protocol: Path, sessions, pages):
    """One udp session aborted from the browser's button during its first trial's swing:
    (session, study, force log, page)."""
    folder.mkdir()
    port = free_port()
    log = folder / "force.csv"
    controller = start_controller(port, log)
    study = folder / "study"
    session = sessions(protocol, study, "--monitor", "0", device=f"udp:127.0.0.1:{port}",
                       env=environment(MOTORLAB_CONSOLE_TOKEN=TOKEN,
                                       MOTORLAB_UDP_TOKEN=UDP_TOKEN))  # fmt: skip
    page = pages(session.url).page
    page.fill("#token", TOKEN)
    try:
        wait_for_strong_force(log, session.proc, session.out)
        page.click("#abort")
        assert session.wait() == 1, session.out.read_text()
    finally:
        controller.wait(timeout=10)  # it stops on the session's bye
    return session, study, log, page


def test_abort_from_the_console_ramps_the_force_down_and_ends_the_session(
    tmp_path, sessions, pages
):
    protocol = tmp_path / "console.yaml"
    # Trials far longer than the session lasts: the abort ends the first trial whatever a
    # loaded machine takes between the click and the runner reading it (seconds at load 15,
    # which with 3 s trials let the abort land between trials or in the second one).
    protocol.write_text(protocol_text(learning=2, learning_s=LEARNING_S))
    # Where in the swing the abort lands is the loaded browser's to say: a ramp from near a
    # zero crossing cannot be told from a step, so such a session is run once more.
    starts = []
    for attempt in range(ATTEMPTS):
        session, study, log, page = abort_a_session(tmp_path / f"attempt-{attempt}", protocol,
                                                    sessions, pages)  # fmt: skip
        rows = ramp_of(read_log(log))
        starts.append(abs(rows[0, 3]))
        if starts[-1] > STRONG_N:
            break
    out = session.out.read_text()
    assert "session aborted (operator abort during a trial)" in out
    assert "dropped (abort)" in out and "force ramped to zero" in out

    # The force the device rendered: the guard's ramp, linear from the force at the abort
    # down to exactly zero (before it, the swing may already have been falling as the click
    # arrived), as for Ctrl-C.
    assert starts[-1] > STRONG_N, (
        f"every abort came near a zero of the swing: ramps from {starts} N"
    )
    ticks = guard_ramp_ticks(protocol)
    assert ticks == RAMP_S * RATE_HZ
    assert_host_ramp(rows, ticks, RAMP_S)

    manifest = read_manifest(study / "sub-P01" / "ses-A" / "session.json")
    assert manifest["status"] == "aborted"
    dropped = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert dropped[-1]["reason"] == "abort"
    assert manifest["events"][-1]["type"] == "session_aborted"
    page.wait_for_function("() => window.motorlab.state.status === 'aborted'")
    # every drop (a loaded machine may have dropped an earlier attempt for a link loss) ramped
    assert page.text_content("#ramps").startswith(f"{len(dropped)} trial(s)")


def test_abort_from_the_console_ends_a_session_whose_screen_waits_for_space(
    tmp_path, protocol_file, sessions, pages
):
    """An attended mouse session (headless, so no key ever comes) holds its first screen until
    SPACE; the browser's Abort button ends it there, through the runner's own abort."""
    pytest.importorskip("pygame")
    study = tmp_path / "study"
    session = sessions(protocol_file, study, "--monitor", "0", "--attended", device="mouse")
    page = pages(session.url).page
    page.fill("#token", TOKEN)
    # Begun (the device and the window are up) and no trial started: the screen is waiting.
    page.wait_for_function("() => window.motorlab.state && "
                           "window.motorlab.state.status === 'running'")  # fmt: skip
    assert page.evaluate("() => window.motorlab.state.trial") is None
    page.click("#abort")
    assert session.wait() == 1, session.out.read_text()
    out = session.out.read_text()
    assert "session aborted (operator abort from the console)" in out, out
    assert "session aborted: resume with the same command and --resume" in out

    manifest = read_manifest(study / "sub-P01" / "ses-A" / "session.json")
    assert manifest["status"] == "aborted" and manifest["trials"] == []
    last = manifest["events"][-1]
    assert (last["type"], last["reason"]) == ("session_aborted", "operator abort from the console")
    assert not [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    page.wait_for_function("() => window.motorlab.state.status === 'aborted'")
