"""The stacked least squares of the bootstrap refits (:mod:`motorlab.analysis.statespace_solver`).

Reference: ``scipy.optimize.least_squares`` (``trf``, the tolerances of the fits), run on each
problem alone by :func:`~motorlab.analysis.statespace_fit.fit_once`.  The two cannot agree to
the bit, so the stack is judged by the objective: on every resample its final cost is at most
scipy's times (1 + 1e-9) (or within 1e-12), i.e. it finds the same minimum or a lower one.
The resamples are those of the golden reaching data (``tests/data/golden/reaching/small.json``:
three participants' curves and their group, both models, the gain fitted with the direction
error), and of the same curves with the gain fixed and no error measure.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _reaching_golden import GOLDEN, MODELS, _array

import motorlab.analysis.statespace_bootstrap as boot
import motorlab.analysis.statespace_solver as solver
from motorlab.analysis.statespace import bootstrap_group_state_space, bootstrap_state_space
from motorlab.analysis.statespace_fit import (
    bounds,
    fit_once,
    lsq_result,
    make_problem,
    measure_residuals,
)
from motorlab.analysis.statespace_model import error_inputs, simulate_state_space
from motorlab.errors import AnalysisError

N_BOOT = 16


def _golden_resamples(gain) -> list[tuple]:
    """Every bootstrap's resamples, start and weights, for the golden curves.

    The bootstraps' own refits go to the stack: the resamples are drawn before them and do not
    depend on them (the same to the byte with scipy's refits, which cost six times more), and
    :func:`refits` runs scipy on each resample for the reference."""
    inputs = json.loads(GOLDEN.read_text())["fit_inputs"]
    taken: list[tuple] = []
    own_refits = boot._refits

    def spy(resamples, q0, sd, how):
        taken.append((resamples, q0, sd))
        return own_refits(resamples, q0, sd, "stack")

    people = sorted(inputs)
    boot._refits = spy
    try:
        for index, pid in enumerate(people):
            d = inputs[pid]
            error = _array(d["error"]) if gain == "fit" else None
            for model in MODELS:
                bootstrap_state_space(
                    _array(d["perturbation"]), _array(d["measured"]),
                    clamp=np.array(d["clamped"]), n_boot=N_BOOT, seed=index, model=model,
                    gain=gain, error=error,
                )  # fmt: skip
        wide = {k: np.array([_array(inputs[p][k]) for p in people])
                for k in ("perturbation", "measured", "error")}  # fmt: skip
        for model in MODELS:
            bootstrap_group_state_space(
                wide["perturbation"], wide["measured"],
                clamp=np.array([inputs[p]["clamped"] for p in people]), n_boot=N_BOOT, seed=5,
                model=model, gain=gain, error=wide["error"] if gain == "fit" else None,
            )  # fmt: skip
    finally:
        boot._refits = own_refits
    return taken


@pytest.fixture(scope="module", params=["fit", None], ids=["gain-fitted", "gain-fixed"])
def refits(request):
    """Per bootstrap: its resamples, scipy's solutions and the stack's."""
    out = []
    for resamples, q0, sd in _golden_resamples(request.param):
        ref = [fit_once(p, q0, sd) for p in resamples]
        got = solver.solve_stack(resamples, np.tile(q0[0], (len(resamples), 1)), sd)
        out.append((resamples, sd, ref, got))
    return out


def test_every_refit_ends_at_scipys_minimum_or_lower(refits):
    assert len(refits) == 8  # three participants and the group, two models
    for resamples, _, ref, (_q, cost, stopped) in refits:
        assert stopped.all()
        want = np.array([r.cost for r in ref])
        worse = (cost > want * (1 + 1e-9)) & (cost - want > 1e-12)
        assert not worse.any(), (resamples[0].model, cost[worse], want[worse])


def test_the_cost_reported_is_the_cost_at_the_solution(refits):
    for resamples, sd, _, (q, cost, _) in refits:
        for p, x, c in zip(resamples[:3], q[:3], cost[:3], strict=True):
            r, rz = measure_residuals(p, x)
            sq = np.sum((r / sd[0]) ** 2) + (0.0 if rz is None else np.sum((rz / sd[1]) ** 2))
            assert c == pytest.approx(0.5 * sq, rel=1e-12)


def test_the_well_determined_parameters_equal_scipys_to_1e_6(refits):
    # The one-state model's parameters, and the two-state model's slow retention and gain, are
    # pinned by these curves; the fast process and B_s are not (their minima are flat to the
    # tolerances, and both solvers stop anywhere in that flat: compared by cost above).
    # Where the stack's cost is lower than scipy's by more than 1e-9 it found another,
    # lower, minimum (as on a resample of the group with the gain fixed: 0.1279 against 0.1317):
    # its parameters are another answer, not a less precise one.
    lower = 0
    for resamples, _, ref, (q, cost, _) in refits:
        prob = resamples[0]
        same = cost >= np.array([r.cost for r in ref]) * (1 - 1e-9)
        lower += int((~same).sum())
        rows = np.array([boot._row_at(p, x) for p, x in zip(resamples, q, strict=True)])
        want = np.array([boot._row_at(p, r.x) for p, r in zip(resamples, ref, strict=True)])
        if prob.model == "one-state":
            cols = list(range(rows.shape[1]))
        else:
            cols = [2] + ([4] if prob.gain is None else [])
        np.testing.assert_allclose(rows[same][:, cols], want[same][:, cols], rtol=1e-6, atol=0)
    assert lower <= 2


def test_a_row_from_the_solution_is_the_row_of_its_full_fit():
    f, c, y, err = _design()
    prob = make_problem("two-state", *error_inputs(f, c), y, "fit", err, f)
    res = fit_once(prob, [prob.start((0.99, 0.8, 0.1, 0.1))], (0.05, 0.05))
    assert boot._row_at(prob, res.x) == boot._row(lsq_result(prob, res))


def _design(n=160, seed=3):
    rng = np.random.default_rng(seed)
    f = np.r_[np.zeros(20), np.ones(90), -np.ones(15), np.zeros(35)]
    c = np.zeros(n, bool)
    c[125:] = True
    c[rng.choice(110, 12, replace=False)] = True
    x = simulate_state_space(f, {"a_fast": 0.9, "b_fast": 0.15, "a_slow": 0.99, "b_slow": 0.04},
                             clamp=c)  # fmt: skip
    y = x + rng.normal(0, 0.05, n)
    y[~c & (np.arange(n) % 2 == 0)] = np.nan
    err = 0.5 * (f - x) + rng.normal(0, 0.05, n)
    err[c] = np.nan
    return f, c, y, err


def test_a_slow_retention_pressed_on_its_bound_reaches_it_and_costs_no_more():
    # A learner who forgets nothing in the clamp block: the slow retention goes to its upper
    # bound 1 - 1e-9, which scipy's reflective steps approach and the stack's clip reaches.
    f, c, _, _ = _design()
    x = simulate_state_space(f, {"a_fast": 0.9, "b_fast": 0.15, "a_slow": 1.0, "b_slow": 0.04},
                             clamp=c)  # fmt: skip
    rng = np.random.default_rng(8)
    probs = []
    for _ in range(6):
        y = x + rng.normal(0, 0.01, f.size)
        y[~c & (np.arange(f.size) % 2 == 0)] = np.nan
        probs.append(make_problem("two-state", *error_inputs(f, c), y, None))
    start = probs[0].start((0.99, 0.8, 0.1, 0.1))
    q, cost, stopped = solver.solve_stack(probs, np.tile(start, (6, 1)), (1.0, 1.0))
    ref = [fit_once(p, [start]) for p in probs]
    assert stopped.all()
    high = bounds(probs[0])[1]
    on_bound = q[:, 0] == high[0]  # on the bound itself
    assert on_bound.any()
    assert all(r.x[0] >= high[0] - 1e-12 for r, b in zip(ref, on_bound, strict=True) if b)
    assert np.all(cost <= np.array([r.cost for r in ref]) * (1 + 1e-9))


def test_a_resample_it_gives_up_on_is_refitted_by_scipy(monkeypatch):
    f, c, y, err = _design()
    want = bootstrap_state_space(f, y, clamp=c, n_boot=12, seed=2, gain="fit", error=err,
                                 solver="scipy")  # fmt: skip
    monkeypatch.setattr(solver, "MAX_ITERATIONS", 0)  # gives up on every one
    got = bootstrap_state_space(f, y, clamp=c, n_boot=12, seed=2, gain="fit", error=err)
    assert got.samples.tobytes() == want.samples.tobytes()
    monkeypatch.setattr(solver, "MAX_ITERATIONS", 200)
    stacked = bootstrap_state_space(f, y, clamp=c, n_boot=12, seed=2, gain="fit", error=err)
    assert stacked.samples.tobytes() != want.samples.tobytes()  # the stack did run
    np.testing.assert_allclose(stacked.samples[:, 2], want.samples[:, 2], rtol=1e-6)


def test_a_start_that_is_not_finite_is_given_up_not_returned_as_solved():
    f, c, y, _ = _design()
    prob = make_problem("one-state", *error_inputs(f, c), y, None)
    starts = np.array([[0.95, 0.1], [math.nan, 0.1], [0.99, 0.02]])
    _q, cost, stopped = solver.solve_stack([prob] * 3, starts)
    assert stopped.tolist() == [True, False, True]
    assert np.isfinite(cost[[0, 2]]).all()


def test_problems_of_different_kinds_or_a_start_of_the_wrong_size_are_refused():
    f, c, y, _err = _design()
    one = make_problem("one-state", *error_inputs(f, c), y, None)
    two = make_problem("two-state", *error_inputs(f, c), y, None)
    fitted = make_problem("one-state", *error_inputs(f, c), y, "fit")
    with pytest.raises(ValueError, match="differ"):
        solver.solve_stack([one, two], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="differ"):
        solver.solve_stack([one, fitted], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="shape"):
        solver.solve_stack([one], np.zeros((1, 3)))
    q, cost, stopped = solver.solve_stack([], np.zeros((0, 2)))
    assert q.size == cost.size == stopped.size == 0


@pytest.mark.parametrize("bad", ["scypi", "", ["stack"], None, 1])
def test_an_unknown_solver_is_one_analysis_error(bad):
    f, c, y, _ = _design()
    with pytest.raises(AnalysisError, match="solver: expected one of"):
        bootstrap_state_space(f, y, clamp=c, n_boot=4, solver=bad)
    ys = np.array([y, y])
    with pytest.raises(AnalysisError, match="solver: expected one of"):
        bootstrap_group_state_space(f, ys, clamp=c, n_boot=4, solver=bad)


def test_a_near_miss_is_named():
    f, c, y, _ = _design()
    with pytest.raises(AnalysisError, match="did you mean 'scipy'"):
        bootstrap_state_space(f, y, clamp=c, n_boot=4, solver="scypi")


def test_a_singular_damped_system_refuses_that_step_only():
    a = np.array([np.eye(2), np.zeros((2, 2)), 2 * np.eye(2)])
    b = np.ones((3, 2))
    out = solver._solve(a, b)
    np.testing.assert_array_equal(out[0], [1.0, 1.0])  # numpy's own solve of each
    assert np.isnan(out[1]).all()
    np.testing.assert_array_equal(out[2], [0.5, 0.5])
