"""Estimated marginal means and pairwise contrasts of a linear mixed model, as R's emmeans.

The reference grid is every combination of the levels of the model's fixed factors; the marginal mean of a cell of
`specs` (within a level of `by`) is the unweighted average of the grid predictions over the other factors
(emmeans' default, weights = "equal"). Each mean and contrast is a linear combination l'beta with its own SE and
df: with `df="satterthwaite"` SE sqrt(l' cov(beta) l) and Satterthwaite df (emmeans' lmer.df = "satterthwaite",
which calls lmerTest), with `df="kenward-roger"` SE sqrt(l' Phi_A l) from the Kenward-Roger adjusted covariance
and pbkrtest's Lb_ddf df (lmer.df = "kenward-roger", emmeans' own default where pbkrtest is installed). Without
`df` a fit's own method (`lmm(ddf=)`) is used. Pairwise contrasts compare every two means of a family (one level
of `by`), labelled "a - b" as emmeans labels them (levels of several factors joined by a space); Tukey p values
come from the studentized range with as many means as the family has (|t| sqrt 2, the contrast's df), Holm's
within the family.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.analysis.mixed import design as ds
from morphlab.analysis.posthoc import adjust_p
from morphlab.errors import InputError

ADJUST = ("tukey", "holm", "bonf", "none")


def _names(value) -> list[str]:
    if value is None:
        return []
    names = [value] if isinstance(value, str) else list(value)
    out = []
    for name in names:
        out += [n.strip() for n in str(name).replace("*", ":").split(":") if n.strip()]
    return out


def _linear_functions(result, specs, by) -> tuple[pd.DataFrame, np.ndarray, list[str], list[str]]:
    """The means' level columns (specs then by, first varying fastest), their rows l (m, p), specs and by."""
    fitted = result.model
    specs, by = _names(specs), _names(by)
    model_factors = list(dict.fromkeys(n for t in fitted.fixed_terms for n in t))
    unknown = [n for n in specs + by if n not in model_factors]
    if not specs or unknown or len(set(specs + by)) < len(specs + by):
        raise InputError(
            "emmeans",
            "specs",
            f"expected distinct fixed factors of the model ({', '.join(model_factors)}), found {specs + by}",
        )
    factors = fitted.factors
    grid = ds.cell_grid(model_factors, factors)
    X, _, _ = ds.model_matrix(fitted.fixed_terms, True, factors, rows=grid)
    keys = specs + by
    cells = ds.cell_grid(keys, factors)
    sizes = [len(factors.levels[f]) for f in keys]
    grid_cell = np.ravel_multi_index([grid[f] for f in keys[::-1]], sizes[::-1])
    cell_index = np.ravel_multi_index([cells[f] for f in keys[::-1]], sizes[::-1])
    n_cells = int(np.prod(sizes))
    W = np.zeros((n_cells, X.shape[0]))
    W[grid_cell, np.arange(X.shape[0])] = 1.0
    W /= W.sum(axis=1, keepdims=True)
    L = (W @ X)[cell_index]
    levels = pd.DataFrame({f: [factors.levels[f][i] for i in cells[f]] for f in keys})
    return levels, L, specs, by


def _tests(result, df):
    return result.model.tests(result.ddf if df is None else df, "emmeans", "df")


def emmeans(
    result,
    specs: str | Sequence[str],
    *,
    by: str | Sequence[str] | None = None,
    level: float = 0.95,
    df: str | None = None,
):
    """Estimated marginal means of an LMM (emmeans' `emmeans(m, ~ specs | by)`).

    Parameters
    ----------
    result : LmmResult
        A fit of `lmm`.
    specs : str or sequence of str
        Factor(s) whose cells get a mean, e.g. ``"method"`` or ``"group:method"`` / ``["group", "method"]``.
    by : str or sequence of str, optional
        Factor(s) whose levels each get their own set of means.
    level : float
        Confidence level of the intervals (t quantiles at each mean's df).
    df : {"satterthwaite", "kenward-roger"}, optional
        SE and df method (emmeans' lmer.df); default: the fit's `ddf`. Kenward-Roger needs a REML fit.

    Returns
    -------
    DataFrame
        One row per mean: the factor levels, emmean, se, df, lower, upper.
    """
    tests = _tests(result, df)
    levels, L, _, _ = _linear_functions(result, specs, by)
    est = L @ result.model.beta
    se = np.sqrt(np.einsum("ip,pq,iq->i", L, tests.vcov, L))
    dfs = tests.df(L)
    half = stats.t.ppf(0.5 + level / 2, dfs) * se
    return levels.assign(emmean=est, se=se, df=dfs, lower=est - half, upper=est + half)


def emm_contrasts(
    result,
    specs: str | Sequence[str],
    *,
    by: str | Sequence[str] | None = None,
    adjust: str = "tukey",
    df: str | None = None,
) -> pd.DataFrame:
    """All pairwise contrasts of the marginal means (emmeans' `pairs(emmeans(m, ~ specs | by), adjust=)`).

    Parameters
    ----------
    result : LmmResult
    specs, by
        As in `emmeans`.
    adjust : {"tukey", "holm", "bonf", "none"}
        Multiplicity adjustment within each family (one level of `by`).
    df : {"satterthwaite", "kenward-roger"}, optional
        As in `emmeans`.

    Returns
    -------
    DataFrame
        The `by` levels, contrast ("a - b"), estimate, se, df, t, p (adjusted), p_unadjusted.
    """
    if adjust not in ADJUST:
        raise InputError("emm_contrasts", "adjust", f"expected one of {', '.join(ADJUST)}, found {adjust!r}")
    tests = _tests(result, df)
    levels, L, specs, by = _linear_functions(result, specs, by)
    beta = result.model.beta
    labels = levels[specs].astype(str).agg(" ".join, axis=1).to_numpy()
    family = levels[by].astype(str).agg("\x00".join, axis=1).to_numpy() if by else np.zeros(len(levels), dtype=str)
    blocks = []
    for fam in dict.fromkeys(family):
        idx = np.flatnonzero(family == fam)
        pairs = [(i, j) for a, i in enumerate(idx) for j in idx[a + 1 :]]
        C = np.array([L[i] - L[j] for i, j in pairs])
        est = C @ beta
        se = np.sqrt(np.einsum("ip,pq,iq->i", C, tests.vcov, C))
        dfs = tests.df(C)
        t = est / se
        p_raw = 2.0 * stats.t.sf(np.abs(t), dfs)
        if adjust == "tukey":
            p = stats.studentized_range.sf(np.abs(t) * np.sqrt(2.0), idx.size, dfs)
        else:
            p = adjust_p(p_raw, adjust)
        blocks.append(
            pd.DataFrame(
                {
                    **{b: levels[b].iloc[idx[0]] for b in by},
                    "contrast": [f"{labels[i]} - {labels[j]}" for i, j in pairs],
                    "estimate": est,
                    "se": se,
                    "df": dfs,
                    "t": t,
                    "p": np.minimum(p, 1.0),
                    "p_unadjusted": p_raw,
                }
            )
        )
    out = pd.concat(blocks, ignore_index=True)
    out.attrs["adjust"] = adjust
    return out
