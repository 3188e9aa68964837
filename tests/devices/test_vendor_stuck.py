"""A vendor that misbehaves as a real SDK can: stuck calls, texts that are not UTF-8, a scheduler
that keeps its own rate, indices past the SDK's range, junk counts, errors that never clear.

Each test runs ``motorlab`` in a child process against the simulated libraries
(tests/devices/vendor) and reads what the library recorded: the force log (every force it
received) and the event log (``MLSIM_EVENT_LOG``: the watchdog armed and fired, force output
switched, the call that blocked).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .._cli import motorlab, motorlab_here
from .._waiting import wait_for
from .test_vendor_adapters import (
    CASES,
    ROOT,
    library,
    library_events,
    manifest,
    vendor_env,
    write_protocol,
)

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def group_pids(pgid: int) -> list[int]:
    """Live (not zombie) processes of the process group ``pgid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        if int(stat[2]) == pgid and stat[0] != "Z":
            found.append(int(entry.name))
    return found


def start_run(lib, kind: str, tmp_path: Path, *extra_args: str, trial_s: float = 2.5, **env: str):
    device, shipped, rate, amplitude = CASES[kind]
    protocol = write_protocol(tmp_path, rate, trial_s=trial_s)
    command = [
        sys.executable, "-m", "motorlab.cli.main", "run", str(protocol),
        "-p", "P01", "-s", "A", "--device", device, "--device-config", str(ROOT / shipped),
        "--data", str(tmp_path / "study"), "--headless", *extra_args,
    ]  # fmt: skip
    env = vendor_env(lib, tmp_path, MLSIM_FORCE_LOG=str(tmp_path / "force.csv"),
                     MLSIM_EVENT_LOG=str(tmp_path / "events.csv"),
                     MLSIM_HAND_AMPLITUDE_M=amplitude, **env)  # fmt: skip
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip


def force_rows_above(path: Path, n: int):
    """A predicate: the force log has more than ``n`` rows (force is on the handle)."""
    return lambda: path.exists() and len(path.read_text().splitlines()) > n


def last_force_s(path: Path) -> float:
    """When the last force command reached the simulated library (its force log), or -inf."""
    lines = path.read_text().splitlines()[1:] if path.exists() else []
    return float(lines[-1].split(",", 1)[0]) if lines else -math.inf


def let_go(kind: str, folder: Path) -> bool:
    """Whether the device let go of the handle after the call blocked: the Force Dimension
    firmware watchdog fired after the last force command (a stall of the loop before the
    blocking call can fire it just before the block: nothing commands force after it), or the
    adapter switched OpenHaptics force output off after the block."""
    rows = library_events(folder / "events.csv")
    blocked = next((t for t, e, _ in rows if e == "blocked"), None)
    if blocked is None:
        return False
    if kind == "forcedimension":
        last = last_force_s(folder / "force.csv")
        return any(e == "watchdog_fired" and t > last for t, e, _ in rows)
    return any(e == "force_output" and d == "0" and t > blocked for t, e, d in rows)


def wait_for_the_device_to_let_go(kind: str, folder: Path) -> None:
    """Wait until :func:`let_go`.

    The simulated libraries do it in a thread of the loop process, which a loaded machine can
    leave unscheduled for longer than the 10 ms watchdog: a session ended (or killed) at once
    took that thread with it before it ran, where a real device's firmware is on its own.
    """
    wait_for(lambda: let_go(kind, folder), f"the {kind} device let go of the handle after the"
             " call blocked")  # fmt: skip


