"""Reaching protocols: any value anywhere gives a plan or a one-line ProtocolError, never a crash."""

from __future__ import annotations

import copy
import json

from _reaching import SMALL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

from motorlab.errors import ProtocolError
from motorlab.tasks import loads_protocol
from motorlab.tasks.reaching.schedule import compile_reaching_schedule

DATA = YAML(typ="safe", pure=True).load(SMALL.read_text())


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _paths(value, (*prefix, i))


PATHS = [p for p in _paths(DATA) if p]

values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**4), 10**4),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.sampled_from(["channel", "null", "clamp", "curl", "rotation", "cw", "ccw", "none"]),
    st.lists(st.integers(-3, 30), max_size=4),
    st.just({}),
)


def _with(path, value):
    data = copy.deepcopy(DATA)
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return data


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PATHS), values)
def test_replacing_a_value_never_crashes(path, value):
    text = json.dumps(_with(path, value))  # JSON is YAML (NaN and Infinity arrive as text)
    try:
        protocol = loads_protocol(text, filename="fuzz.yaml", task="reaching")
    except ProtocolError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.yaml")
        return
    plan = compile_reaching_schedule(protocol, "P01")
    assert len(plan.trials) == protocol.n_trials
