"""``motorlab device check`` against the simulated vendor libraries, with scripted operator answers.

The check runs in a child process whose environment finds the simulated ``libdrd`` / ``libHD.so``
(tests/devices/vendor) behind the real bindings.  ``MLSIM_HAND_WHEN_DISABLED=1`` makes the
simulated hand hold still while force output is on (the pulses) and trace its 0.5 Hz target while
it is off (the workspace step), so the outcome does not depend on this machine's timing.  The
library's force log is the evidence of what reached the handle.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .._cli import motorlab_here
from .realtime_peer import raised_priority

ROOT = Path(__file__).resolve().parents[2]
CASES = {
    # kind, shipped config, the simulated hand's target amplitude per device axis (task x, y
    # through the configuration), the pulse force the check uses (a quarter of 0.88 N on a Touch)
    "forcedimension": ("devices/omega3.yaml", "0.0,0.03,0.02", 0.3),
    "openhaptics": ("devices/touch.yaml", "0.03,0.0,0.02", 0.22),
}
STEP_NAMES = ["pulse +x", "pulse +y", "workspace", "abort"]


def run_check(lib, kind, tmp_path, answers: str, *, config=None, args=(), **extra_env):
    shipped, amplitude, _ = CASES[kind]
    log = tmp_path / "force.csv"
    report = tmp_path / "check.json"
    env = lib.child_env(HOME=str(tmp_path), MLSIM_HAND_WHEN_DISABLED="1",
                        MLSIM_HAND_AMPLITUDE_M=amplitude, MLSIM_FORCE_LOG=str(log), **extra_env)  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "device", "check", "--device", kind,
         "--config", str(config or ROOT / shipped), "--report", str(report), *args],
        input=answers, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600,
        preexec_fn=raised_priority,
    )  # fmt: skip
    return done, report, log


def verdicts(stdout: str) -> dict[str, str]:
    """{step: PASS / FAIL / SKIP} from the check's pass/fail lines."""
    out = {}
    for line in stdout.splitlines():
        parts = line.split(None, 1)
        if parts and parts[0] in ("PASS", "FAIL", "SKIP"):
            name = next(n for n in STEP_NAMES if parts[1].startswith(n))
            out[name] = parts[0]
    return out


def library(kind, fd_sdk, openhaptics_lib):
    return fd_sdk if kind == "forcedimension" else openhaptics_lib


def flipped(tmp_path: Path, kind: str) -> Path:
    text = (ROOT / CASES[kind][0]).read_text()
    assert "force_sign: 1\n" in text
    path = tmp_path / "flipped.yaml"
    path.write_text(text.replace("force_sign: 1\n", "force_sign: -1\n"))
    return path


@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_correct_configuration_passes_every_step(kind, fd_sdk, openhaptics_lib, tmp_path):
    lib = library(kind, fd_sdk, openhaptics_lib)
    done, report_path, log_path = run_check(lib, kind, tmp_path, "y\ny\nq\n")
    assert done.returncode == 0, done.stdout + done.stderr
    assert verdicts(done.stdout) == dict.fromkeys(STEP_NAMES, "PASS")
    report = json.loads(report_path.read_text())
    assert report["format"] == "motorlab-device-check/1" and report["passed"] is True
    assert [s["name"] for s in report["steps"]] == STEP_NAMES
    assert report["config"]["kind"] == kind and len(report["config"]["sha256"]) == 64
    # the loop's scheduling, asked for by the command itself (best effort: what it got)
    assert report["scheduling"].startswith(("SCHED_FIFO", "nice -10", "normal")), report
    assert "memory" in report["scheduling"]
    pulse_n = CASES[kind][2]
    assert report["pulse_force_n"] == pytest.approx(pulse_n)
    x, y = report["steps"][0]["figures"], report["steps"][1]["figures"]
    # the simulated hand's 50 N/m spring: F / k along the pulse's axis, little across it
    assert x["displacement_m"] == pytest.approx(pulse_n / 50.0, rel=0.3)
    # Across the pulse's axis the scripted hand keeps its own slow motion (the amplitudes
    # above): a third of the pulse's own displacement at most, where swapped axes would give
    # several times it.  (0.2 held before the pulse faded in; 0.28 measured since.)
    assert abs(x["displacement_y_m"]) < 0.33 * x["displacement_m"]
    assert y["displacement_m"] == pytest.approx(pulse_n / 50.0, rel=0.3)
    rows = np.loadtxt(log_path, delimiter=",", skiprows=1, ndmin=2)  # t, fx, fy, fz, enabled
    norm = np.linalg.norm(rows[:, 1:4], axis=1)
    assert norm.max() <= pulse_n + 1e-12  # gentle: never above the pulse force
    assert norm[rows[:, 4] == 1][-1] == 0.0  # the last force with output on is exactly zero
    k = int(np.flatnonzero(norm > 0)[-1])  # the abort step's ramp: falling to zero
    assert np.all(np.diff(norm[k - 10 : k + 2]) <= 1e-12)


