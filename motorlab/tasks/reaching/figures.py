"""Figures of the reaching report: learning curves, lateral error per block, hand paths.

Every function takes plain arrays and returns a matplotlib figure; the content (which trials,
which participants) is decided in :mod:`motorlab.tasks.reaching.report`.
"""

from __future__ import annotations

import warnings

import numpy as np

from motorlab.report.figures import plain_text, pyplot

#: Background of each phase kind on the learning-curve panels.
PHASE_COLORS = {
    "baseline": "#f2f2f2",
    "exposure": "#fde6cf",
    "counter_exposure": "#d9e8f5",
    "error_clamp": "#e3f1dc",
    "washout": "#eeeeee",
}


def _shade_phases(ax, phases, *, labels: bool = True, fontsize: float = 7.5) -> None:
    """Shade each phase (name, kind, first trial, last trial) and name it at the top."""
    from matplotlib.transforms import blended_transform_factory

    top = blended_transform_factory(ax.transData, ax.transAxes)
    total = max((p[3] for p in phases), default=1) - min((p[2] for p in phases), default=0) + 1
    lowered = False
    for name, kind, first, last in phases:
        # A narrow phase's name goes one line down (two when the one before went down too),
        # so that it does not run into its neighbours' names.
        narrow = (last - first + 1) / total < 0.12
        height = (0.80 if lowered else 0.89) if narrow else 0.98
        lowered = narrow and not lowered
        ax.axvspan(first - 0.5, last + 0.5, color=PHASE_COLORS.get(kind, "#f7f7f7"), zorder=0)
        ax.axvline(first - 0.5, color="#999999", lw=0.6, zorder=1)
        if labels:
            ax.text(
                (first + last) / 2,
                height,
                plain_text(name),
                transform=top,
                ha="center",
                va="top",
                fontsize=fontsize,
                color="#333333",
                clip_on=True,
                zorder=6,
                # On the phase's own colour, so that a line passing behind does not cross it.
                bbox={
                    "facecolor": PHASE_COLORS.get(kind, "#f7f7f7"),
                    "edgecolor": "none",
                    "pad": 0.6,
                    "alpha": 0.9,
                },
            )


def learning_curve_panel(
    ax,
    trial,
    measured,
    fitted_two,
    fitted_one,
    perturbation,
    *,
    phases,
    catch_trials=(),
    labels: bool = True,
    fontsize: float = 7.5,
    legend: bool = True,
) -> None:
    """One learning curve: measured adaptation, the fits, f(n), phases and catch trials."""
    _shade_phases(ax, phases, labels=labels, fontsize=fontsize)
    # The phase's perturbation as one level per phase: f(n) of the catch trials (0 in a
    # channel) would draw a comb instead.
    for j, (_, _, first, last) in enumerate(phases):
        inside = (trial >= first) & (trial <= last) & np.isfinite(perturbation)
        if inside.any():
            level = float(np.median(perturbation[inside]))
            ax.hlines(
                level,
                first - 0.5,
                last + 0.5,
                color="#666666",
                lw=1.1,
                label="perturbation f(n)" if j == 0 else None,
            )
    ok = np.isfinite(measured)
    ax.plot(trial[ok], measured[ok], "o", ms=2.6, color="#1f4e79", label="measured", zorder=3)
    if np.isfinite(fitted_two).any():
        ax.plot(trial, fitted_two, "-", lw=1.4, color="#d62728", label="two-state fit", zorder=4)
    if np.isfinite(fitted_one).any():
        ax.plot(trial, fitted_one, "--", lw=1.0, color="#2ca02c", label="one-state fit", zorder=4)
    catch = np.asarray(catch_trials, float)
    if catch.size:
        from matplotlib.transforms import blended_transform_factory

        bottom = blended_transform_factory(ax.transData, ax.transAxes)
        ax.plot(
            catch,
            np.full(catch.size, 0.02),
            "|",
            ms=5,
            color="#7f3f98",
            transform=bottom,
            label="catch trial",
            zorder=5,
        )
    ax.axhline(0, color="#555555", lw=0.6)
    lo = min(-1.1, np.nanmin(np.concatenate([measured[ok], [0.0]])) - 0.1)
    hi = max(1.35, np.nanmax(np.concatenate([measured[ok], [0.0]])) + 0.35)
    ax.set_ylim(lo, hi)
    ax.set_xlim(trial.min() - 0.5, trial.max() + 0.5)
    if legend:
        ax.legend(
            fontsize=7.5, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False
        )


