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
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from motorlab.analysis.results import AnalysisRecord, StudyResults, write_results
from motorlab.analysis.settings import L0_SPAN_S, SeatingSettings, study_settings
from motorlab.analysis.study import StudyScan, TrialTask, scan_study
from motorlab.analysis.tables import (
    REFERENCES,
    REQUIRED_COLUMNS,
    catch_groups,
    fits_table,
    learning_tables,
    loop_quality,
    sort_problems,
    statistics,
    trial_table,
)
from motorlab.errors import AnalysisError, MotorlabError, did_you_mean
from motorlab.recording.trialmeta import TrialMeta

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
        Bootstrap resamples of the repetitions per fit (1000; 0 leaves the CI empty).
    seed : int
        Seed of the bootstrap (each cell gets its own generator from it and its labels).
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
        if self.bootstrap < 0:
            raise AnalysisError(f"bootstrap: expected 0 or more resamples, found {self.bootstrap}")
        if not 0 < self.ci < 1:
            raise AnalysisError(f"ci: expected a coverage between 0 and 1, found {self.ci}")
        if not 0 < self.jnd < 1:
            raise AnalysisError(f"jnd: expected a fraction between 0 and 1, found {self.jnd}")


# ----------------------------------------------------------------------------- per trial


@dataclass
class TrialOutcome:
    """What :func:`analyze_trial` returns for one trial (picklable, no arrays but ridges).

    ``meta`` is the file's :class:`~motorlab.recording.trialmeta.TrialMeta` (None when the
    file could not be read); ``aborted`` whether its events hold an abort.
    """

    index: int
    problem: str | None = None
    error_type: str | None = None
    sha256: str | None = None
    meta: TrialMeta | None = None
    aborted: bool = False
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
    """One trial to analyse, with the settings of its seating (None: not in the protocol)."""

    task: TrialTask
    estimators: tuple[str, ...]
    target_hz: float
    settings: SeatingSettings | None
    protocol_sha256: str | None


def _short(exc: BaseException, path: str) -> str:
    text = str(exc)
    for prefix in (f"{path}: ", f"{Path(path)}: "):
        if text.startswith(prefix):
            return text[len(prefix) :]
    return text


def analyze_trial(job: TrialJob) -> TrialOutcome:
    """Read, check and measure one trial alone (:func:`analyze_session`, the unit of
    parallel work, measures a session's trials together and gives the same numbers).

    Catch trials: decimate x1 to ``target_hz``, track with each estimator, fit the adaptation
    to the single-trial ridge, and the mechanical power over the catch half. Learning and
    wash-out trials: :func:`~motorlab.analysis.learning.excitation_frequency`.

    Never raises: whatever goes wrong with one file, the reason it cannot be used is in
    ``problem``, and the type of the error behind it in ``error_type``.
    """
    try:
        return _analyze_trial(job)
    except Exception as exc:  # one trial must never end the batch
        problem = f"cannot be analysed ({_short(exc, job.task.path)})"
        return TrialOutcome(job.task.index, problem=problem, error_type=type(exc).__name__)


