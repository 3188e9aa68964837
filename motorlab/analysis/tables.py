"""The results tables of a study analysis and the statistics on them.

:func:`trial_table` turns the per-trial outcomes into trials.csv, :func:`fits_table` the cell
fits into fits.csv, :func:`statistics` runs the omnibus test and the pairwise comparisons per
seating, metric (:data:`~motorlab.analysis.metrics.TESTED_METRICS`) and estimator, and
:func:`learning_tables` summarises the learning and wash-out trials and the sessions. The
column tuples here are the tables' fixed contract (``docs/analysis.md``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from motorlab.analysis.metrics import TESTED_METRICS
from motorlab.analysis.settings import SeatingSettings
from motorlab.analysis.study import StudyScan
from motorlab.errors import AnalysisError, ProtocolError

__all__ = [
    "ANOVA_COLUMNS",
    "FITS_COLUMNS",
    "LEARNING_COLUMNS",
    "PAIRWISE_COLUMNS",
    "PROBLEMS_COLUMNS",
    "REFERENCES",
    "REQUIRED_COLUMNS",
    "SESSIONS_COLUMNS",
    "TRIALS_COLUMNS",
    "catch_groups",
    "fits_table",
    "learning_tables",
    "loop_quality",
    "reference_hz",
    "sort_problems",
    "statistics",
    "trial_table",
]

#: Reference frequencies the steady-state error can be measured against.
REFERENCES = ("fd", "fn", "position_peak", "impedance_peak")

#: The columns every results table starts with (the fixed contract; the report relies on
#: these only).  Extra columns follow them in the files.
REQUIRED_COLUMNS: dict[str, tuple[str, ...]] = {
    "trials": ("participant", "seating", "run", "kind", "system", "repetition", "estimator",
               "l0_hz", "linf_hz", "tau_per_s", "power_w", "status", "excluded", "reason"),
    "fits": ("participant", "seating", "system", "estimator", "l0_hz", "linf_hz", "tau_per_s",
             "tau_ci_low", "tau_ci_high", "ss_error_hz", "within_jnd", "power_w",
             "n_repetitions"),
    "anova": ("seating", "metric", "estimator", "method", "F", "df1", "df2", "p_unc", "eps_gg",
              "p_gg", "np2", "ng2", "sphericity_p", "n_participants"),
    "pairwise": ("seating", "metric", "estimator", "a", "b", "t", "df", "p_unc", "p_bonf",
                 "hedges_g"),
    "learning": ("participant", "seating", "run", "kind", "block", "system", "frequency_hz",
                 "target_hz", "rel_error", "verdict", "within"),
    "problems": ("file", "problem"),
}  # fmt: skip
TRIALS_COLUMNS = (*REQUIRED_COLUMNS["trials"], "block", "position", "converged", "rmse_hz",
                  "force_saturated_ticks", "file")  # fmt: skip
FITS_COLUMNS = (
    *REQUIRED_COLUMNS["fits"],
    "reference",
    "reference_hz",
    "time_constant_s",
    "linf_ci_low",
    "linf_ci_high",
    "rmse_hz",
    "converged",
    "n_boot_fitted",
    "level",
)
ANOVA_COLUMNS = (
    *REQUIRED_COLUMNS["anova"],
    "sphericity_W",
    "sphericity_chi2",
    "chi2",
    "n_observations",
    "incomplete",
    "dropped",
)
PAIRWISE_COLUMNS = (*REQUIRED_COLUMNS["pairwise"], "n")
LEARNING_COLUMNS = (
    *REQUIRED_COLUMNS["learning"],
    "recorded_frequency_hz",
    "recorded_verdict",
    "trials_to_criterion",
    "status",
    "excluded",
    "reason",
    "file",
)
SESSIONS_COLUMNS = (
    "participant",
    "seating",
    "day",
    "status",
    "learning_trials",
    "extensions",
    "criterion_outcome",
    "trials_to_criterion",
    "first_window_met",
    "learning_within",
    "catch_trials",
    "catch_trials_analysed",
    "period_median_s",
    "period_p99_s",
    "period_max_s",
    "overruns",
    "safety_events",
    "aborts",
    "saturated_trials",
)
PROBLEMS_COLUMNS = (
    *REQUIRED_COLUMNS["problems"],
    "error_type",
    "stage",
    "participant",
    "seating",
    "run",
    "system",
    "estimator",
    "metric",
)


def loop_quality(timing: np.ndarray, events: list, *, saturated_ticks: int = 0) -> dict:
    """Loop timing and safety figures of one trial (what a session's data quality is made of).

    ``saturated_ticks`` is the trial's recorded ``force_saturated_ticks``: ticks where the force
    limit (the lower of the protocol's and the device's) cut the task's force.

    Returns
    -------
    dict
        ``timed_ticks`` (ticks with a measured period; 0 for unpaced, simulated runs),
        ``period_median_s``, ``period_p99_s``, ``period_max_s`` (NaN without timing),
        ``overruns``, ``safety_events`` (safety, watchdog and link-loss events), ``aborts``,
        ``force_saturated_ticks``.
    """
    kinds = [e.get("type") for e in events]
    period = np.asarray(timing["period_s"][1:], dtype=float) if len(timing) > 1 else np.empty(0)
    period = period[np.isfinite(period)]
    stats = (
        (float(np.median(period)), float(np.percentile(period, 99)), float(period.max()))
        if period.size
        else (math.nan, math.nan, math.nan)
    )
    return {
        "timed_ticks": int(period.size),
        "period_median_s": stats[0],
        "period_p99_s": stats[1],
        "period_max_s": stats[2],
        "overruns": int(np.count_nonzero(timing["overrun"])) if len(timing) else 0,
        "safety_events": sum(k in ("safety", "watchdog", "link_lost") for k in kinds),
        "aborts": kinds.count("abort"),
        "force_saturated_ticks": int(saturated_ticks),
    }


def _session_quality(outcomes: list[Any]) -> dict:
    """A session's loop figures from its trials': the median of the trials' medians, the worst
    trial's p99 and maximum, and the sums of overruns and events."""
    q = [o.quality for o in outcomes if o.quality]
    timed = [x for x in q if x["timed_ticks"]]

    def worst(key):
        return max(x[key] for x in timed) if timed else math.nan

    return {
        "period_median_s": float(np.median([x["period_median_s"] for x in timed]))
        if timed
        else math.nan,
        "period_p99_s": worst("period_p99_s"),
        "period_max_s": worst("period_max_s"),
        "overruns": sum(x["overruns"] for x in q),
        "safety_events": sum(x["safety_events"] for x in q),
        "aborts": sum(x["aborts"] for x in q),
        "saturated_trials": sum(x.get("force_saturated_ticks", 0) > 0 for x in q),
    }


def reference_hz(system, reference: str) -> float | None:
    value = {
        "fd": system.fd_hz,
        "fn": system.fn_hz,
        "position_peak": system.position_peak_hz,
        "impedance_peak": system.impedance_peak_hz,
    }[reference]
    return None if value is None else float(value)


def _catch_systems(tasks, outcomes):
    """(task, outcome, system) of every catch trial whose system is known, in task order."""
    for task, o in zip(tasks, outcomes, strict=True):
        if task.kind != "catch":
            continue
        meta = o.meta
        system = (meta.level if meta else None) or (task.systems[-1] if task.systems else None)
        if system is None:
            # Neither the file nor a manifest says which system it caught to (an unreadable
            # file no manifest lists): its problems row is all there is to say, not a level.
            continue
        yield task, o, system


def catch_groups(tasks, outcomes) -> dict[tuple[str, str, str], list[tuple[Any, Any]]]:
    """The catch trials grouped by (participant, seating, system), as :func:`trial_table`
    groups them: ``{key: [(task, outcome), ...]}`` in task order."""
    groups: dict[tuple[str, str, str], list[tuple[Any, Any]]] = {}
    for task, o, system in _catch_systems(tasks, outcomes):
        groups.setdefault((task.participant, task.seating, str(system)), []).append((task, o))
    return groups


def trial_table(scan: StudyScan, outcomes: list[Any], estimators: tuple[str, ...]):
    """trials.csv, and the catch trials grouped by (participant, seating, system).

    Returns (trials DataFrame with ``TRIALS_COLUMNS``, {(participant, seating, system):
    [(task, outcome), ...]}).
    """
    import pandas as pd

    rows = []
    groups: dict[tuple[str, str, str], list[tuple[Any, Any]]] = {}
    for task, o, system in _catch_systems(scan.tasks, outcomes):
        members = groups.setdefault((task.participant, task.seating, str(system)), [])
        members.append((task, o))
        meta = o.meta
        # The repetition is the catch block; without one, the order of the system's trials.
        block = meta.block if meta else task.block
        block = len(members) if block is None else block
        position = meta.position if meta else task.position
        for est in estimators:
            fit = o.fits.get(est, {}) if not o.excluded else {}
            rows.append(
                {
                    "participant": task.participant,
                    "seating": task.seating,
                    "run": task.run,
                    "kind": task.kind,
                    "system": system,
                    "repetition": block,
                    "estimator": est,
                    "l0_hz": fit.get("l0_hz", math.nan),
                    "linf_hz": fit.get("linf_hz", math.nan),
                    "tau_per_s": fit.get("tau_per_s", math.nan),
                    "power_w": o.power_w if not o.excluded else math.nan,
                    "status": o.status,
                    "excluded": o.excluded,
                    "reason": o.reason,
                    "block": block,
                    "position": position,
                    "converged": bool(fit.get("converged", False)),
                    "rmse_hz": fit.get("rmse_hz", math.nan),
                    "force_saturated_ticks": o.quality.get("force_saturated_ticks", 0),
                    "file": task.file,
                }
            )
    trials = pd.DataFrame(rows, columns=list(TRIALS_COLUMNS))
    trials["repetition"] = trials["repetition"].astype("Int64")
    order = {e: i for i, e in enumerate(estimators)}
    trials = trials.assign(_e=trials["estimator"].map(order))
    trials = trials.sort_values(["participant", "seating", "run", "_e"], kind="mergesort")
    trials = trials.drop(columns="_e").reset_index(drop=True)

    return trials, groups


def sort_problems(problems: list[dict]):
    """problems.csv: the problem rows as a table with ``PROBLEMS_COLUMNS``, in a fixed order."""
    import pandas as pd

    frame = pd.DataFrame(problems, columns=list(PROBLEMS_COLUMNS))
    return frame.sort_values(
        ["stage", "file", "participant", "seating", "system", "metric", "estimator", "problem"],
        key=lambda s: s.astype(str),
        kind="mergesort",
    ).reset_index(drop=True)


def _level_order(protocol, seating: str) -> list[str]:
    try:
        return list(protocol.seating(seating).levels)
    except ProtocolError:  # a seating the protocol lacks: order by name
        return []


def fits_table(cells, options, protocol, problems: list[dict]):
    """fits.csv: one row per cell (participant x seating x system x estimator), sorted.

    ``cells`` are the cell dicts :func:`~motorlab.analysis.session_work.analyze_session` returns,
    each with ``row``, the result of :func:`~motorlab.analysis.session_work.fit_cell` (None for a
    cell without a usable repetition); ``options`` the
    :class:`~motorlab.analysis.batch.AnalysisOptions`.
    Systems without the chosen reference frequency are noted in ``problems``.
    """
    import pandas as pd

    from motorlab.analysis.metrics import steady_state_error, within_jnd

    rows = []
    no_ref: set[str] = set()
    for cell in cells:
        participant, seating, system, est = cell["key"]
        fit = cell["row"] or {}
        try:
            ref = reference_hz(protocol.system(system), options.reference)
        except ProtocolError:  # a system the protocol lacks
            ref = None
        linf = fit.get("linf_hz", math.nan)
        if ref is None:
            no_ref.add(system)
            ss, within = math.nan, pd.NA
        else:
            ss = steady_state_error(linf, ref)
            within = within_jnd(linf, ref, jnd=options.jnd) if math.isfinite(linf) else pd.NA
        levels = _level_order(protocol, seating)
        rows.append(
            {
                "participant": participant,
                "seating": seating,
                "system": system,
                "estimator": est,
                "l0_hz": fit.get("l0_hz", math.nan),
                "linf_hz": linf,
                "tau_per_s": fit.get("tau_per_s", math.nan),
                "tau_ci_low": fit.get("tau_ci_low", math.nan),
                "tau_ci_high": fit.get("tau_ci_high", math.nan),
                "ss_error_hz": ss,
                "within_jnd": within,
                "power_w": cell["power_w"],
                "n_repetitions": cell["n_repetitions"],
                "reference": options.reference,
                "reference_hz": math.nan if ref is None else ref,
                "time_constant_s": fit.get("time_constant_s", math.nan),
                "linf_ci_low": fit.get("linf_ci_low", math.nan),
                "linf_ci_high": fit.get("linf_ci_high", math.nan),
                "rmse_hz": fit.get("rmse_hz", math.nan),
                "converged": bool(fit.get("converged", False)),
                "n_boot_fitted": fit.get("n_boot_fitted", 0),
                "level": levels.index(system) + 1 if system in levels else 0,
            }
        )
    for system in sorted(no_ref):
        problems.append(
            {
                "file": "",
                "problem": f"system {system} has no {options.reference} frequency; "
                "ss_error_hz and within_jnd left empty",
                "stage": "fit",
                "system": system,
            }
        )
    fits = pd.DataFrame(rows, columns=list(FITS_COLUMNS))
    fits["within_jnd"] = fits["within_jnd"].astype("boolean")
    order = {e: i for i, e in enumerate(options.estimators)}
    fits = fits.assign(_e=fits["estimator"].map(order))
    fits = fits.sort_values(["participant", "seating", "level", "system", "_e"], kind="mergesort")
    return fits.drop(columns="_e").reset_index(drop=True)


def statistics(fits, options, protocol, problems: list[dict], progress=None):
    """anova.csv and pairwise.csv from fits.csv: per seating, tested metric and estimator.

    The omnibus test is a repeated-measures ANOVA when every participant has every level, else
    a mixed model (:func:`~motorlab.analysis.stats.omnibus`); the pairwise comparisons are
    Bonferroni-corrected paired t-tests. Every cell or participant left out is noted in
    ``problems``. ``progress(stage, done, total)`` is called after each test.
    """
    import pandas as pd

    from motorlab.analysis.stats import omnibus, pairwise_ttests

    anova_rows = []
    pair_rows = []
    seatings = [s for s in protocol.seating_ids if s in set(fits["seating"])]
    seatings += sorted(set(fits["seating"]) - set(seatings))
    combos = [
        (s, m.column, e) for s in seatings for m in TESTED_METRICS for e in options.estimators
    ]
    for i, (seating, metric, est) in enumerate(combos, start=1):
        sub = fits[(fits["seating"] == seating) & (fits["estimator"] == est)].copy()
        levels = _level_order(protocol, seating) or sorted(set(sub["system"]))
        levels += sorted(set(sub["system"]) - set(levels))
        # Arrays, not Series: a masked assignment to a Series cost more than the test.
        value = sub[metric].to_numpy(dtype=float, copy=True)
        why = np.full(len(sub), "", dtype=object)
        why[sub["n_repetitions"].to_numpy() == 0] = "no usable repetition"
        why[(why == "") & ~np.isfinite(value)] = "fit failed"
        if metric == "tau_per_s":
            bound = (why == "") & np.asarray(~sub["converged"], dtype=bool)
            why[bound] = "tau on the bound of the allowed range (not identified)"
            value[bound] = math.nan
        value[why != ""] = math.nan
        sub[metric] = value
        for i in np.flatnonzero(why != ""):
            idx = sub.index[i]
            problems.append(
                {
                    "file": "",
                    "problem": f"cell left out: {why[i]}",
                    "stage": "statistics",
                    "participant": sub.at[idx, "participant"],
                    "seating": seating,
                    "system": sub.at[idx, "system"],
                    "estimator": est,
                    "metric": metric,
                }
            )
        present = set(sub["participant"])
        # A participant with no row at all in this seating for some level is also missing.
        grid = pd.MultiIndex.from_product(
            [sorted(present), levels], names=["participant", "system"]
        )
        data = sub.set_index(["participant", "system"])[[metric]].reindex(grid).reset_index()
        data["system"] = pd.Categorical(data["system"], categories=levels)
        base = {"seating": seating, "metric": metric, "estimator": est}
        try:
            res = omnibus(data, dv=metric, within="system", subject="participant").iloc[0]
            anova_rows.append({**base, **res.to_dict()})
        except AnalysisError as exc:
            anova_rows.append({**base, "method": "not_run", "n_participants": len(present)})
            problems.append(
                {
                    "file": "",
                    "problem": f"omnibus test not run: {exc}",
                    "stage": "statistics",
                    "seating": seating,
                    "estimator": est,
                    "metric": metric,
                }
            )
            res = None
        if res is not None:
            for col, text in (
                (
                    "incomplete",
                    "lacks some levels: in the mixed model; pairs with the missing "
                    "levels leave them out",
                ),
                ("dropped", "has no usable value in this seating: left out of every test"),
            ):
                for pid in filter(None, str(res.get(col) or "").split(",")):
                    problems.append(
                        {
                            "file": "",
                            "problem": f"participant {text}",
                            "stage": "statistics",
                            "participant": pid,
                            "seating": seating,
                            "estimator": est,
                            "metric": metric,
                        }
                    )
        try:
            pw = pairwise_ttests(
                data, dv=metric, within="system", subject="participant", nan_policy="pairwise"
            )
            for _, r in pw.iterrows():
                pair_rows.append({**base, **r.to_dict()})
        except AnalysisError:
            pass
        if progress is not None:
            progress("statistics", i, len(combos))
    anova = pd.DataFrame(anova_rows)
    for col in ANOVA_COLUMNS:
        if col not in anova.columns:
            anova[col] = math.nan
    anova = anova[list(ANOVA_COLUMNS)]
    pairwise = pd.DataFrame(pair_rows)
    for col in PAIRWISE_COLUMNS:
        if col not in pairwise.columns:
            pairwise[col] = math.nan
    pairwise = pairwise[list(PAIRWISE_COLUMNS)]
    return anova.reset_index(drop=True), pairwise.reset_index(drop=True)


def learning_tables(
    scan: StudyScan, outcomes: list[Any], protocol, settings: dict[str, SeatingSettings]
):
    """learning.csv and sessions.csv: every learning and wash-out trial, and every session.

    The verdicts are re-estimated with the seating's criterion (``settings``); a seating the
    protocol lacks gets verdict "none" and no trials to criterion.
    """
    import pandas as pd

    from motorlab.analysis.frequency import learning_verdict
    from motorlab.analysis.learning import first_window_met, verdict_target_hz
    from motorlab.protocol import LearningTracker, SessionPlan

    by_session: dict[tuple[str, str], list[tuple[Any, Any]]] = {}
    for task, o in zip(scan.tasks, outcomes, strict=True):
        by_session.setdefault((task.participant, task.seating), []).append((task, o))
    rows = []
    sessions = []
    for info in scan.sessions:
        members = by_session.get((info.participant, info.seating), [])
        manifest = info.manifest or {}
        seat = settings.get(info.seating)  # None: a seating the protocol lacks
        within_flags: list[bool] = []
        session_rows = []
        for task, o in members:
            if task.kind == "catch":
                continue
            system = ((o.meta.system_names if o.meta else ()) or task.systems or (None,))[0]
            if system is None and seat is not None:
                system = seat.learning_system if task.kind == "learning" else seat.washout_system
            try:
                target = verdict_target_hz(protocol, info.seating, system)
            except ProtocolError:  # unknown seating or system
                target = math.nan
            # A trial the rule excludes has no frequency (it is not measured): its verdict is
            # "none", as for a trial nothing could be tracked on.
            f = o.frequency_hz if o.problem is None or math.isfinite(o.frequency_hz) else math.nan
            verdict = (
                learning_verdict(f, target, tolerance=seat.tolerance)
                if seat is not None and target == target
                else "none"
            )
            if task.kind == "learning":
                within_flags.append(verdict == "within")
            session_rows.append(
                {
                    "participant": task.participant,
                    "seating": task.seating,
                    "run": task.run,
                    "kind": task.kind,
                    "block": o.meta.block if o.meta else task.block,
                    "system": system,
                    "frequency_hz": f,
                    "target_hz": target,
                    "rel_error": (f - target) / target if target == target else math.nan,
                    "verdict": verdict,
                    "within": verdict == "within",
                    "recorded_frequency_hz": math.nan
                    if task.recorded_frequency_hz is None
                    else float(task.recorded_frequency_hz),
                    "recorded_verdict": task.recorded_verdict or "",
                    "status": o.status,
                    "excluded": o.excluded,
                    "reason": o.reason,
                    "file": task.file,
                }
            )
        # Trials to criterion: replay the session's own rule on the re-estimated verdicts.
        to_criterion = None
        outcome = None
        schedule = manifest.get("schedule")
        if schedule and seat is not None:
            try:
                tracker = LearningTracker(
                    SessionPlan.from_dict(schedule), window=seat.window, required=seat.required
                )
                for n, flag in enumerate(within_flags, start=1):
                    decision = tracker.record(flag)
                    if decision.done:
                        outcome = decision.action
                        to_criterion = n if decision.action == "met" else None
                        break
            except (KeyError, TypeError, ValueError):
                pass
        for r in session_rows:
            r["trials_to_criterion"] = to_criterion
        rows += session_rows
        recorded = manifest.get("criterion") or {}
        catch = [(t, o) for t, o in members if t.kind == "catch"]
        sessions.append(
            {
                "participant": info.participant,
                "seating": info.seating,
                "day": (schedule or {}).get("day"),
                "status": manifest.get("status", "no manifest"),
                "learning_trials": len(within_flags),
                "extensions": recorded.get("extensions"),
                "criterion_outcome": recorded.get("outcome") or outcome or "",
                "trials_to_criterion": to_criterion,
                "first_window_met": None
                if seat is None
                else first_window_met(within_flags, window=seat.window, required=seat.required),
                "learning_within": sum(within_flags),
                "catch_trials": len(catch),
                "catch_trials_analysed": sum(not o.excluded for _t, o in catch),
                **_session_quality([o for _t, o in members]),
            }
        )
    learning = pd.DataFrame(rows, columns=list(LEARNING_COLUMNS))
    learning["trials_to_criterion"] = learning["trials_to_criterion"].astype("Int64")
    sessions_df = pd.DataFrame(sessions, columns=list(SESSIONS_COLUMNS))
    for col in ("day", "extensions", "trials_to_criterion", "first_window_met"):
        sessions_df[col] = sessions_df[col].astype("Int64")
    return learning, sessions_df
