"""Simulation-based power and sample size for a catch-trial seating.

For each participant count, many whole seatings are simulated with the phenomenological
participant (:mod:`motorlab.devices.phenomenological`: between-participant and participant x
system random effects, trial-to-trial noise, an effect on tau or Linf), and every simulated
seating goes through the analysis pipeline: frequency tracking of each catch trial, averaging
of the repetitions, the adaptation fit, the one-way repeated-measures ANOVA over the levels and
the Bonferroni-corrected paired t-tests.  The power is the fraction of simulated seatings in
which a test rejects at ``alpha``, with a Clopper-Pearson (exact binomial) interval for the
Monte-Carlo error.

Two departures from a recorded study, both on purpose:

- Trials are generated directly at 50 Hz, the analysis rate, skipping the 500 Hz signal and the
  decimation.  The phenomenological signal is continuous (its noise lives on knots), so its
  50 Hz samples are exactly the 500 Hz signal taken every tenth sample; the anti-alias filter
  would only remove content above 25 Hz that the hand signal does not have.
- Only the catch trials are simulated (the learning and wash-out trials do not enter the
  statistics).

Everything is vectorised across trials and simulated studies, on the same kernels the study
analysis uses (:func:`~motorlab.analysis.frequency.track_frequency_rows`,
:func:`~motorlab.analysis.adaptation.fit_adaptation_rows`,
:func:`~motorlab.analysis.stats.rm_anova_rows`, with the seating's catch time and L0 window
from :class:`~motorlab.analysis.settings.SeatingSettings`); the work is cut into chunks of whole studies, and chunk ``c`` of participant count ``P`` draws
from ``SeedSequence(seed).spawn(P + 1)[P].spawn(c + 1)[c]``, so the result depends on the seed
and on the chunk size only, never on the executor or the number of workers.

The design of a seating is in :mod:`.power_design`, the simulation of a chunk of seatings in
:mod:`.power_simulation`; this module runs the chunks and tabulates the power.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motorlab._util import lazy_exports
from motorlab.errors import UsageError
from motorlab.planning.power_design import (
    ANALYSIS_RATE_HZ,
    CORRECTIONS,
    ESTIMATORS,
    METRICS,
    Effect,
    SeatingDesign,
    apply_effect,
    check_choice,
    parse_effect,
    parse_participants,
    seating_design,
)

#: Names of :mod:`motorlab.planning.power_simulation` this module exports, loaded on first use:
#: the simulation pulls in the analysis (scipy.stats, pandas), a second and a half of a
#: ``motorlab power`` that only refuses its arguments.
_SIMULATION_NAMES = ("BLOCK_TRIALS", "CHUNK_TRIALS", "ChunkResult", "simulate_chunk",
                     "track_batch")  # fmt: skip

__all__ = [
    "ANALYSIS_RATE_HZ",
    "CORRECTIONS",
    "DEFAULT_PRECISION",
    "ESTIMATORS",
    "EXECUTORS",
    "METRICS",
    "Effect",
    "PowerInterrupted",
    "SeatingDesign",
    "apply_effect",
    "clopper_pearson",
    "half_width",
    "parse_effect",
    "parse_participants",
    "plot_power",
    "power_table",
    "seating_design",
    *_SIMULATION_NAMES,
]

EXECUTORS = ("local", "dask")


__getattr__, __dir__ = lazy_exports(
    "motorlab.planning", dict.fromkeys(_SIMULATION_NAMES, "power_simulation"), globals()
)


def _run_chunk(
    design: SeatingDesign, n_participants: int, chunk: int, n_studies: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    # Top-level (picklable) task for the process pool and for dask.
    from motorlab.planning.power_simulation import chunk_rng, simulate_chunk

    res = simulate_chunk(design, n_participants, n_studies, chunk_rng(seed, n_participants, chunk))
    return res.p_omnibus, res.p_pairs


# --------------------------------------------------------------------------------------------
# The power table


def clopper_pearson(k: Any, n: Any, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Exact (Clopper-Pearson) confidence interval of a binomial proportion k / n.

    Returns (low, high) arrays; low is 0 where k = 0 and high is 1 where k = n.
    """
    from scipy.stats import beta

    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    a = (1.0 - level) / 2.0
    with np.errstate(invalid="ignore"):
        low = np.where(k > 0, beta.ppf(a, k, n - k + 1), 0.0)
        high = np.where(k < n, beta.ppf(1 - a, k + 1, n - k), 1.0)
    return low, high


