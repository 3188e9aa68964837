"""Systems at the edges of what a protocol accepts: undamped, huge or tiny parameters.

A value ``protocol validate`` accepts must never crash ``protocol show`` or ``protocol bode``;
a value it refuses is refused in one line naming file:line.  ``design equivalent`` refuses
scales that would print the same system twice, a copy of the nominal, or a system out of bounds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from _cli import motorlab_in_process, one_line_error

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
LOWEST = '  S1-G-lowest:    {m: 0.8, b: 2.4, k: 64, G: 0.128, label: "G lowest"}\n'
HIGHEST = '  S1-G-highest:   {m: 0.8, b: 2.4, k: 64, G: 0.512, label: "G highest"}\n'


def variant(folder: Path, name: str, **lines: str) -> Path:
    """The shipped protocol with S1-G-lowest (``lowest``) and S1-G-highest (``highest``) set."""
    text = SHIPPED.read_text()
    assert LOWEST in text and HIGHEST in text
    for old, new in ((LOWEST, lines.get("lowest")), (HIGHEST, lines.get("highest"))):
        if new is not None:
            text = text.replace(old, f"  {new}\n")
    path = folder / f"{name}.yaml"
    path.write_text(text)
    return path


def line_of(text: str, key: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if line.startswith(f"  {key}:"))


def no_infinity(constant: str):
    raise AssertionError(f"JSON must not hold {constant}")


def test_undamped_system_shows_infinite_gains_at_its_exact_peak(capsys, tmp_path):
    path = variant(tmp_path, "b0", lowest="S1-G-lowest: {m: 0.8, b: 0, k: 64, G: 0.128}")
    assert motorlab_in_process("protocol", "validate", path, capsys=capsys).returncode == 0

    out = motorlab_in_process("protocol", "show", path, "--seating", "S1", capsys=capsys)
    assert out.returncode == 0, out.stderr
    row = next(line for line in out.stdout.splitlines() if line.startswith("S1-G-lowest"))
    fields = row.split()
    # name m b k G fn zeta fd |X2/X1| pk |F/X1| pk |X2/X1|@fn |F/X1|@fn seatings
    assert fields[10:12] == ["inf", "inf"], row
    assert fields[2] == "0" and float(fields[6]) == 0.0

    # Reference from outside motorlab: scipy.signal's poles of X2/X1 = G k / (m s^2 + k) (b = 0,
    # docs/task.md §1).  Undamped, |X2/X1| is infinite at the pole +-j wn, so the peak frequency
    # is |pole| / 2 pi; a dense freqresp around it must put its largest sample next to it.
    m, k, G = 0.8, 64.0, 0.128
    tf = scipy.signal.TransferFunction([G * k], [m, 0.0, k])
    pole_hz = float(np.max(np.abs(tf.poles.imag))) / (2 * math.pi)
    f = np.linspace(0.5 * pole_hz, 1.5 * pole_hz, 20_001)
    _, response = scipy.signal.freqresp(tf, 2 * math.pi * f)
    assert abs(f[np.argmax(np.abs(response))] - pole_hz) <= f[1] - f[0]

    shown = json.loads(
        motorlab_in_process(
            "protocol", "show", path, "--seating", "S1", "--json", capsys=capsys
        ).stdout,
        parse_constant=no_infinity,  # bare Infinity / NaN is not JSON
    )
    lowest = next(r for r in shown if r["name"] == "S1-G-lowest")
    assert lowest["position_peak_hz"] == pytest.approx(pole_hz, rel=1e-12)
    assert lowest["fd_hz"] == pytest.approx(pole_hz, rel=1e-12)
    # JSON has no infinity: an infinite gain at fn is null (VirtualSystem.derived).
    assert lowest["position_gain_at_fn"] is None and lowest["impedance_gain_at_fn"] is None
    assert f"{lowest['position_peak_hz']:.4f}" == fields[8]

    bode = motorlab_in_process(
        "protocol", "bode", path, "--seating", "S1", "-o", tmp_path / "b0.png", capsys=capsys
    )
    assert bode.returncode == 0, bode.stderr
    assert (tmp_path / "b0.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("system", "message"),
    [
        ("{m: 0.8, b: 2.4, k: 1e308, G: 0.128}", "k: expected a number <= 1e+06, found 1e+308"),
        ("{m: 0.8, b: 1e300, k: 64, G: 0.128}", "b: expected a number <= 1e+06, found 1e+300"),
        ("{m: 1e-300, b: 2.4, k: 64, G: 0.128}", "m: expected a number >= 1e-06, found 1e-300"),
        ("{m: 0.8, b: 2.4, k: 64, G: 1e300}", "G: expected a number <= 1e+06, found 1e+300"),
        ("{m: 1e7, b: 2.4, k: 64, G: 0.128}", "m: expected a number <= 1e+06, found 10000000.0"),
        ("{m: 0.8, b: 2.4, k: 1e-7, G: 0.128}", "k: expected a number >= 1e-06, found 1e-07"),
        ("{m: true, b: 2.4, k: 64, G: 0.128}", "m: expected a number, found a boolean (true)"),
        ('{m: "0.8", b: 2.4, k: 64, G: 0.128}', "m: expected a number, found the text '0.8'"),
    ],
    ids=["k-1e308", "b-1e300", "m-1e-300", "G-1e300", "m-1e7", "k-1e-7", "m-true", "m-text"],
)
def test_extreme_or_mistyped_parameters_are_refused_in_one_line(capsys, tmp_path, system, message):
    path = variant(tmp_path, "extreme", lowest=f"S1-G-lowest: {system}")
    at = line_of(path.read_text(), "S1-G-lowest")
    for command in ("validate", "show"):
        error = one_line_error(motorlab_in_process("protocol", command, path, capsys=capsys))
        assert error.startswith(f"error: {path}:{at}: systems.S1-G-lowest.{message}"), error


def test_parameters_at_their_bounds_are_shown_without_a_crash(capsys, tmp_path):
    path = variant(
        tmp_path,
        "bounds",
        lowest="S1-G-lowest: {m: 1e-6, b: 0, k: 1e6, G: 1e6}",
        highest="S1-G-highest: {m: 1e6, b: 1e6, k: 1e-6, G: 1e-6}",
    )
    assert motorlab_in_process("protocol", "validate", path, capsys=capsys).returncode == 0
    out = motorlab_in_process("protocol", "show", path, "--seating", "S1", capsys=capsys)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: line.split() for line in out.stdout.splitlines()[4:9]}
    # fn = sqrt(k/m) / 2 pi = 1e6 / 2 pi Hz; undamped, so the gains at fn are infinite.
    assert float(rows["S1-G-lowest"][5]) == pytest.approx(1e6 / (2 * math.pi), rel=1e-4)
    assert rows["S1-G-lowest"][10:12] == ["inf", "inf"]
    # zeta = b / (2 sqrt(k m)) = 5e5: overdamped (no fd, no |F/X1| peak), finite gains.
    assert float(rows["S1-G-highest"][6]) == pytest.approx(5e5)
    assert rows["S1-G-highest"][7] == "none" and rows["S1-G-highest"][9] == "none"
    assert all(math.isfinite(float(v)) for v in rows["S1-G-highest"][10:12])
    shown = motorlab_in_process("protocol", "show", path, "--json", capsys=capsys)
    assert shown.returncode == 0, shown.stderr
    json.loads(shown.stdout, parse_constant=no_infinity)


@pytest.mark.parametrize(
    ("scales", "message"),
    [
        ("1,1,1", "a scale of 1 gives a copy of the nominal, found 1"),
        ("1.0000001", "a scale of 1 gives a copy of the nominal, found 1.0000001"),
        ("2,2.0000000001", "2 and 2.0000000001 name the same system (x2)"),
        ("0.5,2,0.5", "0.5 is given twice (x0.5)"),
        ("1e300", "high_nominal-imp-x1e+300 would have m = 8e+299, outside 1e-06 to 1e+06"),
    ],
    ids=["ones", "rounds-to-one", "rounds-to-same", "repeated", "out-of-bounds"],
)
def test_design_equivalent_refuses_scales_that_name_no_new_system(capsys, scales, message):
    done = motorlab_in_process(
        "design", "equivalent", "--from", "high_nominal", "--keep", "position",
        "--scales", scales, capsys=capsys,
    )  # fmt: skip
    assert one_line_error(done).startswith(f"error: --scales: {message}"), done.stderr
    assert done.stdout == ""
