"""Test-wide setup: the tests folder is importable, for the small shared helpers in it; the
modules with the longest tests are collected first; and every trial a session records during
the run is checked against the force-step rule (:func:`force_steps_of_every_recorded_trial`);
numpy runs its AVX2 kernels on every machine (:mod:`_kernels`); and compiled bytecode is kept."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))

from _kernels import switch_off_avx512  # noqa: E402  (before anything imports numpy)

switch_off_avx512()

# The suite starts hundreds of Python processes (sessions, their loop processes, analyses'
# workers), each importing dozens of motorlab's modules, and each worker rewrites the asserts
# of every test module it collects.  With PYTHONDONTWRITEBYTECODE (set on some machines) every
# one of them compiled those from source again; the bytecode is cached here instead
# (__pycache__ folders, which git ignores).
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

#: Modules holding the suite's longest tests (8-36 s each under ``pytest -n 2`` or ``-n 3`` on
#: two cores in a fresh-clone CI run), longest first.  pytest-xdist hands tests to the workers
#: in collection order, so a long test collected last runs alone while the other workers have
#: nothing left: the README's study block, collected last of all, kept one worker idle for its
#: whole minute.  Collected first, the long tests overlap each other and the short ones fill in
#: at the end.
LONG_FIRST = (
    "test_readme.py",
    "session/test_crash_resume.py",
    "reaching/test_report_reaching.py",
    "reaching/test_reaching_chain.py",
    "session/test_simulate.py",
    "session/test_lsl.py",
    "cli/test_dask_cluster.py",
    "cli/test_power_cli.py",
    "planning/test_power.py",
    "devices/test_vendor_adapters.py",
    "cli/test_run_reaching.py",
    "session/test_adopt_after_crash.py",
    "reaching/test_analyze_reaching.py",
    "analysis/test_seven_participants.py",
    "session/test_interrupt.py",
    "session/test_simulate_interrupt.py",
    "reaching/test_simulate_reaching.py",
    "console/test_resumed_console.py",
)


def pytest_configure(config) -> None:
    """With ``MOTORLAB_TEST_TIMES=FILE``, record every test's wall time and CPU in FILE
    (:mod:`_timing`; under pytest-xdist, every worker appends its own lines)."""
    times = os.environ.get("MOTORLAB_TEST_TIMES")
    if times:
        from _timing import TestTimes

        config.pluginmanager.register(TestTimes(Path(times)), "motorlab-test-times")


def pytest_collection_modifyitems(config, items) -> None:
    """Move the :data:`LONG_FIRST` modules to the front, keeping every module's own order
    (so a module's fixtures are still set up once per worker)."""
    missing = [name for name in LONG_FIRST if not (TESTS / name).is_file()]
    if missing:  # a renamed module would silently go back to the end
        raise pytest.UsageError(f"tests/conftest.py: LONG_FIRST names no such module: {missing}")
    rank = {name: i for i, name in enumerate(LONG_FIRST)}

    def key(item) -> int:
        try:
            name = Path(str(item.path)).resolve().relative_to(TESTS).as_posix()
        except ValueError:
            return len(rank)
        return rank.get(name, len(rank))

    items.sort(key=key)  # stable: the rest keep pytest's order


def pytest_collection_finish(session) -> None:
    """Freeze what collection made (the test modules, their items and parametrisations: a
    quarter of a million objects a worker) out of the cyclic collector's view.  They live
    until the suite ends anyway, and every full collection walked them all again: 20 CPU-s
    over the two workers of the analysis, reaching and session folders, 8 CPU-s frozen
    (measured with a ``gc.callbacks`` timer; forked children inherit the freeze)."""
    import gc

    gc.collect()
    gc.freeze()


#: Modules whose tests record sessions (simulated studies, udp, vendor-adapter, mouse, reaching
#: and resonance sessions).  When one of their tests recorded a session, the force-step check
#: must have found trial files: a check that found none would have checked nothing.
RECORDING_MODULES = (
    "session/test_simulate.py",
    "session/test_crash_resume.py",
    "session/test_adopt_after_crash.py",
    "session/test_interrupt.py",
    "session/test_live.py",
    "session/test_live_reaching.py",
    "cli/test_run_cli.py",
    "cli/test_run_reaching.py",
    "devices/test_vendor_adapters.py",
    "devices/test_vendor_reaching.py",
    "reaching/test_simulate_reaching.py",
)
_recording_tests_ran: list[str] = []


def _recorded_a_session(folder) -> bool:
    """Whether ``folder`` holds a trial file next to a session manifest (found by name alone,
    not by the check's own finder, which is what this guards)."""
    if folder is None:
        return False
    return any((p.parent / "session.json").is_file() for p in Path(folder).rglob("*.mcap"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Note a passed test of a :data:`RECORDING_MODULES` module that recorded a session in its
    ``tmp_path``.  Not every test of those modules records one (a refusal records nothing): run
    alone, or handed to a worker with no recording test, it used to fail the check for finding
    no trial file."""
    outcome = yield
    report = outcome.get_result()
    if call.when == "call" and report.passed:
        name = Path(str(item.path)).as_posix()
        if any(name.endswith(module) for module in RECORDING_MODULES):
            if _recorded_a_session(item.funcargs.get("tmp_path")):
                _recording_tests_ran.append(item.nodeid)


#: The worker's force-step judge (:class:`_force_steps.Judge`), made by the first test's
#: teardown, and its temporary root (set by :func:`force_steps_of_every_recorded_trial`).
_judge = None
_basetemp: list[Path] = []


def _force_step_judge():
    global _judge
    if _judge is None:
        from _force_steps import Judge

        _judge = Judge()
    return _judge


def _fail_on(bad, when: str) -> None:
    if bad:
        lines = "\n".join(result.describe() for result in bad[:20])
        pytest.fail(f"{len(bad)} recorded trials {when} break the force-step rule (of "
                    f"{_force_step_judge().checked} judged so far):\n{lines}")  # fmt: skip


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    """When a test ends, judge the trials sessions recorded in its ``tmp_path`` by the
    force-step rule (:func:`force_steps_of_every_recorded_trial`), while their bytes are still
    in the page cache; when a module ends (its fixtures torn down), the other folders under
    the worker's temporary root that no test has judged yet (module- and session-scoped
    studies).  A file that breaks the rule fails the teardown of the test that ended.  What is
    judged here is not decoded again at the session's end, unless it changed since."""
    result = yield
    judge = _force_step_judge()
    folder = (getattr(item, "funcargs", None) or {}).get("tmp_path")
    if isinstance(folder, Path):
        _fail_on(judge.judge_folder(folder), "of this test")
    if nextitem is None or getattr(nextitem, "module", None) is not getattr(item, "module", None):
        for root in _basetemp:
            _fail_on(judge.judge_new_folders(root), "of this module's fixtures")
    return result


@pytest.fixture(scope="session", autouse=True)
def force_steps_of_every_recorded_trial(tmp_path_factory):
    """After the session (under pytest-xdist: each worker's own session), every trial file a
    session recorded under pytest's temporary folder keeps the force-step rule: no tick changes
    the commanded force by more than the guard's bound, the catch switch aside.

    Most files are judged before, when their test or module ends (:func:`pytest_runtest_teardown`);
    here the whole folder is looked at again and what was not judged yet, or changed since,
    is decoded.  Fails when a recording module ran and no trial file was found, so it cannot
    check nothing.
    """
    _basetemp.append(tmp_path_factory.getbasetemp())
    yield
    from _force_steps import recorded_trials

    judge = _force_step_judge()
    _fail_on(judge.judge(recorded_trials(tmp_path_factory.getbasetemp())), "at the session's end")
    if _recording_tests_ran and not judge.checked:
        pytest.fail(
            f"the force-step check found no recorded trial file, although "
            f"{_recording_tests_ran[0]} recorded sessions"
        )