def _run_task(task: tuple) -> tuple[np.ndarray, np.ndarray]:
    # One picklable argument per task; signals are the parent's (see executors._init_worker).
    return _run_chunk(*task)


#: The default ``precision`` of ``motorlab power``: the 95 % interval's half-width at which a
#: row stops.  1,000 seatings at power 0.5 give a half-width of 0.0316, so rows near 0.5 still
#: run every ``--sims`` seating (as before early stopping existed) and no row ends less
#: precise than that; rows near 0 or 1 stop after about 60 seatings.
DEFAULT_PRECISION = 0.031
#: z of the 95 % interval, for the planning estimate of how many seatings a row needs.
_Z95 = 1.959964
#: Most chunks of one row simulated between two looks at the results, per worker: bounds
#: what Ctrl-C loses and how far a row can overshoot its precision.
ROUND_CHUNKS = 1


class PowerInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`power_table`; ``table`` holds the rows simulated so far.

    Rows that met their stopping rule have ``partial`` False; rows cut short have ``partial``
    True and the seatings simulated before the interrupt.
    """

    def __init__(self, table: Any) -> None:
        super().__init__("power analysis interrupted")
        self.table = table


def half_width(k: Any, n: Any) -> np.ndarray:
    """Half the width of the 95 % Clopper-Pearson interval of k / n."""
    low, high = clopper_pearson(k, n)
    return (high - low) / 2.0


@dataclass
class _Row:
    """One participant count's simulated seatings, consumed chunk by chunk in index order."""

    participants: int
    per_chunk: int
    max_sims: int
    p_omnibus: list = field(default_factory=list)
    p_pairs: list = field(default_factory=list)
    chunks: int = 0
    done: bool = False

    @property
    def sims(self) -> int:
        return int(sum(len(p) for p in self.p_omnibus))

    def hits(self, alpha: float) -> int:
        return int(sum(int(np.sum(p < alpha)) for p in self.p_omnibus))

    def chunk_size(self, chunk: int) -> int:
        return min(self.per_chunk, self.max_sims - chunk * self.per_chunk)

    def add(self, result: tuple[np.ndarray, np.ndarray], alpha: float, precision: float) -> None:
        """Take the next chunk's results; the row is done at its precision or its maximum."""
        if self.done:
            return
        self.p_omnibus.append(result[0])
        self.p_pairs.append(result[1])
        self.chunks += 1
        n = self.sims
        self.done = n >= self.max_sims or (
            precision > 0 and float(half_width(self.hits(alpha), n)) <= precision
        )

    def wanted(self, alpha: float, precision: float, most: int) -> int:
        """Chunks to simulate next (at most ``most``): enough for the precision at the power
        seen so far."""
        if self.done:
            return 0
        if precision <= 0:
            target = self.max_sims
        else:
            # All seatings rejecting (or none) needs n with 0.025 ** (1 / n) >= 1 - 2 H.
            floor = math.ceil(math.log(0.025) / math.log1p(-2.0 * min(precision, 0.49)))
            n = self.sims
            p = (self.hits(alpha) + 0.5) / (n + 1.0) if n else 0.5
            target = max(floor, math.ceil(_Z95**2 * p * (1 - p) / precision**2)) if n else floor
            target = min(self.max_sims, max(target, n + 1))
        remaining = max(0, target - self.chunks * self.per_chunk)
        return min(most, max(1, math.ceil(remaining / self.per_chunk)))


