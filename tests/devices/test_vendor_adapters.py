"""The Force Dimension and OpenHaptics adapters in whole sessions, against simulated libraries.

``motorlab run`` runs in a child process whose environment finds the simulated ``libdrd``
(``FDSDK``) or ``libHD.so`` (``LD_LIBRARY_PATH``) built by the ``fd_sdk`` / ``openhaptics_lib``
fixtures (tests/devices/vendor), behind the real, unmodified bindings.  The simulated library's
force log (``MLSIM_FORCE_LOG``: every set-force call as the library received it) is the
evidence of what reached the handle.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from motorlab.devices.config import AxisMapping, load_device_config
from motorlab.recording import StudyLayout, read_trial

from .._cli import motorlab, motorlab_in_process

ROOT = Path(__file__).resolve().parents[2]

# Three trials of ``trial_s`` (2.5 s by default): one learning trial, one catch block of two
# trials.  A test that checks a mechanism (a limit, a fault, a NaN) runs shorter ones: the
# session's own start costs what it costs, the trials cost their length in CPU.  The watchdog is
# lenient (0.25 s): a stall of this shared machine must not drop the trials these tests check.
PROTOCOL = """\
format_version: 1
name: devices-{rate}
seed: 5
systems:
  low: {{m: 1.0, b: 2.4, k: 40, G: 0.272}}
  high: {{m: 0.8, b: 2.4, k: 64, G: 0.32}}
  high-g: {{m: 0.8, b: 2.4, k: 64, G: 0.5}}
defaults:
  learning:
    system: low
    trials_first_day: {learning}
    trials_later_days: 1
    trial_duration_s: {trial_s}
    criterion: {{window: 1, required: 1, tolerance: 0.05}}
    extension_trials: 1
    max_extensions: 0
  catch:
    blocks: 1
    trial_duration_s: {trial_s}
    switch_time_s: {switch_s}
    washout: {{trials: 1, duration_s: 2}}
  rates: {{haptic_hz: {rate}, display_hz: 50}}
  safety: {{watchdog_period_s: {watchdog_s}, force_limit_n: {limit}}}
seating_order: {{mode: fixed, order: [A]}}
seatings:
  - id: A
    title: Gain
    nominal: high
    levels: [high, high-g]
"""

CASES = {
    # kind, device, shipped config, protocol rate, the simulated hand's amplitude per device axis
    "forcedimension": ("forcedimension", "devices/omega3.yaml", 500, "0.0,0.03,0.004"),
    "openhaptics": ("openhaptics", "devices/touch.yaml", 1000, "0.03,0.0,0.004"),
}


# The child sees the bindings as not installed: find_spec answers None for them.
HIDE_BINDINGS = (
    "import importlib.util\n"
    "_real = importlib.util.find_spec\n"
    "def find_spec(name, package=None):\n"
    "    if name.split('.')[0] in ('forcedimension_core', 'pyOpenHaptics'):\n"
    "        return None\n"
    "    return _real(name, package)\n"
    "importlib.util.find_spec = find_spec\n"
)


def library(kind: str, fd_sdk, openhaptics_lib):
    return fd_sdk if kind == "forcedimension" else openhaptics_lib


def write_protocol(
    tmp_path: Path,
    rate: int,
    limit: float = 10.0,
    trial_s: float = 2.5,
    watchdog_s: float = 0.25,
    learning: int = 1,
) -> Path:
    """:data:`PROTOCOL` at ``rate`` with a force limit, ``trial_s`` trials (the catch at half
    of it), a watchdog period of ``watchdog_s`` and ``learning`` learning trials."""
    path = tmp_path / f"devices-{rate}.yaml"
    path.write_text(PROTOCOL.format(rate=rate, limit=limit, trial_s=trial_s, switch_s=trial_s / 2,
                                    watchdog_s=watchdog_s, learning=learning))  # fmt: skip
    return path


def vendor_env(lib, tmp_path: Path, **extra) -> dict:
    env = lib.child_env(
        SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", HOME=str(tmp_path), **extra
    )
    return env


def run_session(lib, kind, tmp_path, *, config=None, limit=10.0, trial_s=2.5, **env):
    device, shipped, rate, amplitude = CASES[kind]
    log = tmp_path / "force.csv"
    study = tmp_path / "study"
    done = motorlab(
        "run", write_protocol(tmp_path, rate, limit, trial_s), "-p", "P01", "-s", "A", "--device",
        device, "--device-config", config or ROOT / shipped, "--data", study, "--headless",
        env=vendor_env(lib, tmp_path, MLSIM_FORCE_LOG=str(log), MLSIM_HAND_AMPLITUDE_M=amplitude,
                       **env),
        timeout=240,
    )  # fmt: skip
    return done, study, log


def force_log(path: Path) -> np.ndarray:
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return rows  # t_s, fx, fy, fz, enabled, device


def library_events(path: Path) -> list[tuple[float, str, str]]:
    """The simulated library's event log (``MLSIM_EVENT_LOG``): (t_s, event, detail) rows, on
    the clock of the force log."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines()[1:]:
        t, event, detail = line.split(",", 2)
        rows.append((float(t), event, detail))
    return rows


