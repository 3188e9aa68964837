"""The tracking task's study analysis: every trial's responses, blocks, fits and group tests.

The study is listed by motorlab's one study scanner (links leaving the study are refused unless
``follow_links``), each trial read by motorlab's reader and measured (:mod:`.measures`) and given its validity status (:mod:`.validity`); a
block is one participant's trials of one protocol phase: its mean response per frequency, the
coherence across its trials and the crossover fit with bootstrap intervals (:mod:`.fit`).  The
group tests are the statistics core's repeated-measures ANOVA over phases of the tracking error
and (planar targets) of the gain matrix's rotation angle.  A trial that cannot be read or
measured is a row of ``problems.csv`` and a ``dropped`` row of ``trials.csv``; a trial the
protocol's validity rule excludes keeps its row (status, reason, no measures) and is left out
of the blocks, the fits and the group tests; the rest is analysed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from motorlab.tasks.tracking.measures import FREQUENCY_COLUMNS, coherence, trial_measures

TRIAL_COLUMNS = ("participant", "run", "phase", "index_in_phase", "plant", "rms_error_m",
                 "unexcited_share", "angle_deg", "gain", "status", "excluded", "reason")  # fmt: skip
#: The measures of a trial, empty (NaN) in the row of an excluded one.
MEASURES = ("rms_error_m", "unexcited_share", "angle_deg", "gain")
KEYS = ("participant", "run", "phase")
PROBLEM_COLUMNS = ["file", "problem", "stage", "participant", "seating", "run"]


@dataclass(frozen=True)
class TrackingOptions:
    """``motorlab analyze`` options of a tracking study."""

    bootstrap: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        from motorlab.errors import UsageError

        b = self.bootstrap
        if isinstance(b, bool) or not isinstance(b, int) or not 0 <= b <= 10_000:
            raise UsageError(f"bootstrap: expected 0 to 10000 resamples, found {b!r:.40}")


@dataclass(frozen=True)
class TrackingResults:
    """The tables and record of one analysis of a tracking study."""

    trials: pd.DataFrame
    frequencies: pd.DataFrame
    blocks: pd.DataFrame
    block_frequencies: pd.DataFrame
    group: pd.DataFrame
    problems: pd.DataFrame
    record: dict

    def summary(self) -> str:
        n = self.trials["participant"].nunique() if len(self.trials) else 0
        excluded = int(self.trials["excluded"].sum()) if len(self.trials) else 0
        used = len(self.trials) - excluded
        text = f"analysed {used} tracking trials of {n} participants"
        return text + (f"; {excluded} excluded (trials.csv says why)" if excluded else "")


def _block_data(freq: pd.DataFrame, plant: dict):
    from motorlab.tasks.tracking.fit import BlockData

    first = freq[freq["run"] == freq["run"].min()].sort_values(["axis", "pair"])
    runs = sorted(freq["run"].unique())
    cols = np.empty((len(runs), len(first), 2), complex)
    for i, run in enumerate(runs):
        one = freq[freq["run"] == run].sort_values(["axis", "pair"])
        cols[i, :, 0] = one["re_x"].to_numpy() + 1j * one["im_x"].to_numpy()
        cols[i, :, 1] = one["re_y"].to_numpy() + 1j * one["im_y"].to_numpy()
    axes = (first["axis"] == "y").to_numpy().astype(int)
    return BlockData(first["frequency_hz"].to_numpy(float), axes, cols, plant)


def block_tables(trials, freq, target, plants, options) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per participant and phase: the crossover fit, and the mean response and coherence per
    frequency."""
    from motorlab.tasks.tracking.fit import fit_block

    blocks, per_freq = [], []
    order = {p: i for i, p in enumerate(dict.fromkeys(trials["phase"]))}
    for (pid, phase), one in freq.groupby(["participant", "phase"], sort=False):
        data = _block_data(one, plants[(pid, phase)])
        runs = sorted(one["run"].unique())
        tgt = np.stack([target[(pid, r)] for r in runs])  # (trials, n) complex coefficients
        fit = fit_block(data, bootstrap=options.bootstrap, seed=options.seed)
        blocks.append({"participant": pid, "phase": phase, "order": order[phase],
                       "plant": plants[(pid, phase)]["kind"],
                       "plant_spec": json.dumps(plants[(pid, phase)], sort_keys=True), **fit})  # fmt: skip
        mean = data.columns.mean(axis=0)
        own = data.columns[:, np.arange(len(data.axes)), data.axes]
        coh = coherence(own, tgt)
        for i, f in enumerate(data.frequencies_hz):
            h = mean[i, data.axes[i]]
            per_freq.append({"participant": pid, "phase": phase, "axis": "xy"[data.axes[i]],
                             "frequency_hz": f, "re_x": mean[i, 0].real, "im_x": mean[i, 0].imag,
                             "re_y": mean[i, 1].real, "im_y": mean[i, 1].imag, "gain": abs(h),
                             "phase_deg": float(np.degrees(np.angle(h))),
                             "coherence": float(coh[i])})  # fmt: skip
    blocks_df = pd.DataFrame(blocks).sort_values(["participant", "order"], ignore_index=True)
    return blocks_df, pd.DataFrame(per_freq)


