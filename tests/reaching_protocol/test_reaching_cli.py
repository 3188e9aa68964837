"""`motorlab protocol validate`, `show` and `schedule` on reaching protocols.

A user's process for one run of each (the rotation protocol's show, the bad protocol's
refusal, the schedule); ``main()`` in this process for the other checks of the same commands.
"""

from __future__ import annotations

import json

import pytest
from _cli import motorlab, motorlab_in_process
from _reaching import SHIPPED_REACHING, reaching_text

from motorlab.tasks import load_protocol


@pytest.mark.parametrize("path", SHIPPED_REACHING, ids=lambda p: p.stem)
def test_validate_reaching_protocol(path, capsys):
    result = motorlab_in_process("protocol", "validate", path, capsys=capsys)
    assert result.returncode == 0, result.stderr
    assert "ok — reaching protocol" in result.stdout and "trials" in result.stdout


def test_show_lists_phases_perturbations_and_catch_trials_with_units(capsys):
    path = next(p for p in SHIPPED_REACHING if p.stem == "reaching-curl-channel")
    result = motorlab_in_process("protocol", "show", path, capsys=capsys)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "8 directions" in out and "distance 0.1 m" in out
    assert "curl cw b = 15 N s/m" in out
    assert "channel (2000 N/m, 50 N s/m) p = 0.2" in out
    assert "null at trials 60, 120, 180, 230" in out
    assert "total" in out and "432" in out
    data = json.loads(motorlab_in_process("protocol", "show", path, "--json", capsys=capsys).stdout)
    assert [p["name"] for p in data["phases"]] == ["baseline", "curl", "washout"]
    assert data["phases"][1]["perturbation"] == {"kind": "curl", "b_n_s_per_m": 15.0,
                                                 "direction": "cw"}  # fmt: skip


def test_show_error_clamp_and_rotation():
    path = next(p for p in SHIPPED_REACHING if p.stem == "reaching-rotation")
    out = motorlab("protocol", "show", path).stdout
    assert "rotation 30 deg (ccw)" in out and "every trial: clamp" in out
    assert "a mouse will do" in out


def test_bad_reaching_protocol_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(reaching_text({("phases", 0, "catch", 0, "probability"): 2}))
    result = motorlab("protocol", "validate", bad)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "phases[0].catch[0].probability" in lines[0]
    assert "Traceback" not in result.stderr


def test_schedule_of_a_reaching_protocol_is_its_plan_and_refuses_a_seating(capsys):
    # protocol schedule goes through the protocol's task: a reaching plan has no seatings, so
    # --seating is refused in one line (main() in this process); without it the plan's phases
    # are listed (the command as a real process).
    result = motorlab_in_process("protocol", "schedule", SHIPPED_REACHING[0], "--participant",
                                 "P01", "--seating", "A", capsys=capsys)  # fmt: skip
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [
        "error: --seating: a reaching protocol has no seatings (one session per participant)"
    ]
    plan = motorlab("protocol", "schedule", SHIPPED_REACHING[0], "--participant", "P01")
    assert plan.returncode == 0, plan.stderr
    protocol = load_protocol(SHIPPED_REACHING[0])
    assert plan.stdout.splitlines()[0] == f"participant P01: {protocol.n_trials} reaches"
    for phase in protocol.phases:
        assert any(line.split()[:2] == [phase.name, str(phase.trials)]
                   for line in plan.stdout.splitlines())  # fmt: skip
