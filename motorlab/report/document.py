"""The report's content as a neutral list of blocks, rendered alike to HTML and PDF.

:func:`build_report` decides what the report says (sections, tables, figures); the renderers
in :mod:`motorlab.report.html` and :mod:`motorlab.report.pdf` only decide how it looks, so the
two documents cannot drift apart.  Figures are rendered once, to PNG bytes.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motorlab import __version__
from motorlab.analysis.frequency import SPECTROGRAM_WINDOW_S
from motorlab.analysis.metrics import metric
from motorlab.analysis.settings import L0_SPAN_S
from motorlab.report import figures
from motorlab.report.data import (
    ResultsData,
    StudyExtras,
)

ALPHA = 0.05


@dataclass(frozen=True)
class Heading:
    """A section heading; ``level`` 1 or 2; ``anchor`` is unique within the report."""

    level: int
    text: str
    anchor: str


@dataclass(frozen=True)
class Paragraph:
    """Plain text (renderers escape it); ``style`` is ``body`` or ``note``.

    ``link`` is the anchor of a heading this paragraph points to, shown as ``link_text`` after
    the text (a link in the HTML and in the PDF).
    """

    text: str
    style: str = "body"
    link: str = ""
    link_text: str = ""


@dataclass(frozen=True)
class Table:
    """A real table: header cells, rows of text cells, a caption.

    ``numeric`` flags the columns to right-align.  ``widths`` are relative column widths
    (optional; the PDF uses them).
    """

    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""
    numeric: tuple[bool, ...] = ()
    widths: tuple[float, ...] = ()
    small: bool = False


@dataclass(frozen=True)
class Figure:
    """A PNG figure with its caption; ``width`` is the fraction of the text width it spans."""

    png: bytes
    caption: str
    alt: str
    width: float = 1.0


@dataclass(frozen=True)
class PageBreak:
    """Start a new page in the PDF (the HTML ignores it)."""


@dataclass(frozen=True)
class Report:
    """Title, subtitle and blocks of one report."""

    title: str
    subtitle: str
    created_utc: str
    blocks: tuple = field(default_factory=tuple)
    #: What the report had to leave out and why, one line each (also said in the report).
    missing: tuple[str, ...] = ()

    @property
    def headings(self) -> list[Heading]:
        return [b for b in self.blocks if isinstance(b, Heading)]

    @property
    def figures(self) -> list[Figure]:
        return [b for b in self.blocks if isinstance(b, Figure)]


# ------------------------------------------------------------------------------ formatting


def fmt(value: Any, digits: int = 3) -> str:
    """A table cell: numbers to ``digits`` significant places, NaN/None as an en dash."""
    if value is None:
        return "–"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return "–"
        if v != 0 and (abs(v) < 10**-(digits) or abs(v) >= 10 ** (digits + 3)):
            return f"{v:.{digits - 1}e}"
        if float(v).is_integer() and abs(v) < 1e6:
            return (
                f"{v:.0f}" if digits <= 0 else f"{v:.{max(digits - 1, 0)}f}".rstrip("0").rstrip(".")
            )
        return f"{v:.{digits}g}" if abs(v) >= 1 else f"{v:.{digits}f}"
    text = str(value)
    return text if text not in ("nan", "None") else "–"


def fmt_p(p: Any) -> str:
    """A p-value: ``< 0.001`` below one in a thousand, else three decimals, with stars."""
    try:
        v = float(p)
    except (TypeError, ValueError):
        return "–"
    if not math.isfinite(v):
        return "–"
    text = "< 0.001" if v < 0.001 else f"{v:.3f}"
    mark = figures.stars(v)
    return f"{text} {mark}" if mark else text


def _fixed(value: Any, places: int) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    return f"{v:.{places}f}" if math.isfinite(v) else "–"


def _options(data: ResultsData) -> dict:
    """The options analysis.json records (the typed record has checked their shape)."""
    return data.options


def _jnd(data: ResultsData) -> float:
    """The JND the analysis judged ``within_jnd`` with (a fraction)."""
    try:
        return float(_options(data)["jnd"])
    except (KeyError, TypeError, ValueError):
        return math.nan


def _catch_window(data: ResultsData, seating: str) -> tuple[float, float] | None:
    """(catch time, trial end) of a seating's catch trials, s, from the protocol."""
    if data.protocol is None or seating not in data.protocol.seating_ids:
        return None
    catch = data.protocol.seating(seating).settings.catch
    return float(catch.switch_time_s), float(catch.trial_duration_s)


