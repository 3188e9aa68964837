"""Figures of the reaching report's EM section: the smoothed hidden states with their bands.

Plain arrays in, a matplotlib figure out; which curves are drawn is decided in
:mod:`motorlab.tasks.reaching.report_statespace`.
"""

from __future__ import annotations

import numpy as np

from motorlab.report.figures import plain_text, pyplot
from motorlab.tasks.reaching.figures import _shade_phases

#: Half-width of the bands in sds (a 95 % interval of a Gaussian).
BAND_SD = 1.96
_COLORS = {"sum": "#d62728", "fast": "#ff7f0e", "slow": "#2c7fb8"}


def states_panel(ax, c, *, phases, fontsize: float = 7.5, legend: bool = True) -> None:
    """One curve's measured adaptation, the smoothed sum and the fast and slow states, each
    with its band of +-:data:`BAND_SD` sd.

    ``c``: ``trial``, ``measured``, ``smoothed``, ``smoothed_sd``, ``fast``, ``fast_sd``,
    ``slow``, ``slow_sd`` arrays (the states already on the measured scale).
    """
    _shade_phases(ax, phases, labels=legend or fontsize >= 7, fontsize=fontsize)
    trial = np.asarray(c["trial"], float)
    ok = np.isfinite(c["measured"])
    ax.plot(
        trial[ok],
        c["measured"][ok],
        "o",
        ms=2.0,
        color="#555555",
        alpha=0.55,
        label="measured",
        zorder=3,
    )
    for key, label in (("slow", "slow state"), ("fast", "fast state"), ("smoothed", "sum")):
        mean, sd = np.asarray(c[key], float), np.asarray(c[f"{key}_sd"], float)
        if not np.isfinite(mean).any():
            continue
        color = _COLORS["sum" if key == "smoothed" else key]
        ax.fill_between(
            trial, mean - BAND_SD * sd, mean + BAND_SD * sd, color=color, alpha=0.22, lw=0, zorder=2
        )
        ax.plot(
            trial,
            mean,
            "-",
            lw=1.3 if key == "smoothed" else 1.0,
            color=color,
            label=label,
            zorder=4,
        )
    ax.axhline(0, color="#555555", lw=0.6)
    # Zoomed on the data (not on the full field, 1): the states differ by a few hundredths.
    finite = np.concatenate(
        [
            np.asarray(c["measured"], float)[ok],
            [0.0],
            *(np.asarray(c[k], float) for k in ("smoothed", "slow", "fast")),
        ]
    )
    lo, hi = float(np.nanmin(finite)), float(np.nanmax(finite))
    span = max(hi - lo, 0.2)
    ax.set_ylim(lo - 0.08 * span, hi + 0.3 * span)  # room at the top for the phase names
    ax.set_xlim(trial.min() - 0.5, trial.max() + 0.5)
    if legend:
        ax.legend(
            fontsize=7.5, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False
        )


def hidden_states_figure(group, participants, *, phases, columns: int = 3):
    """The group's smoothed states on top (when given), then one small panel per participant.

    Parameters
    ----------
    group : dict or None
        :func:`states_panel`'s arrays for the group's mean curve.
    participants : dict
        participant -> the same dict (drawn in the order given).
    phases : list of (name, kind, first trial, last trial)
    columns : int
        Panels per row of the participants' grid.
    """
    plt = pyplot()
    n = len(participants)
    ncols = max(1, min(columns, n))
    nrows = (n + ncols - 1) // ncols
    top = 1 if group is not None else 0
    fig = plt.figure(figsize=(9.5, 3.4 * top + 2.1 * nrows + 0.3), constrained_layout=True)
    grid = fig.add_gridspec(top + max(nrows, 0), ncols, height_ratios=[1.6] * top + [1.0] * nrows)
    if group is not None:
        ax = fig.add_subplot(grid[0, :])
        states_panel(ax, group, phases=phases)
        ax.set_title("group (mean curve, each participant on their own schedule)", fontsize=9)
        ax.set_xlabel("trial")
        ax.set_ylabel("adaptation (measured scale)")
    for i, (pid, c) in enumerate(participants.items()):
        ax = fig.add_subplot(grid[top + i // ncols, i % ncols])
        states_panel(ax, c, phases=phases, fontsize=6.0, legend=group is None and i == 0)
        ax.set_title(plain_text(pid), fontsize=8.5)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("trial", fontsize=7.5)
        ax.set_ylabel("adaptation", fontsize=7.5)
    return fig
