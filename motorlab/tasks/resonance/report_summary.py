"""The findings of a study in words and numbers, per seating, for the report's first page.

:func:`summarize_findings` reads the analysis tables (``anova.csv``, ``pairwise.csv``,
``fits.csv`` as DataFrames) and decides, per seating, which metrics differ across the systems,
which pairs of systems differ after Bonferroni correction and how close the steady state came to
each system's reference frequency; :meth:`SeatingFindings.sentences` says it in words.  Pure: no
files, no printing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Metric columns of the statistics tables -> how the summary names them.
METRIC_NAMES = {"tau_per_s": "tau", "linf_hz": "Linf", "power_w": "mechanical power"}
_METRIC_ALIASES = {"tau": "tau_per_s", "linf": "linf_hz", "power": "power_w"}


def _metric(name: Any) -> str:
    return _METRIC_ALIASES.get(str(name), str(name))


def _float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


@dataclass(frozen=True)
class OmnibusFinding:
    """One omnibus test of a metric over a seating's systems.

    ``estimators`` lists the estimators whose rows were identical (mechanical power does not
    depend on the estimator); ``correction`` is the p-value used: ``"Greenhouse-Geisser"``
    where Mauchly's test rejected sphericity (or could not be computed), ``"none"`` where
    sphericity held, ``"likelihood ratio"`` for the mixed model used when cells were missing.
    ``statistic`` is F (or the likelihood-ratio chi², ``df2`` then NaN); ``effect_size`` is
    partial eta squared (NaN for the mixed model).
    """

    metric: str
    estimators: tuple[str, ...]
    method: str
    statistic: float
    df1: float
    df2: float
    p: float
    correction: str
    effect_size: float
    significant: bool

    def text(self) -> str:
        """``F(4, 12) = 4.33, p = 0.049 (Greenhouse-Geisser), partial eta² = 0.59``."""
        if self.method == "mixedlm_lr":
            test = f"chi²({_df(self.df1)}) = {self.statistic:.2f}, {_p(self.p)} (likelihood ratio)"
        else:
            corr = "" if self.correction == "none" else f" ({self.correction})"
            test = f"F({_df(self.df1)}, {_df(self.df2)}) = {self.statistic:.2f}, {_p(self.p)}{corr}"
        if math.isfinite(self.effect_size):
            test += f", partial eta² = {self.effect_size:.2f}"
        return test


@dataclass(frozen=True)
class PairFinding:
    """A pair of systems whose Bonferroni-corrected paired t-test rejects, for one metric."""

    metric: str
    estimators: tuple[str, ...]
    a: str
    b: str
    p_bonf: float
    hedges_g: float


@dataclass(frozen=True)
class SteadyState:
    """How close Linf came to each system's reference frequency, for one estimator.

    ``within`` of ``fits`` participant x system fits have |Linf - reference| within ``jnd``
    (a fraction) of the reference; ``worst_system`` has the largest mean |error|,
    ``worst_error_hz`` its mean signed error and ``worst_error_rel`` that error over the
    reference.
    """

    estimator: str
    reference: str
    fits: int
    within: int
    jnd: float
    worst_system: str
    worst_error_hz: float
    worst_error_rel: float


@dataclass(frozen=True)
class SeatingFindings:
    """What one seating's statistics say (see :func:`summarize_findings`)."""

    seating: str
    n_systems: int
    n_participants: int
    alpha: float
    omnibus: tuple[OmnibusFinding, ...]
    pairs: tuple[PairFinding, ...]
    steady: tuple[SteadyState, ...]

    @property
    def significant(self) -> tuple[OmnibusFinding, ...]:
        return tuple(f for f in self.omnibus if f.significant)

    def sentences(self, label=str) -> list[str]:
        """The findings in words; ``label(system_name)`` names a system for a reader."""
        out = []
        for metric in _ordered({f.metric for f in self.omnibus}):
            rows = [f for f in self.omnibus if f.metric == metric]
            name = METRIC_NAMES.get(metric, metric)
            sig = [f for f in rows if f.significant]
            rest = [f for f in rows if not f.significant]
            if sig and rest:
                out.append(
                    f"{_cap(name)} differs across the {self.n_systems} systems with "
                    + "; ".join(f"{_by(f.estimators, ' ')}({f.text()})" for f in sig)
                    + ", not with "
                    + "; ".join(f"{_by(f.estimators, ' ')}({_p(f.p)})" for f in rest)
                    + "."
                )
            elif sig:
                tests = "; ".join(f"{_by(f.estimators)}{f.text()}" for f in sig)
                out.append(f"{_cap(name)} differs across the {self.n_systems} systems ({tests}).")
            else:
                ps = "; ".join(f"{_by(f.estimators)}{_p(f.p)}" for f in rows)
                out.append(f"{_cap(name)} does not differ across the systems ({ps}).")
            pairs: dict[tuple[str, str], list[PairFinding]] = {}
            for pair in self.pairs:
                if pair.metric == metric:
                    pairs.setdefault((pair.a, pair.b), []).append(pair)
            if pairs:
                listed = "; ".join(
                    f"{label(a)} vs {label(b)} ("
                    + "; ".join(
                        f"{_by(p.estimators, ' ')}p = {_pval(p.p_bonf)}, g = {p.hedges_g:.2f}"
                        for p in found
                    )
                    + ")"
                    for (a, b), found in pairs.items()
                )
                out.append(f"Pairs that differ in {name} after Bonferroni correction: {listed}.")
            elif sig:
                out.append(f"No pair of systems differs in {name} after Bonferroni correction.")
        for s in self.steady:
            rel = f"{s.worst_error_rel * 100:+.1f} %, " if math.isfinite(s.worst_error_rel) else ""
            out.append(
                f"Steady state ({s.estimator}): Linf within the {s.jnd * 100:g} % JND of "
                f"{s.reference} in {s.within} of {s.fits} fits; largest mean error "
                f"{s.worst_error_hz:+.3f} Hz ({rel}{label(s.worst_system)})."
            )
        return out