def _analyze_trial(job: TrialJob, deferred: _Deferred | None = None) -> TrialOutcome:
    """:func:`analyze_trial`, raising what it does not expect.  With ``deferred``, a trial's
    tracking is left to :meth:`_Deferred.finish`, which tracks the trials of a session at once."""
    from motorlab.recording import read_trial, read_trial_bytes
    from motorlab.recording.trialmeta import trial_meta_from_dict

    task = job.task
    out = TrialOutcome(task.index)
    started = time.perf_counter()
    try:
        data = read_trial_bytes(task.path)  # never opens a FIFO or a device, bounded in size
    except FileNotFoundError:
        out.problem = "missing: listed in session.json but not in the session folder"
        return out
    except OSError as exc:
        out.problem = f"cannot read ({_short(exc, task.path)})"
        out.error_type = type(exc).__name__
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
        meta = trial_meta_from_dict(record.metadata, where="trial metadata")
    except MotorlabError as exc:
        out.problem = "; ".join(filter(None, [mismatch, _short(exc, task.path)]))
        out.error_type = type(exc).__name__
        out.read_s = time.perf_counter() - started
        return out
    out.read_s = time.perf_counter() - started
    if mismatch:
        out.problem = f"{mismatch} (the file was changed after recording)"
        return out
    out.meta = meta
    out.aborted = any(e.get("type") == "abort" for e in record.events)
    saturated = meta.extra.get("force_saturated_ticks", 0)
    out.quality = loop_quality(record.timing, record.events, saturated_ticks=int(saturated or 0))
    if job.protocol_sha256 and meta.protocol_sha256 != job.protocol_sha256:
        out.problem = (
            f"recorded under another protocol version (SHA-256 {meta.protocol_sha256[:12]}, "
            f"the study's {job.protocol_sha256[:12]})"
        )
        return out
    if (meta.participant, meta.seating, meta.run, meta.kind) != (
        task.participant,
        task.seating,
        task.run,
        task.kind,
    ):
        out.problem = "the file's metadata does not match its name (moved or renamed?)"
        return out
    if out.aborted:
        out.problem = "trial was aborted"
        return out
    try:
        samples = record.samples
        if task.kind == "catch":
            if deferred is None:
                _measure_catch(out, samples, meta, job)
            else:
                deferred.add_catch(out, samples, meta, job)
        elif deferred is None:
            from motorlab.analysis.learning import excitation_frequency

            t0 = time.perf_counter()
            out.frequency_hz = excitation_frequency(
                samples["x1_m"], meta.rate_hz, target_hz=job.target_hz
            )
            out.track_s = time.perf_counter() - t0
            if not math.isfinite(out.frequency_hz):
                out.problem = "no movement could be tracked"
        else:
            deferred.add_learning(out, samples, meta, job)
    except _MEASURE_ERRORS as exc:
        out.problem = f"cannot be analysed ({exc})"
        out.ridges, out.fits = {}, {}
    return out


def catch_timing(meta: TrialMeta, settings: SeatingSettings | None) -> tuple[float, tuple]:
    """(switch time, L0 window) of a catch trial: the protocol's, checked against the file.

    Raises
    ------
    AnalysisError
        The file records no switch, or another switch time than its seating's protocol.
    """
    if meta.switch_time_s is None:
        raise AnalysisError("a catch trial without a switch time")
    if settings is None:  # a seating the protocol lacks: the file's own switch time
        switch = meta.switch_time_s
        return switch, (max(0.0, switch - L0_SPAN_S), switch)
    if abs(meta.switch_time_s - settings.switch_time_s) > 0.5 / meta.rate_hz:
        raise AnalysisError(
            f"the file switches at {meta.switch_time_s:g} s, the protocol's seating "
            f"{settings.seating} at {settings.switch_time_s:g} s"
        )
    return settings.switch_time_s, settings.l0_window_s


def _prepare_catch(samples: np.ndarray, meta: TrialMeta, job: TrialJob) -> _CatchRow:
    """A catch trial's timing (checked), its decimated hand position and its power."""
    from motorlab.analysis.frequency import decimate
    from motorlab.analysis.metrics import mechanical_power

    switch, l0_window = catch_timing(meta, job.settings)
    duration = float(meta.duration_s)
    t0 = time.perf_counter()
    # Fields of the packed sample array are unaligned strided views; filters want copies.
    x1 = np.ascontiguousarray(samples["x1_m"], dtype=float)
    if not np.all(np.isfinite(x1)):
        raise AnalysisError("hand position holds NaN/inf")
    x, rate_d = decimate(x1, meta.rate_hz, target_hz=job.target_hz)
    power_w = mechanical_power(
        np.ascontiguousarray(samples["force_n"], dtype=float),
        np.ascontiguousarray(samples["v1_m_s"], dtype=float),
        np.ascontiguousarray(samples["t_s"], dtype=float),
        window_s=(switch, duration),
    )
    return _CatchRow(x, rate_d, switch, l0_window, power_w, time.perf_counter() - t0)


def _measure_catch(out: TrialOutcome, samples: np.ndarray, meta: TrialMeta, job: TrialJob) -> None:
    row = _prepare_catch(samples, meta, job)
    out.power_w = row.power_w
    _track_catch_rows([out], [row], job.estimators)


@dataclass
class _CatchRow:
    """What the tracking of a catch trial needs, once the trial is read and checked."""

    x: np.ndarray  # decimated hand position
    rate_hz: float
    switch_time_s: float
    l0_window_s: tuple[float, float]
    power_w: float
    prepare_s: float

    def batch_key(self) -> tuple:
        """Trials with equal keys are tracked and fitted as rows of one array."""
        return (self.x.size, self.rate_hz, self.switch_time_s, self.l0_window_s)


