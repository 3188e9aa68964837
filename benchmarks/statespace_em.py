"""Recovery of simulated learners' state-space parameters: least squares against EM.

For each shipped reaching design (``reaching-spontaneous-recovery`` and
``reaching-curl-channel``) every simulated participant gets its own compiled schedule (the
random channel trials differ), ``f`` and the clamp flags from it as the reaching learner reads
them.  What is measured and fitted (``--measure``):

- ``reaching`` (the default): what the reaching analysis fits
  (:func:`motorlab.tasks.reaching.statespace_tables.participant_statespace`): the adaptation
  on the channel trials, and the error measure of every other trial,
  ``tan(initial direction error)`` (:func:`motorlab.tasks.reaching.study.model_error`), with
  the output gain fitted (``gain="fit"``, ``error=``).  The direction error is the simulated
  reaching learner's own (:class:`~motorlab.tasks.reaching.learner.ReachingLearner`, default
  parameters): its reach of each trial of the schedule with its adaptation set to the noisy
  state ``s(n)``, so it carries the learner's aim noise (sd 2 deg) and motor-noise force
  (sd 0.5 N), measured by :func:`~motorlab.tasks.reaching.measures.reach_measures` as the
  analysis does;
- ``channel``: the adaptation on the channel trials only, gain fixed at 1, no error measure
  (the benchmark as it was first written).

Learners follow the two-state
model at two sets of rates: ``smith``, the reaching learner's defaults (Smith et al. 2006's
illustration: A_f 0.92, B_f 0.03, A_s 0.996, B_s 0.004), and ``forcefield``, rates inside the
ranges fits to force-field data report (A_f 0.8, B_f 0.2, A_s 0.99, B_s 0.03; the set
``MID`` of ``tests/reaching/test_statespace.py``), in two noise cases:

- ``output``: measurement noise only (sd ``--output-sd``, 0.05 of the full adaptation);
- ``state``: the same, plus state noise of sd ``--state-sd`` (0.01) per process per trial;
- ``albert``: the noise of the Shadmehr lab's EM toolbox (v1.1, Albert 2017; the code of
  Albert & Shadmehr 2018, J Neurophysiol 119: 1367), tutorial.m, PART 2: state variance
  1.694 deg^2 per process per trial and motor-output variance 1.037 deg^2 with a 30 deg
  perturbation, so sd 0.0434 and 0.0339 of the full adaptation.

A third rate set, ``albert``, is that tutorial's learner (a_f 0.556, b_f 0.213, a_s 0.985,
b_s 0.097).  ``--rates``, ``--cases`` and ``--designs`` run a part of the table.

Printed as JSON: per rate set, design and case, the median over ``--learners`` (40) of
``|estimate / truth - 1|`` for ``1 / (1 - A_f)``, ``1 / (1 - A_s)``, ``B_f`` and ``B_s``, for
least squares and EM fitted to the same data in the same run, and their ratio (EM / LSQ).
With ``--from-truth`` EM is also run from the true parameters (the error measure's line
and noise: their regression on the true ``f - s``), to tell the estimator's limit from the
design's: how often EM's fit ends lower than EM from the truth, and that fit's errors.
``--learners 0`` skips the recovery part.  Then model selection: ``--selection`` (100)
two-state learners (``smith`` rates) and as many one-state learners (A 0.99, B 0.03) per
design and case (``--truths``: one kind only), the share for which EM's BIC picks the true
number of states (and least squares' BIC, for comparison), and over the first ``--cv`` (20)
of them the share picked by EM's 5-block cross-validated likelihood.  With both truths, per
method the ceiling of any criterion that thresholds the likelihood-ratio statistic
``2 (ln L_two - ln L_one)`` (BIC, AIC, a likelihood-ratio test at any level): the best, over
thresholds, of the smaller share called right, the ROC area, and the two-state learners above
the one-state learners' 95th percentile: a 5 % test with the exact null (:func:`separability`).
Finished rows and a running tally of the selection go to stderr as they are made.

    python benchmarks/statespace_em.py [--learners 40] [--selection 100] [--cv 20]
                                       [--jobs 2] [--seed 0] [--rates ...] [--cases ...]
                                       [--designs ...] [--measure reaching|channel]
                                       [--from-truth] [--truths 2 1]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd

from motorlab.analysis.statespace import fit_state_space
from motorlab.analysis.statespace_checks import compare_state_space_models
from motorlab.analysis.statespace_em import _em, simulate_noisy_state_space
from motorlab.analysis.statespace_fit import prepare
from motorlab.analysis.statespace_kalman import EMParams
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.learner import (
    ReachingLearner,
    error_clamped,
    exposure_perturbation,
    perturbation_size,
    target_position_m,
)
from motorlab.tasks.reaching.measures import reach_measures
from motorlab.tasks.reaching.schedule import compile_reaching_schedule
from motorlab.tasks.reaching.study import model_error

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"
DESIGNS = ("reaching-spontaneous-recovery", "reaching-curl-channel")
TWO = {"a_fast": 0.92, "b_fast": 0.03, "a_slow": 0.996, "b_slow": 0.004}
FORCEFIELD = {"a_fast": 0.8, "b_fast": 0.2, "a_slow": 0.99, "b_slow": 0.03}
# The rates of the Shadmehr lab's EM toolbox (v1.1, Albert 2017), tutorial.m, PART 2: the
# two-state learner its tutorial simulates and fits with EM.
ALBERT = {"a_fast": 0.556, "b_fast": 0.213, "a_slow": 0.985, "b_slow": 0.097}
RATES = {"smith": TWO, "forcefield": FORCEFIELD, "albert": ALBERT}
# The same tutorial's noise, sigma_x^2 = 1.694 deg^2 per process per trial (one variance for
# both processes) and sigma_u^2 = 1.037 deg^2 for the motor output, with a 30 deg perturbation;
# as sd in units of the full adaptation (the perturbation): sqrt(variance) / 30.
PERTURBATION_DEG = 30.0
ALBERT_NOISE_SD = {
    "state": math.sqrt(1.694) / PERTURBATION_DEG,
    "output": math.sqrt(1.037) / PERTURBATION_DEG,
}
CASES = ("output", "state", "albert")
MEASURES = ("reaching", "channel")
ONE = {"a": 0.99, "b": 0.03}
QUANTITIES = {
    "tau_fast_trials": lambda p: 1.0 / (1.0 - p["a_fast"]),
    "tau_slow_trials": lambda p: 1.0 / (1.0 - p["a_slow"]),
    "b_fast": lambda p: p["b_fast"],
    "b_slow": lambda p: p["b_slow"],
}


@cache
def _protocol(design: str):
    return load_protocol(PROTOCOLS / f"{design}.yaml", task="reaching")


def schedule(design: str, participant: str) -> tuple[np.ndarray, np.ndarray]:
    """``f`` and the clamp flags of one participant's compiled schedule."""
    plan = compile_reaching_schedule(_protocol(design), participant)
    exposure = exposure_perturbation(plan.trials)
    f = np.array([perturbation_size(t, exposure) for t in plan.trials])
    clamp = np.array([error_clamped(t) for t in plan.trials])
    return f, clamp