def _seating_anchor(seating: str) -> str:
    return _anchor(f"seating {seating}")


def _anchor(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


class _Builder:
    """Collects a report's blocks, numbering headings and keeping anchors unique."""

    def __init__(self) -> None:
        self.blocks: list = []
        self.numbers = [0, 0]
        self.anchors: set[str] = set()
        self.missing: list[str] = []

    def left_out(self, text: str) -> None:
        """A note in the report about a part that could not be made, also kept for the caller."""
        self.para(text, "note")
        if text not in self.missing:
            self.missing.append(text)

    def heading(self, level: int, text: str, *, number: bool = True, anchor: str = "") -> None:
        if number:
            if level == 1:
                self.numbers = [self.numbers[0] + 1, 0]
                text = f"{self.numbers[0]} {text}"
            else:
                self.numbers[1] += 1
                text = f"{self.numbers[0]}.{self.numbers[1]} {text}"
        anchor = base = anchor or _anchor(text) or "section"
        i = 2
        while anchor in self.anchors:
            anchor, i = f"{base}-{i}", i + 1
        self.anchors.add(anchor)
        self.blocks.append(Heading(level, text, anchor))

    def para(self, text: str, style: str = "body", *, link: str = "", link_text: str = "") -> None:
        self.blocks.append(Paragraph(text, style, link, link_text))

    def table(self, columns, rows, caption: str = "", *, numeric=(), widths=(), small=False):
        self.blocks.append(
            Table(
                tuple(columns),
                tuple(tuple(r) for r in rows),
                caption,
                tuple(numeric),
                tuple(widths),
                small,
            )
        )

    def figure(self, fig, caption: str, alt: str, *, width: float = 1.0, dpi: int = 110) -> None:
        self.blocks.append(Figure(figures.figure_png(fig, dpi=dpi), caption, alt, width))


#: The block collector, shared with the other tasks' reports (motorlab.tasks.reaching.report).
Builder = _Builder


# ------------------------------------------------------------------------------ sections


def _summary(b: _Builder, data: ResultsData) -> None:
    from motorlab.report.summary import summarize_findings

    b.heading(1, "Summary of findings")
    jnd = _jnd(data)
    reference = str(_options(data).get("reference", "fd"))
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
            link=_seating_anchor(f.seating),
            link_text=f"Details: seating {f.seating}.",
        )


def _flatten(options: Any, prefix: str = "") -> list[tuple[str, str]]:
    if isinstance(options, dict):
        out = []
        for key in sorted(options):
            out += _flatten(options[key], f"{prefix}.{key}" if prefix else str(key))
        return out
    if isinstance(options, list | tuple):
        return [(prefix, ", ".join(fmt(v) for v in options))]
    if isinstance(options, float):
        return [(prefix, f"{options:.6g}")]
    return [(prefix, fmt(options))]


@dataclass(frozen=True)
class Provenance:
    """What produced a report: the facts the Provenance section shows, whatever the task.

    ``files_sha256`` maps input file -> SHA-256; ``digest_sha256`` is the digest over them as
    the analysis made it; ``problems`` is the analysis's problems table (file, problem).
    """

    protocol_name: str
    protocol_sha256: str
    software_version: str
    analysis_created_utc: str
    study: str
    results_folder: str
    options: dict
    files_sha256: dict
    digest_sha256: str
    problems: Any


def provenance_section(b: _Builder, prov: Provenance, created: str) -> None:
    """The Provenance section (with analysis options and problems found), shared by tasks."""
    b.heading(1, "Provenance")
    sums = prov.files_sha256
    rows = [
        ("protocol", prov.protocol_name),
        ("protocol SHA-256", prov.protocol_sha256),
        ("analysis software version", prov.software_version),
        ("report software version", __version__),
        ("analysis date (UTC)", prov.analysis_created_utc),
        ("report date (UTC)", created),
        ("input files", fmt(len(sums))),
        ("digest of the input checksums (SHA-256)", prov.digest_sha256 or "unknown"),
        ("study folder", prov.study or "unknown"),
        ("results folder", prov.results_folder),
    ]
    b.table(("item", "value"), rows, "What produced this report.", widths=(0.32, 0.68))
    if sums:
        b.para(
            f"The digest summarises the SHA-256 checksums of all {len(sums)} input files listed "
            "in analysis.json: it changes when any input file, or the set of files, changes.",
            "note",
        )
    options = prov.options
    b.heading(2, "Analysis options")
    if options:
        b.table(("option", "value"), _flatten(options), "Options the analysis ran with.")
    else:
        b.para("analysis.json records no options.", "note")
    b.heading(2, "Problems found")
    probs = prov.problems
    if probs is not None and len(probs):
        b.table(
            ("file", "problem"),
            [(str(r.file), str(r.problem)) for r in probs.itertuples()],
            f"{len(probs)} problem(s) reported by the analysis; the files named were excluded.",
            widths=(0.45, 0.55),
            small=True,
        )
    else:
        b.para("The analysis reported no problems: every input file was read and used.")


