"""Every end of a device-check force step ramps, and the check never exceeds its own ceiling.

On the pure-Python stand-in of ``test_devicecheck.py`` (its own tick count is its time), with
devices that fail the way an SDK does: a read that raises mid-pulse, an error text that is not
UTF-8, a hand that becomes NaN, SIGTERM.  The force each tick wrote is the evidence.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from session.test_devicecheck import FAST, Script, StandIn

from motorlab import limits
from motorlab.devices.base import Capabilities, HandState
from motorlab.errors import DataExistsError, DeviceError, UsageError
from motorlab.session.devicecheck import (
    CheckResult,
    CheckSettings,
    StepResult,
    check_report_path,
    error_text,
    pulse_force_n,
    run_device_check,
    write_check_report,
)
from motorlab.session.signals import Interrupted

#: The tick of the first pulse at which the device fails: its hold (0.3 s settle + 0.15 s rise
#: at 1 kHz), force fully on.
FAIL_AT = 500


@pytest.fixture(autouse=True)
def _unpaced(monkeypatch):
    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)


def forces_on(device) -> list[float]:
    return [math.hypot(fx, fy) for fx, fy, enabled in device.forces if enabled]


def largest_step(values: list[float]) -> float:
    return max(abs(b - a) for a, b in zip([0.0, *values], [*values, 0.0], strict=True))


class FailingRead(StandIn):
    """A stand-in whose ``read`` raises ``error`` from tick ``FAIL_AT`` on (a persistent fault)."""

    def __init__(self, error: BaseException, **kw):
        super().__init__(**kw)
        self.error = error
        self.reads = 0

    def read(self, t_s):
        self.reads += 1
        if self.reads > FAIL_AT:
            raise self.error
        return super().read(t_s)


def _not_utf8() -> UnicodeDecodeError:
    try:
        b"dhdGetPosition: \xff\xfe timeout".decode("utf-8")
    except UnicodeDecodeError as exc:
        return exc
    raise AssertionError("decoded")


ERRORS = {
    "device-error": DeviceError("dhdGetPosition failed: device not responding"),
    "not-utf8": _not_utf8(),
    "os-error": OSError(5, "Input/output error"),
    "bytes-text": RuntimeError(b"HD_COMM_ERROR \xe9\n second line"),
}


@pytest.mark.parametrize("callback", [False, True])
@pytest.mark.parametrize("name", sorted(ERRORS))
def test_a_device_error_mid_pulse_ramps_the_force_to_zero_then_raises_one_line(name, callback):
    # Before: the exception left the step at once and end_trial zeroed the force, a step of
    # 0.3 N in one tick; the non-UTF-8 text escaped as a UnicodeDecodeError.
    device = FailingRead(ERRORS[name], callback=callback)
    with pytest.raises(DeviceError) as caught:
        run_device_check(device, operator=Script([True, True]), settings=FAST)
    message = str(caught.value)
    assert "\n" not in message and "ramped to zero" in message, message
    if name == "not-utf8":
        assert "not UTF-8" in message and "\ufffd" in message and "timeout" in message
    on = forces_on(device)
    n = math.ceil(FAST.ramp_down_s * FAST.rate_hz)
    f0 = on[FAIL_AT - 1]
    assert f0 == pytest.approx(0.3)  # the fault came with the full pulse on
    assert len(on) == FAIL_AT + n and on[-1] == 0.0  # the guard's ramp, ending in exact zero
    assert on[FAIL_AT:] == pytest.approx([f0 * (1 - k / n) for k in range(1, n + 1)], abs=1e-12)
    # the largest change of the force between ticks: a ramp step (0.3 N / 50), not 0.3 N
    assert largest_step(on) <= f0 / n + 1e-12


@pytest.mark.parametrize("callback", [False, True])
def test_sigterm_mid_pulse_ramps_through_the_guard(callback):
    class Terminated(StandIn):
        def write(self, fx, fy=0.0):
            super().write(fx, fy)
            if len(self.forces) == FAIL_AT:
                os.kill(os.getpid(), signal.SIGTERM)

    device = Terminated(callback=callback)
    with pytest.raises(Interrupted, match="SIGTERM"):
        run_device_check(device, operator=Script([True, True]), settings=FAST)
    on = forces_on(device)
    n = math.ceil(FAST.ramp_down_s * FAST.rate_hz)
    assert on[-1] == 0.0 and len(on) == FAIL_AT + n
    assert largest_step(on) <= on[FAIL_AT - 1] / n + 1e-12


def test_a_hand_that_becomes_nan_mid_pulse_ramps_and_fails_the_step():
    class Nan(StandIn):
        reads = 0

        def read(self, t_s):
            self.reads += 1
            return HandState(math.nan, 0.0) if self.reads > FAIL_AT else super().read(t_s)

    device = Nan()
    result = run_device_check(device, operator=Script([True, True]), settings=FAST)
    assert result.steps[0].passed is False and "nonfinite" in result.steps[0].detail
    on = forces_on(device)
    assert on[-1] == 0.0 and largest_step(on) <= 0.3 / 50 + 1e-12


def test_the_pulse_never_exceeds_the_checks_own_ceiling_whatever_the_device_allows():
    # Before: a 1000 N configuration and --force 50 held 50 N (a quarter of 1000 N is 250 N).
    # The settings now refuse 50 N; a settings object forced past that check still gets at
    # most limits.MAX_CHECK_FORCE_N (2 N).
    with pytest.raises(UsageError, match="pulse_force_n: expected a number above 0 up to 2 N"):
        CheckSettings(pulse_force_n=50.0)
    settings = replace(FAST, pulse_force_n=limits.MAX_CHECK_FORCE_N)
    object.__setattr__(settings, "pulse_force_n", 50.0)  # past __post_init__
    device = StandIn(trace_m=0.03)
    device.capabilities = Capabilities(realtime=True, has_motors=True,
                                       max_continuous_force_n=1000.0)  # fmt: skip
    result = run_device_check(device, operator=Script([True, True], abort_after=3),
                              settings=settings)  # fmt: skip
    assert result.pulse_force_n == limits.MAX_CHECK_FORCE_N == 2.0
    assert max(forces_on(device)) == pytest.approx(2.0)
    assert max(forces_on(device)) <= limits.MAX_CHECK_FORCE_N


def test_the_pulse_is_the_lowest_of_the_request_the_ceiling_and_a_share_of_the_limit():
    assert pulse_force_n(CheckSettings(pulse_force_n=1.5), 12.0) == 1.5
    assert pulse_force_n(CheckSettings(pulse_force_n=1.5), 0.88) == pytest.approx(0.22)
    assert pulse_force_n(CheckSettings(pulse_force_n=2.0), 1000.0) == 2.0
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(DeviceError):
            pulse_force_n(CheckSettings(), bad)


HOSTILE_SETTINGS = {
    # field: values refused (before: inf ran the check and crashed writing the report, 1e-9 Hz
    # never ended, 5000 Hz exceeded every device, nan and negative forces got through)
    "rate_hz": [math.inf, math.nan, 1e-9, 0.0, -1000.0, 50.0, 5000.0, True],
    "pulse_force_n": [math.inf, math.nan, 0.0, -0.3, 50.0, 2.5],
    "trace_timeout_s": [math.inf, 1e9, 0.0],
    "abort_timeout_s": [math.nan, 1e9],
    "ramp_down_s": [1.0, 0.0],
}


@pytest.mark.parametrize(
    ("field", "value"), [(f, v) for f, values in HOSTILE_SETTINGS.items() for v in values]
)
def test_hostile_settings_are_refused_naming_the_parameter(field, value):
    with pytest.raises(UsageError) as caught:
        CheckSettings(**{field: value})
    assert str(caught.value).startswith(f"{field}: expected a number"), caught.value


def test_realtime_priority_must_be_a_bool():
    with pytest.raises(UsageError, match="realtime_priority: expected true or false"):
        CheckSettings(realtime_priority="yes")


@pytest.mark.parametrize("realtime", [True, False])
def test_the_check_asks_for_the_loops_priority_before_the_device_opens(realtime, monkeypatch,
                                                                       tmp_path):  # fmt: skip
    """The session's loop process asks for SCHED_FIFO (else nice -10) before it opens the
    device (motorlab.session.rtloop); the check did not, so on a busy host it measured rates
    no session would see (a 1000 Hz servo scheduler read at 10,531 Hz).  The report says what
    it got."""
    import json

    import motorlab.devices.registry as registry
    import motorlab.session.devicecheck as devicecheck

    calls = []
    monkeypatch.setattr(
        devicecheck, "raise_priority", lambda: calls.append("priority") or "nice -10"
    )
    monkeypatch.setattr(devicecheck, "lock_memory", lambda: calls.append("lock") or "memory locked")
    monkeypatch.setattr(registry, "require_binding", lambda kind: None)

    def opened(*args, **kwargs):
        calls.append("open")
        return StandIn()

    monkeypatch.setattr(registry, "open_device", opened)
    monkeypatch.setattr(devicecheck, "run_device_check", lambda device, **kw: _result())
    root = Path(__file__).resolve().parents[2]
    report = tmp_path / "check.json"
    devicecheck.device_check("forcedimension", root / "devices/omega3.yaml", operator=None,
                             report_path=report,
                             settings=CheckSettings(realtime_priority=realtime))  # fmt: skip
    context = json.loads(report.read_text())
    if realtime:
        assert calls == ["priority", "open", "lock"]
        assert context["scheduling"] == "nice -10, memory locked"
    else:
        assert calls == ["open"]
        assert context["scheduling"] == "normal"


def test_the_command_asks_for_the_loops_priority(monkeypatch, capsys, tmp_path):
    from _cli import motorlab_here

    import motorlab.session.devicecheck as devicecheck

    seen = {}

    def check(spec, config, *, settings, **kw):
        seen["settings"] = settings
        return _result()

    class Operator:  # the terminal's, without a terminal
        def __init__(self, fd, echo):
            pass

        def close(self):
            pass

    monkeypatch.setattr(devicecheck, "device_check", check)
    monkeypatch.setattr(devicecheck, "TerminalOperator", Operator)
    monkeypatch.chdir(tmp_path)
    stdin = open(os.devnull)  # a descriptor for the command's stdin
    monkeypatch.setattr(sys, "stdin", stdin)
    code, _, err = motorlab_here("device", "check", "--device", "forcedimension",
                                   "--config", "omega3.yaml", capsys=capsys)  # fmt: skip
    stdin.close()
    assert code == 0, err
    assert seen["settings"].realtime_priority is True


def test_the_rate_limits_are_the_projects():
    CheckSettings(rate_hz=limits.MIN_CHECK_RATE_HZ)
    CheckSettings(rate_hz=limits.MAX_HAPTIC_HZ)
    CheckSettings(pulse_force_n=limits.MAX_CHECK_FORCE_N)


# -------------------------------------------------------------------------------- the report


def _result() -> CheckResult:
    step = StepResult("pulse +x", True, "moved", {"force_n": 0.3})
    return CheckResult(device="stand-in", pulse_force_n=0.3, steps=(step,))


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda tmp: tmp / "missing" / "r.json", "cannot be used (No such file or directory)"),
        (lambda tmp: tmp / ("r" * 300 + ".json"), "expected a file name of at most 255 bytes"),
        (lambda tmp: tmp, "expected a report file, found a folder"),
        (lambda tmp: Path("/proc/r.json"), "cannot write a report in /proc"),
        (lambda tmp: Path("/dev/null"), "expected a report file, found a character device"),
        (lambda tmp: (tmp / "f").write_text("x") and tmp / "f" / "r.json", "to be a folder"),
    ],
)
def test_a_report_path_that_cannot_be_written_is_refused_before_the_check(tmp_path, make, words):
    path = make(tmp_path)
    with pytest.raises(UsageError) as caught:
        check_report_path(path, overwrite=True)
    message = str(caught.value)
    assert "\n" not in message and words in message, message


def test_an_existing_report_is_kept_without_overwrite_and_replaced_with_it(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("an earlier check\n")
    with pytest.raises(DataExistsError):
        check_report_path(path)
    with pytest.raises(DataExistsError):
        write_check_report(_result(), path)
    assert path.read_text() == "an earlier check\n"
    check_report_path(path, overwrite=True)
    write_check_report(_result(), path, overwrite=True)
    assert '"format": "motorlab-device-check/1"' in path.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]  # no temporary left


def test_a_report_that_cannot_be_written_whole_leaves_nothing_under_its_name(tmp_path):
    # A file-size limit stands in for a full disk.  Before: a truncated report under its
    # final name, and an OSError traceback (EFBIG).
    path = tmp_path / "r.json"
    code = f"""
import resource, signal
from pathlib import Path
from motorlab.session.devicecheck import CheckResult, StepResult, write_check_report
from motorlab.errors import SessionError
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))
steps = tuple(StepResult(f"step {{i}}", True, "x" * 100) for i in range(20))
try:
    write_check_report(CheckResult("d", 0.3, steps), Path({str(path)!r}))
except SessionError as exc:
    print("SessionError", exc)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0 and done.stdout.startswith("SessionError"), done.stderr
    assert "cannot write the report (File too large)" in done.stdout
    assert not path.exists() and list(tmp_path.iterdir()) == []


def test_error_text_is_one_printable_line_whatever_the_sdk_put_in_it():
    assert error_text(_not_utf8()).startswith("an error text that is not UTF-8: ")
    assert error_text(RuntimeError(b"a\nb \xff")) == "RuntimeError: a b \ufffd"
    assert len(error_text(RuntimeError("x" * 10_000))) == 300
    assert error_text(DeviceError("dhd: timeout")) == "dhd: timeout"