def learning_curves_figure(group, participants, *, phases, title: str = ""):
    """The group's learning curve on top, then one small panel per participant.

    Parameters
    ----------
    group : dict or None
        ``trial``, ``measured``, ``two``, ``one``, ``perturbation``, ``catch`` arrays.
    participants : dict
        participant -> the same dict.
    phases : list of (name, kind, first trial, last trial)
    """
    plt = pyplot()
    n = len(participants)
    ncols = 2 if n > 1 else 1
    nrows = (n + ncols - 1) // ncols
    fig = plt.figure(figsize=(9.5, 3.6 + 2.3 * nrows), constrained_layout=True)
    grid = fig.add_gridspec(1 + nrows, ncols, height_ratios=[1.6] + [1.0] * nrows)
    if group is not None:
        ax = fig.add_subplot(grid[0, :])
        learning_curve_panel(
            ax,
            group["trial"],
            group["measured"],
            group["two"],
            group["one"],
            group["perturbation"],
            phases=phases,
            catch_trials=group["catch"],
        )
        ax.set_title("group (mean over participants)", fontsize=9)
        ax.set_xlabel("trial")
        ax.set_ylabel("adaptation (fraction of the field)")
    for i, (pid, c) in enumerate(sorted(participants.items())):
        ax = fig.add_subplot(grid[1 + i // ncols, i % ncols])
        learning_curve_panel(
            ax,
            c["trial"],
            c["measured"],
            c["two"],
            c["one"],
            c["perturbation"],
            phases=phases,
            catch_trials=c["catch"],
            fontsize=6.5,
            legend=False,
        )
        ax.set_title(plain_text(pid), fontsize=8.5)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("trial", fontsize=7.5)
        ax.set_ylabel("adaptation", fontsize=7.5)
    if title:
        fig.suptitle(plain_text(title), fontsize=10)
    return fig


def block_error_figure(series, *, phases, title: str = ""):
    """Lateral error per block (mm), one thin line per participant and the mean over them.

    ``series``: participant -> (block numbers, lateral errors in m); ``phases``: (name, kind,
    first block, last block) on the same numbering.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9.5, 3.4), constrained_layout=True)
    _shade_phases(ax, phases)
    cmap = plt.get_cmap("tab10")
    blocks = sorted({int(b) for x, _ in series.values() for b in x})
    for i, (pid, (x, y)) in enumerate(sorted(series.items())):
        ax.plot(
            x,
            np.asarray(y) * 1e3,
            "-",
            lw=0.7,
            alpha=0.6,
            color=cmap(i % 10),
            label=plain_text(pid),
        )
    if blocks:
        # A block no participant measured (a rotation study's clamp block has no lateral
        # error) stays a gap in the mean: NaN, and no warning.
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = [
                np.nanmean([y[list(x).index(k)] for x, y in series.values() if k in list(x)])
                for k in blocks
            ]
        ax.plot(blocks, np.asarray(mean) * 1e3, "-o", ms=3, lw=1.6, color="black", label="mean")
    ax.axhline(0, color="#555555", lw=0.6)
    ax.set_xlabel("block (numbered over the session)")
    ax.set_ylabel("max. lateral error (mm)")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.18 * (hi - lo))  # room for the phase names
    ax.legend(
        fontsize=7.5,
        ncol=min(8, len(series) + 1),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.2),
        frameon=False,
    )  # below the axes: it hides no data
    if title:
        ax.set_title(plain_text(title), fontsize=10)
    return fig


def trajectories_figure(panels, *, title: str = ""):
    """Hand paths (mm), one panel per group of trials, with the start and target circles.

    ``panels``: list of (panel title, list of paths); each path a dict with ``x_m``, ``y_m``,
    ``start_m``, ``target_m``, ``start_radius_m`` and ``target_radius_m`` (None: a dot).
    """
    plt = pyplot()
    from matplotlib.patches import Circle

    n = len(panels)
    # The same width as the other figures, so that text prints at the same size.
    fig, axes = plt.subplots(
        1, n, figsize=(9.5, 9.5 / max(n, 3) + 0.9), constrained_layout=True, squeeze=False
    )
    reach = 0.0
    for _, paths in panels:
        for p in paths:
            reach = max(reach, float(np.hypot(*np.subtract(p["target_m"], p["start_m"]))))
    lim = 1e3 * reach * 1.3 if reach else 130.0
    for ax, (name, paths) in zip(axes[0], panels, strict=True):
        for p in paths:
            sx, sy = (1e3 * v for v in p["start_m"])
            tx, ty = (1e3 * v for v in p["target_m"])
            ax.plot([sx, tx], [sy, ty], ":", color="#aaaaaa", lw=0.7)
            for (cx, cy), r, color in (
                ((sx, sy), p.get("start_radius_m"), "#555555"),
                ((tx, ty), p.get("target_radius_m"), "#2ca02c"),
            ):
                if r:
                    ax.add_patch(Circle((cx, cy), 1e3 * r, fill=False, color=color, lw=0.9))
                else:
                    ax.plot(cx, cy, "o", ms=3, color=color)
            ax.plot(
                1e3 * np.asarray(p["x_m"]), 1e3 * np.asarray(p["y_m"]), "-", lw=1.0, color="#1f4e79"
            )
        ax.set_aspect("equal")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_title(plain_text(name), fontsize=9)
        ax.set_xlabel("x (mm)", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.25)
    axes[0][0].set_ylabel("y (mm)", fontsize=9)
    if title:
        fig.suptitle(plain_text(title), fontsize=10)
    return fig
