"""Within-subject statistics: one-way repeated-measures ANOVA, paired comparisons, mixed model.

Every function takes a long (tidy) DataFrame with one row per observation, the names of the
dependent-variable, within-factor and subject columns, and returns a tidy DataFrame with fixed,
documented columns. Several observations of one participant in one level are averaged first,
so every function sees one value per participant and level. Level order is the factor's
categorical order when it is categorical, otherwise the order of first appearance.

The numbers match pingouin (``rm_anova``, ``sphericity``, ``pairwise_tests``), which the tests
use as reference; pingouin itself is not needed here.
"""

from __future__ import annotations

import math
import warnings
from itertools import combinations

import numpy as np
import pandas as pd
from scipy import stats as sps

from motorlab.errors import AnalysisError, did_you_mean

__all__ = [
    "MIXED_COLUMNS",
    "OMNIBUS_COLUMNS",
    "PAIRWISE_COLUMNS",
    "RM_ANOVA_COLUMNS",
    "mixed_model_omnibus",
    "omnibus",
    "paired_ttests_rows",
    "pairwise_ttests",
    "rm_anova",
    "rm_anova_rows",
]

RM_ANOVA_COLUMNS = (
    "source",
    "F",
    "df1",
    "df2",
    "p_unc",
    "eps_gg",
    "p_gg",
    "np2",
    "ng2",
    "sphericity_W",
    "sphericity_chi2",
    "sphericity_p",
    "n_participants",
    "method",
)
PAIRWISE_COLUMNS = ("a", "b", "n", "t", "df", "p_unc", "p_bonf", "p_corr", "hedges_g")
MIXED_COLUMNS = (
    "source",
    "F",
    "chi2",
    "df1",
    "p_unc",
    "n_participants",
    "n_observations",
    "method",
)
OMNIBUS_COLUMNS = (
    "source",
    "method",
    "F",
    "df1",
    "df2",
    "p_unc",
    "eps_gg",
    "p_gg",
    "np2",
    "ng2",
    "sphericity_W",
    "sphericity_chi2",
    "sphericity_p",
    "chi2",
    "n_participants",
    "n_observations",
    "incomplete",
    "dropped",
)


def _cells(data: pd.DataFrame, dv: str, within: str, subject: str) -> pd.DataFrame:
    """Wide table (participants x levels) of cell means; NaN where a cell is missing."""
    if not isinstance(data, pd.DataFrame):
        raise AnalysisError(f"data: expected a pandas DataFrame, found {type(data).__name__}")
    for role, col in (("dv", dv), ("within", within), ("subject", subject)):
        if col not in data.columns:
            raise AnalysisError(
                f"{role}: column {col!r} not in data (columns: {', '.join(map(str, data.columns))})"
                + did_you_mean(col, map(str, data.columns))
            )
    values = pd.to_numeric(data[dv], errors="coerce")
    if values.notna().sum() == 0 and len(data):
        raise AnalysisError(f"dv: column {dv!r} holds no numeric values")
    if data[subject].isna().any() or data[within].isna().any():
        raise AnalysisError(f"{subject!r} and {within!r} must not contain missing values")
    factor = data[within]
    if isinstance(factor.dtype, pd.CategoricalDtype):
        present = set(factor.unique())
        levels = [c for c in factor.cat.categories if c in present]
    else:
        levels = list(pd.unique(factor))
    subjects = list(pd.unique(data[subject]))
    frame = pd.DataFrame({"s": data[subject].to_numpy(), "w": factor.to_numpy(), "y": values})
    wide = frame.groupby(["s", "w"], sort=False, observed=True)["y"].mean().unstack("w")
    return wide.reindex(index=subjects, columns=levels)


def _orthonormal_contrasts(k: int) -> np.ndarray:
    """k x (k-1) matrix whose columns are orthonormal and orthogonal to the constant."""
    helmert = np.tril(np.ones((k, k)))[:, 1:]
    helmert -= helmert.mean(axis=0)
    q, _ = np.linalg.qr(helmert)
    return q