@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_flipped_force_sign_fails_the_check(kind, fd_sdk, openhaptics_lib, tmp_path):
    lib = library(kind, fd_sdk, openhaptics_lib)
    # a careless operator says yes: the device's own report of the motion still fails it
    done, report_path, _ = run_check(
        lib, kind, tmp_path, "y\ny\nq\n", config=flipped(tmp_path, kind)
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert verdicts(done.stdout) == {"pulse +x": "FAIL", "pulse +y": "SKIP", "workspace": "SKIP",
                                     "abort": "SKIP"}  # fmt: skip
    assert "force_sign" in done.stdout and "FAILED" in done.stdout
    report = json.loads(report_path.read_text())
    assert report["passed"] is False and report["steps"][0]["figures"]["displacement_m"] < 0


def test_the_operators_no_fails_a_pulse_the_device_reports_as_right(openhaptics_lib, tmp_path):
    done, _, _ = run_check(openhaptics_lib, "openhaptics", tmp_path, "n\n")
    assert done.returncode == 1
    assert verdicts(done.stdout)["pulse +x"] == "FAIL" and "axes.x" in done.stdout


def test_an_existing_report_is_never_overwritten_unless_asked(openhaptics_lib, tmp_path):
    (tmp_path / "check.json").write_text("an earlier check\n")
    done, report, log = run_check(openhaptics_lib, "openhaptics", tmp_path, "y\ny\nq\n")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        f"error: {report}: a device check report is already there (--overwrite replaces it)"
    ]
    assert report.read_text() == "an earlier check\n"
    assert not log.exists() or not log.read_text().strip()  # refused before the device opened


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--device", "sim:adaptive", "--config", "devices/touch.yaml"], "configuration file"),
        (
            ["--device", "openhaptics", "--config", "devices/omega3.yaml"],
            "kind: expected 'openhaptics'",
        ),
        (["--device", "openhaptics", "--config", "nowhere.yaml"], "nowhere.yaml"),
        (
            ["--device", "openhapics", "--config", "devices/touch.yaml"],
            "did you mean 'openhaptics'",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, capsys, monkeypatch):
    # main() in this process, as for the bad options below: refused before a device is looked
    # for; test_a_bad_option_is_refused_in_one_line_as_a_user_runs_it runs one as a process.
    monkeypatch.chdir(ROOT)
    with open(os.devnull) as devnull:  # the operator's terminal, as for stdin=DEVNULL
        monkeypatch.setattr(sys, "stdin", devnull)
        code, _, err = motorlab_here("device", "check", *args, capsys=capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err


def test_without_the_library_the_check_exits_2_naming_the_variable(tmp_path):
    env = {**os.environ, "HOME": str(tmp_path)}
    env.pop("FDSDK", None)
    done = subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "device", "check", "--device",
         "forcedimension", "--config", "devices/omega3.yaml", "--report", str(tmp_path / "r.json")],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=60, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "FDSDK" in lines[0], done.stderr
    assert not (tmp_path / "r.json").exists()


def high_force(tmp_path: Path, limit: str, *, acknowledged: bool) -> Path:
    text = (ROOT / CASES["forcedimension"][0]).read_text()
    assert "max_continuous_force_n: 12.0\n" in text
    extra = "high_force_acknowledged: true\n" if acknowledged else ""
    path = tmp_path / "strong.yaml"
    path.write_text(text.replace("max_continuous_force_n: 12.0\n",
                                 f"max_continuous_force_n: {limit}\n{extra}"))  # fmt: skip
    return path