def _execute(tasks, design, seed, pool, progress, base: int, total: int):
    """Run chunks on an open executor, one chunk per worker task, results in input order."""

    seatings = sum(m for _, _, m in tasks)

    def report(done: int, count: int) -> None:
        # Every chunk holds about CHUNK_TRIALS trials, so the fraction of chunks done is the
        # fraction of the work done; shown in simulated seatings.
        if progress is not None:
            progress("simulated seatings", base + round(seatings * done / max(count, 1)), total)

    report(0, len(tasks))
    items = [(design, p, c, m, seed) for p, c, m in tasks]
    return pool.map(_run_task, items, progress=report, chunk_size=1)


def power_table(
    design: SeatingDesign,
    participants: Sequence[int],
    *,
    n_sims: int = 1000,
    precision: float | None = None,
    seed: int = 0,
    executor: str = "local",
    jobs: int | None = None,
    dask_processes: bool = True,
    scheduler: str | None = None,
    scheduler_timeout_s: float = 20.0,
    progress: Any = None,
) -> Any:
    """Power of the omnibus test and of each pairwise comparison per participant count.

    Parameters
    ----------
    design : SeatingDesign
        From :func:`seating_design`.
    participants : sequence of int
        Participant counts (each at least 2).
    n_sims : int
        Most simulated seatings per count (every row runs all of them without ``precision``).
    precision : float, optional
        Stop simulating a row once the 95 % Clopper-Pearson interval of its omnibus power has
        a half-width of at most this (``motorlab power`` uses :data:`DEFAULT_PRECISION`);
        None or 0: every row runs ``n_sims`` seatings.  The rule is checked after every chunk
        of seatings, in chunk order, so the table still depends only on the seed.
    seed : int
        The only source of randomness; the same seed gives the same table for any executor
        and any ``jobs``.
    executor : {"local", "dask"}
        A local process pool (``jobs`` processes; 1 runs in this process) or a dask
        ``LocalCluster`` with ``jobs`` single-threaded workers.
    jobs : int, optional
        Worker processes (default: one per core).
    dask_processes : bool
        Dask workers as processes (default) or as threads of this process.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``), whose workers run the
        chunks instead of a ``LocalCluster``; only with ``dask``.
    scheduler_timeout_s : float
        How long to keep trying to reach ``scheduler`` (20 s).
    progress : callable, optional
        ``progress(stage, done, total)`` in simulated seatings; ``total`` is an estimate that
        is revised as the rows' powers become known.

    Returns
    -------
    pandas.DataFrame
        One row per count: ``participants``, ``power`` (omnibus rejection rate at ``alpha``),
        ``ci_low``, ``ci_high`` (95 % Clopper-Pearson interval of the Monte-Carlo estimate),
        then one column per pairwise comparison ``"a vs b"`` (Bonferroni-corrected rejection
        rate), then ``"a vs b ci_low"`` / ``"a vs b ci_high"`` for each, then ``sims``,
        ``half_width`` (of the omnibus interval), ``partial`` (False here), ``failed``
        (studies with a cell that could not be fitted; counted as not rejecting), ``alpha``,
        ``metric``, ``estimator``, ``effect``, ``seating``.

    Raises
    ------
    PowerInterrupted
        On Ctrl-C (KeyboardInterrupt), with the rows simulated so far in its ``table``.
    """
    from motorlab.analysis.executors import open_executor

    check_choice("executor", executor, EXECUTORS)
    if int(n_sims) < 1:
        raise UsageError(f"n_sims: expected a positive count, found {n_sims}")
    if jobs is not None and int(jobs) < 1:
        raise UsageError(f"jobs: expected a positive count, found {jobs}")
    if isinstance(seed, bool) or int(seed) < 0:
        raise UsageError(f"seed: expected a non-negative integer, found {seed!r}")
    precision = 0.0 if precision is None else float(precision)
    if not (math.isfinite(precision) and 0.0 <= precision < 0.5):
        raise UsageError(f"precision: expected a half-width from 0 to 0.5, found {precision!r}")
    counts = [int(p) for p in participants]
    if not counts or min(counts) < 2:
        raise UsageError(f"participants: expected counts of at least 2, found {counts}")
    from motorlab.planning.power_simulation import studies_per_chunk

    rows = [_Row(p, studies_per_chunk(design, p), int(n_sims)) for p in counts]
    cluster = {"processes": dask_processes} if executor == "dask" else None
    try:
        with open_executor(
            executor,
            jobs=jobs,
            scheduler=scheduler,
            cluster_kwargs=cluster,
            connect_timeout_s=scheduler_timeout_s,
        ) as pool:
            most = max(2, ROUND_CHUNKS * pool.workers) if precision > 0 else int(n_sims)
            while not all(r.done for r in rows):
                tasks, owners = [], []
                for r in rows:
                    for c in range(r.chunks, r.chunks + r.wanted(design.alpha, precision, most)):
                        if c * r.per_chunk < r.max_sims:
                            tasks.append((r.participants, c, r.chunk_size(c)))
                            owners.append(r)
                done = sum(r.sims for r in rows)
                total = done + sum(m for _, _, m in tasks)
                results = _execute(tasks, design, int(seed), pool, progress, done, total)
                for r, result in zip(owners, results, strict=True):
                    r.add(result, design.alpha, precision)
    except KeyboardInterrupt:
        raise PowerInterrupted(_table(design, [r for r in rows if r.sims], partial=True)) from None
    return _table(design, rows, partial=False)