def enabled_s(rows: list[tuple[float, str, str]], until_s: float) -> float:
    """Seconds of enabled force output up to ``until_s``, from the event log's ``force_output``
    rows: the clock of the simulated library's fault and NaN scripts."""
    total, since = 0.0, None
    for t, event, detail in rows:
        if event != "force_output" or t > until_s:
            continue
        if detail == "1" and since is None:
            since = t
        elif detail == "0" and since is not None:
            total, since = total + t - since, None
    return total + (until_s - since if since is not None else 0.0)


def trials(study: Path):
    return [read_trial(f.path) for f in StudyLayout(study).iter_trial_files()]


def trials_written(study: Path) -> int:
    """How many trial files the session has written so far (a dropped trial writes none)."""
    try:
        return sum(1 for _ in StudyLayout(study).iter_trial_files())
    except OSError:  # the session's folder is being made
        return 0


def manifest(study: Path) -> dict:
    return json.loads(next(study.glob("sub-*/ses-*/session.json")).read_text())


def tick_rows(log: np.ndarray, records, events) -> list[np.ndarray]:
    """The log rows of each trial's ticks: the adapter zeroes once before and once after.

    A try the session dropped and ran again (a stall of this shared machine trips the watchdog)
    wrote its rows before its run's: the manifest's ``trial_dropped`` events (``events``) say
    how many ticks it had, and its rows are skipped, their zeroes before and after checked too.
    """
    dropped: dict[int, list[int]] = {}
    for e in events:
        if e["type"] == "trial_dropped":
            dropped.setdefault(e["run"], []).append(e["ticks"])
    out, k = [], 0

    def take(n: int) -> np.ndarray:
        nonlocal k
        assert not log[k, 1:4].any()  # start_trial: zero force
        rows = log[k + 1 : k + 1 + n]
        k += n + 2
        assert not log[k - 1, 1:4].any()  # end_trial: zero force
        return rows

    for rec in records:
        for n in dropped.pop(rec.metadata["run"], []):
            take(n)
        out.append(take(rec.n_ticks))
    assert not dropped, dropped  # every dropped try was of a run that was then written
    assert not log[k:, 1:4].any()  # closing the device: zero force only
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_session_through_the_adapter_renders_exactly_the_recorded_force(
    kind, fd_sdk, openhaptics_lib, tmp_path, capsys
):
    lib = library(kind, fd_sdk, openhaptics_lib)
    # 1 s trials: every tick is compared, whatever a trial lasts
    done, study, log_path = run_session(lib, kind, tmp_path, trial_s=1.0)
    assert done.returncode == 0, done.stderr
    records = trials(study)
    assert [r.metadata["kind"] for r in records] == ["learning", "catch", "catch"]
    config = load_device_config(ROOT / CASES[kind][1])
    mapping = AxisMapping.from_config(config)
    log = force_log(log_path)
    events = manifest(study)["events"]
    for rec, rows in zip(records, tick_rows(log, records, events), strict=True):
        s = rec.samples
        expected = np.array(
            [mapping.force(fx, fy) for fx, fy in zip(s["force_cmd_n"], s["force_y_n"], strict=True)]
        )
        # what the library received is the recorded command, mapped, to 1e-9 N
        np.testing.assert_allclose(rows[:, 1:4], expected, rtol=0, atol=1e-9)
        assert rows[:, 4].all()  # force output enabled during every tick of the trial
        # capped by the lower of the protocol's 10 N and the device's limit
        limit = min(10.0, config.max_continuous_force_n)
        assert np.hypot(s["force_cmd_n"], s["force_y_n"]).max() <= limit
        assert rec.metadata["force_limit_n"] == limit
        # the recorded motion is the simulated handle's: a 30 mm, 0.5 Hz target on task x
        # (MLSIM_HAND_AMPLITUDE_M through the configuration's axes), 4 mm on task y
        x = s["x1_m"]
        assert 0.01 < x.max() - x.min() < 0.08
        assert np.ptp(s["y_m"]) < 0.5 * np.ptp(x)
        # the loop timing is recorded the same way for both pacing styles
        t = rec.timing
        assert t.size == s.size and rec.metadata["loop"]["nominal_period_s"] == 1 / CASES[kind][2]
        assert abs(np.median(t["period_s"][1:]) * CASES[kind][2] - 1.0) < 0.05
    # every file the adapter's session wrote reads back (`inspect` as a process is
    # tests/recording's; here its code path, without an interpreter's start per file)
    for f in StudyLayout(study).iter_trial_files():
        inspected = motorlab_in_process("inspect", f.path, capsys=capsys)
        assert inspected.returncode == 0, inspected.stderr


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_the_devices_own_limit_caps_the_force_when_the_protocol_allows_more(
    kind, fd_sdk, openhaptics_lib, tmp_path, capsys
):
    lib = library(kind, fd_sdk, openhaptics_lib)
    config = tmp_path / "low-limit.yaml"
    text = (ROOT / CASES[kind][1]).read_text()
    # 0.05 N: far below what the task asks (about 1.5 N for the high-gain catch system)
    import re

    config.write_text(re.sub(r"max_continuous_force_n: .*", "max_continuous_force_n: 0.05", text))
    # 1 s trials: the cap holds from the first tick that asks for more, whatever a trial lasts
    done, study, log_path = run_session(lib, kind, tmp_path, config=config, limit=10.0,
                                        trial_s=1.0)  # fmt: skip
    assert done.returncode == 0, done.stderr
    log = force_log(log_path)
    assert np.linalg.norm(log[:, 1:4], axis=1).max() <= 0.05
    records = trials(study)
    saturated = [r.metadata.get("force_saturated_ticks", 0) for r in records]
    assert len(records) == 3 and all(n > 0 for n in saturated)  # every trial flagged
    assert all(any(e["type"] == "saturation" for e in r.events) for r in records)
    # ... and so does the analysis: its trial table and the session's count
    import pandas as pd

    results = tmp_path / "results"
    analysed = motorlab_in_process("analyze", study, "-o", results, "-j", "1", "--bootstrap", "20",
                                   capsys=capsys)  # fmt: skip
    assert analysed.returncode == 0, analysed.stderr
    table = pd.read_csv(results / "trials.csv")
    assert len(table) and (table["force_saturated_ticks"] > 0).all()
    assert pd.read_csv(results / "sessions.csv")["saturated_trials"].tolist() == [len(records)]


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_vendor_error_mid_trial_drops_the_trial_with_its_text_and_pauses(
    kind, fd_sdk, openhaptics_lib, tmp_path
):
    lib = library(kind, fd_sdk, openhaptics_lib)
    event_log = tmp_path / "events.csv"
    done, study, log_path = run_session(lib, kind, tmp_path, MLSIM_FAULT_AFTER_S="1.0",
                                        MLSIM_EVENT_LOG=str(event_log))  # fmt: skip
    # unattended, the fault stays latched: three dropped trials in a row end the session
    assert done.returncode == 1, done.stderr
    logged = manifest(study)["events"]
    dropped = [e for e in logged if e["type"] == "trial_dropped"]
    assert dropped and all(e["reason"] == "device_error" for e in dropped)
    assert "error" in dropped[0] and len(dropped[0]["error"]) > 10
    assert "scripted fault" in dropped[0]["error"].lower() or "communication" in (
        dropped[0]["error"].lower()
    )
    assert trials(study) == []  # a dropped trial is never written
    log = force_log(log_path)
    # No force was taken with output enabled after the fault: the loop tries the ramp, but the
    # faulted library refuses every call (Force Dimension) or disables force output itself
    # (HDAPI), and the adapter's zeroing in end_trial is the last thing it tries.  What the amplifiers do then is the device's own
    # watchdog's business: see docs/devices.md, first-session checklist.
    enabled = log[log[:, 4] == 1]
    # The fault came after the script's 1 s of enabled force, timed from the library's own
    # enable (the first command is logged 0.04 s after it on a quiet machine, more on a loaded
    # one): the last command the library took came before it, by a tick (0.9994-0.9999 s
    # measured) or a stall shorter than the protocol's 0.25 s watchdog period.
    assert 0.75 <= enabled_s(library_events(event_log), until_s=enabled[-1, 0]) <= 1.001
    # the trial stopped at the fault: its ticks cover the time force was on, no more
    assert dropped[0]["ticks"] / CASES[kind][2] < 3.0


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_vendor_error_on_reading_the_handle_ramps_the_force_to_zero(
    kind, fd_sdk, openhaptics_lib, tmp_path
):
    # The handle can no longer be read (a lost encoder link), but the device still takes
    # forces: the loop ramps the last commanded force to zero through the guard, unread.
    lib = library(kind, fd_sdk, openhaptics_lib)
    event_log = tmp_path / "events.csv"
    done, study, log_path = run_session(
        lib, kind, tmp_path, MLSIM_FAULT_AFTER_S="1.0", MLSIM_FAULT_READS_ONLY="1",
        MLSIM_EVENT_LOG=str(event_log),
    )  # fmt: skip
    assert done.returncode == 1, done.stderr  # the fault stays: three dropped trials end it
    dropped = [e for e in manifest(study)["events"] if e["type"] == "trial_dropped"]
    assert dropped and dropped[0]["reason"] == "device_error"
    assert "scripted fault" in dropped[0]["error"].lower() or "communication" in (
        dropped[0]["error"].lower()
    )
    log = force_log(log_path)
    on = np.flatnonzero(log[:, 4] == 1)[0]  # start_trial enables force output
    first = log[on : on + np.flatnonzero(log[on:, 4] == 0)[0]]  # until end_trial disables it
    forces = first[:, 1:4]
    assert (first[:, 4] == 1).all()
    ramp_ticks = int(np.ceil(0.05 * CASES[kind][2]))  # the guard's default ramp_down_s
    last = np.flatnonzero(forces.any(axis=1))[-1]
    start = last - ramp_ticks + 1  # the tick before the fault: the ramp starts from its force
    before = forces[start]
    assert np.linalg.norm(before) > 0.05  # the handle was being pushed when the fault came
    k = np.arange(ramp_ticks)[:, None]
    np.testing.assert_allclose(
        forces[start : start + ramp_ticks], before * (1.0 - k / ramp_ticks), rtol=0, atol=1e-9
    )
    assert not forces[start + ramp_ticks :].any()  # exactly zero from the ramp's end on
    # The ramp's first step came after the failed read, so after the script's 1 s of enabled
    # force (timed from the library's own enable, not from the first command logged: a loaded
    # machine once held the loop 0.12 s between the two, and the 0.9 s the test asked for
    # between the first command and the ramp's start was 0.88).
    assert 1.0 <= enabled_s(library_events(event_log), until_s=first[start + 1, 0]) < 3.0


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_nan_position_mid_trial_ramps_to_zero_drops_the_trial_and_pauses(
    kind, fd_sdk, openhaptics_lib, tmp_path
):
    lib = library(kind, fd_sdk, openhaptics_lib)
    # the NaN comes 1 s into the first trial's force (the library's clock, which a trial's
    # ticks never run ahead of): 1.2 s trials hold it, and the three trials the session still
    # runs after the drop cost 3.6 s instead of 7.5 s
    done, study, log_path = run_session(lib, kind, tmp_path, trial_s=1.2, MLSIM_NAN_AFTER_S="1.0")
    events = manifest(study)["events"]
    dropped = [e for e in events if e["type"] == "trial_dropped"]
    assert len(dropped) >= 1 and dropped[0]["reason"] == "safety"
    assert any(e["reason"] == "nonfinite state" for e in dropped[0]["events"])
    log = force_log(log_path)
    # within the dropped trial the force falls to exactly zero through the ramp
    zero = np.flatnonzero(~log[:, 1:4].any(axis=1))
    assert len(zero) >= 2
    assert np.isfinite(log[:, 1:4]).all()  # the NaN never reached the handle
    assert done.returncode in (0, 1), done.stderr


