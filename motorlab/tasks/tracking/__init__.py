"""Continuous tracking of a sum of sinusoids, analysed in the frequency domain.

A participant tracks a target moving as a sum of sinusoids on one or both axes, through a plant
from hand to cursor (direct, a rotation, a mirror, or a resonance-engine system whose force the
hand feels).  The analysis is system identification: per trial, the hand's response to the
target at every excited frequency (2x2 gain matrices for a planar target, after Yang, Cowan &
Haith 2021), the tracking error and its noise floor; per participant and phase, learning curves
and a crossover-model fit (McRuer & Jex 1967).  The protocol (:mod:`.protocol`), target and
plants (:mod:`.signals`), simulated tracker (:mod:`.tracker`), sessions (:mod:`.simulate`),
analysis (:mod:`.measures`, :mod:`.fit`, :mod:`.analysis`), report (:mod:`.report`) and export
view (:mod:`.export`) live here; :data:`TASK` declares them to the registry.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

from motorlab.tasks.base import Task


class TrackingTask(Task):
    name = "tracking"
    title = "continuous tracking of a sum of sinusoids"
    trial_kinds = ("track",)
    session_word = "session"
    shipped_protocol = "tracking-rotation"
    models = ("tracker",)
    model_words = "the simulated tracker"
    simulate_progress_label = "simulating tracking trials"
    simulate_options = frozenset({"model", "params", "force"})
    option_notes: ClassVar[dict[str, str]] = {
        "seating": "a tracking protocol has no seatings (one session per participant)",
        "blocks": "a tracking protocol has no catch blocks (shorten its phases instead)",
        "fast": "a tracking session runs in real time (simulate a tracking study with "
        "'motorlab simulate')",
    }
    #: ``motorlab demo``: three simulated trackers through the shipped rotation protocol
    #: (20 trials of 30 s at 500 Hz each).
    demo_participants: ClassVar[int] = 3

    @property
    def analysis_options(self):  # type: ignore[override]
        from motorlab.tasks.tracking.analysis import TrackingOptions

        return TrackingOptions

    @property
    def sample_layout(self):
        from motorlab.tasks.tracking.layout import LAYOUT

        return LAYOUT

    def describe_trial(self, record) -> list[str]:
        meta = record.metadata
        return [f"phase {meta.get('phase')} (trial {meta.get('index_in_phase')}), plant "
                f"{meta.get('plant', {}).get('kind')}"]  # fmt: skip

    @property
    def export_view(self):
        from motorlab.tasks.tracking.export import VIEW

        return VIEW

    # -- protocol ----------------------------------------------------------------------------

    def load_protocol(self, document):
        from motorlab.tasks.tracking.protocol import load_tracking_document

        return load_tracking_document(document)

    def protocol_file_model(self) -> type:
        from motorlab.tasks.tracking.protocol import TrackingProtocolFile

        return TrackingProtocolFile

    def protocol_summary(self, protocol) -> str:
        axes = "x and y" if protocol.planar else "x"
        n = len(protocol.target.x_frequencies_hz) + len(protocol.target.y_frequencies_hz)
        return (
            f"tracking protocol '{protocol.name}', {len(protocol.phases)} phases, "
            f"{protocol.n_trials} trials of {protocol.trial_s:g} s, {n} sinusoids on {axes}"
        )

    def show_protocol(self, protocol, *, seating=None, as_json=False) -> str:
        from motorlab.errors import UsageError
        from motorlab.tasks.tracking.protocol import target_amplitudes

        if seating is not None:
            raise UsageError(f"--seating: tracking protocol '{protocol.name}' has no seatings")
        x_amp, y_amp = target_amplitudes(protocol)
        data = {
            "name": protocol.name,
            "trial_s": protocol.trial_s,
            "target": {
                **protocol.target.model_dump(),
                "x_amplitudes_m": list(x_amp),
                "y_amplitudes_m": list(y_amp),
            },
            "phases": [p.model_dump() for p in protocol.phases],
        }
        if as_json:
            return json.dumps(data, indent=2)
        t = protocol.target
        lines = [f"{protocol.name}: {protocol.title}  (sha256 {protocol.sha256[:12]})",
                 f"trials of {protocol.trial_s:g} s: lead-in {t.lead_in_s:g} s, "
                 f"{protocol.periods} x {t.period_s:g} s analysed"]  # fmt: skip
        for axis, freqs, amps in (
            ("x", t.x_frequencies_hz, x_amp),
            ("y", t.y_frequencies_hz, y_amp),
        ):
            if freqs:
                lines.append(f"{axis}: " + ", ".join(f"{f:g} Hz {a * 1e3:.1f} mm"
                                                     for f, a in zip(freqs, amps, strict=True)))  # fmt: skip
        for p in protocol.phases:
            plant = {k: v for k, v in p.plant.model_dump().items() if k != "kind"}
            extra = ", ".join(f"{k} {v:g}" for k, v in plant.items())
            lines.append(f"{p.name:<14} {p.trials:>4} trials, {p.plant.kind}"
                         + (f" ({extra})" if extra else ""))  # fmt: skip
        return "\n".join(lines)

    def show_schedule(self, protocol, participant, *, seating, seed, as_json) -> str:
        from motorlab.errors import UsageError
        from motorlab.tasks.tracking.describe import schedule_lines

        if seating is not None:
            raise UsageError(f"--seating: {self.option_notes['seating']}")
        return schedule_lines(protocol, participant, seed=seed, as_json=as_json)

    def save_bode(self, protocol, seating, out) -> None:
        from motorlab.errors import UsageError
        from motorlab.tasks.tracking.describe import save_plant_bode

        if seating is not None:
            raise UsageError(f"--seating: {self.option_notes['seating']}")
        save_plant_bode(protocol, out)

    # -- simulate ----------------------------------------------------------------------------

    def model_params_class(self, model: str) -> type:
        from motorlab.tasks.tracking.tracker import TrackerParams

        return TrackerParams

    def simulate_study(self, protocol_path: Path, out: Path, **options) -> list:
        from motorlab.tasks.tracking.simulate import simulate_tracking_study

        for unused in ("model", "seatings", "blocks"):
            options.pop(unused, None)
        return simulate_tracking_study(protocol_path, out, **options)

    # -- live sessions -------------------------------------------------------------------------

    def plan_live_session(self, protocol, participant, *, seating, seed, blocks, options):
        from motorlab.tasks.tracking.live import plan_live

        return plan_live(protocol, participant, seed=seed, options=options)

    def claim_session(self, data, protocol, plan, *, device, resume, force):
        from motorlab.tasks.tracking.live import claim_session

        return claim_session(data, protocol, plan, device=device, resume=resume, force=force)

    def run_live_session(self, protocol, recorder, options, *, notes=()):
        from motorlab.tasks.tracking.live import run_tracking_session

        return run_tracking_session(protocol, recorder, options, notes=notes)

    # -- analysis and report -----------------------------------------------------------------

    def analyze_study(self, study: Path, *, options, jobs=None, progress=None,
                      executor="local", scheduler=None, follow_links=False):  # fmt: skip
        from motorlab.tasks.tracking.analysis import analyze_tracking_study

        return analyze_tracking_study(study, options=options, follow_links=follow_links,
                                      progress=progress)  # fmt: skip

    def write_results(self, results, out: Path, *, force: bool = False):
        from motorlab.tasks.tracking.analysis import write_tracking_results

        return write_tracking_results(results, out, force=force)

    def write_report(self, results: Path, outputs, *, study=None, protocol=None, example=None):
        from motorlab.tasks.tracking.report import write_tracking_report

        return write_tracking_report(results, outputs, study=study, protocol=protocol,
                                     example=example)  # fmt: skip


TASK = TrackingTask()
