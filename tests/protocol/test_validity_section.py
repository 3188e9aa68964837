"""The resonance protocol's ``validity`` section: optional, with defaults; hostile values are
refused by ``motorlab protocol validate`` in one located line, exit 2."""

from __future__ import annotations

import pytest
from _cli import motorlab_here

from motorlab.protocol import loads_protocol
from motorlab.protocol.describe import shipped_protocol_path

SHIPPED = shipped_protocol_path().read_text()


def _with(section: str) -> str:
    return SHIPPED + f"\nvalidity: {section}\n"


def test_the_section_is_optional_and_its_defaults_are_documented():
    validity = loads_protocol(SHIPPED).validity
    assert validity.exclude is None
    assert validity.excluded_statuses == {"no_movement", "force_saturated", "catch_not_applied"}
    assert (validity.warn_excluded_fraction, validity.no_movement_rms_m, validity.saturated_s) == (
        0.2, 0.002, 0.25,
    )  # fmt: skip


def test_a_section_is_read():
    section = ("{exclude: [force_saturated], no_movement_rms_m: 0.0005, saturated_s: 1.5, "
               "warn_excluded_fraction: 0.1}")  # fmt: skip
    validity = loads_protocol(_with(section)).validity
    assert validity.excluded_statuses == {"force_saturated"}
    assert (validity.no_movement_rms_m, validity.saturated_s) == (0.0005, 1.5)
    assert validity.warn_excluded_fraction == 0.1
    assert loads_protocol(_with("{exclude: []}")).validity.excluded_statuses == frozenset()


@pytest.mark.parametrize(
    ("section", "expected"),
    [
        ("{exclude: [no_move]}", "validity.exclude[0]: expected 'no_movement', "),
        ("{exclude: [valid]}", "validity.exclude[0]: expected"),
        ("{exclude: [dropped]}", "validity.exclude[0]: expected"),
        ("{exclude: no_movement}", "validity.exclude: expected a list"),
        ("{no_movement_rms_m: 1e300}", "validity.no_movement_rms_m: expected a number <= 1"),
        ("{no_movement_rms_m: .nan}", "validity.no_movement_rms_m: expected a finite number"),
        ("{no_movement_rms_m: -0.001}", "validity.no_movement_rms_m: expected a number > 0"),
        ("{saturated_s: .inf}", "validity.saturated_s:"),
        ("{saturated_s: 1e300}", "validity.saturated_s: expected a number <= 120"),
        ("{warn_excluded_fraction: 1.5}", "validity.warn_excluded_fraction: expected a number"),
        ("{warn_excluded_fraction: lots}", "validity.warn_excluded_fraction: expected a number"),
        ("{exclude_statuses: [no_movement]}", "validity.exclude_statuses"),
        ("just words", "validity: expected a mapping"),
    ],
)
def test_hostile_sections_are_one_located_line_and_exit_2(tmp_path, capsys, section, expected):
    path = tmp_path / "p.yaml"
    path.write_text(_with(section))
    line = len(SHIPPED.splitlines()) + 2
    code, out, err = motorlab_here("protocol", "validate", path, capsys=capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"p.yaml:{line}: {expected}" in err, err
