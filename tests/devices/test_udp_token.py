"""The session token never travels on a command line: ``motorlab run`` takes it from
``$MOTORLAB_UDP_TOKEN`` or a token file only its owner can read, and prints the controller's
command line without it."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest
from _cli import motorlab, motorlab_in_process

from motorlab.devices.udp import create_token_file, read_token_file, resolve_token
from motorlab.errors import DeviceError

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MOTORLAB_UDP_TOKEN"}
    return {**env, **extra}


def _unused_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _args(tmp_path, *extra) -> list:
    return ["run", SHORT, "-p", "P01", "-s", "A", "--device", f"udp:127.0.0.1:{_unused_port()}",
            "--data", tmp_path / "study", "--headless", "--connect-timeout", "1", *extra]  # fmt: skip


def _run(tmp_path, *extra, env):
    return motorlab(*_args(tmp_path, *extra), env=env)


def _refused_here(tmp_path, monkeypatch, capsys, *extra):
    """``run`` by main() in this process, without ``$MOTORLAB_UDP_TOKEN``: for the refusals
    that come before anything starts (the tests below run the command as a process)."""
    monkeypatch.delenv("MOTORLAB_UDP_TOKEN", raising=False)
    return motorlab_in_process(*_args(tmp_path, *extra), capsys=capsys)


def test_run_refuses_a_token_on_its_command_line(tmp_path, monkeypatch, capsys):
    out = _refused_here(tmp_path, monkeypatch, capsys, "--token", "0x1234abcd")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1 and "visible to every user" in out.stderr
    assert "MOTORLAB_UDP_TOKEN" in out.stderr and "--token-file" in out.stderr
    assert not (tmp_path / "study").exists()


def test_run_without_a_token_says_where_to_put_one(tmp_path, monkeypatch, capsys):
    out = _refused_here(tmp_path, monkeypatch, capsys)
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "MOTORLAB_UDP_TOKEN" in out.stderr and "--token-file" in out.stderr
    assert not (tmp_path / "study").exists()


def test_run_makes_a_private_token_file_and_prints_the_controller_line_without_it(tmp_path):
    path = tmp_path / "token"
    out = _run(tmp_path, "--token-file", path, env=_env())
    assert out.returncode == 2  # no controller answers on that port
    token = read_token_file(path)
    assert path.stat().st_mode & 0o777 == 0o600
    assert f"--token-file {path}" in out.stdout
    assert f"{token:x}" not in out.stdout + out.stderr and "--token " not in out.stdout


def test_run_with_the_environment_prints_the_controller_line_without_the_token(tmp_path):
    out = _run(tmp_path, env=_env(MOTORLAB_UDP_TOKEN="0x00feedface00beef"))
    assert "start the controller with the same $MOTORLAB_UDP_TOKEN set" in out.stdout
    assert "feedface" not in out.stdout + out.stderr


def test_a_token_file_others_can_read_is_refused(tmp_path, monkeypatch, capsys):
    path = tmp_path / "token"
    token = create_token_file(path)
    assert resolve_token(path) == (token, "file")
    for mode in (0o640, 0o604, 0o660):
        path.chmod(mode)
        with pytest.raises(DeviceError, match="mode 600") as info:
            read_token_file(path)
        assert f"{token:x}" not in str(info.value)
    out = _refused_here(tmp_path, monkeypatch, capsys, "--token-file", path)
    assert out.returncode == 2 and "chmod 600" in out.stderr
    assert not (tmp_path / "study").exists()


def test_token_files_are_never_overwritten_and_must_be_regular(tmp_path):
    path = tmp_path / "token"
    token = create_token_file(path)
    with pytest.raises(DeviceError, match="cannot create"):
        create_token_file(path)
    assert resolve_token(path, create=True) == (token, "file")  # an existing file is read
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo, 0o600)
    with pytest.raises(DeviceError, match="regular file"):  # and never blocks on a FIFO
        read_token_file(fifo)
    (tmp_path / "bad").write_text("not a token")
    (tmp_path / "bad").chmod(0o600)
    with pytest.raises(DeviceError, match="expected a 64-bit number"):
        read_token_file(tmp_path / "bad")
    with pytest.raises(DeviceError, match="found neither"):
        resolve_token(None, environ={})
    assert resolve_token(None, environ={"MOTORLAB_UDP_TOKEN": "0x10"}) == (16, "environment")
