"""A small study built from synthetic arrays, without the session loop, and its pinned numbers.

The trial files are written by the session recorder from hand paths drawn by
:func:`motorlab.analysis.synthetic.catch_trial` (known frequency paths, an explicit generator)
and block 2 / force from :func:`motorlab.engine.simulate`, so the study does not depend on how
``motorlab simulate`` runs its trials (first and last ticks, safety, sample layout beyond the
fields the analysis reads).  ``tests/data/golden/analysis-small.json`` holds the numbers the
analysis gave on this study *before* the batch was made faster; regenerate it only for a
deliberate change of results, with numpy's AVX2 kernels as the suite runs it
(``NPY_DISABLE_CPU_FEATURES`` set to tests/_kernels.py's ``AVX512_TARGETS``)::

    python tests/analysis/_golden_study.py
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PROTOCOL = ROOT / "tests" / "data" / "protocols" / "minimal.yaml"
GOLDEN = ROOT / "tests" / "data" / "golden" / "analysis-small.json"
PARTICIPANTS = ("P01", "P02", "P03", "P04")
SEATINGS = ("A", "B")
#: Catch level -> (linf offset from the trial's start frequency in Hz, tau in 1/s).
LEVEL_PATH = {"high-soft": (0.30, 1.0), "high": (0.40, 1.6), "high-hard": (0.45, 2.4),
              "high-g": (0.35, 0.8)}  # fmt: skip
#: Every table the golden file pins, with the columns compared.
TABLES = ("fits", "anova", "pairwise", "trials")
BOOTSTRAP = 200


def _trial_arrays(spec, rng: np.random.Generator, offset_hz: float):
    from motorlab.analysis.synthetic import catch_trial
    from motorlab.engine import simulate
    from motorlab.recording import Phase, empty_samples, empty_timing

    switch = spec.switch_time_s if spec.kind == "catch" else spec.duration_s
    catch = spec.kind == "catch"
    linf, tau = LEVEL_PATH.get(spec.system_names[-1], (0.0, 1.0)) if catch else (0.0, 1.0)
    start_hz = spec.systems[0].fn_hz + offset_hz
    syn = catch_trial(
        rng=rng, l0_hz=start_hz, linf_hz=start_hz + linf, tau_per_s=tau, t_catch_s=switch,
        duration_s=spec.duration_s, rate_hz=spec.rate_hz, amplitude_m=0.04,
        sensor_noise_m=1e-5,
    )  # fmt: skip
    n = syn.t_s.size
    segments = [(0, spec.systems[0])]
    if spec.kind == "catch":
        segments.append((round(switch * spec.rate_hz), spec.systems[-1]))
    sim = simulate(segments, syn.x1_m, syn.v1_m_s, spec.rate_hz)
    samples = empty_samples(n)
    samples["t_s"] = syn.t_s
    samples["x1_m"] = syn.x1_m
    samples["v1_m_s"] = syn.v1_m_s
    samples["x2_m"] = sim.x2
    samples["v2_m_s"] = sim.v2
    samples["a2_m_s2"] = sim.a2
    samples["force_n"] = sim.force
    samples["force_cmd_n"] = sim.force
    after = syn.t_s >= switch if spec.kind == "catch" else np.zeros(n, bool)
    samples["system"] = after.astype(np.uint8)
    samples["phase"] = np.where(after, Phase.AFTER_SWITCH, Phase.BEFORE_SWITCH)
    timing = empty_timing(n)
    timing["t_s"] = syn.t_s
    events = [{"t_s": 0.0, "type": "start"}]
    if spec.kind == "catch":
        events.append({"t_s": switch, "type": "switch", "from": spec.system_names[0],
                       "to": spec.system_names[-1]})  # fmt: skip
    events.append({"t_s": float(syn.t_s[-1]), "type": "end"})
    return samples, timing, events


def build_study(root: Path) -> Path:
    """Write the small study into ``root`` (4 participants x 2 seatings); return ``root``."""
    from motorlab.protocol import compile_schedule, load_protocol
    from motorlab.session.machine import CompletedTrial
    from motorlab.session.seating import SeatingRecorder
    from motorlab.session.trial import TrialData, TrialSpec

    protocol = load_protocol(PROTOCOL)

    def clock() -> str:
        return "2026-01-01T00:00:00.000000Z"

    for p_index, participant in enumerate(PARTICIPANTS):
        for s_index, seating in enumerate(SEATINGS):
            plan = compile_schedule(protocol, participant, seating, seed=0)
            rate = float(protocol.seating(seating).settings.rates.haptic_hz)
            with SeatingRecorder.open(
                root, protocol, plan, device="synthetic", clock=clock
            ) as recorder:
                for run, planned in enumerate((*plan.learning, *plan.catch), start=1):
                    spec = TrialSpec(
                        participant=participant, seating=seating, run=run, kind=planned.kind,
                        systems=tuple(protocol.system(n) for n in planned.systems),
                        system_names=planned.systems, duration_s=planned.duration_s,
                        rate_hz=rate, switch_time_s=planned.switch_time_s,
                        feedback=planned.feedback, block=planned.block,
                        position=planned.position,
                    )  # fmt: skip
                    rng = np.random.default_rng([p_index, s_index, run])
                    samples, timing, events = _trial_arrays(spec, rng, 0.02 * (p_index - 1.5))
                    done = CompletedTrial(
                        run=run, kind=planned.kind, block=planned.block,
                        position=planned.position, systems=planned.systems,
                        frequency_hz=None, verdict=None, within=None,
                    )  # fmt: skip
                    recorder.record(
                        spec, TrialData(samples, timing, events), done,
                        device="synthetic", started_utc=clock(),
                    )  # fmt: skip
                recorder.finish({"met": True}, status="complete")
    return root


def _plain(value):
    if isinstance(value, float | np.floating):
        return None if math.isnan(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if value is None or value is __import__("pandas").NA:
        return None
    return value


def results_numbers(results) -> dict:
    """The pinned part of a :class:`~motorlab.analysis.results.StudyResults`: every table's rows."""
    out = {}
    for name in TABLES:
        frame = getattr(results, name)
        out[name] = {
            "columns": list(frame.columns),
            "rows": [[_plain(v) for v in row] for row in frame.itertuples(index=False)],
        }
    return out


def analyse(root: Path, *, jobs: int = 1):
    from motorlab.analysis.batch import AnalysisOptions, analyze_study

    return analyze_study(root, options=AnalysisOptions(bootstrap=BOOTSTRAP), jobs=jobs)


def main() -> None:
    """Write the golden file; with ``--print``, print the numbers (JSON) instead."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        study = build_study(Path(tmp) / "study")
        numbers = results_numbers(analyse(study))
    if "--print" in sys.argv[1:]:
        print(json.dumps(numbers))
        return
    GOLDEN.write_text(json.dumps(numbers, indent=0, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}", file=sys.stderr)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
