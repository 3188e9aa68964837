"""The tracking task's report: findings, provenance, learning curves, Bode plots with the
crossover fit, gain matrices as vectors, and tables, in motorlab's report blocks."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

PHASE_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _read(folder: Path, name: str) -> pd.DataFrame:
    path = folder / f"{name}.csv"
    if not path.exists() or path.stat().st_size <= 1:
        return pd.DataFrame()
    return pd.read_csv(path)


def _ci(row, name: str, digits: int = 3) -> str:
    from motorlab.report.document import fmt

    lo, hi = row.get(f"{name}_lo"), row.get(f"{name}_hi")
    inner = "" if lo is None or pd.isna(lo) else f" [{fmt(lo, digits)}, {fmt(hi, digits)}]"
    return f"{fmt(row[name], digits)}{inner}"


def _phases(trials: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(trials.sort_values("run")["phase"]))


def _findings(b, trials, blocks, group) -> None:
    from motorlab.report.document import fmt, fmt_p

    b.heading(1, "Summary of findings")
    phases = _phases(trials)
    n = trials["participant"].nunique()
    counts = trials.groupby("phase", sort=False)["run"].nunique()
    b.para(f"{n} participant(s), {len(phases)} phases: "
           + ", ".join(f"{p} ({counts[p]} trials)" for p in phases) + ".")  # fmt: skip
    for row in group.itertuples() if len(group) else ():
        what = "tracking error" if row.measure == "rms_error_m" else "gain-matrix angle"
        if isinstance(row.note, str) and row.note:
            b.para(f"No test of the {what} over phases: {row.note}.", "note")
            continue
        verdict = "differs" if row.p_gg < 0.05 else "does not differ significantly"
        b.para(f"The {what} {verdict} over phases: F({int(row.df1)}, {int(row.df2)}) = "
               f"{row.F:.2f}, p = {fmt_p(row.p_gg)} (repeated-measures ANOVA, Greenhouse-Geisser "
               f"corrected; n = {int(row.n_participants)}).")  # fmt: skip
    if len(blocks):
        med = blocks.groupby("phase", sort=False)[["crossover_rad_s", "delay_s"]].median()
        b.para("Crossover-model fits, median over participants: " + "; ".join(
            f"{p}: gain {fmt(med.loc[p, 'crossover_rad_s'])} rad/s, delay "
            f"{fmt(med.loc[p, 'delay_s'] * 1e3)} ms" for p in phases if p in med.index) + ".",
            link="crossover-fits", link_text="Details: the fits.")  # fmt: skip
    if trials["angle_deg"].notna().any():
        last = trials.sort_values("run").groupby(["participant", "phase"], sort=False).tail(3)
        ang = last.groupby("phase", sort=False)["angle_deg"].mean()
        b.para("Gain-matrix rotation angle over the last 3 trials of each phase (mean): "
               + ", ".join(f"{p} {fmt(ang[p])} deg" for p in phases if p in ang.index) + ".")  # fmt: skip


def _learning(b, trials) -> None:
    from motorlab.report.figures import pyplot

    b.heading(1, "Learning curves")
    plt = pyplot()
    planar = trials["angle_deg"].notna().any()
    fig, axes = plt.subplots(2 if planar else 1, 1, figsize=(6.4, 5.2 if planar else 2.8),
                             sharex=True, squeeze=False)  # fmt: skip
    for pid, one in trials.groupby("participant"):
        axes[0, 0].plot(one["run"], one["rms_error_m"] * 1e3, lw=0.8, marker=".", label=pid)
        if planar:
            axes[1, 0].plot(one["run"], one["angle_deg"], lw=0.8, marker=".")
    for ax in axes[:, 0]:
        for i, (_, one) in enumerate(trials.groupby("phase", sort=False)):
            if i % 2:
                ax.axvspan(one["run"].min() - 0.5, one["run"].max() + 0.5, color="0.93", lw=0)
    axes[0, 0].set_ylabel("RMS error (mm)")
    axes[0, 0].legend(fontsize=6, ncols=5)
    if planar:
        axes[1, 0].set_ylabel("gain-matrix angle (deg)")
        axes[1, 0].axhline(0, color="0.6", lw=0.6)
    axes[-1, 0].set_xlabel("trial")
    fig.tight_layout()
    angle = " and the rotation angle of the target-to-hand gain matrix" if planar else ""
    b.figure(fig, "Tracking error (RMS distance of cursor from target over the analysed "
             f"periods){angle}, per trial and participant; phases shaded alternately.",
             "Learning curves")  # fmt: skip


def _bode(b, block_freq, blocks, phases) -> None:
    from motorlab.report.figures import pyplot
    from motorlab.tasks.tracking.fit import model_response

    b.heading(1, "Frequency responses", anchor="crossover-fits")
    b.para("Target-to-hand response along the axis each frequency drives (gain and phase), "
           "mean over participants of each block's mean response (points), and the crossover "
           "model with each block's median fitted parameters (lines).")  # fmt: skip
    plt = pyplot()
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for i, phase in enumerate(phases):
        one = block_freq[block_freq["phase"] == phase]
        if not len(one):
            continue
        color = PHASE_COLORS[i % len(PHASE_COLORS)]
        mean = one.groupby(["axis", "frequency_hz"], as_index=False)[["re_x", "im_x", "re_y",
                                                                      "im_y"]].mean()  # fmt: skip
        own = np.where(mean["axis"] == "x", mean["re_x"] + 1j * mean["im_x"],
                       mean["re_y"] + 1j * mean["im_y"])  # fmt: skip
        order = np.argsort(mean["frequency_hz"].to_numpy())
        f = mean["frequency_hz"].to_numpy()[order]
        ax_g.plot(f, np.abs(own[order]), "o", color=color, ms=3, label=phase)
        ax_p.plot(f, np.degrees(np.unwrap(np.angle(own[order]))), "o", color=color, ms=3)
        fits = blocks[blocks["phase"] == phase]
        if len(fits):
            med = fits[["crossover_rad_s", "delay_s", "feedforward_gain",
                        "compensation_deg"]].median().to_dict()  # fmt: skip
            plant = json.loads(fits.iloc[0]["plant_spec"])
            grid = np.geomspace(f.min(), f.max(), 80)
            model = model_response(med, plant, grid, np.zeros(grid.size, int))[:, 0]
            ax_g.plot(grid, np.abs(model), "-", color=color, lw=0.8)
            ax_p.plot(grid, np.degrees(np.unwrap(np.angle(model))), "-", color=color, lw=0.8)
    ax_g.set_xscale("log")
    ax_g.set_ylabel("gain")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    ax_g.legend(fontsize=7)
    fig.tight_layout()
    b.figure(fig, "Bode plot per block (protocol phase) with the fitted crossover model.",
             "Bode plot of the target-to-hand responses")  # fmt: skip


def _matrices(b, block_freq, phases) -> None:
    from motorlab.report.figures import pyplot

    if not (block_freq["axis"] == "y").any():
        return
    b.heading(1, "Gain matrices")
    b.para("Each pair of neighbouring x and y frequencies gives a 2x2 target-to-hand gain "
           "matrix; its two columns (real parts, group mean) are drawn as vectors: the hand's "
           "response to target motion along x (solid) and along y (dashed).  An unperturbed "
           "tracker's are the unit axes; a rotation of the hand's response turns both.")  # fmt: skip
    plt = pyplot()
    pairs = sorted(block_freq[block_freq["axis"] == "x"]["frequency_hz"].unique())
    ys = sorted(block_freq[block_freq["axis"] == "y"]["frequency_hz"].unique())
    fig, axes = plt.subplots(len(phases), len(pairs), figsize=(6.4, 1.3 * len(phases) + 0.4),
                             squeeze=False)  # fmt: skip
    for i, phase in enumerate(phases):
        one = block_freq[block_freq["phase"] == phase]
        mean = one.groupby(["axis", "frequency_hz"])[["re_x", "re_y"]].mean()
        for k, (fx, fy) in enumerate(zip(pairs, ys, strict=False)):
            ax = axes[i, k]
            for (axis, f), style in ((("x", fx), "-"), (("y", fy), "--")):
                if (axis, f) in mean.index:
                    vx, vy = mean.loc[(axis, f)]
                    ax.annotate("", xy=(vx, vy), xytext=(0, 0), arrowprops={
                        "arrowstyle": "->", "color": PHASE_COLORS[i % 6], "ls": style, "lw": 1})  # fmt: skip
            ax.set_xlim(-1.3, 1.3)
            ax.set_ylim(-1.3, 1.3)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.axhline(0, color="0.85", lw=0.5)
            ax.axvline(0, color="0.85", lw=0.5)
            if i == 0:
                ax.set_title(f"{fx:g}/{fy:g} Hz", fontsize=6)
            if k == 0:
                ax.set_ylabel(phase, fontsize=7)
    fig.tight_layout()
    b.figure(fig, "Gain matrices as vectors, per phase (rows) and frequency pair (columns).",
             "Gain matrix vectors")  # fmt: skip


def _tables(b, blocks, block_freq, group) -> None:
    from motorlab.report.document import fmt

    b.heading(1, "Tables")
    if len(blocks):
        b.table(("participant", "phase", "gain (rad/s)", "delay (s)", "comp. (deg)",
                 "fit rel. rms"),
                [(r["participant"], r["phase"], _ci(r, "crossover_rad_s"), _ci(r, "delay_s"),
                  _ci(r, "compensation_deg"), fmt(r["fit_rms_rel"]))
                 for _, r in blocks.iterrows()],
                "Crossover-model fit per block, 95 % bootstrap intervals over trials in brackets.",
                numeric=(False, False, True, True, True, True), small=True)  # fmt: skip
    if len(block_freq):
        g = block_freq.groupby(["phase", "axis", "frequency_hz"], sort=False)[
            ["re_x", "im_x", "re_y", "im_y", "coherence"]].mean().reset_index()  # fmt: skip
        own = np.where(g["axis"] == "x", g["re_x"] + 1j * g["im_x"], g["re_y"] + 1j * g["im_y"])
        g["gain"] = np.abs(own)
        # the phase of the mean response, unwrapped along frequency (a lag grows past 180 deg)
        g["phase_deg"] = np.degrees(np.angle(own))
        for _, rows in g.groupby(["phase", "axis"], sort=False):
            order = rows.sort_values("frequency_hz").index
            g.loc[order, "phase_deg"] = np.degrees(np.unwrap(np.angle(own[order])))
        b.table(("phase", "axis", "frequency (Hz)", "gain", "phase (deg)", "coherence"),
                [(r.phase, r.axis, fmt(r.frequency_hz), fmt(r.gain), fmt(r.phase_deg),
                  fmt(r.coherence)) for r in g.itertuples()],
                "Response along the driven axis per block and frequency (the mean over "
                "participants of their blocks' mean responses; phase unwrapped along "
                "frequency); coherence across the block's trials.",
                numeric=(False, False, True, True, True, True), small=True)  # fmt: skip
    if len(group) and "F" in group:
        b.table(("measure", "F", "df", "p (GG)", "partial eta^2"),
                [(r.measure, fmt(r.F), f"{fmt(r.df1)}, {fmt(r.df2)}", fmt(r.p_gg), fmt(r.np2))
                 for r in group.itertuples() if not (isinstance(r.note, str) and r.note)],
                "Repeated-measures ANOVA over phases of the per-participant means.",
                numeric=(False, True, False, True, True))  # fmt: skip


def _validity(b, trials: pd.DataFrame, record: dict) -> pd.DataFrame:
    """First-page warnings for participants whose excluded share passes the protocol's; the
    trials the analysis used (the excluded ones are in the status table only)."""
    from motorlab.analysis.validity import excluded_share_warnings
    from motorlab.tasks.tracking.validity import TrackingValidity

    if "excluded" not in trials:  # a results folder from before trials had a status
        return trials
    rule = TrackingValidity(**(record.get("validity") or {})).rule()
    every = trials.assign(excluded=trials["excluded"].astype(bool),
                          phase=trials["phase"].fillna("unknown"))  # fmt: skip
    for line in excluded_share_warnings(every, rule, phase="phase"):
        b.warn(line)
    return trials[~every["excluded"]]


def _status_table(b, trials: pd.DataFrame) -> None:
    from motorlab.report.document import fmt
    from motorlab.report.validity import status_table

    if "status" not in trials:
        return
    every = trials.assign(excluded=trials["excluded"].astype(bool),
                          phase=trials["phase"].fillna("unknown"),
                          status=trials["status"].fillna("valid"))  # fmt: skip
    b.heading(1, "Trials and their validity")
    status_table(
        b,
        every,
        ("participant", "phase"),
        "Trials per validity status, per participant and phase (docs/tracking.md defines each "
        "status); excluded trials are left out of the blocks, the fits and the group tests.",
    )
    excluded = every[every["excluded"]]
    if len(excluded):
        b.table(("participant", "run", "phase", "status", "reason"),
                [(r.participant, fmt(r.run), r.phase, r.status, str(r.reason))
                 for r in excluded.itertuples()],
                "Excluded trials and why.", small=True)  # fmt: skip


def write_tracking_report(results: Path, outputs, *, study=None, protocol=None, example=None):
    """Write the HTML and/or PDF report of a tracking results folder."""
    from motorlab.analysis.results import results_header
    from motorlab.errors import UsageError
    from motorlab.report.document import Builder, Provenance, provenance_section, utc_now
    from motorlab.report.output import check_outputs, write_documents

    paths = check_outputs(outputs)
    if example is not None:
        raise UsageError("--example: a tracking report has no example trial to choose")
    header = results_header(results)
    folder = Path(results)
    trials, blocks = _read(folder, "trials"), _read(folder, "blocks")
    every = trials
    block_freq, group = _read(folder, "block_frequencies"), _read(folder, "group")
    problems = _read(folder, "problems")
    record = header.record
    created = utc_now()
    b = Builder()
    if len(trials):
        trials = _validity(b, trials, record)
    if len(trials):
        _findings(b, trials, blocks, group)
    else:
        b.heading(1, "Summary of findings")
        b.left_out("No trial could be analysed, so there are no findings.")
    files = record.get("files") or {}
    lines = "".join(f"{sha}  {name}\n" for name, sha in sorted(files.items()))
    provenance_section(b, Provenance(
        protocol_name=record.get("protocol", {}).get("name") or "",
        protocol_sha256=record.get("protocol", {}).get("sha256") or "",
        software_version=record.get("software_version", ""),
        analysis_created_utc=record.get("created_utc", "unknown"),
        study=str(study or record.get("study") or ""), results_folder=folder.name,
        options=record.get("options") or {}, files_sha256=files,
        digest_sha256=hashlib.sha256(lines.encode()).hexdigest() if files else "",
        problems=problems), created)  # fmt: skip
    if len(every):
        _status_table(b, every)
    if len(trials):
        phases = _phases(trials)
        _learning(b, trials)
        if len(block_freq):
            _bode(b, block_freq, blocks, phases)
            _matrices(b, block_freq, phases)
        _tables(b, blocks, block_freq, group)
    report = b.report("Tracking study report", record.get("protocol", {}).get("name") or "",
                      created)  # fmt: skip
    return write_documents(report, paths)