def _track_catch_rows(outs: list[TrialOutcome], rows: list[_CatchRow], estimators) -> None:
    """Track and fit catch trials of one :meth:`_CatchRow.batch_key` as rows of one array.

    Each ridge and each fit is the one the trial alone gives, to the bit (the trackers work
    row by row, :func:`~motorlab.analysis.adaptation.fit_adaptation_each` fits so).
    """
    from motorlab.analysis.adaptation import fit_adaptation_each
    from motorlab.analysis.frequency import track_frequency_rows

    first_row = rows[0]
    switch, l0_window = first_row.switch_time_s, first_row.l0_window_s
    t0 = time.perf_counter()
    x = np.stack([r.x for r in rows])
    ridges = {}
    for est in estimators:
        # Only the ridge from the L0 window on is ever used (the trial's fit and its cell's),
        # so only that part is kept.  The spectrogram computes only those frames (a third of
        # its cost was before the window), each as before.  The Hilbert ridge is computed
        # whole and cut: its costly steps span the whole trial anyway, and a later start
        # would sum its phase from another origin and move the last bits.
        t_min = l0_window[0] if est == "spectrogram" else None
        t, f = track_frequency_rows(x, first_row.rate_hz, method=est, t_min_s=t_min)
        first = int(np.searchsorted(t, l0_window[0] - 1e-12))
        ridges[est] = (t[first:], f[:, first:])
    t1 = time.perf_counter()
    fits = {
        est: fit_adaptation_each(t, f, t_catch_s=switch, l0_window_s=l0_window)
        for est, (t, f) in ridges.items()
    }
    t2 = time.perf_counter()
    for i, (out, row) in enumerate(zip(outs, rows, strict=True)):
        usable = False
        for est, (t, f) in ridges.items():
            out.ridges[est] = (t, f[i])
            out.fits[est] = asdict(fits[est].row(i))
            usable |= bool(np.isfinite(f[i][t >= switch]).sum() >= 3)
        out.track_s = row.prepare_s + (t1 - t0) / len(rows)
        out.fit_s = (t2 - t1) / len(rows)
        if not usable:
            out.problem = "no movement could be tracked after the catch"


#: What measuring a trial may raise on bad data: the trial becomes a problem, the batch goes on.
_MEASURE_ERRORS = (MotorlabError, KeyError, TypeError, ValueError)


class _Deferred:
    """Trials of one session read and checked, to be tracked together by :meth:`finish`.

    Tracking a trial alone is mostly per-call overhead at 50 Hz (a thousand samples), so the
    trials of equal length are tracked as rows of one array: each row's ridge is what the
    trial alone gives.  If a batch raises, its trials are redone one by one, so that an error
    is its own trial's problem as when every trial is measured alone.
    """

    def __init__(self, estimators: tuple[str, ...]) -> None:
        self.estimators = estimators
        self.catch: dict[tuple, list] = {}
        self.learning: dict[tuple, list] = {}

    def add_catch(self, out: TrialOutcome, samples, meta: TrialMeta, job: TrialJob) -> None:
        row = _prepare_catch(samples, meta, job)
        out.power_w = row.power_w
        self.catch.setdefault(row.batch_key(), []).append((out, row))

    def add_learning(self, out: TrialOutcome, samples, meta: TrialMeta, job: TrialJob) -> None:
        from motorlab.analysis.learning import decimated_for_frequency

        t0 = time.perf_counter()
        prepared = decimated_for_frequency(samples["x1_m"], meta.rate_hz, target_hz=job.target_hz)
        out.track_s = time.perf_counter() - t0
        if prepared is None:  # what excitation_frequency answers without tracking
            out.frequency_hz = math.nan
            out.problem = "no movement could be tracked"
            return
        y, rate, window = prepared
        self.learning.setdefault((y.size, rate), []).append((out, y, window))

    def finish(self, outcomes: list[TrialOutcome], paths: dict[int, str]) -> None:
        """Track every deferred trial; an outcome the tracking fails on unexpectedly is
        replaced in ``outcomes`` (by trial index) as :func:`analyze_trial` would have."""
        for members in self.catch.values():
            outs, rows = [m[0] for m in members], [m[1] for m in members]
            self._run(
                outs,
                lambda o, r: _track_catch_rows(o, r, self.estimators),
                rows,
                outcomes,
                paths,
            )
        for (_n, rate), members in self.learning.items():
            outs = [m[0] for m in members]
            self._run(
                outs,
                lambda o, m, rate=rate: _track_learning_rows(o, m, rate),
                members,
                outcomes,
                paths,
            )

    @staticmethod
    def _run(outs, fn, items, outcomes, paths) -> None:
        try:
            fn(outs, items)
            return
        except Exception:  # redo one by one: the error is some trial's own
            pass
        for out, item in zip(outs, items, strict=True):
            out.ridges, out.fits, out.problem = {}, {}, None
            try:
                fn([out], [item])
            except _MEASURE_ERRORS as exc:
                out.problem = f"cannot be analysed ({exc})"
                out.ridges, out.fits = {}, {}
            except Exception as exc:  # one trial must never end the batch
                path = paths[out.index]
                where = next(i for i, o in enumerate(outcomes) if o is out)
                outcomes[where] = TrialOutcome(
                    out.index,
                    problem=f"cannot be analysed ({_short(exc, path)})",
                    error_type=type(exc).__name__,
                )


