"""Ctrl-C and SIGTERM during a live session, sent to its whole process group as a terminal does.

The session runs in its own process group (``start_new_session``); ``os.killpg`` delivers the
signal to the session process and to its real-time loop process at once.  The force must ramp
to zero through the guard (never a step), the manifest must say ``interrupted``, the exit code
is 130 without a traceback, and ``--resume`` completes the session.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from devices.realtime_peer import aborted_by_a_loaded_machine, raised_priority

from motorlab.protocol import load_protocol
from motorlab.recording import StudyLayout
from motorlab.session.safety import SafetyGuard

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "0x5eed5eed0badf00d"
RAMP_S = 0.08  # the test protocol's ramp_down_s (the shipped protocol uses the default 0.05)

# Not the shipped durations: 2.5 s learning trials, 1.6 s catch trials switching at 0.7 s, one
# catch block (no wash-out), a slower ramp, and a lenient watchdog for a loaded test machine.
PROTOCOL = """\
format_version: 1
name: interrupt-test
seed: 5
systems:
  low: {m: 1.0, b: 2.4, k: 40, G: 0.272}
  high: {m: 0.8, b: 2.4, k: 64, G: 0.32}
  high-d: {m: 0.8, b: 3.6, k: 64, G: 0.32}
defaults:
  learning:
    system: low
    trials_first_day: 2
    trials_later_days: 2
    trial_duration_s: 2.5
    criterion: {window: 2, required: 2, tolerance: 0.05}
    extension_trials: 1
    max_extensions: 0
  catch:
    blocks: 1
    trial_duration_s: 1.6
    switch_time_s: 0.7
    washout: {trials: 1, duration_s: 0.9}
  rates: {haptic_hz: 500, display_hz: 50}
  safety: {ramp_down_s: %(ramp)s, watchdog_period_s: 0.25}
  display: {width_px: 320, height_px: 200, pixels_per_m: 1500, block_width_px: 20,
            block_height_px: 20, spring_rest_px: 70}
seating_order: {mode: fixed, order: [A]}
seatings:
  - id: A
    title: Damping
    nominal: high
    levels: [high, high-d]
""" % {"ramp": RAMP_S}


@pytest.fixture()
def protocol_file(tmp_path) -> Path:
    path = tmp_path / "interrupt.yaml"
    path.write_text(PROTOCOL)
    return path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def environment() -> dict:
    # The token travels in the environment, never on a command line (ps shows those).
    return {**os.environ, "MOTORLAB_UDP_TOKEN": TOKEN, "SDL_VIDEODRIVER": "dummy"}


def start_controller(port: int, log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate",
         "500", "--quiet", "--force-log", str(log)],
        env=environment(), cwd=ROOT, preexec_fn=raised_priority,
    )  # fmt: skip


def start_session(protocol: Path, study: Path, device: str, out: Path, *extra: str):
    return subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "run", str(protocol), "-p", "P01", "-s", "A",
         "--device", device, "--data", str(study), "--headless", *extra],
        env=environment(), cwd=ROOT, stdout=out.open("w"), stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )  # fmt: skip


def read_log(path: Path) -> np.ndarray:
    """The controller's force log: t_s, fx_cmd_n, fy_cmd_n, fx_n, fy_n per device tick."""
    if not path.exists():
        return np.zeros((0, 5))
    with path.open() as fh:
        rows = [r for r in csv.reader(fh)][1:]
    rows = [r for r in rows if len(r) == 5]  # a row being written has fewer cells
    return np.array(rows, dtype=float).reshape(-1, 5)


def wait_for_strong_force(
    log: Path, proc: subprocess.Popen, out: Path, *, timeout_s: float = 60.0
) -> None:
    """Return once the first trial has run 1 s and the rendered force is near its running peak,
    so that the ramp starts from a force worth ramping (the log is at most 0.1 s behind)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode() + out.read_text()
        rows = read_log(log)
        on = np.flatnonzero(rows[:, 3] != 0.0) if rows.size else []
        if len(on) and rows[-1, 0] - rows[on[0], 0] > 1.0:
            recent = np.abs(rows[on[0] :, 3])
            if recent[-1] >= 0.6 * recent.max() and recent[-1] > 0.3:
                return
        time.sleep(0.005)
    raise AssertionError("the first trial never rendered a force")


def ramp_of(rows: np.ndarray) -> np.ndarray:
    """The last stretch of rendered force before it became zero for good: the log's rows from
    the last peak of |fx| (after which |fx| never rises) to the first zero."""
    fx = rows[:, 3]
    nonzero = np.flatnonzero(fx != 0.0)
    assert nonzero.size, "no force was ever rendered"
    last = int(nonzero[-1])
    assert np.all(fx[last + 1 :] == 0.0)
    assert last + 1 < len(fx), "the force never reached zero"
    start = last
    while start > 0 and abs(fx[start - 1]) >= abs(fx[start]):
        start -= 1
    return rows[start : last + 2]


def guard_ramp_ticks(protocol: Path) -> int:
    """The ticks of the guard's ramp to zero in a session of ``protocol``."""
    settings = load_protocol(protocol).defaults
    return SafetyGuard(settings.safety, settings.rates.haptic_hz).ramp_ticks


