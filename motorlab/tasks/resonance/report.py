"""The report of a resonance study: the analysis's tables, laid out in the shared blocks.

    data = load_results("RESULTS", protocol=protocol)     # the analysis's tables
    report = build_report(data, extras)                    # what the report says
    write_documents(report, ["report.html", "report.pdf"])

:func:`build_report` decides what the report says (summary of findings, provenance, study
overview, one section per seating, learning sessions, an appendix per participant) with the
block model of :mod:`motorlab.report.document`; the renderers of :mod:`motorlab.report` decide
how it looks.  Study-side material (example catch trials, session quality, seating orders)
arrives as :class:`~motorlab.tasks.resonance.report_data.StudyExtras`, read by
:mod:`motorlab.tasks.resonance.report_study`.
"""

from __future__ import annotations

import math

import numpy as np

from motorlab.report import figures
from motorlab.report.document import (
    ALPHA,
    Builder,
    PageBreak,
    Provenance,
    Report,
    fixed,
    fmt,
    provenance_section,
    utc_now,
)
from motorlab.tasks.resonance.report_data import ResultsData, StudyExtras
from motorlab.tasks.resonance.report_seating import (
    recorded_jnd,
    recorded_options,
    seating_anchor,
    seating_section,
)


def _summary(b: Builder, data: ResultsData) -> None:
    from motorlab.tasks.resonance.report_summary import summarize_findings

    b.heading(1, "Summary of findings")
    jnd = recorded_jnd(data)
    reference = str(recorded_options(data).get("reference", "fd"))
    found = summarize_findings(
        data.anova,
        data.pairwise,
        data.fits,
        alpha=ALPHA,
        jnd=jnd if math.isfinite(jnd) else 0.0,
        reference=reference,
        seatings=data.seatings,
    )
    b.para(
        f"Per seating: the metrics that differ across its systems (one-way repeated-measures "
        f"ANOVA at alpha {ALPHA}; Greenhouse-Geisser corrected where Mauchly's test rejects "
        "sphericity or cannot be computed), the pairs of systems that differ after Bonferroni "
        f"correction, and how close the steady state Linf came to each system's {reference}"
        + (f" (JND {jnd * 100:g} %)." if math.isfinite(jnd) else ".")
    )
    for f in found:
        title = ""
        if data.protocol is not None and f.seating in data.protocol.seating_ids:
            title = f" ({data.protocol.seating(f.seating).title})"
        who = f"{f.n_participants} participants, {f.n_systems} systems"
        sentences = " ".join(f.sentences(data.label)) or "No statistics for this seating."
        b.para(
            f"Seating {f.seating}{title}, {who}: {sentences}",
            link=seating_anchor(f.seating),
            link_text=f"Details: seating {f.seating}.",
        )


def _provenance(b: Builder, data: ResultsData, extras: StudyExtras, created: str) -> None:
    a = data.record
    prov = Provenance(
        protocol_name=data.protocol_name,
        protocol_sha256=data.protocol_sha256,
        software_version=a.software_version,
        analysis_created_utc=a.created_utc,
        study=a.study or extras.study,
        results_folder=data.folder.name,
        options=a.options,
        files_sha256=data.input_checksums(),
        digest_sha256=data.checksum_digest(),
        problems=data.problems,
    )
    provenance_section(b, prov, created)


def _unique_trials(data: ResultsData):
    t = data.trials
    keys = ["participant", "seating", "run"]
    return (
        t.sort_values(keys)
        .groupby(keys, as_index=False)
        .agg(
            kind=("kind", "first"),
            status=("status", "first"),
            excluded=("excluded", "max"),
            reason=("reason", "first"),
        )
    )


def _every_trial(data: ResultsData):
    """Every trial once (catch trials from trials.csv, the others from learning.csv), with
    its status and ``phase`` = seating and trial kind (the report's phases)."""
    import pandas as pd

    cols = ["participant", "seating", "run", "kind", "status", "excluded", "reason"]
    parts = [_unique_trials(data)[cols]]
    learning = data.learning
    if len(learning) and "status" in learning.columns:
        parts.append(learning[cols])
    every = pd.concat(parts, ignore_index=True)
    every["excluded"] = every["excluded"].astype(bool)
    every["status"] = every["status"].astype(str).replace("", "valid")
    every["phase"] = every["seating"].astype(str) + " " + every["kind"].astype(str)
    return every.sort_values(["participant", "seating", "run"], kind="mergesort")


def _rule(data: ResultsData):
    from motorlab.analysis.trial_status import validity_rule
    from motorlab.protocol.models import ResonanceValidity

    protocol = data.protocol
    return validity_rule(protocol.validity if protocol is not None else ResonanceValidity())


def _validity_warnings(b: Builder, data: ResultsData) -> None:
    """The first page's warning: participants whose excluded share passes the protocol's."""
    from motorlab.analysis.validity import excluded_share_warnings

    for line in excluded_share_warnings(_every_trial(data), _rule(data), phase="phase"):
        b.warn(line)


