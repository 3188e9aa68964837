"""`motorlab protocol schedule` and `motorlab protocol bode` for tracking protocols, with two
protocols other than the shipped ones: a planar one with two system plants, a static one.

The reference frequency responses are scipy's ``signal.freqs`` of X2/X1 = G (b s + k) /
(m s^2 + b s + k) (motorlab's resonance engine, SPEC), not the code under test (python-control).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _cli import motorlab_here
from scipy import signal

# Planar, given amplitudes; T = 4 s (base 0.25 Hz), 2 periods analysed after a 2 s lead-in;
# two system plants (the second with G 2 and lighter damping) between direct phases.
SYSTEMS = """\
format_version: 1
task: tracking
name: two-systems
seed: 3
trial_s: 10.0
target:
  period_s: 4.0
  lead_in_s: 2.0
  x_frequencies_hz: [0.5, 1.25, 2.75]
  y_frequencies_hz: [0.75, 1.75, 3.25]
  x_amplitudes_m: [0.03, 0.012, 0.005]
  y_amplitudes_m: [0.02, 0.01, 0.004]
phases:
  - {name: baseline, trials: 2, plant: {kind: direct}}
  - {name: stiff, trials: 3, plant: {kind: system, m: 0.5, b: 4.0, k: 80.0}}
  - {name: soft, trials: 2, plant: {kind: system, m: 1.2, b: 2.0, k: 30.0, G: 2.0}}
  - {name: washout, trials: 1, plant: {kind: direct}}
rates: {haptic_hz: 1000, display_hz: 60}
"""

# One axis of the static kind, the speed rule for amplitudes.
STATIC = """\
format_version: 1
task: tracking
name: static-only
trial_s: 6.0
target:
  period_s: 5.0
  lead_in_s: 1.0
  x_frequencies_hz: [1.4, 2.2]
  y_frequencies_hz: [1.8, 2.6]
  peak_speed_m_s: 0.12
phases:
  - {name: baseline, trials: 1, plant: {kind: direct}}
  - {name: rotated, trials: 2, plant: {kind: rotation, angle_deg: 90}}
  - {name: mirrored, trials: 1, plant: {kind: mirror, axis_deg: 45}}
