"""`motorlab simulate` says how big the study will be and refuses what cannot work, before
any folder is made."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from _cli import motorlab, motorlab_in_process

from motorlab.errors import SessionError
from motorlab.protocol import load_protocol
from motorlab.recording.size import human_bytes
from motorlab.session.simulate import plan_study, simulate_study

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"


def test_zero_blocks_is_refused_before_any_folder_exists(tmp_path, capsys):
    # main() in this process: a refusal before anything starts (the command's process is the
    # next test's)
    out = motorlab_in_process("simulate", SHIPPED, "--participants", "1", "--blocks", "0",
                              "--out", tmp_path / "study", capsys=capsys)  # fmt: skip
    assert out.returncode == 2 and "blocks" in out.stderr, out.stderr
    assert not (tmp_path / "study").exists()


def test_too_little_disk_space_is_refused_before_any_folder_exists(tmp_path, monkeypatch):
    real = shutil.disk_usage

    def nearly_full(path):
        return real(path)._replace(free=10_000_000)  # 10 MB

    monkeypatch.setattr(shutil, "disk_usage", nearly_full)
    with pytest.raises(SessionError, match=r"needs about 60 MB .* has 10 MB free"):
        simulate_study(SHIPPED, tmp_path / "study", participants=1, seatings=["S1"])
    assert not (tmp_path / "study").exists()


def test_the_size_of_the_readme_study_is_the_plan_of_that_study():
    # README: "A simulated study of 7 participants in all six seatings is about X GB".
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    said = re.search(r"simulated study of 7 participants in all six seatings is about ([\d.]+ GB)",
                     readme.replace("\n", " "))  # fmt: skip
    assert said, "the README no longer says how big a 7-participant study is"
    plan = plan_study(load_protocol(SHIPPED), participants=7)
    assert human_bytes(plan.bytes) == said.group(1)
    # 7 x 6 sessions; 40 learning trials on the first day, 20 later, 50 catch, 9 wash-outs
    assert len(plan.sessions) == 42 and plan.trials == 7 * (40 + 5 * 20 + 6 * 59)


def test_simulate_prints_the_expected_size_first_and_it_holds(tmp_path):
    study = tmp_path / "study"
    out = motorlab("simulate", SHIPPED, "--participants", "1", "--seating", "S1",
                   "--blocks", "1", "--out", study, "--jobs", "1")  # fmt: skip
    assert out.returncode == 0, out.stderr
    first = out.stdout.splitlines()[0]
    said = re.fullmatch(r"simulating 1 sessions, (\d+) trials, about ([\d.]+) MB into .*", first)
    assert said, first
    files = list(study.rglob("*.mcap"))
    assert len(files) == int(said.group(1))  # 40 learning + 5 catch, no extension needed
    actual_mb = sum(f.stat().st_size for f in files) / 1e6
    assert float(said.group(2)) == pytest.approx(actual_mb, rel=0.05), actual_mb
