"""``motorlab monitor STUDY``: the study dashboard, read-only, never outside the study.

The study is simulated (one participant) and then made hostile as a shared folder could be:
a manifest listing files outside its folder, a participant folder and a trial file that are
symbolic links out of the study, and markup in a manifest's texts.  Every way of naming a path
through the URL (``../``, encoded, absolute, through the links) serves nothing outside.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import httpx2 as httpx
import pytest
from console._console import IMG_TEXT, ROOT, SCRIPT_TEXT, environment

from motorlab.console.study import StudyView
from motorlab.console.web import ServerThread
from motorlab.recording import read_trial
from motorlab.session.simulate import simulate_study
from motorlab.tasks.registry import task_named

SECRET = "the-secret-outside-the-study"


def task_of(manifest):
    return task_named(manifest.get("task"))


@pytest.fixture(scope="module")
def hostile_study(tmp_path_factory, protocol_text_module):
    base = tmp_path_factory.mktemp("dashboard")
    protocol = base / "console.yaml"
    protocol.write_text(protocol_text_module)
    study = base / "study"
    simulate_study(protocol, study, participants=1, jobs=1)  # in this process: a study to serve
    outside = base / "outside"
    (outside / "ses-A").mkdir(parents=True)
    (outside / "secret.mcap").write_text(SECRET)
    (outside / "ses-A" / "session.json").write_text(json.dumps({"status": SECRET, "trials": []}))
    (study / "sub-LINK").symlink_to(outside, target_is_directory=True)  # a folder out of it
    (sub,) = [p for p in study.iterdir() if p.name.startswith("sub-") and p.name != "sub-LINK"]
    session = next(sub.glob("ses-*"))
    (session / "sub-x_run-9999_learning.mcap").symlink_to(outside / "secret.mcap")
    manifest = json.loads((session / "session.json").read_text())
    recorded = len(manifest["trials"])
    manifest["trials"] += [{"run": 97, "file": "../../../outside/secret.mcap"},
                           {"run": 98, "file": str(outside / "secret.mcap")},
                           {"run": 99, "file": "sub-x_run-9999_learning.mcap"}]  # fmt: skip
    manifest["events"].append({"utc": "2026-01-01T00:00:00Z", "type": "note", "text": IMG_TEXT})
    (session / "session.json").write_text(json.dumps(manifest))
    return study, sub.name[4:], session.name[4:], recorded


@pytest.fixture(scope="module")
def protocol_text_module():
    from console._console import protocol_text

    return protocol_text(learning=2)


def test_the_dashboard_serves_nothing_outside_the_study(hostile_study):
    study, participant, session, recorded = hostile_study
    view = StudyView(study, task_of)
    with ServerThread(view.app(), "127.0.0.1", 0, flag="--port") as server:
        base = server.url.rstrip("/")
        rows = httpx.get(base + "/api/sessions").json()["sessions"]
        assert [(r["participant"], r["session"]) for r in rows] == [(participant, session)]
        assert rows[0]["status"] == "complete" and rows[0]["recorded"] == recorded + 3
        key = rows[0]["key"]
        trials = httpx.get(f"{base}/api/session/{key}").json()["trials"]
        assert [t["problem"] for t in trials[-3:]] == ["not a file of this session"] * 3
        assert all(t["problem"] is None and t["result"] for t in trials[:-3])
        good = trials[0]["file"]
        assert httpx.get(f"{base}/api/session/{key}/{good}").status_code == 200
        hostile = [
            f"/api/session/{key}/..%2F..%2F..%2Foutside%2Fsecret.mcap",
            f"/api/session/{key}/%2e%2e%2f%2e%2e%2f%2e%2e%2foutside%2fsecret.mcap",
            f"/api/session/{key}/sub-x_run-9999_learning.mcap",  # the link out
            f"/api/session/{key}/%2F{str(study.parent / 'outside' / 'secret.mcap')[1:]}",
            "/api/session/LINK~A",
            "/api/session/LINK~A/secret.mcap",
            "/api/session/..~..",
            "/api/session/%2e%2e",
            f"/api/session/{key}/{good}%00",
            "/static/..%2F..%2Fweb.py",
            "/static/%2e%2e/%2e%2e/etc/passwd",
            "/../../etc/passwd",
            "//etc/passwd",
            "/api/session/" + "%2e%2e%2f" * 8 + "etc%2fpasswd",
        ]
        for path in hostile:
            response = httpx.get(base + path)
            assert response.status_code == 404, (path, response.status_code)
            assert SECRET not in response.text and "root:" not in response.text
        # a POST changes nothing: there is nothing to post to
        assert httpx.post(f"{base}/api/session/{key}").status_code == 405
        # raw request lines the client library would normalise
        for target in ("/api/session/../../../etc/passwd", f"/api/session/{key}/../../x"):
            with httpx.Client() as client:
                request = client.build_request("GET", base + "/")
                request.url = request.url.copy_with(raw_path=target.encode())
                response = client.send(request)
            assert response.status_code == 404 and SECRET not in response.text


def test_monitor_shows_a_running_study_rising_in_the_browser(tmp_path, protocol_file, sessions,
                                                            pages):  # fmt: skip
    study = tmp_path / "study"
    # A session another machine wrote into the shared folder, with markup in its fields.
    forged = study / "sub-X" / "ses-A"
    forged.mkdir(parents=True)
    (forged / "session.json").write_text(json.dumps(
        {"status": IMG_TEXT, "updated_utc": SCRIPT_TEXT, "task": IMG_TEXT, "trials": [],
         "events": []}))  # fmt: skip
    dashboard = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "monitor", str(study), "--port", "0"],
        cwd=ROOT, env=environment(), stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = dashboard.stdout.readline()
        assert line.startswith("study dashboard: http://127.0.0.1:"), line
        watched = pages(line.split()[2])
        page = watched.page
        running = sessions(protocol_file, study, "--monitor", "0")
        counts = set()
        deadline = time.monotonic() + 120
        while running.proc.poll() is None and time.monotonic() < deadline:
            page.wait_for_timeout(200)
            counts.add(page.evaluate("() => (window.motorlabStudy.sessions[0] || {}).recorded"))
        assert running.wait() == 0
        page.wait_for_function("() => window.motorlabStudy.sessions[0].status === 'complete'")
        seen = sorted(c for c in counts if c is not None)
        assert len(seen) >= 3 and seen[-1] >= 4, seen  # it rose while the session ran
        assert page.text_content("#recorded") == "6"
        # Drill down: the session's trials, then one trial's traces, read from its file.
        page.click("#sessions tr[data-key='P01~A'] a")
        page.wait_for_function("() => document.querySelectorAll('#trials tr').length === 7")
        page.locator("#trials a").first.click()
        page.wait_for_function("() => window.motorlabStudy.trace !== null")
        trace = page.evaluate("() => window.motorlabStudy.trace")
        record = read_trial(next((study / "sub-P01" / "ses-A").glob("*run-0001_*.mcap")))
        assert trace["ticks"] == record.n_ticks
        step = trace["step"]
        assert trace["fields"]["x1_m"] == record.samples["x1_m"][::step].tolist()
        forged_row = page.locator("#sessions tr[data-key='X~A'] td")
        assert forged_row.nth(2).text_content() == IMG_TEXT  # shown as text
        assert "task:" in forged_row.nth(4).text_content()  # an unknown task is a problem
        assert page.locator("img").count() == 0
        assert watched.errors == [] and watched.dialogs == []
    finally:
        dashboard.terminate()
        dashboard.wait(timeout=10)
