"""Figures shared by the CLI and the reports (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motorlab.errors import UsageError

FIG_FORMATS = (".png", ".svg", ".pdf")


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use: no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plain_text(text) -> str:
    """``text`` as matplotlib must show it, literally: every ``$`` escaped.

    Matplotlib parses a string with a pair of unescaped ``$`` as mathtext, and an unknown
    command such as ``$\\foo$`` then fails the whole figure.  With every ``$`` written ``\\$``
    nothing is parsed; matplotlib turns ``\\$`` back into ``$`` and leaves backslashes alone,
    so the text appears exactly as given.  Apply it to text that comes from a protocol or a
    data file (titles, labels, participant ids), never to the figures' own mathtext.
    """
    return str(text).replace("$", r"\$")


def bode_figure(systems, *, title: str = "", f_hz=None):
    """Magnitude Bode plots of |X2/X1| and |F/X1| for ``systems`` (one panel each).

    Parameters
    ----------
    systems
        Sequence of :class:`~motorlab.engine.VirtualSystem` (their labels name the curves).
    f_hz
        Frequencies in Hz (default 0.1-10 Hz, log-spaced).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    f = np.logspace(-1, 1, 600) if f_hz is None else np.asarray(f_hz, float)
    fig, (ax_pos, ax_imp) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for system in systems:
        pos = 20 * np.log10(np.abs(system.position_response(f)))
        imp = 20 * np.log10(np.abs(system.impedance_response(f)))
        label = plain_text(system.label)
        (line,) = ax_pos.semilogx(f, pos, label=label)
        ax_imp.semilogx(f, imp, color=line.get_color(), label=label)
    for ax, name, unit in (
        (ax_pos, "Position |X2/X1|", "dB (m/m)"),
        (ax_imp, "Impedance |F/X1|", "dB (N/m)"),
    ):
        ax.set_title(name)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(f"magnitude, {unit}")
        ax.grid(True, which="both", alpha=0.3)
    fn = systems[0].fn_hz if systems else None
    if fn:
        for ax in (ax_pos, ax_imp):
            ax.axvline(fn, color="0.5", lw=0.8, ls="--")
    ax_imp.legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(plain_text(title))
    return fig