def _mauchly(m_cov: np.ndarray, trace: np.ndarray, df_resid: int, k: int):
    """Mauchly's W, chi-square and p of stacks of contrast covariances (sets, d, d).

    p with R's second-order term, as pingouin and R compute it.
    """
    d = m_cov.shape[-1]
    ddof = d * (d + 1) / 2 - 1
    sign, logdet = np.linalg.slogdet(m_cov)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_w = np.where((sign > 0) & (trace > 0), logdet - d * np.log(trace / d), -np.inf)
    w = np.exp(log_w)
    f = 1 - (2 * d**2 + d + 2) / (6 * d * df_resid)
    w2 = (
        (d + 2)
        * (d - 1)
        * (d - 2)
        * (2 * d**3 + 6 * d**2 + 3 * k + 2)
        / (288 * (df_resid * d * f) ** 2)
    )
    chi_sq = -df_resid * f * log_w
    p1 = sps.chi2.sf(chi_sq, ddof)
    p2 = sps.chi2.sf(chi_sq, ddof + 4)
    return w, chi_sq, p1 + w2 * (p2 - p1)


def _missing_report(wide: pd.DataFrame) -> tuple[list, list]:
    """(participants lacking at least one cell but with some data, participants with none)."""
    finite = wide.notna().to_numpy()
    some, every = finite.any(axis=1), finite.all(axis=1)
    none = [s for s, has in zip(wide.index, some, strict=True) if not has]
    partial = [s for s, has, full in zip(wide.index, some, every, strict=True) if has and not full]
    return partial, none


def _ids(items: list) -> str:
    return ",".join(str(s) for s in items)


def rm_anova_rows(y: np.ndarray) -> dict[str, np.ndarray]:
    """One-way repeated-measures ANOVA of many complete data sets at once.

    Parameters
    ----------
    y : ndarray, shape (sets, participants, levels)
        One value per participant and level in every set (a study, or a simulated one).

    Returns
    -------
    dict of str to ndarray, each of shape (sets,)
        ``F``, ``df1``, ``df2``, ``p_unc``, ``eps_gg``, ``p_gg``, ``np2``, ``ng2``,
        ``sphericity_W``, ``sphericity_chi2``, ``sphericity_p``, as :func:`rm_anova`
        documents them. F is NaN where the error sum of squares is 0 or a value is NaN.
        Mauchly's test needs more participants than contrasts (n > k - 1): with
        n <= k - 1 the contrasts' covariance is singular, W would be 0 whatever the data,
        and the three sphericity values are NaN; the Greenhouse-Geisser epsilon is still
        defined and kept.
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 3 or y.shape[1] < 2 or y.shape[2] < 2:
        raise AnalysisError(
            f"y: expected shape (sets, participants >= 2, levels >= 2), found {y.shape}"
        )
    sets, n, k = y.shape
    grand = y.mean(axis=(1, 2))
    ss_effect = n * ((y.mean(axis=1) - grand[:, None]) ** 2).sum(axis=1)
    ss_subject = k * ((y.mean(axis=2) - grand[:, None]) ** 2).sum(axis=1)
    ss_total = ((y - grand[:, None, None]) ** 2).sum(axis=(1, 2))
    ss_error = ss_total - ss_effect - ss_subject
    df1, df2 = k - 1, (k - 1) * (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        f_val = np.where(ss_error > 0, (ss_effect / df1) / (ss_error / df2), np.nan)
        np2 = np.where(ss_effect + ss_error > 0, ss_effect / (ss_effect + ss_error), np.nan)
        ng2 = np.where(ss_total > 0, ss_effect / (ss_effect + ss_subject + ss_error), np.nan)
    p_unc = sps.f.sf(f_val, df1, df2)
    d = k - 1
    nan = np.full(sets, np.nan)
    if d <= 1:  # two levels: sphericity holds trivially
        eps, w, chi_sq, p_spher = np.ones(sets), nan, nan, np.ones(sets)
    else:
        c = _orthonormal_contrasts(k)
        z = y @ c
        z = z - z.mean(axis=1, keepdims=True)
        m_cov = np.einsum("snd,sne->sde", z, z) / (n - 1)
        tr = np.einsum("sdd->s", m_cov)
        tr2 = np.einsum("sde,sed->s", m_cov, m_cov)
        with np.errstate(divide="ignore", invalid="ignore"):
            eps = np.where(tr2 > 0, np.minimum(tr**2 / (d * tr2), 1.0), np.nan)
        if n - 1 < d:
            w, chi_sq, p_spher = nan, nan, nan.copy()
        else:
            w, chi_sq, p_spher = _mauchly(m_cov, tr, n - 1, k)
    with np.errstate(invalid="ignore"):
        p_gg = sps.f.sf(f_val, df1 * eps, df2 * eps)
    return {
        "F": f_val,
        "df1": np.full(sets, df1),
        "df2": np.full(sets, df2),
        "p_unc": p_unc,
        "eps_gg": eps,
        "p_gg": p_gg,
        "np2": np2,
        "ng2": ng2,
        "sphericity_W": w,
        "sphericity_chi2": chi_sq,
        "sphericity_p": p_spher,
    }


def paired_ttests_rows(y: np.ndarray) -> dict[str, np.ndarray]:
    """Paired t-tests between every pair of levels, for many data sets at once.

    Parameters
    ----------
    y : ndarray, shape (sets, participants, levels)
        NaN allowed: each pair uses the participants with both values.

    Returns
    -------
    dict of str to ndarray, each of shape (sets, pairs)
        ``n``, ``t`` (positive when level a > level b; pairs (a, b) with a before b, as
        :func:`itertools.combinations` orders them), ``df`` (n - 1), ``p_unc`` (two-sided),
        ``p_bonf`` (min(1, p_unc x pairs)), ``hedges_g``, as :func:`pairwise_ttests`
        documents them; NaN statistics where a pair has fewer than two participants.
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 3 or y.shape[2] < 2:
        raise AnalysisError(f"y: expected shape (sets, participants, levels >= 2), found {y.shape}")
    ia, ib = np.triu_indices(y.shape[2], 1)
    a, b = y[:, :, ia], y[:, :, ib]  # (sets, participants, pairs)
    both = np.isfinite(a) & np.isfinite(b)
    cnt = both.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):

        def mean(v):
            return np.where(both, v, 0.0).sum(axis=1) / cnt

        def var(v, m):
            return np.where(both, (v - m[:, None, :]) ** 2, 0.0).sum(axis=1) / (cnt - 1)

        diff = a - b
        mean_d = mean(diff)
        sd = np.sqrt(var(diff, mean_d))
        ok = (cnt >= 2) & (sd > 0)
        t_val = np.where(ok, mean_d / (sd / np.sqrt(cnt)), np.nan)
        ma, mb = mean(a), mean(b)
        d_av = (ma - mb) / np.sqrt((var(a, ma) + var(b, mb)) / 2)
        g = np.where(cnt >= 2, d_av * (1 - 3 / (4 * (2 * cnt) - 9)), np.nan)
        p_unc = np.where(ok, 2 * sps.t.sf(np.abs(t_val), cnt - 1), np.nan)
    return {
        "n": cnt,
        "t": t_val,
        "df": cnt - 1,
        "p_unc": p_unc,
        "p_bonf": np.minimum(p_unc * ia.size, 1.0),
        "hedges_g": np.where(np.isfinite(g), g, np.nan),
    }


