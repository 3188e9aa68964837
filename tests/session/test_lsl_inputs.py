"""`motorlab run --lsl` when LSL cannot work, and ``--lsl-wait`` values no session should take:
one line on stderr, exit 2, before the session starts (nothing written; the outlets open
before the device does).  Ctrl-C or SIGTERM while waiting for a consumer ends the command
within a slice of the wait (0.1 s), exit 130, nothing written, no process left.

On the code before: a liblsl that cannot be loaded and an outlet that cannot be created ended
in RuntimeError tracebacks (exit 1); ``--lsl-wait -1``, ``nan``, ``inf`` and ``-0.0001`` were
taken and the whole session ran (exit 0, 17-21 s), ``1e9`` sat in liblsl's wait until killed
at 120 s; SIGINT and SIGTERM during a 600 s wait had not ended it 10 s later.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
from hostile.harness import ROOT, motorlab_command, run_motorlab_cases

pylsl = pytest.importorskip("pylsl")

SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
#: The whole command, start to its refusal (a hang or a started session is far beyond).
HANG_S = 120.0


def _participant() -> str:
    # LSL streams are visible machine-wide: an id of its own, so no other test's inlet takes it.
    return f"Q{os.getpid()}x{time.monotonic_ns() % 100000}"


def _run_args(study: Path, *extra: str) -> tuple:
    return ("run", SHORT, "-p", _participant(), "-s", "A", "-d", "sim:adaptive", "--headless",
            "--lsl", "--data", study, *extra)  # fmt: skip


def _refused(res, needle: str, study: Path) -> None:
    # liblsl logs to stderr itself (lines with "INFO|", "WARN|"): those are its own.
    lines = [line for line in res.stderr.strip().splitlines() if "|" not in line[:60]]
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert lines[0].startswith("error: ") and needle in lines[0], lines[0]
    assert not study.exists()


BAD_WAITS = ["-1", "nan", "inf", "1e9", "-0.0001"]


@pytest.fixture(scope="module")
def bad_wait_runs(tmp_path_factory) -> dict:
    """Every bad ``--lsl-wait`` run by ``main()`` one after the other in one child process (a
    process start each was most of these tests' time): wait -> (its run, its study folder)."""
    folder = tmp_path_factory.mktemp("lsl-waits")
    studies = {wait: folder / f"study-{i}" for i, wait in enumerate(BAD_WAITS)}
    cases = [_run_args(studies[wait], f"--lsl-wait={wait}") for wait in BAD_WAITS]
    runs = run_motorlab_cases(cases, timeout_s=HANG_S * len(cases))
    return {wait: (run, studies[wait]) for wait, run in zip(BAD_WAITS, runs, strict=True)}


@pytest.mark.parametrize("wait", BAD_WAITS)
def test_a_wait_out_of_bounds_is_refused_before_anything(wait, bad_wait_runs):
    run, study = bad_wait_runs[wait]
    assert not run.timed_out, run.describe()
    _refused(run, "--lsl-wait: expected seconds from 0 to 3600", study)


def test_check_wait_s_takes_the_bounds_themselves():
    from motorlab.errors import SessionError
    from motorlab.session.lsl import MAX_WAIT_S, check_wait_s

    assert check_wait_s(0) == 0.0 and check_wait_s(MAX_WAIT_S) == MAX_WAIT_S
    for bad in (True, "5", None, MAX_WAIT_S + 0.001, -1e-9, float("nan")):
        with pytest.raises(SessionError, match="lsl_wait_s"):
            check_wait_s(bad)


def test_a_liblsl_that_cannot_be_loaded_is_one_line(tmp_path):
    # pylsl is installed, but the library it is told to load is not one (as after a broken
    # install, or a liblsl built for another machine).
    junk = tmp_path / "liblsl.so"
    junk.write_text("not a shared library\n")
    study = tmp_path / "study"
    res = subprocess.run(
        [*motorlab_command(), *map(str, _run_args(study))], capture_output=True, text=True,
        env={**os.environ, "SDL_VIDEODRIVER": "dummy", "PYLSL_LIB": str(junk)}, cwd=tmp_path,
        timeout=HANG_S,
    )  # fmt: skip
    _refused(res, "liblsl library cannot be loaded", study)


def test_an_outlet_that_cannot_be_created_is_one_line(tmp_path):
    """liblsl told (lsl_api.cfg) to use one port only, which this test holds on IPv4 and IPv6:
    it cannot create the outlet (pylsl: RuntimeError "could not create stream outlet.")."""
    held = [socket.socket(socket.AF_INET)]
    held[0].bind(("0.0.0.0", 0))
    port = held[0].getsockname()[1]
    try:
        v6 = socket.socket(socket.AF_INET6)
        v6.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        v6.bind(("::", port))
        held.append(v6)
    except OSError:
        pass  # no IPv6 here: liblsl cannot use it either
    for s in held:
        s.listen()
    config = tmp_path / "lsl_api.cfg"
    config.write_text(
        f"[ports]\nBasePort = {port}\nPortRange = 1\nAllowRandomPorts = 0\n[log]\nlevel = -3\n"
    )
    study = tmp_path / "study"
    try:
        res = subprocess.run(
            [*motorlab_command(), *map(str, _run_args(study))], capture_output=True, text=True,
            env={**os.environ, "SDL_VIDEODRIVER": "dummy", "LSLAPICFG": str(config)},
            cwd=tmp_path, timeout=HANG_S,
        )  # fmt: skip
    finally:
        for s in held:
            s.close()
    _refused(res, "lsl: cannot create the LSL outlets", study)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_wait_for_a_consumer(sig, tmp_path):
    """No consumer ever comes; the signal arrives once the command says it waits for one. The
    command ends within 10 s of it (the wait was 600 s), nothing is written, and nothing of
    its process group is left."""
    study = tmp_path / "study"
    out = tmp_path / "stdout"
    with out.open("w") as fh:
        child = subprocess.Popen(
            [*motorlab_command(), *map(str, _run_args(study, "--lsl-wait", "600"))],
            stdout=fh, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
            env={**os.environ, "SDL_VIDEODRIVER": "dummy"}, start_new_session=True,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + HANG_S
        while "waiting for a consumer" not in out.read_text():
            assert child.poll() is None, child.stderr.read()
            assert time.monotonic() < deadline, "never reached the wait"
            time.sleep(0.1)
        child.send_signal(sig)
        try:
            _, err = child.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{sig.name} did not end the wait for a consumer within 10 s")
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    assert child.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines[-1] == f"session interrupted by {sig.name} before it started; nothing was written"
    assert "Traceback" not in err
    assert not study.exists()
    with pytest.raises(ProcessLookupError):
        os.killpg(child.pid, 0)  # no process of the command's group is left


def test_the_wait_calls_check_and_closes_the_outlets_on_its_raise():
    from motorlab.session.lsl import LslStreams

    streams = LslStreams(participant=_participant(), seating="A", protocol="short",
                         protocol_sha256="0" * 64, rate_hz=500.0)  # fmt: skip
    calls = []

    def check() -> None:
        calls.append(time.monotonic())
        if len(calls) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        streams.wait_for_consumers(600.0, check=check)
    assert len(calls) == 3
    assert streams._haptic is None and streams._markers is None
