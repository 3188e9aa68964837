"""The residuals and Jacobian a least-squares fit hands to scipy are, bit for bit, the formulas
of the model: the recursion's output at the measured trials times the gain minus the measure,
the error line's residuals, each over its sd, and the chain rule through the reparametrisation.

Reference: the formulas written out here with numpy on the full arrays and boolean masks (the
way the fit computed them before it took its indices once per fit), from
:func:`~motorlab.analysis.statespace_model.run_states`.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from motorlab.analysis.statespace_fit import fit_once, make_problem
from motorlab.analysis.statespace_model import error_inputs, run_states


def _reference(prob, q, sd):
    m = 4 if prob.model == "two-state" else 2
    if prob.model == "two-state":
        a_s, r_a, b_f, r_b = (float(v) for v in q[:4])
        p = (r_a * a_s, b_f, a_s, r_b * b_f)
    else:
        p = (0.0, 0.0, float(q[0]), float(q[1]))
    g = float(q[m]) if prob.gain is None else prob.gain
    x, jp = run_states(prob.u, prob.w, p, (0.0, 0.0), True)
    mask = prob.mask
    r = (g * x[mask] - prob.y[mask]) / sd[0]
    if prob.model == "two-state":
        a_s, r_a, b_f, r_b = q[:4]
        dx = jp @ np.array([[r_a, a_s, 0, 0], [0, 0, 1.0, 0], [1.0, 0, 0, 0], [0, 0, r_b, b_f]])
    else:
        dx = jp[:, 2:4]
    cols = [g * dx[mask]] + ([x[mask][:, None]] if prob.gain is None else [])
    if not prob.has_error:
        return r, np.column_stack(cols) / sd[0]
    zm = prob.zmask
    scale, offset = float(q[-2]), float(q[-1])
    rz = (scale * (prob.fe[zm] - x[zm]) + offset - prob.z[zm]) / sd[1]
    top = np.column_stack([*cols, np.zeros((int(mask.sum()), 2))]) / sd[0]
    ez = [-scale * dx[zm]] + ([np.zeros((int(zm.sum()), 1))] if prob.gain is None else [])
    ez += [(prob.fe[zm] - x[zm])[:, None], np.ones((int(zm.sum()), 1))]
    return np.concatenate([r, rz]), np.vstack([top, np.column_stack(ez) / sd[1]])


def _problems():
    rng = np.random.default_rng(5)
    n = 90
    f = np.r_[np.zeros(10), np.ones(50), -np.ones(8), np.zeros(22)]
    c = np.zeros(n, bool)
    c[68:] = True
    c[rng.choice(60, 9, replace=False)] = True
    u, w = error_inputs(f, c)
    y = rng.normal(0.3, 0.2, n)
    y[~c & (rng.random(n) < 0.6)] = np.nan
    z = np.where(c, np.nan, rng.normal(0.2, 0.1, n))
    w_group = w.copy()
    w_group[20:40] = 0.75  # a group's fractional weights
    out = []
    for model in ("two-state", "one-state"):
        out.append(make_problem(model, u, w, y, None))
        out.append(make_problem(model, u, w, y, "fit"))
        out.append(make_problem(model, u, w, y, 0.8, z, f))
        out.append(make_problem(model, u, w, y, "fit", z, f))
        out.append(make_problem(model, u * w_group, w_group, y, "fit", z, f))
    return out


@pytest.mark.parametrize("index", range(10))
def test_the_callbacks_equal_the_model_formulas_to_the_last_bit(index, monkeypatch):
    prob = _problems()[index]
    seen = {}

    def spy(fun, x0, jac=None, **kwargs):
        seen["fun"], seen["jac"] = fun, jac
        return scipy.optimize.OptimizeResult(x=x0, cost=0.0, success=True)

    monkeypatch.setattr(scipy.optimize, "least_squares", spy)
    sd = (0.37, 1.9)
    rng = np.random.default_rng(index)
    q0 = prob.start(rng.uniform(0.05, 0.95, 4 if prob.model == "two-state" else 2), 1.3)
    fit_once(prob, [q0], sd)
    for q in (q0, np.clip(q0 + rng.normal(0, 0.01, q0.size), 1e-9, None)):
        r_ref, j_ref = _reference(prob, q, sd)
        r, j = seen["fun"](q), seen["jac"](q)
        assert r.shape == r_ref.shape and r.tobytes() == r_ref.tobytes()
        assert j.shape == j_ref.shape and j.tobytes() == j_ref.tobytes()