def group_tests(trials: pd.DataFrame) -> pd.DataFrame:
    """RM-ANOVA over phases of the per-participant mean error and (planar) angle."""
    from motorlab.analysis.stats import rm_anova
    from motorlab.errors import AnalysisError

    rows = []
    for dv in ("rms_error_m", "angle_deg"):
        data = trials.dropna(subset=[dv])
        if data.empty:
            continue
        try:
            res = rm_anova(data, dv=dv, within="phase", subject="participant")
        except AnalysisError as exc:
            rows.append({"measure": dv, "note": str(exc).splitlines()[0]})
            continue
        rows.append({"measure": dv, **res.iloc[0].to_dict(), "note": ""})
    return pd.DataFrame(rows)


def analyze_tracking_study(study: Path, *, options: TrackingOptions, follow_links: bool = False,
                           progress=None) -> TrackingResults:  # fmt: skip
    """Measure every trial of ``study``, then the block, fit and group tables."""
    from motorlab import __version__
    from motorlab.analysis.study import scan_study
    from motorlab.analysis.validity import DROPPED
    from motorlab.errors import MotorlabError
    from motorlab.recording import read_trial_bytes, trial_from_bytes
    from motorlab.tasks.tracking.validity import (
        TrackingValidity,
        protocol_validity,
        record_status,
    )

    scan = scan_study(study, follow_links=follow_links, default_task="tracking")
    rows, freq_rows, problems = [], [], list(scan.problems)
    digests, target, plants = {}, {}, {}
    empty = dict.fromkeys(MEASURES, float("nan"))
    rule_of_study = None  # the validity section of the study's protocol (its first trial's)
    for done, item in enumerate(scan.tasks, 1):
        stage = "read"
        try:
            data = read_trial_bytes(item.path)
            record = trial_from_bytes(data, item.path)
            stage = "measure"
            meta = record.metadata
            validity = protocol_validity(record.attachments.get("protocol.yaml"))
            rule_of_study = rule_of_study or validity
            status = record_status(record.samples, meta, record.events, validity=validity)
            excluded = validity.rule().excludes(status.status)
            summary, per_freq = (empty, []) if excluded else trial_measures(record.samples, meta)
        except (MotorlabError, OSError, KeyError, TypeError, ValueError) as exc:
            problem = str(exc).splitlines()[0] or repr(exc)
            problems.append({"file": item.file, "problem": problem,
                             "stage": stage, "participant": item.participant,
                             "seating": item.seating, "run": item.run})  # fmt: skip
            rows.append({"participant": item.participant, "run": item.run, "phase": "",
                         **empty, "status": DROPPED, "excluded": True, "reason": problem})  # fmt: skip
            continue
        digests[item.file] = hashlib.sha256(data).hexdigest()  # the bytes measured
        key = {"participant": item.participant, "run": item.run, "phase": meta["phase"]}
        rows.append({**key, "index_in_phase": meta["index_in_phase"],
                     "plant": meta["plant"]["kind"], **summary, "status": status.status,
                     "excluded": excluded, "reason": status.reason})  # fmt: skip
        if excluded:
            continue
        freq_rows += [{**key, **r} for r in per_freq]
        coeffs = [a * np.exp(1j * (p - np.pi / 2))
                  for axis in ("x", "y")
                  for a, p in zip(meta[f"{axis}_amplitudes_m"], meta[f"{axis}_phases_rad"],
                                  strict=True)]  # fmt: skip
        target[(item.participant, item.run)] = np.asarray(coeffs)
        plants[(item.participant, meta["phase"])] = meta["plant"]
        if progress is not None:
            progress("trials", done, len(scan.tasks))
    trials = pd.DataFrame(rows, columns=list(TRIAL_COLUMNS))
    trials = trials.sort_values(["participant", "run"], ignore_index=True)
    trials["excluded"] = trials["excluded"].astype(bool)
    frequencies = pd.DataFrame(freq_rows, columns=[*KEYS, *FREQUENCY_COLUMNS])
    used = trials[~trials["excluded"]]
    if len(used):
        blocks, block_freq = block_tables(used, frequencies, target, plants, options)
        group = group_tests(used)
    else:
        blocks, block_freq, group = pd.DataFrame(), pd.DataFrame(), pd.DataFrame()
    record = {
        "software_version": __version__,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "study": str(study),
        "options": asdict(options),
        "protocol": {"name": scan.protocol_name, "sha256": scan.protocol_sha256},
        "counts": {
            "trials": len(trials),
            "excluded": int(trials["excluded"].sum()),
            "participants": int(trials["participant"].nunique()),
            "problems": len(problems),
        },
        "files": digests,
        "validity": (rule_of_study or TrackingValidity()).model_dump(mode="json"),
    }
    return TrackingResults(trials, frequencies, blocks, block_freq, group,
                           pd.DataFrame(problems, columns=PROBLEM_COLUMNS), record)  # fmt: skip


def write_tracking_results(results: TrackingResults, out: Path, *, force: bool = False):
    """The results folder: trials, frequencies, blocks, block_frequencies, group and problems
    tables, and analysis.json."""
    from motorlab.analysis.results import write_results_folder

    tables = {"trials": results.trials, "frequencies": results.frequencies,
              "blocks": results.blocks, "block_frequencies": results.block_frequencies,
              "group": results.group, "problems": results.problems}  # fmt: skip
    return write_results_folder(out, tables, results.record, task="tracking", force=force)