def _track_learning_rows(outs: list[TrialOutcome], members: list, rate: float) -> None:
    """:func:`~motorlab.analysis.learning.excitation_frequency` of learning and wash-out
    trials of one length, their decimated positions tracked as rows of one array."""
    from motorlab.analysis.frequency import track_frequency_rows
    from motorlab.analysis.learning import VERDICT_METHOD, frequency_over_window

    t0 = time.perf_counter()
    t, f = track_frequency_rows(np.stack([m[1] for m in members]), rate, method=VERDICT_METHOD)
    share = (time.perf_counter() - t0) / len(members)
    for i, (out, (_o, _y, window)) in enumerate(zip(outs, members, strict=True)):
        out.frequency_hz = frequency_over_window(t, f[i], window)
        out.track_s += share
        if not math.isfinite(out.frequency_hz):
            out.problem = "no movement could be tracked"


# ----------------------------------------------------------------------------- per cell


@dataclass(frozen=True)
class CellJob:
    key: tuple[str, str, str, str]  # participant, seating, system, estimator
    ridges: tuple
    switch_time_s: float
    l0_window_s: tuple[float, float]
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
    All resamples of the cell are averaged and fitted in one array operation
    (:func:`~motorlab.analysis.bootstrap.bootstrap_fit_arrays`).
    """
    from motorlab.analysis.adaptation import average_stacked, fit_adaptation, stack_repetitions
    from motorlab.analysis.bootstrap import bootstrap_fit_arrays

    started = time.perf_counter()
    switch, window = job.switch_time_s, job.l0_window_s
    t, stack = stack_repetitions(list(job.ridges))
    mean = average_stacked(stack, axis=0)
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
        boots = bootstrap_fit_arrays(
            t,
            stack,
            rng=_cell_rng(job.seed, job.key),
            n_boot=job.n_boot,
            t_catch_s=switch,
            l0_window_s=window,
            rmse=False,
        )
        alpha = (1.0 - job.ci) / 2.0
        row["n_boot_fitted"] = int(np.isfinite(boots.tau_per_s).sum())
        for name, vals in (("tau", boots.tau_per_s), ("linf", boots.linf_hz)):
            vals = vals[np.isfinite(vals)]
            if vals.size >= max(1, job.n_boot / 2):
                lo, hi = np.quantile(vals, [alpha, 1.0 - alpha])
                row[f"{name}_ci_low"], row[f"{name}_ci_high"] = float(lo), float(hi)
    row["fit_s"] = time.perf_counter() - started
    return row


def _cells(groups: dict, options: AnalysisOptions, settings: dict[str, SeatingSettings]):
    """The cells (participant x seating x system x estimator) to fit, with their jobs."""
    cells = []
    for (participant, seating, system), members in sorted(groups.items()):
        good = [(t, o) for t, o in sorted(members, key=lambda m: m[0].run) if o.problem is None]
        for est in options.estimators:
            job = None
            if good:
                switch, window = catch_timing(good[0][1].meta, settings.get(seating))
                job = CellJob(
                    (participant, seating, system, est),
                    tuple(o.ridges[est] for _t, o in good),
                    switch,
                    window,
                    options.bootstrap,
                    options.ci,
                    options.seed,
                )
            powers = [o.power_w for _t, o in good]
            cells.append(
                {
                    "key": (participant, seating, system, est),
                    "job": job,
                    "power_w": float(np.nanmean(powers))
                    if good and np.isfinite(powers).any()
                    else math.nan,
                    "n_repetitions": len(good),
                    "n_trials": len(members),
                }
            )
    return cells


# ----------------------------------------------------------------------------- per session


@dataclass(frozen=True)
class SessionJob:
    """The trials of one participant x seating, with what their cells' fits need."""

    trials: tuple[TrialJob, ...]
    options: AnalysisOptions