def save_bode(protocol, seating_id: str, out: str | Path) -> Path:
    """Write the Bode figure of one seating's levels to ``out`` (.png, .svg or .pdf)."""
    out = Path(out)
    if out.suffix.lower() not in FIG_FORMATS:
        raise UsageError(
            f"{out}: expected a .png, .svg or .pdf file name, found '{out.suffix or 'no suffix'}'"
        )
    seating = protocol.seating(seating_id)
    systems = [protocol.system(name) for name in seating.levels]
    fig = bode_figure(systems, title=f"{seating.id}: {seating.title}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    pyplot().close(fig)
    return out


# ------------------------------------------------------------------------------ report figures

#: One colour per estimator, used in every report figure.
ESTIMATOR_COLORS = {"spectrogram": "#1f77b4", "hilbert": "#d62728"}
_FALLBACK_COLORS = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2")


def estimator_color(name: str, index: int = 0) -> str:
    """The colour used for an estimator in every figure."""
    return ESTIMATOR_COLORS.get(name, _FALLBACK_COLORS[index % len(_FALLBACK_COLORS)])


def figure_png(fig, *, dpi: int = 110) -> bytes:
    """Render a matplotlib figure to PNG bytes and close it."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    pyplot().close(fig)
    return buf.getvalue()


def stars(p: float) -> str:
    """``***`` for p < 0.001, ``**`` for p < 0.01, ``*`` for p < 0.05, else ``''``."""
    if not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


def _brackets(ax, pairs, tops, *, alpha: float = 0.05) -> None:
    """Draw a bracket with stars over each (i, j, p) pair whose p < ``alpha``.

    ``tops[i]`` is the highest data value at position i. Narrow pairs go first, and a bracket
    is lifted above every bracket already drawn that it would touch, so none overlap.
    """
    pairs = sorted(
        (p for p in pairs if np.isfinite(p[2]) and p[2] < alpha),
        key=lambda q: (abs(q[1] - q[0]), min(q[0], q[1])),
    )
    if not pairs:
        return
    lo, hi = ax.get_ylim()
    step = 0.075 * (hi - lo)
    placed: list[tuple[int, int, float]] = []
    y_max = hi
    for a, b, p in pairs:
        i, j = min(a, b), max(a, b)
        y = max(tops[i : j + 1]) + 0.45 * step
        for pi, pj, py in placed:
            if not (j < pi or i > pj):
                y = max(y, py + step)
        placed.append((i, j, y))
        ax.plot([i, i, j, j], [y - 0.25 * step, y, y, y - 0.25 * step], color="0.2", lw=0.9)
        ax.text((i + j) / 2, y - 0.05 * step, stars(p), ha="center", va="bottom", fontsize=9)
        y_max = max(y_max, y + 0.8 * step)
    ax.set_ylim(lo, y_max)


def box_panel(ax, values_by_level, labels, *, color: str, pairs=(), references=None) -> None:
    """Box plot of one metric per level, participants as dots, significant pairs bracketed.

    Parameters
    ----------
    values_by_level : list of array_like
        One array of participant values per level (NaN ignored).
    labels : list of str
        Level labels for the x axis.
    pairs : iterable of (i, j, p_bonf)
        Level index pairs and their corrected p-values; p < 0.05 get a bracket with stars.
    references : list of float, optional
        A reference value per level (e.g. the catch system's fd), drawn as a short dash.
    """
    clean = [np.asarray(v, float)[np.isfinite(np.asarray(v, float))] for v in values_by_level]
    positions = np.arange(len(clean))
    shown = [v if v.size else np.array([np.nan]) for v in clean]
    box = ax.boxplot(
        shown,
        positions=positions,
        widths=0.55,
        patch_artist=True,
        showfliers=False,
        medianprops={"color": "black", "lw": 1.2},
    )
    for patch in box["boxes"]:
        patch.set_facecolor(color)
        patch.set_alpha(0.25)
        patch.set_edgecolor(color)
    rng = np.random.default_rng(0)  # fixed jitter so figures are reproducible
    for x, v in zip(positions, clean, strict=True):
        if v.size:
            jitter = rng.uniform(-0.12, 0.12, v.size)
            ax.plot(x + jitter, v, "o", ms=3.5, color=color, alpha=0.85, mec="white", mew=0.4)
    if references is not None:
        for x, ref in zip(positions, references, strict=True):
            if ref is not None and np.isfinite(ref):
                ax.plot([x - 0.32, x + 0.32], [ref, ref], color="0.35", lw=1.4, ls=(0, (2, 1)))
    ax.set_xticks(positions, [plain_text(t) for t in labels], rotation=25, ha="right", fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    finite = [v.max() for v in clean if v.size]
    all_vals = np.concatenate([v for v in clean if v.size]) if finite else np.array([0.0, 1.0])
    if references is not None:
        refs = [r for r in references if r is not None and np.isfinite(r)]
        all_vals = np.concatenate([all_vals, refs])
    span = float(np.ptp(all_vals)) or max(abs(float(all_vals.mean())), 1.0) * 0.1
    ax.set_ylim(float(all_vals.min()) - 0.08 * span, float(all_vals.max()) + 0.12 * span)
    tops = [v.max() if v.size else float(all_vals.min()) for v in clean]
    if references is not None:
        tops = [
            max(t, r) if r is not None and np.isfinite(r) else t
            for t, r in zip(tops, references, strict=True)
        ]
    _brackets(ax, list(pairs), tops)


def boxplot_figure(panels, *, labels, title: str = "", ncols: int = 2, height: float = 3.4):
    """A grid of :func:`box_panel` panels.

    Parameters
    ----------
    panels : list of dict
        Each with ``values`` (list of arrays per level), ``color``, ``title``, ``ylabel`` and
        optionally ``pairs`` and ``references`` (see :func:`box_panel`).
    labels : list of str
        Level labels shared by every panel.
    """
    plt = pyplot()
    n = len(panels)
    ncols = max(1, min(ncols, n))
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(5.0 * ncols, height * nrows), constrained_layout=True, squeeze=False
    )
    for ax, panel in zip(axes.flat, panels, strict=False):
        box_panel(
            ax,
            panel["values"],
            labels,
            color=panel["color"],
            pairs=panel.get("pairs", ()),
            references=panel.get("references"),
        )
        ax.set_title(plain_text(panel["title"]), fontsize=10)
        ax.set_ylabel(plain_text(panel["ylabel"]), fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(plain_text(title), fontsize=11)
    return fig


def _halo():
    from matplotlib import patheffects

    return [patheffects.withStroke(linewidth=3.2, foreground="white", alpha=0.8)]


def timefreq_figure(
    t_s,
    x1_m,
    rate_hz: float,
    *,
    switch_time_s: float,
    l0_window_s: tuple[float, float],
    window_s: float | None = None,
    title: str = "",
):
    """Time-frequency picture of one catch trial: spectrogram, ridge, Hilbert track, fits.

    The hand position is decimated to 50 Hz (:func:`motorlab.analysis.decimate`), its
    spectrogram drawn with a Hamming window of ``window_s`` seconds (default the tracker's,
    :data:`~motorlab.analysis.frequency.SPECTROGRAM_WINDOW_S`, the source's 2.58 s), and both
    estimators' tracks (:func:`motorlab.analysis.track_frequency`) overlaid with the
    exponential fitted to this single trial (:func:`motorlab.analysis.fit_adaptation`, catch
    at ``switch_time_s``, L0 over ``l0_window_s``).

    Raises
    ------
    AnalysisError
        The trial is shorter than the window (there is no spectrogram to draw).

    Returns
    -------
    (matplotlib.figure.Figure, dict)
        The figure and ``{estimator: AdaptationFit}`` of the single-trial fits.
    """
    from scipy.signal import spectrogram

    from motorlab.analysis import adaptation_curve, decimate, fit_adaptation, track_frequency
    from motorlab.analysis.frequency import (
        SPECTROGRAM_BIN_HZ,
        SPECTROGRAM_WINDOW_S,
        spectrogram_window_samples,
    )
    from motorlab.errors import AnalysisError

    plt = pyplot()
    t0 = float(np.asarray(t_s, float)[0]) if len(t_s) else 0.0
    x, rate = decimate(np.asarray(x1_m, float), rate_hz, target_hz=50.0)
    window_s = SPECTROGRAM_WINDOW_S if window_s is None else float(window_s)
    n_win = spectrogram_window_samples(window_s, rate)
    if x.size < n_win:
        raise AnalysisError(
            f"x1_m: expected a trial of at least the {window_s:g} s spectrogram window, "
            f"found {x.size / rate:g} s"
        )
    # The picture's frames every 0.1 s (the ridge itself is tracked every sample).
    hop = max(1, round(0.1 * rate))
    f_bins, t_bins, sxx = spectrogram(
        x,
        fs=rate,
        window=np.hamming(n_win),
        noverlap=n_win - hop,
        nfft=max(n_win, round(rate / SPECTROGRAM_BIN_HZ)),
        detrend="constant",
    )
    keep = f_bins <= 3.0
    power_db = 10 * np.log10(np.maximum(sxx[keep], 1e-30))
    power_db -= power_db.max()
    fig, ax = plt.subplots(figsize=(9.5, 4.0), constrained_layout=True)
    mesh = ax.pcolormesh(
        t_bins + t0,
        f_bins[keep],
        power_db,
        shading="nearest",
        cmap="Greys",
        vmin=-36,
        vmax=6,  # the strongest power dark grey, not black, so the tracks stay visible
        rasterized=True,
    )
    cbar = fig.colorbar(mesh, ax=ax, pad=0.01)
    cbar.set_label("power (dB re. max)")
    fits = {}
    for i, method in enumerate(("spectrogram", "hilbert")):
        t, f = track_frequency(x, rate, method=method)
        t = t + t0
        color = estimator_color(method, i)
        name = "spectrogram ridge" if method == "spectrogram" else "Hilbert track"
        ax.plot(t, f, color=color, lw=1.3, label=name, path_effects=_halo())
        fit = fit_adaptation(t, f, t_catch_s=switch_time_s, l0_window_s=l0_window_s)
        fits[method] = fit
        if np.isfinite(fit.tau_per_s):
            tt = np.linspace(l0_window_s[0], float(t[-1]) if t.size else switch_time_s, 300)
            curve = adaptation_curve(
                tt,
                l0_hz=fit.l0_hz,
                linf_hz=fit.linf_hz,
                tau_per_s=fit.tau_per_s,
                t_catch_s=switch_time_s,
            )
            ax.plot(
                tt,
                curve,
                color=color,
                lw=2.0,
                ls="--",
                path_effects=_halo(),
                label=f"fit ({method}): tau {fit.tau_per_s:.2f}/s, Linf {fit.linf_hz:.3f} Hz",
            )
    ax.axvline(switch_time_s, color="#ff7f0e", lw=1.0, ls=":", label="catch")
    ax.set_ylim(0.3, 3.0)
    ax.set_xlim(t0, t0 + x.size / rate)
    ax.set_xlabel("time from trial start (s)")
    ax.set_ylabel("frequency (Hz)")
    ax.legend(fontsize=7.5, loc="upper left", framealpha=0.9)
    if title:
        ax.set_title(plain_text(title), fontsize=10)
    return fig, fits


def learning_figure(series, *, target_hz: float | None, tolerance: float | None, title: str = ""):
    """Excitation frequency across learning trials, one line per participant.

    Parameters
    ----------
    series : dict
        participant -> (trial numbers, frequencies in Hz).
    target_hz : float, optional
        The learning system's target frequency; drawn with its +/- ``tolerance`` band.
    tolerance : float, optional
        The seating's criterion tolerance (a fraction); no band when either is None.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9.5, 3.4), constrained_layout=True)
    if target_hz is not None and tolerance is not None:
        ax.axhspan(
            target_hz * (1 - tolerance),
            target_hz * (1 + tolerance),
            color="#2ca02c",
            alpha=0.12,
            label=f"target {target_hz:.3f} Hz +/- {tolerance:.0%}",
        )
        ax.axhline(target_hz, color="#2ca02c", lw=0.9)
    cmap = plt.get_cmap("tab10")
    for i, (pid, (trial, freq)) in enumerate(sorted(series.items())):
        ax.plot(trial, freq, "-o", ms=2.5, lw=0.9, color=cmap(i % 10), label=plain_text(pid))
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # trials are counted, not measured
    ax.set_xlabel("learning trial")
    ax.set_ylabel("excitation frequency (Hz)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7.5, ncol=min(6, len(series) + 1), loc="upper right")
    if title:
        ax.set_title(plain_text(title), fontsize=10)
    return fig