def _status_counts(b: Builder, data: ResultsData) -> None:
    from motorlab.report.validity import status_table

    status_table(
        b,
        _every_trial(data),
        ("participant", "seating", "kind"),
        "Trials per status, per participant, seating and phase (docs/analysis.md defines each "
        "status); excluded: left out of the fits and learning curves by the protocol's rule or "
        "because nothing could be measured.",
        headers=("participant", "seating", "phase"),
    )


def _overview(b: Builder, data: ResultsData, extras: StudyExtras) -> None:
    b.heading(1, "Study overview")
    pids = data.participants
    seatings = data.seatings
    b.para(
        f"{len(pids)} participant(s) ({', '.join(pids)}) in {len(seatings)} seating(s) "
        f"({', '.join(seatings)}); estimators: {', '.join(data.estimators) or 'none'}."
    )
    b.heading(2, "Participants and seating order")
    if extras.seating_orders:
        rows = [
            (pid, " → ".join(extras.seating_orders.get(pid, [])) or "–")
            for pid in sorted(set(pids) | set(extras.seating_orders))
        ]
        mode = f" Order mode: {extras.order_mode}." if extras.order_mode else ""
        b.table(
            ("participant", "seating order (protocol)"),
            rows,
            "Each participant's order of seatings over the days, as scheduled." + mode,
        )
    else:
        b.left_out("The seating order was not available (the study folder was not read).")
    b.heading(2, "Trials recorded and excluded")
    trials = _unique_trials(data)
    rows = []
    learning_runs = {
        (str(p), str(s)): n
        for (p, s), n in data.learning.groupby(["participant", "seating"]).size().items()
    }
    for (pid, seating), group in trials.groupby(["participant", "seating"]):
        kinds = group["kind"].value_counts()
        rows.append(
            (
                pid,
                seating,
                fmt(int(kinds.get("catch", 0))),
                fmt(int(group["excluded"].sum())),
                fmt(int(learning_runs.get((str(pid), str(seating)), 0))),
            )
        )
    b.table(
        ("participant", "seating", "catch trials", "excluded", "learning and wash-out trials"),
        rows,
        "Catch trials analysed per session (trials.csv, one row per trial whatever the "
        "estimators), how many were excluded, and the learning and wash-out trials whose "
        "excitation frequency the analysis measured (learning.csv).",
        numeric=(False, False, True, True, True),
    )
    _status_counts(b, data)
    excluded = trials[trials["excluded"]]
    if len(excluded):
        b.table(
            ("participant", "seating", "run", "kind", "status", "reason"),
            [
                (r.participant, r.seating, fmt(r.run), r.kind, r.status, fmt(r.reason))
                for r in excluded.itertuples()
            ],
            "Excluded trials and why.",
            small=True,
        )
    b.heading(2, "Data quality per session")
    if extras.sessions:
        rows = []
        for s in extras.sessions:
            rows.append(
                (
                    s.participant,
                    s.seating,
                    fmt(s.day),
                    s.status,
                    fmt(s.trials),
                    _ms(s.period_median_s),
                    _ms(s.period_p99_s),
                    _ms(s.period_max_s),
                    fmt(s.overruns),
                    fmt(s.safety_events),
                    fmt(s.aborts),
                    fmt(s.excluded),
                    s.criterion or "–",
                )
            )
        b.table(
            (
                "participant",
                "seating",
                "day",
                "status",
                "trials",
                "period median (ms)",
                "period p99 (ms)",
                "period max (ms)",
                "overruns",
                "safety events",
                "aborts",
                "catch trials excluded",
                "learning criterion",
            ),
            rows,
            "Loop timing of the haptic loop (blank where the session was not paced in real "
            "time, e.g. a simulation), safety events and aborts recorded in the trial files, catch "
            "trials the analysis excluded, "
            "and the learning criterion's outcome.",
            numeric=(
                False,
                False,
                True,
                False,
                True,
                True,
                True,
                True,
                True,
                True,
                True,
                True,
                False,
            ),
            small=True,
        )
    else:
        b.left_out(
            "Per-session data quality (loop timing, safety events) comes from the study folder, "
            "which was not available to this report." + (f" {extras.note}" if extras.note else "")
        )


def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value * 1e3:.3f}"