def _table(design: SeatingDesign, rows: list[_Row], *, partial: bool) -> Any:
    import pandas as pd

    names = design.pair_names
    out = []
    for r in rows:
        p_omni = np.concatenate(r.p_omnibus)
        p_pairs = np.concatenate(r.p_pairs)
        n = p_omni.size
        hits = int(np.sum(p_omni < design.alpha))
        pair_hits = np.sum(p_pairs < design.alpha, axis=0)
        low, high = clopper_pearson(hits, n)
        pair_low, pair_high = clopper_pearson(pair_hits, n)
        row = {
            "participants": r.participants,
            "power": hits / n,
            "ci_low": float(low),
            "ci_high": float(high),
        }
        row.update({name: pair_hits[j] / n for j, name in enumerate(names)})
        for j, name in enumerate(names):
            row[f"{name} ci_low"] = float(pair_low[j])
            row[f"{name} ci_high"] = float(pair_high[j])
        row.update(
            sims=n,
            half_width=float(high - low) / 2.0,
            partial=bool(partial and not r.done),
            failed=int(np.sum(~np.isfinite(p_omni))),
            alpha=design.alpha,
            metric=design.metric,
            estimator=design.estimator,
            effect=str(design.effect),
            seating=design.seating,
        )
        out.append(row)
    return pd.DataFrame(out)


def plot_power(table: Any, path: Any, *, alpha: float | None = None, title: str = "") -> None:
    """Save power vs participants: the omnibus test with its 95 % band and every pairwise
    comparison, each line named in the legend, with the ``alpha`` line (the rejection rate
    with no effect) and the 80 % line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    if alpha is None:
        alpha = float(table["alpha"].iloc[0]) if "alpha" in table else 0.05
    x = table["participants"].to_numpy()
    pair_cols = [c for c in table.columns if " vs " in c and not c.endswith(("ci_low", "ci_high"))]
    fig, ax = plt.subplots(figsize=(9.0, 4.6), constrained_layout=True)
    colours = plt.get_cmap("tab20")
    for j, col in enumerate(pair_cols):
        ax.plot(x, table[col], color=colours(j % 20), lw=1.0, marker=".", ms=4,
                label=f"{col} (Bonferroni)")  # fmt: skip
    ax.fill_between(x, table["ci_low"], table["ci_high"], color="k", alpha=0.12, lw=0)
    ax.plot(x, table["power"], "o-", color="k", lw=2, label="omnibus rm ANOVA (95 % CI band)")
    ax.axhline(0.8, color="0.4", ls="--", lw=1, label="80 % power")
    ax.axhline(alpha, color="0.4", ls=":", lw=1, label=f"alpha = {alpha:g}")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("participants")
    ax.set_ylabel("power (rejection rate)")
    ax.set_ylim(0, 1.02)
    if title:
        ax.set_title(title)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7, frameon=False)
    fig.savefig(path, dpi=120)
    plt.close(fig)
