"""The task registry: a task's name to its declaration, and a clear refusal of any other name."""

from __future__ import annotations

from importlib import metadata

import pytest
from _cli import motorlab_here

from motorlab.errors import ProtocolError
from motorlab.tasks import get_task, installed, loads_protocol, registry
from motorlab.tasks.base import Task

MINIMAL = "name: x\ntitle: x\n"


def test_the_shipped_tasks_are_installed_and_declare_every_hook():
    assert {"resonance", "reaching", "tracking"} <= set(installed())
    for name in ("resonance", "reaching", "tracking"):
        task = get_task(name)
        assert isinstance(task, Task) and task.name == name
        assert task.models and task.trial_kinds and task.shipped_protocol


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("juggling", "task 'juggling' is not installed; installed tasks: "),
        ("reachin", "did you mean 'reaching'?"),
        ("[1, 2]", "expected a task name (reaching, resonance, tracking), found a list"),
        ("7", "expected a task name (reaching, resonance, tracking), found the number 7"),
    ],
)
def test_a_protocol_of_an_unknown_task_is_refused_on_its_task_line(value, words):
    with pytest.raises(ProtocolError) as info:
        loads_protocol(f"{MINIMAL}task: {value}\n", filename="p.yaml")
    message = str(info.value)
    assert message.startswith("p.yaml:3: task: ") and words in message, message
    assert "\n" not in message


@pytest.mark.parametrize(
    "command",
    [
        ["protocol", "validate", "{path}"],
        ["protocol", "show", "{path}"],
        ["simulate", "{path}", "-n", "1", "--out", "{tmp}/study"],
        [
            "run",
            "{path}",
            "--participant",
            "P01",
            "--data",
            "{tmp}/data",
            "--device",
            "sim:adaptive",
        ],
    ],
)
def test_every_command_refuses_a_protocol_of_an_unknown_task_in_one_line(tmp_path, capsys, command):
    path = tmp_path / "p.yaml"
    path.write_text(f"{MINIMAL}task: juggling\n")
    args = [part.format(tmp=tmp_path, path=path) for part in command]
    code, out, err = motorlab_here(*args, capsys=capsys)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"error: {path}:3: task: task 'juggling' is not installed; installed tasks: "
        f"{', '.join(installed())}"
    ), lines
    assert not (tmp_path / "study").exists() and not (tmp_path / "data").exists()


class _Point:
    """An entry point as importlib.metadata gives it, loading ``target``."""

    def __init__(self, name, target, value="lab_task:TASK"):
        self.name, self.value, self._target = name, value, target

    def load(self):
        if isinstance(self._target, Exception):
            raise self._target
        return self._target


@pytest.fixture
def entry_points(monkeypatch):
    """Replace the installed entry points of the group with the test's own."""
    points = []

    def fake(*, group):
        assert group == registry.ENTRY_POINT_GROUP
        return points

    monkeypatch.setattr(metadata, "entry_points", fake)
    registry._entry_points.cache_clear()
    registry._load.cache_clear()
    yield points
    registry._entry_points.cache_clear()
    registry._load.cache_clear()


def test_a_task_package_that_fails_to_import_is_refused_in_one_line(entry_points):
    entry_points.append(_Point("broken", ModuleNotFoundError("No module named 'scipy2'")))
    assert "broken" in installed()
    with pytest.raises(registry.UnknownTaskError) as info:
        get_task("broken")
    assert str(info.value) == (
        "task 'broken': its package (lab_task:TASK) failed to load: "
        "ModuleNotFoundError: No module named 'scipy2'"
    )


def test_an_entry_point_that_is_not_a_task_of_its_name_is_refused(entry_points):
    reaching = registry._load("reaching")
    entry_points += [_Point("odd", object()), _Point("alias", reaching)]
    with pytest.raises(registry.UnknownTaskError, match="gives object, not a motorlab"):
        get_task("odd")
    with pytest.raises(registry.UnknownTaskError, match="named 'reaching'"):
        get_task("alias")


def test_an_entry_point_cannot_replace_a_shipped_task(entry_points):
    entry_points.append(_Point("reaching", ModuleNotFoundError("shadow")))
    assert get_task("reaching") is registry._load("reaching")
    assert type(get_task("reaching")).__module__ == "motorlab.tasks.reaching"
