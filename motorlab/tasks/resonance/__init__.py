"""The resonance task with catch trials and equivalent transfer functions.

Shake the handle to excite a virtual mass-spring-damper at resonance; its parameters switch
mid-trial in catch trials (SPEC.md).  Its engine, protocol model, schedule, session loop and
analysis are the shared rooms' original modules; this package declares them as one task.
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
    shipped_protocol = "resonance-catch"
    models = ("phenomenological", "adaptive")
    run_options = frozenset({"seating", "blocks", "fast"})
    simulate_options = frozenset({"seating", "blocks", "model", "params"})
    option_notes: ClassVar[dict[str, str]] = {
        "force": "resonance simulations never replace a study; simulate into a new folder",
    }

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

    def load_protocol(self, document):
        from motorlab.protocol.loader import load_resonance_document

        return load_resonance_document(document)

    def describe_protocol(self, protocol):
        from motorlab.protocol.describe import describe, describe_lines

        info = describe(protocol)
        return info, describe_lines(info)

    def protocol_json_schema(self) -> dict:
        from motorlab.protocol.schema import resonance_json_schema

        return resonance_json_schema()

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

    def run_session(self, protocol, data: Path, **options):
        raise NotImplementedError  # filled by the one live runner

    def analyze_study(self, study: Path, *, options, jobs=None, progress=None, **more):
        from motorlab.analysis.batch import analyze_study

        return analyze_study(study, options=options, jobs=jobs, progress=progress, **more)

    def write_results(self, results, out: Path) -> list[Path]:
        from motorlab.analysis.batch import write_results

        return write_results(results, out)

    def write_report(self, results: Path, outputs, *, study, protocol, example=None):
        raise NotImplementedError  # moves here from motorlab.pipeline


TASK = ResonanceTask()
