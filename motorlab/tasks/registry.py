"""The task registry: a task's name to its :class:`~motorlab.tasks.base.Task`, and nothing else.

The tasks shipped with motorlab are listed in :data:`BUILTIN`; a lab's own task is an installed
package that declares an entry point in the group :data:`ENTRY_POINT_GROUP`, whose target is the
``Task`` object (or a callable returning it)::

    [project.entry-points."motorlab.tasks"]
    hold = "motorlab_hold:TASK"

A name the registry does not know, or whose package fails to import, is refused with one line
naming it and the installed tasks: a protocol, study or results folder is never read as another
task.  This is the only module that compares task names.
"""

from __future__ import annotations

import importlib
import re
from functools import cache
from importlib import metadata

from motorlab.errors import MotorlabError, UsageError, did_you_mean
from motorlab.tasks.base import Task

ENTRY_POINT_GROUP = "motorlab.tasks"
#: The tasks motorlab ships, by name -> module whose ``TASK`` is the task.
BUILTIN = {
    "resonance": "motorlab.tasks.resonance",
    "reaching": "motorlab.tasks.reaching",
    "tracking": "motorlab.tasks.tracking",
}
#: The task of a protocol, manifest or results record that names none (files from before tasks
#: had names are resonance ones).
DEFAULT_TASK = "resonance"
_NAME = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


class UnknownTaskError(UsageError):
    """A protocol, study or results folder names a task that is not installed."""


@cache
def _entry_points() -> dict[str, metadata.EntryPoint]:
    found = {}
    for point in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(point.name, point)
    return found


def installed() -> tuple[str, ...]:
    """The names of every task this motorlab can run, sorted (built-in and entry points)."""
    return tuple(sorted(set(BUILTIN) | set(_entry_points())))


@cache
def _load(name: str) -> Task:
    if name in BUILTIN:
        task = importlib.import_module(BUILTIN[name]).TASK
    else:
        point = _entry_points()[name]
        try:
            target = point.load()
            task = target() if callable(target) and not isinstance(target, Task) else target
        except MotorlabError:
            raise
        except Exception as exc:  # a broken third-party package: one line, not its traceback
            raise UnknownTaskError(
                f"task '{name}': its package ({point.value}) failed to load: "
                f"{type(exc).__name__}: {exc}"
            ) from None
    if not isinstance(task, Task) or task.name != name:
        raise UnknownTaskError(
            f"task '{name}': its entry point gives {type(task).__name__}"
            f"{'' if not isinstance(task, Task) else f' named {task.name!r}'}, "
            "not a motorlab.tasks.base.Task of that name"
        )
    return task


def get_task(name: object, *, what: str = "task") -> Task:
    """The installed task called ``name``; :class:`UnknownTaskError` in one line otherwise.

    ``what`` says where the name came from, for the message ("protocol task", "study", ...).
    """
    names = installed()
    if not isinstance(name, str) or not _NAME.match(name):
        raise UnknownTaskError(
            f"{what}: expected a task name, found {name!r:.60}; installed tasks: {', '.join(names)}"
        )
    if name not in names:
        raise UnknownTaskError(
            f"{what}: task '{name}' is not installed; installed tasks: {', '.join(names)}"
            + did_you_mean(name, names)
        )
    return _load(name)


def task_named(name: object | None, *, what: str = "task") -> Task:
    """Like :func:`get_task`, with a missing name (None) meaning :data:`DEFAULT_TASK`."""
    return get_task(DEFAULT_TASK if name is None else name, what=what)


def task_for_schema(schema_name: str) -> Task | None:
    """The installed task whose trial files hold samples of ``schema_name`` (None: none does).

    A file's sample schema is what tells its task (``Task.sample_layout``).  A task whose
    package fails to load is skipped here: a file of another task still reads.
    """
    for name in installed():
        try:
            task = get_task(name)
        except UnknownTaskError:
            continue
        if task.sample_layout.schema_name == schema_name:
            return task
    return None


def export_views() -> dict:
    """Sample schema name -> export view, of every installed task that has one."""
    views = {}
    for name in installed():
        try:
            task = get_task(name)
        except UnknownTaskError:
            continue
        if task.export_view is not None:
            views[task.sample_layout.schema_name] = task.export_view
    return views
