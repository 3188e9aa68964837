"""The task interface: what a paradigm declares so that every stage can run it.

A task is one object, a subclass of :class:`Task`, exported as ``TASK`` by its package
(``motorlab.tasks.resonance``, ``motorlab.tasks.reaching``, or a lab's own package registered
through the ``motorlab.tasks`` entry point group).  The shared rooms never import a task: the
command line and :mod:`motorlab.pipeline` resolve the task through
:mod:`motorlab.tasks.registry` and call its hooks, which import the task's own modules when
first called (so ``motorlab --help`` imports no task's heavy dependencies).

Every hook is declared here, abstract where every task must have it.  A task that has no use
for a generic command-line option (``--seating``, ``--blocks``, ``--fast`` ...) leaves it out of
:attr:`Task.run_options` / :attr:`Task.simulate_options`, and the command refuses it in one
line naming the task.  Analysis options are the fields of :attr:`Task.analysis_options`.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, ClassVar

from motorlab.errors import UsageError


class Task(abc.ABC):
    """One paradigm, declared in one place.

    Class attributes
    ----------------
    name : str
        The value of ``task:`` in its protocols and of ``task`` in its manifests and results.
    title : str
        A few words for listings and messages.
    trial_kinds : tuple of str
        The kinds its trial files carry in their names (``learning``, ``catch``, ``reach``...).
    session_word : str
        What one ``ses-`` folder of this task is called in messages ("seating", "session").
    shipped_protocol : str
        Name of the protocol the task ships (``demo`` runs it; :meth:`shipped_protocol_path`
        says where its file is).
    models : tuple of str
        Simulated-participant models; the first is the default of ``simulate --model``.
    model_words : str
        The models in words, for the message refusing another (``"the reaching learner"``).
    simulate_progress_label : str
        What ``simulate``'s progress bar counts (``"simulating sessions"``).
    run_options, simulate_options : frozenset of str
        The generic options of ``motorlab run`` / ``simulate`` this task takes, by parameter name
        (``seating``, ``blocks``, ``fast``, ``force``, ``model``, ``params``).  Others given are
        refused by :meth:`refuse_options`.
    """

    name: ClassVar[str]
    title: ClassVar[str]
    trial_kinds: ClassVar[tuple[str, ...]]
    session_word: ClassVar[str] = "session"
    shipped_protocol: ClassVar[str]
    models: ClassVar[tuple[str, ...]]
    model_words: ClassVar[str]
    simulate_progress_label: ClassVar[str] = "simulating sessions"
    run_options: ClassVar[frozenset[str]] = frozenset()
    simulate_options: ClassVar[frozenset[str]] = frozenset()
    #: ``motorlab demo``: participants, seatings and catch blocks of its simulated study.
    demo_participants: ClassVar[int] = 2
    demo_seatings: ClassVar[tuple[str, ...]] = ()
    demo_blocks: ClassVar[int | None] = None
    #: Why an option is refused, by parameter name (the default line says the task lacks it).
    option_notes: ClassVar[Mapping[str, str]] = {}

    # -- protocol ----------------------------------------------------------------------------

    def shipped_protocol_path(self) -> Path:
        """The file of :attr:`shipped_protocol` (motorlab's ``protocols/`` folder for its own
        tasks; a task from another package ships it in that package and says where)."""
        from motorlab.protocol.describe import shipped_protocol_path

        return shipped_protocol_path(self.shipped_protocol)

    @abc.abstractmethod
    def load_protocol(self, document) -> Any:
        """The frozen, validated protocol from a parsed document.

        ``document`` is a :class:`motorlab.protocol.document.ProtocolDocument`; errors are
        raised through its ``fail`` so they point at the file's line.
        """

    @abc.abstractmethod
    def protocol_file_model(self) -> type:
        """The pydantic model of this task's protocol files (their JSON schema)."""

    @abc.abstractmethod
    def protocol_summary(self, protocol) -> str:
        """A few words on a valid protocol (``protocol validate`` prints them after "ok")."""

    @abc.abstractmethod
    def show_protocol(self, protocol, *, seating: str | None = None, as_json: bool = False) -> str:
        """What ``motorlab protocol show`` prints (a table, or JSON)."""

    def show_schedule(
        self, protocol, participant: str, *, seating: str | None, seed: int, as_json: bool
    ) -> str:
        """What ``motorlab protocol schedule`` prints: one participant's deterministic plan."""
        raise UsageError(f"protocol schedule: not available for {self.name} protocols")

    def save_bode(self, protocol, seating: str, out: Path) -> None:
        """Write ``protocol bode``'s figure of the task's transfer functions to ``out``."""
        raise UsageError(f"protocol bode: {self.name} protocols have no virtual systems to plot")

    # -- trial files and exports -------------------------------------------------------------

    @property
    @abc.abstractmethod
    def sample_layout(self):
        """The per-tick sample message its trial files hold
        (:class:`motorlab.recording.samples.SampleLayout`); its schema name tells a file's task."""

    def describe_trial(self, record) -> list[str]:
        """What ``motorlab inspect`` prints for one of its trials after the ticks line."""
        return []

    @property
    def export_view(self):
        """What the exports write for its trials (:class:`motorlab.export.view.ExportView`), or
        None: ``motorlab export`` leaves its trials out and says so."""
        return None

    # -- the operator console ------------------------------------------------------------------

    #: The ring fields the console draws as live traces, in order; None: every float field the
    #: loop's ring and the trial file share (which works for any task through its layout).
    console_traces: ClassVar[tuple[str, ...] | None] = None

    def trial_result(self, record) -> dict[str, float | None]:
        """A recorded trial's results for the console's learning curves, name (with its unit)
        -> value or None, from the task's own per-trial analysis; the default has none.

        ``record`` is the :class:`motorlab.recording.TrialRecord` read back from the file.
        """
        return {}

    def planned_trials(self, manifest: Mapping) -> int | None:
        """How many trials a session's manifest plans (the study dashboard's expected count);
        None where the task does not say."""
        return None

    # -- simulate and run ----------------------------------------------------------------------

    @abc.abstractmethod
    def simulate_study(self, protocol_path: Path, out: Path, **options) -> list:
        """Simulate a study into ``out``; return one result per session (``trials``,
        ``simulated_s``, ``status``).

        ``options`` are those of ``motorlab simulate`` (``participants, seatings, model, seed,
        blocks, jobs, params, resume, force``; the ones the task does not take are None or
        False), ``progress(done, total)`` and ``on_plan(plan)`` (``plan.describe()`` is printed).
        """

    @abc.abstractmethod
    def model_params_class(self, model: str) -> type:
        """The parameter dataclass of simulated-participant ``model`` (one of :attr:`models`)."""

    def load_model_params(self, path: Path, model: str):
        """The parameters of simulated-participant ``model`` from a YAML file (``--params``)."""
        from motorlab.devices.params import load_model_params

        return load_model_params(path, model, cls=self.model_params_class(model))

    def writes_truth(self, model: str) -> bool:
        """Whether a study simulated with ``model`` has a ``truth.csv`` of the true values."""
        return True

    def plan_live_session(
        self, protocol, participant: str, *, seating: str | None, seed: int, blocks, options
    ) -> tuple[object, tuple[str, ...]]:
        """Check a live session's options and plan it, before any file is touched.

        ``options`` is the :class:`motorlab.session.live.LiveOptions` of ``motorlab run``.
        Returns the session's plan and the lines to print before it starts.
        """
        raise UsageError(f"motorlab run: the {self.name} task has no live session")

    def claim_session(self, data: Path, protocol, plan, *, device: str, resume: bool, force: bool):
        """Lock and check the session's folder in the study ``data`` (its recorder, unwritten)."""
        raise UsageError(f"motorlab run: the {self.name} task has no live session")

    def run_live_session(self, protocol, recorder, options, *, notes: tuple[str, ...] = ()):
        """Run the claimed session live; the outcome's ``status`` is ``"complete"`` or why not."""
        raise UsageError(f"motorlab run: the {self.name} task has no live session")

    # -- analysis and report -------------------------------------------------------------------

    #: The options of ``motorlab analyze`` for this task: a frozen dataclass whose fields are
    #: the option names (``bootstrap``, ``seed``, ...).
    analysis_options: ClassVar[type]

    @abc.abstractmethod
    def analyze_study(
        self, study: Path, *, options, jobs: int | None = None, progress=None,
        executor: str = "local", scheduler: str | None = None, follow_links: bool = False,
    ):  # fmt: skip
        """Analyse a whole study folder; return the task's results.

        The study is listed by :func:`motorlab.analysis.study.scan_study` (links that leave it
        are refused unless ``follow_links``); ``executor``/``scheduler`` pick the workers
        (:mod:`motorlab.analysis.executors`); ``progress(stage, done, total)`` is called as
        trials finish.  The results have ``summary()`` (the line ``analyze`` prints) and
        ``problems`` (a table).
        """

    @abc.abstractmethod
    def write_results(self, results, out: Path, *, force: bool = False) -> list[Path]:
        """Write results into ``out`` through
        :func:`motorlab.analysis.results.write_results_folder` (format-stamped
        ``analysis.json`` with this task's name; a non-empty folder only with ``force``)."""

    @abc.abstractmethod
    def write_report(self, results: Path, outputs: list[Path], *, study, protocol, example=None):
        """Write the HTML and/or PDF report of a results folder.

        ``outputs`` are checked report paths (the suffix picks the format); ``study`` and
        ``protocol`` may be None (the task finds them from the results); ``example`` is the
        ``--example`` text, or None.  Returns a :class:`motorlab.report.output.ReportWritten`.
        """

    # -- shared behaviour ----------------------------------------------------------------------

    def refuse_options(self, given: Mapping[str, object], *, command: str) -> None:
        """Refuse, in one line, a generic option this task does not take.

        ``given`` maps a parameter name to (flag, value); a value of None or False was not
        given.
        """
        accepted = self.run_options if command == "run" else self.simulate_options
        for name, (flag, value) in given.items():
            if value in (None, False, (), []) or name in accepted:
                continue
            why = self.option_notes.get(name, f"the {self.name} task has no such option")
            raise UsageError(f"{flag}: {why}")

    def make_analysis_options(self, values: Mapping[str, object], flags: Mapping[str, str]):
        """The task's analysis options from those given; refuse one the task does not have.

        ``values`` maps an option name to its value (None: not given, the task's default
        holds); ``flags`` maps it to the command-line flag for the message.
        """
        known = {f.name for f in fields(self.analysis_options)}
        chosen = {}
        for name, value in values.items():
            if value is None:
                continue
            if name not in known:
                raise UsageError(
                    f"{flags.get(name, name)}: does not apply to a {self.name} study "
                    f"(its options: {', '.join(flags.get(k, k) for k in sorted(known) if k in flags)})"
                )
            chosen[name] = value
        return self.analysis_options(**chosen)
