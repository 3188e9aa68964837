"""The units of parallel work of the batch analysis (:mod:`motorlab.analysis.batch`): one
trial (:func:`analyze_trial`), one cell of repetitions (:func:`fit_cell`) and one participant
x seating (:func:`analyze_session`), which reads, tracks and fits its trials in one worker.

Nothing here raises on bad data: a trial that cannot be analysed becomes an outcome with its
problem, and the others go on.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from motorlab.analysis import trial_status as ts
from motorlab.analysis.settings import L0_SPAN_S, SeatingSettings
from motorlab.analysis.study import TrialTask
from motorlab.analysis.tables import catch_groups, loop_quality
from motorlab.analysis.validity import DROPPED, VALID, TrialStatus
from motorlab.errors import AnalysisError, MotorlabError
from motorlab.protocol.models import ResonanceValidity
from motorlab.recording.trialmeta import TrialMeta

if TYPE_CHECKING:
    from motorlab.analysis.batch import AnalysisOptions

__all__ = [
    "CellJob",
    "SessionJob",
    "SessionOutcome",
    "TrialJob",
    "TrialOutcome",
    "analyze_session",
    "analyze_trial",
    "catch_timing",
    "fit_cell",
]


# ----------------------------------------------------------------------------- per trial


@dataclass
class TrialOutcome:
    """What :func:`analyze_trial` returns for one trial (picklable, no arrays but ridges).

    ``meta`` is the file's :class:`~motorlab.recording.trialmeta.TrialMeta` (None when the
    file could not be read); ``aborted`` whether its events hold an abort.  ``problem`` says
    why nothing could be measured on the trial (``problem_status`` is its status token);
    ``validity`` is the status :func:`~motorlab.analysis.trial_status.catch_trial_status`
    gave the file, and ``rule_excluded`` whether the protocol's rule leaves that status out.
    """

    index: int
    problem: str | None = None
    problem_status: str = VALID
    validity: TrialStatus = field(default_factory=TrialStatus)
    rule_excluded: bool = False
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

    @property
    def status(self) -> str:
        """The trial's status: its file's (when not valid), else its problem's, else valid."""
        if not self.validity.valid:
            return self.validity.status
        return self.problem_status if self.problem is not None else VALID

    @property
    def reason(self) -> str:
        """Why the trial is not valid, in one line ("" when it is)."""
        return self.problem or self.validity.reason

    @property
    def excluded(self) -> bool:
        """Whether the trial is left out of the fits: nothing measured, or the rule says so."""
        return self.problem is not None or self.rule_excluded

    def fail(self, status: str, problem: str) -> TrialOutcome:
        """Note that nothing can be measured on the trial, and why; returns the outcome."""
        self.problem, self.problem_status = problem, status
        return self


@dataclass(frozen=True)
class TrialJob:
    """One trial to analyse, with the settings of its seating (None: not in the protocol)."""

    task: TrialTask
    estimators: tuple[str, ...]
    target_hz: float
    settings: SeatingSettings | None
    protocol_sha256: str | None
    validity: ResonanceValidity = field(default_factory=ResonanceValidity)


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
        failed = TrialOutcome(job.task.index, error_type=type(exc).__name__)
        return failed.fail(ts.NOT_ANALYSABLE, problem)


