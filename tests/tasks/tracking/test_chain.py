"""Both shipped tracking protocols through every command, as a user runs them.

``simulate`` -> ``analyze`` -> ``report`` (HTML and PDF) -> ``export --to bids-motion``, whose
output the official BIDS validator checks; the analysis's estimates against ``truth.csv``
(loose bounds: two simulated trackers; ``benchmarks/tracking.py`` measures 20); the ``system``
plant's recorded forces against the resonance engine run on the recorded hand motion.

Both protocols run with fewer trials a phase than shipped (:data:`TRIALS`, same trial length
and target), as their checks are of mechanisms (the adaptation, the rendered force, the
estimates' bounds), not of a count: the rotation protocol keeps all 12 exposure trials (its
tracker must adapt over them) with one baseline and one after-effect trial.

The rotation chain runs ``simulate`` of a tracking study as a process, as a user does; every
other command of both chains runs its ``main()`` in this process
(:func:`_cli.motorlab_in_process`): the code paths are the same, without the interpreter
start-ups and their imports.  The commands' paths as processes are run elsewhere:
test_tracking_validity.py runs a tracking ``analyze``, tests/tasks/test_example_task.py every
command of an installed task's chain, tests/reaching/test_reaching_chain.py a reaching chain.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from _cli import motorlab, motorlab_in_process

ROOT = Path(__file__).resolve().parents[3]

#: The chain's commands run in this process, by protocol (the others run as processes).
IN_PROCESS = {
    "tracking-rotation": {"validate", "analyze", "report", "export"},
    "tracking-system": {"validate", "simulate", "analyze", "report", "export"},
}


#: Trials a phase of each chain's protocol (shipped: 4, 12, 4 and 4, 8, 4): every check still
#: sees a baseline block, the exposure trials and an after-effect, in 14 and 4 trials of 30 s
#: instead of 20 and 16.
TRIALS = {
    "tracking-rotation": {"baseline": 1, "exposure": 12, "after-effect": 1},
    "tracking-system": {"baseline": 1, "exposure": 2, "after-effect": 1},
}


def _trials(name: str) -> dict[str, int]:
    """The trials a phase of the chain's protocol ``name``."""
    return TRIALS[name]


def _protocol(name: str, work: Path) -> Path:
    """The shipped protocol ``name``, with the trials a phase of :func:`_trials`."""
    shipped = ROOT / "protocols" / f"{name}.yaml"
    data = yaml.safe_load(shipped.read_text())
    trials = _trials(name)
    if all(phase["trials"] == trials[phase["name"]] for phase in data["phases"]):
        return shipped
    for phase in data["phases"]:
        phase["trials"] = trials[phase["name"]]
    path = work / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module", params=["tracking-rotation", "tracking-system"])
def chain(request, tmp_path_factory):
    work = tmp_path_factory.mktemp(request.param)
    protocol = _protocol(request.param, work)
    steps = {
        "validate": ("protocol", "validate", ROOT / "protocols" / f"{request.param}.yaml"),
        "simulate": ("simulate", protocol, "-n", "2", "--out", work / "study", "--seed", "3"),
        "analyze": ("analyze", work / "study", "--out", work / "results", "--bootstrap", "20"),
        "report": ("report", work / "results", "-o", work / "report.html",
                   "-o", work / "report.pdf"),
        "export": ("export", work / "study", "--to", "bids-motion", "--out", work / "bids"),
    }  # fmt: skip
    runs = {}
    for name, args in steps.items():
        if name in IN_PROCESS[request.param]:
            with contextlib.chdir(work):
                runs[name] = motorlab_in_process(*args)
        else:
            runs[name] = motorlab(*args, cwd=work)
        assert runs[name].returncode == 0, (name, runs[name].stdout, runs[name].stderr)
    return request.param, work, runs


def test_simulate_and_analyze_speak_of_tracking_trials(chain):
    name, work, runs = chain
    n = sum(_trials(name).values())
    assert f"2 participants x {n} tracking trials" in runs["simulate"].stdout
    assert f"analysed {2 * n} tracking trials of 2 participants" in runs["analyze"].stdout
    for manifest in sorted((work / "study").glob("sub-*/ses-tracking/session.json")):
        data = json.loads(manifest.read_text())
        assert data["task"] == "tracking" and data["status"] == "complete"
        assert len(data["trials"]) == n
    record = json.loads((work / "results" / "analysis.json").read_text())
    assert record["task"] == "tracking"


