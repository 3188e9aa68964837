"""Per-fit and per-trial performance metrics: steady-state error, JND check, mechanical power.

:data:`METRICS` is the one registry of the metrics the results tables report: each metric's
name, its column in ``fits.csv`` (also its name in ``anova.csv`` and ``pairwise.csv``), its
label and unit, and whether the statistics test it. The tables and the report both read it, so
a new metric is added here and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from motorlab.errors import AnalysisError

__all__ = [
    "METRICS",
    "TESTED_METRICS",
    "Metric",
    "mechanical_power",
    "metric",
    "steady_state_error",
    "within_jnd",
]


@dataclass(frozen=True)
class Metric:
    """One reported metric.

    Attributes
    ----------
    name : str
        Short name (``tau``).
    column : str
        Column in fits.csv and trials.csv, and the ``metric`` value of anova.csv and
        pairwise.csv (``tau_per_s``).
    label : str
        What it is, for axes and tables (``adaptation rate tau``).
    symbol : str
        Short form for table headers (``tau``).
    unit : str
        Unit (``1/s``).
    tested : bool
        Whether the omnibus test and the pairwise comparisons are run on it.
    """

    name: str
    column: str
    label: str
    symbol: str
    unit: str
    tested: bool = True

    @property
    def axis_label(self) -> str:
        """``label (unit)``, for a figure axis."""
        return f"{self.label} ({self.unit})"

    @property
    def header(self) -> str:
        """``symbol (unit)``, for a table header."""
        return f"{self.symbol} ({self.unit})"


METRICS: tuple[Metric, ...] = (
    Metric("tau", "tau_per_s", "adaptation rate tau", "tau", "1/s"),
    Metric("linf", "linf_hz", "steady-state frequency Linf", "Linf", "Hz"),
    Metric("power", "power_w", "mechanical power mean |F x1'|", "power", "W"),
    Metric("l0", "l0_hz", "pre-catch frequency L0", "L0", "Hz", tested=False),
)
#: The metrics the statistics are run on, in table order.
TESTED_METRICS: tuple[Metric, ...] = tuple(m for m in METRICS if m.tested)


def metric(key: str) -> Metric:
    """The registered metric with this name or column.

    Raises
    ------
    AnalysisError
        No such metric (with a near match).
    """
    for m in METRICS:
        if key in (m.name, m.column):
            return m
    from motorlab.errors import did_you_mean

    names = [m.column for m in METRICS]
    raise AnalysisError(
        f"metric: expected one of {', '.join(names)}, found {key!r}" + did_you_mean(key, names)
    )


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise AnalysisError(f"{name}: expected a positive frequency in Hz, found {value!r}")
    return v


def steady_state_error(linf_hz: float, reference_hz: float) -> float:
    """Steady-state error ``linf_hz - reference_hz`` in Hz (positive = overshoot).

    Parameters
    ----------
    linf_hz : float
        Fitted asymptote after the catch (Hz). NaN gives NaN.
    reference_hz : float
        The catch system's reference frequency in Hz: fd in the source; fn or a transfer
        function peak (``VirtualSystem.fn_hz`` / ``fd_hz`` / ``position_peak_hz`` /
        ``impedance_peak_hz``) as the protocol chooses.
    """
    ref = _positive(reference_hz, "reference_hz")
    return float(linf_hz) - ref


def within_jnd(linf_hz: float, reference_hz: float, *, jnd: float) -> bool:
    """Whether ``|linf_hz - reference_hz| <= jnd * reference_hz`` (JND 4 % in the source).

    A NaN ``linf_hz`` (a failed fit) is not within the JND: returns False.
    """
    ref = _positive(reference_hz, "reference_hz")
    if not (math.isfinite(jnd) and jnd >= 0):
        raise AnalysisError(f"jnd: expected a non-negative fraction, found {jnd!r}")
    err = abs(float(linf_hz) - ref)
    return bool(err <= jnd * ref * (1 + 1e-12))


def mechanical_power(
    force_n: ArrayLike,
    v1_m_s: ArrayLike,
    t_s: ArrayLike,
    *,
    window_s: tuple[float, float] = (10.0, 20.0),
) -> float:
    """Mean mechanical power magnitude exchanged with the hand over a window, in W.

    Definition used (the source names a "power magnitude" but prints no formula): the
    time-average of the instantaneous power magnitude ``|F(t) x1'(t)|`` over
    ``window_s[0] <= t <= window_s[1]``, by the trapezoidal rule divided by the covered time
    (for uniform samples, nearly the plain mean of the samples).

    Parameters
    ----------
    force_n : array_like, shape (n,)
        Force rendered on the hand, N.
    v1_m_s : array_like, shape (n,)
        Hand velocity x1', m/s.
    t_s : array_like, shape (n,)
        Sample times, s, increasing.
    window_s : (float, float), keyword-only
        Averaging window in s (10-20 s: after the catch).

    Returns
    -------
    float
        Mean |F x1'| in W. Samples where either signal is NaN are left out; NaN if fewer than
        two usable samples lie in the window.
    """
    f = np.asarray(force_n, dtype=float)
    v = np.asarray(v1_m_s, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if not (f.shape == v.shape == t.shape) or t.ndim != 1:
        raise AnalysisError(
            f"mechanical_power: expected 1-D force_n, v1_m_s, t_s of equal length, found shapes "
            f"{f.shape}, {v.shape}, {t.shape}"
        )
    start, end = (float(x) for x in window_s)
    if end <= start:
        raise AnalysisError(f"window_s: expected (start, end) with start < end, found {window_s!r}")
    use = (t >= start) & (t <= end) & np.isfinite(f) & np.isfinite(v) & np.isfinite(t)
    if use.sum() < 2:
        return math.nan
    p = np.abs(f[use] * v[use])
    tu = t[use]
    span = tu[-1] - tu[0]
    if span <= 0:
        return float(p.mean())
    return float(np.trapezoid(p, tu) / span)
