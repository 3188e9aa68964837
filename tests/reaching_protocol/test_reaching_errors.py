"""Bad reaching protocols: one line naming file:line, the field path, expected and found."""

from __future__ import annotations

import re

import pytest
from _reaching import DELETE, SMALL, reaching_text

from motorlab.errors import ProtocolError
from motorlab.tasks import loads_protocol

CHANNEL = {"type": "channel", "probability": 0.2, "stiffness_n_per_m": 2000,
           "damping_n_s_per_m": 50}  # fmt: skip
CURL = {"kind": "curl", "b_n_s_per_m": 15, "direction": "cw"}

# (id, changes to tests/data/protocols/reaching-small.yaml, field path, words of the message)
CASES = [
    ("clamp-in-curl-phase", {("phases", 1, "catch", 0): {"type": "clamp", "probability": 0.1}},
     "phases[1].catch[0].type", "expected channel or null in a curl phase"),
    ("probability-above-1", {("phases", 0, "catch", 0, "probability"): 1.5},
     "phases[0].catch[0].probability", "expected a number <= 1, found 1.5"),
    ("probability-below-0", {("phases", 0, "catch", 0, "probability"): -0.1},
     "phases[0].catch[0].probability", "expected a number >= 0"),
    ("position-beyond-phase", {("phases", 1, "catch", 1, "positions"): [5, 21]},
     "phases[1].catch[1].positions[1]", "expected a trial of the phase (1 to 20), found 21"),
    ("position-zero", {("phases", 1, "catch", 1, "positions"): [0]},
     "phases[1].catch[1].positions[0]", "expected a number >= 1"),
    ("position-twice", {("phases", 1, "catch", 1, "positions"): [5, 5]},
     "phases[1].catch[1].positions[1]", "trial 5 is already a catch trial"),
    ("channel-zero-stiffness", {("phases", 0, "catch", 0, "stiffness_n_per_m"): 0},
     "phases[0].catch[0].stiffness_n_per_m", "expected a number > 0, found 0"),
    ("channel-negative-stiffness", {("phases", 3, "clamp", "stiffness_n_per_m"): -100},
     "phases[3].clamp.stiffness_n_per_m", "expected a number > 0, found -100"),
    ("channel-without-damping", {("phases", 0, "catch", 0, "damping_n_s_per_m"): DELETE},
     "phases[0].catch[0]", "a channel needs damping_n_s_per_m"),
    ("stiffness-on-null", {("phases", 1, "catch", 1, "stiffness_n_per_m"): 100},
     "phases[1].catch[1].stiffness_n_per_m", "only with type: channel"),
    ("unknown-key", {("targets", "distanse_m"): 0.1},
     "targets.distanse_m", "unknown key 'distanse_m'; did you mean 'distance_m'"),
    ("unknown-phase-key", {("phases", 2, "trails"): 3},
     "phases[2].trails", "did you mean 'trials'"),
    ("unknown-task", {("task",): "reachin"}, "task", "did you mean 'reaching'"),
    ("unknown-phase-kind", {("phases", 1, "kind"): "exposur"},
     "phases[1].kind", "did you mean 'exposure'"),
    ("unknown-catch-type", {("phases", 0, "catch", 0, "type"): "chanel"},
     "phases[0].catch[0].type", "did you mean 'channel'"),
    ("bare-yaml-null", {("phases", 1, "catch", 1, "type"): None},
     "phases[1].catch[1].type", "write 'null' in quotes"),
    ("directions-text", {("targets", "directions"): "eight"},
     "targets.directions", "expected a whole number or a list, found the text 'eight'"),
    ("directions-bad-angle", {("targets", "directions"): [0, "north"]},
     "targets.directions[1]", "expected a number"),
    ("directions-zero", {("targets", "directions"): 0},
     "targets.directions", "expected a number >= 1, found 0"),
    ("direction-twice", {("targets", "directions"): [0, 90, 360]},
     "targets.directions[2]", "direction 360 deg is listed twice (also directions[0])"),
    ("first-direction-with-list", {("targets", "directions"): [0, 90],
                                   ("targets", "first_direction_deg"): 10},
     "targets.first_direction_deg", "only with a number of evenly spaced directions"),
    ("targets-overlap", {("targets", "start_radius_m"): 0.095},
     "targets.distance_m", "start and target do not overlap"),
    ("target-outside-workspace", {("targets", "distance_m"): 0.149},
     "targets.distance_m", "inside safety.workspace_limit_m"),
    ("missing-targets", {("targets",): DELETE}, "targets", "required field is missing"),
    ("go-delay-twice", {("timing", "go_delay_range_s"): [0.2, 0.4]},
     "timing.go_delay_range_s", "expected go_delay_s or go_delay_range_s, found both"),
    ("too-fast-not-below-too-slow", {("timing", "too_fast_s"): 0.7},
     "timing.too_fast_s", "expected less than too_slow_s (0.6 s), found 0.7 s"),
    ("too-slow-beyond-movement", {("timing", "too_slow_s"): 2.0},
     "timing.too_slow_s", "expected at most max_movement_s (1.5 s)"),
    ("speed-window-and-times", {("timing", "peak_speed_m_s"): [0.2, 0.5]},
     "timing.peak_speed_m_s", "found both"),
    ("curl-without-direction", {("phases", 1, "perturbation", "direction"): DELETE},
     "phases[1].perturbation", "needs direction: cw | ccw"),
    ("curl-b-and-matrix", {("phases", 1, "perturbation", "B"): [[0, 1], [-1, 0]]},
     "phases[1].perturbation.B", "expected either B or b_n_s_per_m with direction"),
    ("matrix-wrong-shape", {("phases", 1, "perturbation"): {"kind": "curl", "B": [[0, 1, 2], [-1, 0]]}},
     "phases[1].perturbation.B[0]", "at most 2 items"),
    ("angle-on-curl", {("phases", 1, "perturbation", "angle_deg"): 30},
     "phases[1].perturbation.angle_deg", "expected no angle_deg with kind: curl"),
    ("curl-in-baseline", {("phases", 0, "perturbation"): CURL},
     "phases[0].perturbation", "expected no perturbation in a baseline phase, found curl"),
    ("exposure-without-perturbation", {("phases", 1, "perturbation"): {"kind": "none"}},
     "phases[1].perturbation", "expected a curl or rotation perturbation"),
    ("counter-not-opposite", {("phases", 2, "perturbation", "direction"): "cw"},
     "phases[2].perturbation", "expected the opposite of exposure phase 'exposure' (clockwise)"),
    ("counter-other-kind", {("phases", 2, "perturbation"): {"kind": "rotation", "angle_deg": 30}},
     "phases[2].perturbation.kind", "expected the kind of exposure phase 'exposure' (curl)"),
    ("null-in-baseline", {("phases", 0, "catch", 0): {"type": "null", "probability": 0.1}},
     "phases[0].catch[0].type", "a null trial turns the perturbation off"),
    ("probability-and-positions", {("phases", 0, "catch", 0, "positions"): [1]},
     "phases[0].catch[0]", "expected either probability or positions, found both"),
    ("neither-probability-nor-positions", {("phases", 0, "catch", 0, "probability"): DELETE},
     "phases[0].catch[0]", "found neither"),
    ("probabilities-over-1", {("phases", 1, "catch", 1): {**CHANNEL, "probability": 0.9}},
     "phases[1].catch[1].probability", "sum to at most 1, found 1.1"),
    ("error-clamp-without-clamp", {("phases", 3, "clamp"): DELETE},
     "phases[3]", "an error_clamp phase needs clamp"),
    ("clamp-outside-error-clamp", {("phases", 4, "clamp"): {"type": "channel"}},
     "phases[4].clamp", "expected clamp only in error_clamp phases"),
    ("catch-in-error-clamp", {("phases", 3, "catch"): [CHANNEL]},
     "phases[3].catch", "expected no catch trials in an error_clamp phase"),
    ("visual-clamp-without-rotation", {("phases", 3, "clamp"): {"type": "clamp"}},
     "phases[3].clamp.type", "without a rotation phase"),
    ("duplicate-phase-name", {("phases", 4, "name"): "baseline"},
     "phases[4].name", "duplicate phase name 'baseline' (also phases[0])"),
    ("zero-trials", {("phases", 4, "trials"): 0}, "phases[4].trials", "expected a number > 0"),
    ("too-many-trials", {("phases", 4, "trials"): 9990},
     "phases", "at most 9999 trials"),
    ("display-above-haptic", {("rates",): {"haptic_hz": 500, "display_hz": 600}},
     "rates.display_hz", "expected at most the haptic rate"),
    ("force-unacknowledged", {("safety",): {"force_limit_n": 30}},
     "safety.force_limit_n", "high_force_acknowledged"),
]  # fmt: skip