def _learning(b: Builder, data: ResultsData, extras: StudyExtras) -> None:
    b.blocks.append(PageBreak())
    b.heading(1, "Learning sessions")
    lf = data.learning
    trial_col, freq_col = "run", "frequency_hz"
    crit_col = "trials_to_criterion" if "trials_to_criterion" in lf.columns else None
    if "kind" in lf.columns:
        learning_only = lf[lf["kind"].isin(["learning", ""])]
        lf = learning_only if len(learning_only) else lf
    if len(lf):
        for seating in data.seatings:
            sub = lf[lf["seating"] == seating]
            if not len(sub):
                continue
            # The target and the tolerance band are the seating's own (its settings as the
            # analysis recorded them); without them the band is left out.
            seat = data.settings(seating)
            tolerance = seat.tolerance if seat is not None else None
            target = None
            if seat is not None and data.protocol is not None:
                from motorlab.analysis.learning import verdict_target_hz

                target = verdict_target_hz(data.protocol, seating, seat.learning_system)
            # Number learning trials 1, 2, ... within each session (runs also count catches).
            series = {
                pid: (np.arange(1, len(g) + 1, dtype=float), g[freq_col].to_numpy(float))
                for pid, g in sub.sort_values(trial_col).groupby("participant")
            }
            b.heading(2, f"Seating {seating}")
            b.figure(
                figures.learning_figure(
                    series,
                    target_hz=target,
                    tolerance=tolerance,
                    title=f"Seating {seating}: excitation frequency across learning trials",
                ),
                "Each participant's excitation frequency in every learning trial of the "
                "session (Hz); the green band is the criterion's tolerance around the learning "
                "system's target frequency.",
                f"Learning curves of seating {seating}",
            )
    else:
        b.para("learning.csv holds no learning trials.", "note")
    b.heading(2, "Trials to criterion")
    rows = []
    outcomes = {(s.participant, s.seating): s.criterion for s in extras.sessions}
    for (pid, seating), g in lf.groupby(["participant", "seating"]):
        if crit_col is not None:
            values = g[crit_col].dropna()
            n = fmt(values.iloc[0]) if len(values) else "not met"
        else:
            n = "–"
        run = fmt(len(g)) if trial_col else "–"
        within = "–"
        if "within" in g.columns:
            within = fmt(int(g["within"].map(lambda v: str(v).lower() in ("true", "1")).sum()))
        rows.append((pid, seating, run, within, n, outcomes.get((pid, seating), "–") or "–"))
    b.table(
        (
            "participant",
            "seating",
            "learning trials",
            "within tolerance",
            "trials to criterion",
            "outcome",
        ),
        rows,
        "Learning trials run per session, how many were within the criterion's tolerance, and "
        "the trial at which the criterion was met ('not met' where it never was).",
        numeric=(False, False, True, True, True, False),
    )


def _appendix(b: Builder, data: ResultsData, extras: StudyExtras) -> None:
    b.blocks.append(PageBreak())
    b.heading(1, "Appendix: participants")
    quality = {(s.participant, s.seating): s for s in extras.sessions}
    for pid in data.participants:
        b.heading(2, f"Participant {pid}")
        fits = data.fits[data.fits["participant"] == pid]
        rows = []
        for r in fits.sort_values(["seating", "estimator"]).itertuples():
            rows.append(
                (
                    r.seating,
                    data.label(r.system),
                    r.estimator,
                    fixed(r.l0_hz, 3),
                    fixed(r.linf_hz, 3),
                    fixed(r.tau_per_s, 2),
                    f"{fixed(r.tau_ci_low, 2)} – {fixed(r.tau_ci_high, 2)}",
                    fixed(r.ss_error_hz, 3),
                    fmt(r.within_jnd),
                    fixed(r.power_w, 4),
                    fmt(r.n_repetitions),
                )
            )
        order = extras.seating_orders.get(pid)
        sessions = [quality[(pid, s)] for s in data.seatings if (pid, s) in quality]
        facts = []
        if order:
            facts.append("seating order " + " → ".join(order))
        for s in sessions:
            facts.append(
                f"{s.seating}: {s.trials} trials, {s.status}, criterion {s.criterion or '–'}"
            )
        if facts:
            b.para("; ".join(facts) + ".")
        b.table(
            (
                "seating",
                "system",
                "estimator",
                "L0 (Hz)",
                "Linf (Hz)",
                "tau (1/s)",
                "tau 95 % CI (1/s)",
                "ss error (Hz)",
                "within JND",
                "power (W)",
                "reps",
            ),
            rows,
            f"Fits of participant {pid} (bootstrap CI of tau over repetitions).",
            numeric=(False, False, False) + (True,) * 8,
            small=True,
        )


def build_report(
    data: ResultsData, extras: StudyExtras | None = None, *, title: str | None = None
) -> Report:
    """Assemble the report's content from a results folder and optional study extras.

    Parameters
    ----------
    data : ResultsData
        From :func:`~motorlab.tasks.resonance.report_data.load_results`.
    extras : StudyExtras, optional
        Example catch trials, session quality and seating orders read from the study folder;
        without them the report says what is missing and leaves those parts out.
    title : str, optional
        Report title (default: the protocol's title or name).

    Returns
    -------
    Report
        Title and blocks, ready for :func:`motorlab.report.html.render_html` or
        :func:`motorlab.report.pdf.write_pdf`.
    """
    extras = extras or StudyExtras()
    created = utc_now()
    b = Builder()
    _validity_warnings(b, data)
    _summary(b, data)
    _provenance(b, data, extras, created)
    _overview(b, data, extras)
    for seating in data.seatings:
        seating_section(b, data, extras, seating)
    _learning(b, data, extras)
    _appendix(b, data, extras)
    protocol_title = data.protocol.title if data.protocol is not None else ""
    heading = title or "Study report"
    subtitle = f"{data.protocol_name}" + (f" — {protocol_title}" if protocol_title else "")
    return b.report(heading, subtitle, created)
