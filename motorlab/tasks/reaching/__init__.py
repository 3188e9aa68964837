"""Planar reaching with curl force fields, error-clamp channels and visuomotor rotations.

One session per participant, one trial file per reach.  The task's physics
(:mod:`.engine`), protocol (:mod:`.protocol`, :mod:`.schedule`), trial loop (:mod:`.trial`),
live and simulated sessions (:mod:`.live`, :mod:`.simulate`, :mod:`.learner`), analysis
(:mod:`.measures`, :mod:`.study`, :mod:`.batch`) and report (:mod:`.report`, :mod:`.figures`)
live here; :data:`TASK` declares them to the registry.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from motorlab.tasks.base import Task


class ReachingTask(Task):
    name = "reaching"
    title = "planar reaching with force fields, channels and rotations"
    trial_kinds = ("reach",)
    session_word = "session"
    shipped_protocol = "reaching-rotation"
    models = ("reaching",)
    model_words = "the reaching learner"
    simulate_progress_label = "simulating reaches"
    run_options = frozenset()
    simulate_options = frozenset({"model", "params", "force"})
    option_notes: ClassVar[dict[str, str]] = {
        "seating": "a reaching protocol has no seatings (one session per participant)",
        "blocks": "a reaching protocol has no catch blocks (shorten its phases instead)",
        "fast": "a reaching session runs in real time (simulate a reaching study with "
        "'motorlab simulate')",
    }
    #: ``motorlab demo``: three reaching learners (at least 2, for the group fit) through the
    #: shipped protocol, the smallest one (280 reaches at 500 Hz: baseline, a 30 deg rotation,
    #: clamp trials, wash-out).  The spontaneous-recovery design (740 reaches at 1 kHz a
    #: participant) takes over 2 minutes for 3 participants on two cores, too long for a demo;
    #: ``motorlab simulate`` runs it.  No seatings or catch blocks (see ``simulate_options``).
    demo_participants: ClassVar[int] = 3
    demo_seatings: ClassVar[tuple[str, ...]] = ()
    demo_blocks: ClassVar[int | None] = None

    @property
    def analysis_options(self):  # type: ignore[override]
        from motorlab.tasks.reaching.batch import ReachingOptions

        return ReachingOptions

    # -- trial files (recording, inspect, export) ---------------------------------------------

    @property
    def sample_layout(self):
        """The per-tick sample message its trial files hold (a ``SampleLayout``)."""
        from motorlab.tasks.reaching.layout import LAYOUT

        return LAYOUT

    def describe_trial(self, record) -> list[str]:
        """What ``motorlab inspect`` prints for one of its trials, after the ticks line."""
        from motorlab.tasks.reaching.layout import describe_trial

        return describe_trial(record)

    @property
    def export_view(self):
        """What the exports write for its trials (a ``motorlab.export.view.ExportView``)."""
        from motorlab.tasks.reaching.export import VIEW

        return VIEW

    #: Hand and cursor in the plane, and the y force sent (the console's live traces).
    console_traces: ClassVar[tuple[str, ...] | None] = (
        "x_m", "y_m", "cursor_x_m", "cursor_y_m", "force_y_cmd_n",
    )  # fmt: skip

    def trial_result(self, record) -> dict[str, float | None]:
        from motorlab.tasks.reaching.live import trial_result

        return trial_result(record)

    def planned_trials(self, manifest) -> int | None:
        from motorlab.tasks.reaching.live import planned_trials

        return planned_trials(manifest)

    def load_protocol(self, document):
        from motorlab.tasks.reaching.checks import load_reaching_document

        return load_reaching_document(document)

    def protocol_file_model(self) -> type:
        from motorlab.tasks.reaching.protocol import ReachingProtocolFile

        return ReachingProtocolFile

    def protocol_summary(self, protocol) -> str:
        return (
            f"reaching protocol '{protocol.name}', {len(protocol.targets.angles_deg)} directions, "
            f"{len(protocol.phases)} phases, {protocol.n_trials} trials"
        )

    def show_protocol(self, protocol, *, seating=None, as_json=False) -> str:
        import json

        from motorlab.errors import ProtocolError
        from motorlab.tasks.reaching.describe import describe_reaching, reaching_lines

        if seating is not None:
            raise ProtocolError(f"--seating: reaching protocol '{protocol.name}' has no seatings")
        info = describe_reaching(protocol)
        return json.dumps(info, indent=2) if as_json else "\n".join(reaching_lines(info))

    def show_schedule(self, protocol, participant, *, seating, seed, as_json) -> str:
        import json
        from collections import Counter

        from motorlab.errors import UsageError
        from motorlab.tasks.reaching.schedule import compile_reaching_schedule

        if seating is not None:
            raise UsageError(f"--seating: {self.option_notes['seating']}")
        plan = compile_reaching_schedule(protocol, participant, seed=seed)
        if as_json:
            return json.dumps(plan.to_dict(), indent=2)
        lines = [f"participant {plan.participant}: {len(plan.trials)} reaches"]
        for phase in protocol.phases:
            trials = plan.phase_trials(phase.name)
            kinds = Counter(t.rendered for t in trials)
            what = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
            lines.append(f"{phase.name:<16} {len(trials):>4} trials: {what}")
        return "\n".join(lines)

    def simulate_study(self, protocol_path: Path, out: Path, **options) -> list:
        from motorlab.tasks.reaching.simulate import simulate_reaching_study

        for unused in ("model", "seatings", "blocks"):
            options.pop(unused, None)
        return simulate_reaching_study(protocol_path, out, **options)

    def model_params_class(self, model: str) -> type:
        from motorlab.tasks.reaching.learner import ReachingLearnerParams

        return ReachingLearnerParams

    def plan_live_session(self, protocol, participant, *, seating, seed, blocks, options):
        from motorlab.tasks.reaching.live import check_reaching_options
        from motorlab.tasks.reaching.schedule import compile_reaching_schedule

        plan = compile_reaching_schedule(protocol, participant, seed=seed)
        return plan, tuple(check_reaching_options(protocol, plan, options))

    def claim_session(self, data, protocol, plan, *, device, resume, force):
        from motorlab.tasks.reaching.live import claim_session

        return claim_session(data, protocol, plan, device=device, resume=resume, force=force)

    def run_live_session(self, protocol, recorder, options, *, notes=()):
        from motorlab.tasks.reaching.live import run_reaching_session

        return run_reaching_session(protocol, recorder, options, passivity_lines=notes)

    def analyze_study(
        self, study: Path, *, options, jobs=None, progress=None, executor="local",
        scheduler=None, follow_links=False,
    ):  # fmt: skip
        from motorlab.tasks.reaching.batch import analyze_reaching_study

        return analyze_reaching_study(
            study, options=options, jobs=jobs, progress=progress, executor=executor,
            scheduler=scheduler, follow_links=follow_links,
        )  # fmt: skip

    def write_results(self, results, out: Path, *, force: bool = False) -> list[Path]:
        from motorlab.tasks.reaching.batch import write_reaching_results

        return write_reaching_results(results, out, force=force)

    def write_report(self, results: Path, outputs, *, study, protocol, example=None):
        """Write the reaching report (:mod:`.report`) of ``results`` to each output file.

        A reaching report has no example catch trial: ``example`` must be None.  Returns a
        :class:`motorlab.report.output.ReportWritten`.
        """
        from motorlab.tasks.reaching.report import write_reaching_report

        return write_reaching_report(
            results, outputs, study=study, protocol=protocol, example=example
        )


TASK = ReachingTask()
