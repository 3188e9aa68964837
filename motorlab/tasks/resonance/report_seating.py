"""The resonance report's section of one seating: systems, example catch trial, fits, statistics.

:func:`seating_section` adds, for one seating, its systems table and Bode plots, the
time-frequency picture of an example catch trial, the box plots of tau, Linf and mechanical
power with their significance brackets, the fit summary, and the ANOVA and pairwise tables.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from motorlab.analysis.frequency import SPECTROGRAM_WINDOW_S
from motorlab.analysis.metrics import metric
from motorlab.analysis.settings import L0_SPAN_S
from motorlab.report import figures
from motorlab.report.document import (
    ALPHA,
    Builder,
    PageBreak,
    Table,
    fixed,
    fmt,
    fmt_p,
    make_anchor,
)
from motorlab.tasks.resonance.report_data import ResultsData, StudyExtras


def recorded_options(data: ResultsData) -> dict:
    """The options analysis.json records (the typed record has checked their shape)."""
    return data.options


def recorded_jnd(data: ResultsData) -> float:
    """The JND the analysis judged ``within_jnd`` with (a fraction)."""
    try:
        return float(recorded_options(data)["jnd"])
    except (KeyError, TypeError, ValueError):
        return math.nan


def _catch_window(data: ResultsData, seating: str) -> tuple[float, float] | None:
    """(catch time, trial end) of a seating's catch trials, s, from the protocol."""
    if data.protocol is None or seating not in data.protocol.seating_ids:
        return None
    catch = data.protocol.seating(seating).settings.catch
    return float(catch.switch_time_s), float(catch.trial_duration_s)


def seating_anchor(seating: str) -> str:
    """The anchor of a seating's heading (the summary of findings links to it)."""
    return make_anchor(f"seating {seating}")


def _system_rows(data: ResultsData, levels: list[str]):
    rows = []
    for name in levels:
        sys = data.protocol.system(name)
        d = sys.derived()
        rows.append(
            (
                name,
                d.get("label") or name,
                fmt(d["m"]),
                fmt(d["b"]),
                fmt(d["k"]),
                fmt(d["G"]),
                fixed(d["fn_hz"], 4),
                fixed(d["zeta"], 3),
                fixed(d["fd_hz"], 4),
                fixed(d["position_peak_hz"], 4),
                "none" if d["impedance_peak_hz"] is None else fixed(d["impedance_peak_hz"], 4),
                fixed(d["position_gain_at_fn"], 3),
                fixed(d["impedance_gain_at_fn"], 2),
            )
        )
    return rows


SYSTEM_COLUMNS = (
    "system",
    "label",
    "m (kg)",
    "b (N s/m)",
    "k (N/m)",
    "G",
    "fn (Hz)",
    "zeta",
    "fd (Hz)",
    "|X2/X1| peak (Hz)",
    "|F/X1| peak (Hz)",
    "|X2/X1| at fn",
    "|F/X1| at fn (N/m)",
)


def _reference_hz(data: ResultsData, system: str) -> float | None:
    """The catch system's reference frequency for the Linf plot: the analysis's choice."""
    if data.protocol is None or system not in data.protocol.systems:
        return None
    from motorlab.analysis.tables import reference_hz

    return reference_hz(data.protocol.system(system), str(data.options["reference"]))


def _metric_rows(frame, metric_col: str) -> Any:
    return frame[frame["metric"] == metric_col]


def _pairs(data: ResultsData, seating: str, metric_col: str, estimator: str | None, levels):
    pw = data.pairwise
    pw = pw[pw["seating"] == seating]
    pw = _metric_rows(pw, metric_col)
    if estimator is not None:
        same = pw[pw["estimator"] == estimator]
        pw = same if len(same) or metric_col != "power_w" else pw
    index = {name: i for i, name in enumerate(levels)}
    labels = {data.label(name): i for i, name in enumerate(levels)}
    out = []
    for r in pw.itertuples():
        i = index.get(r.a, labels.get(r.a))
        j = index.get(r.b, labels.get(r.b))
        if i is not None and j is not None:
            out.append((i, j, float(r.p_bonf)))
    return out


