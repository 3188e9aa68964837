"""Glue across rooms and tasks: the report of a results folder, and the demo.

:func:`write_report` reads which task a results folder was analysed as (``task`` in its
``analysis.json``), resolves it with :mod:`motorlab.tasks.registry` and calls that task's
``write_report`` hook.  :func:`run_demo` chains a simulated study of any installed task (its
``simulate_study`` hook, with the demo defaults the task declares), the task's batch analysis
and :func:`write_report`.  No task is named here: each one's choices are its declaration's.
Only :mod:`motorlab.cli` imports this module.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from motorlab._util import read_regular_file
from motorlab.errors import AnalysisError, UsageError
from motorlab.report.output import REPORT_SUFFIXES, ReportWritten, check_outputs

__all__ = [
    "REPORT_SUFFIXES",
    "DemoResult",
    "ReportWritten",
    "check_outputs",
    "results_task",
    "run_demo",
    "write_report",
]

#: The largest ``analysis.json`` whose task is looked up (it lists every input file's SHA-256:
#: about 150 bytes a trial file).
MAX_RECORD_BYTES = 1 << 30


def results_task(results: str | Path):
    """The task (:class:`motorlab.tasks.base.Task`) a results folder was analysed as.

    ``task`` in ``RESULTS/analysis.json`` names it; a record without the key is of
    :data:`motorlab.tasks.registry.DEFAULT_TASK`.  A missing or unreadable record is left to
    that task's reader, which says what is wrong with it.

    Raises
    ------
    UnknownTaskError
        The record names a task that is not installed (or a value that is no task name).
    AnalysisError
        ``analysis.json`` is there but not a regular file (a FIFO would block the reader).
    """
    from motorlab.tasks.registry import DEFAULT_TASK, get_task

    path = Path(results) / "analysis.json"
    try:
        raw = json.loads(read_regular_file(path, max_bytes=MAX_RECORD_BYTES, what="analysis.json"))
    except ValueError as exc:  # not a regular file or too large; JSON errors are ValueErrors
        if path.exists() and not path.is_file():
            raise AnalysisError(f"{path}: {exc}") from None
        raw = None
    except (OSError, RecursionError):
        raw = None
    name = raw.get("task", DEFAULT_TASK) if isinstance(raw, dict) else DEFAULT_TASK
    return get_task(name, what=str(path))


def write_report(
    results: str | Path,
    outputs: Sequence[str | Path],
    *,
    study: str | Path | None = None,
    protocol: str | Path | None = None,
    example: object = None,
) -> ReportWritten:
    """Write the report of a results folder, each output in its format (.html/.pdf).

    The task the folder was analysed as (:func:`results_task`) writes it with its
    ``write_report`` hook, which takes the other arguments as its report needs them: the
    ``study`` folder and ``protocol`` file (default: found from ``analysis.json`` and the trial
    files), and ``example``, the example trial of a report that shows one (a resonance
    report's ``PARTICIPANT:SEATING:RUN``; a task whose report shows none refuses one).

    Returns
    -------
    ReportWritten
        The files written in the order given, those that replaced an existing file, and what
        the report had to leave out.

    Raises
    ------
    UsageError
        An output that is not .html or .pdf, or a results folder of a task not installed.
    """
    paths = check_outputs(outputs)
    task = results_task(results)
    return task.write_report(Path(results), paths, study=study, protocol=protocol, example=example)


@dataclass(frozen=True)
class DemoResult:
    """Where :func:`run_demo` wrote things, and how long each stage took (s)."""

    study: Path
    results: Path
    html: Path
    pdf: Path
    simulate_s: float
    analyze_s: float
    report_s: float


@dataclass(frozen=True)
class DemoDefaults:
    """A task's demo: participants simulated, and its seatings and catch blocks when it has
    them (``()`` and None when it has none); read from the task's declaration."""

    participants: int
    seatings: tuple[str, ...]
    blocks: int | None


def demo_defaults(task) -> DemoDefaults:
    """The demo the task declares (``demo_participants``, ``demo_seatings``, ``demo_blocks``;
    :class:`motorlab.tasks.base.Task` gives two participants, the fewest the group statistics
    can use, and no seatings or blocks)."""
    return DemoDefaults(
        participants=int(task.demo_participants),
        seatings=tuple(task.demo_seatings),
        blocks=task.demo_blocks,
    )


def _demo_task(name: str | None):
    """The installed task ``name`` (default :data:`~motorlab.tasks.registry.DEFAULT_TASK`).

    An unknown name is refused listing the installed tasks, the default first.
    """
    from motorlab.errors import did_you_mean
    from motorlab.tasks.registry import DEFAULT_TASK, get_task, installed

    name = DEFAULT_TASK if name is None else name
    names = sorted(installed(), key=lambda n: (n != DEFAULT_TASK, n))
    if name not in names:
        raise UsageError(
            f"task: expected one of {', '.join(names)}, found {name!r}" + did_you_mean(name, names)
        )
    return get_task(name)


def run_demo(
    out: str | Path,
    *,
    task: str | None = None,
    participants: int | None = None,
    seatings: Sequence[str] | None = None,
    blocks: int | None = None,
    protocol: str | Path | None = None,
    seed: int = 0,
    bootstrap: int | None = None,
    force: bool = False,
    jobs: int | None = None,
    on_start: Callable[[], None] | None = None,
) -> DemoResult:
    """Simulate a small study with a shipped protocol, analyse it, write both reports.

    Parameters
    ----------
    out : path-like
        Demo folder; gets ``study/``, ``results/``, ``report.html`` and ``report.pdf``.
    task : str, optional
        An installed task (default :data:`~motorlab.tasks.registry.DEFAULT_TASK`).  Its
        declaration gives the shipped protocol (``shipped_protocol``) and the demo's size
        (:func:`demo_defaults`); the study is simulated, analysed and reported as ``motorlab
        simulate``, ``analyze`` and ``report`` do.  ``seatings`` and ``blocks`` are refused
        for a task whose simulations take none (``simulate_options``).
    participants, seatings, blocks, seed
        Size of the simulated study (default: the task's demo), and the seed of schedules
        and participants.
    protocol : path-like, optional
        Another protocol file of the task (default: the shipped one).
    bootstrap : int, optional
        Bootstrap resamples per fit (default: the analysis's own, as ``motorlab analyze``).
    force : bool
        Replace an existing non-empty ``out`` (otherwise a :class:`UsageError`).
    jobs : int, optional
        Worker processes for simulation and analysis.
    on_start : callable, optional
        Called once the arguments are checked, before anything is written.

    Raises
    ------
    UsageError
        An unknown ``task``, options the task does not have, or a non-empty ``out`` without
        ``force``.
    """
    import shutil

    from motorlab.tasks import load_protocol

    chosen = _demo_task(task)
    defaults = demo_defaults(chosen)
    if participants is not None and (isinstance(participants, bool) or participants < 1):
        raise UsageError(f"participants: expected at least 1, found {participants!r}")
    takes = chosen.simulate_options
    if seatings and "seating" not in takes:
        raise UsageError(f"seatings: a {chosen.name} study has no seatings")
    if blocks is not None and "blocks" not in takes:
        raise UsageError(f"blocks: a {chosen.name} study has no catch blocks")
    protocol_path = (
        Path(protocol) if protocol is not None else chosen.shipped_protocol_path()
    )
    # a wrong protocol or option is refused before anything is replaced
    load_protocol(protocol_path, task=chosen.name)
    # None: the defaults of `motorlab analyze` for the task
    options = chosen.make_analysis_options({"bootstrap": bootstrap}, {"bootstrap": "bootstrap"})
    out = Path(out)
    occupied = out.exists() and (not out.is_dir() or any(out.iterdir()))
    if occupied and not force:
        raise UsageError(
            f"{out}: expected a new or empty folder, found existing content; "
            "pass --force to replace it or choose another --out"
        )
    if on_start is not None:
        on_start()
    if occupied:
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
    out.mkdir(parents=True, exist_ok=True)
    study, results = out / "study", out / "results"
    size = {"participants": defaults.participants if participants is None else participants}
    if "seating" in takes:
        size["seatings"] = list(seatings or defaults.seatings) or None
    if "blocks" in takes:
        size["blocks"] = defaults.blocks if blocks is None else blocks
    t0 = time.perf_counter()
    chosen.simulate_study(protocol_path, study, seed=seed, jobs=jobs, **size)
    t1 = time.perf_counter()
    chosen.write_results(chosen.analyze_study(study, options=options, jobs=jobs), results)
    t2 = time.perf_counter()
    html, pdf = out / "report.html", out / "report.pdf"
    write_report(results, [html, pdf], study=study, protocol=protocol_path)
    t3 = time.perf_counter()
    return DemoResult(study, results, html, pdf, t1 - t0, t2 - t1, t3 - t2)