def rm_anova(data: pd.DataFrame, *, dv: str, within: str, subject: str) -> pd.DataFrame:
    """One-way repeated-measures ANOVA with Mauchly's test and Greenhouse-Geisser correction.

    Parameters
    ----------
    data : pandas.DataFrame
        Long format, one row per observation; several rows for one participant and level are
        averaged.
    dv, within, subject : str, keyword-only
        Column names of the dependent variable, the within factor and the participant id.

    Returns
    -------
    pandas.DataFrame
        One row with columns (``RM_ANOVA_COLUMNS``):

        - ``source``: the within factor's name
        - ``F``, ``df1`` (= k - 1), ``df2`` (= (k - 1)(n - 1)), ``p_unc``: the uncorrected test
        - ``eps_gg``: Greenhouse-Geisser epsilon (1 for two levels), ``p_gg``: p with both df
          multiplied by it
        - ``np2``: partial eta squared SS_effect / (SS_effect + SS_error); ``ng2``: generalised
          eta squared SS_effect / (SS_effect + SS_subjects + SS_error) (Bakeman 2005)
        - ``sphericity_W``, ``sphericity_chi2``, ``sphericity_p``: Mauchly's test on the
          covariance of orthonormal contrasts (p as in R's ``mauchly.test``); NaN, NaN, 1 with
          two levels, where sphericity holds trivially; NaN, NaN, NaN when
          n_participants <= levels - 1, where the test is undefined (``eps_gg`` and ``p_gg``
          are still given)
        - ``n_participants``, ``method`` (``"rm_anova"``)

    Raises
    ------
    AnalysisError
        Missing columns; fewer than two levels or two participants; any participant lacking a
        cell (the message names them; :func:`omnibus` switches to a mixed model instead of
        dropping anyone silently).
    """
    return _rm_anova_wide(_cells(data, dv, within, subject), within)