def _values(fits, levels, column: str):
    return [fits.loc[fits["system"] == name, column].to_numpy(float) for name in levels]


def seating_section(b: Builder, data: ResultsData, extras: StudyExtras, seating: str) -> None:
    """Add the section of ``seating`` (a page of its own in the PDF) to ``b``."""
    title = ""
    if data.protocol is not None and seating in data.protocol.seating_ids:
        title = data.protocol.seating(seating).title
    b.blocks.append(PageBreak())
    b.heading(
        1,
        f"Seating {seating}" + (f": {title}" if title else ""),
        anchor=seating_anchor(seating),
    )
    levels = data.levels(seating)
    labels = [data.label(n) for n in levels]
    fits = data.fits[data.fits["seating"] == seating]

    b.heading(2, "Systems")
    if data.protocol is not None:
        b.table(
            SYSTEM_COLUMNS,
            _system_rows(data, levels),
            f"The {len(levels)} catch systems of seating {seating} with their derived quantities "
            "(fn = sqrt(k/m)/2π, zeta = b/(2 sqrt(k m)), fd = fn sqrt(1 - zeta²); '|F/X1| "
            "peak: none' where the impedance magnitude has no interior peak).",
            numeric=(False, False) + (True,) * 11,
            small=True,
        )
        systems = [data.protocol.system(n) for n in levels]
        b.figure(
            figures.bode_figure(systems, title=f"Seating {seating}: magnitude Bode plots"),
            f"Magnitude of the position (|X2/X1|, what the eye sees) and impedance (|F/X1|, "
            f"what the hand feels) transfer functions of the seating's systems, in dB, over "
            f"frequency in Hz; the dashed line marks fn = {systems[0].fn_hz:.4f} Hz.",
            f"Bode plots of seating {seating}",
        )
    else:
        b.left_out(
            f"Seating {seating}: the protocol was not available, so its systems table and Bode "
            "plots are left out."
        )

    b.heading(2, "Example catch trial")
    example = extras.examples.get(seating)
    duration = example.x1_m.size / example.rate_hz if example is not None else 0.0
    if example is not None and duration < SPECTROGRAM_WINDOW_S:
        b.para(
            f"Example catch trial: n/a. Its {duration:g} s are shorter than the "
            f"{SPECTROGRAM_WINDOW_S:g} s spectrogram window, so no time-frequency picture can "
            "be drawn (the spectrogram ridge is empty for such trials).",
            "note",
        )
    elif example is not None:
        s_set = data.settings(seating)
        l0_window = (
            s_set.l0_window_s
            if s_set is not None
            else (max(0.0, example.switch_time_s - L0_SPAN_S), example.switch_time_s)
        )
        fig, _fits = figures.timefreq_figure(
            example.t_s,
            example.x1_m,
            example.rate_hz,
            switch_time_s=example.switch_time_s,
            l0_window_s=l0_window,
            title=f"{example.participant}, seating {seating}, run {example.run}: catch to "
            f"{data.label(example.system)}",
        )
        target_hz = recorded_options(data).get("target_hz", 50)
        b.figure(
            fig,
            f"Spectrogram of the hand position x1 (decimated to {fmt(target_hz)} Hz, Hamming "
            f"window {SPECTROGRAM_WINDOW_S:g} s, grey scale in dB below the maximum), the "
            "spectrogram ridge (the source's estimator), the band-pass + Hilbert phase-derivative "
            "track, and each estimator's exponential fit to this single trial (dashed; L0 over "
            f"{l0_window[0]:g}-{l0_window[1]:g} s). The orange dotted line is the catch. The "
            "tables below fit the average of each system's repetitions.",
            f"Time-frequency picture of a catch trial of seating {seating}",
        )
    else:
        why = extras.note or (
            "the study folder was not available"
            if not extras.study
            else f"no readable catch trial of seating {seating} in {extras.study}"
        )
        why = why[:1].lower() + why[1:]
        b.left_out(f"No example catch trial for seating {seating} ({why.rstrip('.')}).")

    estimators = data.estimators or [""]
    b.heading(2, "Adaptation rate and steady state")
    if len(fits):
        panels = []
        refs = [_reference_hz(data, n) for n in levels]
        for col, unit_title in (("tau_per_s", "tau"), ("linf_hz", "Linf")):
            for i, est in enumerate(estimators):
                sub = fits[fits["estimator"] == est] if est else fits
                panels.append(
                    {
                        "values": _values(sub, levels, col),
                        "color": figures.estimator_color(est, i),
                        "title": f"{unit_title}, {est or 'estimator'} estimator",
                        "ylabel": metric(col).axis_label,
                        "pairs": _pairs(data, seating, col, est or None, levels),
                        "references": refs if col == "linf_hz" else None,
                    }
                )
        named = [e for e in estimators if e]
        columns = (
            f"Columns, left to right: the {', '.join(named)} estimators. "
            if len(named) > 1
            else (f"Estimator: {named[0]}. " if named else "")
        )
        reference = str(recorded_options(data).get("reference", "fd"))
        b.figure(
            figures.boxplot_figure(
                panels,
                labels=labels,
                ncols=len(estimators),
                title=f"Seating {seating}: adaptation rate and steady-state frequency per system",
            ),
            f"Per system: one dot per participant (fit to the average of that participant's "
            f"repetitions; {fits['participant'].nunique()} participants), boxes over "
            f"participants. {columns}Brackets mark pairs whose Bonferroni-corrected paired "
            "t-test is significant (* p < 0.05, ** p < 0.01, *** p < 0.001). Dashed lines on "
            f"the Linf panels: each catch system's reference frequency ({reference}).",
            f"Box plots of tau and Linf for seating {seating}",
        )
        b.blocks.append(Table(*_fit_summary(fits, levels, labels, estimators, recorded_jnd(data))))
    else:
        b.left_out(f"Seating {seating}: no fits, so no box plots or fit summary.")

    b.heading(2, "Mechanical power")
    if len(fits):
        est0 = estimators[0]
        sub = fits[fits["estimator"] == est0] if est0 else fits
        window = _catch_window(data, seating)
        span = f" ({fmt(window[0])}-{fmt(window[1])} s)" if window else ""
        panel = {
            "values": _values(sub, levels, "power_w"),
            "color": "#555555",
            "title": "mechanical power after the catch" + _catch_span(data, seating),
            "ylabel": metric("power_w").axis_label,
            "pairs": _pairs(data, seating, "power_w", est0 or None, levels),
        }
        b.figure(
            figures.boxplot_figure([panel], labels=labels, ncols=1, height=3.6),
            f"Mean |F x1'| from the catch to the end of the trial{span} (the power exchanged "
            "with the hand), one dot per participant; brackets as above. Power does not depend "
            "on the frequency estimator.",
            f"Box plot of mechanical power for seating {seating}",
            width=0.62,
        )

    b.heading(2, "Statistics")
    _stats_tables(b, data, seating, levels)


