"""Analysis: frequency tracking, adaptation fits, metrics and statistics (pure functions).

The names below are loaded on first use, so importing :mod:`motorlab.analysis` (for example
from the session, for :func:`trial_frequency`) does not pull in pandas or statsmodels.
"""

from __future__ import annotations

from motorlab._util import lazy_exports

_EXPORTS = {
    "analyze_study": "batch",
    "AnalysisOptions": "batch",
    "TrialMeta": "session_work",
    "write_results": "results",
    "read_record": "results",
    "AnalysisRecord": "results",
    "StudyResults": "results",
    "SeatingSettings": "settings",
    "seating_settings": "settings",
    "study_settings": "settings",
    "L0_SPAN_S": "settings",
    "Metric": "metrics",
    "METRICS": "metrics",
    "metric": "metrics",
    "track_frequency_rows": "frequency",
    "frequency_response": "periodic_response",
    "fit_adaptation_mixtures": "bootstrap",
    "fit_adaptation_rows": "adaptation",
    "AdaptationFits": "adaptation",
    "average_stacked": "repetitions",
    "rm_anova_rows": "stats",
    "paired_ttests_rows": "stats",
    "decimate": "frequency",
    "track_frequency": "frequency",
    "trial_frequency": "frequency",
    "learning_verdict": "frequency",
    "adaptation_curve": "adaptation",
    "AdaptationFit": "adaptation",
    "fit_adaptation": "adaptation",
    "stack_repetitions": "repetitions",
    "average_repetitions": "repetitions",
    "bootstrap_fits": "bootstrap",
    "bootstrap_fit_ci": "bootstrap",
    "steady_state_error": "metrics",
    "within_jnd": "metrics",
    "mechanical_power": "metrics",
    "rm_anova": "stats",
    "pairwise_ttests": "stats",
    "mixed_model_omnibus": "stats",
    "omnibus": "stats",
    "catch_trial": "synthetic",
    "SyntheticTrial": "synthetic",
    "estimator_accuracy": "synthetic",
    "simulate_state_space": "statespace",
    "fit_state_space": "statespace",
    "bootstrap_state_space": "statespace",
    "bootstrap_group_state_space": "statespace",
    "StateSpaceFit": "statespace",
    "StateSpaceBootstrap": "statespace",
    "StateSpaceEMFit": "statespace_em",
    "kalman_smoother": "statespace_em",
    "simulate_noisy_state_space": "statespace_em",
    "ModelComparison": "statespace_checks",
    "compare_state_space_models": "statespace_checks",
    "compare_group_state_space_models": "statespace_checks",
    "diagnose_state_space_fit": "statespace_checks",
    "diagnose_group_state_space_fit": "statespace_checks",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
