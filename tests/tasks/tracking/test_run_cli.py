"""`motorlab run` of a tracking protocol on the mouse, as a separate process: the command's own
``main()`` (parsing, planning, the window, the session, exit codes), headless.

SDL's dummy video driver has no pointer to move, so the process runs through
:data:`~tasks.tracking._pointer.LAUNCHER`, which installs the circling pointer as
``pygame.mouse.get_pos`` before the command starts.  What is checked is what the files say:
the planned trials in order with their plants, the cursor the plant makes of the recorded
hand, a complete manifest that lists every file with its SHA-256, and a second run of the
same participant refused in one line with nothing changed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from tasks.tracking._pointer import LAUNCHER
from tasks.tracking.test_live import DOC

from motorlab.recording import StudyLayout, read_trial

TESTS = Path(__file__).resolve().parents[2]

# The library-path test's short protocol (1.5 s trials at 500 Hz, a lenient watchdog), with a
# third phase: three plants in three trials.
PROTOCOL = DOC.format(plant="{kind: rotation, angle_deg: -60}", rate=500).replace(
    "rates:", "  - {name: mirror, trials: 1, plant: {kind: mirror, axis_deg: 0}}\nrates:"
)


def run_with_pointer(*args, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    return subprocess.run(
        [sys.executable, "-c", LAUNCHER, str(TESTS), "500", *map(str, args)],
        capture_output=True, text=True, env=env, timeout=timeout, cwd=TESTS.parent,
    )  # fmt: skip


def plant_matrix(plant: dict) -> np.ndarray:
    """The plant's 2x2 matrix from its definition (rotation by the angle; reflection about the
    axis at ``axis_deg``: [[cos 2a, sin 2a], [sin 2a, -cos 2a]])."""
    if plant["kind"] == "rotation":
        a = math.radians(plant["angle_deg"])
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    if plant["kind"] == "mirror":
        a = 2 * math.radians(plant["axis_deg"])
        return np.array([[math.cos(a), math.sin(a)], [math.sin(a), -math.cos(a)]])
    return np.eye(2)


def digest(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` but the session lock (each claim writes its own
    process into it)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".session.lock"}  # fmt: skip


def test_motorlab_run_records_a_tracking_session_on_the_mouse_and_never_overwrites_it(tmp_path):
    protocol = tmp_path / "cli-mouse.yaml"
    protocol.write_text(PROTOCOL)
    study = tmp_path / "study"
    args = ("run", protocol, "-p", "P07", "--device", "mouse", "--data", study, "--headless")
    out = run_with_pointer(*args)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "session complete" in out.stdout, out.stdout

    records = [read_trial(f.path) for f in StudyLayout(study).iter_trial_files()]
    assert [(r.metadata["phase"], r.metadata["plant"]["kind"]) for r in records] == [
        ("baseline", "direct"), ("exposure", "rotation"), ("mirror", "mirror")]  # fmt: skip
    for record in records:
        s = record.samples
        assert len(s) == 750  # 1.5 s at 500 Hz, every tick recorded
        hand = np.column_stack([s["hand_x_m"], s["hand_y_m"]])
        cursor = np.column_stack([s["cursor_x_m"], s["cursor_y_m"]])
        m = plant_matrix(record.metadata["plant"])
        np.testing.assert_allclose(cursor, hand @ m.T, rtol=0, atol=1e-12)
        assert np.hypot(*hand.T).max() > 0.015  # the pointer really moved the hand
        assert not np.column_stack([s["force_x_n"], s["force_y_n"]]).any()  # no motors
        assert record.metadata["device"] == "mouse"

    session = study / "sub-P07" / "ses-tracking"
    manifest = json.loads((session / "session.json").read_text())
    assert manifest["status"] == "complete" and manifest["task"] == "tracking"
    assert manifest["participant"] == "P07" and manifest["device"] == "mouse"
    planned = manifest["schedule"]["trials"]
    assert [t["phase"] for t in planned] == ["baseline", "exposure", "mirror"]
    assert [t["run"] for t in manifest["trials"]] == [1, 2, 3]
    for entry in manifest["trials"]:  # every file listed, with the SHA-256 it has on disk
        path = session / entry["file"]
        assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]
    assert "P07" in (study / "participants.tsv").read_text()

    before = digest(study)
    again = run_with_pointer(*args)
    assert again.returncode == 2, again.stdout + again.stderr
    assert len(again.stderr.strip().splitlines()) == 1, again.stderr
    assert "--resume" in again.stderr and "--force" in again.stderr
    assert digest(study) == before  # nothing written, nothing replaced