def _fit_summary(fits, levels, labels, estimators, jnd: float):
    rows = []
    for est in estimators:
        sub = fits[fits["estimator"] == est] if est else fits
        for name, label in zip(levels, labels, strict=True):
            cell = sub[sub["system"] == name]
            rows.append(
                (
                    est,
                    label,
                    fmt(len(cell)),
                    _mean_sd(cell["l0_hz"], 3),
                    _mean_sd(cell["linf_hz"], 3),
                    _mean_sd(cell["tau_per_s"], 2),
                    _mean_sd(cell["ss_error_hz"], 3),
                    f"{int(cell['within_jnd'].sum())} / {len(cell)}",
                )
            )
    return (
        (
            "estimator",
            "system",
            "n",
            "L0 (Hz)",
            "Linf (Hz)",
            "tau (1/s)",
            "steady-state error (Hz)",
            f"within {jnd * 100:g} % JND" if math.isfinite(jnd) else "within JND",
        ),
        tuple(rows),
        "Mean (SD) over participants of the per-participant fits.",
        (False, False, True, True, True, True, True, True),
        (),
        True,
    )


def _mean_sd(values, places: int) -> str:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return "–"
    if v.size == 1:
        return f"{v[0]:.{places}f}"
    return f"{v.mean():.{places}f} ({v.std(ddof=1):.{places}f})"


