"""Tasks: one subpackage per paradigm, found through :mod:`motorlab.tasks.registry`.

:func:`load_protocol` reads a protocol of any installed task: the file is parsed and bounded
once (:mod:`motorlab.protocol.document`), its ``task:`` names the task (none: the default,
``resonance``), and that task builds and checks its protocol.  A task that is not installed is
refused on the ``task:`` line, naming the installed ones.
"""

from __future__ import annotations

from pathlib import Path

from motorlab.tasks.base import Task
from motorlab.tasks.registry import (
    DEFAULT_TASK,
    ENTRY_POINT_GROUP,
    UnknownTaskError,
    get_task,
    installed,
    task_named,
)

__all__ = [
    "DEFAULT_TASK",
    "ENTRY_POINT_GROUP",
    "Task",
    "UnknownTaskError",
    "get_task",
    "installed",
    "load_protocol",
    "loads_protocol",
    "protocol_task",
    "task_named",
    "task_of",
]


def load_protocol(path: str | Path, *, task: str | None = None):
    """Load a protocol file of any installed task (or, with ``task``, only of that one).

    Returns the task's frozen protocol model; its ``task`` attribute is the task's name.
    Raises :class:`~motorlab.errors.ProtocolError` in one located line on any problem,
    including a ``task:`` that is not installed or (with ``task``) is another one.
    """
    from motorlab.protocol.document import read_protocol_file

    return loads_protocol(read_protocol_file(path), filename=str(path), task=task)


def loads_protocol(data: bytes | str, *, filename: str = "<protocol>", task: str | None = None):
    """Like :func:`load_protocol`, from the file's contents."""
    document, found = _read(data, filename)
    if task is not None and get_task(task).name != found.name:
        default = "" if document.declared_task is not None else " (the default when none is given)"
        document.fail(
            ("task",) if document.declared_task is not None else (),
            f"expected a {task} protocol here, found task '{found.name}'{default}",
            value=True,
        )
    return found.load_protocol(document)


def task_of(protocol) -> Task:
    """The task of a loaded protocol (or plan): the one its ``task`` attribute names."""
    return get_task(getattr(protocol, "task", None), what="protocol task")


def protocol_task(data: bytes | str, *, filename: str = "<protocol>") -> Task:
    """The installed task a protocol's contents declare (one located line if none is)."""
    return _read(data, filename)[1]


def _read(data: bytes | str, filename: str):
    from motorlab.protocol.document import kind_of, read_protocol_document

    document = read_protocol_document(data, filename=filename)
    declared = document.declared_task
    try:
        return document, task_named(declared)
    except UnknownTaskError:
        names = installed()
        if isinstance(declared, str):
            from motorlab.errors import did_you_mean

            why = f"task '{declared}' is not installed; installed tasks: {', '.join(names)}"
            why += did_you_mean(declared, names)
        else:
            why = f"expected a task name ({', '.join(names)}), found {kind_of(declared)}"
        document.fail(("task",), why, value=True)
        raise  # pragma: no cover (fail raises)