def _provenance(b: _Builder, data: ResultsData, extras: StudyExtras, created: str) -> None:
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
        .agg(kind=("kind", "first"), excluded=("excluded", "max"), reason=("reason", "first"))
    )


def _overview(b: _Builder, data: ResultsData, extras: StudyExtras) -> None:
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
    excluded = trials[trials["excluded"]]
    if len(excluded):
        b.table(
            ("participant", "seating", "run", "kind", "reason"),
            [
                (r.participant, r.seating, fmt(r.run), r.kind, fmt(r.reason))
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
                _fixed(d["fn_hz"], 4),
                _fixed(d["zeta"], 3),
                _fixed(d["fd_hz"], 4),
                _fixed(d["position_peak_hz"], 4),
                "none" if d["impedance_peak_hz"] is None else _fixed(d["impedance_peak_hz"], 4),
                _fixed(d["position_gain_at_fn"], 3),
                _fixed(d["impedance_gain_at_fn"], 2),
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


def _seating(b: _Builder, data: ResultsData, extras: StudyExtras, seating: str) -> None:
    title = ""
    if data.protocol is not None and seating in data.protocol.seating_ids:
        title = data.protocol.seating(seating).title
    b.blocks.append(PageBreak())
    b.heading(
        1, f"Seating {seating}" + (f": {title}" if title else ""), anchor=_seating_anchor(seating)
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
        target_hz = _options(data).get("target_hz", 50)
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
        reference = str(_options(data).get("reference", "fd"))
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
        b.blocks.append(Table(*_fit_summary(fits, levels, labels, estimators, _jnd(data))))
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
    return _fixed(r.sphericity_p, 3)


def _stats_tables(b: _Builder, data: ResultsData, seating: str, levels) -> None:
    an = data.anova[data.anova["seating"] == seating]
    if len(an):
        rows = [
            (
                _metric_name(r.metric),
                r.estimator or "–",
                str(r.method),
                _fixed(r.F, 3),
                f"{fmt(r.df1)}, {fmt(r.df2)}",
                fmt_p(r.p_unc),
                _sphericity(r),
                _fixed(r.eps_gg, 3),
                fmt_p(r.p_gg),
                _fixed(r.np2, 3),
                _fixed(r.ng2, 3),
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
                _fixed(r.t, 3),
                fmt(r.df),
                fmt_p(r.p_unc),
                fmt_p(r.p_bonf),
                _fixed(r.hedges_g, 2),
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


def _learning(b: _Builder, data: ResultsData, extras: StudyExtras) -> None:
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


def _appendix(b: _Builder, data: ResultsData, extras: StudyExtras) -> None:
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
                    _fixed(r.l0_hz, 3),
                    _fixed(r.linf_hz, 3),
                    _fixed(r.tau_per_s, 2),
                    f"{_fixed(r.tau_ci_low, 2)} – {_fixed(r.tau_ci_high, 2)}",
                    _fixed(r.ss_error_hz, 3),
                    fmt(r.within_jnd),
                    _fixed(r.power_w, 4),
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
        From :func:`motorlab.report.load_results`.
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
    created = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
    b = _Builder()
    _summary(b, data)
    _provenance(b, data, extras, created)
    _overview(b, data, extras)
    for seating in data.seatings:
        _seating(b, data, extras, seating)
    _learning(b, data, extras)
    _appendix(b, data, extras)
    protocol_title = data.protocol.title if data.protocol is not None else ""
    heading = title or "Study report"
    subtitle = f"{data.protocol_name}" + (f" — {protocol_title}" if protocol_title else "")
    return Report(heading, subtitle, created, tuple(b.blocks), tuple(b.missing))
