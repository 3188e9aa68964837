"""Discrete-time simulation of a virtual system driven by the hand, per step or per trial.

State z = (x2, x2'), input u = (x1, x1').  Sample n is at t_n = n / rate_hz.  Between samples
the hand input is taken as linear (first-order hold), so one step is exact for piecewise-linear
input and needs only the inputs at n-1 and n:

    z_n = Phi z_{n-1} + P u_{n-1} + Q u_n

with Phi, P, Q read off the matrix exponential of the augmented system (state, input, input
slope).  The system active at sample n governs (t_{n-1}, t_n] and the outputs x2'' and F at n;
a switch carries (x2, x2') over and lets the force jump.  ``method="euler"`` is the source's
explicit Euler, x2 += dt x2'_{n-1}; x2' += dt x2''_{n-1}, which has the same form with
Phi = I + A dt, P = B dt, Q = 0 (x2''_{n-1} evaluated with the system active at n).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from motorlab.engine.system import VirtualSystem
from motorlab.errors import EngineError, did_you_mean

__all__ = ["METHODS", "SimulationResult", "Simulator", "simulate", "step_coefficients"]

METHODS = ("exact", "euler")

# Systems whose damping ratio is below this are run through their complex mode in `simulate`
# (accurate for lightly damped poles near z = 1); heavier damping uses the direct form, whose
# rounding no longer accumulates over many oscillations.
_MODAL_ZETA_MAX = 0.9


def _check_method(method: Any) -> str:
    if method not in METHODS:
        raise EngineError(
            f"method must be one of {', '.join(METHODS)}, found {method!r}"
            + did_you_mean(method, METHODS)
        )
    return method


def _check_rate(rate_hz: Any) -> float:
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, numbers.Real):
        raise EngineError(f"rate_hz must be a number > 0, found {rate_hz!r}")
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise EngineError(f"rate_hz must be finite and > 0, found {rate_hz!r}")
    return rate


def _check_system(system: Any, where: str) -> VirtualSystem:
    if not isinstance(system, VirtualSystem):
        raise EngineError(f"{where} must be a VirtualSystem, found {type(system).__name__}")
    return system


@lru_cache(maxsize=512)
def step_coefficients(m: float, b: float, k: float, G: float, dt: float, method: str) -> tuple:
    """The engine's one-tick recursion for a system at step ``dt`` with ``method``: (p11, p12,
    p21, p22, a11, a12, a21, a22, c11, c12, c21, c22) as Python floats, where

    z_n = [[p11, p12], [p21, p22]] z_{n-1} + [[a11, a12], [a21, a22]] u_{n-1}
          + [[c11, c12], [c21, c22]] u_n.
    """
    A = np.array([[0.0, 1.0], [-k / m, -b / m]])
    B = np.array([[0.0, 0.0], [G * k / m, G * b / m]])
    if method == "euler":
        phi = np.eye(2) + A * dt
        prev = B * dt
        cur = np.zeros((2, 2))
    else:
        from scipy.linalg import expm  # lazy: keep `import motorlab.engine` free of scipy

        # d/dt (z, u, du) = [[A, B, 0], [0, 0, I/dt], [0, 0, 0]] (z, u, du), du = u_n - u_{n-1}
        aug = np.zeros((6, 6))
        aug[:2, :2] = A * dt
        aug[:2, 2:4] = B * dt
        aug[2:4, 4:6] = np.eye(2)
        e = expm(aug)
        phi = e[:2, :2]
        gamma_hold = e[:2, 2:4]  # response to a held input u_{n-1}
        gamma_ramp = e[:2, 4:6]  # response to the ramp (u_n - u_{n-1}) t / dt
        prev = gamma_hold - gamma_ramp
        cur = gamma_ramp
    return tuple(float(v) for mat in (phi, prev, cur) for v in mat.ravel())


class Simulator:
    """Per-step simulation for a real-time loop: floats in, floats out, no numpy per step.

    Parameters
    ----------
    system : VirtualSystem
        The system active from the first step on.
    rate_hz : float
        Sample rate in Hz (the haptic loop rate, e.g. 500 or 1000).
    method : {"exact", "euler"}
        First-order-hold exact discretisation, or the source's explicit Euler.

    Notes
    -----
    The simulator starts at rest (x2 = x2' = x1 = x1' = 0).  Each :meth:`step` advances one
    sample with the system active at that sample: to switch at sample s, call
    :meth:`set_system` before the step that delivers sample s.  Discrete coefficients are
    cached per (system parameters, rate, method), so switching back and forth costs a
    dictionary look-up.  :meth:`step` does not validate its inputs (it is the hot path).
    """

    __slots__ = ("_c", "_dt", "_method", "_rate_hz", "_system", "_v1", "_v2", "_x1", "_x2")

    def __init__(self, system: VirtualSystem, rate_hz: float, *, method: str = "exact") -> None:
        self._rate_hz = _check_rate(rate_hz)
        self._dt = 1.0 / self._rate_hz
        self._method = _check_method(method)
        self._x2 = self._v2 = self._x1 = self._v1 = 0.0
        self.set_system(system)

    @property
    def system(self) -> VirtualSystem:
        """The system active at the next step."""
        return self._system

    @property
    def rate_hz(self) -> float:
        """Sample rate in Hz."""
        return self._rate_hz

    @property
    def method(self) -> str:
        """``"exact"`` or ``"euler"``."""
        return self._method

    def set_system(self, system: VirtualSystem) -> None:
        """Make ``system`` govern the next step and its outputs; the state (x2, x2') is kept."""
        system = _check_system(system, "system")
        s = system
        self._c = (
            *step_coefficients(s.m, s.b, s.k, s.G, self._dt, self._method),
            s.m,
            s.b,
            s.k,
            s.G,
        )
        self._system = system

    def reset(
        self, x2: float = 0.0, v2: float = 0.0, x1: float = 0.0, v1: float = 0.0
    ) -> tuple[float, float, float, float]:
        """Set the state at the current sample (block 2 and hand), e.g. rest at a trial start.

        Parameters
        ----------
        x2, v2 : float
            Block 2 position (m) and velocity (m/s).
        x1, v1 : float
            Hand position (m) and velocity (m/s) at this sample.

        Returns
        -------
        tuple of float
            ``(x2, v2, a2, force)`` at this sample under the active system (m, m/s, m/s^2, N).
        """
        for name, value in (("x2", x2), ("v2", v2), ("x1", x1), ("v1", v1)):
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise EngineError(f"reset: {name} must be a finite number, found {value!r}")
            if not math.isfinite(value):
                raise EngineError(f"reset: {name} must be finite, found {value!r}")
        self._x2, self._v2, self._x1, self._v1 = float(x2), float(v2), float(x1), float(v1)
        m, b, k, G = self._c[12:]
        x2, v2, x1, v1 = self._x2, self._v2, self._x1, self._v1
        a2 = (G * (b * v1 + k * x1) - b * v2 - k * x2) / m
        force = b * (v2 - G * v1) + k * (x2 - G * x1)
        return x2, v2, a2, force

    def step(self, x1: float, v1: float) -> tuple[float, float, float, float]:
        """Advance one sample with the hand at ``x1`` (m) moving at ``v1`` (m/s).

        Returns
        -------
        tuple of float
            ``(x2, v2, a2, force)`` at the new sample: block 2 position (m), velocity (m/s),
            acceleration (m/s^2) and the force to render on the hand (N, = -m a2).
        """
        p11, p12, p21, p22, a11, a12, a21, a22, c11, c12, c21, c22, m, b, k, G = self._c
        x2 = self._x2
        v2 = self._v2
        x1p = self._x1
        v1p = self._v1
        # Same operation order as `simulate`, so the two agree to rounding.
        nx2 = (p11 * x2 + p12 * v2) + (a11 * x1p + a12 * v1p + c11 * x1 + c12 * v1)
        nv2 = (p21 * x2 + p22 * v2) + (a21 * x1p + a22 * v1p + c21 * x1 + c22 * v1)
        self._x2 = nx2
        self._v2 = nv2
        self._x1 = x1
        self._v1 = v1
        return (
            nx2,
            nv2,
            (G * (b * v1 + k * x1) - b * nv2 - k * nx2) / m,
            b * (nv2 - G * v1) + k * (nx2 - G * x1),
        )


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Block 2 and the rendered force at every sample of a trial (read-only arrays).

    Attributes
    ----------
    x2 : numpy.ndarray
        Block 2 position in m.
    v2 : numpy.ndarray
        Block 2 velocity in m/s.
    a2 : numpy.ndarray
        Block 2 acceleration in m/s^2, from the system active at each sample.
    force : numpy.ndarray
        Force on the hand in N, b (x2' - G x1') + k (x2 - G x1) (= -m x2'').
    """

    x2: np.ndarray
    v2: np.ndarray
    a2: np.ndarray
    force: np.ndarray


def _propagate(phi: Sequence[float], e1: np.ndarray, e2: np.ndarray, zeta: float) -> tuple:
    """Zero-state solution of z_i = Phi z_{i-1} + e_i (so z_0 = e_0), vectorised.

    A lightly damped Phi has a complex pair close to z = 1, where the direct-form polynomial
    1 - tr q^-1 + det q^-2 loses the pole's angle to cancellation (the error then grows with
    every oscillation).  There we filter the complex modal coordinate w = l^T z instead, l a
    left eigenvector, whose pole is computed from Phi without cancellation.
    """
    from scipy.signal import lfilter  # lazy import, see step_coefficients

    p11, p12, p21, p22 = phi
    half_diff = 0.5 * (p22 - p11)
    disc = half_diff * half_diff + p12 * p21
    if zeta < _MODAL_ZETA_MAX and disc < 0.0 and p21 != 0.0:
        lam_im = math.sqrt(-disc)
        lam = complex(0.5 * (p11 + p22), lam_im)
        # l = (p21, lam - p11) satisfies l^T Phi = lam l^T.
        r = p21 * e1 + complex(half_diff, lam_im) * e2
        w = lfilter(np.array([1.0 + 0.0j]), np.array([1.0 + 0.0j, -lam]), r)
        v2 = w.imag / lam_im
        x2 = (w.real - half_diff * v2) / p21
        return x2, v2
    # (I - Phi q^-1)^-1 = adj(I - Phi q^-1) / det(I - Phi q^-1)
    den = np.array([1.0, -(p11 + p22), p11 * p22 - p12 * p21])
    x2 = lfilter([1.0, -p22], den, e1) + lfilter([0.0, p12], den, e2)
    v2 = lfilter([0.0, p21], den, e1) + lfilter([1.0, -p11], den, e2)
    return x2, v2


def _as_signal(values: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise EngineError(f"{name} must be a 1-D array of numbers, found {values!r:.60}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise EngineError(f"{name} must be a non-empty 1-D array, found shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise EngineError(f"{name} must be finite, found {arr[bad]} at sample {bad}")
    return arr


def _check_segments(segments: Any, n_samples: int) -> list[tuple[int, VirtualSystem]]:
    if isinstance(segments, VirtualSystem):
        return [(0, segments)]
    try:
        items = list(segments)
    except TypeError as exc:
        raise EngineError(
            f"segments must be a list of (start_sample, VirtualSystem), found {segments!r:.60}"
        ) from exc
    if not items:
        raise EngineError("segments must hold at least one (start_sample, VirtualSystem)")
    out = []
    previous = -1
    for i, item in enumerate(items):
        try:
            start, system = item
        except (TypeError, ValueError) as exc:
            raise EngineError(
                f"segments[{i}] must be (start_sample, VirtualSystem), found {item!r:.60}"
            ) from exc
        if isinstance(start, bool) or not isinstance(start, numbers.Integral):
            raise EngineError(f"segments[{i}]: start sample must be an integer, found {start!r}")
        start = int(start)
        _check_system(system, f"segments[{i}] system")
        if i == 0 and start != 0:
            raise EngineError(f"segments[0] must start at sample 0, found {start}")
        if start <= previous:
            raise EngineError(
                f"segments must start at increasing samples: segments[{i}] starts at {start}, "
                f"after {previous}"
            )
        if start >= n_samples:
            raise EngineError(
                f"segments[{i}] starts at sample {start}, beyond the input's {n_samples} samples"
            )
        out.append((start, system))
        previous = start
    return out


def simulate(
    segments: Sequence[tuple[int, VirtualSystem]] | VirtualSystem,
    x1: Any,
    v1: Any,
    rate_hz: float,
    *,
    method: str = "exact",
    x2_0: float = 0.0,
    v2_0: float = 0.0,
) -> SimulationResult:
    """Simulate a whole trial at once; agrees with :class:`Simulator` to rounding.

    Parameters
    ----------
    segments : list of (int, VirtualSystem), or a VirtualSystem
        ``(start_sample, system)`` in increasing order, the first starting at 0; each system
        is active from its start sample to the next start.  A bare system means one segment.
    x1, v1 : array_like
        Hand position (m) and velocity (m/s) at every sample, same length.
    rate_hz : float
        Sample rate in Hz.
    method : {"exact", "euler"}
        See :class:`Simulator`.
    x2_0, v2_0 : float
        Block 2 position (m) and velocity (m/s) at sample 0 (rest by default).

    Returns
    -------
    SimulationResult
        ``x2`` (m), ``v2`` (m/s), ``a2`` (m/s^2), ``force`` (N) per sample; sample 0 is the
        initial state with its acceleration and force under the first system.

    Raises
    ------
    motorlab.errors.EngineError
        On unsorted or misplaced segments, inputs of different lengths or non-finite values,
        a rate <= 0 or an unknown method.
    """
    rate = _check_rate(rate_hz)
    method = _check_method(method)
    x1 = _as_signal(x1, "x1")
    v1 = _as_signal(v1, "v1")
    if x1.shape != v1.shape:
        raise EngineError(
            f"x1 and v1 must have the same length, found {x1.size} and {v1.size} samples"
        )
    for name, value in (("x2_0", x2_0), ("v2_0", v2_0)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise EngineError(f"{name} must be a finite number, found {value!r}")
        if not math.isfinite(value):
            raise EngineError(f"{name} must be finite, found {value!r}")
    n = x1.size
    segs = _check_segments(segments, n)
    dt = 1.0 / rate

    x2 = np.empty(n)
    v2 = np.empty(n)
    a2 = np.empty(n)
    force = np.empty(n)
    z_x2, z_v2 = float(x2_0), float(v2_0)
    bounds = [start for start, _ in segs[1:]] + [n]
    for (start, s), stop in zip(segs, bounds, strict=True):
        c = step_coefficients(s.m, s.b, s.k, s.G, dt, method)
        # The recursion runs from the last known state: sample 0 (given) for the first
        # segment, the previous segment's last sample for later ones (the state carries over).
        first = start if start == 0 else start - 1
        e1 = np.empty(stop - first)
        e2 = np.empty(stop - first)
        e1[0], e2[0] = z_x2, z_v2
        xp, vp = x1[first : stop - 1], v1[first : stop - 1]
        xc, vc = x1[first + 1 : stop], v1[first + 1 : stop]
        e1[1:] = c[4] * xp + c[5] * vp + c[8] * xc + c[9] * vc
        e2[1:] = c[6] * xp + c[7] * vp + c[10] * xc + c[11] * vc
        seg_x2, seg_v2 = _propagate(c[:4], e1, e2, s.zeta)
        skip = start - first
        x2[start:stop] = seg_x2[skip:]
        v2[start:stop] = seg_v2[skip:]
        if start == 0:
            x2[0], v2[0] = float(x2_0), float(v2_0)  # exactly the given state, not a filter echo
        z_x2, z_v2 = float(x2[stop - 1]), float(v2[stop - 1])
        sx1, sv1 = x1[start:stop], v1[start:stop]
        sx2, sv2 = x2[start:stop], v2[start:stop]
        a2[start:stop] = (s.G * (s.b * sv1 + s.k * sx1) - s.b * sv2 - s.k * sx2) / s.m
        force[start:stop] = s.b * (sv2 - s.G * sv1) + s.k * (sx2 - s.G * sx1)

    for arr in (x2, v2, a2, force):
        arr.flags.writeable = False
    return SimulationResult(x2=x2, v2=v2, a2=a2, force=force)
