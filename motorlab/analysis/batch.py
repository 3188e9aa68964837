"""The batch analysis of a study: trial files in, the tables a paper needs out.

Pipeline (``docs/analysis.md`` has the definitions and the output columns):

1. :func:`~motorlab.analysis.study.scan_study` lists sessions and trials from the manifests;
2. every trial is read and checked (SHA-256 against the manifest, the file's own CRCs, the
   protocol version) and, for a catch trial, its hand position decimated 500 -> 50 Hz and
   tracked with each estimator; the per-trial fit and the mechanical power after the catch
   are computed there too (:func:`analyze_trial`, run in parallel);
3. the repetitions of each participant x seating x catch system are averaged and fitted,
   with a bootstrap confidence interval over repetitions (:func:`fit_cell`, in parallel,
   each cell with its own generator seeded from ``seed`` and the cell's labels);
4. per seating, metric (tau, Linf, power) and estimator: the omnibus test (repeated-measures
   ANOVA when every participant has every level, else a mixed model) and Bonferroni-corrected
   pairwise t-tests;
5. learning and wash-out trials: excitation frequency, verdict, trials to criterion.

Nothing here raises on bad data: a damaged, missing or inconsistent trial is excluded and
listed in ``problems``, as is every participant left out of a statistic. Results do not
depend on ``jobs`` or the executor: work is mapped in input order and every table is sorted.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.analysis.study import StudyScan, TrialTask, scan_study
from motorlab.errors import AnalysisError, ProtocolError, did_you_mean

__all__ = [
    "ANOVA_COLUMNS",
    "FITS_COLUMNS",
    "LEARNING_COLUMNS",
    "METRICS",
    "PAIRWISE_COLUMNS",
    "PROBLEMS_COLUMNS",
    "REFERENCES",
    "SESSIONS_COLUMNS",
    "TRIALS_COLUMNS",
    "AnalysisOptions",
    "StudyResults",
    "analyze_study",
    "analyze_trial",
    "fit_cell",
    "write_results",
]

#: Reference frequencies the steady-state error can be measured against.
REFERENCES = ("fd", "fn", "position_peak", "impedance_peak")
#: Metrics the statistics are run on (fits.csv columns).
METRICS = ("tau_per_s", "linf_hz", "power_w")

#: The columns every results table starts with (the fixed contract; the report relies on
#: these only).  Extra columns follow them in the files.
REQUIRED_COLUMNS: dict[str, tuple[str, ...]] = {
    "trials": ("participant", "seating", "run", "kind", "system", "repetition", "estimator",
               "l0_hz", "linf_hz", "tau_per_s", "power_w", "excluded", "reason"),
    "fits": ("participant", "seating", "system", "estimator", "l0_hz", "linf_hz", "tau_per_s",
             "tau_ci_low", "tau_ci_high", "ss_error_hz", "within_jnd", "power_w",
             "n_repetitions"),
    "anova": ("seating", "metric", "estimator", "method", "F", "df1", "df2", "p_unc", "eps_gg",
              "p_gg", "np2", "ng2", "sphericity_p", "n_participants"),
    "pairwise": ("seating", "metric", "estimator", "a", "b", "t", "df", "p_unc", "p_bonf",
                 "hedges_g"),
    "learning": ("participant", "seating", "run", "kind", "block", "system", "frequency_hz",
                 "target_hz", "rel_error", "verdict", "within"),
    "problems": ("file", "problem"),
}  # fmt: skip
TRIALS_COLUMNS = (*REQUIRED_COLUMNS["trials"], "block", "position", "converged", "rmse_hz", "file")
FITS_COLUMNS = (
    *REQUIRED_COLUMNS["fits"],
    "reference",
    "reference_hz",
    "time_constant_s",
    "linf_ci_low",
    "linf_ci_high",
    "rmse_hz",
    "converged",
    "n_boot_fitted",
    "level",
)
ANOVA_COLUMNS = (
    *REQUIRED_COLUMNS["anova"],
    "sphericity_W",
    "sphericity_chi2",
    "chi2",
    "n_observations",
    "incomplete",
    "dropped",
)
PAIRWISE_COLUMNS = (*REQUIRED_COLUMNS["pairwise"], "n")
LEARNING_COLUMNS = (
    *REQUIRED_COLUMNS["learning"],
    "recorded_frequency_hz",
    "recorded_verdict",
    "trials_to_criterion",
    "excluded",
    "reason",
    "file",
)
SESSIONS_COLUMNS = (
    "participant",
    "seating",
    "day",
    "status",
    "learning_trials",
    "extensions",
    "criterion_outcome",
    "trials_to_criterion",
    "first_window_met",
    "learning_within",
    "catch_trials",
    "catch_trials_analysed",
    "period_median_s",
    "period_p99_s",
    "period_max_s",
    "overruns",
    "safety_events",
    "aborts",
)
PROBLEMS_COLUMNS = (
    *REQUIRED_COLUMNS["problems"],
    "stage",
    "participant",
    "seating",
    "run",
    "system",
    "estimator",
    "metric",
)

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class AnalysisOptions:
    """Options of :func:`analyze_study` (written to ``analysis.json``).

    Attributes
    ----------
    estimators : tuple of str
        Frequency trackers, from ``"spectrogram"`` and ``"hilbert"`` (both by default).
    reference : {"fd", "fn", "position_peak", "impedance_peak"}
        The catch system's frequency the steady-state error is measured against (fd).
    bootstrap : int
        Bootstrap resamples of the repetitions per fit (1000; 0 leaves the CI empty).
    seed : int
        Seed of the bootstrap (each cell gets its own generator from it and its labels).
    ci : float
        Coverage of the bootstrap interval (0.95).
    jnd : float
        Just-noticeable difference as a fraction of the reference (0.04).
    target_hz : float
        Rate the hand position is decimated to before tracking (50 Hz).
    l0_window_s : float
        L0 is the mean frequency over the last ``l0_window_s`` before the catch (2 s: 8-10 s).
    """

    estimators: tuple[str, ...] = ("spectrogram", "hilbert")
    reference: str = "fd"
    bootstrap: int = 1000
    seed: int = 0
    ci: float = 0.95
    jnd: float = 0.04
    target_hz: float = 50.0
    l0_window_s: float = 2.0

    def __post_init__(self) -> None:
        from motorlab.analysis.frequency import METHODS

        ests = tuple(dict.fromkeys(str(e).strip() for e in self.estimators if str(e).strip()))
        if not ests:
            raise AnalysisError("--estimator: expected at least one of spectrogram, hilbert")
        for e in ests:
            if e not in METHODS:
                raise AnalysisError(
                    f"--estimator: expected spectrogram or hilbert, found {e!r}"
                    + did_you_mean(e, METHODS)
                )
        object.__setattr__(self, "estimators", ests)
        if self.reference not in REFERENCES:
            raise AnalysisError(
                f"--reference: expected one of {', '.join(REFERENCES)}, found "
                f"{self.reference!r}" + did_you_mean(self.reference, REFERENCES)
            )
        if self.bootstrap < 0:
            raise AnalysisError(
                f"--bootstrap: expected 0 or more resamples, found {self.bootstrap}"
            )
        if not 0 < self.ci < 1:
            raise AnalysisError(f"ci: expected a coverage between 0 and 1, found {self.ci}")


# ----------------------------------------------------------------------------- per trial


@dataclass
class TrialOutcome:
    """What :func:`analyze_trial` returns for one trial (picklable, no arrays but ridges)."""

    index: int
    problem: str | None = None
    sha256: str | None = None
    meta: dict = field(default_factory=dict)
    power_w: float = math.nan
    ridges: dict = field(default_factory=dict)
    fits: dict = field(default_factory=dict)
    frequency_hz: float = math.nan
    quality: dict = field(default_factory=dict)
    read_s: float = 0.0
    track_s: float = 0.0
    fit_s: float = 0.0


@dataclass(frozen=True)
class TrialJob:
    task: TrialTask
    estimators: tuple[str, ...]
    target_hz: float
    l0_window_s: float
    protocol_sha256: str | None


def _short(exc: BaseException, path: str) -> str:
    text = str(exc)
    for prefix in (f"{path}: ", f"{Path(path)}: "):
        if text.startswith(prefix):
            return text[len(prefix) :]
    return text


def analyze_trial(job: TrialJob) -> TrialOutcome:
    """Read, check and measure one trial (the unit of parallel work).

    Catch trials: decimate x1 to ``target_hz``, track with each estimator, fit the adaptation
    to the single-trial ridge, and the mechanical power over the catch half. Learning and
    wash-out trials: :func:`~motorlab.analysis.learning.excitation_frequency`.

    Never raises: whatever goes wrong with one file, the reason it cannot be used is in
    ``problem``, ending with the error type in brackets (``[CorruptFileError]``).
    """
    try:
        return _analyze_trial(job)
    except Exception as exc:  # one trial must never end the batch
        problem = f"cannot be analysed ({_short(exc, job.task.path)}) [{type(exc).__name__}]"
        return TrialOutcome(job.task.index, problem=problem)


def _analyze_trial(job: TrialJob) -> TrialOutcome:
    from motorlab.errors import MotorlabError
    from motorlab.recording import read_trial, read_trial_bytes

    task = job.task
    out = TrialOutcome(task.index)
    started = time.perf_counter()
    try:
        data = read_trial_bytes(task.path)  # never opens a FIFO or a device, bounded in size
    except FileNotFoundError:
        out.problem = "missing: listed in session.json but not in the session folder"
        return out
    except OSError as exc:
        out.problem = f"cannot read ({_short(exc, task.path)}) [{type(exc).__name__}]"
        return out
    out.sha256 = hashlib.sha256(data).hexdigest()
    del data
    if task.expected_sha256 is not None and out.sha256 != task.expected_sha256:
        mismatch = (
            f"SHA-256 {out.sha256[:12]} differs from the manifest's {task.expected_sha256[:12]}"
        )
    else:
        mismatch = None
    try:
        record = read_trial(task.path)
    except MotorlabError as exc:
        reason = f"{_short(exc, task.path)} [{type(exc).__name__}]"
        out.problem = "; ".join(filter(None, [mismatch, reason]))
        out.read_s = time.perf_counter() - started
        return out
    out.read_s = time.perf_counter() - started
    if mismatch:
        out.problem = f"{mismatch} (the file was changed after recording)"
        return out
    meta = record.metadata
    out.quality = loop_quality(record.timing, record.events)
    out.meta = {
        "systems": tuple(s.get("name") for s in meta.get("systems") or ()),
        "level": meta.get("level"),
        "block": meta.get("block"),
        "position": meta.get("position"),
        "switch_time_s": meta.get("switch_time_s"),
        "duration_s": meta.get("duration_s"),
        "rate_hz": meta.get("rate_hz"),
        "protocol_sha256": meta.get("protocol_sha256"),
        "kind": meta.get("kind"),
        "aborted": any(e.get("type") == "abort" for e in record.events),
    }
    if job.protocol_sha256 and meta.get("protocol_sha256") != job.protocol_sha256:
        found = str(meta.get("protocol_sha256"))[:12]
        out.problem = (
            f"recorded under another protocol version (SHA-256 {found}, the study's "
            f"{job.protocol_sha256[:12]})"
        )
        return out
    if (meta.get("participant"), meta.get("seating"), meta.get("run"), meta.get("kind")) != (
        task.participant,
        task.seating,
        task.run,
        task.kind,
    ):
        out.problem = "the file's metadata does not match its name (moved or renamed?)"
        return out
    if out.meta["aborted"]:
        out.problem = "trial was aborted"
        return out
    try:
        rate = float(meta["rate_hz"])
        samples = record.samples
        if task.kind == "catch":
            _measure_catch(out, samples, rate, job)
        else:
            from motorlab.analysis.learning import excitation_frequency

            t0 = time.perf_counter()
            out.frequency_hz = excitation_frequency(samples["x1_m"], rate)
            out.track_s = time.perf_counter() - t0
            if not math.isfinite(out.frequency_hz):
                out.problem = "no movement could be tracked"
    except (MotorlabError, KeyError, TypeError, ValueError) as exc:
        out.problem = f"cannot be analysed ({exc})"
        out.ridges, out.fits = {}, {}
    return out


def loop_quality(timing: np.ndarray, events: list) -> dict:
    """Loop timing and safety figures of one trial (what a session's data quality is made of).

    Returns
    -------
    dict
        ``timed_ticks`` (ticks with a measured period; 0 for unpaced, simulated runs),
        ``period_median_s``, ``period_p99_s``, ``period_max_s`` (NaN without timing),
        ``overruns``, ``safety_events`` (safety, watchdog and link-loss events), ``aborts``.
    """
    kinds = [e.get("type") for e in events]
    period = np.asarray(timing["period_s"][1:], dtype=float) if len(timing) > 1 else np.empty(0)
    period = period[np.isfinite(period)]
    stats = (
        (float(np.median(period)), float(np.percentile(period, 99)), float(period.max()))
        if period.size
        else (math.nan, math.nan, math.nan)
    )
    return {
        "timed_ticks": int(period.size),
        "period_median_s": stats[0],
        "period_p99_s": stats[1],
        "period_max_s": stats[2],
        "overruns": int(np.count_nonzero(timing["overrun"])) if len(timing) else 0,
        "safety_events": sum(k in ("safety", "watchdog", "link_lost") for k in kinds),
        "aborts": kinds.count("abort"),
    }


def _session_quality(outcomes) -> dict:
    """A session's loop figures from its trials': the median of the trials' medians, the worst
    trial's p99 and maximum, and the sums of overruns and events."""
    q = [o.quality for o in outcomes if o.quality]
    timed = [x for x in q if x["timed_ticks"]]

    def worst(key):
        return max(x[key] for x in timed) if timed else math.nan

    return {
        "period_median_s": float(np.median([x["period_median_s"] for x in timed]))
        if timed
        else math.nan,
        "period_p99_s": worst("period_p99_s"),
        "period_max_s": worst("period_max_s"),
        "overruns": sum(x["overruns"] for x in q),
        "safety_events": sum(x["safety_events"] for x in q),
        "aborts": sum(x["aborts"] for x in q),
    }


def _measure_catch(out: TrialOutcome, samples: np.ndarray, rate: float, job: TrialJob) -> None:
    from motorlab.analysis.adaptation import fit_adaptation
    from motorlab.analysis.frequency import decimate, track_frequency
    from motorlab.analysis.metrics import mechanical_power

    switch = out.meta.get("switch_time_s")
    if switch is None:
        raise AnalysisError("a catch trial without a switch time")
    switch = float(switch)
    duration = float(out.meta.get("duration_s") or samples["t_s"][-1])
    t0 = time.perf_counter()
    # Fields of the packed sample array are unaligned strided views; filters want copies.
    x1 = np.ascontiguousarray(samples["x1_m"], dtype=float)
    if not np.all(np.isfinite(x1)):
        raise AnalysisError("hand position holds NaN/inf")
    x, rate_d = decimate(x1, rate, target_hz=job.target_hz)
    out.power_w = mechanical_power(
        np.ascontiguousarray(samples["force_n"], dtype=float),
        np.ascontiguousarray(samples["v1_m_s"], dtype=float),
        np.ascontiguousarray(samples["t_s"], dtype=float),
        window_s=(switch, duration),
    )
    for est in job.estimators:
        t, f = track_frequency(x, rate_d, method=est)
        out.ridges[est] = (t, f)
    t1 = time.perf_counter()
    out.track_s = t1 - t0
    usable = False
    for est, (t, f) in out.ridges.items():
        fit = fit_adaptation(t, f, t_catch_s=switch, l0_window_s=(switch - job.l0_window_s, switch))
        out.fits[est] = asdict(fit)
        usable |= bool(np.isfinite(f[t >= switch]).sum() >= 3)
    out.fit_s = time.perf_counter() - t1
    if not usable:
        out.problem = "no movement could be tracked after the catch"


# ----------------------------------------------------------------------------- per cell


@dataclass(frozen=True)
class CellJob:
    key: tuple[str, str, str, str]  # participant, seating, system, estimator
    ridges: tuple
    switch_time_s: float
    l0_window_s: float
    n_boot: int
    ci: float
    seed: int


def _cell_rng(seed: int, key: Sequence[str]) -> np.random.Generator:
    from motorlab.protocol import stable_hash

    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(stable_hash, key)]))