def direction_error(design: str, participant: str, s: np.ndarray) -> np.ndarray:
    """The reaching analysis's error measure of one participant whose adaptation on trial n
    is ``s[n]``: ``tan(initial direction error)`` of the reaching learner's reach on every
    trial that is not clamped, NaN on the others (:func:`model_error`).

    The learner (default parameters, the participant's own seed) makes each unclamped
    trial's reach with its state set to ``s[n]`` (its push depends on the sum alone) and
    trial ``n``'s own noise stream, and :func:`reach_measures` reads the reach as the
    analysis reads a recorded one.
    """
    protocol = _protocol(design)
    plan = compile_reaching_schedule(protocol, participant)
    learner = ReachingLearner(
        participant=participant, seed=plan.seed, exposure=exposure_perturbation(plan.trials)
    )
    rate = float(protocol.rates.haptic_hz)
    start = np.zeros(2)
    angle = np.full(len(plan.trials), np.nan)
    for n, trial in enumerate(plan.trials):
        if error_clamped(trial):
            continue
        learner.x_fast, learner.x_slow, learner.trials_done = float(s[n]), 0.0, n
        target = target_position_m(trial.direction_deg, protocol.targets.distance_m, start)
        reach = learner.reach(trial, start_m=start, target_m=target, rate_hz=rate)
        angle[n] = reach_measures(
            reach.t_s, reach.hand_m, reach.velocity_m_s, start, target
        ).initial_direction_error_deg
    clamp = np.array([error_clamped(t) for t in plan.trials])
    adaptation = np.where(clamp, 0.0, np.nan)  # measured on the clamped trials only
    trials = pd.DataFrame(
        {"clamped": clamp, "adaptation": adaptation, "initial_direction_error_deg": angle}
    )
    return model_error(trials)