def _ordered(metrics: set[str]) -> list[str]:
    known = [m for m in METRIC_NAMES if m in metrics]
    return known + sorted(metrics - set(known))


def _by(estimators: tuple[str, ...], sep: str = ": ") -> str:
    """``"hilbert: "`` for one estimator; nothing where the result is every estimator's."""
    names = [e for e in estimators if e]
    return f"{names[0]}{sep}" if len(names) == 1 else ""


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _df(value: float) -> str:
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"


def _pval(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _p(p: float) -> str:
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def omnibus_p(row: Any, *, alpha: float) -> tuple[float, str]:
    """The p-value of an ANOVA row the summary uses, and the correction it carries.

    Greenhouse-Geisser where Mauchly's test rejects sphericity at ``alpha`` or could not be
    computed (too few participants for the number of systems), uncorrected where sphericity
    holds; the mixed model's likelihood-ratio p as it is.
    """
    if str(getattr(row, "method", "rm_anova")) == "mixedlm_lr":
        return _float(row.p_unc), "likelihood ratio"
    sphericity = _float(getattr(row, "sphericity_p", math.nan))
    p_gg = _float(getattr(row, "p_gg", math.nan))
    if math.isfinite(p_gg) and not (math.isfinite(sphericity) and sphericity >= alpha):
        return p_gg, "Greenhouse-Geisser"
    return _float(row.p_unc), "none"


def summarize_findings(
    anova: Any,
    pairwise: Any,
    fits: Any,
    *,
    alpha: float,
    jnd: float,
    reference: str = "fd",
    seatings: list[str] | None = None,
) -> list[SeatingFindings]:
    """Per seating: the significant omnibus tests, the significant pairs and the steady state.

    Parameters
    ----------
    anova, pairwise, fits : pandas.DataFrame
        The analysis tables (columns as ``motorlab analyze`` writes them: ``seating, metric,
        estimator, method, F, df1, df2, p_unc, p_gg, sphericity_p, np2, n_participants`` /
        ``seating, metric, estimator, a, b, p_bonf, hedges_g`` / ``seating, system, estimator,
        participant, ss_error_hz, within_jnd, reference_hz``).
    alpha : float, keyword-only
        Significance level of the omnibus tests and of the Bonferroni-corrected pairs.
    jnd : float, keyword-only
        The just-noticeable difference (a fraction) the analysis used for ``within_jnd``.
    reference : str, keyword-only
        What the steady-state error was measured against (the analysis's ``reference``).
    seatings : list of str, optional
        Seatings in the order wanted (default: as they first appear in ``fits``, then
        ``anova``).

    Returns
    -------
    list of SeatingFindings
        Rows with a missing p are left out of the tests; identical rows of several estimators
        (mechanical power) are merged into one finding naming all of them.
    """
    if seatings is None:
        seen: dict[str, None] = {}
        for frame in (fits, anova):
            for s in frame["seating"].astype(str) if len(frame) else ():
                seen.setdefault(s, None)
        seatings = list(seen)
    out = []
    for seating in seatings:
        an = anova[anova["seating"].astype(str) == seating] if len(anova) else anova
        pw = pairwise[pairwise["seating"].astype(str) == seating] if len(pairwise) else pairwise
        ft = fits[fits["seating"].astype(str) == seating] if len(fits) else fits
        out.append(
            SeatingFindings(
                seating=seating,
                n_systems=int(ft["system"].nunique()) if len(ft) else 0,
                n_participants=int(ft["participant"].nunique()) if len(ft) else 0,
                alpha=float(alpha),
                omnibus=_omnibus(an, alpha),
                pairs=_pairs(pw, alpha),
                steady=_steady(ft, jnd, reference),
            )
        )
    return out


def _omnibus(an: Any, alpha: float) -> tuple[OmnibusFinding, ...]:
    found: dict[tuple, list[str]] = {}
    for row in an.itertuples():
        p, correction = omnibus_p(row, alpha=alpha)
        if not math.isfinite(p):
            continue
        method = str(row.method)
        stat = (
            _float(row.chi2) if method == "mixedlm_lr" and hasattr(row, "chi2") else _float(row.F)
        )
        key = (
            _metric(row.metric),
            method,
            round(stat, 9),
            _float(row.df1),
            _float(row.df2),
            round(p, 12),
            correction,
            round(_float(getattr(row, "np2", math.nan)), 9),
        )
        found.setdefault(key, []).append(
            str(row.estimator) if row.estimator == row.estimator else ""
        )
    findings = []
    for key, estimators in found.items():
        metric, method, stat, df1, df2, p, correction, np2 = key
        findings.append(
            OmnibusFinding(
                metric,
                tuple(estimators),
                method,
                stat,
                df1,
                df2,
                p,
                correction,
                np2,
                significant=p < alpha,
            )
        )
    return tuple(findings)


def _pairs(pw: Any, alpha: float) -> tuple[PairFinding, ...]:
    found: dict[tuple, list[str]] = {}
    for row in pw.itertuples():
        p = _float(row.p_bonf)
        if not (p < alpha):
            continue
        key = (_metric(row.metric), str(row.a), str(row.b), round(p, 12),
               round(_float(row.hedges_g), 9))  # fmt: skip
        found.setdefault(key, []).append(
            str(row.estimator) if row.estimator == row.estimator else ""
        )
    return tuple(
        PairFinding(metric, tuple(est), a, b, p, g) for (metric, a, b, p, g), est in found.items()
    )


def _steady(ft: Any, jnd: float, reference: str) -> tuple[SteadyState, ...]:
    out = []
    if not len(ft) or "ss_error_hz" not in ft:
        return ()
    for estimator, group in ft.groupby("estimator", sort=False):
        errors = group[["system", "ss_error_hz"]].dropna()
        if not len(errors):
            continue
        means = errors.groupby("system", sort=False)["ss_error_hz"].mean()
        worst = str(means.abs().idxmax())
        ref_hz = math.nan
        if "reference_hz" in group:
            ref_hz = _float(group.loc[group["system"] == worst, "reference_hz"].iloc[0])
        within = group["within_jnd"].map(lambda v: str(v).lower() in ("true", "1", "1.0"))
        out.append(
            SteadyState(
                estimator=str(estimator),
                reference=reference,
                fits=len(errors),
                within=int(within[errors.index].sum()),
                jnd=float(jnd),
                worst_system=worst,
                worst_error_hz=float(means[worst]),
                worst_error_rel=float(means[worst]) / ref_hz if ref_hz else math.nan,
            )
        )
    return tuple(out)
