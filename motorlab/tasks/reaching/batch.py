"""The batch analysis of a reaching study: read the trial files, build the tables, write them.

``motorlab analyze STUDY --out OUT`` on a study whose manifests name the reaching task comes
here (the command resolves the task the study's manifests name); the tables are built by the
pure functions of :mod:`motorlab.tasks.reaching.study`.  The study is listed by the one study
scanner (:func:`motorlab.analysis.study.scan_study`: trial files reached through a symbolic
link leaving the study are not read unless ``follow_links``).  One participant is the unit of
parallel work (read every trial, fit the participant's curve); the group fit and the
statistics follow in this process.  Nothing here raises on bad data: an unreadable, damaged
or changed trial file is a row of ``problems.csv`` and the rest is analysed.  The results
folder is written by the one writer of every task
(:func:`motorlab.analysis.results.write_results_folder`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from numbers import Integral
from pathlib import Path
from typing import Any

from motorlab.errors import AnalysisError
from motorlab.protocol.validity import dropped_events
from motorlab.tasks.reaching.statespace_tables import STATESPACE_TABLES, EMSettings

__all__ = [
    "REACH_MANIFEST_FORMAT",
    "ReachingOptions",
    "ReachingStudyResults",
    "analyze_reaching_study",
    "write_reaching_results",
]

#: The ``format`` of a reaching session's manifest (written by the reaching simulation/session).
REACH_MANIFEST_FORMAT = "motorlab-reach-session/1"
TABLES = (
    "trials", "fits", "curves", "blocks", "recovery", "anova", "pairwise", "problems",
    *STATESPACE_TABLES,
)  # fmt: skip

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class ReachingOptions:
    """Options of :func:`analyze_reaching_study` (written to ``analysis.json``'s settings).

    ``bootstrap``: parametric resamples per fit (200; 1 to 10,000, the bound of every task's
    analysis, :data:`motorlab.analysis.batch.MAX_BOOTSTRAP`); ``block_trials``: trials per
    block of ``blocks.csv`` (None: the number of target directions); ``seed`` of the
    bootstraps (an integer ``0 <= seed < 2**63``, as a protocol's seed);
    ``onset_speed_m_s``: speed threshold of movement onset and end (0.02); ``gain``: the
    state-space fits' output gain, ``"fit"`` (estimated with the direction errors of the
    trials with an error, where the adaptation is measured on channel trials) or ``"fixed"``
    (None means the same: fixed at 1, the adaptation alone;
    :func:`~motorlab.tasks.reaching.study.participant_fits`); ``cv_blocks`` and ``lrt_boot``:
    the model comparison's cross-validation blocks and EM's likelihood-ratio data sets (0:
    not run; :mod:`~motorlab.tasks.reaching.statespace_tables`); ``diagnose``: simulated
    refits per fit of ``pinned.csv`` (0: the design rule alone;
    :mod:`~motorlab.tasks.reaching.statespace_pinned`).
    """

    bootstrap: int = 200
    block_trials: int | None = None
    seed: int = 0
    onset_speed_m_s: float = 0.02
    gain: str | None = "fit"
    cv_blocks: int = 0
    lrt_boot: int = 0
    diagnose: int = 0

    def __post_init__(self) -> None:
        from motorlab.analysis.batch import MAX_BOOTSTRAP
        from motorlab.protocol.schedule import check_seed
        from motorlab.tasks.reaching.statespace_tables import check_statespace_options

        check_statespace_options(self.cv_blocks, self.lrt_boot, self.diagnose)
        b = self.bootstrap
        if isinstance(b, bool) or not isinstance(b, Integral) or not 1 <= b <= MAX_BOOTSTRAP:
            raise AnalysisError(
                f"bootstrap: expected 1 to {MAX_BOOTSTRAP} resamples, found {b!r:.40}"
            )
        object.__setattr__(self, "seed", check_seed(self.seed, error=AnalysisError))
        if self.block_trials is not None and int(self.block_trials) < 1:
            raise AnalysisError(
                f"block_trials: expected a positive number of trials, found {self.block_trials}"
            )
        if not self.onset_speed_m_s > 0:
            raise AnalysisError(
                f"onset_speed_m_s: expected a positive speed, found {self.onset_speed_m_s}"
            )
        if self.gain not in (None, "fit", "fixed"):
            raise AnalysisError(f"gain: expected fit or fixed, found {self.gain!r}")
        if self.gain == "fixed":
            object.__setattr__(self, "gain", None)


@dataclass
class ReachingStudyResults:
    """What :func:`analyze_reaching_study` computed: the tables (DataFrames, :data:`TABLES`)
    and the record written to ``analysis.json``.  (The report's view of a results folder
    read back is :class:`motorlab.tasks.reaching.report.ReachingResults`.)"""

    trials: Any
    fits: Any
    curves: Any
    blocks: Any
    recovery: Any
    anova: Any
    pairwise: Any
    problems: Any
    record: dict
    fits_em: Any = None
    states_em: Any = None
    model_selection: Any = None
    pinned: Any = None

    def summary(self) -> str:
        """One line saying what was analysed (``motorlab analyze`` prints it)."""
        counts = self.record.get("counts", {})
        dropped = counts.get("trials_dropped", 0)
        attempts = f" (and {dropped} dropped attempt{'s' * (dropped != 1)})" if dropped else ""
        return (
            f"analysed {counts.get('trials_analysed', len(self.trials))} reaching trials"
            f"{attempts} of "
            f"{len(self.record['participants'])} participants; {len(self.fits)} fits, "
            f"{len(self.anova)} omnibus tests"
        )


@dataclass(frozen=True)
class _Job:
    participant: str
    session_dir: str
    root: str
    entries: tuple  # manifest trial entries (dicts) of the files the scan passed
    onset_speed_m_s: float
    n_boot: int
    seed: int
    gain: str | None
    validity: Any = None  # (ReachChecks, ValidityRule) of the study's protocol
    dropped: tuple = ()  # the session's trial_dropped events
    em: EMSettings = field(default_factory=EMSettings)  # the state-noise fits' settings


def _participant(job: _Job) -> dict:
    """Read, measure and fit one participant (the unit of parallel work; never raises)."""
    import pandas as pd

    from motorlab.recording import read_trial_bytes, trial_from_bytes
    from motorlab.tasks.reaching.layout import LAYOUT
    from motorlab.tasks.reaching.statespace_tables import participant_statespace
    from motorlab.tasks.reaching.study import (
        dropped_rows,
        participant_fits,
        trial_row,
        trials_table,
        with_status,
    )
    from motorlab.tasks.reaching.validity import reach_status

    checks, rule = job.validity
    rows, problems, sums = [], [], {}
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
        sums[rel] = sha
        expected = entry.get("sha256")
        if expected and sha != expected:
            problems.append({"file": rel, "problem": f"SHA-256 {sha[:12]} differs from the "
                             f"manifest's {str(expected)[:12]} (the file was changed after "
                             "recording)"})  # fmt: skip
            continue
        try:
            record = trial_from_bytes(data, path)  # the bytes checksummed, not a second read
            if record.layout != LAYOUT:
                raise AnalysisError(f"a {record.schema_name} trial in a reaching session")
            row = trial_row(record.samples, record.metadata, onset_speed_m_s=job.onset_speed_m_s)
            status = reach_status(record.samples, record.metadata, record.events, checks)
        except Exception as exc:  # one file must never end the batch
            text = str(exc)
            text = text[len(str(path)) + 2 :] if text.startswith(str(path)) else text
            problems.append({"file": rel, "problem": f"cannot be analysed ({text})"})
            continue
        row["file"] = rel
        rows.append(with_status(row, status, rule))
    recorded = bool(rows)
    rows += dropped_rows(job.participant, job.dropped, job.entries, rule)
    trials = trials_table(rows)
    fits, curve, fit_problems = [], pd.DataFrame(), []
    if recorded:
        fits, curve, fit_problems = participant_fits(
            trials, runs=list(job.entries), n_boot=job.n_boot, seed=job.seed, gain=job.gain
        )
    em = participant_statespace(curve, job.em)
    problems += [{"file": "", "problem": p} for p in fit_problems]
    return {"trials": trials, "fits": fits, "curve": curve, "problems": problems, "sums": sums,
            "em": em}  # fmt: skip


def study_validity(scan, problems: list[dict] | None = None):
    """The (:class:`~motorlab.tasks.reaching.validity.ReachChecks`, ``ValidityRule``) of the
    study's protocol, from the protocol attached to its first trial file that carries one (the
    scan checked that every manifest names the same protocol version).

    Without one in any file, the defaults, and a row of ``problems`` says so (a study whose
    files carry no protocol must not be judged by defaults unseen); a protocol attached but
    unreadable is a row too, and the next file's is tried.
    """
    from motorlab.errors import MotorlabError
    from motorlab.recording import read_trial
    from motorlab.tasks import loads_protocol
    from motorlab.tasks.reaching.validity import ReachChecks, ReachingValidity

    problems = [] if problems is None else problems
    for task in scan.tasks:
        rel = _relative(task.path, scan.root)
        try:
            text = read_trial(task.path).attachments.get("protocol.yaml")
        except (MotorlabError, OSError, ValueError):
            continue  # the file's own problem row comes from its worker
        if not text:
            continue
        try:
            protocol = loads_protocol(text, filename=f"{rel}:protocol.yaml", task="reaching")
        except (MotorlabError, ValueError) as exc:
            line = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            problems.append({"file": rel, "problem": f"its protocol.yaml cannot be read ({line})"})
            continue
        return ReachChecks.of(protocol), protocol.validity.rule()
    problems.append({"file": "", "problem": NO_PROTOCOL})
    return ReachChecks(), ReachingValidity().rule()


#: The problem row of a study none of whose trial files carries its protocol.
NO_PROTOCOL = (
    "no trial file carries the protocol (protocol.yaml): the trials' validity is judged by the "
    "default checks and exclusion rule, not the protocol's"
)


def _relative(path, root) -> str:
    try:
        return Path(path).relative_to(root).as_posix()
    except ValueError:
        return str(path)


def _jobs(scan, options: ReachingOptions, problems: list[dict]) -> list[_Job]:
    """One job per session: the manifest entries of the trial files the scan passed on (a
    file no manifest lists gets an entry of its name and run, and is read from its own
    metadata, unchecked, as the scan's problem row says)."""
    by_session: dict[tuple[str, str], list] = {}
    for t in scan.tasks:
        by_session.setdefault((t.participant, t.seating), []).append(t)
    jobs = []
    validity = study_validity(scan, problems)
    for info in scan.sessions:
        listed = {
            e["file"]: e
            for e in (info.manifest or {}).get("trials") or []
            if isinstance(e, dict) and isinstance(e.get("file"), str)
        }
        tasks = by_session.get((info.participant, info.seating), [])
        if not tasks:
            continue
        entries = tuple(
            listed.get(Path(t.path).name) or {"file": Path(t.path).name, "run": t.run}
            for t in tasks
        )
        events = (info.manifest or {}).get("events") or []
        dropped = tuple(dropped_events(events))
        jobs.append(_Job(info.participant, info.path, str(scan.root), entries,
                         float(options.onset_speed_m_s), int(options.bootstrap),
                         int(options.seed), options.gain, validity, dropped,
                         em=EMSettings.of(options)))  # fmt: skip
    return jobs


#: What :func:`_participant` imports on its first call (scipy's optimiser and statistics, the
#: reach measures and the state-space fits: about half a second of CPU), imported before the
#: pool starts (:func:`~motorlab.analysis.executors.preload`).
_WORKER_MODULES = (
    "scipy.optimize",
    "scipy.stats",
    "motorlab.analysis.statespace",
    "motorlab.analysis.statespace_checks",
    "motorlab.analysis.stats",
    "motorlab.analysis.tables",
    "motorlab.tasks.reaching.measures",
    "motorlab.tasks.reaching.schedule",
    "motorlab.tasks.reaching.statespace_pinned",
    "motorlab.tasks.reaching.trial",
    "motorlab.session.safety",
)


def analyze_reaching_study(
    study: str | Path,
    *,
    options: ReachingOptions | None = None,
    jobs: int | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    progress: Progress | None = None,
    follow_links: bool = False,
) -> ReachingStudyResults:
    """Analyse every trial of a reaching study folder.

    Parameters
    ----------
    study : path-like
        A study ``motorlab simulate`` (or a reaching session) wrote: ``sub-<id>/ses-reach``
        folders with a ``motorlab-reach-session/1`` manifest naming the reaching task.
    options : ReachingOptions, optional
    jobs : int, optional
        Worker processes across participants (default one per core; 1: this process; at most
        :data:`~motorlab.analysis.executors.MAX_JOBS_PER_CORE` per core).  Never more are
        started than the study has participants' sessions (the units of work).
    executor, scheduler : str, optional
        Where the participants run (:func:`~motorlab.analysis.executors.open_executor`: a
        local process pool, or dask).
    progress : callable, optional
        ``progress(stage, done, total)``, stage ``"participants"``.
    follow_links : bool
        Read trial files and manifests reached through symbolic links that leave the study
        folder (:func:`~motorlab.analysis.study.scan_study`); by default they are problems.

    Returns
    -------
    ReachingStudyResults
        The same tables for any ``jobs`` and executor.

    Raises
    ------
    AnalysisError
        Not a study, a study of another task, mixed tasks, no trials, manifests of more than
        one protocol version.
    """
    import pandas as pd

    from motorlab import __version__
    from motorlab.analysis._compiled import warm
    from motorlab.analysis.executors import check_jobs, open_executor, preload
    from motorlab.analysis.study import scan_study
    from motorlab.tasks.reaching import TASK
    from motorlab.tasks.reaching.statespace_tables import study_statespace
    from motorlab.tasks.reaching.study import (
        CURVES_COLUMNS,
        FITS_COLUMNS,
        TRIALS_COLUMNS,
        blocks_table,
        group_fits,
        phase_statistics,
        recovery_table,
    )
    from motorlab.tasks.registry import task_named

    options = options or ReachingOptions()
    check_jobs(jobs)
    root = Path(study)
    scan = scan_study(root, follow_links=follow_links)
    if task_named(scan.task, what=f"{root}: the study's manifests") is not TASK:
        raise AnalysisError(
            f"{root}: not a reaching study (its manifests name task {scan.task or 'none'})"
        )
    problems: list[dict] = list(scan.problems)
    scanned = {p["file"] for p in problems}
    jobs_list = _jobs(scan, options, problems)
    if not jobs_list:
        raise AnalysisError(f"{root}: no reaching session could be read")
    # The state-space loops compiled (or loaded) and the workers' modules imported here, once:
    # forked workers inherit them.
    warm()
    preload(_WORKER_MODULES)
    with open_executor(executor, jobs=jobs, work_items=len(jobs_list), scheduler=scheduler) as pool:
        # One participant per task: four a task (the default) sent 20 participants to two
        # workers as 12 and 8, and the analysis waited on the first for four participants.
        outs = pool.map(
            _participant,
            jobs_list,
            progress=None if progress is None else lambda d, n: progress("participants", d, n),
            chunk_size=1,
        )
        n_workers, executor_name = pool.workers, pool.name
        curves = [o["curve"] for o in outs if len(o["curve"])]
        curves = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame()
        group = None
        if len(curves) and curves["participant"].nunique() >= 2:
            # The group's two models fitted at once, one a worker (with its bootstrap, the
            # longest stretch of the analysis that only one core worked on).
            group = group_fits(
                curves, n_boot=options.bootstrap, seed=options.seed, gain=options.gain,
                mapper=lambda fn, items: pool.map(fn, items, chunk_size=1),
            )  # fmt: skip
    for o in outs:
        # a listed file that is not there is the scan's problem row already
        problems += [
            p for p in o["problems"]
            if not (p["problem"].startswith("missing:") and p["file"] in scanned)
        ]  # fmt: skip
    frames = [o["trials"] for o in outs if len(o["trials"])]
    trials = (
        pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=TRIALS_COLUMNS)
    )
    fit_rows = [r for o in outs for r in o["fits"]]
    if group is not None:
        rows, group_curve, p = group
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
    recovery = recovery_table(trials, curves, fits)
    anova, pairwise, p = phase_statistics(trials)
    problems += [{"file": "", "problem": x} for x in p]
    em_tables, p = study_statespace([o["em"] for o in outs], curves, EMSettings.of(options), fits)
    problems += [{"file": "", "problem": x} for x in p]
    problems_df = pd.DataFrame(problems, columns=["file", "problem"])
    files = dict(sorted((k, v) for o in outs for k, v in o["sums"].items()))
    participants = sorted({j.participant for j in jobs_list})
    record = {
        "software_version": __version__,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "study": str(study),
        "options": {
            **asdict(options),
            "gain": "fit" if options.gain == "fit" else "fixed",
            "jobs": jobs,
            "workers": n_workers,
            "executor": executor_name,
            "follow_links": follow_links,
        },
        "protocol": {"name": scan.protocol_name, "sha256": scan.protocol_sha256},
        "participants": participants,
        "settings": {
            "bootstrap": int(options.bootstrap),
            "block_trials": int(block_trials),
            "seed": int(options.seed),
            "onset_speed_m_s": float(options.onset_speed_m_s),
            "gain": "fit" if options.gain == "fit" else "fixed at 1",
        },
        "counts": {
            "participants": len(participants),
            "sessions": len(scan.sessions),
            "trials": len(scan.tasks),
            "trials_analysed": int((trials["file"].fillna("") != "").sum()),
            # attempts the sessions dropped (no file): rows of trials.csv of their own
            "trials_dropped": int((trials["file"].fillna("") == "").sum()),
            "fits": len(fits),
            "problems": len(problems_df),
        },
        # the SHA-256 of every trial file read, by path in the study (the report's provenance)
        "files": files,
        "problems": len(problems_df),
        # the protocol's rule of trial validity (the report's counts and warnings)
        "validity": {
            "exclude": sorted(jobs_list[0].validity[1].exclude),
            "warn_excluded_fraction": jobs_list[0].validity[1].warn_excluded_fraction,
        },
    }
    return ReachingStudyResults(
        trials, fits, curves, blocks, recovery, anova, pairwise, problems_df, record, **em_tables
    )


def write_reaching_results(
    results: ReachingStudyResults, out: str | Path, *, force: bool = False
) -> dict[str, Path]:
    """Write the tables as CSV and ``analysis.json`` into ``out``, through the one writer of
    every task (:func:`~motorlab.analysis.results.write_results_folder`).

    Raises
    ------
    DataExistsError
        ``out`` exists and is not empty, and ``force`` is False.
    AnalysisError
        ``out`` is a file, or cannot be written.
    """
    from motorlab.analysis.results import write_results_folder
    from motorlab.tasks.reaching import TASK

    tables = {name: getattr(results, name) for name in TABLES}
    return write_results_folder(out, tables, results.record, task=TASK.name, force=force)
