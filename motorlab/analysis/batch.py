"""The batch analysis of a study: orchestration and the units of parallel work.

Pipeline (``docs/analysis.md`` has the definitions and the output columns):

1. :func:`~motorlab.analysis.study.scan_study` lists sessions and trials from the manifests;
   the study's protocol gives one :class:`~motorlab.analysis.settings.SeatingSettings` per
   seating (catch time, L0 window, durations, learning criterion), recorded in analysis.json;
2. every trial is read and checked (SHA-256 against the manifest, the file's own CRCs, the
   protocol version) and, for a catch trial, its hand position decimated 500 -> 50 Hz and
   tracked with each estimator; the per-trial fit and the mechanical power after the catch
   are computed there too (:func:`analyze_trial`);
3. the repetitions of each participant x seating x catch system are averaged and fitted,
   with a bootstrap confidence interval over repetitions (:func:`fit_cell`, each cell with
   its own generator seeded from ``seed`` and the cell's labels).

Steps 2 and 3 of one participant x seating run in one worker (:func:`analyze_session`, the
unit of parallel work): its trials are tracked as rows of one array, and its cells, whose
repetitions are all among them, are fitted where the ridges already are.
4. the tables and the statistics (:mod:`motorlab.analysis.tables`), and the record of the run
   (:mod:`motorlab.analysis.results`).

Nothing here raises on bad data: a damaged, missing or inconsistent trial is excluded and
listed in ``problems``, as is every participant left out of a statistic. Results do not
depend on ``jobs`` or the executor: work is mapped in input order and every table is sorted.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from numbers import Integral
from pathlib import Path

from motorlab.analysis.results import AnalysisRecord, StudyResults, write_results
from motorlab.analysis.session_work import (
    SessionJob,
    TrialJob,
    analyze_session,
    analyze_trial,
    fit_cell,
)
from motorlab.analysis.settings import study_settings
from motorlab.analysis.study import StudyScan, TrialTask, scan_study
from motorlab.analysis.tables import (
    REFERENCES,
    REQUIRED_COLUMNS,
    fits_table,
    learning_tables,
    loop_quality,
    sort_problems,
    statistics,
    trial_table,
)
from motorlab.errors import AnalysisError, MotorlabError, did_you_mean

__all__ = [
    "REFERENCES",
    "REQUIRED_COLUMNS",
    "AnalysisOptions",
    "StudyResults",
    "analyze_session",
    "analyze_study",
    "analyze_trial",
    "fit_cell",
    "loop_quality",
    "write_results",
]

Progress = Callable[[str, int, int], None]

#: The most bootstrap resamples per fit (``--bootstrap``), the bound of every task's analysis
#: (the tracking task's too): each fit holds all its resamples at once, and past a few
#: thousand the interval's ends no longer move.
MAX_BOOTSTRAP = 10_000


@dataclass(frozen=True)
class AnalysisOptions:
    """Options of :func:`analyze_study` (written to ``analysis.json``).

    These are the analysis' own choices; everything that depends on the protocol comes from
    its :class:`~motorlab.analysis.settings.SeatingSettings`.

    Attributes
    ----------
    estimators : tuple of str
        Frequency trackers, from ``"spectrogram"`` and ``"hilbert"`` (both by default).
    reference : {"fd", "fn", "position_peak", "impedance_peak"}
        The catch system's frequency the steady-state error is measured against (fd).
    bootstrap : int
        Bootstrap resamples of the repetitions per fit (1000; 0 leaves the CI empty; at most
        :data:`MAX_BOOTSTRAP`, 10,000, as every task's analysis).
    seed : int
        Seed of the bootstrap (each cell gets its own generator from it and its labels); an
        integer ``0 <= seed < 2**63``, as a protocol's seed.
    ci : float
        Coverage of the bootstrap interval (0.95).
    jnd : float
        Just-noticeable difference as a fraction of the reference (0.04, the source's 4 %).
    target_hz : float
        Rate the hand position is decimated to before tracking (50 Hz).

    Raises
    ------
    AnalysisError
        A bad value; the message starts with the attribute's name.
    """

    estimators: tuple[str, ...] = ("spectrogram", "hilbert")
    reference: str = "fd"
    bootstrap: int = 1000
    seed: int = 0
    ci: float = 0.95
    jnd: float = 0.04
    target_hz: float = 50.0

    def __post_init__(self) -> None:
        from motorlab.analysis.frequency import METHODS
        from motorlab.protocol.schedule import check_seed

        ests = tuple(dict.fromkeys(str(e).strip() for e in self.estimators if str(e).strip()))
        if not ests:
            raise AnalysisError("estimators: expected at least one of spectrogram, hilbert")
        for e in ests:
            if e not in METHODS:
                raise AnalysisError(
                    f"estimators: expected spectrogram or hilbert, found {e!r}"
                    + did_you_mean(e, METHODS)
                )
        object.__setattr__(self, "estimators", ests)
        if self.reference not in REFERENCES:
            raise AnalysisError(
                f"reference: expected one of {', '.join(REFERENCES)}, found "
                f"{self.reference!r}" + did_you_mean(self.reference, REFERENCES)
            )
        b = self.bootstrap
        if isinstance(b, bool) or not isinstance(b, Integral) or not 0 <= b <= MAX_BOOTSTRAP:
            raise AnalysisError(
                f"bootstrap: expected 0 to {MAX_BOOTSTRAP} resamples, found {b!r:.40}"
            )
        object.__setattr__(self, "bootstrap", int(b))
        object.__setattr__(self, "seed", check_seed(self.seed, error=AnalysisError))
        if not 0 < self.ci < 1:
            raise AnalysisError(f"ci: expected a coverage between 0 and 1, found {self.ci}")
        if not 0 < self.jnd < 1:
            raise AnalysisError(f"jnd: expected a fraction between 0 and 1, found {self.jnd}")


# ----------------------------------------------------------------------------- the study


#: What :func:`analyze_session` needs (scipy.signal and the trackers: about a second of CPU),
#: imported before the pool starts (:func:`~.executors.preload`).
_WORKER_MODULES = (
    "scipy.fft",
    "scipy.signal",
    "motorlab.analysis._hilbert",
    "motorlab.analysis.adaptation",
    "motorlab.analysis.bootstrap",
    "motorlab.analysis.frequency",
    "motorlab.analysis.learning",
    "motorlab.analysis.metrics",
)


def _load_protocol(scan: StudyScan, tasks: Sequence[TrialTask]):
    """The protocol attached to the first readable trial file of the study's version."""
    from motorlab.protocol import loads_protocol
    from motorlab.recording import read_trial

    for task in tasks:
        try:
            record = read_trial(task.path)
        except MotorlabError:
            continue
        text = record.attachments.get("protocol.yaml")
        if text is None:
            continue
        sha = hashlib.sha256(text).hexdigest()
        if scan.protocol_sha256 is not None and sha != scan.protocol_sha256:
            continue
        try:
            return loads_protocol(text, filename=f"{task.file}:protocol.yaml")
        except MotorlabError:
            continue
    raise AnalysisError(
        f"{scan.root}: no readable trial file carries the study's protocol"
        + (f" (SHA-256 {scan.protocol_sha256[:12]})" if scan.protocol_sha256 else "")
        + "; nothing can be analysed"
    )


def analyze_study(
    study: str | Path,
    *,
    options: AnalysisOptions | None = None,
    jobs: int | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    cluster_kwargs: dict | None = None,
    progress: Progress | None = None,
    follow_links: bool = False,
) -> StudyResults:
    """Analyse every trial of a study folder.

    Parameters
    ----------
    study : path-like
        The study folder (``motorlab simulate`` or ``motorlab run`` output).
    options : AnalysisOptions, optional
        Estimators, reference, bootstrap size and seed (defaults: both estimators, fd, 1000
        resamples, seed 0).
    jobs : int, optional
        Worker processes (default: one per core; 1 runs everything in this process; at most
        :data:`~motorlab.analysis.executors.MAX_JOBS_PER_CORE` per core).  Never more are
        started than the study has sessions (participant x seating, the units of work).
    executor : {"local", "dask"}
        A local process pool, or dask.distributed (see
        :func:`~motorlab.analysis.executors.open_executor`).
    scheduler : str, optional
        Address of a running dask scheduler; a ``LocalCluster`` is started when None.
    cluster_kwargs : dict, optional
        Extra ``LocalCluster`` arguments (dask only).
    progress : callable, optional
        ``progress(stage, done, total)`` with stage ``"sessions"`` (participant x seating,
        each read, tracked and fitted in one worker) and ``"statistics"``.
    follow_links : bool
        Read files reached through symbolic links that leave the study folder (see
        :func:`~motorlab.analysis.study.scan_study`); by default they are problems.

    Returns
    -------
    StudyResults
        Identical (every table, every number) for any ``jobs`` and either executor.

    Raises
    ------
    AnalysisError
        Not a study, an empty study, mixed protocol versions, bad options (the message
        starts with the parameter's name). Bad data never raise: they end up in ``problems``.
    """
    from motorlab import __version__
    from motorlab.analysis.executors import EXECUTORS, check_jobs, open_executor, preload

    options = options or AnalysisOptions()
    if executor not in EXECUTORS:
        raise AnalysisError(
            f"executor: expected one of {', '.join(EXECUTORS)}, found {executor!r}"
            + did_you_mean(executor, EXECUTORS)
        )
    check_jobs(jobs)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    scan = scan_study(study, follow_links=follow_links)
    protocol = _load_protocol(scan, scan.tasks)
    settings = study_settings(protocol)
    study_sha = scan.protocol_sha256 or protocol.sha256
    timings["scan_s"] = time.perf_counter() - t_start
    problems: list[dict] = list(scan.problems)
    seen_problem_files = {p["file"] for p in problems if p["stage"] == "scan"}

    sessions: dict[tuple[str, str], list[TrialJob]] = {}
    for t in scan.tasks:
        job = TrialJob(t, options.estimators, options.target_hz, settings.get(t.seating),
                       study_sha, protocol.validity)  # fmt: skip
        sessions.setdefault((t.participant, t.seating), []).append(job)
    # The longest sessions first, so that the last ones to finish are short (the results are
    # put back in the study's order whatever the order of the work).
    session_jobs = sorted(
        (SessionJob(tuple(trials), options) for trials in sessions.values()),
        key=lambda job: -len(job.trials),
    )
    preload(_WORKER_MODULES)
    with open_executor(
        executor,
        jobs=jobs,
        work_items=len(session_jobs),
        scheduler=scheduler,
        cluster_kwargs=cluster_kwargs,
    ) as pool:
        t0 = time.perf_counter()
        # One session per task: a session is about a second of work, and 4 per task would
        # leave one worker idle for several seconds at the end of a study.
        done = pool.map(
            analyze_session,
            session_jobs,
            progress=None if progress is None else lambda d, n: progress("sessions", d, n),
            chunk_size=1,
        )
        timings["sessions_wall_s"] = time.perf_counter() - t0
        workers = pool.workers
        executor_name = pool.name
    by_index = {o.index: o for s in done for o in s.outcomes}
    outcomes = [by_index[t.index] for t in scan.tasks]
    timings["read_cpu_s"] = sum(o.read_s for o in outcomes)
    timings["track_cpu_s"] = sum(o.track_s for o in outcomes)
    timings["fit_trials_cpu_s"] = sum(o.fit_s for o in outcomes)
    for task, o in zip(scan.tasks, outcomes, strict=True):
        if not o.excluded:
            continue
        if o.reason.startswith("missing:") and task.file in seen_problem_files:
            continue
        problems.append(
            {
                "file": task.file,
                "problem": o.reason if o.problem else f"excluded ({o.status}): {o.reason}",
                "error_type": o.error_type,
                "stage": "read" if o.meta is None else "trial" if o.problem else "validity",
                "participant": task.participant,
                "seating": task.seating,
                "run": task.run,
            }
        )

    trials, _groups = trial_table(scan, outcomes, options.estimators)
    # The cells in the order _cells gives them for the whole study: by participant, seating
    # and system, then the estimators' order.
    order = {e: i for i, e in enumerate(options.estimators)}
    cells = sorted(
        (c for s in done for c in s.cells), key=lambda c: (c["key"][:3], order[c["key"][3]])
    )
    timings["fit_cells_cpu_s"] = sum(c["row"].pop("fit_s") for c in cells if c["row"])
    fits = fits_table(cells, options, protocol, problems)
    t0 = time.perf_counter()
    anova, pairwise = statistics(fits, options, protocol, problems, progress)
    timings["statistics_s"] = time.perf_counter() - t0
    learning, sessions = learning_tables(scan, outcomes, protocol, settings)
    problems_df = sort_problems(problems)
    timings["total_s"] = time.perf_counter() - t_start

    files = {task.file: o.sha256 for task, o in zip(scan.tasks, outcomes, strict=True) if o.sha256}
    digest = hashlib.sha256(
        "".join(f"{sha}  {name}\n" for name, sha in sorted(files.items())).encode()
    ).hexdigest()
    pairs = list(zip(scan.tasks, outcomes, strict=True))
    record = AnalysisRecord(
        software_version=__version__,
        created_utc=datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        study=str(study),
        options={
            **asdict(options),
            "estimators": list(options.estimators),
            "jobs": jobs,
            "workers": workers,
            "executor": executor_name,
        },
        protocol_name=protocol.name,
        protocol_sha256=study_sha,
        settings=settings,
        files_sha256=files,
        digest_sha256=digest,
        counts={
            "participants": len({s.participant for s in scan.sessions}),
            "sessions": len(scan.sessions),
            "trials": len(scan.tasks),
            "catch_trials": sum(t.kind == "catch" for t in scan.tasks),
            "catch_trials_analysed": sum(not o.excluded for t, o in pairs if t.kind == "catch"),
            "learning_trials": sum(t.kind == "learning" for t in scan.tasks),
            "washout_trials": sum(t.kind == "washout" for t in scan.tasks),
            "fits": len(fits),
            "problems": len(problems_df),
        },
        timings_s={k: round(v, 4) for k, v in timings.items()},
    )
    return StudyResults(trials, fits, anova, pairwise, learning, sessions, problems_df, record)
