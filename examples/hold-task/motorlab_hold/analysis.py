"""The hold task's study analysis: every trial's drift, per participant and group, one folder.

The study is listed by motorlab's one study scanner (links leaving the study are refused unless
``follow_links``), each trial file read by motorlab's reader, and the tables written by the one
results writer of every task.  A trial that cannot be read is a row of ``problems.csv``; the
rest is analysed.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from motorlab_hold.measures import group_test, participant_summary, trial_drift

TRIAL_COLUMNS = ("participant", "run", "phase", "index_in_phase", "bias_n", "drift_m", "spread_m")


@dataclass(frozen=True)
class HoldOptions:
    """``motorlab analyze`` options of a hold study (none but the bootstrap's seed)."""

    seed: int = 0


@dataclass(frozen=True)
class HoldResults:
    """The tables and record of one analysis of a hold study."""

    trials: pd.DataFrame
    participants: pd.DataFrame
    group: pd.DataFrame
    problems: pd.DataFrame
    record: dict

    def summary(self) -> str:
        n = self.participants["participant"].nunique() if len(self.participants) else 0
        return f"analysed {len(self.trials)} hold trials of {n} participants"


def analyze_hold_study(study: Path, *, options: HoldOptions, follow_links: bool = False,
                       progress=None) -> HoldResults:  # fmt: skip
    """Drift of every trial of ``study``, then the per-participant and group tables."""
    from motorlab import __version__
    from motorlab.analysis.study import scan_study
    from motorlab.errors import MotorlabError
    from motorlab.recording import read_trial

    scan = scan_study(study, follow_links=follow_links, default_task="hold")
    rows, problems = [], list(scan.problems)
    digests = {}
    for done, item in enumerate(scan.tasks, 1):
        try:
            record = read_trial(item.path)
        except (MotorlabError, OSError) as exc:
            problems.append({"file": item.file, "problem": str(exc).splitlines()[0],
                             "stage": "read", "participant": item.participant,
                             "seating": item.seating, "run": item.run})  # fmt: skip
            continue
        meta = record.metadata
        digests[item.file] = hashlib.sha256(Path(item.path).read_bytes()).hexdigest()
        rows.append({"participant": item.participant, "run": item.run, "phase": meta["phase"],
                     "index_in_phase": meta["index_in_phase"], "bias_n": meta["bias_force_n"],
                     **trial_drift(record.samples, meta["target_x_m"])})  # fmt: skip
        if progress is not None:
            progress("trials", done, len(scan.tasks))
    trials = pd.DataFrame(rows, columns=list(TRIAL_COLUMNS))
    trials = trials.sort_values(["participant", "run"], ignore_index=True)
    participants = participant_summary(trials) if len(trials) else pd.DataFrame()
    group = pd.DataFrame([group_test(participants)]) if len(participants) else pd.DataFrame()
    record = {
        "software_version": __version__,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "study": str(study),
        "options": asdict(options),
        "protocol": {"name": scan.protocol_name, "sha256": scan.protocol_sha256},
        "counts": {
            "trials": len(trials),
            "participants": int(trials["participant"].nunique()),
            "problems": len(problems),
        },
        "files": digests,
    }
    problems_table = pd.DataFrame(
        problems, columns=["file", "problem", "stage", "participant", "seating", "run"]
    )
    return HoldResults(trials, participants, group, problems_table, record)


def write_hold_results(results: HoldResults, out: Path, *, force: bool = False):
    """The results folder: trials, participants, group and problems tables, analysis.json."""
    from motorlab.analysis.results import write_results_folder

    tables = {"trials": results.trials, "participants": results.participants,
              "group": results.group, "problems": results.problems}  # fmt: skip
    return write_results_folder(out, tables, results.record, task="hold", force=force)
