"""One chunk of simulated seatings: drawn, synthesised, tracked, fitted and tested at once.

Everything is vectorised across trials and simulated studies (:mod:`.power` describes the
method and the seeding of chunks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motorlab.analysis.adaptation import fit_adaptation_rows
from motorlab.analysis.frequency import track_frequency_rows
from motorlab.analysis.repetitions import average_stacked
from motorlab.analysis.stats import paired_ttests_rows, rm_anova_rows
from motorlab.devices.phenomenological import (
    draw_catch_trials,
    draw_participant_effects,
    draw_system_effects,
    generate,
)
from motorlab.planning.power_design import SeatingDesign

__all__ = [
    "BLOCK_TRIALS",
    "CHUNK_TRIALS",
    "ChunkResult",
    "chunk_rng",
    "simulate_chunk",
    "studies_per_chunk",
    "track_batch",
]

#: Trials per chunk of studies (bounds the working set to about 0.3 GB whatever the design).
CHUNK_TRIALS = 4096
#: Trials synthesised and tracked at a time within a chunk: a few MB per array, so the
#: temporaries stay in cache and are not fresh (page-faulting) allocations every time.
BLOCK_TRIALS = 256


@dataclass(frozen=True)
class ChunkResult:
    """Test results of a chunk of simulated studies.

    ``p_omnibus`` (studies,), ``p_pairs`` (studies, pairs; Bonferroni-corrected), NaN where a
    study had a cell that could not be fitted; ``values`` (studies, participants, levels) the
    metric per participant and level.
    """

    p_omnibus: np.ndarray
    p_pairs: np.ndarray
    values: np.ndarray


def track_batch(design: SeatingDesign, x1_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Track the frequency of rows of ``x1_m`` with the design's estimator, from the L0 window on."""
    return track_frequency_rows(
        x1_m, design.rate_hz, method=design.estimator, t_min_s=design.settings.l0_window_s[0]
    )


def simulate_chunk(
    design: SeatingDesign, n_participants: int, n_studies: int, rng: np.random.Generator
) -> ChunkResult:
    """Simulate and analyse ``n_studies`` whole seatings of ``n_participants`` each.

    Draw order (all from ``rng``): participant effects of studies x participants, their
    participant x system effects, the catch trials (studies x participants, levels,
    repetitions), then the trial noise; then synthesis at 50 Hz, tracking, averaging over the
    repetitions, the fit per participant and level, and the tests.
    """
    params = design.params
    n_p = int(n_studies) * int(n_participants)
    n_l, n_r = len(design.levels), design.n_repetitions
    people = draw_participant_effects(params, rng, n_p)
    per_system = draw_system_effects(params, rng, n_p, n_l)
    batch = draw_catch_trials(
        params,
        people,
        per_system,
        design.start_system,
        design.systems,
        n_r,
        rng,
        switch_time_s=design.switch_time_s,
    )
    t_track = None
    ridges = None
    for rows, x1, _ in generate(
        batch,
        params,
        rng,
        duration_s=design.duration_s,
        rate_hz=design.rate_hz,
        chunk_trials=BLOCK_TRIALS,
    ):
        t_track, f = track_batch(design, x1)
        if ridges is None:
            ridges = np.empty((batch.size, t_track.size))
        ridges[rows] = f
    mean = average_stacked(ridges.reshape(n_p * n_l, n_r, -1))
    fit = fit_adaptation_rows(
        t_track,
        mean,
        t_catch_s=design.settings.switch_time_s,
        l0_window_s=design.settings.l0_window_s,
    )
    metric = fit.tau_per_s if design.metric == "tau" else fit.linf_hz
    values = metric.reshape(int(n_studies), int(n_participants), n_l)
    ok = np.isfinite(values).all(axis=(1, 2))
    p_omni = np.full(values.shape[0], np.nan)
    p_pairs = np.full((values.shape[0], len(design.pairs)), np.nan)
    if ok.any():
        anova = rm_anova_rows(values[ok])
        p_omni[ok] = anova["p_gg"] if design.correction == "gg" else anova["p_unc"]
        p_pairs[ok] = paired_ttests_rows(values[ok])["p_bonf"]
    return ChunkResult(p_omnibus=p_omni, p_pairs=p_pairs, values=values)


def chunk_rng(seed: int, n_participants: int, chunk: int) -> np.random.Generator:
    """The Generator of chunk ``chunk`` at ``n_participants``: keyed by index, never by worker."""
    per_count = np.random.SeedSequence(int(seed), spawn_key=(int(n_participants),))
    return np.random.default_rng(per_count.spawn(int(chunk) + 1)[int(chunk)])


def studies_per_chunk(design: SeatingDesign, n_participants: int) -> int:
    """Whole studies per chunk: as many as fit in ``CHUNK_TRIALS`` trials (at least one)."""
    return max(1, CHUNK_TRIALS // (int(n_participants) * design.trials_per_participant))