def end_group(proc) -> None:
    if proc.poll() is None:
        proc.kill()
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@linux_only
@pytest.mark.slow
@pytest.mark.parametrize("how", ["sigterm", "ctrl-c"])
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_vendor_call_stuck_mid_trial_cannot_hold_the_arm_nor_the_session(
    kind, how, fd_sdk, openhaptics_lib, tmp_path
):
    # dhdGetPosition (Force Dimension) or the servo's hdBeginFrame (OpenHaptics) never returns
    # after 1 s of force.  Before: the last force stayed commanded, SIGTERM was ignored and the
    # session never ended.  Now the session process ends the stuck loop process.
    lib = library(kind, fd_sdk, openhaptics_lib)
    log = tmp_path / "events.csv"
    proc = start_run(lib, kind, tmp_path, MLSIM_BLOCK_AFTER_S="1.0")
    try:
        wait_for(
            lambda: any(e[1] == "blocked" for e in library_events(log)), "the vendor call blocked"
        )
        wait_for_the_device_to_let_go(kind, tmp_path)
        sent = time.monotonic()
        if proc.poll() is None:
            if how == "sigterm":
                proc.send_signal(signal.SIGTERM)  # the session process alone, as a service manager
            else:
                os.killpg(proc.pid, signal.SIGINT)  # as a terminal sends it: the whole group
        out, err = proc.communicate(timeout=60)
        took_s = time.monotonic() - sent
        # multiprocessing's resource tracker sees its session's end a moment later
        wait_for(lambda: group_pids(proc.pid) == [], "the session's processes ended", 10.0)
    finally:
        end_group(proc)
    print(json.dumps({"kind": kind, "signal": how, "exit_after_signal_s": round(took_s, 2)}))
    # Two ends hold neither the arm nor the session.  The signal's: exit 130, interrupted.  And
    # the session's own, which a loaded machine can reach before the signal is sent, since the
    # test first waits for the device to let go: the session ends a stuck loop process by
    # itself within seconds (Force Dimension: exit 1, interrupted), and the OpenHaptics adapter
    # switches force output off after 1 s without a servo call and fails the trial (exit 1,
    # aborted).  A fresh-clone run saw the second ("session aborted", exit 1); 8 s more before
    # the signal gives the session's own end for both devices.
    ends = {130: "interrupted", 1: "aborted" if kind == "openhaptics" else "interrupted"}
    code = proc.returncode
    if code == -signal.SIGTERM and "session aborted" in err:
        # The session's own end came first and the signal reached the process as it exited,
        # its handlers gone (seen once on a fresh clone): the manifest must say so (below).
        code = 1
    assert code in ends, err
    # the session's first line says what guards the device when the host is stuck
    first = out.splitlines()[0]
    says = "device watchdog 10 ms" if kind == "forcedimension" else "no device watchdog"
    assert first.startswith("real-time loop process: ") and says in first, out
    rows = library_events(log)
    blocked = next(t for t, e, _ in rows if e == "blocked")
    if kind == "forcedimension":
        # the firmware watchdog was armed when the device opened
        armed = [float(d) for t, e, d in rows if e == "watchdog_armed" and t < blocked]
        assert armed and 0 < armed[-1] <= 0.032
    # the watchdog zeroed the force after the loop stopped sending it; with no watchdog in
    # HDAPI, the adapter switched force output off when the servo went silent
    assert let_go(kind, tmp_path)
    study = manifest(tmp_path / "study")
    assert study["status"] == ends[code], study["status"]
    if kind == "openhaptics":
        # the operator line of the stuck servo's trial says what happened: no ramp could be
        # written without the servo.  A try the loaded machine stalled before the block (dropped
        # by the session's watchdog, force ramped to zero: a fresh-clone run saw one) is not it.
        device_errors = [line for line in out.splitlines() if "(device_error)" in line]
        assert any("force zeroed at once" in line for line in device_errors), out
        assert not any("force ramped" in line for line in device_errors), out


@linux_only
@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_killed_session_takes_its_stuck_loop_process_with_it_and_can_be_resumed(
    kind, fd_sdk, openhaptics_lib, tmp_path
):
    # Before: after SIGKILL of the session the loop process (stuck in a vendor call, SIGUSR1
    # as its death signal, whose handler cannot run there) lived on, holding the device.
    lib = library(kind, fd_sdk, openhaptics_lib)
    device, shipped, rate, amplitude = CASES[kind]
    # 1 s trials: the call blocks after 1 s of force, in the first trial or the next, and the
    # resumed session's three trials last 3 s instead of 7.5 s
    proc = start_run(lib, kind, tmp_path, MLSIM_BLOCK_AFTER_S="1.0", trial_s=1.0)
    log = tmp_path / "events.csv"
    try:
        wait_for(
            lambda: any(e[1] == "blocked" for e in library_events(log)), "the vendor call blocked"
        )
        if kind == "forcedimension":
            wait_for_the_device_to_let_go(kind, tmp_path)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        wait_for(lambda: group_pids(proc.pid) == [], "the loop process ended", timeout_s=30)
    finally:
        end_group(proc)
    if kind == "forcedimension":
        assert any(e == "watchdog_fired" for _, e, _ in library_events(log))
    resumed = motorlab(
        "run", write_protocol(tmp_path, rate, trial_s=1.0), "-p", "P01", "-s", "A", "--device",
        device, "--device-config", ROOT / shipped, "--data", tmp_path / "study", "--headless",
        "--resume", env=vendor_env(lib, tmp_path, MLSIM_HAND_AMPLITUDE_M=amplitude),
        timeout=240,
    )  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    assert manifest(tmp_path / "study")["status"] == "complete"