def _rm_anova_wide(wide: pd.DataFrame, within: str) -> pd.DataFrame:
    """:func:`rm_anova` of the cell means ``wide`` (:func:`_cells`)."""
    partial, none = _missing_report(wide)
    if partial or none:
        raise AnalysisError(
            f"rm_anova needs every participant in every level of {within!r}; missing cells for "
            f"{_ids(partial + none)} (use omnibus() for a mixed model on unbalanced data)"
        )
    y = wide.to_numpy(dtype=float)
    n, k = y.shape
    if k < 2 or n < 2:
        raise AnalysisError(
            f"rm_anova: expected at least 2 levels and 2 participants, found {k} and {n}"
        )
    res = rm_anova_rows(y[None])
    row = {"source": within}
    for col in RM_ANOVA_COLUMNS[1:-2]:
        value = res[col][0]
        row[col] = int(value) if col in ("df1", "df2") else float(value)
    row.update(n_participants=n, method="rm_anova")
    return pd.DataFrame([row], columns=list(RM_ANOVA_COLUMNS))


def pairwise_ttests(
    data: pd.DataFrame,
    *,
    dv: str,
    within: str,
    subject: str,
    padjust: str = "bonf",
    nan_policy: str = "listwise",
) -> pd.DataFrame:
    """Paired t-tests between every pair of levels, with Bonferroni (or Holm) correction.

    Parameters
    ----------
    data : pandas.DataFrame
        Long format, as for :func:`rm_anova`.
    dv, within, subject : str, keyword-only
        Column names.
    padjust : {"bonf", "holm", "none"}
        Correction reported in ``p_corr``. ``p_bonf`` is always Bonferroni.
    nan_policy : {"listwise", "pairwise"}
        "listwise" (default, as pingouin) uses only participants with every level; "pairwise"
        uses, for each pair, every participant with both levels.

    Returns
    -------
    pandas.DataFrame
        One row per pair, in level order (pairs (a, b) with a before b), columns
        (``PAIRWISE_COLUMNS``): ``a``, ``b``, ``n`` (participants), ``t`` (positive when a > b),
        ``df`` (n - 1), ``p_unc`` (two-sided), ``p_bonf`` = min(1, p_unc x number of pairs),
        ``p_corr`` (per ``padjust``), ``hedges_g`` (Cohen's d_av = mean difference / sqrt of
        the mean of the two variances, times 1 - 3 / (4 (2n) - 9), as pingouin computes it for
        paired samples). Pairs with fewer than two participants have NaN statistics.
    """
    if padjust not in ("bonf", "holm", "none"):
        raise AnalysisError(
            f"padjust: expected 'bonf', 'holm' or 'none', found {padjust!r}"
            + did_you_mean(padjust, ("bonf", "holm", "none"))
        )
    if nan_policy not in ("listwise", "pairwise"):
        raise AnalysisError(f"nan_policy: expected 'listwise' or 'pairwise', found {nan_policy!r}")
    wide = _cells(data, dv, within, subject)
    if nan_policy == "listwise":
        wide = wide.dropna(axis=0, how="any")
    levels = list(wide.columns)
    if len(levels) < 2:
        raise AnalysisError(
            f"pairwise_ttests: expected at least 2 levels of {within!r}, found {len(levels)}"
        )
    pairs = list(combinations(levels, 2))
    res = paired_ttests_rows(wide.to_numpy(dtype=float)[None])
    rows = [
        {
            "a": a,
            "b": b,
            "n": int(res["n"][0, j]),
            "t": float(res["t"][0, j]),
            "df": int(res["df"][0, j]),
            "p_unc": float(res["p_unc"][0, j]),
            "hedges_g": float(res["hedges_g"][0, j]),
        }
        for j, (a, b) in enumerate(pairs)
    ]
    out = pd.DataFrame(rows)
    m = len(pairs)
    out["p_bonf"] = np.minimum(out["p_unc"] * m, 1.0)
    if padjust == "bonf":
        out["p_corr"] = out["p_bonf"]
    elif padjust == "none":
        out["p_corr"] = out["p_unc"]
    else:
        out["p_corr"] = _holm(out["p_unc"].to_numpy(dtype=float))
    return out[list(PAIRWISE_COLUMNS)]


