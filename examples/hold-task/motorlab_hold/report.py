"""The hold task's report: the drift curve and the group test, in motorlab's report blocks."""

from __future__ import annotations

from pathlib import Path

import pandas as pd


def write_hold_report(results: Path, outputs, *, study=None, protocol=None, example=None):
    """Write the HTML and/or PDF report of a hold results folder."""
    from motorlab.analysis.results import results_header
    from motorlab.errors import UsageError
    from motorlab.report.document import Builder, fmt, fmt_p, utc_now
    from motorlab.report.figures import pyplot
    from motorlab.report.output import check_outputs, write_documents

    paths = check_outputs(outputs)
    if example is not None:
        raise UsageError("--example: a hold report has no example trial to choose")
    header = results_header(results)
    folder = Path(results)
    trials = pd.read_csv(folder / "trials.csv")
    people = (
        pd.read_csv(folder / "participants.csv")
        if (folder / "participants.csv").stat().st_size > 1
        else pd.DataFrame()
    )
    group = (
        pd.read_csv(folder / "group.csv")
        if (folder / "group.csv").stat().st_size > 1
        else pd.DataFrame()
    )
    b = Builder()
    b.heading(1, "Drift under the bias force")
    b.para(
        "Each trial's drift is the mean offset of the hand from the target over the trial's "
        "second half. Under a constant bias force the drift shrinks as the hand learns to "
        "compensate, and reverses once the force is gone."
    )
    if len(trials):
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6.4, 3.2))
        for pid, one in trials.groupby("participant"):
            ax.plot(one["run"], one["drift_m"] * 1e3, marker=".", lw=0.8, label=pid)
        ax.set_xlabel("trial")
        ax.set_ylabel("drift (mm)")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.legend(fontsize=7, ncols=4)
        fig.tight_layout()
        b.figure(fig, "Drift of every trial, per participant.", "Line plot of drift per trial")
    else:
        b.left_out("No trial could be read, so there is no drift curve.")
    if len(people):
        b.table(
            ("participant", "first drift (mm)", "last drift (mm)", "after-effect (mm)"),
            [
                (
                    r.participant,
                    fmt(r.first_drift_m * 1e3),
                    fmt(r.last_drift_m * 1e3),
                    fmt(r.aftereffect_m * 1e3),
                )
                for r in people.itertuples()
            ],
            "Drift at the start and end of the exposure, and on the first wash-out trial.",
            numeric=(False, True, True, True),
        )
    if len(group) and pd.notna(group["t"].iloc[0]):
        g = group.iloc[0]
        b.para(
            f"First against last exposure drift: t({int(g['df'])}) = {g['t']:.2f}, "
            f"{fmt_p(g['p'])} (paired t-test, n = {int(g['n'])})."
        )
    report = b.report("Hold task", header.record.get("protocol", {}).get("name") or "", utc_now())
    return write_documents(report, paths)