"""


@pytest.fixture
def protocols(tmp_path):
    (tmp_path / "systems.yaml").write_text(SYSTEMS)
    (tmp_path / "static.yaml").write_text(STATIC)
    return tmp_path / "systems.yaml", tmp_path / "static.yaml"


def reference(m, b, k, G, f_hz):
    _, h = signal.freqs([G * b, G * k], [m, b, k], worN=2 * np.pi * np.asarray(f_hz))
    return h


def test_the_schedule_lists_phases_plants_and_the_excited_frequencies(protocols, capsys):
    systems, _ = protocols
    code, out, err = motorlab_here("protocol", "schedule", systems, "--participant", "P02",
                                   "--json", capsys=capsys)  # fmt: skip
    assert code == 0, err
    info = json.loads(out)
    assert (info["period_s"], info["lead_in_s"], info["periods"], info["base_hz"]) == (
        4.0,
        2.0,
        2,
        0.25,
    )
    freqs = info["frequencies"]
    assert [(e["axis"], e["hz"], e["multiple"]) for e in freqs] == [
        ("x", 0.5, 2), ("x", 1.25, 5), ("x", 2.75, 11),
        ("y", 0.75, 3), ("y", 1.75, 7), ("y", 3.25, 13)]  # fmt: skip
    assert [e["amplitude_m"] for e in freqs] == [0.03, 0.012, 0.005, 0.02, 0.01, 0.004]
    np.testing.assert_allclose(
        [e["period_s"] for e in freqs], 1 / np.array([e["hz"] for e in freqs])
    )
    phases = info["phases"]
    assert [(p["name"], p["trials"], p["first_run"], p["plant"]["kind"]) for p in phases] == [
        ("baseline", 2, 1, "direct"), ("stiff", 3, 3, "system"), ("soft", 2, 6, "system"),
        ("washout", 1, 8, "direct")]  # fmt: skip
    f = [e["hz"] for e in freqs]
    for phase, (m, b, k, G) in (
        (phases[1], (0.5, 4.0, 80.0, 1.0)),
        (phases[2], (1.2, 2.0, 30.0, 2.0)),
    ):
        h = reference(m, b, k, G, f)
        got = phase["response"]
        assert [r["hz"] for r in got] == f
        np.testing.assert_allclose([r["gain"] for r in got], np.abs(h), rtol=1e-9)
        np.testing.assert_allclose(
            [r["phase_deg"] for r in got], np.degrees(np.angle(h)), atol=1e-7
        )
    assert phases[0]["response"] is None and phases[3]["response"] is None
    trials = info["trials"]
    assert [t["run"] for t in trials] == list(range(1, 9))
    assert [t["phase"] for t in trials] == ["baseline"] * 2 + ["stiff"] * 3 + ["soft"] * 2 + [
        "washout"
    ]
    assert all(len(t["x_phases_rad"]) == 3 and len(t["y_phases_rad"]) == 3 for t in trials)
    assert all(
        -math.pi <= v <= math.pi for t in trials for v in t["x_phases_rad"] + t["y_phases_rad"]
    )
    # the target's phases are the participant's and the seed's: another seed, other phases
    code, other, _ = motorlab_here("protocol", "schedule", systems, "--participant", "P02",
                                   "--seed", "1", "--json", capsys=capsys)  # fmt: skip
    assert code == 0 and json.loads(other)["trials"][0]["x_phases_rad"] != trials[0]["x_phases_rad"]

    code, text, err = motorlab_here("protocol", "schedule", systems, "--participant", "P02",
                                    capsys=capsys)  # fmt: skip
    assert code == 0, err
    assert "8 trials of 10 s at 1000 Hz" in text and "T 4 s (base 0.25 Hz), lead-in 2 s" in text
    assert "x excited: 0.5 Hz (2/T, 30.0 mm, period 2 s)" in text
    assert "stiff" in text and "m 0.5 kg, b 4 N s/m, k 80 N/m, G 1" in text
    gain = abs(reference(1.2, 2.0, 30.0, 2.0, [3.25])[0])
    assert f"3.25 Hz {gain:.3f}" in text


def test_the_static_schedule_names_each_plant_matrix(protocols, capsys):
    _, static = protocols
    code, text, err = motorlab_here("protocol", "schedule", static, "--participant", "P01",
                                    capsys=capsys)  # fmt: skip
    assert code == 0, err
    # the speed rule: A_i = v / (2 pi n f_i), two components per axis
    a = 0.12 / (2 * math.pi * 2 * 1.4)
    assert f"1.4 Hz (7/T, {a * 1e3:.1f} mm" in text
    assert "rotation 90 deg: static, matrix [[0.000, -1.000], [1.000, 0.000]]" in text
    # reflection about the 45-degree line swaps x and y
    assert "mirror about 45 deg: static, matrix [[0.000, 1.000], [1.000, -0.000]]" in text
    assert "direct: static, gain 1" in text and "X2/X1" not in text


def test_bode_plots_the_system_plants_and_refuses_static_ones_in_one_line(
    protocols, tmp_path, capsys
):
    systems, static = protocols
    out = tmp_path / "figs" / "bode.png"
    code, said, err = motorlab_here("protocol", "bode", systems, "-o", out, capsys=capsys)
    assert code == 0, err
    assert said.strip() == f"wrote {out}"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    code, _, err = motorlab_here(
        "protocol", "bode", systems, "-o", tmp_path / "bode.svg", capsys=capsys
    )
    assert code == 0, err
    svg = (tmp_path / "bode.svg").read_text()
    assert "stiff: system" in svg and "soft: system" in svg and "excited on y" in svg

    for args, message in [
        ((static, "-o", tmp_path / "s.png"), "static plants only"),
        ((systems, "-o", tmp_path / "b.txt"), "expected a .png, .svg or .pdf"),
        ((systems, "--seating", "S1", "-o", tmp_path / "c.png"), "has no seatings"),
    ]:
        code, _, err = motorlab_here("protocol", "bode", *args, capsys=capsys)
        assert code == 2, err
        assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not (tmp_path / "s.png").exists() and not (tmp_path / "c.png").exists()
    code, _, err = motorlab_here("protocol", "schedule", systems, "--participant", "P1",
                                 "--seating", "S1", capsys=capsys)  # fmt: skip
    assert code == 2 and "has no seatings" in err
    for hostile in ("", "../P1", "P 1", "x" * 65):  # an id that could not name a folder
        code, out, err = motorlab_here("protocol", "schedule", systems, "--participant", hostile,
                                       capsys=capsys)  # fmt: skip
        assert code == 2 and not out and len(err.strip().splitlines()) == 1, (hostile, err)
        assert "participant id" in err


def test_a_resonance_bode_without_its_seating_is_one_line(tmp_path, capsys):
    # --seating is optional on the command line (tracking protocols have none); a resonance
    # protocol still needs it.
    from tasks.tracking.test_run_cli import TESTS

    short = TESTS / "data" / "protocols" / "short.yaml"
    code, _, err = motorlab_here("protocol", "bode", short, "-o", tmp_path / "r.png", capsys=capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--seating" in err, err