def _holm(p: np.ndarray) -> np.ndarray:
    """Holm step-down adjusted p-values (NaN stay NaN and do not count)."""
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    order = ok[np.argsort(p[ok])]
    m = order.size
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def mixed_model_omnibus(data: pd.DataFrame, *, dv: str, within: str, subject: str) -> pd.DataFrame:
    """Omnibus test of the within factor with a random-intercept linear mixed model.

    Fits ``dv ~ C(within)`` and ``dv ~ 1``, each with a random intercept per participant
    (statsmodels ``MixedLM``, maximum likelihood, ``reml=False``, so the likelihoods are
    comparable), and reports the likelihood-ratio test. Unlike :func:`rm_anova` it uses every
    available cell, so participants with missing levels still contribute.

    Parameters
    ----------
    data : pandas.DataFrame
        Long format; cells averaged as in :func:`rm_anova`; missing or NaN cells left out.
    dv, within, subject : str, keyword-only
        Column names.

    Returns
    -------
    pandas.DataFrame
        One row, columns (``MIXED_COLUMNS``): ``source``, ``F`` (NaN: no F test here),
        ``chi2`` (= 2 (llf_full - llf_null), floored at 0), ``df1`` (levels - 1), ``p_unc``
        (chi-square survival), ``n_participants`` (with at least one observation),
        ``n_observations`` (cells used), ``method`` (``"mixedlm_lr"``).
    """
    import statsmodels.formula.api as smf

    wide = _cells(data, dv, within, subject)
    long = wide.stack(future_stack=True).dropna().rename("y").reset_index()
    long.columns = ["subj", "cond", "y"]
    levels = [c for c in wide.columns if c in set(long["cond"])]
    n_subj = long["subj"].nunique()
    if len(levels) < 2 or n_subj < 2:
        raise AnalysisError(
            f"mixed_model_omnibus: expected at least 2 observed levels and 2 participants, found "
            f"{len(levels)} and {n_subj}"
        )
    # Integer codes keep formula parsing independent of how the levels are spelled.
    long["cond"] = pd.Categorical(long["cond"], categories=levels).codes
    long["subj"] = pd.factorize(long["subj"])[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = smf.mixedlm("y ~ C(cond)", long, groups=long["subj"]).fit(reml=False)
        null = smf.mixedlm("y ~ 1", long, groups=long["subj"]).fit(reml=False)
    chi_sq = max(0.0, 2.0 * float(full.llf - null.llf))
    df1 = len(levels) - 1
    row = {
        "source": within,
        "F": math.nan,
        "chi2": chi_sq,
        "df1": df1,
        "p_unc": float(sps.chi2.sf(chi_sq, df1)),
        "n_participants": int(n_subj),
        "n_observations": len(long),
        "method": "mixedlm_lr",
    }
    return pd.DataFrame([row], columns=list(MIXED_COLUMNS))


def omnibus(
    data: pd.DataFrame, *, dv: str, within: str, subject: str, method: str = "auto"
) -> pd.DataFrame:
    """The omnibus test of a within factor, chosen by the completeness of the data.

    Complete, balanced data (every participant in every level) get :func:`rm_anova`; otherwise
    :func:`mixed_model_omnibus`, which keeps participants with missing levels. Nobody is left
    out silently: the ``incomplete`` and ``dropped`` columns say who lacked cells.

    Parameters
    ----------
    data : pandas.DataFrame
        Long format, as for :func:`rm_anova`.
    dv, within, subject : str, keyword-only
        Column names.
    method : {"auto", "rm_anova", "mixedlm_lr"}
        Force one test; "rm_anova" on incomplete data raises.

    Returns
    -------
    pandas.DataFrame
        One row, columns ``OMNIBUS_COLUMNS``: the union of the two tests' columns (those of the
        test not run are NaN), plus ``n_observations`` (cells used), ``incomplete`` (ids, comma
        separated, of participants lacking some but not all cells; kept by the mixed model) and
        ``dropped`` (ids of participants with no usable value at all, in no test).
    """
    choices = ("auto", "rm_anova", "mixedlm_lr")
    if method not in choices:
        raise AnalysisError(
            f"method: expected one of {', '.join(choices)}, found {method!r}"
            + did_you_mean(method, choices)
        )
    wide = _cells(data, dv, within, subject)
    partial, none = _missing_report(wide)
    complete = not partial
    use_rm = method == "rm_anova" or (method == "auto" and complete)
    if use_rm:
        if none:
            kept = data[~data[subject].isin(none)]
            res = rm_anova(kept, dv=dv, within=within, subject=subject)
        else:  # the cell means are those just made
            res = _rm_anova_wide(wide, within)
        n_obs = int(res["n_participants"].iloc[0]) * wide.shape[1]
    else:
        res = mixed_model_omnibus(data, dv=dv, within=within, subject=subject)
        n_obs = int(res["n_observations"].iloc[0])
    row = {c: math.nan for c in OMNIBUS_COLUMNS}
    row.update(res.iloc[0].to_dict())
    row["n_observations"] = n_obs
    row["incomplete"] = _ids(partial)
    row["dropped"] = _ids(none)
    return pd.DataFrame([row], columns=list(OMNIBUS_COLUMNS))
