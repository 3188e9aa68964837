"""A task from another package, installed, runs through every command with no change to motorlab.

``examples/hold-task`` is built and installed (``pip install --target``) into a folder that
the commands below see on ``PYTHONPATH``: that is how an installed package's entry point
reaches motorlab.  Every stage runs as a user would run it, in a subprocess: ``protocol
validate`` -> ``simulate`` -> ``analyze`` -> ``report`` (HTML and PDF) -> ``export --to
bids-motion``, whose output the official BIDS validator checks.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _cli import motorlab, motorlab_here

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "hold-task"


def _install(source: Path, target: Path) -> None:
    """Build and install the package at ``source`` into ``target`` (no dependencies)."""
    run = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--no-index", "--target", str(target), str(source)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]


def _env(site: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH")) if p)
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The example task built from a copy (the source tree stays clean) and installed."""
    work = tmp_path_factory.mktemp("hold-task")
    source = work / "src"
    shutil.copytree(EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    site = work / "site"
    _install(source, site)
    return site


@pytest.fixture
def here(installed, monkeypatch):
    """The installed package on this process's path, for commands run by ``main()`` here
    (:func:`_cli.motorlab_here`): the registry's entry points are read again with it, and
    forgotten afterwards with its modules, so no other test sees the task.  The chain below
    and the refusal without an entry point run the command as processes, as a user does."""
    from motorlab.tasks import registry

    def forget() -> None:
        registry._entry_points.cache_clear()
        registry._load.cache_clear()
        for name in [m for m in sys.modules if m.split(".")[0] == "motorlab_hold"]:
            del sys.modules[name]

    monkeypatch.syspath_prepend(str(installed))
    forget()
    yield installed
    forget()


@pytest.fixture(scope="module")
def chain(installed, tmp_path_factory):
    """protocol validate, simulate, analyze, report and export, each as its own command."""
    work = tmp_path_factory.mktemp("hold-chain")
    env = _env(installed)
    protocol = installed / "motorlab_hold" / "hold.yaml"
    steps = {
        "validate": ("protocol", "validate", protocol),
        "simulate": ("simulate", protocol, "-n", "3", "--out", work / "study", "--seed", "4"),
        "analyze": ("analyze", work / "study", "--out", work / "results"),
        "report": (
            "report",
            work / "results",
            "-o",
            work / "report.html",
            "-o",
            work / "report.pdf",
        ),
        "export": ("export", work / "study", "--to", "bids-motion", "--out", work / "bids"),
    }
    runs = {}
    for name, args in steps.items():
        runs[name] = motorlab(*args, env=env, cwd=work)
        assert runs[name].returncode == 0, (name, runs[name].stdout, runs[name].stderr)
    return work, runs


def test_the_installed_task_is_registered_through_its_entry_point(installed):
    code = "from motorlab.tasks import installed; print(','.join(installed()))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_env(installed), check=True)  # fmt: skip
    assert "hold" in out.stdout.strip().split(",")


def test_validate_and_simulate_speak_of_the_hold_task(chain):
    work, runs = chain
    assert "ok — hold protocol 'hold-bias', 3 phases, 26 trials" in runs["validate"].stdout
    assert "3 participants x 26 hold trials" in runs["simulate"].stdout
    manifests = sorted((work / "study").glob("sub-*/ses-hold/session.json"))
    assert len(manifests) == 3
    for manifest in manifests:
        data = json.loads(manifest.read_text())
        assert data["task"] == "hold" and data["status"] == "complete"
        assert len(data["trials"]) == 26


def test_the_analysis_finds_the_drift_shrink_under_the_bias_and_reverse_after(chain):
    import pandas as pd

    work, runs = chain
    assert "analysed 78 hold trials of 3 participants" in runs["analyze"].stdout
    record = json.loads((work / "results" / "analysis.json").read_text())
    assert record["task"] == "hold" and record["format"] == "motorlab-analysis/2"
    people = pd.read_csv(work / "results" / "participants.csv")
    assert len(people) == 3
    # a 2 N bias on a 250 N/m postural spring drifts about 8 mm before any learning
    assert (people["first_drift_m"].between(0.004, 0.012)).all()
    assert (people["last_drift_m"] < 0.6 * people["first_drift_m"]).all()
    assert (people["aftereffect_m"] < 0).all()  # the learned compensation overshoots


def test_the_report_is_written_in_both_formats(chain):
    from pypdf import PdfReader

    work, _ = chain
    html = (work / "report.html").read_text()
    assert "Drift under the bias force" in html and "<img" in html
    text = "".join(page.extract_text() for page in PdfReader(work / "report.pdf").pages)
    assert "Drift under the bias force" in text


def test_the_bids_export_passes_the_official_validator(chain):
    validator = shutil.which("bids-validator-deno")
    if validator is None:
        pytest.skip("bids-validator-deno is in the test extra")
    work, _ = chain
    run = subprocess.run([validator, str(work / "bids"), "--format", "json"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    report = json.loads(run.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [], errors[:3]
    assert report["summary"]["modalities"] == ["motion"]


def test_without_its_entry_point_the_task_is_refused_in_one_line(installed, tmp_path):
    # The same package with its entry point removed is not a task: its protocol is refused.
    site = tmp_path / "site"
    shutil.copytree(installed, site)
    for points in site.glob("*.dist-info/entry_points.txt"):
        points.unlink()
    result = motorlab("protocol", "validate", site / "motorlab_hold" / "hold.yaml",
                      env=_env(site))  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert (
        len(lines) == 1
        and "task 'hold' is not installed; installed tasks: reaching, " in (lines[0])
    ), lines


_BASE = """\
format_version: 1
task: hold
name: other-hold
target: {x_m: 0.01, radius_m: 0.01}
trial_duration_s: 1.0
phases:
  - {name: baseline, trials: 2, bias_force_n: 0.0}
  - {name: push, trials: 5, bias_force_n: -1.5}
rates: {haptic_hz: 1000, display_hz: 50}
safety: {force_limit_n: 4.0}
"""


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        ("bias_force_n: -1.5", "bias_force_n: -4.5", "phases[1].bias_force_n: expected at most"),
        ("bias_force_n: -1.5", "bias_force_n: true", "phases[1].bias_force_n"),
        ("name: push", "name: baseline", "duplicate phase name 'baseline'"),
        ("trials: 5", "trials: 0", "phases[1].trials"),
        ("trial_duration_s: 1.0", "trial_duraton_s: 1.0", "trial_duraton_s"),
        ("haptic_hz: 1000", "haptic_hz: 1010", "rates.haptic_hz: expected a multiple of 50"),
    ],
)
def test_a_bad_hold_protocol_is_refused_in_one_located_line(here, tmp_path, capsys, old, new,
                                                            words):  # fmt: skip
    path = tmp_path / "p.yaml"
    path.write_text(_BASE.replace(old, new))
    code, _, err = motorlab_here("protocol", "validate", path, capsys=capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"error: {path}:") and words in lines[0], lines


def test_another_hold_protocol_runs_with_its_own_lengths_force_and_rate(here, tmp_path, capsys):
    # Not the shipped file: 1 s trials at 1 kHz, a negative bias, the exposure as the last
    # phase (no wash-out, so no after-effect), another target.  The commands' main() in this
    # process: the chain runs them as processes.
    import pandas as pd

    path = tmp_path / "p.yaml"
    path.write_text(_BASE)
    for args in (("simulate", path, "-n", "2", "--out", tmp_path / "s"),
                 ("analyze", tmp_path / "s", "--out", tmp_path / "r")):  # fmt: skip
        code, _, err = motorlab_here(*args, capsys=capsys)
        assert code == 0, err
    trials = pd.read_csv(tmp_path / "r" / "trials.csv")
    assert len(trials) == 14 and set(trials["phase"]) == {"baseline", "push"}
    people = pd.read_csv(tmp_path / "r" / "participants.csv")
    # -1.5 N on a 250 N/m spring: about -6 mm off the target before any learning
    assert people["first_drift_m"].between(-0.008, -0.004).all()
    assert people["aftereffect_m"].isna().all()
    samples = json.loads((tmp_path / "s" / "sub-P01" / "ses-hold" / "session.json").read_text())
    assert samples["trials"][0]["ticks"] == 1001  # 1 s at 1 kHz, both ends