@linux_only
@pytest.mark.slow
def test_a_loop_process_that_dies_mid_trial_interrupts_the_session_in_one_line(fd_sdk, tmp_path):
    # Before: the session printed only "Aborted!" and left the manifest "in_progress".
    proc = start_run(fd_sdk, "forcedimension", tmp_path)
    force = tmp_path / "force.csv"
    try:
        wait_for(force_rows_above(force, 300), "force on the handle")
        # the loop process, not multiprocessing's resource tracker
        loop = [p for p in group_pids(proc.pid)
                if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]  # fmt: skip
        assert len(loop) == 1
        os.kill(loop[0], signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        end_group(proc)
    assert proc.returncode == 1, err
    said = [line for line in out.splitlines() if "loop process" in line and "died" in line]
    assert len(said) == 1 and "SIGKILL" in said[0] and "--resume" in said[0], out
    study = manifest(tmp_path / "study")
    assert study["status"] == "interrupted"
    assert any(e.get("reason") == "loop_gone" for e in study["events"])


@pytest.mark.slow
def test_an_error_text_that_is_not_utf8_still_ramps_and_ends_the_session_cleanly(fd_sdk, tmp_path):
    # Before: the binding's strict decode raised UnicodeDecodeError in the loop, the ramp was
    # skipped and the manifest stayed "in_progress".
    proc = start_run(fd_sdk, "forcedimension", tmp_path, MLSIM_BAD_TEXT="1",
                     MLSIM_FAULT_AFTER_S="1.0", MLSIM_FAULT_READS_ONLY="1")  # fmt: skip
    try:
        out, err = proc.communicate(timeout=240)
    finally:
        end_group(proc)
    assert proc.returncode == 1, err  # three dropped trials in a row: aborted, resumable
    assert "Traceback" not in err
    study = manifest(tmp_path / "study")
    assert study["status"] == "aborted"
    dropped = [e for e in study["events"] if e["type"] == "trial_dropped"]
    assert dropped[0]["reason"] == "device_error" and "\ufffd" in dropped[0]["error"]
    assert "force ramped to zero" in out  # the reads failed, the writes ramped


def test_an_openhaptics_scheduler_that_keeps_its_own_rate_is_refused_in_one_line(
    openhaptics_lib, tmp_path
):
    # Before: the device kept 1 kHz while the protocol asked 500 Hz; trials lasted half as long
    # and a 1 Hz hand was recorded as 0.44-0.49 Hz, with no warning.
    import re

    measured = []
    for _ in range(3):
        done = motorlab(
            "run", write_protocol(tmp_path, 500), "-p", "P01", "-s", "A", "--device",
            "openhaptics", "--device-config", ROOT / "devices/touch.yaml", "--data",
            tmp_path / "study", "--headless",
            env=vendor_env(openhaptics_lib, tmp_path, MLSIM_HD_OWN_RATE_HZ="1000"),
        )  # fmt: skip
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "not the protocol's 500 Hz" in lines[0], done.stderr
        assert not (tmp_path / "study" / "sub-P01").exists()
        # the rate the line names is the one measured: the stand-in's own 1000 Hz, to 5 %.  A
        # host that stalls the stand-in's servo thread lowers the rate the stand-in really
        # keeps (a fresh-clone run measured 680 Hz), so a run that measured another rate is
        # tried again, at most twice.
        measured.append(float(re.search(r"runs at (\d+) Hz", lines[0]).group(1)))
        if measured[-1] == pytest.approx(1000.0, rel=0.05):
            break
    assert measured[-1] == pytest.approx(1000.0, rel=0.05), measured


def _servo_stamps(rate_hz: float, *, catch_up: bool) -> list[float]:
    """200 periods of a servo scheduler at ``rate_hz`` whose host stalls 5 periods in every
    10: the calls due in the stall come back to back, 10 us apart, when it ends (``catch_up``,
    as the simulated library's servo does after a stall of up to 10 ms), or are skipped."""
    period = 1.0 / rate_hz
    stamps = []
    for k in range(200):
        j = k % 10
        if 4 <= j <= 9:
            if catch_up:
                stamps.append((k - j + 9) * period + 1e-5 * (j - 4))
            elif j == 9:
                stamps.append(k * period)
        else:
            stamps.append(k * period)
    return stamps


@pytest.mark.parametrize("catch_up", [True, False])
def test_the_servo_rate_holds_whether_a_stall_is_caught_up_or_skipped(catch_up):
    from motorlab.devices.openhaptics import RATE_PROBE_TICKS, RATE_TOLERANCE, servo_rate_hz

    # Before: the median period alone.  A 1000 Hz scheduler that catches up after the host's
    # stalls (half its periods back to back) was measured at 1e5 Hz and refused: on a loaded
    # machine `motorlab device check` refused the simulated Touch ("runs at 10531 Hz").  A
    # skipped stall leaves the median period the scheduler's own.
    stamps = _servo_stamps(1000.0, catch_up=catch_up)
    assert len(stamps) > RATE_PROBE_TICKS // 2
    assert servo_rate_hz(stamps, 1000.0) == pytest.approx(1000.0, rel=RATE_TOLERANCE)
    # a scheduler that keeps another rate (500 Hz, asked 1000 Hz) is still measured at its own
    other = servo_rate_hz(_servo_stamps(500.0, catch_up=catch_up), 1000.0)
    assert other == pytest.approx(500.0, rel=RATE_TOLERANCE)
    assert math.isnan(servo_rate_hz(stamps[:40], 1000.0))  # too few calls to tell


@pytest.mark.parametrize(
    ("index", "count", "says"),
    [("256", "1", "from 0 to 127"), ("1", "1", "out of range"), ("200", "300", "from 0 to 127")],
)
def test_a_force_dimension_index_past_the_sdks_range_is_refused_not_wrapped(
    index, count, says, fd_sdk, tmp_path
):
    # Before: forcedimension:256 reached dhdOpenID as the C char 0 and opened device 0.
    log = tmp_path / "events.csv"
    done = motorlab(
        "run", write_protocol(tmp_path, 500), "-p", "P01", "-s", "A", "--device",
        f"forcedimension:{index}", "--device-config", ROOT / "devices/omega3.yaml", "--data",
        tmp_path / "study", "--headless",
        env=vendor_env(fd_sdk, tmp_path, MLSIM_FD_DEVICE_COUNT=count, MLSIM_EVENT_LOG=str(log)),
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], done.stderr
    assert not any(e == "open" for _, e, _ in library_events(log))  # no device was opened
    assert not (tmp_path / "study" / "sub-P01").exists()


#: How long the blocked probes are given (``--probe-timeout``; 10 s by default): a call that
#: never returns needs no longer to show the row comes in bounded time.
BLOCKED_PROBE_S = 3.0


def devices_rows(env, *args) -> dict[str, str]:
    done = motorlab("devices", *args, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    return {line.split(None, 2)[1]: line for line in done.stdout.splitlines()}


def test_motorlab_devices_answers_in_bounded_time_when_the_sdk_misbehaves(
    fd_sdk, openhaptics_lib, tmp_path
):
    env = {**fd_sdk.child_env(HOME=str(tmp_path)), **openhaptics_lib.env}
    # a junk count and an error stack that never empties (before: an endless loop)
    rows = devices_rows({**env, "MLSIM_FD_DEVICE_COUNT": "2147483647",
                         "MLSIM_HD_PERSISTENT_ERROR": "0x0302"})  # fmt: skip
    assert rows["forcedimension"].startswith("no") and "2147483647" in rows["forcedimension"]
    assert rows["openhaptics"].startswith("no") and "0x0302" in rows["openhaptics"]
    # calls that never return, one in each library (before: a hang)
    rows = devices_rows({**env, "MLSIM_BLOCK_AFTER_S": "0",
                         "MLSIM_BLOCK_CALL": "dhdGetDeviceCount,hdInitDevice"},
                        "--probe-timeout", BLOCKED_PROBE_S)  # fmt: skip
    for kind in ("forcedimension", "openhaptics"):
        assert rows[kind].startswith("no") and "did not answer" in rows[kind], rows[kind]
        assert f"within {BLOCKED_PROBE_S:g} s" in rows[kind], rows[kind]
    # texts that are not UTF-8
    rows = devices_rows({**env, "MLSIM_BAD_TEXT": "1"})
    assert rows["openhaptics"].startswith("ok") and "Touch" in rows["openhaptics"]


@pytest.mark.parametrize("seconds", ["0", "-1", "nan", "inf", "601", "1e308"])
def test_a_probe_timeout_off_its_range_is_one_line(seconds, capsys):
    code, out, err = motorlab_here("devices", "--probe-timeout", seconds, capsys=capsys)
    assert code == 2 and out == "", (code, out, err)
    assert err.startswith("error: --probe-timeout: expected seconds in (0, 600]"), err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize(
    "spec", ["forcedimension:128", "forcedimension:256", "forcedimension:99999999999999999999",
             "forcedimension:\u0663", "forcedimension:-1", "forcedimension:1e3"],
)  # fmt: skip
def test_a_force_dimension_index_is_checked_before_the_sdk_sees_it(spec):
    from motorlab.devices.forcedimension import parse_index
    from motorlab.errors import DeviceError

    with pytest.raises(DeviceError, match="expected"):
        parse_index(spec)
    assert parse_index("forcedimension:127") == 127 and parse_index("forcedimension") is None


def test_the_operator_line_of_a_dropped_trial_says_how_its_force_ended():
    import numpy as np

    from motorlab.session.live import dropped_line

    class Data:
        samples = np.zeros(250)

    assert dropped_line(3, "watchdog", Data, 500.0).endswith("force ramped to zero")
    zeroed = dropped_line(3, "device_error", Data, 500.0, force_end="zeroed")
    assert "zeroed at once" in zeroed and "ramped" not in zeroed
    assert "no force" in dropped_line(3, "device_error", Data, 500.0, force_end="none")


@linux_only
@pytest.mark.slow
def test_a_device_held_by_a_live_loop_process_is_refused_to_another_session(fd_sdk, tmp_path):
    # Before: nothing stopped a second session (a --resume after the first one's session
    # process died, or another participant's) from driving a device a live loop still held.
    def run_second(trial_s=2.5):
        protocol = tmp_path / f"trials-{trial_s:g}s"
        protocol.mkdir(exist_ok=True)
        return motorlab(
            "run", write_protocol(protocol, 500, trial_s=trial_s), "-p", "P02", "-s", "A",
            "--device", "forcedimension:0", "--device-config", ROOT / "devices/omega3.yaml", "--data",
            tmp_path / "study", "--headless", env=vendor_env(fd_sdk, tmp_path), timeout=240,
        )  # fmt: skip

    # The first session must still hold the device when the second one, a process of its own,
    # comes to open it: 60 s trials, a bound this machine's load cannot exceed, and no cost,
    # since the first is ended as soon as the second has been refused.  With 2.5 s trials (a
    # 9.5 s session) a loaded machine started the second after the first had ended, and the
    # second was not refused (failed at a load of 14).
    first = start_run(fd_sdk, "forcedimension", tmp_path, trial_s=60.0)
    force = tmp_path / "force.csv"
    try:
        wait_for(force_rows_above(force, 100), "the first session's force on the handle")
        second = run_second()
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=60)
    finally:
        end_group(first)
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "held by another motorlab process" in lines[0], second.stderr
    assert not (tmp_path / "study" / "sub-P02").exists()
    # once the first session is gone, the device is free again (a whole session: 1 s trials
    # show it as well as 2.5 s ones)
    again = run_second(trial_s=1.0)
    assert again.returncode == 0, again.stderr


@pytest.mark.parametrize("missing", ["", "1"], ids=["armed", "not-supported"])
def test_the_force_dimension_watchdog_is_armed_to_a_few_periods_where_the_device_has_one(
    missing, fd_sdk, tmp_path
):
    from .vendor._child import run

    log = tmp_path / "events.csv"
    shown = run(
        fd_sdk,
        f"""
        import json
        from motorlab.devices.config import load_device_config
        from motorlab.devices.registry import open_device
        from motorlab.session.rtloop import device_watchdog_text
        config = load_device_config({str(ROOT / "devices/omega3.yaml")!r})
        device = open_device("forcedimension", participant="P", device_config=config,
                             rate_hz=1000.0)
        out = {{"stats": device.stats, "line": device_watchdog_text(device)}}
        device.close()
        print(json.dumps(out))
        """,
        HOME=str(tmp_path), MLSIM_EVENT_LOG=str(log), MLSIM_FD_NO_WATCHDOG=missing,
    )  # fmt: skip
    armed = [float(d) for _, e, d in library_events(log) if e == "watchdog_armed"]
    if missing:
        # a device without one still runs, and the session's first line says so
        assert armed == [] and shown["stats"]["watchdog_s"] == 0.0
        assert shown["line"].startswith("no device watchdog (setWatchdog failed")
    else:
        # 5 periods at 1 kHz: 40 units of 125 us (the SDK's unit, forcedimension-core's docs)
        assert armed == [pytest.approx(0.005)] and shown["stats"]["watchdog_s"] == 0.005
        assert shown["line"] == "device watchdog 5 ms"
        assert [e for _, e, _ in library_events(log)][-2:] == ["watchdog_off", "close"]  # disarmed
