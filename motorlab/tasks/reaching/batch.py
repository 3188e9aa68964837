"""The batch analysis of a reaching study: read the trial files, build the tables, write them.

``motorlab analyze STUDY --out OUT`` on a study whose manifests say
``motorlab-reach-session/1`` comes here (:func:`study_task` decides); the tables are built by
the pure functions of :mod:`motorlab.tasks.reaching.study`.  One participant is the unit
of parallel work (read every trial, fit the participant's curve); the group fit and the
statistics follow in this process.  Nothing here raises on bad data: an unreadable, damaged
or changed trial file is a row of ``problems.csv`` and the rest is analysed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from motorlab.analysis.results import _json_clean
from motorlab.errors import AnalysisError, DataExistsError

__all__ = [
    "REACH_MANIFEST_FORMAT",
    "ReachingOptions",
    "ReachingResults",
    "analyze_reaching_study",
    "study_task",
    "write_reaching_results",
]

#: The ``format`` of a reaching session's manifest (written by the reaching simulation/session).
REACH_MANIFEST_FORMAT = "motorlab-reach-session/1"
TABLES = ("trials", "fits", "curves", "blocks", "anova", "pairwise", "problems")

Progress = Callable[[str, int, int], None]


def study_task(study: str | Path) -> str | None:
    """``"reaching"`` when every readable session manifest says ``motorlab-reach-session/1``.

    ``"resonance"`` when none does; None when no manifest can be read (not a study, or one
    without manifests: the resonance analysis reports it as it always did).

    Raises
    ------
    AnalysisError
        Some sessions are reaching sessions and others are not (mixed tasks).
    """
    from motorlab.recording import StudyLayout, read_manifest

    root = Path(study)
    if not root.is_dir():
        return None
    kinds: dict[str, list[str]] = {}
    for ref in StudyLayout(root).find_sessions():
        try:
            manifest = read_manifest(ref.manifest_path)
        except Exception:  # unreadable manifests are the analysis' problems, not the dispatch's
            continue
        fmt = manifest.get("format") if isinstance(manifest, dict) else None
        task = "reaching" if fmt == REACH_MANIFEST_FORMAT else "resonance"
        kinds.setdefault(task, []).append(f"sub-{ref.participant}/ses-{ref.seating}")
    if len(kinds) > 1:
        raise AnalysisError(
            f"{root}: mixed tasks: reaching sessions ({', '.join(kinds['reaching'][:3])}) and "
            f"resonance sessions ({', '.join(kinds['resonance'][:3])}); analyse each separately"
        )
    return next(iter(kinds), None)


@dataclass(frozen=True)
class ReachingOptions:
    """Options of :func:`analyze_reaching_study` (written to ``analysis.json``'s settings).

    ``bootstrap``: parametric resamples per fit (200); ``block_trials``: trials per block of
    ``blocks.csv`` (None: the number of target directions); ``seed`` of the bootstraps;
    ``onset_speed_m_s``: speed threshold of movement onset and end (0.02); ``gain``: the
    state-space fits' output gain, ``"fit"`` (estimated with the direction errors of the
    trials with an error, where the adaptation is measured on channel trials) or None (fixed
    at 1, the adaptation alone; :func:`~motorlab.tasks.reaching.study.participant_fits`).
    """

    bootstrap: int = 200
    block_trials: int | None = None
    seed: int = 0
    onset_speed_m_s: float = 0.02
    gain: str | None = "fit"

    def __post_init__(self) -> None:
        if isinstance(self.bootstrap, bool) or int(self.bootstrap) < 1:
            raise AnalysisError(f"bootstrap: expected at least 1 resample, found {self.bootstrap}")
        if self.block_trials is not None and int(self.block_trials) < 1:
            raise AnalysisError(
                f"block_trials: expected a positive number of trials, found {self.block_trials}"
            )
        if not self.onset_speed_m_s > 0:
            raise AnalysisError(
                f"onset_speed_m_s: expected a positive speed, found {self.onset_speed_m_s}"
            )
        if self.gain not in (None, "fit"):
            raise AnalysisError(f"gain: expected None (fixed at 1) or 'fit', found {self.gain!r}")


@dataclass
class ReachingResults:
    """The tables (DataFrames, :data:`TABLES`) and the record of one reaching analysis."""

    trials: Any
    fits: Any
    curves: Any
    blocks: Any
    anova: Any
    pairwise: Any
    problems: Any
    record: dict


@dataclass(frozen=True)
class _Job:
    participant: str
    session_dir: str
    root: str
    entries: tuple  # manifest trial entries (dicts)
    onset_speed_m_s: float
    n_boot: int
    seed: int
    gain: str | None


def _participant(job: _Job) -> dict:
    """Read, measure and fit one participant (the unit of parallel work; never raises)."""
    import pandas as pd

    from motorlab.recording import read_trial, read_trial_bytes
    from motorlab.tasks.reaching.layout import LAYOUT
    from motorlab.tasks.reaching.study import participant_fits, trial_row, trials_table

    rows, problems = [], []
    for entry in job.entries:
        path = Path(job.session_dir) / str(entry.get("file"))
        rel = path.relative_to(job.root).as_posix()
        try:
            data = read_trial_bytes(path)
        except FileNotFoundError:
            problems.append({"file": rel, "problem": "missing: listed in session.json"})
            continue
        except OSError as exc:
            problems.append({"file": rel, "problem": f"cannot read ({exc.strerror or exc})"})
            continue
        sha = hashlib.sha256(data).hexdigest()
        expected = entry.get("sha256")
        if expected and sha != expected:
            problems.append({"file": rel, "problem": f"SHA-256 {sha[:12]} differs from the "
                             f"manifest's {str(expected)[:12]} (the file was changed after "
                             "recording)"})  # fmt: skip
            continue
        try:
            record = read_trial(path)
            if record.layout != LAYOUT:
                raise AnalysisError(f"a {record.schema_name} trial in a reaching session")
            row = trial_row(record.samples, record.metadata, onset_speed_m_s=job.onset_speed_m_s)
        except Exception as exc:  # one file must never end the batch
            text = str(exc)
            text = text[len(str(path)) + 2 :] if text.startswith(str(path)) else text
            problems.append({"file": rel, "problem": f"cannot be analysed ({text})"})
            continue
        row["file"] = rel
        rows.append(row)
    trials = trials_table(rows)
    fits, curve, fit_problems = [], pd.DataFrame(), []
    if len(trials):
        fits, curve, fit_problems = participant_fits(
            trials, runs=list(job.entries), n_boot=job.n_boot, seed=job.seed, gain=job.gain
        )
    problems += [{"file": "", "problem": p} for p in fit_problems]
    return {"trials": trials, "fits": fits, "curve": curve, "problems": problems}


def analyze_reaching_study(
    study: str | Path,
    *,
    options: ReachingOptions | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> ReachingResults:
    """Analyse every trial of a reaching study folder.

    Parameters
    ----------
    study : path-like
        A study ``motorlab simulate`` (or a reaching session) wrote: ``sub-<id>/ses-reach``
        folders with a ``motorlab-reach-session/1`` manifest.
    options : ReachingOptions, optional
    jobs : int, optional
        Worker processes across participants (default one per core; 1: this process).
    progress : callable, optional
        ``progress(stage, done, total)``, stage ``"participants"``.

    Returns
    -------
    ReachingResults
        The same tables for any ``jobs``.

    Raises
    ------
    AnalysisError
        Not a reaching study, no participants, manifests of more than one protocol version.
    """
    import pandas as pd

    from motorlab import __version__
    from motorlab.analysis.executors import open_executor
    from motorlab.recording import StudyLayout, read_manifest
    from motorlab.tasks.reaching.study import (
        TRIALS_COLUMNS,
        blocks_table,
        group_fits,
        phase_statistics,
    )

    options = options or ReachingOptions()
    root = Path(study)
    if study_task(root) != "reaching":
        raise AnalysisError(f"{root}: not a reaching study (no {REACH_MANIFEST_FORMAT} manifest)")
    problems: list[dict] = []
    jobs_list, protocols = [], {}
    for ref in StudyLayout(root).find_sessions():
        rel = ref.manifest_path.relative_to(root).as_posix()
        try:
            manifest = read_manifest(ref.manifest_path)
        except Exception as exc:
            problems.append({"file": rel, "problem": f"session manifest unreadable ({exc})"})
            continue
        proto = manifest.get("protocol") or {}
        protocols.setdefault(proto.get("sha256"), proto)
        entries = tuple(e for e in manifest.get("trials") or [] if isinstance(e, dict))
        jobs_list.append(_Job(ref.participant, str(ref.path), str(root), entries,
                              float(options.onset_speed_m_s), int(options.bootstrap),
                              int(options.seed), options.gain))  # fmt: skip
    if len(protocols) > 1:
        raise AnalysisError(
            f"{root}: the sessions were recorded under {len(protocols)} protocol versions; "
            "analyse each version separately"
        )
    if not jobs_list:
        raise AnalysisError(f"{root}: no reaching session could be read")
    with open_executor("local", jobs=min(jobs or 99, len(jobs_list)) if jobs else None) as pool:
        outs = pool.map(
            _participant,
            jobs_list,
            progress=None if progress is None else lambda d, n: progress("participants", d, n),
        )
    for o in outs:
        problems += o["problems"]
    frames = [o["trials"] for o in outs if len(o["trials"])]
    trials = (
        pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=TRIALS_COLUMNS)
    )
    fit_rows = [r for o in outs for r in o["fits"]]
    curves = [o["curve"] for o in outs if len(o["curve"])]
    curves = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame()
    from motorlab.tasks.reaching.study import CURVES_COLUMNS, FITS_COLUMNS

    if len(curves) and curves["participant"].nunique() >= 2:
        rows, group_curve, p = group_fits(
            curves, n_boot=options.bootstrap, seed=options.seed, gain=options.gain
        )
        fit_rows += rows
        curves = pd.concat([curves, group_curve], ignore_index=True)
        problems += [{"file": "", "problem": x} for x in p]
    else:
        problems.append({"file": "", "problem": "group fit not made: fewer than 2 participants"})
    if not len(curves):
        curves = pd.DataFrame(columns=CURVES_COLUMNS)
    fits = pd.DataFrame(fit_rows, columns=list(FITS_COLUMNS))
    block_trials = options.block_trials or max(1, trials["direction_deg"].nunique())
    blocks = blocks_table(trials, block_trials=int(block_trials))
    anova, pairwise, p = phase_statistics(trials)
    problems += [{"file": "", "problem": x} for x in p]
    problems_df = pd.DataFrame(problems, columns=["file", "problem"])
    proto = next(iter(protocols.values()))
    record = {
        "task": "reaching",
        "software_version": __version__,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "protocol": {"name": proto.get("name"), "sha256": proto.get("sha256")},
        "study": str(study),
        "participants": sorted({j.participant for j in jobs_list}),
        "settings": {
            "bootstrap": int(options.bootstrap),
            "block_trials": int(block_trials),
            "seed": int(options.seed),
            "onset_speed_m_s": float(options.onset_speed_m_s),
            "gain": "fit" if options.gain == "fit" else "fixed at 1",
        },
        "problems": len(problems_df),
    }
    return ReachingResults(trials, fits, curves, blocks, anova, pairwise, problems_df, record)


def write_reaching_results(
    results: ReachingResults, out: str | Path, *, overwrite: bool = False
) -> dict[str, Path]:
    """Write the tables as CSV and ``analysis.json`` (with each file's SHA-256) into ``out``.

    Raises
    ------
    DataExistsError
        ``out`` exists and is not empty, and ``overwrite`` is False.
    AnalysisError
        ``out`` is a file, or cannot be written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"out {out}: expected a folder, found a file")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise DataExistsError(f"out {out}: exists and is not empty; overwrite=True replaces it")
    written: dict[str, Path] = {}
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in TABLES:
            path = out / f"{name}.csv"
            getattr(results, name).to_csv(path, index=False, lineterminator="\n")
            written[name] = path
        record = dict(results.record)
        record["files"] = {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in written.values()
        }
        path = out / "analysis.json"
        path.write_text(json.dumps(_json_clean(record), indent=1) + "\n", encoding="utf-8")
        written["analysis"] = path
    except OSError as exc:
        raise AnalysisError(f"out {out}: cannot write results ({exc.strerror or exc})") from None
    return written
