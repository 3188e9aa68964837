"""The resonance task with catch trials and equivalent transfer functions.

Shake the handle to excite a virtual mass-spring-damper at resonance; its parameters switch
mid-trial in catch trials (SPEC.md).  Its engine, protocol model, schedule, simulation and
analysis are the shared rooms' original modules; its live session (:mod:`.live`, on the shared
:class:`~motorlab.session.runner.LiveRunner`) and its report are here; this package declares
them as one task.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from motorlab.tasks.base import Task


def _analysis_options():
    from motorlab.analysis.batch import AnalysisOptions

    return AnalysisOptions


class ResonanceTask(Task):
    name = "resonance"
    title = "resonance with catch trials and equivalent systems"
    trial_kinds = ("learning", "catch", "washout")
    session_word = "seating"
    shipped_protocol = "erdogan2014-resonance"
    models = ("phenomenological", "adaptive")
    model_words = "phenomenological or adaptive participants"
    run_options = frozenset({"seating", "blocks", "fast"})
    simulate_options = frozenset({"seating", "blocks", "model", "params"})
    option_notes: ClassVar[dict[str, str]] = {
        "force": "resonance simulations never replace a study; simulate into a new folder",
    }
    #: ``motorlab demo``: four phenomenological participants in seatings S1 and S5 of the
    #: shipped protocol, three catch blocks each (a study small enough for a demo).
    demo_participants: ClassVar[int] = 4
    demo_seatings: ClassVar[tuple[str, ...]] = ("S1", "S5")
    demo_blocks: ClassVar[int | None] = 3

    @property
    def analysis_options(self):  # type: ignore[override]
        return _analysis_options()

    # -- trial files (recording, inspect, export) ---------------------------------------------

    @property
    def sample_layout(self):
        """The per-tick sample message its trial files hold (a ``SampleLayout``)."""
        from motorlab.tasks.resonance.layout import LAYOUT

        return LAYOUT

    def describe_trial(self, record) -> list[str]:
        """What ``motorlab inspect`` prints for one of its trials, after the ticks line."""
        from motorlab.tasks.resonance.layout import describe_trial

        return describe_trial(record)

    @property
    def export_view(self):
        """What the exports write for its trials (a ``motorlab.export.view.ExportView``)."""
        from motorlab.tasks.resonance.export import VIEW

        return VIEW

    #: Hand and block positions and the force (the console's live traces).
    console_traces: ClassVar[tuple[str, ...] | None] = ("x1_m", "x2_m", "force_n")

    def trial_result(self, record) -> dict[str, float | None]:
        from motorlab.tasks.resonance.live import trial_result

        return trial_result(record)

    def planned_trials(self, manifest) -> int | None:
        from motorlab.tasks.resonance.live import planned_trials

        return planned_trials(manifest)

    def load_protocol(self, document):
        from motorlab.protocol.loader import load_resonance_document

        return load_resonance_document(document)

    def protocol_file_model(self) -> type:
        from motorlab.protocol.models import ProtocolFile

        return ProtocolFile

    def protocol_summary(self, protocol) -> str:
        return (
            f"protocol '{protocol.name}', {len(protocol.systems)} systems, "
            f"{len(protocol.seatings)} seatings"
        )

    def show_protocol(self, protocol, *, seating=None, as_json=False) -> str:
        from motorlab.tasks.resonance.describe import show_lines

        return show_lines(protocol, seating, as_json=as_json)

    def show_schedule(self, protocol, participant, *, seating, seed, as_json) -> str:
        from motorlab.errors import UsageError
        from motorlab.tasks.resonance.describe import schedule_lines

        if seating is None:
            raise UsageError("--seating: a resonance protocol needs the seating (e.g. S1)")
        return schedule_lines(protocol, participant, seating=seating, seed=seed, as_json=as_json)

    def save_bode(self, protocol, seating, out) -> None:
        from motorlab.errors import UsageError
        from motorlab.report.figures import save_bode

        if seating is None:
            raise UsageError("--seating: a resonance protocol needs the seating (e.g. S1)")
        save_bode(protocol, seating, out)

    def simulate_study(self, protocol_path: Path, out: Path, **options) -> list:
        from motorlab.session.simulate import simulate_study

        progress = options.pop("progress", None)
        options.pop("force", None)
        options["model"] = options.get("model") or self.models[0]
        return simulate_study(
            protocol_path,
            out,
            progress=None if progress is None else (lambda _r, done, total: progress(done, total)),
            **options,
        )

    def model_params_class(self, model: str) -> type:
        from motorlab.devices.params import model_params_class

        return model_params_class(model)

    def writes_truth(self, model: str) -> bool:
        return model == "phenomenological"  # the adaptive participant has no closed-form truth

    def plan_live_session(self, protocol, participant, *, seating, seed, blocks, options):
        from motorlab.errors import UsageError
        from motorlab.protocol import compile_schedule
        from motorlab.session.live import check_options

        if seating is None:
            raise UsageError("--seating: a resonance protocol needs the seating to run (e.g. S1)")
        check_options(options)
        return compile_schedule(protocol, participant, seating, seed=seed, blocks=blocks), ()

    def claim_session(self, data, protocol, plan, *, device, resume, force):
        from motorlab.session.seating import SeatingRecorder

        return SeatingRecorder.claim(
            data, protocol, plan, device=device, resume=resume, force=force
        )

    def run_live_session(self, protocol, recorder, options, *, notes=()):
        from motorlab.tasks.resonance.live import run_live_session

        return run_live_session(protocol, recorder, options)

    def analyze_study(
        self, study: Path, *, options, jobs=None, progress=None, executor="local",
        scheduler=None, follow_links=False,
    ):  # fmt: skip
        from motorlab.analysis.batch import analyze_study

        return analyze_study(
            study, options=options, jobs=jobs, progress=progress, executor=executor,
            scheduler=scheduler, follow_links=follow_links,
        )  # fmt: skip

    def write_results(self, results, out: Path, *, force: bool = False) -> list[Path]:
        from motorlab.analysis.batch import write_results

        return write_results(results, out, task=self.name, force=force)

    def write_report(self, results: Path, outputs, *, study, protocol, example=None):
        """Write the resonance report (:mod:`.report`) of ``results`` to each output file.

        ``example`` is ``PARTICIPANT:SEATING:RUN`` (text or parsed): the catch trial shown for
        that seating.  Returns a :class:`motorlab.report.output.ReportWritten`.
        """
        from motorlab.tasks.resonance.report_study import write_resonance_report

        return write_resonance_report(
            results, outputs, study=study, protocol=protocol, example=example
        )


TASK = ResonanceTask()
