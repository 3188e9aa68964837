"""motorlab-hold: an example motorlab task in a package of its own.

Hold the handle still in a target while the device pushes it with a constant bias force; the
measure is the hand's drift, which shrinks as the participant learns to compensate.  The task
is as small as a task can be and still touch every stage: its protocol (``task: hold``), a
simulated participant, its trial file's layout, a session recorded by motorlab's recorder, a
study analysis, a report and a BIDS motion export.  It registers itself through the
``motorlab.tasks`` entry point (``pyproject.toml``); motorlab needs no change to run it.
"""

from __future__ import annotations

import json
from pathlib import Path

from motorlab.tasks.base import Task


class HoldTask(Task):
    name = "hold"
    title = "hold still under a bias force (example task)"
    trial_kinds = ("hold",)
    session_word = "session"
    shipped_protocol = "hold"
    models = ("hand",)
    model_words = "the simulated hand"
    simulate_progress_label = "simulating hold trials"
    simulate_options = frozenset({"model", "params", "force"})
    demo_participants = 3

    @property
    def analysis_options(self):  # type: ignore[override]
        from motorlab_hold.analysis import HoldOptions

        return HoldOptions

    def shipped_protocol_path(self) -> Path:
        return Path(__file__).with_name("hold.yaml")

    @property
    def sample_layout(self):
        from motorlab_hold.layout import LAYOUT

        return LAYOUT

    @property
    def export_view(self):
        from motorlab_hold.export import VIEW

        return VIEW

    # protocol
    def load_protocol(self, document):
        from motorlab_hold.protocol import load_hold_document

        return load_hold_document(document)

    def protocol_file_model(self) -> type:
        from motorlab_hold.protocol import HoldProtocolFile

        return HoldProtocolFile

    def protocol_summary(self, protocol) -> str:
        return (
            f"hold protocol '{protocol.name}', {len(protocol.phases)} phases, "
            f"{protocol.n_trials} trials"
        )

    def show_protocol(self, protocol, *, seating=None, as_json=False) -> str:
        from motorlab.errors import UsageError

        if seating is not None:
            raise UsageError(f"--seating: hold protocol '{protocol.name}' has no seatings")
        phases = [p.model_dump() for p in protocol.phases]
        if as_json:
            return json.dumps({"name": protocol.name, "phases": phases}, indent=2)
        lines = [f"{protocol.name}: {protocol.title}  (sha256 {protocol.sha256[:12]})"]
        lines += [f"{p['name']:<12} {p['trials']:>4} trials, bias {p['bias_force_n']:g} N"
                  for p in phases]  # fmt: skip
        return "\n".join(lines)

    # simulate
    def model_params_class(self, model: str) -> type:
        from motorlab_hold.hand import HandParams

        return HandParams

    def simulate_study(self, protocol_path: Path, out: Path, **options) -> list:
        from motorlab_hold.simulate import simulate_hold_study

        for unused in ("model", "seatings", "blocks"):
            options.pop(unused, None)
        return simulate_hold_study(protocol_path, out, **options)

    def writes_truth(self, model: str) -> bool:
        return False

    # analysis and report
    def analyze_study(self, study: Path, *, options, jobs=None, progress=None,
                      executor="local", scheduler=None, follow_links=False):  # fmt: skip
        from motorlab_hold.analysis import analyze_hold_study

        return analyze_hold_study(study, options=options, follow_links=follow_links,
                                  progress=progress)  # fmt: skip

    def write_results(self, results, out: Path, *, force: bool = False):
        from motorlab_hold.analysis import write_hold_results

        return write_hold_results(results, out, force=force)

    def write_report(self, results: Path, outputs, *, study=None, protocol=None, example=None):
        from motorlab_hold.report import write_hold_report

        return write_hold_report(results, outputs, study=study, protocol=protocol,
                                 example=example)  # fmt: skip


TASK = HoldTask()
