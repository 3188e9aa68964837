"""Protocol bounds: parsing is bounded, and every count, duration and rate has a ceiling.

The ceilings live in ``motorlab.limits`` and the rest of the system honours them: a session's
trials fit the run numbers of one session folder (four digits), and the trial-file reader's
size bound is derived from the longest trial at the highest rate.  On the code before, 1000
learning trials validated and the session died naming run 1000; ``blocks: 1e11`` and
``trial_duration_s: 1e12`` validated; a 200 000-level nesting was a RecursionError traceback.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from ruamel.yaml import YAML

from motorlab import limits
from motorlab.errors import ProtocolError
from motorlab.protocol import compile_schedule, load_protocol, loads_protocol
from motorlab.protocol.loader import MAX_DEPTH, MAX_NODES
from motorlab.recording import StudyLayout

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
DATA = ROOT / "tests" / "data" / "protocols"
PROTOCOLS = [SHIPPED, DATA / "minimal.yaml", DATA / "short.yaml"]


def _with(base: Path, **changes) -> str:
    """``base`` with ``changes`` (dotted path -> value; "__" for "." in names) applied."""
    data = YAML(typ="safe", pure=True).load(base.read_text())
    for dotted, value in changes.items():
        node = data
        *parents, last = dotted.split("__")
        for part in parents:
            node = node.setdefault(part, {}) if isinstance(node, dict) else node[int(part)]
        node[last] = value
    return json.dumps(data)


def _session_trials(protocol, seating) -> int:
    plan = compile_schedule(protocol, "P01", seating)
    return len(plan.learning) + plan.extension_trials * plan.max_extensions + len(plan.catch)


@pytest.mark.parametrize("base", PROTOCOLS, ids=lambda p: p.stem)
def test_a_session_of_1000_learning_trials_gets_run_numbers_to_its_end(base):
    # Before: validated "ok", then the session died after trial 999 (three-digit run numbers).
    text = _with(base, defaults__learning__trials_first_day=1000)
    protocol = loads_protocol(text)
    seating = protocol.seating_ids[0]
    last = _session_trials(protocol, seating)
    assert last > 1000
    name = StudyLayout("study").trial_name("P01", seating, last, "catch")
    assert f"_run-{last:04d}_catch.mcap" in name


@pytest.mark.parametrize("base", PROTOCOLS, ids=lambda p: p.stem)
def test_the_longest_session_that_validates_fits_the_run_numbers(base):
    protocol = loads_protocol(_with(base, defaults__learning__trials_first_day=9000))
    for seating in protocol.seating_ids:
        assert _session_trials(protocol, seating) <= limits.MAX_RUN


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"defaults__catch__blocks": 10**11}, "defaults.catch.blocks: expected a number <= 9999"),
        ({"defaults__catch__blocks": 1e11}, "defaults.catch.blocks: expected a number <= 9999"),
        (
            {"defaults__catch__trial_duration_s": 1e12},
            "defaults.catch.trial_duration_s: expected a number <= 120",
        ),
        (
            {"defaults__learning__trial_duration_s": 121},
            "defaults.learning.trial_duration_s: expected a number <= 120",
        ),
        (
            {"defaults__learning__trials_first_day": 10_000},
            "defaults.learning.trials_first_day: expected a number <= 9999",
        ),
        (
            {"defaults__learning__extension_trials": 5000, "defaults__learning__max_extensions": 2},
            "expected a session of at most 9999 trials",
        ),
        (
            {"defaults__rates__haptic_hz": 1e9},
            "defaults.rates.haptic_hz: expected a number <= 2000",
        ),
        ({"defaults__rates__display_hz": 1e9}, "defaults.rates.display_hz: expected a number <="),
        (
            {"defaults__safety__watchdog_period_s": 1e9},
            "defaults.safety.watchdog_period_s: expected a number <= 1",
        ),
        ({"defaults__display__width_px": 10**9}, "defaults.display.width_px: expected a number <="),
        ({"seed": 2**70}, "seed: expected a number <"),
    ],
)
@pytest.mark.parametrize("base", PROTOCOLS, ids=lambda p: p.stem)
def test_counts_durations_and_rates_beyond_the_bounds_do_not_validate(base, changes, message):
    with pytest.raises(ProtocolError, match=message.replace(".", r"\.")) as info:
        loads_protocol(_with(base, **changes), filename="p.yaml")
    assert "\n" not in str(info.value) and str(info.value).startswith("p.yaml")


@pytest.mark.parametrize("base", PROTOCOLS, ids=lambda p: p.stem)
def test_a_force_limit_above_20_n_needs_an_acknowledgement(base):
    with pytest.raises(ProtocolError) as info:
        loads_protocol(_with(base, defaults__safety__force_limit_n=25), filename="p.yaml")
    message = str(info.value)
    assert "defaults.safety.force_limit_n: expected at most 20 N" in message
    assert "safety.high_force_acknowledged: true, found 25 N" in message
    acknowledged = _with(
        base,
        defaults__safety__force_limit_n=25,
        defaults__safety__high_force_acknowledged=True,
    )
    assert loads_protocol(acknowledged).defaults.safety.force_limit_n == 25
    assert loads_protocol(_with(base, defaults__safety__force_limit_n=20)).defaults.safety


def test_a_seating_override_above_20_n_is_named_at_the_override():
    text = _with(DATA / "minimal.yaml")
    data = json.loads(text)
    data["seatings"][0]["overrides"] = {"safety": {"force_limit_n": 30}}
    with pytest.raises(ProtocolError, match=r"seatings\[0\]\.overrides\.safety\.force_limit_n"):
        loads_protocol(json.dumps(data))


# Digests of compile_schedule(protocol, P01/P02/P03/P07, every seating, seed=3).to_dict(),
# computed with the code before the bounds were added (main at 74d4f4f).
SCHEDULE_DIGESTS = {
    "erdogan2014-resonance": "ec2d44a1e6d36d9f88635a1536bc81f3ae167d5504a18d26157011e8d8e401bc",
    "minimal": "9acced21916d6f57c9d100d83dce5dbb12017bdff1003b7ebbff6c7184d34317",
    "short": "4fd94f2f61fdd512d70ed975eb10947d7e1b81456ad202948a18f1784c7aa94b",
}


@pytest.mark.parametrize("base", PROTOCOLS, ids=lambda p: p.stem)
def test_shipped_and_test_protocols_compile_to_the_same_schedules_as_before(base):
    protocol = load_protocol(base)
    digest = hashlib.sha256()
    for pid in ("P01", "P02", "P03", "P07"):
        for seating in protocol.seating_ids:
            plan = compile_schedule(protocol, pid, seating, seed=3).to_dict()
            digest.update(json.dumps(plan, sort_keys=True).encode())
    assert digest.hexdigest() == SCHEDULE_DIGESTS[base.stem]


# ---------------------------------------------------------------------------------- parsing


def test_nesting_deeper_than_the_cap_is_one_located_line():
    text = "format_version: 1\nname: x\nextra: " + "[" * 200_000 + "]" * 200_000 + "\n"
    with pytest.raises(ProtocolError) as info:  # before: RecursionError
        loads_protocol(text, filename="deep.yaml")
    assert str(info.value) == (
        f"deep.yaml:3: expected mappings and lists nested at most {MAX_DEPTH} deep, "
        "found deeper nesting"
    )


def test_alias_expansion_is_capped_but_aliases_within_it_still_work():
    laughs = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    laughs += [f"a{i}: &a{i} [{','.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 10)]
    with pytest.raises(ProtocolError, match=f"expected at most {MAX_NODES} values with aliases"):
        loads_protocol("\n".join(laughs) + "\n", filename="laughs.yaml")
    # A protocol sharing one system definition through an alias loads as before.
    text = (DATA / "minimal.yaml").read_text()
    first, spec = next(iter(YAML(typ="safe", pure=True).load(text)["systems"].items()))
    lines = text.splitlines()
    index = next(i for i, line in enumerate(lines) if line.strip().startswith(f"{first}:"))
    indent = lines[index][: len(lines[index]) - len(lines[index].lstrip())]
    fields = ", ".join(f"{k}: {v}" for k, v in spec.items())
    lines[index] = f"{indent}{first}: &spec {{{fields}}}"
    lines.insert(index + 1, f"{indent}copy-of-first: *spec")
    protocol = loads_protocol("\n".join(lines) + "\n")
    assert protocol.systems["copy-of-first"] == protocol.systems[first]


def test_a_file_over_the_size_cap_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "big.yaml"
    with path.open("wb") as fh:  # sparse: 2 GB on paper, nothing on disk
        fh.truncate(2 << 30)
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    assert str(info.value) == (
        f"{path}: expected a protocol file of at most {limits.MAX_PROTOCOL_BYTES} bytes, "
        f"found {2 << 30} bytes"
    )
    with pytest.raises(ProtocolError, match="at most 1000000 bytes, found 1000001"):
        loads_protocol(b"#" * 1_000_001)


def test_more_values_than_the_cap_are_refused_at_a_line():
    text = "".join(f"k{i}: 1\n" for i in range(MAX_NODES))
    with pytest.raises(ProtocolError, match=r"^many\.yaml:\d+: expected at most"):
        loads_protocol(text, filename="many.yaml")


@pytest.mark.parametrize("base", PROTOCOLS, ids=lambda p: p.stem)
def test_a_blocks_override_is_bounded_like_the_protocol(base):
    # simulate/demo --blocks: before, 10**8 blocks built a plan of half a billion trials.
    protocol = load_protocol(base)
    seating = protocol.seating_ids[0]
    with pytest.raises(ProtocolError, match=r"^blocks: expected 1 to 9999 catch blocks, found"):
        compile_schedule(protocol, "P01", seating, blocks=10**8)
    with pytest.raises(ProtocolError, match=r"^blocks: 5000 catch blocks make a session of up to"):
        compile_schedule(protocol, "P01", seating, blocks=5000)
    assert compile_schedule(protocol, "P01", seating, blocks=2).block_orders
