"""The live console in Chromium: a simulated participant's real-time session with ``--monitor``.

One session serves two pages: a watcher without the token, and the operator with it.  The
watcher's controls are refused and change nothing; the operator's note (hostile markup) goes
into the manifest and stays inert text in both pages.  What the pages show is compared with
what the session wrote: the trial counter with the manifest, the last sample of a trial with
the trial file's sample at the same tick.
"""

from __future__ import annotations

from urllib.parse import urlsplit

import numpy as np
from console._console import IMG_TEXT, SCRIPT_TEXT, TOKEN, protocol_text

from motorlab.recording import read_manifest, read_trial

#: The state the page holds, as JavaScript.
STATE = "window.motorlab.state"


#: What Chromium logs for every refused control (a 403 answer): expected, and counted.
REFUSED_LOG = "Failed to load resource: the server responded with a status of 403 (Forbidden)"


def refused_after(page, button: str) -> str:
    """Click a control and return what the page says of its answer."""
    page.evaluate("() => { document.getElementById('refused').textContent = ''; }")
    page.click(button)
    page.wait_for_function("() => document.getElementById('refused').textContent !== ''")
    return page.text_content("#refused")


#: The learning trials' length, s: the operator's pause must land before the last trial starts,
#: and a starved Chromium took more than the 8 s of 1.2 s trials from the first trial to it.
LEARNING_S = 6.0
#: Learning trials: three leave the pause 19 s (four left it 25 s, and cost 6 s more of a
#: session that is as long as its trials); then the catch block's two.
LEARNING = 3
TRIALS = LEARNING + 2


def test_console_follows_the_session_and_the_watchers_controls_change_nothing(
    tmp_path, sessions, pages
):
    protocol = tmp_path / "console.yaml"
    protocol.write_text(protocol_text(learning=LEARNING, learning_s=LEARNING_S))
    study = tmp_path / "study"
    session = sessions(protocol, study, "--monitor", "0")
    watcher, operator = pages(session.url), pages(session.url)
    page = watcher.page

    # The operator pauses the session after the running trial: the pages have all the time
    # they need, whatever the machine's load.
    operator.page.fill("#token", TOKEN)
    operator.page.wait_for_function(f"() => {STATE} && {STATE}.trial")
    said = refused_after(operator.page, "#pause")
    assert said == "pause: done", f"{said}: the click came after the session's end"
    page.wait_for_function(f"() => {STATE}.status === 'paused'")
    paused_at = page.evaluate(f"() => {STATE}.recorded")
    assert paused_at >= 1 and f" of {TRIALS}" in page.text_content("#trial")

    # Without the token every control is refused (403), and nothing changes: still paused,
    # and (checked in the manifest below) no abort and no note of the watcher's.
    for button in ("#continue", "#abort"):
        assert refused_after(page, button).endswith("refused (no valid token)")
    page.fill("#note", "the watcher's note")
    assert refused_after(page, "#add-note").endswith("refused (no valid token)")
    state = page.evaluate("() => fetch('/api/state').then((r) => r.json())")
    assert state["status"] == "paused" and state["controls"]["wanted"] == "pause"
    assert state["recorded"] == paused_at

    # With it, a note with hostile markup goes in as text; then the session goes on.
    operator.page.fill("#note", IMG_TEXT)
    assert refused_after(operator.page, "#add-note") == "note: done"
    assert refused_after(operator.page, "#continue") == "continue: done"

    assert session.wait() == 0, session.out.read_text()
    page.wait_for_function(f"() => {STATE}.status === 'complete'")
    page.wait_for_function(f"() => {STATE}.results.length === {TRIALS}")

    manifest = read_manifest(study / "sub-P01" / "ses-A" / "session.json")
    assert manifest["status"] == "complete" and len(manifest["trials"]) == TRIALS
    notes = [e for e in manifest["events"] if e["type"] == "note"]
    assert [n["text"] for n in notes] == [IMG_TEXT]  # the watcher's never arrived
    kinds = [e["type"] for e in manifest["events"]]
    assert kinds.count("console_pause") == kinds.count("console_continue") == 1
    assert "session_aborted" not in kinds
    # (a loaded machine may drop an attempt for its watchdog; never for the watcher's controls)
    drops = [e["reason"] for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert not {"abort", "pause"} & set(drops), drops
    assert page.text_content("#trial") == f"{TRIALS} of {TRIALS}"
    # The dropped-trials table lists the drops, or says there were none (not a bare header).
    page.wait_for_function(f"() => {STATE}.dropped.length === {len(drops)}")
    cells = page.locator("#dropped td").all_text_contents()
    assert cells == ["none so far"] if not drops else len(cells) == 4 * min(len(drops), 10)

    # At least 20 trace updates a second of each trial (counted against the trial's own
    # ticks, so a slow browser does not decide it), and the last shown sample is the file's.
    runs = page.evaluate("() => window.motorlab.runs")
    rate_hz = 500.0
    for entry in manifest["trials"]:
        seen = runs[str(entry["run"])]
        span_s = (seen["last_tick"] - seen["first_tick"]) / rate_hz
        assert seen["frames"] / span_s >= 20.0, (entry["run"], seen)
    last = page.locator("#last-sample")
    run, tick = int(last.get_attribute("data-run")), int(last.get_attribute("data-tick"))
    assert run == TRIALS
    record = read_trial(study / "sub-P01" / "ses-A" / manifest["trials"][-1]["file"])
    assert tick == record.n_ticks - 1  # the trial's last tick
    for field in ("x1_m", "x2_m", "force_n"):
        shown = float(last.get_attribute(f"data-{field}"))
        assert shown == float(record.samples[field][tick]), field

    # The per-trial results are the analysis's (the file's frequency), drawn per run.
    results = page.evaluate(f"() => {STATE}.results")
    first = read_trial(study / "sub-P01" / "ses-A" / manifest["trials"][0]["file"])
    assert np.isclose(results[0]["values"]["frequency_hz"], first.metadata["frequency_hz"])

    # Hostile texts are inert: shown as text, no dialog, no element made of them, no request
    # anywhere but the console itself, and no error in either page's console.
    for w in (watcher, operator):
        assert w.page.text_content("#description") == IMG_TEXT
        assert SCRIPT_TEXT in w.page.text_content("#protocol")
        w.page.wait_for_function("(t) => document.getElementById('log').textContent.includes(t)",
                                 arg=IMG_TEXT)  # fmt: skip
        assert w.page.locator("img").count() == 0
        assert w.dialogs == []
        host = urlsplit(session.url).netloc
        assert all(urlsplit(url).netloc == host for url in w.requests), w.requests
    assert watcher.errors == [REFUSED_LOG] * 3  # continue, abort, note: nothing else
    assert operator.errors == []

    # A control once the session (and its server) has ended is said to be not sent.
    assert refused_after(operator.page, "#pause") == "pause: not sent (the console does not answer)"
