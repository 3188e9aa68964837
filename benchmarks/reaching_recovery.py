"""How well the reaching analysis recovers simulated learners' state-space parameters.

Simulates ``--participants`` (20) participants of the shipped spontaneous-recovery protocol at
the learner's default parameters and noise into a temporary folder (or reuses ``--study``),
analyses it with ``motorlab analyze``'s library call (the adaptation index of the recorded
channel trials, the same path as ``benchmarks/reaching.py``; one bootstrap resample, since
only the point fits are measured) and prints JSON: the median over participants of
``|estimate / truth - 1|`` for the time constants ``1 / (1 - A)`` and the learning rates of
the two-state fits the analysis wrote (``analysis``), the group fit's relative errors, and the
fitted gains.  The truth is each participant's ``model_params`` in its session.json.  For
comparison the curves the analysis wrote are refitted three other ways (``variants``): the
gain fixed at 1 on the adaptation alone (the analysis before the gain existed), the gain
fitted on the adaptation alone, and the gain fitted with the direction errors (what the
analysis does, refitted here as a check).

    python benchmarks/reaching_recovery.py [--participants 20] [--jobs 2] [--seed 0]
                                           [--study STUDY]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import numpy as np

from motorlab.analysis.statespace import fit_group_state_space, fit_state_space
from motorlab.recording import StudyLayout, read_manifest
from motorlab.tasks.reaching.batch import ReachingOptions, analyze_reaching_study
from motorlab.tasks.reaching.simulate import simulate_reaching_study

PROTOCOL = Path(__file__).resolve().parents[1] / "protocols" / "reaching-spontaneous-recovery.yaml"
#: Reported quantity -> its truth from the learner's parameters.
QUANTITIES = {
    "tau_slow_trials": lambda p: 1.0 / (1.0 - p["a_slow"]),
    "b_slow": lambda p: p["b_slow"],
    "tau_fast_trials": lambda p: 1.0 / (1.0 - p["a_fast"]),
    "b_fast": lambda p: p["b_fast"],
}
#: Refits of the analysis's curves: label -> (gain, whether the error measure is used).
VARIANTS = {
    "gain_fixed": (None, False),
    "gain_fit_adaptation_only": ("fit", False),
    "gain_fit_with_errors": ("fit", True),
}


def _errors(values: dict, truth: dict) -> dict[str, float]:
    return {k: abs(float(values[k]) / make(truth) - 1.0) for k, make in QUANTITIES.items()}


def _values(fit) -> dict[str, float]:
    return {**fit.params, **fit.time_constants}


def _summary(per_participant: list[dict], gains: list[float], group: dict, group_gain: float):
    return {
        "median_relative_error": {
            k: round(statistics.median(e[k] for e in per_participant), 4) for k in QUANTITIES
        },
        "gain_median": round(statistics.median(gains), 4),
        "gain_range": [round(min(gains), 4), round(max(gains), 4)],
        "group_relative_error": {k: round(v, 4) for k, v in group.items()},
        "group_gain": round(group_gain, 4),
    }


def measure(study: Path, jobs: int) -> dict:
    truth = {
        ref.participant: read_manifest(ref.manifest_path)["model_params"]
        for ref in StudyLayout(study).find_sessions()
    }
    res = analyze_reaching_study(study, options=ReachingOptions(bootstrap=1), jobs=jobs)
    people = sorted(truth)
    group_truth = {k: statistics.mean(truth[p][k] for p in people) for k in truth[people[0]]}
    fits = res.fits[res.fits["model"] == "two-state"].set_index("participant")
    out: dict = {"participants": len(people)}
    out["analysis"] = _summary(
        [_errors(fits.loc[p], truth[p]) for p in people],
        [float(fits.loc[p, "gain"]) for p in people],
        _errors(fits.loc["group"], group_truth),
        float(fits.loc["group", "gain"]),
    )
    curves = res.curves[res.curves["participant"] != "group"]
    wide = {
        col: curves.pivot(index="participant", columns="run", values=col).loc[people]
        for col in ("perturbation", "clamped", "measured", "error")
    }
    fs = wide["perturbation"].to_numpy(float)
    cs = wide["clamped"].to_numpy(bool)
    ys = wide["measured"].to_numpy(float)
    zs = wide["error"].to_numpy(float)
    out["measured_trials_per_participant"] = int(np.median(np.isfinite(ys).sum(axis=1)))
    out["error_trials_per_participant"] = int(np.median(np.isfinite(zs).sum(axis=1)))
    out["variants"] = {}
    for label, (gain, with_error) in VARIANTS.items():
        errors, gains = [], []
        for i, p in enumerate(people):
            fit = fit_state_space(
                fs[i], ys[i], clamp=cs[i], gain=gain, error=zs[i] if with_error else None
            )
            errors.append(_errors(_values(fit), truth[p]))
            gains.append(fit.gain)
        group = fit_group_state_space(fs, ys, clamp=cs, gain=gain, error=zs if with_error else None)
        out["variants"][label] = _summary(
            errors, gains, _errors(_values(group), group_truth), group.gain
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=None, help="Analyse this study instead.")
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0, help="Simulation seed.")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        study = args.study
        if study is None:
            study = Path(tmp) / "study"
            simulate_reaching_study(
                PROTOCOL, study, participants=args.participants, seed=args.seed, jobs=args.jobs
            )
        out = {
            "protocol": PROTOCOL.name if args.study is None else None,
            **measure(study, args.jobs),
        }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
