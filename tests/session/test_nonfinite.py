"""A non-finite sample from the device: the trial is dropped, and the next one starts clean.

The guard trips on a NaN or infinite position or velocity and ramps the force to zero.  The
next trial's engine must start from a finite state even when the device still reports the
non-finite value at its first tick (a bridge holds the last sample it received), so the session
pauses as after any safety trip instead of dying with ``x1 must be finite``.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from _hands import ScriptedHand
from _protocols import ONE_SECOND_TRIALS

import motorlab.devices.registry as registry
from motorlab.devices.base import HandState
from motorlab.protocol import compile_schedule, load_protocol, loads_protocol
from motorlab.session.constraint import YConstraint
from motorlab.session.live import LiveOptions
from motorlab.session.machine import SessionMachine
from motorlab.session.rtloop import run_paced_trial
from motorlab.session.safety import SafetyGuard
from motorlab.session.seating import SeatingRecorder
from motorlab.tasks.resonance.live import run_live_session

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
PROTOCOL = load_protocol(SHORT)
SETTINGS = PROTOCOL.seating("A").settings


class BrokenEncoder(ScriptedHand):
    """A 1 Hz, 4 cm hand whose reading turns non-finite at ``bad_from`` (counted in reads over
    the whole session) and stays so for ``bad_reads`` reads: a bridge holding its last value."""

    name = "broken"

    def __init__(self, *, bad_from: int, bad_reads: int, value: float = math.nan) -> None:
        self.bad = range(bad_from, bad_from + bad_reads)
        self.value = value
        self.reads = 0

    def read(self, t_s: float) -> HandState:
        self.reads += 1
        if self.reads - 1 in self.bad:
            return HandState(self.value, 0.0, 0.0, 0.0)
        w = 2 * math.pi
        return HandState(0.04 * math.sin(w * t_s), 0.04 * w * math.cos(w * t_s), 0.0, 0.0)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_the_trial_after_a_nonfinite_sample_starts_from_a_finite_state(value):
    plan = compile_schedule(PROTOCOL, "P01", "A", blocks=1)
    spec = SessionMachine(PROTOCOL, plan).next_trial()  # 2 s, 1000 ticks
    # bad from tick 500 of the first trial (which then ramps for 26 ticks) to tick 9 of the second
    device = BrokenEncoder(bad_from=500, bad_reads=36, value=value)
    guard = SafetyGuard(SETTINGS.safety, spec.rate_hz)  # one guard for the loop's life
    constraint = YConstraint(SETTINGS.y_constraint)
    stops = []
    for _ in range(3):
        result = run_paced_trial(spec, device, guard=guard, constraint=constraint, paced=False)
        stops.append(result.stop)
        s = result.data.samples
        # the engine never saw the bad value: the virtual block stays finite
        assert np.all(np.isfinite(s["x2_m"])) and np.all(np.isfinite(s["force_cmd_n"]))
        if result.stop:
            trip = [e for e in result.data.events if e["type"] == "safety"]
            assert trip[0]["reason"] == "nonfinite state"
            assert s["force_cmd_n"][-1] == 0.0
    assert stops == ["safety", "safety", ""]


def test_a_session_pauses_after_a_nonfinite_sample_and_completes(tmp_path, monkeypatch):
    pytest.importorskip("pygame")
    # short.yaml with 1 s trials and a lenient watchdog: this in-process loop also draws, on a
    # loaded machine.  The reading turns bad half-way into the first trial (the reads are
    # counted over the session: what follows does not depend on the trials' length).
    text = SHORT.read_text().replace("  rates: {", "  safety: {watchdog_period_s: 0.5}\n  rates: {")
    for old, new in ONE_SECOND_TRIALS:
        assert old in text, old
        text = text.replace(old, new)
    protocol = loads_protocol(text, filename="short-lenient.yaml")
    device = BrokenEncoder(bad_from=250, bad_reads=36)
    # The in-process loop (the mouse's path) with this device in the mouse's place.
    monkeypatch.setattr(registry, "open_device", lambda *a, **k: device)
    plan = compile_schedule(protocol, "P01", "A", blocks=1)
    recorder = SeatingRecorder.open(tmp_path, protocol, plan, device="mouse")
    out = io.StringIO()
    options = LiveOptions(device="mouse", headless=True, attended=False)
    with recorder:
        outcome = run_live_session(protocol, recorder, options, out=out)
    assert outcome.status == "complete"
    manifest = json.loads(recorder.manifest_path.read_text())
    assert manifest["status"] == "complete"
    dropped = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert [(d["run"], d["reason"]) for d in dropped] == [(1, "safety"), (1, "safety")]
    assert dropped[0]["events"][0]["reason"] == "nonfinite state"
    assert [t["run"] for t in manifest["trials"]] == [1, 2, 3, 4]
    assert "dropped (safety)" in out.getvalue()