def assert_host_ramp(rows: np.ndarray, ticks: int, ramp_s: float) -> None:
    """The controller's log from :func:`ramp_of` shows a ramp to exactly zero, not a step.

    The stretch may begin with the swing's own fall (the signal or click can come after the
    swing's last peak).  The host's ramp is linear in its ticks from its last command, and the
    controller renders the newest command each of its own ticks, so a loaded machine skips or
    repeats some: timing the rows against a line fails a ramp rendered exactly (it did, with
    the swing's fall in the stretch).  So the ramp is found by its values, each a whole number
    of the guard's ``ticks`` down from its start (:func:`host_ramp_start`).  A host that
    stalled past the controller's command timeout leaves the ramp to the controller's own
    (``test_a_killed_session_leaves_the_controller_ramping_its_force_to_zero``); then only
    the shape is checked."""
    t, fx = rows[:, 0], np.abs(rows[:, 3])
    assert np.all(np.diff(fx) <= 0.0) and fx[-1] == 0.0  # monotone, down to zero
    values = np.unique(fx[1:-1])
    assert len(values) >= ticks / 4, f"{len(values)} intermediate values: a step, not a ramp"
    steps = -np.diff(fx)
    assert steps.max() <= 0.25 * fx[0], f"a jump of {steps.max() / fx[0]:.0%} of the force"
    if not np.array_equal(rows[:, 1], rows[:, 3]):  # the controller's own ramp took over
        return
    found = host_ramp_start(fx, ticks)
    assert found is not None, "the rendered force is not the host's linear ramp"
    i, j0 = found
    assert fx[i] > 0.0 and j0 <= ticks / 4, (fx[i], j0)  # the ramp's start was rendered
    k = np.round(fx[i:] / fx[i] * (ticks - j0))
    assert k[-1] == 0 and np.diff(k).min() >= -ticks / 4, k  # no skip of a quarter
    assert 0.5 * ramp_s <= t[-1] - t[i] <= 3 * ramp_s, t[-1] - t[i]