def measurements(design, participant, f, clamp, s, y, measure):
    """What is fitted: ``(measured, fit options)`` of a ``--measure`` mode."""
    y = np.where(clamp, y, np.nan)
    if measure == "channel":
        return y, {}
    return y, {"gain": "fit", "error": direction_error(design, participant, s)}


def _line(f, s, z) -> tuple[float, float, float]:
    """The error measure's ``(scale, offset, residual sd)`` against the true ``f - s``."""
    ok = np.isfinite(z)
    x = np.column_stack([f[ok] - s[ok], np.ones(int(ok.sum()))])
    coef, *_ = np.linalg.lstsq(x, z[ok], rcond=None)
    return float(coef[0]), float(coef[1]), float(np.std(z[ok] - x @ coef))


def case_noise(case: str, noise: dict[str, float]) -> tuple[float, float]:
    """``(q, r)`` of a noise case: ``output`` (measurement noise only), ``state`` (plus this
    run's state noise) or ``albert`` (the toolbox's levels, :data:`ALBERT_NOISE_SD`)."""
    if case == "albert":
        return ALBERT_NOISE_SD["state"] ** 2, ALBERT_NOISE_SD["output"] ** 2
    q = noise["state"] ** 2 if case == "state" else 0.0
    return q, noise["output"] ** 2


def _relative(values, truth) -> dict[str, float]:
    """``|estimate / truth - 1|`` of :data:`QUANTITIES`; ``values`` the rates (and maybe time
    constants) by name."""
    values = {**values, **{k: make(values) for k, make in QUANTITIES.items()}}
    return {k: abs(values[k] / make(truth) - 1.0) for k, make in QUANTITIES.items()}


def _from_truth(f, clamp, y, options, truth, q, r, s, em_fit) -> dict:
    """EM from the true parameters (the error measure's line and noise: their regression on
    the true ``f - s``): its errors, and whether the benchmark's EM fit ended lower."""
    z = options.get("error")
    gain = None if options.get("gain") == "fit" else 1.0
    prob = prepare(f, y, clamp, "two-state", gain, z)
    rates = tuple(truth[k] for k in ("a_fast", "b_fast", "a_slow", "b_slow"))
    line = ()
    if z is not None:
        c, d, sd = _line(f, s, z)
        line = (c, d, sd * sd)
    p, k, _, _ = _em(prob, EMParams(rates, max(q, 1e-8), r, 1.0, *line))
    values = dict(zip(("a_fast", "b_fast", "a_slow", "b_slow"), p.rates, strict=True))
    return {
        **_relative(values, truth),
        "lower": bool(em_fit.log_likelihood < k.log_likelihood - 1e-3),
        "ll_gap": k.log_likelihood - em_fit.log_likelihood,
    }


