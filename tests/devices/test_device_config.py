"""Device configuration files: validated like protocols, every error one located line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from motorlab.devices.config import AxisMapping, load_device_config
from motorlab.errors import DeviceConfigError

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = {
    "forcedimension": ROOT / "devices/omega3.yaml",
    "openhaptics": ROOT / "devices/touch.yaml",
}
GOOD = """\
format_version: 1
kind: forcedimension
axes: {x: "+y", y: "+z"}
centre_m: [0.0, 0.01, 0.0]
force_sign: 1
max_continuous_force_n: 12.0
gravity_compensation: true
position_scale: 1.0
"""

BAD = {
    # name: (text replaced -> by, the field the message must name, words it must contain)
    "scale": ("position_scale: 1.0", "position_scale: 2.0", "position_scale", "impedance"),
    "sign": ("force_sign: 1", "force_sign: 2", "force_sign", "1"),
    "same-axis": ('{x: "+y", y: "+z"}', '{x: "+y", y: "-y"}', "axes", "different"),
    "axis-name": ('{x: "+y", y: "+z"}', '{x: "y", y: "+z"}', "axes.x", "+x"),
    "limit-zero": ("max_continuous_force_n: 12.0", "max_continuous_force_n: 0", "max_continuous_force_n", "0"),
    "limit-nan": ("max_continuous_force_n: 12.0", "max_continuous_force_n: .nan", "max_continuous_force_n", "nan"),
    "centre-short": ("centre_m: [0.0, 0.01, 0.0]", "centre_m: [0.0, 0.01]", "centre_m", ""),
    "unknown-field": ("position_scale: 1.0", "position_scale: 1.0\nforce_scale: 2", "force_scale", ""),
    "version": ("format_version: 1", "format_version: 2", "format_version", "1"),
}  # fmt: skip


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "device.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("kind", sorted(SHIPPED))
def test_the_shipped_configurations_load(kind):
    config = load_device_config(SHIPPED[kind], kind=kind)
    assert config.kind == kind and config.position_scale == 1.0


@pytest.mark.parametrize("name", sorted(BAD))
def test_a_bad_field_is_one_line_naming_file_line_and_field(name, tmp_path):
    old, new, field, words = BAD[name]
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(DeviceConfigError) as caught:
        load_device_config(path)
    message = str(caught.value)
    assert "\n" not in message and str(path) in message and field in message, message
    assert words.lower() in message.lower(), message
    # the line number of the offending field (or the file's first line for a missing one)
    line = next(
        i
        for i, text in enumerate(GOOD.replace(old, new).splitlines(), 1)
        if field.split(".")[0] in text
    )
    assert f":{line}:" in message or ":1:" in message, message


def test_a_configuration_for_the_other_kind_is_refused(tmp_path):
    with pytest.raises(DeviceConfigError, match="kind: expected 'openhaptics'"):
        load_device_config(write(tmp_path, GOOD), kind="openhaptics")


def test_gravity_compensation_is_refused_for_openhaptics(tmp_path):
    text = GOOD.replace("kind: forcedimension", "kind: openhaptics")
    with pytest.raises(DeviceConfigError, match="gravity_compensation: expected false"):
        load_device_config(write(tmp_path, text), kind="openhaptics")


def test_the_mapping_renders_exactly_the_commanded_force_and_reads_the_centre(tmp_path):
    text = GOOD.replace('{x: "+y", y: "+z"}', '{x: "-z", y: "+x"}').replace(
        "force_sign: 1", "force_sign: -1"
    )
    mapping = AxisMapping.from_config(load_device_config(write(tmp_path, text)))
    assert mapping.force(0.3, -0.2) == [-0.2 * -1.0, 0.0, 0.3]  # -(-1) * 0.3 on z, -0.2 on x
    assert mapping.hand((0.01, 0.02, -0.03), (1.0, 2.0, 3.0)) == (0.03, -3.0, 0.01, 1.0)


def test_run_with_a_bad_configuration_exits_2_with_one_line_before_any_file(tmp_path):
    path = write(tmp_path, GOOD.replace("position_scale: 1.0", "position_scale: 0.5"))
    study = tmp_path / "study"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "HOME": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "run", str(ROOT / "tests/data/protocols/short.yaml"),
         "-p", "P01", "-s", "A", "--device", "forcedimension", "--device-config", str(path),
         "--data", str(study), "--headless"],
        capture_output=True, text=True, env=env, timeout=60, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "position_scale" in lines[0], done.stderr
    assert "Traceback" not in done.stderr and not study.exists()
