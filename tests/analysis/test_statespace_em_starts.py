"""EM's starts: on a sparse design with state noise, EM must end at least as high as the
likelihood at the true parameters.

The learner is the first of the recovery benchmark's case ``albert`` (benchmarks/
statespace_em.py): the rates and noise of the Shadmehr lab's EM toolbox tutorial (v1.1,
tutorial.m, PART 2: a_s 0.985, a_f 0.556, b_s 0.097, b_f 0.213, sigma_x^2 1.694 deg^2,
sigma_u^2 1.037 deg^2 with a 30 deg perturbation), on its own compiled schedule of the
shipped spontaneous-recovery design, measured on channel trials only.  The reference
likelihood is the Kalman filter's at the true parameters, which
``test_statespace_em.py`` checks against the dense Gaussian of the whole series.  Started
from the least-squares fit alone, EM ended at ln L 288.33, below the 289.33 of the truth
(a local maximum); with the grid starts it ends at 292.1.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from motorlab.analysis.statespace import fit_state_space
from motorlab.analysis.statespace_em import kalman_smoother, simulate_noisy_state_space
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.learner import (
    error_clamped,
    exposure_perturbation,
    perturbation_size,
)
from motorlab.tasks.reaching.schedule import compile_reaching_schedule

PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "reaching-spontaneous-recovery.yaml"
TRUTH = {"a_fast": 0.556, "b_fast": 0.213, "a_slow": 0.985, "b_slow": 0.097}
Q = 1.694 / 30.0**2
R = 1.037 / 30.0**2


def _learner():
    plan = compile_reaching_schedule(load_protocol(PROTOCOL, task="reaching"), "r000")
    exposure = exposure_perturbation(plan.trials)
    f = np.array([perturbation_size(t, exposure) for t in plan.trials])
    clamp = np.array([error_clamped(t) for t in plan.trials])
    # The benchmark's generator for learner 0, case albert, spontaneous-recovery, rates albert.
    rng = np.random.default_rng([0, 0, 0, 2, 2])
    _, y = simulate_noisy_state_space(f, TRUTH, q=Q, r=R, seed=rng, clamp=clamp)
    return f, np.where(clamp, y, np.nan), clamp


def test_em_ends_no_lower_than_the_likelihood_at_the_true_parameters():
    f, y, clamp = _learner()
    at_truth = kalman_smoother(f, y, TRUTH, q=Q, r=R, clamp=clamp).log_likelihood
    fit = fit_state_space(f, y, clamp=clamp, method="em")
    assert math.isfinite(at_truth)
    assert fit.log_likelihood >= at_truth
    # EM's maximum is a maximum: no point on a small grid around it is higher.
    base = fit.params
    for name in TRUTH:
        for step in (0.98, 1.02):
            moved = {**base, name: base[name] * step}
            if not (moved["a_fast"] < moved["a_slow"] < 1 and moved["b_slow"] < moved["b_fast"]):
                continue
            ll = kalman_smoother(f, y, moved, q=fit.q, r=fit.r, clamp=clamp).log_likelihood
            assert ll <= fit.log_likelihood + 1e-6


def test_an_extrapolated_step_that_zeroes_every_state_is_dropped_without_a_warning():
    # A one-state learner with state noise on the curl-channel design, fitted as the reaching
    # analysis fits (channel trials and the direction error): participant 77 of the selection
    # benchmark's case reaching-curl-channel/state, one-state truth (benchmarks/
    # statespace_em.py, seed 0; its inputs saved, since the direction error needs the reach
    # simulation).  One of EM's SQUAREM extrapolations underflowed a rate and the state noise to
    # 0, every smoothed state was 0 and the gain's update divided 0 by 0: numpy printed two
    # RuntimeWarnings into the analysis' output.  The step is dropped (its likelihood is NaN) as
    # before, silently; the fit is the one the code gave before the change (ln L
    # 713.3467593120056 after 582 EM steps, here to 1e-9: another CPU may round otherwise).
    data = np.load(Path(__file__).resolve().parents[1] / "data/em-extrapolated-zero-states.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = fit_state_space(
            data["perturbation"], data["measured"], clamp=data["clamp"], gain="fit",
            error=data["error"], method="em",
        )  # fmt: skip
    assert math.isclose(fit.log_likelihood, 713.3467593120056, rel_tol=1e-9, abs_tol=0.0)
