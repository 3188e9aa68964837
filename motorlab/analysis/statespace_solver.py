"""Least squares of a stack of state-space problems at once: one Levenberg-Marquardt loop.

A bootstrap refits the model to a few hundred resamples of one curve.  Run one
``scipy.optimize.least_squares`` per resample and each iteration costs about 0.7 ms of Python
around the arithmetic (the scaled Jacobian's SVD, the trust-region solve, the reflective
step), some 2,900 iterations a participant.  :func:`solve_stack` takes every resample's
iteration at once instead: the residuals and Jacobians of all problems from one batched
recursion (:func:`~.statespace_model.run_states_batch`, the same floats as the single one),
their normal equations ``J'J`` and gradients ``J'r`` as stacked products, each problem's damped
step from its own ``k x k`` system, and each problem's acceptance, damping and stopping
masked on its own.  Problems that have stopped leave the stack, so the later iterations run
on the few that still move.

The method is Levenberg-Marquardt in the variables scaled by the Jacobian's column norms (as
``x_scale="jac"`` scales them; the norms only grow, as MINPACK keeps them), with Nielsen's
update of the damping (H. B. Nielsen, 1999, "Damping parameter in Marquardt's method",
IMM-REP-1999-05, eq. 2.6), and the box by projection: a variable on its bound whose gradient
points out of the box is held there for the step, and every trial point is clipped into the
box (so a bound is reached exactly, where scipy's reflective steps only approach it).  It
stops by scipy's tests with the same tolerances (relative reduction, step and scaled
gradient).  Its floats cannot equal scipy's; what it must equal is the minimum: the caller
keeps scipy for any problem that did not stop within :data:`MAX_ITERATIONS`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motorlab.analysis.statespace_fit import Problem, bounds
from motorlab.analysis.statespace_model import MODELS, run_states_batch

__all__ = ["MAX_ITERATIONS", "solve_stack"]

#: Iterations before a problem is given up (and left to scipy by the caller).
MAX_ITERATIONS = 200
#: scipy's ``ftol``, ``xtol`` and ``gtol`` as the fits pass them (``statespace_fit._LSQ``).
_FTOL = _XTOL = _GTOL = 1e-12
#: The first damping, relative to the scaled normal equations' unit diagonal: the refits
#: start at the fit of the data, near each resample's minimum, where Gauss-Newton steps fit.
_LAMBDA0 = 1e-3
#: A step is taken when the actual reduction is at least this share of the predicted one.
_ACCEPT = 1e-4


class _Stack:
    """The problems' data as arrays of one shape (R, N): measured values 0 where unmeasured,
    with 0/1 masks, so every problem's residual vector has the same 2N (or N) rows."""

    def __init__(self, problems: Sequence[Problem], sd: tuple[float, float]) -> None:
        first = problems[0]
        self.model = first.model
        self.m = len(MODELS[first.model])
        self.k = first.k
        self.fit_gain = first.gain is None
        self.has_error = first.has_error
        for p in problems:
            if (p.model, p.gain is None, p.has_error, p.u.size) != (
                self.model, self.fit_gain, self.has_error, first.u.size,
            ):  # fmt: skip
                raise ValueError("solve_stack: the problems differ in model, gain or trials")
        self.gains = np.array([1.0 if p.gain is None else p.gain for p in problems])
        self.u = np.array([p.u for p in problems], dtype=float)
        self.w = np.array([p.w for p in problems], dtype=float)
        # Only the trials some problem measures (all of a participant's resamples measure
        # the same ones; a group's resamples differ), each problem's others weighted 0.
        mask = np.array([p.mask for p in problems])
        self.mi = np.flatnonzero(mask.any(axis=0))
        mask = mask[:, self.mi]
        self.mk = mask / float(sd[0])
        self.y = np.where(mask, np.array([p.y[self.mi] for p in problems]), 0.0)
        if self.has_error:
            zmask = np.array([p.zmask for p in problems])
            self.zi = np.flatnonzero(zmask.any(axis=0))
            zmask = zmask[:, self.zi]
            self.zk = zmask / float(sd[1])
            self.z = np.where(zmask, np.array([p.z[self.zi] for p in problems]), 0.0)
            self.fe = np.where(zmask, np.array([p.fe[self.zi] for p in problems]), 0.0)

    def states(self, rows: NDArray[np.intp], p: NDArray[np.float64]):
        """The recursion with its sensitivities for ``rows`` at the parameters ``p`` (R, 4)."""
        return run_states_batch(self.u[rows], self.w[rows], p, np.zeros((rows.size, 2)), True)

    def evaluate(self, rows: NDArray[np.intp], q: NDArray[np.float64]):
        """Half the sum of squares, the gradient ``J'r`` and ``J'J`` of ``rows`` at ``q``."""
        m, n_rows = self.m, rows.size
        if self.model == "two-state":
            a_s, r_a, b_f, r_b = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
            p = np.stack([r_a * a_s, b_f, a_s, r_b * b_f], axis=1)
        else:
            p = np.zeros((n_rows, 4))
            p[:, 2:] = q[:, :2]
        x, jp = self.states(rows, p)
        g = q[:, m] if self.fit_gain else self.gains[rows]
        # J has a block per measure: the measured trials' columns are the model's q (times g)
        # and the gain, the error measure's the model's q (times -scale) and its line.  Each
        # block is built once without those factors; J'J and J'r take them afterwards.
        xm = x[:, self.mi]
        res = self.mk[rows] * (g[:, None] * xm - self.y[rows])
        top = self._block(self.mk[rows], self._dq(jp[:, self.mi], q), xm if self.fit_gain else None)
        factor = np.ones((n_rows, top.shape[2]))
        factor[:, :m] = g[:, None]
        cost = 0.5 * np.einsum("ij,ij->i", res, res)
        grad = np.zeros((n_rows, self.k))
        hess = np.zeros((n_rows, self.k, self.k))
        self._add(grad, hess, top, res, factor, np.arange(top.shape[2]))
        if self.has_error:
            zk, scale, offset = self.zk[rows], q[:, -2], q[:, -1]
            gap = self.fe[rows] - x[:, self.zi]
            res = zk * (scale[:, None] * gap + offset[:, None] - self.z[rows])
            bottom = self._block(zk, self._dq(jp[:, self.zi], q), gap, zk)
            factor = np.ones((n_rows, m + 2))
            factor[:, :m] = -scale[:, None]
            cost += 0.5 * np.einsum("ij,ij->i", res, res)
            cols = np.r_[np.arange(m), self.k - 2, self.k - 1]
            self._add(grad, hess, bottom, res, factor, cols)
        return cost, grad, hess

    def _dq(self, jp: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """d x / d(the model's q) from d x / d(A_f, B_f, A_s, B_s), on the trials of ``jp``."""
        if self.model != "two-state":
            return jp[..., 2:4]
        a_s, r_a, b_f, r_b = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        # Rows d(A_f, B_f, A_s, B_s), columns d(A_s, A_f/A_s, B_f, B_s/B_f), as fit_once's.
        dp_dq = np.zeros((q.shape[0], 4, 4))
        dp_dq[:, 0, 0], dp_dq[:, 0, 1], dp_dq[:, 1, 2], dp_dq[:, 2, 0] = r_a, a_s, 1.0, 1.0
        dp_dq[:, 3, 2], dp_dq[:, 3, 3] = r_b, b_f
        return jp @ dp_dq

    @staticmethod
    def _block(weight, dx, *columns) -> NDArray[np.float64]:
        """One measure's block of J without its factors: ``weight`` times d x / dq, then
        ``weight`` times each further column (None: no column)."""
        extra = [c for c in columns if c is not None]
        out = np.empty((*dx.shape[:2], dx.shape[2] + len(extra)))
        np.multiply(weight[..., None], dx, out=out[..., : dx.shape[2]])
        for i, column in enumerate(extra, start=dx.shape[2]):
            out[..., i] = column if column is weight else weight * column
        return out

    @staticmethod
    def _add(grad, hess, block, res, factor, cols) -> None:
        """Add a block's ``J'r`` and ``J'J`` (its columns times ``factor``) at ``cols``."""
        bt = block.transpose(0, 2, 1)
        grad[:, cols] += np.matmul(bt, res[..., None])[..., 0] * factor
        hess[:, cols[:, None], cols] += (
            np.matmul(bt, block) * factor[:, :, None] * factor[:, None, :]
        )


def _finite(cost, grad, hess) -> NDArray[np.bool_]:
    return np.isfinite(cost) & np.isfinite(grad).all(axis=1) & np.isfinite(hess).all(axis=(1, 2))


def _solve(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each ``a[i] x = b[i]``; a system numpy finds singular gets NaN, a step that will be
    refused (its damping then grows), so one problem cannot stop the stack."""
    try:
        return np.linalg.solve(a, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(b.shape, np.nan)
        for i in range(b.shape[0]):
            try:
                out[i] = np.linalg.solve(a[i], b[i])
            except np.linalg.LinAlgError:
                pass
        return out


def solve_stack(
    problems: Sequence[Problem],
    starts: NDArray[np.float64],
    sd: tuple[float, float] = (1.0, 1.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The least-squares solution of every problem from its start, all iterated together.

    Parameters
    ----------
    problems : sequence of Problem
        Fits of one model, with the gain fixed or fitted alike, all with or all without an
        error measure, on schedules of one length (their masks and schedules may differ).
    starts : ndarray, shape (R, k)
        Each problem's start (its optimiser vector, as :meth:`Problem.start` makes it).
    sd : (float, float)
        The weights: the measured trials' residuals over ``sd[0]``, the error measure's over
        ``sd[1]`` (as :func:`~.statespace_fit.fit_once` takes them).

    Returns
    -------
    q : ndarray, shape (R, k)
        Each problem's solution (the optimiser's vector).
    cost : ndarray, shape (R,)
        Half the weighted sum of squares there (scipy's ``cost``).
    stopped : ndarray of bool, shape (R,)
        True where a stopping test was met within :data:`MAX_ITERATIONS`; False where the
        problem was given up or its residuals were not finite (its ``q`` is then the last
        point reached, for the caller to refit another way).
    """
    n_probs = len(problems)
    if n_probs == 0:
        return np.empty((0, 0)), np.empty(0), np.empty(0, bool)
    stack = _Stack(problems, sd)
    q = np.array(starts, dtype=float)
    if q.shape != (n_probs, stack.k):
        raise ValueError(f"solve_stack: starts of shape {q.shape}, expected {(n_probs, stack.k)}")
    low, high = bounds(problems[0])
    q = np.clip(q, low, high)
    every = np.arange(n_probs)
    cost, grad, hess = stack.evaluate(every, q)
    lam = np.full(n_probs, _LAMBDA0)
    nu = np.full(n_probs, 2.0)
    scale = np.zeros((n_probs, stack.k))
    stopped = np.zeros(n_probs, bool)
    live = _finite(cost, grad, hess)
    eye = np.eye(stack.k)
    for _ in range(MAX_ITERATIONS):
        rows = np.flatnonzero(live & ~stopped)
        if rows.size == 0:
            break
        qa, ga, ha = q[rows], grad[rows], hess[rows]
        scale[rows] = np.maximum(scale[rows], np.sqrt(np.diagonal(ha, axis1=1, axis2=2)))
        d = np.where(scale[rows] > 0, scale[rows], 1.0)
        # Held on its bound: a variable there whose descent direction leaves the box.
        free = ~(((qa <= low) & (ga > 0)) | ((qa >= high) & (ga < 0)))
        gs = np.where(free, ga / d, 0.0)
        at_gtol = np.max(np.abs(gs), axis=1) < _GTOL
        hs = ha / (d[:, :, None] * d[:, None, :]) * (free[:, :, None] & free[:, None, :])
        step = _solve(hs + lam[rows, None, None] * eye, -gs) / d
        trial = np.clip(qa + step, low, high)
        step = trial - qa
        predicted = -(np.einsum("ij,ij->i", ga, step)
                      + 0.5 * np.einsum("ij,ijk,ik->i", step, ha, step))  # fmt: skip
        c_t, g_t, h_t = stack.evaluate(rows, trial)
        finite = _finite(c_t, g_t, h_t)
        actual = cost[rows] - c_t
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(predicted > 0, actual / predicted, -1.0)
        take = finite & (actual > 0) & (ratio > _ACCEPT)
        step_norm = np.linalg.norm(step, axis=1)
        small_step = step_norm < _XTOL * (_XTOL + np.linalg.norm(qa, axis=1))
        small_fall = take & (actual < _FTOL * cost[rows]) & (ratio > 0.25)
        # Nielsen's damping: shrink by up to three after a good step, double (then quadruple,
        # ...) after each refused one.
        lam[rows] = np.where(
            take, lam[rows] * np.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3),
            lam[rows] * nu[rows],
        )  # fmt: skip
        nu[rows] = np.where(take, 2.0, 2.0 * nu[rows])
        kept = rows[take]
        q[kept], cost[kept], grad[kept], hess[kept] = trial[take], c_t[take], g_t[take], h_t[take]
        stopped[rows] = at_gtol | small_step | small_fall
    return q, cost, stopped & live