def test_enough_kinds_of_bad_input():
    assert len(CASES) >= 6 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize(("changes", "path", "words"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])  # fmt: skip
def test_bad_reaching_protocol_gives_one_located_line(changes, path, words):
    text = reaching_text(changes)
    with pytest.raises(ProtocolError) as info:
        loads_protocol(text, filename="p.yaml", task=None)
    message = str(info.value)
    assert "\n" not in message
    assert re.match(rf"p\.yaml:\d+: {re.escape(path)}: ", message), message
    assert words in message, message


def test_error_names_the_line_of_the_field():
    text = SMALL.read_text().replace(
        '{type: "null", positions: [5, 10]}', '{type: "null", positions: [5, 30]}'
    )
    line = next(i for i, row in enumerate(text.splitlines(), 1) if "[5, 30]" in row)
    with pytest.raises(ProtocolError) as info:
        loads_protocol(text, filename="p.yaml", task="reaching")
    assert str(info.value).startswith(f"p.yaml:{line}: phases[1].catch[1].positions[1]: ")


def test_wrong_task_for_the_caller_names_the_task_line():
    text = SMALL.read_text()
    line = next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith("task:"))
    with pytest.raises(ProtocolError) as info:
        loads_protocol(text, filename="p.yaml", task="resonance")
    assert str(info.value).startswith(f"p.yaml:{line}: task: expected a resonance protocol")


def test_a_resonance_file_where_a_reaching_one_is_needed():
    text = (SMALL.parent / "minimal.yaml").read_text()
    with pytest.raises(ProtocolError) as info:
        loads_protocol(text, filename="p.yaml", task="reaching")
    assert "expected a reaching protocol here, found task 'resonance' (the default" in str(
        info.value
    )
