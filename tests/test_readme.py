"""The README's commands, checked against what the project runs."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def bash_fences(text: str) -> list[str]:
    """The bodies of the ```bash fences of a Markdown text, in order."""
    return re.findall(r"^```bash\n(.*?)^```$", text, flags=re.S | re.M)


def test_readme_gives_the_install_line_for_the_report_tests_system_packages():
    fences = bash_fences(README)
    # .ci/run checks that the second fence is the test command; the install line follows it.
    assert "pytest" in fences[1]
    install = fences[2].strip()
    assert install.startswith("sudo apt-get update && sudo apt-get install -y "), install
    readme_packages = set(install.split("install -y ", 1)[1].split())
    # The packages .ci/run installs when chromium or pdftoppm is missing.
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    ci_packages = set(re.findall(r"need\+=\((\S+)\)", ci))
    ci_packages |= set(re.search(r'"\$\{need\[@\]\}" (.*?) >', ci).group(1).split())
    assert {"chromium", "poppler-utils"} <= ci_packages
    assert readme_packages == ci_packages


# --------------------------------------------------------------------------------------------
# The study block, run as written (with small sizes)

STUDY_HEADING = "## A study from protocol to report"
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"


def study_block() -> str:
    return bash_fences(README.split(STUDY_HEADING, 1)[1])[0]


def small_protocol(path: Path, *, live: bool = False) -> None:
    """The shipped protocol with short trials and sessions, same systems and seatings.

    2 learning trials of 2 s (criterion over those 2, no extension), 2 catch blocks of 6 s
    trials switching at 3 s, 2 s wash-outs: a live seating takes seconds, not 25 minutes.
    ``live``: 1 s learning and catch trials (switching at 0.5 s), for the live session only
    (it runs in real time and nothing analyses it; the simulated study keeps 6 s trials, long
    enough for the estimators' windows after the switch).
    """
    from ruamel.yaml import YAML

    yaml = YAML()
    doc = yaml.load(SHIPPED.read_text(encoding="utf-8"))
    learning, catch = doc["defaults"]["learning"], doc["defaults"]["catch"]
    learning.update(trials_first_day=2, trials_later_days=2, trial_duration_s=1 if live else 2,
                    extension_trials=1, max_extensions=0)  # fmt: skip
    learning["criterion"].update(window=2, required=2)
    catch.update(blocks=2, trial_duration_s=1 if live else 6, switch_time_s=0.5 if live else 3)
    catch["washout"]["duration_s"] = 2
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as f:
        yaml.dump(doc, f)


def substitute(block: str, old: str, new: str) -> str:
    assert block.count(old) == 1, f"the README's study block no longer has {old!r} once"
    return block.replace(old, new)


#: ``python3 -c RAISED_EXEC COMMAND...``: COMMAND at the raised priority of
#: :func:`realtime_peer.raised_priority` (never fails; a machine that allows neither runs it
#: as before).
RAISED_EXEC = (
    "import os, sys; "
    f"sys.path.insert(0, {str(ROOT / 'tests' / 'devices')!r}); "
    "from realtime_peer import raised_priority; "
    "raised_priority(); os.execvp(sys.argv[1], sys.argv[1:])"
)


def test_study_block_runs_top_to_bottom(tmp_path):
    import os
    import subprocess
    import sys

    block = study_block()
    # The sizes a test can afford: 2 simulated participants instead of 7 in one of the six
    # seatings (S1, which the block inspects: simulate, analyze, report and export handle every
    # seating alike, and each seating costs the report five figures and the PDF their pages;
    # the demo's test reports S5 from a study, tests/report the equivalence tables), the first
    # catch trial of the short protocol (run 3, after its 2 learning trials; in the shipped
    # protocol it is run 41 on P01's first day, and run 45 the fifth catch trial), 20
    # resamples, 8 simulated seatings per power row (its mechanism, not its precision, is
    # checked here; tests/planning checks the numbers); no window (the live session is unattended
    # then), and a live session of one catch block of 1 s trials after two learning trials of
    # 1 s (its own copy of the protocol: about 7 s in real time instead of 34 s).  Simulation,
    # analysis and power in one process each (--jobs 1): with 2 participants a pool's imports
    # cost more CPU than its work (tests/session and tests/cli run the pools).  The reference
    # controller is started as the README starts it, at the priority a lab's controller runs
    # at (tests/devices/realtime_peer.py): at a normal one, a load of 13 on two cores starved
    # it past the link timeout three trials in a row, and the live session, rightly, aborted.
    block = substitute(block, "--participants 7 ", "--participants 2 --seating S1 --jobs 1 ")
    block = substitute(block, "run-0045_catch", "run-0003_catch")
    block = substitute(block, "--data study-lab/", "--data study-lab/ --headless --blocks 1")
    block = substitute(
        block,
        "motorlab run protocols/erdogan2014-resonance.yaml ",
        "motorlab run protocols/live.yaml ",
    )
    block = substitute(
        block,
        "--estimator spectrogram,hilbert",
        "--estimator spectrogram,hilbert --bootstrap 20 --jobs 1",
    )
    block = substitute(block, "--participants 2:8:2", "--participants 2:8:2 --sims 8 --jobs 1")
    block = substitute(
        block,
        "python3 -m motorlab.devices.udp_peer ",
        f"python3 -c {shlex.quote(RAISED_EXEC)} python3 -m motorlab.devices.udp_peer ",
    )
    small_protocol(tmp_path / "protocols" / "erdogan2014-resonance.yaml")
    small_protocol(tmp_path / "protocols" / "live.yaml", live=True)
    script = tmp_path / "block.sh"
    script.write_text(
        "set -euo pipefail\nPS4='+ $(date +%T) '\nset -x\n"
        + block
        # the background controller must have ended well too
        + "for pid in $(jobs -p); do wait $pid; done\n",
        encoding="utf-8",
    )
    env = {**os.environ, "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy"}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("MOTORLAB_UDP_TOKEN", None)
    out = subprocess.run(
        ["bash", str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, (out.stdout[-3000:], out.stderr[-5000:])
    assert (tmp_path / "s5.png").stat().st_size > 0
    session = (tmp_path / "study-lab" / "sub-P01" / "ses-S1" / "session.json").read_text()
    assert '"status": "complete"' in session
    assert (tmp_path / "results" / "anova.csv").is_file()
    assert (tmp_path / "report.html").is_file() and (tmp_path / "report.pdf").is_file()
    # Whatever the block writes next to the protocols is ignored by git in the repository.
    written = sorted(p for p in tmp_path.iterdir() if p.name not in ("protocols", "block.sh"))
    names = [p.name + ("/" if p.is_dir() else "") for p in written]
    ignored = subprocess.run(
        ["git", "check-ignore", "--no-index", *names], cwd=ROOT, capture_output=True, text=True
    ).stdout.split()
    assert sorted(ignored) == sorted(names), names