def fit_cell(job: CellJob) -> dict:
    """Average one cell's repetitions, fit it, and bootstrap the fit over repetitions.

    Returns a dict with ``l0_hz``, ``linf_hz``, ``tau_per_s``, ``time_constant_s``,
    ``rmse_hz``, ``converged``, ``tau_ci_low``, ``tau_ci_high``, ``linf_ci_low``,
    ``linf_ci_high``, ``n_boot_fitted``, ``fit_s``. The interval is the percentile interval of
    the resamples that could be fitted, NaN with fewer than two repetitions or when fewer than
    half of the resamples could be fitted (as :func:`~motorlab.analysis.bootstrap_fit_ci`).
    """
    from motorlab.analysis.adaptation import (
        average_repetitions,
        bootstrap_fits,
        fit_adaptation,
        stack_repetitions,
    )

    started = time.perf_counter()
    switch = job.switch_time_s
    window = (switch - job.l0_window_s, switch)
    ridges = list(job.ridges)
    t, mean = average_repetitions(ridges)
    _, stack = stack_repetitions(ridges, grid_s=t)
    fit = fit_adaptation(t, mean, t_catch_s=switch, l0_window_s=window)
    row = {k: v for k, v in asdict(fit).items() if k != "n_points"}
    row.update(
        tau_ci_low=math.nan,
        tau_ci_high=math.nan,
        linf_ci_low=math.nan,
        linf_ci_high=math.nan,
        n_boot_fitted=0,
    )
    if job.n_boot > 0 and stack.shape[0] >= 2 and math.isfinite(fit.tau_per_s):
        boots = bootstrap_fits(
            t,
            stack,
            rng=_cell_rng(job.seed, job.key),
            n_boot=job.n_boot,
            t_catch_s=switch,
            l0_window_s=window,
        )
        alpha = (1.0 - job.ci) / 2.0
        tau = boots["tau_per_s"].to_numpy()
        row["n_boot_fitted"] = int(np.isfinite(tau).sum())
        for name, col in (("tau", "tau_per_s"), ("linf", "linf_hz")):
            vals = boots[col].to_numpy()
            vals = vals[np.isfinite(vals)]
            if vals.size >= max(1, job.n_boot / 2):
                lo, hi = np.quantile(vals, [alpha, 1.0 - alpha])
                row[f"{name}_ci_low"], row[f"{name}_ci_high"] = float(lo), float(hi)
    row["fit_s"] = time.perf_counter() - started
    return row


