"""Hostile device configurations and participant-parameter files through the ``motorlab`` command.

The same bounds as the rest of the corpus (``test_corpus.py``): each input is refused with exit
code 2 and one line on stderr, within 2 s of CPU and 300 MB of peak memory, before any device
is looked for or any study written.  ``simulate`` alone costs 1.5 to 2 s of CPU before it reads
the parameter file (it imports scipy), so its bound is twice what it costs to refuse an
unknown parameter name, measured in the same test run, plus :data:`EXTRA_CPU_S` (a loaded CI
machine measured the floor at 1.80 s and a refusal costing nothing more at 2.94 s).  On the code before these bounds, the configurations
loaded (1000 N, 1200 N for 12.0, ``true`` as a 1 N limit, 1e300 N s/m of damping), a FIFO
blocked the reader for ever and /dev/zero grew the process to gigabytes (14.8 GB in 30 s on the
machine where it was found).

As in ``test_corpus.py``, one input of each command runs as a child of its own
(:data:`OWN_CHILD`) and the others one after the other in one child: ``simulate``'s 1.5 to 2 s
of start-up once instead of ten times.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hostile import corpus
from hostile.harness import run_motorlab, run_motorlab_cases
from hostile.test_corpus import HANG_S, MAX_PEAK_MB, MAX_WALL_S, _assert_refused

ROOT = Path(__file__).resolve().parents[2]
PROTOCOL = ROOT / "tests" / "data" / "protocols" / "short.yaml"

DEVICE_NEEDLES = {
    "force-1000-unacknowledged": "max_continuous_force_n: expected a number <= 100",
    "force-1000-acknowledged": "max_continuous_force_n: expected a number <= 100",
    "force-typo-1200": "max_continuous_force_n: expected a number <= 100, found 1200",
    "force-50-unacknowledged": "unless high_force_acknowledged: true, found the number 50",
    "force-true": "max_continuous_force_n: expected a number, found a boolean (true)",
    "force-text": "max_continuous_force_n: expected a number, found the text '12'",
    "damping-1e300": "damping_n_s_per_m: expected a number <= 20, found 1e+300",
    "sign-true": "force_sign: expected 1 or -1 (a whole number), found a boolean (true)",
    "centre-1e9": "centre_m[0]: expected a number <= 1",
    "billion-laughs": "values with aliases expanded",
    "oversize": "expected a device configuration file of at most 100000 bytes, found 200000 bytes",
}
PARAMETER_NEEDLES = {
    "amplitude-true": "amplitude_m: expected a number, found a boolean (true)",
    "rate-text": "tau_ref_per_s: expected a number, found the text '2'",
    "exponent-1e300": "tau_alpha: expected a number <= 100, found 1e+300",
    "label-rate-1e300": "tau_by_label.G lowest: expected a number <= 1000",
    "billion-laughs": "values with aliases expanded",
    "oversize": "expected a phenomenological parameter file of at most 100000 bytes, found 200000 bytes",
}


#: CPU a hostile parameter file may cost ``simulate`` beyond twice refusing an unknown name, s.
#: A file that made ``simulate`` build or simulate anything costs tens of seconds, not one.
EXTRA_CPU_S = 1.0


def device_check(folder: Path, config: Path) -> tuple:
    return ("device", "check", "--device", "forcedimension", "--config", config,
            "--report", folder / "report.json")  # fmt: skip


def simulate(folder: Path, params: Path) -> tuple:
    return ("simulate", PROTOCOL, "-n", "1", "--out", folder / "study", "--params", params)


#: command -> (arguments, hostile files, needles, what the file is called in messages, what
#: the command must not have written)
COMMANDS = {
    "device check": (device_check, corpus.device_files, DEVICE_NEEDLES, "device configuration",
                     "report.json"),
    "simulate": (simulate, corpus.parameter_files, PARAMETER_NEEDLES,
                 "phenomenological parameter", "study"),
}  # fmt: skip
#: The input of each command that runs as a child of its own (the console script from its
#: start); the others of the command run one after the other in one child.
OWN_CHILD = {"device check": "fifo", "simulate": "fifo"}
#: simulate refusing a parameter file with an unknown name: its own CPU floor, run first in the
#: shared child, so that it pays the imports a child of its own would.
FLOOR = "unknown-name"


def _runs(tmp_path_factory, command: str) -> dict[str, tuple]:
    """(run, folder) of every hostile file of ``command``, each case in a folder of its own."""
    args, build, needles, _, _ = COMMANDS[command]
    base = tmp_path_factory.mktemp(command.replace(" ", "-"))
    files = build(base)
    inputs = {name: files[name] for name in needles}
    inputs |= {name: special(base, f"{name}.yaml") for name, special in
               corpus.SPECIAL_FILES.items()}  # fmt: skip
    if command == "simulate":
        inputs = {FLOOR: base / "unknown.yaml", **inputs}
        inputs[FLOOR].write_text("no_such_parameter: 1\n")
    folders = {name: base / f"case-{i}" for i, name in enumerate(inputs)}
    for folder in folders.values():
        folder.mkdir()
    own = OWN_CHILD[command]
    shared = [name for name in inputs if name != own]  # the floor first
    cases = [args(folders[name], inputs[name]) for name in shared]
    runs = dict(zip(shared, run_motorlab_cases(cases, timeout_s=HANG_S), strict=True))
    runs[own] = run_motorlab(*args(folders[own], inputs[own]), timeout_s=HANG_S)
    return {name: (run, folders[name]) for name, run in runs.items()}


@pytest.fixture(scope="module")
def device_checks(tmp_path_factory) -> dict[str, tuple]:
    return _runs(tmp_path_factory, "device check")


@pytest.fixture(scope="module")
def simulations(tmp_path_factory) -> dict[str, tuple]:
    return _runs(tmp_path_factory, "simulate")


@pytest.fixture(scope="module")
def simulate_cpu_s(simulations) -> float:
    """CPU of ``simulate`` refusing a parameter file with an unknown name (its own floor), s."""
    run, _ = simulations[FLOOR]
    assert run.returncode == 2 and "unknown phenomenological parameter" in run.stderr, run.stderr
    return run.cpu_s


def _assert_refused_by_simulate(run, *, needle: str, floor_cpu_s: float) -> None:
    print(run.describe(), f"(floor {floor_cpu_s:.2f} s)")
    assert not run.timed_out, f"hung: {run.describe()}"
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr[-2000:]
    assert lines[0].startswith("error: ") and needle in lines[0], lines[0]
    assert run.cpu_s < 2 * floor_cpu_s + EXTRA_CPU_S and run.wall_s < MAX_WALL_S, run.describe()
    assert run.peak_rss_mb < MAX_PEAK_MB, run.describe()


def test_every_case_has_a_needle():
    assert set(DEVICE_NEEDLES) == {*corpus.DEVICE_CONFIG_TEXTS, "billion-laughs", "oversize"}
    assert set(PARAMETER_NEEDLES) == {*corpus.PARAMETER_TEXTS, "billion-laughs", "oversize"}


@pytest.mark.parametrize(
    ("command", "name"), [(c, n) for c, spec in COMMANDS.items() for n in sorted(spec[2])]
)
def test_each_hostile_file_is_refused(request, command, name):
    _check(request, command, name, COMMANDS[command][2][name])


@pytest.mark.parametrize(
    ("command", "name"), [(c, n) for c in COMMANDS for n in sorted(corpus.SPECIAL_FILES)]
)
def test_a_path_that_is_not_a_regular_file_is_never_opened(request, command, name):
    what = COMMANDS[command][3]
    _check(request, command, name, f"expected a regular {what} file, found a")


def _check(request, command: str, name: str, needle: str) -> None:
    fixture = "simulations" if command == "simulate" else "device_checks"
    run, folder = request.getfixturevalue(fixture)[name]
    assert not (folder / COMMANDS[command][4]).exists()  # refused before anything was written
    if command == "simulate":
        floor = request.getfixturevalue("simulate_cpu_s")
        _assert_refused_by_simulate(run, needle=needle, floor_cpu_s=floor)
    else:
        _assert_refused(run, needle=needle)
