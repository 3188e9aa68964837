"""Device configuration files: validated like protocols, every error one located line."""

from __future__ import annotations

from pathlib import Path

import pytest

from motorlab.devices.config import AxisMapping, load_device_config
from motorlab.errors import DeviceConfigError

from .._cli import motorlab_here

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
    # Loosely typed values (the old loader took true as a 1 N limit, 1e300 N s/m of damping,
    # which passes the channel passivity check for any channel, and 1200 N for a typo of 12.0).
    "limit-true": ("max_continuous_force_n: 12.0", "max_continuous_force_n: true", "max_continuous_force_n", "found a boolean"),
    "limit-text": ("max_continuous_force_n: 12.0", "max_continuous_force_n: '12'", "max_continuous_force_n", "expected a number"),
    "limit-typo-1200": ("max_continuous_force_n: 12.0", "max_continuous_force_n: 1200", "max_continuous_force_n", "<= 100"),
    "limit-30-unacknowledged": ("max_continuous_force_n: 12.0", "max_continuous_force_n: 30", "max_continuous_force_n", "unless high_force_acknowledged: true"),
    "limit-1000-acknowledged": ("max_continuous_force_n: 12.0", "max_continuous_force_n: 1000\nhigh_force_acknowledged: true", "max_continuous_force_n", "<= 100"),
    "acknowledged-text": ("max_continuous_force_n: 12.0", "max_continuous_force_n: 30\nhigh_force_acknowledged: 'yes'", "high_force_acknowledged", "true or false"),
    "damping-1e300": ("position_scale: 1.0", "position_scale: 1.0\ndamping_n_s_per_m: 1e300", "damping_n_s_per_m", "<= 20"),
    "damping-true": ("position_scale: 1.0", "position_scale: 1.0\ndamping_n_s_per_m: true", "damping_n_s_per_m", "found a boolean"),
    "damping-inf": ("position_scale: 1.0", "position_scale: 1.0\ndamping_n_s_per_m: .inf", "damping_n_s_per_m", "finite"),
    "sign-true": ("force_sign: 1", "force_sign: true", "force_sign", "1 or -1"),
    "sign-float": ("force_sign: 1", "force_sign: -1.0", "force_sign", "whole number"),
    "version-true": ("format_version: 1", "format_version: true", "format_version", "whole number"),
    "gravity-yes": ("gravity_compensation: true", "gravity_compensation: 'yes'", "gravity_compensation", "true or false"),
    "gravity-one": ("gravity_compensation: true", "gravity_compensation: 1", "gravity_compensation", "true or false"),
    "scale-true": ("position_scale: 1.0", "position_scale: true", "position_scale", "found a boolean"),
    "centre-far": ("centre_m: [0.0, 0.01, 0.0]", "centre_m: [0.0, 1e9, 0.0]", "centre_m[1]", "<= 1"),
    "centre-nan": ("centre_m: [0.0, 0.01, 0.0]", "centre_m: [0.0, .nan, 0.0]", "centre_m[1]", "finite"),
    "centre-bool": ("centre_m: [0.0, 0.01, 0.0]", "centre_m: [0.0, false, 0.0]", "centre_m[1]", "found a boolean"),
    "description-long": ("format_version: 1", "format_version: 1\ndescription: " + "x" * 300, "description", "at most 200"),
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
        if field.split(".")[0].split("[")[0] in text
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


BAD_FOR_RUN = {
    # name: (make the --device-config file, words of the one line)
    "scale": (lambda tmp: write(tmp, GOOD.replace("position_scale: 1.0", "position_scale: 0.5")),
              "position_scale"),
    "limit-true": (lambda tmp: write(tmp, GOOD.replace("max_continuous_force_n: 12.0",
                                                       "max_continuous_force_n: true")),
                   "max_continuous_force_n: expected a number, found a boolean"),
    # before: a FIFO blocked run for ever, /dev/zero was read whole
    "fifo": (lambda tmp: _special(tmp, "fifo"), "found a FIFO"),
    "dev-zero": (lambda tmp: _special(tmp, "dev-zero"), "found a character device"),
}  # fmt: skip


def _special(tmp_path: Path, name: str) -> Path:
    from hostile import corpus

    return corpus.SPECIAL_FILES[name](tmp_path, "device.yaml")


@pytest.mark.parametrize("name", sorted(BAD_FOR_RUN))
def test_run_with_a_bad_configuration_exits_2_with_one_line_before_any_file(
    tmp_path, name, monkeypatch, capsys
):
    # main() in this process: refusals before anything starts (the same command runs as a
    # process in test_vendor_adapters.py); a FIFO that blocked would fail it at the timeout
    make, words = BAD_FOR_RUN[name]
    path = make(tmp_path)
    study = tmp_path / "study"
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("HOME", str(tmp_path))
    code, out, err = motorlab_here(
        "run", ROOT / "tests/data/protocols/short.yaml", "-p", "P01", "-s", "A", "--device",
        "forcedimension", "--device-config", path, "--data", study, "--headless",
        capsys=capsys, timeout_s=60,
    )  # fmt: skip
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], err
    assert "Traceback" not in err and not study.exists()


def test_a_force_limit_above_20_n_loads_only_when_acknowledged(tmp_path):
    # The protocol's rule (safety.high_force_acknowledged), for the device's own limit; the
    # 20 N is motorlab.limits.HIGH_FORCE_N.
    text = GOOD.replace("max_continuous_force_n: 12.0", "max_continuous_force_n: 20.0")
    assert load_device_config(write(tmp_path, text)).max_continuous_force_n == 20.0
    text = GOOD.replace("max_continuous_force_n: 12.0",
                        "max_continuous_force_n: 30\nhigh_force_acknowledged: true")  # fmt: skip
    config = load_device_config(write(tmp_path, text))
    assert config.max_continuous_force_n == 30.0 and config.high_force_acknowledged is True


def test_a_configuration_built_in_code_obeys_the_same_rules():
    from pydantic import ValidationError

    from motorlab.devices.config import DeviceConfig

    fields = {"format_version": 1, "kind": "forcedimension", "axes": {"x": "+y", "y": "+z"}}
    for bad in ({"max_continuous_force_n": 1000.0}, {"max_continuous_force_n": True},
                {"max_continuous_force_n": 12.0, "damping_n_s_per_m": 1e300}):  # fmt: skip
        with pytest.raises(ValidationError):
            DeviceConfig(**fields, **bad)


def test_the_configuration_records_the_sha256_of_the_bytes_it_was_read_from(tmp_path):
    import hashlib

    path = write(tmp_path, GOOD)
    assert load_device_config(path).sha256 == hashlib.sha256(GOOD.encode()).hexdigest()


@pytest.mark.parametrize("special", ["fifo", "dev-zero", "folder"])
def test_a_path_that_is_not_a_regular_file_is_never_read(tmp_path, special):
    # Before: /dev/zero was read whole (the process grew to gigabytes) and a FIFO blocked.
    from hostile import corpus

    path = corpus.SPECIAL_FILES[special](tmp_path, "device.yaml")
    with pytest.raises(DeviceConfigError, match="expected a regular device configuration file"):
        load_device_config(path)


def test_an_oversize_configuration_is_refused_before_it_is_read(tmp_path):
    from motorlab.limits import MAX_DEVICE_FILE_BYTES

    path = write(tmp_path, GOOD + "#" * MAX_DEVICE_FILE_BYTES + "\n")
    with pytest.raises(DeviceConfigError) as caught:
        load_device_config(path)
    message = str(caught.value)
    assert f"at most {MAX_DEVICE_FILE_BYTES} bytes, found {path.stat().st_size} bytes" in message
