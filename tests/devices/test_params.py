"""Participant-model parameters from YAML (`motorlab simulate --params`)."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

from motorlab.devices.params import load_model_params
from motorlab.errors import DeviceError

from .._cli import motorlab_here

ROOT = Path(__file__).resolve().parents[2]


def test_values_override_the_defaults(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("tau_ref_per_s: 1.5\ntau_alpha: 0\ntau_by_label: {G lowest: 3.0}\n")
    params = load_model_params(path, "phenomenological")
    assert params.tau_ref_per_s == 1.5 and params.tau_alpha == 0
    assert params.tau_by_label == (("G lowest", 3.0),)
    assert params.amplitude_m == 0.04  # untouched default


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("tau_ref_per_sec: 1.5\n", "did you mean 'tau_ref_per_s'"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("tau_by_label: {G lowest: -1}\n", "tau_by_label"),
        ("tau_ref_per_s: [\n", "YAML syntax error"),
    ],
)
def test_bad_files_are_refused_with_a_reason(tmp_path, text, message):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(DeviceError, match=message):
        load_model_params(path, "phenomenological")


def test_simulate_uses_the_parameters(tmp_path, capsys):
    params = tmp_path / "p.yaml"
    # one adaptation rate for everybody: no effect, no spread
    params.write_text("tau_ref_per_s: 1.25\ntau_alpha: 0\ntau_sd_between: 0\n"
                      "tau_sd_system: 0\ntau_sd_trial: 0\n")  # fmt: skip
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "motorlab.cli.main", "simulate",
           str(ROOT / "protocols/erdogan2014-resonance.yaml"), "-n", "1", "--out", str(out),
           "--seating", "S1", "--blocks", "1", "--params", str(params)]  # fmt: skip
    # main() in this process: the command runs as a process in tests/session
    code, _, err = motorlab_here(*cmd[3:], capsys=capsys)
    assert code == 0, err
    with open(out / "truth.csv", newline="") as fh:
        taus = {float(r["tau_per_s"]) for r in csv.DictReader(fh) if r["kind"] == "catch"}
    assert taus == {1.25}
    params.write_text("tau_ref: 1\n")
    # refused before anything is simulated
    code, _, err = motorlab_here(*cmd[3:8], str(tmp_path / "s2"), *cmd[9:], capsys=capsys)
    assert code == 2 and "unknown phenomenological parameter" in err, err
    assert not (tmp_path / "s2").exists()


LOOSE = {
    # (model, file text, words the one-line message must hold).  The old loader took each of
    # the first five: an amplitude of true (1 m), a rate written as text, an exponent of 1e300
    # (tau = ratio ** -1e300: 0 or an OverflowError), true for a stiffness, 1 for a flag.
    "amplitude-true": ("phenomenological", "amplitude_m: true\n", ":1: amplitude_m: expected a number, found a boolean (true)"),
    "rate-text": ("phenomenological", "tau_ref_per_s: '2'\n", ":1: tau_ref_per_s: expected a number, found the text '2'"),
    "exponent-1e300": ("phenomenological", "tau_ref_per_s: 1.5\ntau_alpha: 1e300\n", ":2: tau_alpha: expected a number <= 100"),
    "stiffness-true": ("reaching", "limb_stiffness_n_per_m: true\n", ":1: limb_stiffness_n_per_m: expected a number, found a boolean"),
    "flag-one": ("adaptive", "carry_over: 1\n", ":1: carry_over: expected true or false, found the number 1"),
    "amplitude-2-m": ("phenomenological", "amplitude_m: 2.0\n", ":1: amplitude_m: expected a number <= 1"),
    "duration-1e9": ("reaching", "reach_duration_s: 1e9\n", ":1: reach_duration_s: expected a number <= 120"),
    "label-rate-1e300": ("phenomenological", "tau_by_label: {G lowest: 1e300}\n", "tau_by_label.G lowest: expected a number <= 1000"),
    "label-bool": ("phenomenological", "tau_by_label: {G lowest: true}\n", "tau_by_label.G lowest: expected a number, found a boolean"),
    "infinite": ("adaptive", "amplitude_m: .inf\n", ":1: amplitude_m: expected a finite number"),
    "target-number": ("phenomenological", "l0_target: 5\n", ":1: l0_target: expected text, found the number 5"),
    "null-number": ("reaching", "a_fast: null\n", ":1: a_fast: expected a number, found nothing"),
    "model-refuses": ("reaching", "a_fast: 0.5\na_slow: 0.4\n", "p.yaml:"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(LOOSE))
def test_loosely_typed_or_implausible_values_are_refused_in_one_located_line(tmp_path, name):
    model, text, words = LOOSE[name]
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(DeviceError) as caught:
        _load(path, model)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path)), message
    assert words in message, message


def _every_model():
    """Every simulated-participant model of every installed task, with its task."""
    from motorlab.tasks import get_task, installed

    return [(get_task(name), model) for name in installed() for model in get_task(name).models]


def _load(path, model):
    """``--params`` as ``motorlab simulate`` reads it: through the task whose model it is."""
    task = next(task for task, name in _every_model() if name == model)
    return task.load_model_params(path, model)


def test_every_parameter_of_every_model_has_a_strict_type_and_a_bound():
    import dataclasses

    from motorlab.devices.params import file_model, magnitude_bound

    for task, model in _every_model():
        cls = task.model_params_class(model)
        file_model(cls)  # raises TypeError for an annotation without a strict type
        defaults = cls()
        for item in dataclasses.fields(cls):
            value = getattr(defaults, item.name)
            numbers = [v for _, v in value] if isinstance(value, tuple) else [value]
            for number in numbers:
                if isinstance(number, float):  # the defaults lie well inside the bounds
                    assert abs(number) <= magnitude_bound(item.name) / 10, (model, item.name)


def test_a_file_of_comments_only_keeps_every_default(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("# tau_ref_per_s: 1.5\n\n# tau_alpha: 0\n")
    from motorlab.devices.phenomenological import PhenomenologicalParams

    assert load_model_params(path, "phenomenological") == PhenomenologicalParams()


@pytest.mark.parametrize("special", ["fifo", "dev-zero", "folder"])
def test_a_path_that_is_not_a_regular_file_is_never_read(tmp_path, special):
    # Before: read whole with read_text (a FIFO blocked for ever, /dev/zero grew the process to
    # gigabytes).
    from hostile import corpus

    path = corpus.SPECIAL_FILES[special](tmp_path, "p.yaml")
    with pytest.raises(DeviceError, match="expected a regular phenomenological parameter file"):
        load_model_params(path, "phenomenological")


def test_an_oversize_or_alias_bomb_file_is_refused_before_it_is_built(tmp_path):
    from hostile import corpus

    from motorlab.limits import MAX_DEVICE_FILE_BYTES

    big = tmp_path / "big.yaml"
    big.write_text("tau_alpha: 0\n" + "#" * MAX_DEVICE_FILE_BYTES + "\n")
    with pytest.raises(DeviceError, match=f"at most {MAX_DEVICE_FILE_BYTES} bytes"):
        load_model_params(big, "phenomenological")
    bomb = corpus.billion_laughs(tmp_path)
    with pytest.raises(DeviceError, match="values with aliases expanded"):
        load_model_params(bomb, "phenomenological")
