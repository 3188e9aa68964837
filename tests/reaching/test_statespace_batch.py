"""Many state-space fits at once (:mod:`motorlab.analysis.statespace_batch`) and the batched
recursion: the same numbers, to the last bit, as the fits and recursions one at a time.

References: :func:`~motorlab.analysis.statespace_model.run_states` (the recursion one
parameter set at a time) and :func:`~motorlab.analysis.statespace_fit.fit_once` run one fit
after the other; and ``statespace_bootstrap_golden.json``, the bootstrap samples the code
wrote before the fits were run together (one resample after the other), for the design and
seeds of :func:`_golden_inputs`.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from motorlab.analysis.statespace import (
    bootstrap_group_state_space,
    bootstrap_state_space,
    simulate_state_space,
)
from motorlab.analysis.statespace_batch import fit_many
from motorlab.analysis.statespace_fit import fit_once, lsq_result, make_problem
from motorlab.analysis.statespace_model import error_inputs, run_states, run_states_batch

GOLDEN = Path(__file__).with_name("statespace_bootstrap_golden.json")


def _golden_inputs():
    rng = np.random.default_rng(7)
    n = 160
    f = np.r_[np.zeros(20), np.ones(90), -np.ones(15), np.zeros(35)]
    c = np.zeros(n, bool)
    c[125:] = True
    c[rng.choice(110, 12, replace=False)] = True
    truth = {"a_fast": 0.9, "b_fast": 0.15, "a_slow": 0.99, "b_slow": 0.04}
    x = simulate_state_space(f, truth, clamp=c)
    y = 0.8 * x + rng.normal(0, 0.05, n)
    y[~c & (np.arange(n) % 2 == 0)] = np.nan
    err = 0.5 * (f - x) + rng.normal(0, 0.05, n)
    err[c] = np.nan
    ys = np.array([x + rng.normal(0, 0.08, n) for _ in range(5)])
    return f, c, y, err, ys


@pytest.mark.parametrize("sensitivities", [False, True])
def test_the_batched_recursion_is_each_row_of_the_single_one_bit_for_bit(sensitivities):
    rng = np.random.default_rng(0)
    r, n = 17, 300
    w = (rng.random((r, n)) > 0.2).astype(float)
    w[3] = rng.random(n)  # a group's fractional weights
    u = rng.choice([0.0, 1.0, -1.0], size=(r, n)) * w
    p = rng.random((r, 4))
    p[5, :2] = 0.0  # the one-state model: the fast process off
    p[6] = [1.2, -0.4, 1.01, 2.0]  # unstable and swapped: no check, same floats
    x0 = rng.normal(size=(r, 2))
    x, jac = run_states_batch(u, w, p, x0, sensitivities)
    for k in range(r):
        xk, jk = run_states(u[k], w[k], tuple(p[k]), tuple(x0[k]), sensitivities)
        assert x[k].tobytes() == xk.tobytes()
        if sensitivities:
            assert jac[k].tobytes() == jk.tobytes()
        else:
            assert jac is None


def _problems(count: int, *, error: bool):
    f, c, y, err, _ = _golden_inputs()
    u, w = error_inputs(f, c)
    rng = np.random.default_rng(3)
    out = []
    for _ in range(count):
        y_b = y + rng.normal(0, 0.05, y.size)
        z_b = err + rng.normal(0, 0.05, y.size) if error else None
        gain = "fit" if error else None
        out.append(make_problem("two-state", u, w, y_b, gain, z_b, f if error else None))
    return out


@pytest.mark.parametrize("error", [False, True])
def test_fits_run_together_equal_the_fits_one_after_the_other(error):
    probs = _problems(30, error=error)  # above the batch's threshold, so batches do run
    starts = [[p.start((0.99, 0.8, 0.1, 0.1))] for p in probs]
    sd = (0.05, 0.07) if error else (1.0, 1.0)
    together = fit_many(probs, starts, sd)
    for prob, start, fit in zip(probs, starts, together, strict=True):
        alone = lsq_result(prob, fit_once(prob, start, sd))
        assert fit.curve.tobytes() == alone.curve.tobytes()
        assert (fit.params, fit.gain, fit.rss, fit.aic) == (
            alone.params, alone.gain, alone.rss, alone.aic,
        )  # fmt: skip


def test_bootstraps_equal_the_samples_written_one_resample_after_the_other():
    # scipy's refits, the path the golden samples were written by (the stacked solver's are
    # compared by their costs: tests/analysis/test_statespace_solver.py)
    golden = json.loads(GOLDEN.read_text())
    f, c, y, err, ys = _golden_inputs()
    got = {
        "participant_two_gain_error": bootstrap_state_space(
            f, y, clamp=c, n_boot=24, seed=11, gain="fit", error=err, solver="scipy"
        ),
        "participant_one_residual": bootstrap_state_space(
            f, y, clamp=c, n_boot=24, seed=12, model="one-state", kind="residual", solver="scipy"
        ),
        "group_two": bootstrap_group_state_space(
            f, ys, clamp=c, n_boot=24, seed=13, solver="scipy"
        ),
    }
    for name, boot in got.items():
        np.testing.assert_allclose(boot.samples, np.array(golden[name]), rtol=1e-12, atol=0)


def test_a_fit_that_fails_fails_the_call_and_leaves_no_thread_waiting():
    probs = _problems(14, error=False)
    starts = [[p.start((0.99, 0.8, 0.1, 0.1))] for p in probs]
    starts[5] = [np.array([0.99, 0.8, 0.1])]  # hostile: a start one value short
    before = threading.active_count()
    with pytest.raises(ValueError):
        fit_many(probs, starts)
    assert threading.active_count() == before
    # and a batch with nothing wrong still runs after it
    assert len(fit_many(probs[:3], starts[:3])) == 3


def test_no_fits_is_no_rows():
    assert fit_many([], []) == []