@dataclass
class SessionOutcome:
    """What :func:`analyze_session` returns: one outcome per trial (without ridges, which only
    the cells' fits read) and the session's cells, each with its fit (``row``, None without
    a usable repetition)."""

    outcomes: list[TrialOutcome]
    cells: list[dict]


def analyze_session(job: SessionJob) -> SessionOutcome:
    """Analyse the trials of one participant x seating and fit its cells (the unit of work).

    Every trial is read and checked as :func:`analyze_trial` does, its tracking deferred: the
    trials of one length are tracked as rows of one array (the same ridges), then each cell
    (system x estimator) is fitted and bootstrapped (:func:`fit_cell`) in the worker that
    read its trials.  A cell's repetitions are the session's catch trials of one system, so
    the cells are those :func:`analyze_study` would build from every trial of the study.
    """
    estimators = job.options.estimators
    deferred = _Deferred(estimators)
    outcomes = []
    for trial in job.trials:
        try:
            outcomes.append(_analyze_trial(trial, deferred))
        except Exception as exc:  # one trial must never end the batch
            problem = f"cannot be analysed ({_short(exc, trial.task.path)})"
            outcomes.append(
                TrialOutcome(trial.task.index, problem=problem, error_type=type(exc).__name__)
            )
    deferred.finish(outcomes, {t.task.index: t.task.path for t in job.trials})
    tasks = [t.task for t in job.trials]
    settings = {t.task.seating: t.settings for t in job.trials if t.settings is not None}
    cells = _cells(catch_groups(tasks, outcomes), job.options, settings)
    for cell in cells:
        cell_job = cell.pop("job")
        cell["row"] = None if cell_job is None else fit_cell(cell_job)
    for o in outcomes:
        o.ridges = {}
    return SessionOutcome(outcomes, cells)


# ----------------------------------------------------------------------------- the study


def _import_worker_modules() -> None:
    """Import what :func:`analyze_session` needs (scipy.signal and the trackers: about a
    second of CPU) before the pool starts: forked workers inherit it instead of each
    importing it again, and a process that analyses several studies imports it once."""
    import importlib

    for name in _WORKER_MODULES:
        importlib.import_module(name)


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
        Worker processes (default: one per core; 1 runs everything in this process).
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
    from motorlab.analysis.executors import EXECUTORS, open_executor

    options = options or AnalysisOptions()
    if executor not in EXECUTORS:
        raise AnalysisError(
            f"executor: expected one of {', '.join(EXECUTORS)}, found {executor!r}"
            + did_you_mean(executor, EXECUTORS)
        )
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
        sessions.setdefault((t.participant, t.seating), []).append(
            TrialJob(t, options.estimators, options.target_hz, settings.get(t.seating), study_sha)
        )
    # The longest sessions first, so that the last ones to finish are short (the results are
    # put back in the study's order whatever the order of the work).
    session_jobs = sorted(
        (SessionJob(tuple(trials), options) for trials in sessions.values()),
        key=lambda job: -len(job.trials),
    )
    _import_worker_modules()
    with open_executor(
        executor, jobs=jobs, scheduler=scheduler, cluster_kwargs=cluster_kwargs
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
        if o.problem is None:
            continue
        if o.problem.startswith("missing:") and task.file in seen_problem_files:
            continue
        problems.append(
            {
                "file": task.file,
                "problem": o.problem,
                "error_type": o.error_type,
                "stage": "read" if o.meta is None else "trial",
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
            "catch_trials_analysed": sum(o.problem is None for t, o in pairs if t.kind == "catch"),
            "learning_trials": sum(t.kind == "learning" for t in scan.tasks),
            "washout_trials": sum(t.kind == "washout" for t in scan.tasks),
            "fits": len(fits),
            "problems": len(problems_df),
        },
        timings_s={k: round(v, 4) for k, v in timings.items()},
    )
    return StudyResults(trials, fits, anova, pairwise, learning, sessions, problems_df, record)
