"""The tracking protocol: shipped files, other designs, and hostile files refused in one line.

The refusals run through the ``motorlab`` command in a child whose own CPU time and peak memory
are measured (``tests/hostile/harness.py``): exit 2, one located ``error: FILE:LINE: field:``
line, no traceback, bounded CPU and memory.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hostile.harness import run_motorlab, run_motorlab_cases

from motorlab.errors import ProtocolError
from motorlab.tasks import loads_protocol

ROOT = Path(__file__).resolve().parents[3]
MAX_CPU_S = 5.0
MAX_PEAK_MB = 300.0

BASE = """\
format_version: 1
task: tracking
name: t
seed: 3
trial_s: {trial_s}
target:
  period_s: {period_s}
  lead_in_s: {lead_in_s}
  x_frequencies_hz: {xs}
  y_frequencies_hz: {ys}
  {amps}
phases:
  - {{name: baseline, trials: 2, plant: {{kind: direct}}}}
  - {{name: exposure, trials: 3, plant: {plant}}}
rates: {{haptic_hz: 500, display_hz: 60}}
"""


def text(**over) -> str:
    fields = {"trial_s": 30.0, "period_s": 20.0, "lead_in_s": 10.0,
              "xs": "[0.25, 0.55, 0.85]", "ys": "[0.35, 0.65, 0.95]",
              "amps": "peak_speed_m_s: 0.2", "plant": "{kind: rotation, angle_deg: 45}"}  # fmt: skip
    fields.update(over)
    return BASE.format(**fields)


def load(doc: str):
    return loads_protocol(doc, filename="p.yaml")


@pytest.mark.parametrize("name", ["tracking-rotation", "tracking-system"])
def test_the_shipped_protocols_load(name):
    from motorlab.tasks import load_protocol

    p = load_protocol(ROOT / "protocols" / f"{name}.yaml")
    assert p.task == "tracking" and p.periods == 1
    assert p.uses_force == (name == "tracking-system")


def test_other_designs_load_with_their_own_numbers():
    from motorlab.tasks.tracking.protocol import target_amplitudes

    # another period, three analysed periods, a 1-D target, amplitudes per frequency
    p = load(text(period_s=8.0, lead_in_s=4.0, trial_s=28.0, xs="[0.375, 0.625, 0.875]",
                  ys="[]", amps="x_amplitudes_m: [0.02, 0.01, 0.005]",
                  plant="{kind: system, m: 1.0, b: 4.0, k: 50.0}"))  # fmt: skip
    assert p.periods == 3 and not p.planar
    assert target_amplitudes(p) == ((0.02, 0.01, 0.005), ())
    # the speed rule: amplitude c / f with the peak speeds summing to the bound per axis
    q = load(text(amps="peak_speed_m_s: 0.3"))
    x_amp, y_amp = target_amplitudes(q)
    for amps, freqs in ((x_amp, (0.25, 0.55, 0.85)), (y_amp, (0.35, 0.65, 0.95))):
        assert math.isclose(sum(2 * math.pi * f * a for f, a in zip(freqs, amps, strict=True)), 0.3)
    # a mirror phase, y frequencies first
    m = load(text(xs="[0.35, 0.65]", ys="[0.25, 0.55]", plant="{kind: mirror, axis_deg: 90}"))
    assert m.phases[1].plant.kind == "mirror"


REFUSED = {
    "same frequency on both axes": (
        dict(ys="[0.25, 0.65, 0.95]"), "target.y_frequencies_hz[0]", "the same frequency as"),
    "a harmonic": (dict(xs="[0.25, 0.5, 0.85]", ys="[0.35, 0.65, 0.95]"),
                   "target.x_frequencies_hz[1]", "a harmonic of"),
    "1e9 Hz": (dict(xs="[0.25, 0.55, 1e9]"), "target.x_frequencies_hz[2]", "at most 7.5 Hz"),
    "not a whole multiple": (dict(xs="[0.25, 0.56, 0.85]"), "target.x_frequencies_hz[1]",
                             "whole multiple of the base frequency"),
    "NaN amplitude": (dict(amps="x_amplitudes_m: [0.01, .nan, 0.01]\n  y_amplitudes_m: "
                            "[0.01, 0.01, 0.01]"), "target.x_amplitudes_m[1]", "finite"),
    "zero-length trial": (dict(trial_s=0), "trial_s", None),
    "a trial without a whole period": (dict(trial_s=25.0), "trial_s", "whole number"),
    "a short lead-in": (dict(lead_in_s=2.0, trial_s=22.0), "target.lead_in_s",
                        "one period of the lowest frequency (0.25 Hz: 4 s)"),
    "not interleaved": (dict(xs="[0.25, 0.35, 0.85]", ys="[0.55, 0.65, 0.95]"),
                        "target.x_frequencies_hz", "interleave"),
    "unordered": (dict(xs="[0.55, 0.25, 0.85]"), "target.x_frequencies_hz[1]",
                  "increasing order"),
    "amplitudes and the speed rule": (dict(amps="peak_speed_m_s: 0.2\n  x_amplitudes_m: "
                                           "[0.01, 0.01, 0.01]"), "target.x_amplitudes_m",
                                      "not both"),
    "a target beyond the workspace": (dict(amps="x_amplitudes_m: [0.1, 0.1, 0.1]\n  "
                                           "y_amplitudes_m: [0.01, 0.01, 0.01]"), "target",
                                      "beyond safety.workspace_limit_m"),
    "a rotation of a 1-D target": (dict(ys="[]"), "phases[1].plant.kind", "planar target"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_a_bad_design_is_refused_in_one_located_line(case):
    over, where, needle = REFUSED[case]
    with pytest.raises(ProtocolError) as info:
        load(text(**over))
    message = str(info.value)
    assert "\n" not in message
    assert re.match(rf"p\.yaml:\d+: {re.escape(where)}", message), message
    if needle:
        assert needle in message, message


#: The hostile documents the command refuses: id -> (document, what the line names).  The
#: first runs as a child of its own, the others one after the other in one child
#: (:func:`hostile.harness.run_motorlab_cases`), each with its own figures.
HOSTILE = {
    "colliding": (text(ys="[0.25, 0.65, 0.95]"), "collides with"),
    "1e9 Hz": (text(xs="[0.25, 0.55, 1000000000.0]"), "at most 7.5 Hz"),
    "NaN amplitude": (text(amps="x_amplitudes_m: [0.01, .nan, 0.01]\n  y_amplitudes_m: "
                                "[0.01, 0.01, 0.01]"), "x_amplitudes_m"),
    "zero-length trial": (text(trial_s=0), "trial_s"),
    "100 components": (text(xs="[" + ", ".join(["0.05"] * 100) + "]"), "x_frequencies_hz"),
    # 1e6 components are 2 MB of YAML: over the protocol size bound, refused unread.
    "1e6 components": (text(xs="[" + ",".join(["1"] * 1_000_000) + "]"),
                       "at most 1000000 bytes"),
    # 200 000 fit in the size bound; the node bound of the parser refuses them
    "2e5 components": (text(xs="[" + ",".join(["1"] * 200_000) + "]"), ""),
}  # fmt: skip


@pytest.fixture(scope="module")
def refusals(tmp_path_factory):
    """(path, run) of ``motorlab protocol validate`` on each :data:`HOSTILE` document."""
    folder = tmp_path_factory.mktemp("hostile-protocols")
    paths = {}
    for i, (name, (doc, _)) in enumerate(HOSTILE.items()):
        paths[name] = folder / f"hostile-{i}.yaml"
        paths[name].write_text(doc)
    own, *shared = HOSTILE
    runs = {own: run_motorlab("protocol", "validate", paths[own], timeout_s=120)}
    cases = [("protocol", "validate", paths[name]) for name in shared]
    runs |= dict(zip(shared, run_motorlab_cases(cases, timeout_s=240), strict=True))
    return {name: (paths[name], runs[name]) for name in HOSTILE}


def _refused_by_the_command(refusals, name: str):
    path, run = refusals[name]
    needle = HOSTILE[name][1]
    print(run.describe())
    lines = run.stderr.strip().splitlines()
    assert not run.timed_out and run.returncode == 2, run.stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr[-2000:]
    assert lines[0].startswith(f"error: {path}") and needle in lines[0], lines[0]
    assert run.cpu_s < MAX_CPU_S and run.peak_rss_mb < MAX_PEAK_MB, run.describe()


#: The documents of the test of the component count's bounds.
COUNTS = ("1e6 components", "2e5 components")


@pytest.mark.parametrize("name", [name for name in HOSTILE if name not in COUNTS])
def test_hostile_protocols_exit_2_in_one_line_with_bounded_cpu_and_memory(refusals, name):
    _refused_by_the_command(refusals, name)


def test_a_million_components_are_refused_before_they_are_parsed(refusals):
    for name in COUNTS:
        _refused_by_the_command(refusals, name)