@pytest.mark.parametrize(
    ("limit", "acknowledged", "args", "message"),
    [
        # before: loaded, and --force 50 held 50 N (a quarter of 1000 N is 250 N)
        ("1000", False, [], "max_continuous_force_n: expected a number <= 100"),
        ("1000", True, [], "max_continuous_force_n: expected a number <= 100"),
        ("1200", False, [], "max_continuous_force_n: expected a number <= 100"),  # 12.0 mistyped
        ("50", False, [], "unless high_force_acknowledged: true, found the number 50"),
        ("50", True, ["--force", "50"], "--force: expected a number above 0 up to 2 N"),
    ],
)
def test_a_strong_configuration_or_pulse_is_refused_before_the_device_moves(
    fd_sdk, tmp_path, limit, acknowledged, args, message, monkeypatch, capsys
):
    # main() in this process, with the simulated library's environment: a refusal, whose
    # command the tests above and below run as processes.  A check that went on would load the
    # library, read the operator's answers and write the force log.
    config = high_force(tmp_path, limit, acknowledged=acknowledged)
    log = tmp_path / "force.csv"
    report = tmp_path / "check.json"
    env = fd_sdk.child_env(HOME=str(tmp_path), MLSIM_FORCE_LOG=str(log))
    for key, value in env.items():
        if os.environ.get(key) != value:
            monkeypatch.setenv(key, value)
    monkeypatch.chdir(tmp_path)
    answers = tmp_path / "answers.txt"
    answers.write_text("y\ny\nq\n")
    with answers.open() as stdin:  # a file, as the process had
        monkeypatch.setattr(sys, "stdin", stdin)
        code, out, err = motorlab_here(
            "device", "check", "--device", "forcedimension", "--config", config, "--report",
            report, *args, capsys=capsys, timeout_s=120,
        )  # fmt: skip
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert not report.exists() and (not log.exists() or not log.read_text().strip())


def test_an_acknowledged_strong_device_still_gets_at_most_the_checks_own_ceiling(fd_sdk, tmp_path):
    from motorlab.limits import MAX_CHECK_FORCE_N

    config = high_force(tmp_path, "50", acknowledged=True)
    done, report_path, log_path = run_check(
        fd_sdk, "forcedimension", tmp_path, "y\ny\nq\n", config=config,
        args=["--force", str(MAX_CHECK_FORCE_N)],
    )  # fmt: skip
    assert done.returncode in (0, 1), done.stdout + done.stderr
    report = json.loads(report_path.read_text())
    assert report["pulse_force_n"] == MAX_CHECK_FORCE_N  # not a quarter of 50 N (12.5 N)
    rows = np.loadtxt(log_path, delimiter=",", skiprows=1, ndmin=2)
    norm = np.linalg.norm(rows[:, 1:4], axis=1)
    assert norm.max() <= MAX_CHECK_FORCE_N + 1e-12  # what reached the library


def _no_library_env(tmp_path):
    env = {**os.environ, "HOME": str(tmp_path)}
    env.pop("FDSDK", None)
    return env


BAD_OPTIONS = {
    # name: (options, words of the one line); before, each got past the options (the rates and
    # forces to the device, the report paths to a traceback once the check had run)
    "rate-inf": (["--rate", "inf"], "--rate: expected a number from 100 up to 2000 Hz, found inf"),
    "rate-nan": (["--rate", "nan"], "--rate: expected a number from 100"),
    "rate-tiny": (["--rate", "1e-9"], "--rate: expected a number from 100"),
    "rate-high": (["--rate", "5000"], "--rate: expected a number from 100"),
    "force-50": (["--force", "50"], "--force: expected a number above 0 up to 2 N, found 50.0"),
    "force-inf": (["--force", "inf"], "--force: expected a number above 0"),
    "force-negative": (["--force", "-0.3"], "--force: expected a number above 0"),
    "report-missing-folder": (["--report", "{tmp}/missing/r.json"], "No such file or directory"),
    "report-long-name": (["--report", "{tmp}/" + "r" * 300], "expected a file name of at most"),
    "report-folder": (["--report", "{tmp}", "--overwrite"], "expected a report file, found a folder"),
    "report-unwritable": (["--report", "/proc/r.json"], "cannot write a report in /proc"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(BAD_OPTIONS))
def test_bad_options_are_refused_in_one_line_before_anything_opens(
    tmp_path, name, capsys, monkeypatch
):
    # main() in this process: the refusal's code path without an interpreter's start-up and
    # motorlab's import each; the next test runs one as a user does.
    options, words = BAD_OPTIONS[name]
    options = [o.replace("{tmp}", str(tmp_path)) for o in options]
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("FDSDK", raising=False)
    with open(os.devnull) as devnull:  # the operator's terminal, as for stdin=DEVNULL
        monkeypatch.setattr(sys, "stdin", devnull)
        code, _, err = motorlab_here("device", "check", "--device", "forcedimension", "--config",
                                     "devices/omega3.yaml", *options, capsys=capsys)  # fmt: skip
    assert code == 2, err
    lines = err.strip().splitlines()
    # refused before the library is looked for (its absence would name FDSDK)
    assert len(lines) == 1 and words in lines[0] and "FDSDK" not in lines[0], err


def test_a_bad_option_is_refused_in_one_line_as_a_user_runs_it(tmp_path):
    options, words = BAD_OPTIONS["rate-inf"]
    done = subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "device", "check", "--device",
         "forcedimension", "--config", "devices/omega3.yaml", *options],
        capture_output=True, text=True, cwd=ROOT, env=_no_library_env(tmp_path), timeout=60,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "FDSDK" not in lines[0], done.stderr