def host_ramp_start(values: np.ndarray, ticks: int) -> tuple[int, int] | None:
    """Where the host's ramp begins in ``values`` (|force| rendered per controller tick, falling
    to zero): ``(i, j0)``, the first row ``i`` from which every value is ``f * (1 - j / ticks)``
    for whole ``j`` (the guard's ramp from its last command ``f``; a controller that skipped or
    repeated host ticks skips or repeats a ``j``), ``values[i]`` being ``j0`` ticks into it.
    None if no row is.  The swing before the signal is not on that grid, however it curves."""
    for i in range(len(values) - 1):
        for j0 in range(ticks // 4 + 1):
            grid = values[i:] / values[i] * (ticks - j0)
            if np.all(np.abs(grid - np.round(grid)) < 1e-6 * ticks):
                return i, j0
    return None


def _controller_log(ticks: int, *, host_hz: float, device_hz: float, force: float = 1.1,
                    j_of_row=None) -> np.ndarray:  # fmt: skip
    """A controller's log of a swing whose fall is cut by the host's ramp: the swing's rise and
    part of its fall (a cosine, not on the ramp's grid), then the guard's ramp from ``force``
    over ``ticks`` host ticks as the controller renders it, row by row at its own rate
    (``j_of_row(k)``: the host tick row ``k`` shows; by default the rates' own), then zeros."""
    swing_t = np.arange(0.0, 0.3, 1.0 / device_hz)
    swing = 1.3 * np.sin(np.pi * swing_t / 0.4)  # peak at 0.2 s, falling to ~1.1 at 0.3 s
    fall = swing * force / swing[-1]
    n = int(np.ceil(ticks * device_hz / host_hz)) + 1
    j_of_row = j_of_row or (lambda k: min(ticks, int(k * host_hz / device_hz)))
    ramp = np.array([force * (1.0 - j_of_row(k) / ticks) for k in range(n)])
    fx = np.concatenate([fall, ramp, np.zeros(20)])
    t = np.arange(fx.size) / device_hz
    return np.stack([t, fx, np.zeros_like(fx), fx, np.zeros_like(fx)], axis=1)


@pytest.mark.parametrize(
    "ticks, host_hz, device_hz",
    [(10, 500.0, 1000.0), (40, 1000.0, 1000.0), (250, 1000.0, 500.0), (40, 500.0, 2000.0)],
)
def test_the_ramp_check_takes_the_guard_s_ramp_at_other_lengths_and_rates(
    ticks, host_hz, device_hz
):
    # The check the SIGINT and console tests make, on logs whose every value is known: exact
    # ramps pass at other ramp lengths and rates than the shipped protocol's, with the host
    # ticks a loaded machine skips and repeats too; a step, a curve and a short ramp fail.
    ramp_s = ticks / host_hz
    assert_host_ramp(ramp_of(_controller_log(ticks, host_hz=host_hz, device_hz=device_hz)),
                     ticks, ramp_s)  # fmt: skip
    rng = np.random.default_rng(ticks)
    jumps = np.cumsum(rng.choice([0, 1, 1, 2], size=4 * ticks))  # skipped and repeated ticks
    ragged = _controller_log(ticks, host_hz=host_hz, device_hz=host_hz,
                             j_of_row=lambda k: min(ticks, int(jumps[k])))  # fmt: skip
    assert_host_ramp(ramp_of(ragged), ticks, ramp_s)
    step = _controller_log(ticks, host_hz=host_hz, device_hz=device_hz,
                           j_of_row=lambda k: 0 if k < 3 else ticks)  # fmt: skip
    curve = _controller_log(
        ticks,
        host_hz=host_hz,
        device_hz=device_hz,
        j_of_row=lambda k: min(ticks, ticks * (1 - np.exp(-k / ticks * 4))),
    )
    per_row = host_hz / device_hz  # host ticks a controller row
    short = _controller_log(ticks, host_hz=host_hz, device_hz=device_hz,
                            j_of_row=lambda k: min(ticks, int(4 * k * per_row)))  # fmt: skip
    for bad in (step, curve, short):
        with pytest.raises(AssertionError):
            assert_host_ramp(ramp_of(bad), ticks, ramp_s)


def test_sigint_to_the_process_group_ramps_the_force_and_resume_completes(tmp_path, protocol_file):
    port = free_port()
    device = f"udp:127.0.0.1:{port}"
    study = tmp_path / "study"
    log = tmp_path / "force.csv"
    controller = start_controller(port, log)
    session = start_session(protocol_file, study, device, tmp_path / "out.txt")
    try:
        wait_for_strong_force(log, session, tmp_path / "out.txt")
        os.killpg(session.pid, signal.SIGINT)  # the session and its loop process, at once
        _, err = session.communicate(timeout=30)
    finally:
        if session.poll() is None:
            os.killpg(session.pid, signal.SIGKILL)
        controller.wait(timeout=10)  # it stops on the session's bye
    err = err.decode()
    assert session.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines() == [
        "session interrupted by SIGINT: resume with the same command and --resume"
    ]

    # The controller's log: a ramp over ramp_down_s to exactly zero, not a step.
    rows = ramp_of(read_log(log))
    f0 = abs(rows[0, 3])
    assert f0 > 0.2, f"the ramp starts from {f0:.3f} N: the signal came too late in the swing"
    ticks = guard_ramp_ticks(protocol_file)
    assert ticks == RAMP_S * 500
    assert_host_ramp(rows, ticks, RAMP_S)

    manifest = json.loads((study / "sub-P01" / "ses-A" / "session.json").read_text())
    assert manifest["status"] == "interrupted"
    events = manifest["events"]
    assert {"type": "interrupted", "signal": "SIGINT"}.items() <= events[-1].items()
    dropped = [e for e in events if e["type"] == "trial_dropped"]
    # (a loaded machine may have dropped an earlier attempt of run 1 for a link loss)
    assert (dropped[-1]["run"], dropped[-1]["reason"]) == (1, "interrupted")
    assert manifest["trials"] == []

    # --resume, with the controller started again, completes the session.  (On a heavily
    # loaded machine the 50 ms link-loss rule can drop three trials in a row, and the unattended
    # session then stops as "aborted", exit 1; that is resumable too, so resume once more.)
    for attempt in range(3):
        controller = start_controller(port, tmp_path / f"force-{attempt}.csv")
        out = tmp_path / f"out-{attempt}.txt"
        try:
            again = start_session(protocol_file, study, device, out, "--resume")
            _, err = again.communicate(timeout=120)
        finally:
            controller.wait(timeout=10)
        said = err.decode() + out.read_text()
        assert again.returncode == 0 or aborted_by_a_loaded_machine(said), said
        if again.returncode == 0:
            break
    assert again.returncode == 0, err.decode() + out.read_text()
    manifest = json.loads((study / "sub-P01" / "ses-A" / "session.json").read_text())
    assert manifest["status"] == "complete"
    runs = [t["run"] for t in manifest["trials"]]
    assert runs == [1, 2, 3, 4]  # 2 learning + 1 catch block of 2 levels
    assert len(list(StudyLayout(study).iter_trial_files())) == 4


def test_sigterm_mid_trial_with_a_simulated_participant(tmp_path, protocol_file):
    study = tmp_path / "study"
    session = start_session(protocol_file, study, "sim:adaptive", tmp_path / "out.txt")
    manifest_path = study / "sub-P01" / "ses-A" / "session.json"
    try:
        deadline = time.monotonic() + 60
        while not manifest_path.exists():  # the session is written once the loop is up
            assert time.monotonic() < deadline and session.poll() is None
            time.sleep(0.01)
        time.sleep(1.0)  # into the first 2.5 s trial
        os.killpg(session.pid, signal.SIGTERM)
        _, err = session.communicate(timeout=30)
    finally:
        if session.poll() is None:
            os.killpg(session.pid, signal.SIGKILL)
    err = err.decode()
    assert session.returncode == 130 and "Traceback" not in err, err
    manifest = json.loads(manifest_path.read_text())
    assert manifest["status"] == "interrupted"
    dropped = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert [d["reason"] for d in dropped] == ["interrupted"]
    # the guard's own record of the trip (the trial's closing "abort" event has no reason)
    trips = [e for e in dropped[0]["events"] if e["type"] == "abort" and "reason" in e]
    assert [e["reason"] for e in trips] == ["interrupted (SIGINT or SIGTERM)"]
    # The resume without pacing: what it must do is complete the interrupted session, and the
    # SIGINT test above resumes one in real time; paced, this resume was 8 s of the test's 20.
    resumed = start_session(protocol_file, study, "sim:adaptive", tmp_path / "o2.txt", "--resume",
                            "--fast")  # fmt: skip
    _, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err.decode()
    manifest = json.loads(manifest_path.read_text())
    assert manifest["status"] == "complete"
    assert [t["run"] for t in manifest["trials"]] == [1, 2, 3, 4]
    assert load_protocol(protocol_file).seating("A").settings.safety.ramp_down_s == RAMP_S


def test_a_killed_session_leaves_the_controller_ramping_its_force_to_zero(tmp_path, protocol_file):
    """SIGKILL to the session and its loop: nothing on motorlab's side can ramp the force, so
    the controller must, once its command timeout (50 ms) passes: linearly over its ``--ramp``
    (50 ms by default), from the force it last rendered, never a step."""
    port = free_port()
    log = tmp_path / "force.csv"
    controller = start_controller(port, log)
    session = start_session(protocol_file, tmp_path / "study", f"udp:127.0.0.1:{port}",
                            tmp_path / "out.txt")  # fmt: skip
    try:
        wait_for_strong_force(log, session, tmp_path / "out.txt")
        os.killpg(session.pid, signal.SIGKILL)
        session.wait(timeout=10)
        time.sleep(0.5)  # timeout and ramp are long over; the controller serves on, at zero
        controller.send_signal(signal.SIGTERM)
        assert controller.wait(timeout=10) == 0
    finally:
        if session.poll() is None:
            os.killpg(session.pid, signal.SIGKILL)
        if controller.poll() is None:
            controller.kill()
    rows = read_log(log)
    t, fx_cmd, fx = rows[:, 0], rows[:, 1], rows[:, 3]
    # The ramp: every row after the last one that rendered the command as commanded.
    held = int(np.flatnonzero(fx == fx_cmd)[-1])
    ramp_t, ramp_fx = t[held:], np.abs(fx[held:])
    f0 = ramp_fx[0]
    assert f0 > 0.2, f"the ramp starts from {f0:.3f} N: the kill came too late in the swing"
    assert np.all(np.diff(ramp_fx) <= 0.0) and ramp_fx[-1] == 0.0  # monotone, down to zero
    # Every row of the ramp is the line from f0 to zero over the 50 ms ramp, at the time the
    # file records for the row (the controller renders and logs each tick at one time, logged
    # to 1 us): never a step, whatever this machine's scheduling.  Before: the steps between
    # rows were held under a quarter of f0, and a loaded machine that left the controller
    # unscheduled for 10 ms made a step of 39 % in the file (failing 3 of 3 runs at a load of
    # 20-30) while the controller rendered its ramp exactly.
    line = f0 * np.clip(1.0 - (ramp_t - ramp_t[0]) / 0.05, 0.0, None)
    np.testing.assert_allclose(ramp_fx, line, rtol=0, atol=1e-4 * f0)
    assert ((ramp_fx > 0) & (ramp_fx < f0)).any()  # a ramp was rendered, not a step to zero
    # the force held at the last command no longer than the command timeout (plus a stall)
    last_cmd = int(np.flatnonzero(np.diff(fx_cmd) != 0.0)[-1]) + 1
    assert t[held] - t[last_cmd] <= 0.05 + 0.1