def recovery_task(args) -> dict:
    rates, design, case, i, seed, noise, measure, from_truth = args
    truth = RATES[rates]
    who = f"r{i:03d}"
    f, clamp = schedule(design, who)
    rng = np.random.default_rng(
        [seed, i, DESIGNS.index(design), CASES.index(case), list(RATES).index(rates)]
    )
    q, r = case_noise(case, noise)
    s, y = simulate_noisy_state_space(f, truth, q=q, r=r, seed=rng, clamp=clamp)
    y, options = measurements(design, who, f, clamp, s, y, measure)
    out = {}
    for method in ("lsq", "em"):
        t = time.perf_counter()
        fit = fit_state_space(f, y, clamp=clamp, method=method, **options)
        out[method] = {**_relative(fit.params, truth), "seconds": time.perf_counter() - t}
    if "error" in options:
        line = _line(f, s, options["error"])
        out["line"] = dict(zip(("scale", "offset", "sd"), line, strict=True))
    if from_truth:
        out["truth_em"] = _from_truth(f, clamp, y, options, truth, q, r, s, fit)
    return out


def selection_task(args) -> dict:
    design, case, truth, i, seed, noise, with_cv, measure = args
    who = f"s{i:03d}"
    f, clamp = schedule(design, who)
    rng = np.random.default_rng([seed, i, DESIGNS.index(design), CASES.index(case), truth == 2])
    q, r = case_noise(case, noise)
    params, model = (TWO, "two-state") if truth == 2 else (ONE, "one-state")
    s, y = simulate_noisy_state_space(f, params, q=q, r=r, seed=rng, clamp=clamp, model=model)
    y, options = measurements(design, who, f, clamp, s, y, measure)
    out = {}
    for method in ("lsq", "em"):
        use_cv = with_cv and method == "em"
        c = compare_state_space_models(
            f, y, clamp=clamp, method=method, n_blocks=5 if use_cv else 0, **options
        )
        out[f"{method}_bic"] = c.by_bic == model
        ll = dict(zip(c.table["model"], c.table["log_likelihood"], strict=True))
        out[f"{method}_lr"] = 2.0 * float(ll["two-state"] - ll["one-state"])
        if use_cv:
            out["em_cv"] = c.by_cv == model
    return out


def separability(two: list[float], one: list[float]) -> dict[str, float]:
    """How well the likelihood-ratio statistic ``2 (ln L_two - ln L_one)`` alone can tell
    two-state learners (``two``) from one-state learners (``one``): the best, over every
    threshold, of the smaller of the two shares called right (two-state above the threshold,
    one-state at or below it), that threshold, and the area under the ROC curve.  BIC, AIC
    and a likelihood-ratio test at any level are each such a threshold, so none can beat the
    best.  The best is found on these participants, so it is optimistic, an upper bound."""
    a, b = np.asarray(two, dtype=float), np.asarray(one, dtype=float)
    best, at = -1.0, math.nan
    for t in np.unique(np.concatenate([a, b, [-np.inf]])):
        worse = min(float(np.mean(a > t)), float(np.mean(b <= t)))
        if worse > best:
            best, at = worse, float(t)
    auc = float(np.mean(a[:, None] > b[None, :]) + 0.5 * np.mean(a[:, None] == b[None, :]))
    # A test at the 5 % level whose null distribution is exactly the one-state learners' (what
    # a parametric bootstrap from the true one-state model would give): its share of two-state
    # learners called two-state.
    q95 = float(np.quantile(b, 0.95))
    return {
        "best_min_correct": round(best, 3),
        "threshold": round(at, 3),
        "auc": round(auc, 3),
        "one_state_q95": round(q95, 3),
        "two_state_above_q95": round(float(np.mean(a > q95)), 3),
    }


def _median(rows, method, keys=QUANTITIES) -> dict[str, float]:
    return {k: round(statistics.median(r[method][k] for r in rows), 4) for k in keys}