def _analyze_trial(job: TrialJob, deferred: _Deferred | None = None) -> TrialOutcome:
    """:func:`analyze_trial`, raising what it does not expect.  With ``deferred``, a trial's
    tracking is left to :meth:`_Deferred.finish`, which tracks the trials of a session at once."""
    from motorlab.recording import read_trial_bytes, trial_from_bytes
    from motorlab.recording.trialmeta import trial_meta_from_dict

    task = job.task
    out = TrialOutcome(task.index)
    started = time.perf_counter()
    try:
        data = read_trial_bytes(task.path)  # never opens a FIFO or a device, bounded in size
    except FileNotFoundError:
        return out.fail(DROPPED, "missing: listed in session.json but not in the session folder")
    except OSError as exc:
        out.error_type = type(exc).__name__
        return out.fail(ts.UNREADABLE, f"cannot read ({_short(exc, task.path)})")
    out.sha256 = hashlib.sha256(data).hexdigest()
    if task.expected_sha256 is not None and out.sha256 != task.expected_sha256:
        mismatch = (
            f"SHA-256 {out.sha256[:12]} differs from the manifest's {task.expected_sha256[:12]}"
        )
    else:
        mismatch = None
    try:
        record = trial_from_bytes(data, task.path)  # the bytes checksummed, not a second read
        del data
        meta = trial_meta_from_dict(record.metadata, where="trial metadata")
    except MotorlabError as exc:
        out.error_type = type(exc).__name__
        out.read_s = time.perf_counter() - started
        return out.fail(ts.UNREADABLE, "; ".join(filter(None, [mismatch, _short(exc, task.path)])))
    out.read_s = time.perf_counter() - started
    if mismatch:
        return out.fail(ts.UNREADABLE, f"{mismatch} (the file was changed after recording)")
    out.meta = meta
    out.aborted = any(e.get("type") == "abort" for e in record.events)
    saturated = meta.extra.get("force_saturated_ticks", 0)
    out.quality = loop_quality(record.timing, record.events, saturated_ticks=int(saturated or 0))
    if job.protocol_sha256 and meta.protocol_sha256 != job.protocol_sha256:
        return out.fail(
            ts.INCONSISTENT,
            f"recorded under another protocol version (SHA-256 {meta.protocol_sha256[:12]}, "
            f"the study's {job.protocol_sha256[:12]})",
        )
    if (meta.participant, meta.seating, meta.run, meta.kind) != (
        task.participant,
        task.seating,
        task.run,
        task.kind,
    ):
        return out.fail(
            ts.INCONSISTENT, "the file's metadata does not match its name (moved or renamed?)"
        )
    samples = record.samples
    out.validity = ts.catch_trial_status(
        meta, samples, record.events, settings=job.settings, validity=job.validity
    )
    if out.validity.status == DROPPED:  # an aborted trial: nothing to measure
        return out.fail(DROPPED, out.validity.reason)
    rule = ts.validity_rule(job.validity)
    out.rule_excluded = rule.excludes(out.validity.status)
    if out.rule_excluded:  # left out of every fit: not measured (the others' numbers are alike)
        return out
    try:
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
                out.fail(ts.NO_MOVEMENT, "no movement could be tracked")
        else:
            deferred.add_learning(out, samples, meta, job)
    except _MEASURE_ERRORS as exc:
        out.fail(ts.NOT_ANALYSABLE, f"cannot be analysed ({exc})")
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
            out.fits[est] = vars(fits[est].row(i)).copy()  # its floats: asdict's deep copy is moot
            usable |= bool(np.isfinite(f[i][t >= switch]).sum() >= 3)
        out.track_s = row.prepare_s + (t1 - t0) / len(rows)
        out.fit_s = (t2 - t1) / len(rows)
        if not usable:
            out.fail(ts.NO_MOVEMENT, "no movement could be tracked after the catch")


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
            out.fail(ts.NO_MOVEMENT, "no movement could be tracked")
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
                out.fail(ts.NOT_ANALYSABLE, f"cannot be analysed ({exc})")
                out.ridges, out.fits = {}, {}
            except Exception as exc:  # one trial must never end the batch
                path = paths[out.index]
                where = next(i for i, o in enumerate(outcomes) if o is out)
                outcomes[where] = TrialOutcome(
                    out.index,
                    problem=f"cannot be analysed ({_short(exc, path)})",
                    problem_status=ts.NOT_ANALYSABLE,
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
            out.fail(ts.NO_MOVEMENT, "no movement could be tracked")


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
    from motorlab.analysis.adaptation import fit_adaptation
    from motorlab.analysis.bootstrap import bootstrap_fit_arrays
    from motorlab.analysis.repetitions import average_stacked, stack_repetitions

    started = time.perf_counter()
    switch, window = job.switch_time_s, job.l0_window_s
    t, stack = stack_repetitions(list(job.ridges))
    mean = average_stacked(stack, axis=0)
    fit = fit_adaptation(t, mean, t_catch_s=switch, l0_window_s=window)
    row = {k: v for k, v in vars(fit).items() if k != "n_points"}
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
        good = [(t, o) for t, o in sorted(members, key=lambda m: m[0].run) if not o.excluded]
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
            failed = TrialOutcome(trial.task.index, error_type=type(exc).__name__)
            outcomes.append(failed.fail(ts.NOT_ANALYSABLE, problem))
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