def test_the_estimates_recover_the_truth(chain):
    name, work, _ = chain
    truth = pd.read_csv(work / "study" / "truth.csv")
    est = pd.read_csv(work / "results" / "frequencies.csv").merge(
        truth, on=["participant", "run", "axis", "pair"], suffixes=("", "_true")
    )
    own = np.where(
        est["axis"] == "x", est["re_x"] + 1j * est["im_x"], est["re_y"] + 1j * est["im_y"]
    )
    true = np.where(est["axis"] == "x", est["true_re_x"] + 1j * est["true_im_x"],
                    est["true_re_y"] + 1j * est["true_im_y"])  # fmt: skip
    gain = pd.Series(np.abs(np.abs(own) / np.abs(true) - 1)).groupby(est["frequency_hz"]).median()
    phase = (
        pd.Series(np.abs(np.degrees(np.angle(own / true)))).groupby(est["frequency_hz"]).median()
    )
    assert gain.max() < 0.06 and phase.max() < 6.0, (gain, phase)
    blocks = pd.read_csv(work / "results" / "blocks.csv")
    base = blocks[blocks["order"] == 0].set_index("participant")
    first = truth.groupby("participant")[["crossover_rad_s", "delay_s"]].first()
    for key in ("crossover_rad_s", "delay_s"):
        assert ((base[key] / first[key] - 1).abs() < 0.1).all(), (key, base[key], first[key])
    if name == "tracking-rotation":
        rotated = est[(est["plant"] == "rotation") & (est["axis"] == "x")]
        err = (rotated["angle_deg"] - rotated["true_angle_deg"]).abs()
        assert err.median() < 3.0
        # the tracker adapts: the angle turns against the 45 deg rotation over the exposure
        trials = pd.read_csv(work / "results" / "trials.csv")
        exp = trials[trials["phase"] == "exposure"].sort_values("run")
        for _, one in exp.groupby("participant"):
            assert one["angle_deg"].iloc[-1] < one["angle_deg"].iloc[0] - 15


def test_the_report_is_written_in_both_formats(chain):
    from pypdf import PdfReader

    _, work, _ = chain
    html = (work / "report.html").read_text()
    for section in ("Summary of findings", "Provenance", "Learning curves", "Frequency responses"):
        assert section in html
    text = "".join(page.extract_text() for page in PdfReader(work / "report.pdf").pages)
    assert "Crossover-model fit per block" in text


def test_the_bids_export_passes_the_official_validator(chain):
    validator = shutil.which("bids-validator-deno")
    if validator is None:
        pytest.skip("bids-validator-deno is in the test extra")
    _, work, _ = chain
    run = subprocess.run([validator, str(work / "bids"), "--format", "json"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    report = json.loads(run.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [], errors[:3]


def test_system_forces_equal_the_engine_on_the_recorded_motion(chain):
    from motorlab.engine import VirtualSystem
    from motorlab.engine.simulate import simulate
    from motorlab.recording import read_trial

    name, work, _ = chain
    if name != "tracking-system":
        pytest.skip("only the system protocol renders a force")
    files = sorted((work / "study").glob("sub-P01/ses-tracking/*.mcap"))
    checked = 0
    for path in files:
        record = read_trial(path)
        plant = record.metadata["plant"]
        s = record.samples
        if plant["kind"] != "system":
            assert not np.any(s["force_x_n"]) and not np.any(s["envelope"])
            continue
        system = VirtualSystem(plant["m"], plant["b"], plant["k"], plant["G"])
        rate = record.metadata["rate_hz"]
        for axis in ("x", "y"):
            x1 = s[f"hand_{axis}_m"]
            v1 = np.diff(x1, prepend=0.0) * rate
            # the engine starts at rest; sample 0 of the trial is its first step
            sim = simulate(system, np.r_[0.0, x1], np.r_[0.0, v1], rate)
            assert np.max(np.abs(s[f"render_{axis}_n"] - sim.force[1:])) < 1e-9
            assert np.max(np.abs(s[f"cursor_{axis}_m"] - sim.x2[1:])) < 1e-12
        # the commanded force is the engine's faded by the guard's envelope, from 0 to 0
        assert np.allclose(s["force_x_n"], s["envelope"] * s["render_x_n"], atol=1e-12)
        assert s["envelope"][0] == 0.0 and s["envelope"][-1] == 0.0
        checked += 1
    assert checked == _trials(name)["exposure"]