def _progress(start: float, what: str) -> None:
    print(f"{time.perf_counter() - start:7.0f} s  {what}", file=sys.stderr, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learners", type=int, default=40)
    parser.add_argument("--selection", type=int, default=100)
    parser.add_argument("--cv", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output-sd", type=float, default=0.05)
    parser.add_argument("--state-sd", type=float, default=0.01)
    parser.add_argument("--rates", nargs="+", choices=list(RATES), default=list(RATES))
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    parser.add_argument("--designs", nargs="+", choices=DESIGNS, default=list(DESIGNS))
    parser.add_argument("--measure", choices=MEASURES, default=MEASURES[0])
    parser.add_argument("--from-truth", action="store_true")
    parser.add_argument("--truths", nargs="+", type=int, choices=(2, 1), default=[2, 1])
    args = parser.parse_args()
    noise = {"output": args.output_sd, "state": args.state_sd}
    cases = args.cases
    start = time.perf_counter()
    out: dict = {
        "learners": args.learners,
        "measure": args.measure,
        "truth_two_state": RATES,
        "truth_one_state": ONE,
        "noise_sd": noise,
        "albert_noise_sd": ALBERT_NOISE_SD,
        "recovery": {},
        "selection": {},
    }
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        parts = itertools.product(args.rates, args.designs, cases) if args.learners else ()
        for rates, design, case in parts:
            tasks = [
                (rates, design, case, i, args.seed, noise, args.measure, args.from_truth)
                for i in range(args.learners)
            ]
            rows = list(pool.map(recovery_task, tasks))
            lsq, em = _median(rows, "lsq"), _median(rows, "em")
            _progress(start, f"recovery {rates}/{design}/{case}")
            key = f"{rates}/{design}/{case}"
            out["recovery"][key] = {
                "median_relative_error_lsq": lsq,
                "median_relative_error_em": em,
                "em_over_lsq": {k: round(em[k] / lsq[k], 3) if lsq[k] else None for k in lsq},
                "median_seconds": {
                    m: round(statistics.median(r[m]["seconds"] for r in rows), 3)
                    for m in ("lsq", "em")
                },
            }
            if "line" in rows[0]:
                out["recovery"][key]["error_line_median"] = _median(
                    rows, "line", ("scale", "offset", "sd")
                )
            if args.from_truth:
                out["recovery"][key]["em_from_truth"] = {
                    "median_relative_error": _median(rows, "truth_em"),
                    "fits_lower": sum(r["truth_em"]["lower"] for r in rows),
                    "largest_ll_gap": round(max(r["truth_em"]["ll_gap"] for r in rows), 3),
                }
            # Each row as it is made, so a long run's finished rows survive its interruption.
            print(json.dumps({key: out["recovery"][key]}), file=sys.stderr, flush=True)
        for design in args.designs if args.selection else ():
            for case in cases:
                stats = {}
                for truth in args.truths:
                    tasks = [
                        (design, case, truth, i, args.seed, noise, i < args.cv, args.measure)
                        for i in range(args.selection)
                    ]
                    rows = []
                    for row in pool.map(selection_task, tasks):
                        rows.append(row)
                        if len(rows) % 10 == 0:  # a running tally: a long run can be read early
                            em, lsq = (sum(r[f"{m}_bic"] for r in rows) for m in ("em", "lsq"))
                            _progress(start, f"  {len(rows)} done: EM BIC {em}, LSQ BIC {lsq}")
                    _progress(start, f"selection {design}/{case}/{truth}-state")
                    cv = [r["em_cv"] for r in rows if "em_cv" in r]
                    out["selection"][f"{design}/{case}/{truth}-state"] = {
                        "participants": len(rows),
                        "correct_em_bic": round(float(np.mean([r["em_bic"] for r in rows])), 3),
                        "correct_lsq_bic": round(float(np.mean([r["lsq_bic"] for r in rows])), 3),
                        "cv_participants": len(cv),
                        "correct_em_cv": round(float(np.mean(cv)), 3) if cv else None,
                    }
                    stats[truth] = rows
                if len(stats) == 2:  # both truths: how far any threshold on the statistic gets
                    out["selection"][f"{design}/{case}/likelihood-ratio"] = {
                        m: separability(
                            [r[f"{m}_lr"] for r in stats[2]], [r[f"{m}_lr"] for r in stats[1]]
                        )
                        for m in ("em", "lsq")
                    }
    out["seconds"] = round(time.perf_counter() - start, 1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