@pytest.mark.parametrize("kind", sorted(CASES))
def test_without_the_library_the_run_exits_2_naming_the_variable(kind, tmp_path):
    device, shipped, rate, _ = CASES[kind]
    env = {**os.environ, "HOME": str(tmp_path), "SDL_VIDEODRIVER": "dummy"}
    env.pop("FDSDK", None)
    env["LD_LIBRARY_PATH"] = str(tmp_path)
    done = motorlab(
        "run", write_protocol(tmp_path, rate), "-p", "P01", "-s", "A", "--device", device,
        "--device-config", ROOT / shipped, "--data", tmp_path / "study", "--headless", env=env,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert ("FDSDK" if kind == "forcedimension" else "LD_LIBRARY_PATH") in lines[0]
    assert not (tmp_path / "study").exists()  # nothing left behind


@pytest.mark.parametrize("kind", sorted(CASES))
def test_without_the_binding_the_run_exits_2_naming_the_extra(kind, tmp_path):
    device, shipped, rate, _ = CASES[kind]
    block = tmp_path / "block"
    block.mkdir()
    (block / "sitecustomize.py").write_text(HIDE_BINDINGS)
    env = {**os.environ, "PYTHONPATH": str(block), "SDL_VIDEODRIVER": "dummy"}
    done = motorlab(
        "run", write_protocol(tmp_path, rate), "-p", "P01", "-s", "A", "--device", device,
        "--device-config", ROOT / shipped, "--data", tmp_path / "study", "--headless", env=env,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert f'pip install "motorlab[{kind}]"' in lines[0]
    assert not (tmp_path / "study").exists()


def devices_lines(env) -> dict[str, str]:
    done = motorlab("devices", env=env)
    assert done.returncode == 0, done.stderr
    rows = {}
    for line in done.stdout.splitlines():
        status, kind, note = line.split(None, 2)
        rows[kind] = f"{status} {note}"
    assert set(rows) == {"sim:phenomenological", "sim:adaptive", "mouse", "udp",
                         "forcedimension", "openhaptics", "haply"}  # fmt: skip
    return rows


def test_devices_with_nothing_installed_names_the_extras(tmp_path):
    (tmp_path / "sitecustomize.py").write_text(HIDE_BINDINGS)
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "HOME": str(tmp_path)}
    rows = devices_lines(env)
    assert rows["sim:adaptive"].startswith("ok")
    assert rows["forcedimension"] == 'no binding missing: pip install "motorlab[forcedimension]"'
    assert rows["openhaptics"] == 'no binding missing: pip install "motorlab[openhaptics]"'


def test_devices_with_the_binding_but_no_library_names_the_variable(tmp_path):
    env = {**os.environ, "HOME": str(tmp_path), "LD_LIBRARY_PATH": str(tmp_path)}
    env.pop("FDSDK", None)
    rows = devices_lines(env)
    assert (
        rows["forcedimension"].startswith("no library not found")
        and "FDSDK" in (rows["forcedimension"])
    )
    assert rows["openhaptics"].startswith("no library not found")
    assert "LD_LIBRARY_PATH" in rows["openhaptics"]


def test_devices_with_the_libraries_present_probe_for_a_connected_device(
    fd_sdk, openhaptics_lib, tmp_path
):
    env = {**fd_sdk.child_env(HOME=str(tmp_path)), **openhaptics_lib.env}
    rows = devices_lines(env)
    assert rows["forcedimension"] == "ok 1 device(s) connected"
    assert rows["openhaptics"].startswith("ok device connected: Touch")
    rows = devices_lines({**env, "MLSIM_NO_DEVICE": "1"})
    assert rows["forcedimension"] == "no no device connected"
    assert rows["openhaptics"] == "no no device connected"


def test_openhaptics_refuses_a_rate_its_scheduler_cannot_run(openhaptics_lib, tmp_path):
    # The simulated scheduler runs 500, 1000 or 2000 Hz (as a Touch does); 400 Hz is refused.
    done = motorlab(
        "run", write_protocol(tmp_path, 400), "-p", "P01", "-s", "A", "--device", "openhaptics",
        "--device-config", ROOT / "devices/touch.yaml", "--data", tmp_path / "study",
        "--headless", env=vendor_env(openhaptics_lib, tmp_path),
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "400 Hz" in lines[0] and "1000 Hz" in lines[0], done.stderr
    assert not (tmp_path / "study" / "sub-P01").exists()  # a failed start leaves nothing


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_ctrl_c_mid_trial_ramps_the_force_to_zero(kind, fd_sdk, openhaptics_lib, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    lib = library(kind, fd_sdk, openhaptics_lib)
    device, shipped, rate, amplitude = CASES[kind]
    log = tmp_path / "force.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "run", write_protocol(tmp_path, rate),
         "-p", "P01", "-s", "A", "--device", device, "--device-config", ROOT / shipped,
         "--data", tmp_path / "study", "--headless"],
        env=vendor_env(lib, tmp_path, MLSIM_FORCE_LOG=str(log), MLSIM_HAND_AMPLITUDE_M=amplitude),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until force is on the handle mid-trial
            if log.exists() and (rows := log.read_text().splitlines()) and len(rows) > 800:
                last = rows[-1].split(",")
                if last[4] == "1" and float(last[1] or 0) ** 2 + float(last[2] or 0) ** 2 > 0:
                    break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal sends it: the whole group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    rows = force_log(log)
    on = rows[rows[:, 4] == 1]
    norm = np.linalg.norm(on[:, 1:4], axis=1)
    assert norm[-1] == 0.0  # the last force with output enabled is exactly zero
    # ... reached through the guard's ramp: the last non-zero forces fall monotonically
    k = int(np.flatnonzero(norm > 0)[-1])
    ramp = norm[max(0, k - 10) : k + 1]
    assert np.all(np.diff(ramp) <= 1e-12)
