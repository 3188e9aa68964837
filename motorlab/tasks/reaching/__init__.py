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
    run_options = frozenset()
    simulate_options = frozenset({"model", "params", "force"})
    option_notes: ClassVar[dict[str, str]] = {
        "seating": "a reaching protocol has no seatings (one session per participant)",
        "blocks": "a reaching protocol has no catch blocks (shorten its phases instead)",
        "fast": "a reaching session runs in real time (simulate a reaching study with "
        "'motorlab simulate')",
    }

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

    def load_protocol(self, document):
        from motorlab.tasks.reaching.protocol import load_reaching_document

        return load_reaching_document(document)

    def describe_protocol(self, protocol):
        from motorlab.tasks.reaching.protocol import describe_reaching, reaching_lines

        info = describe_reaching(protocol)
        return info, reaching_lines(info)

    def protocol_json_schema(self) -> dict:
        from motorlab.tasks.reaching.protocol import ReachingProtocolFile

        return ReachingProtocolFile.model_json_schema()

    def simulate_study(self, protocol_path: Path, out: Path, **options) -> list:
        from motorlab.tasks.reaching.simulate import simulate_reaching_study

        options.pop("model", None)
        options.pop("seatings", None)
        options.pop("blocks", None)
        return simulate_reaching_study(protocol_path, out, **options)

    def run_session(self, protocol, data: Path, **options):
        raise NotImplementedError  # filled by the one live runner

    def analyze_study(self, study: Path, *, options, jobs=None, progress=None, **more):
        from motorlab.tasks.reaching.batch import analyze_reaching_study

        return analyze_reaching_study(study, options=options, jobs=jobs, progress=progress)

    def write_results(self, results, out: Path) -> list[Path]:
        from motorlab.tasks.reaching.batch import write_reaching_results

        return write_reaching_results(results, out)

    def write_report(self, results: Path, outputs, *, study, protocol, example=None):
        raise NotImplementedError  # moves here from motorlab.pipeline


TASK = ReachingTask()
