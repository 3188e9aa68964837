"""The three shipped reaching protocols validate, match the schema and say what they hold."""

from __future__ import annotations

import json
from collections import Counter

import jsonschema
import pytest
from _reaching import ROOT, SHIPPED_REACHING, SMALL
from ruamel.yaml import YAML

from motorlab.errors import ProtocolError
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.protocol import ReachingProtocol
from motorlab.tasks.reaching.schedule import compile_reaching_schedule
from motorlab.tasks.schema import SCHEMA_PATH

NAMES = ["reaching-curl-channel", "reaching-rotation", "reaching-spontaneous-recovery"]


def test_the_three_protocols_ship():
    assert [p.stem for p in SHIPPED_REACHING] == NAMES


@pytest.mark.parametrize("path", [*SHIPPED_REACHING, SMALL], ids=lambda p: p.stem)
def test_reaching_protocol_validates_and_matches_the_schema(path):
    protocol = load_protocol(path, task="reaching")
    assert isinstance(protocol, ReachingProtocol) and protocol.task == "reaching"
    assert load_protocol(path, task=None) == protocol
    schema = json.loads(SCHEMA_PATH.read_text())
    jsonschema.validate(YAML(typ="safe", pure=True).load(path.read_text()), schema)


def test_schema_tells_the_tasks_apart():
    schema = json.loads(SCHEMA_PATH.read_text())
    validator = jsonschema.Draft202012Validator(schema)
    data = YAML(typ="safe", pure=True).load(SMALL.read_text())
    data["systems"] = {"a": {"m": 1, "b": 1, "k": 1, "G": 1}}  # a resonance key
    assert not validator.is_valid(data)
    resonance = YAML(typ="safe", pure=True).load(
        (ROOT / "protocols" / "erdogan2014-resonance.yaml").read_text()
    )
    assert validator.is_valid(resonance)
    assert validator.is_valid({**resonance, "task": "resonance"})
    assert not validator.is_valid({**resonance, "task": "reaching"})


@pytest.mark.parametrize("path", SHIPPED_REACHING, ids=lambda p: p.stem)
def test_resonance_loading_refuses_a_reaching_file_in_one_located_line(path):
    # Sessions, simulation and analysis load with the default task and must not get a
    # reaching protocol they cannot run.
    with pytest.raises(ProtocolError) as info:
        load_protocol(path, task="resonance")
    line = next(
        i for i, row in enumerate(path.read_text().splitlines(), 1) if row.startswith("task:")
    )
    assert str(info.value).startswith(f"{path}:{line}: task: expected a resonance protocol")
    assert "\n" not in str(info.value)


def test_curl_channel_protocol():
    p = load_protocol(ROOT / "protocols" / "reaching-curl-channel.yaml", task="reaching")
    assert [ph.kind for ph in p.phases] == ["baseline", "exposure", "washout"]
    curl = p.phase("curl")
    assert curl.perturbation.matrix_n_s_per_m == ((0.0, 15.0), (-15.0, 0.0))
    assert {c.type for ph in p.phases for c in ph.catch} == {"channel", "null"}
    assert p.needs_motors


def test_spontaneous_recovery_protocol_has_the_paradigms_shape():
    # Smith, Ghazizadeh & Shadmehr 2006 (PLoS Biol 4: e179): long exposure, brief opposite
    # field, then error-clamp trials; channels at ~15-20 % during exposure.
    p = load_protocol(ROOT / "protocols" / "reaching-spontaneous-recovery.yaml", task="reaching")
    kinds = [ph.kind for ph in p.phases]
    assert kinds == ["baseline", "exposure", "counter_exposure", "error_clamp"]
    exposure, counter, clamp = p.phases[1], p.phases[2], p.phases[3]
    assert exposure.trials >= 10 * counter.trials
    assert exposure.perturbation.sense == -counter.perturbation.sense != 0
    (channel,) = exposure.catch
    assert channel.type == "channel" and 0.15 <= channel.probability <= 0.20
    assert 2000 <= channel.stiffness_n_per_m <= 6000 and channel.damping_n_s_per_m == 50
    assert clamp.clamp.type == "channel"
    plan = compile_reaching_schedule(p, "P01")
    assert all(t.catch == "channel" for t in plan.phase_trials("error-clamp"))


def test_rotation_protocol_runs_on_a_mouse_and_has_clamp_catch_trials():
    p = load_protocol(ROOT / "protocols" / "reaching-rotation.yaml", task="reaching")
    assert not p.needs_motors  # no curl field, no channel: nothing a mouse cannot do
    rotation = next(ph for ph in p.phases if ph.perturbation.kind == "rotation")
    assert rotation.perturbation.angle_deg == 30
    assert [c.type for c in rotation.catch] == ["clamp"]
    plan = compile_reaching_schedule(p, "P03")
    rendered = Counter(t.rendered for t in plan.trials)
    assert set(rendered) == {"none", "rotation", "clamp"}