# ----------------------------------------------------------------------------- the study


@dataclass
class StudyResults:
    """Everything :func:`analyze_study` computed; :func:`write_results` writes it.

    Attributes
    ----------
    trials, fits, anova, pairwise, learning, sessions, problems : pandas.DataFrame
        The tables, with the columns ``*_COLUMNS`` of this module (see ``docs/analysis.md``).
    info : dict
        Options, software version, input checksums, counts and timings (``analysis.json``).
    """

    trials: Any
    fits: Any
    anova: Any
    pairwise: Any
    learning: Any
    sessions: Any
    problems: Any
    info: dict

    TABLES = ("trials", "fits", "anova", "pairwise", "learning", "sessions", "problems")


def _load_protocol(scan: StudyScan, tasks: Sequence[TrialTask]):
    """The protocol attached to the first readable trial file of the study's version."""
    from motorlab.errors import MotorlabError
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


def _reference_hz(system, reference: str) -> float | None:
    value = {
        "fd": system.fd_hz,
        "fn": system.fn_hz,
        "position_peak": system.position_peak_hz,
        "impedance_peak": system.impedance_peak_hz,
    }[reference]
    return None if value is None else float(value)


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
        Worker processes (default: one per core; 1 runs everything in this process).
    executor : {"local", "dask"}
        A local process pool, or dask.distributed (see
        :func:`~motorlab.analysis.executors.open_executor`).
    scheduler : str, optional
        Address of a running dask scheduler; a ``LocalCluster`` is started when None.
    cluster_kwargs : dict, optional
        Extra ``LocalCluster`` arguments (dask only).
    progress : callable, optional
        ``progress(stage, done, total)`` with stage ``"trials"``, ``"fits"``,
        ``"statistics"``.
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
        Not a study, an empty study, mixed protocol versions, bad options. Bad data never
        raise: they end up in ``problems``.
    """
    import pandas as pd

    from motorlab import __version__
    from motorlab.analysis.executors import EXECUTORS, open_executor

    options = options or AnalysisOptions()
    if executor not in EXECUTORS:
        raise AnalysisError(
            f"--executor: expected one of {', '.join(EXECUTORS)}, found {executor!r}"
            + did_you_mean(executor, EXECUTORS)
        )
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    scan = scan_study(study, follow_links=follow_links)
    protocol = _load_protocol(scan, scan.tasks)
    study_sha = scan.protocol_sha256 or protocol.sha256
    timings["scan_s"] = time.perf_counter() - t_start
    problems: list[dict] = list(scan.problems)
    seen_problem_files = {p["file"] for p in problems if p["stage"] == "scan"}

    jobs_list = [
        TrialJob(t, options.estimators, options.target_hz, options.l0_window_s, study_sha)
        for t in scan.tasks
    ]
    with open_executor(
        executor, jobs=jobs, scheduler=scheduler, cluster_kwargs=cluster_kwargs
    ) as pool:
        t0 = time.perf_counter()
        outcomes = pool.map(
            analyze_trial,
            jobs_list,
            progress=None if progress is None else lambda d, n: progress("trials", d, n),
        )
        timings["trials_wall_s"] = time.perf_counter() - t0
        timings["read_cpu_s"] = sum(o.read_s for o in outcomes)
        timings["track_cpu_s"] = sum(o.track_s for o in outcomes)
        timings["fit_trials_cpu_s"] = sum(o.fit_s for o in outcomes)
        for task, o in zip(scan.tasks, outcomes, strict=True):
            if o.problem is None:
                continue
            if o.problem.startswith("missing:") and task.file in seen_problem_files:
                continue
            problems.append(
                {
                    "file": task.file,
                    "problem": o.problem,
                    "stage": "read" if not o.meta else "trial",
                    "participant": task.participant,
                    "seating": task.seating,
                    "run": task.run,
                }
            )

        trials, cells = _trial_table(scan, outcomes, options, protocol)
        cell_jobs = [c["job"] for c in cells if c["job"] is not None]
        t0 = time.perf_counter()
        cell_rows = pool.map(
            fit_cell,
            cell_jobs,
            progress=None if progress is None else lambda d, n: progress("fits", d, n),
        )
        timings["fits_wall_s"] = time.perf_counter() - t0
        timings["fit_cells_cpu_s"] = sum(r.pop("fit_s") for r in cell_rows)
        workers = pool.workers
        executor_name = pool.name
    fits = _fits_table(cells, cell_rows, options, protocol, problems)
    t0 = time.perf_counter()
    anova, pairwise = _statistics(fits, options, protocol, problems, progress)
    timings["statistics_s"] = time.perf_counter() - t0
    learning, sessions = _learning_tables(scan, outcomes, protocol)
    problems_df = pd.DataFrame(problems, columns=list(PROBLEMS_COLUMNS))
    problems_df = problems_df.sort_values(
        ["stage", "file", "participant", "seating", "system", "metric", "estimator", "problem"],
        key=lambda s: s.astype(str),
        kind="mergesort",
    ).reset_index(drop=True)
    timings["total_s"] = time.perf_counter() - t_start

    files = {task.file: o.sha256 for task, o in zip(scan.tasks, outcomes, strict=True) if o.sha256}
    digest = hashlib.sha256(
        "".join(f"{sha}  {name}\n" for name, sha in sorted(files.items())).encode()
    ).hexdigest()
    n_catch = sum(t.kind == "catch" for t in scan.tasks)
    info = {
        "format": "motorlab-analysis/1",
        "software_version": __version__,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "study": str(study),
        "options": {
            **asdict(options),
            "estimators": list(options.estimators),
            "jobs": jobs,
            "workers": workers,
            "executor": executor_name,
        },
        "protocol": {"name": protocol.name, "sha256": study_sha},
        "inputs": {"files_sha256": dict(sorted(files.items())), "digest_sha256": digest},
        "counts": {
            "participants": len({s.participant for s in scan.sessions}),
            "sessions": len(scan.sessions),
            "trials": len(scan.tasks),
            "catch_trials": n_catch,
            "catch_trials_analysed": int(
                sum(
                    o.problem is None
                    for t, o in zip(scan.tasks, outcomes, strict=True)
                    if t.kind == "catch"
                )
            ),
            "learning_trials": sum(t.kind == "learning" for t in scan.tasks),
            "washout_trials": sum(t.kind == "washout" for t in scan.tasks),
            "fits": len(fits),
            "problems": len(problems_df),
        },
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
    }
    return StudyResults(trials, fits, anova, pairwise, learning, sessions, problems_df, info)


def _trial_table(scan: StudyScan, outcomes, options: AnalysisOptions, protocol):
    """trials.csv rows and the cells (participant x seating x system x estimator) to fit."""
    import pandas as pd

    rows = []
    groups: dict[tuple[str, str, str], list[tuple[TrialTask, TrialOutcome]]] = {}
    for task, o in zip(scan.tasks, outcomes, strict=True):
        if task.kind != "catch":
            continue
        system = o.meta.get("level") or (task.systems[-1] if task.systems else None)
        members = groups.setdefault((task.participant, task.seating, str(system)), [])
        members.append((task, o))
        # The repetition is the catch block; without one, the order of the system's trials.
        block = o.meta.get("block", task.block)
        block = len(members) if block is None else block
        position = o.meta.get("position", task.position)
        for est in options.estimators:
            fit = o.fits.get(est, {}) if o.problem is None else {}
            rows.append(
                {
                    "participant": task.participant,
                    "seating": task.seating,
                    "run": task.run,
                    "kind": task.kind,
                    "system": system,
                    "repetition": block,
                    "estimator": est,
                    "l0_hz": fit.get("l0_hz", math.nan),
                    "linf_hz": fit.get("linf_hz", math.nan),
                    "tau_per_s": fit.get("tau_per_s", math.nan),
                    "power_w": o.power_w if o.problem is None else math.nan,
                    "excluded": o.problem is not None,
                    "reason": o.problem or "",
                    "block": block,
                    "position": position,
                    "converged": bool(fit.get("converged", False)),
                    "rmse_hz": fit.get("rmse_hz", math.nan),
                    "file": task.file,
                }
            )
    trials = pd.DataFrame(rows, columns=list(TRIALS_COLUMNS))
    trials["repetition"] = trials["repetition"].astype("Int64")
    order = {e: i for i, e in enumerate(options.estimators)}
    trials = trials.assign(_e=trials["estimator"].map(order))
    trials = trials.sort_values(["participant", "seating", "run", "_e"], kind="mergesort")
    trials = trials.drop(columns="_e").reset_index(drop=True)

    cells = []
    for (participant, seating, system), members in sorted(groups.items()):
        good = [(t, o) for t, o in sorted(members, key=lambda m: m[0].run) if o.problem is None]
        switch = next((o.meta["switch_time_s"] for _t, o in good), None)
        for est in options.estimators:
            job = None
            if good:
                job = CellJob(
                    (participant, seating, system, est),
                    tuple(o.ridges[est] for _t, o in good),
                    float(switch),
                    options.l0_window_s,
                    options.bootstrap,
                    options.ci,
                    options.seed,
                )
            cells.append(
                {
                    "key": (participant, seating, system, est),
                    "job": job,
                    "power_w": float(np.nanmean([o.power_w for _t, o in good]))
                    if good and np.isfinite([o.power_w for _t, o in good]).any()
                    else math.nan,
                    "n_repetitions": len(good),
                    "n_trials": len(members),
                }
            )
    return trials, cells


def _level_order(protocol, seating: str) -> list[str]:
    try:
        return list(protocol.seating(seating).levels)
    except ProtocolError:  # a seating the protocol lacks: order by name
        return []


def _fits_table(cells, cell_rows, options: AnalysisOptions, protocol, problems: list[dict]):
    import pandas as pd

    from motorlab.analysis.metrics import steady_state_error, within_jnd

    rows_iter = iter(cell_rows)
    rows = []
    no_ref: set[str] = set()
    for cell in cells:
        participant, seating, system, est = cell["key"]
        fit = next(rows_iter) if cell["job"] is not None else {}
        try:
            ref = _reference_hz(protocol.system(system), options.reference)
        except ProtocolError:  # a system the protocol lacks
            ref = None
        linf = fit.get("linf_hz", math.nan)
        if ref is None:
            no_ref.add(system)
            ss, within = math.nan, pd.NA
        else:
            ss = steady_state_error(linf, ref)
            within = within_jnd(linf, ref, jnd=options.jnd) if math.isfinite(linf) else pd.NA
        levels = _level_order(protocol, seating)
        rows.append(
            {
                "participant": participant,
                "seating": seating,
                "system": system,
                "estimator": est,
                "l0_hz": fit.get("l0_hz", math.nan),
                "linf_hz": linf,
                "tau_per_s": fit.get("tau_per_s", math.nan),
                "tau_ci_low": fit.get("tau_ci_low", math.nan),
                "tau_ci_high": fit.get("tau_ci_high", math.nan),
                "ss_error_hz": ss,
                "within_jnd": within,
                "power_w": cell["power_w"],
                "n_repetitions": cell["n_repetitions"],
                "reference": options.reference,
                "reference_hz": math.nan if ref is None else ref,
                "time_constant_s": fit.get("time_constant_s", math.nan),
                "linf_ci_low": fit.get("linf_ci_low", math.nan),
                "linf_ci_high": fit.get("linf_ci_high", math.nan),
                "rmse_hz": fit.get("rmse_hz", math.nan),
                "converged": bool(fit.get("converged", False)),
                "n_boot_fitted": fit.get("n_boot_fitted", 0),
                "level": levels.index(system) + 1 if system in levels else 0,
            }
        )
    for system in sorted(no_ref):
        problems.append(
            {
                "file": "",
                "problem": f"system {system} has no {options.reference} frequency; "
                "ss_error_hz and within_jnd left empty",
                "stage": "fit",
                "system": system,
            }
        )
    fits = pd.DataFrame(rows, columns=list(FITS_COLUMNS))
    fits["within_jnd"] = fits["within_jnd"].astype("boolean")
    order = {e: i for i, e in enumerate(options.estimators)}
    fits = fits.assign(_e=fits["estimator"].map(order))
    fits = fits.sort_values(["participant", "seating", "level", "system", "_e"], kind="mergesort")
    return fits.drop(columns="_e").reset_index(drop=True)


def _statistics(fits, options: AnalysisOptions, protocol, problems: list[dict], progress):
    import pandas as pd

    from motorlab.analysis.stats import omnibus, pairwise_ttests

    anova_rows = []
    pair_rows = []
    seatings = [s for s in protocol.seating_ids if s in set(fits["seating"])]
    seatings += sorted(set(fits["seating"]) - set(seatings))
    combos = [(s, m, e) for s in seatings for m in METRICS for e in options.estimators]
    for i, (seating, metric, est) in enumerate(combos, start=1):
        sub = fits[(fits["seating"] == seating) & (fits["estimator"] == est)].copy()
        levels = _level_order(protocol, seating) or sorted(set(sub["system"]))
        levels += sorted(set(sub["system"]) - set(levels))
        value = sub[metric].astype(float)
        why = pd.Series("", index=sub.index)
        why[sub["n_repetitions"] == 0] = "no usable repetition"
        why[(why == "") & ~np.isfinite(value)] = "fit failed"
        if metric == "tau_per_s":
            bound = (why == "") & ~sub["converged"]
            why[bound] = "tau on the bound of the allowed range (not identified)"
            value[bound] = math.nan
        value[why != ""] = math.nan
        sub[metric] = value
        for idx in sub.index[why != ""]:
            problems.append(
                {
                    "file": "",
                    "problem": f"cell left out: {why[idx]}",
                    "stage": "statistics",
                    "participant": sub.at[idx, "participant"],
                    "seating": seating,
                    "system": sub.at[idx, "system"],
                    "estimator": est,
                    "metric": metric,
                }
            )
        present = set(sub["participant"])
        # A participant with no row at all in this seating for some level is also missing.
        grid = pd.MultiIndex.from_product(
            [sorted(present), levels], names=["participant", "system"]
        )
        data = sub.set_index(["participant", "system"])[[metric]].reindex(grid).reset_index()
        data["system"] = pd.Categorical(data["system"], categories=levels)
        base = {"seating": seating, "metric": metric, "estimator": est}
        try:
            res = omnibus(data, dv=metric, within="system", subject="participant").iloc[0]
            anova_rows.append({**base, **res.to_dict()})
        except AnalysisError as exc:
            anova_rows.append({**base, "method": "not_run", "n_participants": len(present)})
            problems.append(
                {
                    "file": "",
                    "problem": f"omnibus test not run: {exc}",
                    "stage": "statistics",
                    "seating": seating,
                    "estimator": est,
                    "metric": metric,
                }
            )
            res = None
        if res is not None:
            for col, text in (
                (
                    "incomplete",
                    "lacks some levels: in the mixed model; pairs with the missing "
                    "levels leave them out",
                ),
                ("dropped", "has no usable value in this seating: left out of every test"),
            ):
                for pid in filter(None, str(res.get(col) or "").split(",")):
                    problems.append(
                        {
                            "file": "",
                            "problem": f"participant {text}",
                            "stage": "statistics",
                            "participant": pid,
                            "seating": seating,
                            "estimator": est,
                            "metric": metric,
                        }
                    )
        try:
            pw = pairwise_ttests(
                data, dv=metric, within="system", subject="participant", nan_policy="pairwise"
            )
            for _, r in pw.iterrows():
                pair_rows.append({**base, **r.to_dict()})
        except AnalysisError:
            pass
        if progress is not None:
            progress("statistics", i, len(combos))
    anova = pd.DataFrame(anova_rows)
    for col in ANOVA_COLUMNS:
        if col not in anova.columns:
            anova[col] = math.nan
    anova = anova[list(ANOVA_COLUMNS)]
    pairwise = pd.DataFrame(pair_rows)
    for col in PAIRWISE_COLUMNS:
        if col not in pairwise.columns:
            pairwise[col] = math.nan
    pairwise = pairwise[list(PAIRWISE_COLUMNS)]
    return anova.reset_index(drop=True), pairwise.reset_index(drop=True)


def _learning_tables(scan: StudyScan, outcomes, protocol):
    import pandas as pd

    from motorlab.analysis.frequency import learning_verdict
    from motorlab.analysis.learning import first_window_met, verdict_target_hz
    from motorlab.protocol import LearningTracker, SessionPlan

    by_session: dict[tuple[str, str], list[tuple[TrialTask, TrialOutcome]]] = {}
    for task, o in zip(scan.tasks, outcomes, strict=True):
        by_session.setdefault((task.participant, task.seating), []).append((task, o))
    rows = []
    sessions = []
    for info in scan.sessions:
        members = by_session.get((info.participant, info.seating), [])
        manifest = info.manifest or {}
        try:
            settings = protocol.seating(info.seating).settings
            crit = settings.learning.criterion
            tolerance, window, required = crit.tolerance, crit.window, crit.required
        except ProtocolError:  # a seating the protocol lacks
            settings, tolerance, window, required = None, 0.05, 10, 8
        within_flags: list[bool] = []
        session_rows = []
        for task, o in members:
            if task.kind == "catch":
                continue
            system = (o.meta.get("systems") or task.systems or (None,))[0]
            if system is None and settings is not None:
                system = (
                    settings.learning_system if task.kind == "learning" else settings.washout_system
                )
            try:
                target = verdict_target_hz(protocol, info.seating, system)
            except ProtocolError:  # unknown seating or system
                target = math.nan
            f = o.frequency_hz if o.problem is None or math.isfinite(o.frequency_hz) else math.nan
            verdict = (
                learning_verdict(f, target, tolerance=tolerance) if target == target else "none"
            )
            if task.kind == "learning":
                within_flags.append(verdict == "within")
            session_rows.append(
                {
                    "participant": task.participant,
                    "seating": task.seating,
                    "run": task.run,
                    "kind": task.kind,
                    "block": o.meta.get("block", task.block),
                    "system": system,
                    "frequency_hz": f,
                    "target_hz": target,
                    "rel_error": (f - target) / target if target == target else math.nan,
                    "verdict": verdict,
                    "within": verdict == "within",
                    "recorded_frequency_hz": math.nan
                    if task.recorded_frequency_hz is None
                    else float(task.recorded_frequency_hz),
                    "recorded_verdict": task.recorded_verdict or "",
                    "excluded": o.problem is not None,
                    "reason": o.problem or "",
                    "file": task.file,
                }
            )
        # Trials to criterion: replay the session's own rule on the re-estimated verdicts.
        to_criterion = None
        outcome = None
        schedule = manifest.get("schedule")
        if schedule:
            try:
                tracker = LearningTracker(
                    SessionPlan.from_dict(schedule), window=window, required=required
                )
                for n, flag in enumerate(within_flags, start=1):
                    decision = tracker.record(flag)
                    if decision.done:
                        outcome = decision.action
                        to_criterion = n if decision.action == "met" else None
                        break
            except (KeyError, TypeError, ValueError):
                pass
        for r in session_rows:
            r["trials_to_criterion"] = to_criterion
        rows += session_rows
        recorded = manifest.get("criterion") or {}
        catch = [(t, o) for t, o in members if t.kind == "catch"]
        sessions.append(
            {
                "participant": info.participant,
                "seating": info.seating,
                "day": (schedule or {}).get("day"),
                "status": manifest.get("status", "no manifest"),
                "learning_trials": len(within_flags),
                "extensions": recorded.get("extensions"),
                "criterion_outcome": recorded.get("outcome") or outcome or "",
                "trials_to_criterion": to_criterion,
                "first_window_met": first_window_met(
                    within_flags, window=window, required=required
                ),
                "learning_within": sum(within_flags),
                "catch_trials": len(catch),
                "catch_trials_analysed": sum(o.problem is None for _t, o in catch),
                **_session_quality([o for _t, o in members]),
            }
        )
    learning = pd.DataFrame(rows, columns=list(LEARNING_COLUMNS))
    learning["trials_to_criterion"] = learning["trials_to_criterion"].astype("Int64")
    sessions_df = pd.DataFrame(sessions, columns=list(SESSIONS_COLUMNS))
    for col in ("day", "extensions", "trials_to_criterion", "first_window_met"):
        sessions_df[col] = sessions_df[col].astype("Int64")
    return learning, sessions_df


# ----------------------------------------------------------------------------- writing


def write_results(results: StudyResults, out: str | Path) -> dict[str, Path]:
    """Write the tables as CSV and the run's record as ``analysis.json`` into ``out``.

    Parameters
    ----------
    results : StudyResults
    out : path-like
        Results folder (created; files of the same names are replaced).

    Returns
    -------
    dict of str to Path
        Table name -> file written (``trials.csv``, ``fits.csv``, ``anova.csv``,
        ``pairwise.csv``, ``learning.csv``, ``sessions.csv``, ``problems.csv``,
        ``analysis.json``).

    Raises
    ------
    AnalysisError
        ``out`` exists and is not a folder, or cannot be written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"--out {out}: expected a folder, found a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = {}
        for name in StudyResults.TABLES:
            path = out / f"{name}.csv"
            getattr(results, name).to_csv(path, index=False, lineterminator="\n")
            written[name] = path
        path = out / "analysis.json"
        path.write_text(json.dumps(_json_clean(results.info), indent=1) + "\n", encoding="utf-8")
        written["analysis"] = path
    except OSError as exc:
        raise AnalysisError(f"--out {out}: cannot write results ({exc.strerror or exc})") from None
    return written


def _json_clean(value):
    if isinstance(value, dict):
        return {str(k): _json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _json_clean(value.item())
    return value