def _metric_name(column: str) -> str:
    return metric(str(column)).header


def _catch_span(data: ResultsData, seating: str) -> str:
    """`` (10-20 s)``: the span after the catch, from the seating's settings ('' if unknown)."""
    s = data.settings(seating)
    return "" if s is None else f" ({s.switch_time_s:g}-{s.catch_duration_s:g} s)"


def _sphericity(r) -> str:
    """Mauchly's p, or why it is not defined: n participants <= k - 1 (k levels, df1 = k - 1)."""
    n, df1 = r.n_participants, r.df1
    if (
        isinstance(r.sphericity_p, float)
        and math.isnan(r.sphericity_p)
        and str(r.method) == "rm_anova"
        and np.isfinite([n, df1]).all()
        and n <= df1
    ):
        return "n/a (n <= k - 1)"
    return fixed(r.sphericity_p, 3)


def _stats_tables(b: Builder, data: ResultsData, seating: str, levels) -> None:
    an = data.anova[data.anova["seating"] == seating]
    if len(an):
        rows = [
            (
                _metric_name(r.metric),
                r.estimator or "–",
                str(r.method),
                fixed(r.F, 3),
                f"{fmt(r.df1)}, {fmt(r.df2)}",
                fmt_p(r.p_unc),
                _sphericity(r),
                fixed(r.eps_gg, 3),
                fmt_p(r.p_gg),
                fixed(r.np2, 3),
                fixed(r.ng2, 3),
                fmt(r.n_participants),
            )
            for r in an.itertuples()
        ]
        b.table(
            (
                "metric",
                "estimator",
                "method",
                "F",
                "df",
                "p",
                "Mauchly p",
                "GG epsilon",
                "p (GG)",
                "partial eta²",
                "gen. eta²",
                "n",
            ),
            rows,
            f"One-way repeated-measures ANOVA over the systems of seating {seating} "
            f"(alpha {ALPHA}): Mauchly's sphericity test, Greenhouse-Geisser corrected p, "
            "partial and generalised eta squared. Mauchly's test is not defined with no more "
            "participants than levels minus one (n <= k - 1): it reads n/a there, and the "
            "Greenhouse-Geisser correction still applies. method 'mixedlm_lr' marks a linear "
            "mixed model with a likelihood-ratio test, used where cells were missing.",
            numeric=(False, False, False) + (True,) * 9,
            small=True,
        )
    else:
        b.para("No ANOVA rows for this seating.", "note")
    pw = data.pairwise[data.pairwise["seating"] == seating]
    if len(pw):
        rows = [
            (
                _metric_name(r.metric),
                r.estimator or "–",
                data.label(r.a),
                data.label(r.b),
                fixed(r.t, 3),
                fmt(r.df),
                fmt_p(r.p_unc),
                fmt_p(r.p_bonf),
                fixed(r.hedges_g, 2),
            )
            for r in pw.itertuples()
        ]
        n_sig = int((pw["p_bonf"].astype(float) < ALPHA).sum())
        b.table(
            ("metric", "estimator", "a", "b", "t", "df", "p", "p (Bonferroni)", "Hedges g"),
            rows,
            f"Paired t-tests between every pair of systems, Bonferroni-corrected within each "
            f"metric and estimator; {n_sig} of {len(pw)} significant at {ALPHA}.",
            numeric=(False, False, False, False, True, True, True, True, True),
            small=True,
        )
